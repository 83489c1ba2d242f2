"""Bayesian fits of simulated curves: recovery, reproducibility, the result, its file."""

import json
import warnings

import numpy as np
import pytest

from bayes_ves import Cone, fit
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.quadrature import QUANTILE_MCSE_MAX
from bayes_ves.inference.sampling import ConvergenceWarning
from bayes_ves.noise import DEFAULT_NOISE, NOISE_MODELS
from bayes_ves.results.result import load_result

# docs/theory.rst / issue 4: the paper's Fig. 4 (bare GUV) and Fig. 5 (actin shell) parameters,
# theta = 18°, 2000 points to about 6 µm, 20 pN noise, contact offset unknown within ±200 nm.
# A 90 % interval misses the truth one time in ten per parameter: these seeds are fixed,
# and how often the intervals cover is measured by tests/test_calibration.py.
CASES = {
    "fig4": {"T0": 0.76e-3, "K_A": 0.026, "radius": 11.4e-6, "d0": 140e-9, "seed": 13},
    "fig5": {"T0": 0.53e-3, "K_A": 0.434, "radius": 10.25e-6, "d0": -170e-9, "seed": 12},
}


@pytest.fixture(scope="module", params=sorted(CASES))
def recovered(request):
    p = CASES[request.param]
    curve = simulate_curve(T0=p["T0"], K_A=p["K_A"], radius=p["radius"], indenter=Cone(18), n_points=2000,
                           max_depth_m=6e-6, noise_sd=20e-12, d0=p["d0"], rng=p["seed"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        result = fit(curve, seed=p["seed"])
    return request.param, curve, result


def test_truth_inside_90_percent_interval(recovered):
    name, curve, r = recovered
    for par in ("T0", "K_A", "d0", "sigma"):
        row = r.summary.loc[par]
        assert row["q05"] <= curve.truth[par] <= row["q95"], f"{name}: {par} truth {curve.truth[par]} not in " \
                                                            f"[{row['q05']}, {row['q95']}]"
    assert (r.summary["r_hat"] <= 1.01).all()
    assert r.diagnostics["converged"]
    if r.diagnostics["method"]["method"] == "emcee":
        assert r.diagnostics["n_steps"] >= 50 * max(r.diagnostics["tau"].values())
    elif r.diagnostics["method"]["method"] == "grid":     # the deterministic paths: their own error estimates
        assert r.diagnostics["method"]["quantile_error_sd"] < 0.01
    else:
        assert r.diagnostics["method"]["quantile_mcse_sd"]["worst"] <= QUANTILE_MCSE_MAX
    if name == "fig4":
        assert r.summary.loc["K_A", "sd"] <= 0.1 * 0.026


def test_result_contents(recovered):
    _, curve, r = recovered
    dt = r.datatree
    for group in ("posterior", "sample_stats", "log_likelihood", "posterior_predictive", "observed_data",
                  "constant_data"):
        assert group in dt.children, group
    post = dt["posterior"]
    # the force model's, the default noise model's (white + Gaussian process) and the baseline's
    assert set(post.data_vars) == {"T0", "K_A", "d0", "baseline", "tilt", *NOISE_MODELS[DEFAULT_NOISE].parameters}
    assert r.settings["noise"] == DEFAULT_NOISE == "gp"
    assert post["T0"].dims == ("chain", "draw")
    assert dt["log_likelihood"]["force"].shape[:2] == post["T0"].shape
    np.testing.assert_array_equal(dt["observed_data"]["force"].values, curve.force)
    np.testing.assert_array_equal(dt["constant_data"]["depth"].values, curve.depth)
    priors = json.loads(dt.attrs["priors"])
    assert priors["T0"] == {"kind": "LogUniform", "lo": 1e-6, "hi": 0.1}
    s = r.summary
    assert list(s.columns) == ["mean", "sd", "median", "q05", "q95", "map", "ess_bulk", "ess_tail", "r_hat", "unit"]
    assert s.loc["T0", "unit"] == "N/m" and s.loc["d0", "unit"] == "m"
    # the MAP inside the 90 % interval where the data determine the parameter; piled on a prior bound (the GP's
    # amplitude on a clean curve) the mode lies at the bound, below the interval, as the best point found does
    status = {n: r.diagnostics["identifiability"].get(n, {}).get("status", "ok") for n in s.index}
    inner = [n for n in s.index if status[n] == "ok"]
    assert {"T0", "K_A", "d0", "sigma"} <= set(inner)
    assert (s.loc[inner, "q05"] < s.loc[inner, "map"]).all() and (s.loc[inner, "map"] < s.loc[inner, "q95"]).all()
    for n in s.index:
        if status[n] == "on_bound":
            bound = r.diagnostics["identifiability"][n]["bound"]
            assert s.loc[n, "map"] < s.loc[n, "q95"] if bound == "lower" else s.loc[n, "map"] > s.loc[n, "q05"]
    assert "T0" in r.format_summary() and "mN/m" in r.format_summary()


def test_summary_is_arviz_summary_of_the_draws(recovered):
    """The summary table (computed with arviz-stats' array functions, without xarray) holds the numbers of
    arviz_stats.summary of the same draws: for the deterministic path every stored draw is summarised."""
    import arviz_base as azb
    import arviz_stats as azs

    _, _, r = recovered
    if r.diagnostics["method"]["method"] == "emcee":
        pytest.skip("emcee summarises the chain before the stored draws are thinned")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = azs.summary(azb.from_dict({"posterior": r.draws()}), ci_prob=0.9, ci_kind="eti", round_to="none")
    assert r.summary.index.is_unique and set(r.summary.index) == set(ref.index)    # the baseline in the one pass
    s = r.summary.loc[ref.index]
    for ours, theirs in (("mean", "mean"), ("sd", "sd"), ("q05", "eti90_lb"), ("q95", "eti90_ub"),
                         ("ess_bulk", "ess_bulk"), ("ess_tail", "ess_tail"), ("r_hat", "r_hat")):
        np.testing.assert_allclose(s[ours].to_numpy(float), ref[theirs].to_numpy(float), rtol=1e-9, err_msg=ours)


def test_netcdf_round_trip(recovered, tmp_path):
    _, curve, r = recovered
    path = r.to_netcdf(tmp_path / "sub" / "r.nc")
    assert not list((tmp_path / "sub").glob(".*tmp"))        # no temporary left behind
    back = load_result(path)
    np.testing.assert_array_equal(back.samples("K_A"), r.samples("K_A"))
    assert back.summary.equals(r.summary)
    assert back.diagnostics == json.loads(json.dumps(r.diagnostics))
    assert back.priors == r.priors
    np.testing.assert_array_equal(back.curve.force, curve.force)


def test_reproducible_from_seed():
    curve = simulate_curve(T0=3e-4, K_A=0.05, radius=9e-6, n_points=300, rng=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a = fit(curve, seed=42, max_steps=600)
        b = fit(curve, seed=42, max_steps=600)
        c = fit(curve, seed=43, max_steps=600)
    np.testing.assert_array_equal(a.samples("T0"), b.samples("T0"))
    assert not np.array_equal(a.samples("T0"), c.samples("T0"))
    assert a.settings["seed"] == 42


def test_step_cap_warns():
    curve = simulate_curve(T0=3e-4, K_A=0.05, radius=9e-6, n_points=200, rng=6)
    with pytest.warns(ConvergenceWarning, match="not converged"):
        r = fit(curve, seed=1, max_steps=200, method="emcee")
    assert not r.diagnostics["converged"]
    assert any("not converged" in w for w in r.warnings)


def test_lysis_warning():
    # a soft vesicle pushed deep: the strain at the deepest point passes typical lysis strains
    curve = simulate_curve(T0=1e-4, K_A=0.1, radius=5e-6, n_points=300, max_depth_m=5e-6, rng=7)
    with pytest.warns(ConvergenceWarning, match="lysis"):
        fit(curve, seed=2, max_steps=2000)


def test_a_pre_stress_above_lysis_tension_is_warned():
    """A curve as stiff as a cell's (T0 = 30 mN/m, a tight interval) was reported without a word (trial 2); a
    vesicle's pre-stress is not."""
    stiff = simulate_curve(T0=30e-3, K_A=0.1, radius=10e-6, n_points=300, max_depth_m=1.5e-6, noise_sd=50e-12,
                           rng=3)
    with pytest.warns(ConvergenceWarning, match=r"T0's 90 % interval \[\d.*mN/m lies above the tension at which "
                                                r"lipid bilayers lyse"):
        r = fit(stiff, seed=1, noise="gaussian")
    assert r.summary.loc["T0", "q05"] > 10e-3
    from bayes_ves._display import curve_flags

    flags = curve_flags(r)                    # the report's and the notebook's: a bad flag, not a note
    assert flags[0].severity == "bad" and any(f.label == "T0 above lysis tension" for f in flags)
    assert not any(f.severity == "note" and "lyse" in f.detail for f in flags)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        soft = fit(simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=300, rng=3), seed=1,
                   noise="gaussian")
    assert not any("lyse" in w for w in soft.warnings)


def test_unmeasured_radius_and_half_angle_prior():
    curve = simulate_curve(T0=5e-4, K_A=0.1, radius=8e-6, n_points=400, rng=8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = fit(curve, radius=None, seed=3, max_steps=3000)
    assert "radius" in r.summary.index
    assert 2e-6 <= r.summary.loc["radius", "q05"] < r.summary.loc["radius", "q95"] <= 50e-6
    assert r.priors.radius.to_dict() == {"kind": "LogUniform", "lo": 2e-6, "hi": 5e-5}


def test_bad_input():
    curve = simulate_curve(T0=5e-4, K_A=0.1, radius=8e-6, n_points=100, rng=9)
    bare = curve.__class__(depth=curve.depth, force=curve.force)
    with pytest.raises(ValueError, match="radius=None"):
        fit(bare)
    with pytest.raises(ValueError, match="nwalkers"):
        fit(curve, nwalkers=6)
    with pytest.raises(ValueError, match="metres"):
        fit(curve, radius=11.4)
    with pytest.raises(ValueError, match="ForceCurve"):
        fit(np.zeros((2, 10)))
    with pytest.raises(ValueError, match="noise"):
        fit(curve, noise="pink")
