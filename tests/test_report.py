"""The study report (bayes-ves report, fit --report) and the notebook displays, used as a person would.

Two fit folders are made once per module: a batch of real instrument files (the shared afmformats test
data; three fit, two lack their calibration and fail) fitted with ``fit --report``, and a synthetic
two-group study (4 bare and 4 actin vesicles and one shallow curve whose K_A the data do not determine)
pooled with ``pool --exclude-unreliable`` and reported with ``bayes-ves report``.  Each report is
opened in headless Chromium: the page must load without script errors, its script must have run
(sorting and filtering controls shown), the table, the inline images and the flags must be there, and
a screenshot is taken (kept in ``$BAYES_VES_SCREENSHOTS`` when that is set).
"""

import os
import re
import shlex
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.batch.folder import read_manifest
from bayes_ves.cli import build_parser, main
from bayes_ves.curves.text import save_text
from bayes_ves.errors import BadValueError, BayesVesWarning, ResultFileError

from support import AFM_DATA, needs_afm_data, run_cli

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install "
                                    "chromium; .ci/run installs it): the report is not opened in a browser")
#: Real files: three that fit, two that lack their calibration (fit failed, said in the report).
REAL = ["fmt-jpk-fd_spot3-0192.jpk-force", "fmt-tab-fd_version_0.13.3.tab",
        "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
        "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv",
        "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force"]


def _cli(*args):
    """main() outside a test's capsys (module fixtures)."""
    try:
        return main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code


