"""The bayes-ves command: help, simulate, fit, demo."""

import os
import subprocess
import sys

import numpy as np
import pytest

from bayes_ves.cli import build_parser, main
from bayes_ves.curves.demo import DEMO_FILE, demo_curve, make_demo_curve
from bayes_ves.curves.text import load_text
from bayes_ves.results.result import load_result

from support import AFM_DATA, FAST_CLI, needs_afm_data, run_cli


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("fit", "simulate", "demo"):
        assert cmd in out


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "bayes_ves.cli", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("bayes-ves ")


def test_simulate_then_fit(tmp_path, capsys):
    csv = tmp_path / "sim.csv"
    assert main(["simulate", str(csv), "--T0", "0.5mN/m", "--K-A", "0.08", "--radius", "9.5um",
                 "--noise", "20pN", "--points", "400", "--max-depth", "5um", "--contact-offset", "50nm",
                 "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "T0 = 0.5 mN/m" in out and "R_v = 9.5 µm" in out
    curve = load_text(csv)
    assert curve.radius == pytest.approx(9.5e-6) and curve.truth["d0"] == pytest.approx(5e-8)
    assert main(["fit", str(csv), "--radius", "9.5um", "--seed", "4", "--out", str(tmp_path / "out"),
                 "--max-steps", "4000"]) == 0
    out = capsys.readouterr().out
    assert "radius 9.5 µm (--radius)" in out
    assert "K_A" in out and "mN/m" in out
    r = load_result(tmp_path / "out" / "sim.nc")
    assert r.summary.loc["K_A", "q05"] < 0.08 < r.summary.loc["K_A", "q95"] * 1.5
    # no --noise: the default, white noise plus a Gaussian process, by its deterministic path (said in the summary)
    assert r.settings["noise"] == "gp" and "gp_length" in r.summary.index
    assert r.diagnostics["method"]["method"] in ("nested-laplace", "emcee")
    assert "deterministic posterior: nested Laplace" in out or "emcee" in out
    for name in ("sim_fit.png", "sim_corner.png", "sim_trace.png", "sim_summary.txt"):
        assert (tmp_path / "out" / name).stat().st_size > 0


def test_fit_reports_errors(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("depth [um],force [nN]\n" + "\n".join(f"{d},{d}" for d in np.linspace(-1, 5, 30)))
    assert main(["fit", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "radius" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["fit", str(bad), "--radius", "11.4 parsec"])
    assert exc.value.code == 2
    assert "unknown length unit 'parsec'" in capsys.readouterr().err


def test_bundled_demo_curve_is_reproducible():
    # the bundled CSV was simulated on another machine: its libm and BLAS round the solver's last bits
    # differently (here 456 of 2000 forces differ by 2e-14 relative), so not bit for bit; a change of
    # any parameter or of the noise moves forces by ~20 pN, 1e-3 relative and more
    bundled, fresh = demo_curve(), make_demo_curve()
    np.testing.assert_array_equal(bundled.depth, fresh.depth)         # a linspace, exact everywhere
    np.testing.assert_allclose(bundled.force, fresh.force, rtol=1e-12, atol=0)
    assert bundled.truth == fresh.truth and DEMO_FILE.endswith(".csv")


def test_demo_writes_report(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "Fig. 4" in out and "posterior mean" in out
    assert (tmp_path / "demo" / "demo.nc").exists() and (tmp_path / "demo" / "demo_fit.png").exists()


def test_pool_command(tmp_path, capsys, monkeypatch):
    import warnings

    from bayes_ves import fit, simulate_curve
    from bayes_ves.inference.sampling import ConvergenceWarning

    rows = ["file,group"]
    rng = np.random.default_rng(0)
    for k in range(4):
        g = "bare" if k < 2 else "actin"
        curve = simulate_curve(T0=6e-4, K_A=0.04 if g == "bare" else 0.3, radius=10e-6, n_points=250,
                               max_depth_m=4e-6, rng=rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            fit(curve, seed=k, max_steps=1500).to_netcdf(tmp_path / f"v{k}.nc")
        rows.append(f"v{k}.nc,{g}")
    (tmp_path / "groups.csv").write_text("\n".join(rows) + "\n")
    files = [str(tmp_path / f"v{k}.nc") for k in range(4)]
    import bayes_ves.population.pooling as pooling

    seen, real = [], pooling.pool

    def short_pool(*a, **kw):       # the options reach pool(); a short chain keeps this quick (two vesicles a
        seen.append(kw["sampler"])  # group: a funnel, where the importance sampler's k-hat fails and emcee runs)
        return real(*a, **{**kw, "steps": 200})

    monkeypatch.setattr(pooling, "pool", short_pool)
    assert main(["pool", *files, "--groups", str(tmp_path / "groups.csv"), "--out", str(tmp_path / "pool")]) == 0
    out = capsys.readouterr().out
    assert "pooling 4 vesicles: bare 2, actin 2" in out and "actin - bare" in out and "P(> 0)" in out
    for name in ("pooled.nc", "pooled_summary.txt", "forest_K_A.png", "forest_T0.png", "difference_K_A.png",
                 "difference_T0.png"):
        assert (tmp_path / "pool" / name).exists(), name
    # the summary says which sampler judged the hyperposterior
    assert "hyperposterior: " in (tmp_path / "pool" / "pooled_summary.txt").read_text()
    assert main(["pool", *files, "--groups", str(tmp_path / "groups.csv"), "--sampler", "emcee",
                 "--out", str(tmp_path / "pool_emcee")]) == 0
    assert seen == ["auto", "emcee"] and "hyperposterior: emcee" in capsys.readouterr().out
    assert "fell back" not in (tmp_path / "pool_emcee" / "pooled_summary.txt").read_text()
    (tmp_path / "bad.csv").write_text("file,group\nv0.nc,bare\n")
    assert main(["pool", *files, "--groups", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "p2")]) == 2
    assert "has no row" in capsys.readouterr().err


# -- issue 20: small command-line cases ----------------------------------------------------------------------





@pytest.fixture
def curves(tmp_path):
    from bayes_ves.curves.simulate import simulate_curve
    from bayes_ves.curves.text import save_text

    return [save_text(simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=k),
                      tmp_path / f"c{k}.csv") for k in range(3)]


@pytest.mark.parametrize(("flag", "text", "value"), [
    ("--spring-constant", "30mN/m", 0.03), ("--spring-constant", "0.03", 0.03), ("--spring-constant", "30pN/nm", 0.03),
    ("--spring-constant", "0.03N/m", 0.03), ("--sensitivity", "60nm", 60e-9), ("--sensitivity", "60nm/V", 60e-9),
    ("--sensitivity", "60 nm/V", 60e-9), ("--sensitivity", "6e-8", 60e-9)])
def test_calibration_options_take_units(flag, text, value):
    args = build_parser().parse_args(["fit", "x.jpk-force", flag, text])
    assert getattr(args, flag[2:].replace("-", "_")) == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize(("flag", "text", "expected"), [
    ("--spring-constant", "30mN", "not a spring constant; expected e.g. 30mN/m, 30pN/nm or 0.03"),
    ("--spring-constant", "-1", "> 0"),
    ("--sensitivity", "60", "a plain number is in m/V, so this is 60 m/V; write the unit, e.g. 60nm"),
    ("--sensitivity", "60pN", "expected a length per volt, e.g. 60nm or 60nm/V")])
def test_calibration_options_refuse_in_their_words(capsys, flag, text, expected):
    code, _, err = run_cli(capsys, "fit", "x.jpk-force", flag, text)
    assert code == 2 and f"argument {flag}" in err and expected in err


@needs_afm_data
@pytest.mark.parametrize(("name", "flags"), [
    ("fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force", ("--spring-constant", "--sensitivity")),
    ("fmt-jpk-fd_single-modified_2023.jpk-force", ("--spring-constant",)),
    ("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv", ("--spring-constant", "--no-tip-correction"))])
def test_calibration_advice_names_the_options(capsys, tmp_path, name, flags):
    pytest.importorskip("afmformats")
    code, _, err = run_cli(capsys, "inspect", AFM_DATA / name, "--out", tmp_path)
    assert code == 2
    for flag in flags:
        assert flag in err
    assert "load_curve(" not in err and "spring_constant=" not in err and "30mN/m" in err


@needs_afm_data
def test_a_spring_constant_with_units_supplies_the_missing_calibration(capsys, tmp_path):
    pytest.importorskip("afmformats")
    f = AFM_DATA / "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv"          # holds no spring constant
    code, out, err = run_cli(capsys, "inspect", f, "--spring-constant", "30pN/nm", "--out", tmp_path)
    assert code == 0, err
    assert "k = 0.03 N/m" in out and (tmp_path / f"{f.stem}_inspect.png").exists()


def test_jobs_beyond_the_curves_says_what_runs(capsys, tmp_path, curves, monkeypatch):
    import concurrent.futures as cf

    import bayes_ves.batch.run as batch

    sizes = []

    class Pool(cf.ProcessPoolExecutor):
        def __init__(self, max_workers=None, **kw):
            sizes.append(max_workers)
            super().__init__(max_workers=max_workers, **kw)

    monkeypatch.setattr(batch.cf, "ProcessPoolExecutor", Pool)
    code, out, err = run_cli(capsys, "fit", *curves, "--jobs", "8", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0, err
    assert "batch: 3 curves on 3 processes (--jobs 8 asked)" in out and sizes == [3]
    code, out, _ = run_cli(capsys, "fit", *curves, "--jobs", "2", "--out", tmp_path / "o", "--no-resume", *FAST_CLI)
    assert "batch: 3 curves on 2 processes ->" in out and "asked" not in out
    code, out, _ = run_cli(capsys, "fit", *curves, "--jobs", "2", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0 and "batch: all 3 curves up to date" in out


def test_the_same_seed_gives_the_same_numbers_alone_and_in_a_batch(capsys, tmp_path, curves):
    assert run_cli(capsys, "fit", curves[0], "--seed", "5", "--out", tmp_path / "alone", *FAST_CLI)[0] == 0
    assert run_cli(capsys, "fit", curves[1], curves[0], "--seed", "5", "--jobs", "2", "--out", tmp_path / "batch",
                *FAST_CLI)[0] == 0
    alone, batch = load_result(tmp_path / "alone" / "c0.nc"), load_result(tmp_path / "batch" / "c0.nc")
    assert alone.settings["seed"] == batch.settings["seed"]
    for name in ("T0", "K_A", "d0"):
        np.testing.assert_allclose(alone.samples(name), batch.samples(name), rtol=1e-12)
    assert run_cli(capsys, "fit", curves[0], "--seed", "6", "--out", tmp_path / "alone", *FAST_CLI)[0] == 0   # refitted
    again = load_result(tmp_path / "alone" / "c0.nc").samples("T0")    # (the number of draws may differ too)
    assert again.shape != alone.samples("T0").shape or not np.allclose(again, alone.samples("T0"))


@pytest.mark.parametrize("mode", [[], ["--jobs", "1"]], ids=["single", "batch"])
def test_exit_status_2_for_unreadable_input(capsys, tmp_path, curves, mode):
    missing = tmp_path / "missing.csv"
    code, out, err = run_cli(capsys, "fit", curves[0], missing, "--out", tmp_path / "o", *mode, *FAST_CLI)
    assert code == 2 and f"{missing}: no such file; check the path" in err
    assert not (tmp_path / "o").exists()                             # refused before any work
    corrupt = tmp_path / "corrupt.csv"
    corrupt.write_bytes(bytes(range(256)) * 8)
    code, out, err = run_cli(capsys, "fit", corrupt, "--out", tmp_path / "o", *mode, *FAST_CLI)
    assert code == 2 and "is a binary file, not text" in out + err
    code, _, _ = run_cli(capsys, "fit", corrupt, curves[0], "--out", tmp_path / "o", *mode, *FAST_CLI)
    assert code == 1                                                 # one read and fitted, one not


def test_the_help_states_the_exit_statuses(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    for part in ("exit status: 0 success", "1 a curve could not be read or fitted", "2 bad arguments or input",
                 "130 interrupted", "143 terminated (SIGTERM)"):
        assert part in text


def test_an_ascii_locale_does_not_break_the_output(tmp_path):
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}
    p = subprocess.run([sys.executable, "-m", "bayes_ves.cli", "simulate", str(tmp_path / "s.csv"), "--T0",
                        "0.5mN/m", "--K-A", "0.1", "--radius", "10um", "--points", "100"],
                       capture_output=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert b"R_v = 10 \\xb5m" in p.stdout and b"codec" not in p.stderr


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc, a folder no one may write, root included")
def test_an_unwritable_output_folder_even_for_root(capsys, curves):
    # tests/test_bad_input.py::test_read_only_output_folder is skipped as root (chmod does not stop root);
    # /proc refuses new files to everyone, so this runs on any Linux machine, as any user
    code, out, err = run_cli(capsys, "fit", curves[0], "--out", "/proc", *FAST_CLI)
    assert code == 2 and "cannot write into the output folder /proc" in err and "points; radius" not in out
