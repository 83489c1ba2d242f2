"""Noise models, model checks and model comparison (tension vs Hertz)."""

import math

import numpy as np
import pytest
from scipy import stats

from bayes_ves import Cone, ForceCurve
from bayes_ves.cli import main
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.checks import in_band, lag1, runs_test
from bayes_ves.results.compare import compare

from support import quiet_fit


def _fit(curve, **kw):
    return quiet_fit(curve, **{"max_steps": 5000, **kw})     # bounded time; fits here take ~2-4k steps


def _ar1_coverage(n, n_points, seed):
    """Curves with AR(1) noise (rho = 0.9): the white model's 90 % intervals of K_A miss the truth
    far too often; the AR(1) model's cover at the nominal rate (99 % binomial bounds)."""
    rng = np.random.default_rng(seed)
    hits = {"gaussian": 0, "ar1": 0}
    rhos = []
    for i in range(n):
        KA = 10 ** rng.uniform(-1.7, -1.0)
        c = simulate_curve(T0=10 ** rng.uniform(-3.5, -3.0), K_A=KA, radius=rng.uniform(9e-6, 13e-6),
                           n_points=n_points, max_depth_m=5e-6, noise_sd=40e-12, ar1_rho=0.9,
                           d0=rng.uniform(-1e-7, 1e-7), rng=rng)
        for noise in hits:
            r = _fit(c, seed=i, noise=noise)
            row = r.summary.loc["K_A"]
            hits[noise] += int(row["q05"] <= KA <= row["q95"])
            if noise == "ar1":
                rhos.append(r.summary.loc["rho", "mean"])
                assert not r.diagnostics["checks"]["structured"]
            else:
                assert r.diagnostics["checks"]["structured"]          # the white fit's checks flag it
                assert any("noise='ar1'" in w for w in r.warnings)
    lo, hi = stats.binom.interval(0.99, n, 0.9)
    print(f"AR(1) coverage of K_A: {hits} of {n} (99 % band {lo:.0f}-{hi:.0f})")
    assert lo <= hits["ar1"] <= hi, hits
    assert hits["gaussian"] <= hits["ar1"] - 3, hits
    assert np.mean(rhos) == pytest.approx(0.9, abs=0.05)


def test_ar1_coverage_reduced():
    _ar1_coverage(10, 400, seed=21)


@pytest.mark.slow
def test_ar1_coverage_full():
    _ar1_coverage(40, 1000, seed=22)


def test_ar1_on_white_noise_finds_no_correlation():
    for seed in (1, 2):
        c = simulate_curve(T0=6e-4, K_A=0.05, radius=10e-6, n_points=600, rng=seed)
        r = _fit(c, seed=seed, noise="ar1")
        row = r.summary.loc["rho"]
        assert row["q05"] <= 0.0 <= row["q95"], row.to_dict()
        w = _fit(c, seed=seed)
        assert not w.diagnostics["checks"]["structured"]            # quiet on white residuals
        assert 0.8 <= w.diagnostics["checks"]["coverage"] <= 0.97


def _hertz_curve(E, rng, n=600):
    depth = np.linspace(-0.5e-6, 5e-6, n)
    pre = 2 / math.pi / (1 - 0.25) * math.tan(math.radians(18))
    force = pre * E * np.clip(depth - 5e-8, 0, None) ** 2 + rng.normal(0, 20e-12, n)
    return ForceCurve(depth=depth, force=force, radius=10e-6, indenter=Cone(18), source="hertz")