# -- the two folders -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real_batch(tmp_path_factory):
    pytest.importorskip("afmformats")
    if not AFM_DATA.is_dir():
        pytest.skip(f"the real AFM files are absent ({AFM_DATA})")
    out = tmp_path_factory.mktemp("real") / "batch"
    code = _cli("fit", *(AFM_DATA / n for n in REAL), "--out", out, "--radius", "10um", "--points", "200",
                "--max-steps", "300", "--no-plots", "--report")
    return {"out": out, "code": code}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Nine simulated vesicles fitted into one folder and pooled (the shallow one left out)."""
    import bayes_ves.population.pooling as pooling

    root = tmp_path_factory.mktemp("study")
    curves = root / "curves"
    curves.mkdir()
    rng = np.random.default_rng(11)
    files, rows = [], ["file,group"]
    spec = [("bare", 0.04, 3e-6)] * 4 + [("actin", 0.3, 3e-6)] * 4 + [("bare", 0.04, 0.35e-6)]
    for k, (group, ka, depth) in enumerate(spec):
        c = bv.simulate_curve(T0=10 ** rng.normal(np.log10(6e-4), 0.2), K_A=10 ** rng.normal(np.log10(ka), 0.2),
                              radius=rng.uniform(8e-6, 12e-6), n_points=150, max_depth_m=depth, rng=rng)
        name = f"{group}_{k}" if depth > 1e-6 else "shallow_8"
        files.append(save_text(c, curves / f"{name}.csv"))
        rows.append(f"{name},{group}")
    groups = root / "groups.csv"                 # outside the fit folder: the report takes the pooled groups
    groups.write_text("\n".join(rows) + "\n")
    out = root / "fits"
    assert _cli("fit", *files, "--out", out, "--no-plots", "--max-steps", "400", "--noise", "gaussian") == 0
    pooled, real_pool = [], pooling.pool

    def short_pool(*a, **kw):      # importance sampling passes here; a short chain should emcee be needed
        pooled.append(real_pool(*a, **{**kw, "steps": 200}))
        return pooled[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pooling, "pool", short_pool)
        results = sorted(out.glob("*.nc"))
        assert _cli("pool", *results, "--groups", groups, "--out", out / "pooled", "--exclude-unreliable",
                    "--reference", "bare") == 0
    return {"out": out, "groups": groups, "pooled": pooled[0]}


# -- the browser -----------------------------------------------------------------------------------
def _chromium(*args, profile: Path) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--disable-dev-shm-usage", "--no-first-run", f"--user-data-dir={profile}", *map(str, args)],
                          capture_output=True, text=True, timeout=120, check=False)


def open_in_browser(page: Path, name: str, tmp_path: Path) -> str:
    """The DOM of ``page`` after its scripts ran (and a screenshot of it): as a reader's browser shows it."""
    url = page.resolve().as_uri()
    dom = _chromium("--virtual-time-budget=5000", "--dump-dom", url, profile=tmp_path / "profile").stdout
    shots = Path(os.environ.get("BAYES_VES_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    png = shots / f"report_{name}.png"
    _chromium(f"--screenshot={png}", "--window-size=1400,2000", url, profile=tmp_path / "profile")
    print(f"screenshot: {png}", file=sys.stderr)
    assert png.stat().st_size > 30_000, "the screenshot is (nearly) empty"
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[:2] == (2000, 1400) and float(np.std(img[..., :3])) > 0.05      # a page, not a blank
    return dom


def _body(dom: str) -> str:
    m = re.search(r"<body[^>]*>", dom)
    assert m, dom[:500]
    return m.group(0)


def _check_page(dom: str, n_rows: int, n_images: int) -> None:
    """What every report must show in a browser."""
    body = _body(dom)
    assert 'data-script="ok"' in body, f"the page's script did not finish: {body}"
    assert re.search(r'<div id="script-errors" hidden="">\s*</div>', dom), "a script error was reported"
    assert '<div id="study-controls">' in dom                  # the script revealed the filter and sort controls
    assert re.search(r"\d+ of \d+ curves shown", dom)
    assert len(re.findall(r'<tr data-severity="', dom)) == n_rows
    assert 'data-images-broken="0"' in body
    assert int(re.search(r'data-images="(\d+)"', body).group(1)) == n_images
    assert dom.count('src="data:image/png;base64,') == n_images
    assert 'class="bv-flag bv-' in dom


def _self_contained(text: str) -> None:
    """No other file and no network: no external script, style, font or image."""
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)
    assert "<link" not in text and "@import" not in text and "url(" not in text


# -- the real-file batch ---------------------------------------------------------------------------
@needs_afm_data
def test_fit_report_of_a_real_file_batch(real_batch):
    out, code = real_batch["out"], real_batch["code"]
    assert code == 1                                   # two files could not be fitted: said, not hidden
    page = out / "report.html"
    text = page.read_text(encoding="utf-8")
    _self_contained(text)
    rows = read_manifest(out / "manifest.csv")
    assert len(rows) == len(REAL)
    for r in rows:
        assert f'id="row-c-{r["name"]}"' in text or f">{r['name']}<" in text
    assert text.count("fit failed") >= 2 and "lacks spring constant" in text           # the failures, in words
    assert "K_A on prior bound" in text and "not a measurement" in text                # cell curves flagged
    assert 'href="fmt-jpk-fd_spot3-0192.nc"' in text                                   # link to the result
    assert "mN/m" in text and "N/m" in text and "median [5 %, 95 %]" in text
    # how to reproduce: the exact fit command, which the parser reads back to the same options
    m = re.search(r"# the fit \(exact command \(recorded by fit --report\)\)\n(bayes-ves fit [^\n]+)", text)
    assert m, "no recorded fit command"
    import html

    args = build_parser().parse_args(shlex.split(html.unescape(m.group(1)))[1:])
    assert args.radius == pytest.approx(1e-5) and args.points == 200 and args.max_steps == 300 and args.report
    assert [p.name for p in args.files] == REAL


def test_a_reconstructed_command_stays_reconstructed_in_a_second_report(tmp_path):
    """A report written twice labelled its own reconstruction "exact command (recorded by fit --report)" the second
    time (trial 2)."""
    from bayes_ves.report import _recorded_command

    page = tmp_path / "report.html"
    page.write_text('<meta name="bayes-ves-fit-command" content="bayes-ves fit a.csv" data-hashes="h1" '
                    'data-kind="reconstructed">', encoding="utf-8")
    assert _recorded_command(page, {"h1"}) is None
    page.write_text('<meta name="bayes-ves-fit-command" content="bayes-ves fit a.csv" data-hashes="h1" '
                    'data-kind="recorded">', encoding="utf-8")
    assert _recorded_command(page, {"h1"}) == "bayes-ves fit a.csv"
    assert _recorded_command(page, {"h2"}) is None                   # other settings: not this study's command


@needs_afm_data
@needs_chromium
def test_real_file_report_in_a_browser(real_batch, tmp_path):
    dom = open_in_browser(real_batch["out"] / "report.html", "real_files", tmp_path)
    _check_page(dom, n_rows=len(REAL), n_images=3)
    assert dom.count('data-severity="fail"') >= 2 and "bv-bad" in dom


# -- the synthetic two-group study ------------------------------------------------------------------
def test_report_of_a_two_group_study(study, capsys, monkeypatch):
    out = study["out"]
    import bayes_ves.inference.engine
    import bayes_ves.inference.sampling

    def no_refit(*a, **kw):
        raise AssertionError("the report must not refit")

    monkeypatch.setattr(bayes_ves.inference.sampling, "fit", no_refit)
    monkeypatch.setattr(bayes_ves.inference.engine, "run", no_refit)
    code, stdout, _ = run_cli(capsys, "report", out)
    assert code == 0 and f"wrote {out / 'report.html'}" in stdout
    text = (out / "report.html").read_text(encoding="utf-8")
    _self_contained(text)
    assert "Groups: pooled/pooled.nc" in text
    assert "P(Δ &gt; 0)" in text and "actin - bare" in text                        # the difference
    assert re.search(r'<td class="bv-p"><span class="bv-strong">0\.9\d\d|<td class="bv-p"><span class="bv-strong">'
                     r"1\.000", text)                                                 # K_A: actin stiffer
    assert "forest plot of K_A" in text and "forest plot of T0" in text
    left = re.search(r"<h3>Vesicles left out</h3>(.*?)</table>", text, re.S).group(1)
    assert "shallow_8" in left and "left out as unreliable: " in left
    assert re.search(r'>bare_0</a></td><td class="l">bare</td>', text)              # groups from the pool
    assert re.search(r'>actin_4</a></td><td class="l">actin</td>', text)
    assert text.count('class="bv-flag bv-ok"') >= 8
    assert re.search(r'<tr data-severity="(bad|warn)" data-card="c-shallow_8"', text)      # the shallow curve
    assert "bayes-ves pool " in text and "--exclude-unreliable" in text and "bayes-ves report " in text
    from bayes_ves import __version__

    assert f"{__version__} (this report)" in text
    hashes = {r["config_hash"][:12] for r in read_manifest(out / "manifest.csv")}
    assert all(h in text for h in hashes)                                            # the settings hash
    # with the groups CSV, the left-out vesicle gets its group too; without figures it is quick
    html = bv.report(out, groups=study["groups"], figures=False, out=out / "plain.html").read_text()
    assert re.search(r'>shallow_8</a></td><td class="l">bare</td>', html) and "data:image/png" not in html


@needs_chromium
def test_study_report_in_a_browser(study, tmp_path):
    page = study["out"] / "report.html"
    if not page.exists():
        bv.report(study["out"])
    dom = open_in_browser(page, "two_group_study", tmp_path)
    _check_page(dom, n_rows=9, n_images=9 + 4)                   # 9 curves, 2 forest and 2 difference plots
    assert re.search(r'<tr data-severity="(bad|warn)" data-card="c-shallow_8"', dom)


# -- bad input --------------------------------------------------------------------------------------
def test_report_refuses_what_is_not_a_fit_folder(tmp_path, capsys):
    with pytest.raises(ResultFileError, match="no such folder"):
        bv.report(tmp_path / "absent")
    with pytest.raises(BadValueError, match="expected the folder"):
        bv.report(3)
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(capsys, "report", empty)
    assert code == 2 and f"error: {empty} is empty" in err and "bayes-ves fit FILES --out" in err
    (empty / "notes.txt").write_text("x")
    code, _, err = run_cli(capsys, "report", empty)
    assert code == 2 and "holds no manifest.csv" in err
    (empty / "manifest.csv").write_text("name,input,status\n")
    code, _, err = run_cli(capsys, "report", empty)
    assert code == 2 and "lists no curves" in err
    code, _, err = run_cli(capsys, "report", empty / "notes.txt")
    assert code == 2 and "is a file, not a fit folder" in err
    demo = tmp_path / "demo"                               # what bayes-ves demo writes: results, no manifest
    demo.mkdir()
    (demo / "demo.nc").write_bytes(b"")
    code, _, err = run_cli(capsys, "report", demo)
    assert code == 2 and "holds 1 result file(s) (demo.nc, ...) but no manifest.csv" in err


def test_report_says_what_is_missing(study, tmp_path):
    """A manifest whose results are gone, a failed fit and a pooled result that is not there."""
    folder = tmp_path / "copy"
    folder.mkdir()
    rows = (study["out"] / "manifest.csv").read_text().splitlines()
    failed = rows[1].split(",")
    failed[0], failed[4] = "broken", "failed"
    (folder / "manifest.csv").write_text("\n".join([*rows, ",".join(failed)]) + "\n")
    text = bv.report(folder).read_text(encoding="utf-8")
    assert text.count("result file missing") >= 9 and "fit failed" in text
    assert 'data-severity="fail"' in text and "data:image/png" not in text
    with pytest.raises(ResultFileError, match="no pooled result there"):
        bv.report(folder, pooled=tmp_path / "nowhere")


# -- notebook displays ------------------------------------------------------------------------------
def test_notebook_displays(study):
    out = study["out"]
    good, shallow = bv.load_result(out / "bare_0.nc"), bv.load_result(out / "shallow_8.nc")
    text = repr(good)
    assert "\n" not in text and len(text) < 200 and text.startswith("FitResult('bare_0.csv': T0=")
    assert "mN/m" in text and "K_A=" in text
    assert shallow.flags and "; flags: " in repr(shallow)
    page = shallow._repr_html_()
    assert "<table" in page and "mN/m" in page and "pN" in page and "R-hat" in page and "<li>" in page
    words = {"on_bound": "on prior bound", "not_identified": "not identified", "conditional": "conditional on"}
    for name, flag in shallow.flags.items():                # each flag, in words, in the summary table
        assert re.search(rf'{words[flag.split(":")[0]]}[^<]*</span></td></tr>', page), (name, flag)
    assert page.count("data:image/png;base64,") == 1
    pooled = study["pooled"]
    text = repr(pooled)
    assert "\n" not in text and text.startswith("PoolResult(8 vesicles") and "P(>0)" in text
    page = pooled._repr_html_()
    assert "P(Δ &gt; 0)" in page and "T<sub>0</sub> median [mN/m]" in page and "left out 1 vesicles" in page
    assert page.count("data:image/png;base64,") == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # no display draws through pyplot (no GUI, nothing to close)
        import matplotlib.pyplot as plt

        before = plt.get_fignums()
        good._repr_html_()
        assert plt.get_fignums() == before


def test_a_groups_file_that_leaves_curves_out_says_whose_groups_show(study, tmp_path):
    # the table would mix two sources of groups: the file's and the pooled result's for the rest
    rows = study["groups"].read_text().splitlines()
    partial = tmp_path / "partial.csv"
    partial.write_text("\n".join([rows[0], *rows[2:]]) + "\n")
    left_out = rows[1].split(",")[0].removesuffix(".nc")
    with pytest.warns(BayesVesWarning, match=rf"partial.csv names no group for {left_out} \("):
        bv.report(study["out"], groups=partial, out=tmp_path / "r.html", figures=False)
