"""The examples run headless, as scripts, and write what they promise.

Each example is also a page of the documentation's gallery (sphinx-gallery runs it at
build time); here it runs with small sizes.  Examples that read the real instrument
files of ../shared/data/afm are skipped when that folder is absent.
"""

import csv
import os
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DATA = Path(os.environ.get("BAYES_VES_AFM_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "afm"))
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"the real AFM files are absent ({DATA}: the shared "
                                "afmformats test data beside the repository, or BAYES_VES_AFM_DATA)")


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
              "tension_vs_hertz.py", "force_map.py", "bare_vs_actin.py"}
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


@needs_data
def test_instrument_file_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "instrument_file.py", "--out", tmp_path)
    text = capsys.readouterr().out
    assert "tip position = height - force/k" in text and "binned" in text
    assert (tmp_path / "preprocessing_steps.png").stat().st_size > 20_000
    assert (tmp_path / "crop_and_bin.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", ["instrument_file.py", "real_curves.py", "force_map.py"])
def test_examples_without_the_data_say_so(name, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BAYES_VES_AFM_DATA", str(tmp_path / "absent"))
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, name, "--out", tmp_path)
    assert stop.value.code == 0 and "skipped:" in capsys.readouterr().out
    assert not any(tmp_path.iterdir())


@needs_data
def test_real_curves_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "real_curves.py", "--out", tmp_path, "--points", 300)
    text = capsys.readouterr().out
    assert "refused:" in text and "lacks spring constant" in text            # inspect: a file without calibration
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


@needs_data
def test_force_map_example(tmp_path, monkeypatch, capsys):
    run(monkeypatch, "force_map.py", "--out", tmp_path, "--points", 400, "--jobs", 2)
    text = capsys.readouterr().out
    with open(tmp_path / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(r["status"].startswith("done") for r in rows)
    assert "'done (up to date)'" in text                                      # the rerun skipped every curve
    assert (tmp_path / "maps.png").stat().st_size > 10_000


def test_bare_vs_actin_example(tmp_path, monkeypatch, capsys):
    out = tmp_path / "ba"
    run(monkeypatch, "bare_vs_actin.py", "--out", out, "--points", 300, "--draws", 300)
    text = capsys.readouterr().out
    assert "K_A  actin - bare" in text and "P(> 0)" in text
    assert (out / "bare_vs_actin.png").stat().st_size > 30_000 and (out / "bare_vs_actin.nc").exists()
