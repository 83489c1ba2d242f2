"""The bayes-ves command: help, simulate, fit, demo."""

import subprocess
import sys

import numpy as np
import pytest

from bayes_ves.cli import main
from bayes_ves.data import load_text
from bayes_ves.demo import DEMO_FILE, demo_curve, make_demo_curve
from bayes_ves.results import load_result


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
    bundled, fresh = demo_curve(), make_demo_curve()
    np.testing.assert_array_equal(bundled.depth, fresh.depth)
    np.testing.assert_array_equal(bundled.force, fresh.force)
    assert bundled.truth == fresh.truth and DEMO_FILE.endswith(".csv")


def test_demo_writes_report(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "Fig. 4" in out and "posterior mean" in out
    assert (tmp_path / "demo" / "demo.nc").exists() and (tmp_path / "demo" / "demo_fit.png").exists()


def test_pool_command(tmp_path, capsys):
    import warnings

    from bayes_ves import fit, simulate_curve
    from bayes_ves.sampling import ConvergenceWarning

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
    assert main(["pool", *files, "--groups", str(tmp_path / "groups.csv"), "--out", str(tmp_path / "pool")]) == 0
    out = capsys.readouterr().out
    assert "pooling 4 vesicles: bare 2, actin 2" in out and "actin - bare" in out and "P(> 0)" in out
    for name in ("pooled.nc", "pooled_summary.txt", "forest_K_A.png", "forest_T0.png", "difference_K_A.png"):
        assert (tmp_path / "pool" / name).exists(), name
    (tmp_path / "bad.csv").write_text("file,group\nv0.nc,bare\n")
    assert main(["pool", *files, "--groups", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "p2")]) == 2
    assert "has no row" in capsys.readouterr().err