def test_loo_prefers_the_true_force_model(tmp_path, capsys):
    rng = np.random.default_rng(3)
    tension = simulate_curve(T0=7e-4, K_A=0.04, radius=10e-6, n_points=600, rng=rng)
    hertz = _hertz_curve(400.0, rng)
    for curve, truth in ((tension, "tension"), (hertz, "hertz")):
        # white noise, as simulated (with the default Gaussian process the wrong model's misfit is partly taken
        # up by the process: hertz data fitted by the tension model, elpd_diff 31.8 at 3.8 dse)
        fits = {m: _fit(curve, seed=1, model=m, noise="gaussian") for m in ("tension", "hertz")}
        table = compare(fits)
        assert table.index[0] == truth, table
        other = next(m for m in fits if m != truth)
        assert abs(table.loc[other, "elpd_diff"]) > 4 * table.loc[other, "dse"]
    # the command line
    a = _fit(hertz, seed=2, model="hertz").to_netcdf(tmp_path / "h.nc")
    b = _fit(hertz, seed=2).to_netcdf(tmp_path / "t.nc")
    assert main(["compare", str(a), str(b)]) == 0
    assert "preferred: h (hertz/gp)" in capsys.readouterr().out            # the default noise model
    with pytest.raises(ValueError, match="same curve"):
        compare([load(a), _fit(tension, seed=3, max_steps=600)])


def load(path):
    from bayes_ves.results.result import load_result

    return load_result(path)


def test_check_statistics():
    rng = np.random.default_rng(0)
    white = rng.standard_normal(2000)
    assert abs(lag1(white)) < 0.1 and runs_test(white)[1] > 0.01
    ar = np.zeros(2000)
    for i in range(1, 2000):
        ar[i] = 0.9 * ar[i - 1] + rng.standard_normal()
    assert lag1(ar) > 0.8 and runs_test(ar)[1] < 1e-10


@pytest.mark.parametrize("n_rep", [2, 7, 200, 201])
def test_in_band_is_the_quantile_band(n_rep):
    """The coverage check's counting decides each point as ``quantile(lo) <= y <= quantile(hi)`` does, ties
    with replicates (rounded values) and points on an interpolated quantile included."""
    rng = np.random.default_rng(n_rep)
    for rounded in (False, True):
        rep, y = rng.standard_normal((n_rep, 3000)), 1.3 * rng.standard_normal(3000)
        if rounded:
            rep, y = np.round(rep, 1), np.round(y, 1)
        lo, hi = np.quantile(rep, [0.5 - 0.45, 0.5 + 0.45], axis=0)
        assert np.array_equal(in_band(rep, y), (y >= lo) & (y <= hi))
    lo = np.quantile(rep, 0.05, axis=0)
    assert in_band(rep, lo).all()                     # a point on its own lower quantile is inside
    rep[0, :5], y[5], rep[1, 6] = np.nan, np.nan, np.inf          # NaN and inf as np.quantile has them
    with np.errstate(invalid="ignore"):
        lo, hi = np.quantile(rep, [0.5 - 0.45, 0.5 + 0.45], axis=0)
        assert np.array_equal(in_band(rep, y), (y >= lo) & (y <= hi))


def test_ar1_noise_draws_are_the_process_and_compiled_equals_numpy():
    """AR(1) replicated noise: the compiled filter gives the numpy recursion's numbers exactly, and the draws
    have the process's marginal sd and lag-one correlation (one rho per row)."""
    from bayes_ves import compiled
    from bayes_ves.noise.ar1 import AR1Noise

    depth = np.linspace(-1e-6, 3e-6, 4000)
    nm = AR1Noise(depth)
    v = {"sigma": np.array([2e-11, 5e-11, 1e-11]), "rho": np.array([0.0, 0.6, 0.95])}
    a = nm.draw(v, 3, np.random.default_rng(3))
    with compiled.disabled():
        b = nm.draw(v, 3, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    big = {k: np.repeat(x, 40) for k, x in v.items()}
    e = nm.draw(big, 120, np.random.default_rng(4)).reshape(3, 40, -1)
    for w in range(3):
        sd = e[w].std(axis=1).mean()
        assert sd == pytest.approx(v["sigma"][w], rel=0.05 if w < 2 else 0.15)
        r1 = np.mean([lag1(x) for x in e[w]])
        assert r1 == pytest.approx(v["rho"][w], abs=0.02 if w < 2 else 0.03)
