"""The examples run headless, as scripts, and write what they promise.

Each example is also a page of the documentation's gallery (sphinx-gallery runs it at
build time); here it runs with small sizes.  The instrument-file examples run on the file
bundled with the package; the force-map example needs ../shared/data/afm and says so
without it.
"""

import csv
import runpy
import sys
from pathlib import Path

import pytest

from support import AFM_DATA, needs_afm_data

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(autouse=True)
def _headless():
    import matplotlib

    matplotlib.use("Agg")
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def run(monkeypatch, name, *args):
    monkeypatch.setattr(sys, "argv", [name, *map(str, args)])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")


def test_every_example_is_tested():
    """A new example gets a test here (and a place in docs/_ext/gallery_args.ORDER)."""
    tested = {"forward_model.py", "fit_one_curve.py", "instrument_file.py", "real_curves.py", "noise_models.py",
              "tension_vs_hertz.py", "force_map.py", "bare_vs_actin.py", "write_report.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_forward_model_example(tmp_path, monkeypatch):
    out = tmp_path / "fig2.png"
    run(monkeypatch, "forward_model.py", "--out", out)
    assert out.stat().st_size > 50_000
    from matplotlib.image import imread

    img = imread(out)
    assert img.shape[0] > 600 and img.shape[1] > 1000


def test_fit_one_curve_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "fit_one_curve.py", "--out", tmp_path)
    text = capsys.readouterr().out
    assert "converged: True" in text and "amplitudes: integrated" in text
    assert (tmp_path / "fig4.nc").exists()
    for name in ("fit", "corner", "trace"):
        assert (tmp_path / f"fig4_{name}.png").stat().st_size > 20_000


def test_instrument_file_example(tmp_path, monkeypatch, capsys):
    """Runs on the instrument file bundled with the package: a user with only the repository has it."""
    pytest.importorskip("afmformats")
    monkeypatch.setenv("BAYES_VES_AFM_DATA", str(tmp_path / "absent"))
    run(monkeypatch, "instrument_file.py", "--out", tmp_path)
    text = capsys.readouterr().out
    assert "tip position = height - force/k" in text and "binned" in text
    assert (tmp_path / "preprocessing_steps.png").stat().st_size > 20_000
    assert (tmp_path / "crop_and_bin.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", ["force_map.py"])
def test_examples_without_the_data_say_so(name, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BAYES_VES_AFM_DATA", str(tmp_path / "absent"))
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, name, "--out", tmp_path)
    assert stop.value.code == 0 and "skipped:" in capsys.readouterr().out
    assert not any(tmp_path.iterdir())


def test_real_curves_example(tmp_path, monkeypatch, capsys):
    """With the bundled file alone (as a user has it), and with the shared files where they are."""
    pytest.importorskip("afmformats")
    run(monkeypatch, "real_curves.py", "--out", tmp_path, "--points", 300)
    text = capsys.readouterr().out
    if AFM_DATA.is_dir():
        assert "refused:" in text and "lacks spring constant" in text        # inspect: a file without calibration
    else:
        assert "the bundled file and 0 more JPK file(s)" in text
    assert "'K_A': 'on_bound'" in text                                       # the real cell curve: K_A flagged
    assert "structured: True" in text and "the residuals are structured" in text   # the white-noise fit's checks
    assert "(one-step-ahead predictive)" in text                              # the GP fit's checks
    assert (tmp_path / "white.nc").exists() and (tmp_path / "gp.nc").exists()
    for name in ("files", "white_fit", "gp_fit", "intervals"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_noise_models_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "noise_models.py", "--out", tmp_path, "--points", 400)
    text = capsys.readouterr().out
    assert "the residuals are structured" in text
    assert "rank" in text and "elpd" in text and "conditional terms" in text
    assert {p.name for p in tmp_path.glob("wavy_*.nc")} == {"wavy_gaussian.nc", "wavy_ar1.nc", "wavy_gp.nc"}


def test_tension_vs_hertz_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "tension_vs_hertz.py", "--out", tmp_path, "--points", 300)
    text = capsys.readouterr().out
    assert "preferred: tension" in text
    assert len(list(tmp_path.glob("*.nc"))) == 4 and (tmp_path / "residuals.png").exists()


@needs_afm_data
def test_force_map_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "force_map.py", "--out", tmp_path, "--points", 400, "--jobs", 2)
    text = capsys.readouterr().out
    with open(tmp_path / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(r["status"].startswith("done") for r in rows)
    assert "'done (up to date)'" in text                                      # the rerun skipped every curve
    assert (tmp_path / "maps.png").stat().st_size > 10_000


def test_write_report_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "write_report.py", "--out", tmp_path, "--points", 200)
    text = capsys.readouterr().out
    page = tmp_path / "study" / "report.html"
    assert page.stat().st_size > 100_000 and "data:image/png;base64" in page.read_text(encoding="utf-8")
    assert "screenshot:" in text or "chromium is not installed" in text


def test_bare_vs_actin_example(tmp_path, monkeypatch, capsys):
    out = tmp_path / "ba"
    run(monkeypatch, "bare_vs_actin.py", "--out", out, "--points", 300, "--draws", 300)
    text = capsys.readouterr().out
    assert "K_A  actin - bare" in text and "P(> 0)" in text
    assert (out / "bare_vs_actin.png").stat().st_size > 30_000 and (out / "bare_vs_actin.nc").exists()
