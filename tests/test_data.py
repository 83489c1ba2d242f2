"""ForceCurve validation and the plain-text loader."""

import numpy as np
import pytest

from bayes_ves import Cone
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.loading import load_curve
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import load_text, save_text
from bayes_ves.curves.units import parse_quantity


def _curve(**kw):
    d = np.linspace(-0.5e-6, 5e-6, 100)
    f = np.clip(d, 0, None) * 1e-3
    args = {"depth": d, "force": f}
    args.update(kw)
    return ForceCurve(**args)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"depth": np.r_[np.nan, np.linspace(0, 5e-6, 99)]}, "non-finite"),
        ({"force": np.r_[np.inf, np.zeros(99)]}, "non-finite"),
        ({"depth": np.linspace(0, 5e-6, 10), "force": np.zeros(10)}, "at least 20 points"),
        ({"depth": np.linspace(-0.5, 5, 100)}, "micrometres passed as metres"),
        ({"depth": np.linspace(-500, 5000, 100)}, "nanometres passed as metres"),
        ({"force": np.linspace(0, 20, 100)}, "nanonewtons passed as newtons"),
        ({"force": np.linspace(0, 4000, 100)}, "piconewtons passed as newtons"),
        ({"depth": np.linspace(-5e-6, 0, 100)}, "past the contact"),
        ({"force": np.zeros(50)}, "equal length"),
        ({"radius": -1e-6}, "radius"),
        ({"radius": 11.4}, "micrometres"),
    ],
)
def test_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        _curve(**kw)


def test_curve_is_read_only_and_records_steps():
    c = _curve(source="x")
    with pytest.raises(ValueError):
        c.depth[0] = 1.0
    cropped = c.crop(max_depth=2e-6)
    assert cropped.depth.max() <= 2e-6 < c.depth.max()
    assert "crop" in cropped.steps[-1] and cropped.source == "x"


@pytest.mark.parametrize(
    ("header", "scale_d", "scale_f"),
    [("depth [um], force [nN]", 1e-6, 1e-9), ("depth (nm)\tforce (pN)", 1e-9, 1e-12), ("depth_m force_N", 1, 1)],
)
def test_load_text_units_from_header(tmp_path, header, scale_d, scale_f):
    d = np.linspace(-0.5, 5, 50) / (scale_d / 1e-6)
    f = np.linspace(0, 3, 50) / (scale_f / 1e-9)
    sep = "\t" if "\t" in header else ("," if "," in header else " ")
    text = "# a comment\n" + header + "\n" + "\n".join(f"{a}{sep}{b}" for a, b in zip(d, f, strict=True))
    p = tmp_path / "c.txt"
    p.write_text(text)
    c = load_text(p)
    np.testing.assert_allclose(c.depth, d * scale_d, rtol=1e-12)
    np.testing.assert_allclose(c.force, f * scale_f, rtol=1e-12)
    assert "header" in c.steps[0]


def test_load_text_flags_and_assumed_si(tmp_path):
    p = tmp_path / "c.csv"
    d = np.linspace(-0.5, 5, 40)
    p.write_text("\n".join(f"{a},{a * 2}" for a in d))
    with pytest.raises(ValueError, match="micrometres passed as metres"):
        load_text(p)
    c = load_text(p, depth_unit="um", force_unit="nN")
    np.testing.assert_allclose(c.depth, d * 1e-6)
    assert "um (given)" in c.steps[0]
    with pytest.raises(ValueError, match="not a length unit"):
        load_text(p, depth_unit="nN")


def test_load_text_errors(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("depth [um],force [nN]\n1,2\nthree,4\n")
    with pytest.raises(ValueError, match="line 3"):
        load_text(p)
    (tmp_path / "empty.csv").write_text("# nothing\n")
    with pytest.raises(ValueError, match="no data"):
        load_text(tmp_path / "empty.csv")
    with pytest.raises(ValueError, match="does not exist"):
        load_curve(tmp_path / "missing.csv")


def test_save_and_load_round_trip(tmp_path):
    c = simulate_curve(T0=5e-4, K_A=0.05, radius=9e-6, n_points=200, rng=3, radius_sd=0.3e-6)
    p = save_text(c, tmp_path / "sim.csv")
    back = load_curve(p)
    np.testing.assert_array_equal(back.depth, c.depth)
    np.testing.assert_array_equal(back.force, c.force)
    assert back.radius == c.radius and back.radius_sd == c.radius_sd
    assert back.indenter == Cone(18) and back.truth == c.truth


def test_parse_quantity():
    assert parse_quantity("11.4um", "length") == pytest.approx(11.4e-6)
    assert parse_quantity("250 nm", "length") == pytest.approx(2.5e-7)
    assert parse_quantity("20pN", "force") == pytest.approx(2e-11)
    assert parse_quantity("0.76mN/m", "tension") == pytest.approx(7.6e-4)
    assert parse_quantity("1e-5", "length") == 1e-5
    with pytest.raises(ValueError, match="unknown length unit"):
        parse_quantity("3 furlongs", "length")
    with pytest.raises(ValueError, match="not a force"):
        parse_quantity("abc", "force")
