"""The examples run headless and write what they promise."""

import runpy
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_forward_model_example(tmp_path, monkeypatch):
    out = tmp_path / "fig2.png"
    monkeypatch.setattr(sys, "argv", ["forward_model.py", "--out", str(out)])
    runpy.run_path(str(EXAMPLES / "forward_model.py"), run_name="__main__")
    assert out.stat().st_size > 50_000
    from matplotlib.image import imread

    img = imread(out)
    assert img.shape[0] > 600 and img.shape[1] > 1000


def test_bare_vs_actin_example(tmp_path, monkeypatch, capsys):
    out = tmp_path / "ba"
    monkeypatch.setattr(sys, "argv", ["bare_vs_actin.py", "--out", str(out), "--points", "300"])
    runpy.run_path(str(EXAMPLES / "bare_vs_actin.py"), run_name="__main__")
    text = capsys.readouterr().out
    assert "K_A  actin - bare" in text and "P(> 0)" in text
    assert (out / "bare_vs_actin.png").stat().st_size > 30_000 and (out / "bare_vs_actin.nc").exists()
