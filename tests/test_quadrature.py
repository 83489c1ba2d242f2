"""The deterministic posterior path (bayes_ves.inference.quadrature): the analytic integral over the noise scale,
the grid's own error estimate, agreement with emcee on the same target, and the auto fallback."""

import math
import warnings

import numpy as np
import pytest
from scipy import stats

from bayes_ves import FlatPlate, Sphere, fit, load_result
from bayes_ves.curves.simulate import simulate_curve, simulate_real_like
from bayes_ves.errors import BadValueError, ComputationError
from bayes_ves.inference import cells, marginal, quadrature
from bayes_ves.inference.config import ModelSpec, SamplerSettings
from bayes_ves.inference.sampling import posterior_for
from bayes_ves.inference.start import initial_estimate
from bayes_ves.results.result import method_lines
from bayes_ves.results.states import Amplitudes, PosteriorPath

from support import AFM_DATA, needs_afm_data


@pytest.fixture(scope="module")
def curve():
    return simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=1500, max_depth_m=6e-6,
                          noise_sd=20e-12, d0=120e-9, rng=2015)


def _posteriors(curve, noise="gaussian"):
    lpost = posterior_for(curve, ModelSpec(noise=noise))
    mpost = marginal.MarginalPosterior(lpost)
    return lpost, mpost, initial_estimate(lpost, polish=False)


def test_scale_integral_matches_numerical_integration(curve):
    """log p(phi | y) with sigma integrated analytically (truncated inverse gamma) differs between two
    contact offsets by what a brute-force integral over log10 sigma of the sigma-conditional marginal
    posterior gives (the baseline's and tilt's wide normal priors enter both, exactly or by their
    density at the conditional mean: negligibly different here)."""
    _, mpost, start = _posteriors(curve)
    sm = quadrature.ScaleMarginal(mpost)
    assert sm.names == ["d0"]
    d0s = np.array([start["d0"] - 5e-9, start["d0"] + 8e-9])
    lp_analytic, _ = sm.evaluate(d0s[:, None])
    grid = np.linspace(math.log10(5e-12), math.log10(8e-11), 4001)
    brute = []
    for d0 in d0s:
        rows = np.column_stack([np.full(grid.size, d0), grid])
        lp = mpost(rows)
        top = lp.max()
        brute.append(top + math.log(np.trapezoid(np.exp(lp - top), grid)))
    assert np.all(np.isfinite(lp_analytic))
    assert (lp_analytic[1] - lp_analytic[0]) == pytest.approx(brute[1] - brute[0], abs=2e-3)


def test_scale_draws_follow_the_truncated_inverse_gamma(curve):
    """The drawn noise scale at one contact offset has the moments of s | phi, y computed on a grid."""
    _, mpost, start = _posteriors(curve)
    sm = quadrature.ScaleMarginal(mpost)
    z = np.full((20000, 1), start["d0"])
    _, aux = sm.evaluate(z[:1])
    aux = {k: np.repeat(a, 20000, axis=0) for k, a in aux.items()}
    v, _ = sm.draw(z, aux, np.random.default_rng(3))
    s = np.geomspace(5e-12, 8e-11, 20001)
    Q, m = aux["Q"][0], sm.m
    logp = -(m + 1) * np.log(s) - Q / (2 * s * s)
    w = np.exp(logp - logp.max())
    mean = np.trapezoid(w * s, s) / np.trapezoid(w, s)
    sd = math.sqrt(np.trapezoid(w * (s - mean) ** 2, s) / np.trapezoid(w, s))
    assert np.mean(v["sigma"]) == pytest.approx(mean, abs=4 * sd / math.sqrt(20000))
    assert np.std(v["sigma"]) == pytest.approx(sd, rel=0.05)


@pytest.mark.parametrize(("shape", "a", "b"), [(997.5, 0.0, np.inf),           # the prior far from the mass
                                              (997.5, 1000.0, 1040.0),          # cut on both sides
                                              (997.5, 1200.0, 1300.0),          # in the far tail: inverse CDF
                                              (3.0, 0.1, 0.5)])
def test_truncated_gamma_draws_are_the_truncated_distribution(shape, a, b):
    """The scale's draws (rejection, then the inverse CDF for the rows left) follow Gamma(shape) cut to [a, b]:
    a Kolmogorov-Smirnov test against its CDF, and no draw outside."""
    n = 20000
    u = quadrature._truncated_gamma(shape, np.full(n, a), np.full(n, b), np.random.default_rng(5))
    assert np.all((u >= a) & (u <= b))
    g = stats.gamma(shape)
    lo, hi = g.cdf(a), g.cdf(b)
    assert stats.kstest(u, lambda x: (g.cdf(x) - lo) / (hi - lo)).pvalue > 1e-3


def test_grid_posterior_agrees_with_emcee(curve):
    """Reduced check (the slow test below runs long chains on more curves): the 5/50/95 % quantiles of
    every parameter from the grid agree with an emcee run of the same target within 0.3 sd (both carry
    Monte Carlo error: ~1000 draws each)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        det = fit(curve, seed=1, method="quadrature", noise="gaussian")
        mc = fit(curve, seed=2, method="emcee", noise="gaussian")
    assert det.diagnostics["method"]["method"] == "grid"
    assert det.diagnostics["method"]["quantile_error_sd"] < quadrature.QUANTILE_TOL
    assert mc.diagnostics["method"]["method"] == "emcee"
    for name in ("T0", "K_A", "d0", "sigma", "baseline", "tilt"):
        a, b = det.samples(name).ravel(), mc.samples(name).ravel()
        sd = np.std(b)
        qa, qb = np.quantile(a, [0.05, 0.5, 0.95]), np.quantile(b, [0.05, 0.5, 0.95])
        assert np.all(np.abs(qa - qb) < 0.3 * sd), (name, (qa - qb) / sd)


def _assert_quantiles_agree(det, mc, sd_tol=0.3, p_tol=0.025):
    """The 5/50/95 % quantiles of every parameter of ``det`` within ``sd_tol`` sd of ``mc``'s - or, in a long
    tail, within ``p_tol`` in probability (``mc``'s CDF at ``det``'s quantile)."""
    for name in det.parameters:
        a, b = det.samples(name).ravel(), mc.samples(name).ravel()
        qa = np.quantile(a, [0.05, 0.5, 0.95])
        dq = (qa - np.quantile(b, [0.05, 0.5, 0.95])) / np.std(b)
        dp = np.array([np.mean(b <= x) for x in qa]) - [0.05, 0.5, 0.95]
        assert np.all((np.abs(dq) < sd_tol) | (np.abs(dp) < p_tol)), (name, dq, dp)


def test_gp_nested_laplace_agrees_with_emcee():
    """Reduced check for Gaussian-process noise (the slow test runs long chains): on a real-like curve the
    nested Laplace path and emcee agree on the 5/50/95 % quantiles of every parameter within 0.3 sd - or, in
    a long tail, within 0.025 in probability (emcee's CDF at the deterministic quantile) - and the summary
    states the path and its error estimate.

    The contact offset's upper tail on this curve is long (a thin tail out to 600 nm sets its sd, 210 nm): two
    long emcee runs (N >= 200 tau, seeds 2 and 7) put its 95 % quantile 0.47 sd apart, which is 0.006 in
    probability; the deterministic path's (seed 1) lies at the default emcee fit's 93.4 % and the long run's 94.1 %."""
    pytest.importorskip("celerite2")
    c = simulate_real_like(3, n_points=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        det = fit(c, noise="gp", seed=1)
        mc = fit(c, noise="gp", seed=2, method="emcee")
    d = det.diagnostics["method"]
    assert d["method"] == PosteriorPath.NESTED_LAPLACE, d.get("fallback")
    assert d["nested"]["parameter"] == "log10_gp_length" and d["quantile_mcse_sd"]["worst"] <= 0.15
    assert "nested Laplace over" in det.format_summary() and "Monte Carlo error" in det.format_summary()
    _assert_quantiles_agree(det, mc)
    lp_map, lp = _map_and_draws_lp(det)          # the MAP from the best proposals' conditional modes
    assert lp_map >= lp.max() - 1e-6


def test_gp_with_the_radius_unmeasured_is_nested_in_the_radius_logit():
    """The default GP with the radius not measured: the nested sampler takes the radius in the logit of its box
    (its conditional piled towards 50 um is a bump there; in log10 every node's Newton mode lay within one sd of
    the bound and the proposal was thin in the radius's tail), records that, and agrees with an emcee run of the
    same target - a check for gross errors only (0.6 sd, or 0.05 in probability in a long tail): single emcee runs
    of this target scatter too much for more.  Measured on one machine: runs of N >= 50 tau at seeds 5 and 9 put
    d0's 5 % quantile 0.51 and 0.56 sd (0.032 in probability) from the deterministic one, and seed 2 stopped at
    max_steps=60000 unconverged with T0's 5 % quantile 0.66 sd (0.030) away, after 20000 steps within 0.28 sd of
    it everywhere; on another machine seed 2 converged within 0.3 sd.  The emcee run is capped at 10000 steps (a
    minute here).  The slow test compares with runs of N >= 200 tau (0.1 sd)."""
    c = simulate_real_like(4, n_points=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        det = fit(c, seed=1, radius=None)
        mc = fit(c, seed=2, radius=None, method="emcee", tau_factor=50.0, max_draws=8000, max_steps=10000)
    d = det.diagnostics["method"]
    assert d["method"] == PosteriorPath.NESTED_LAPLACE, d.get("fallback")
    assert "log10_radius" in d["parameters"] and d["coordinates"]["logit"] == ["log10_radius"]
    assert "log10_radius in the logit of its prior box" in det.format_summary()      # said, not only recorded
    assert d["quantile_mcse_sd"]["worst"] <= quadrature.QUANTILE_MCSE_MAX
    _assert_quantiles_agree(det, mc, sd_tol=0.6, p_tol=0.05)


def test_a_fixed_gp_length_is_declined():
    """The nested sampler integrates over the Gaussian process's length; with the length fixed, the GP
    posterior would go to one Laplace approximation, which is not verified for it: declined, with the reason."""
    pytest.importorskip("celerite2")
    from bayes_ves.priors.distributions import Fixed

    c = simulate_real_like(3, n_points=600)
    lpost = posterior_for(c, ModelSpec(noise="gp"))
    lpost = posterior_for(c, ModelSpec(noise="gp", priors=lpost.priors.replace(gp_length=Fixed(5e-7))))
    with pytest.raises(quadrature.NotApplicable, match="gp_length is fixed"):
        quadrature.ScaleMarginal(marginal.MarginalPosterior(lpost))


def test_result_says_which_path_ran_and_survives_the_file(curve, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(curve, seed=4, noise="gaussian")   # the default method: auto
    d = r.diagnostics["method"]
    assert d["requested"] == "auto" and d["method"] == "grid"
    assert d["pareto_k"] <= quadrature.MAX_K
    assert r.samples("T0").size >= 1000
    text = r.format_summary()
    assert "deterministic posterior: grid over d0" in text and "halving the step" in text
    path = r.to_netcdf(tmp_path / "q.nc")
    back = load_result(path)
    assert "deterministic posterior" in back.format_summary()
    assert np.allclose(back.samples("K_A"), r.samples("K_A"), rtol=1e-12)


def test_auto_falls_back_to_emcee_and_says_why(curve):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(curve, seed=5, noise="student", max_steps=2000)
    d = r.diagnostics["method"]
    assert d["method"] == "emcee" and "cannot be integrated out" in d["fallback"]
    assert "emcee ran because the deterministic path did not apply" in r.format_summary()


@pytest.mark.parametrize("noise", ["gaussian", "gp"])
def test_a_fallback_is_the_emcee_fit_of_the_seed(curve, monkeypatch, noise):
    """When the deterministic path fails after drawing random numbers, the emcee fit that follows is the one
    method="emcee" gives for the same seed (the draws it used are not carried into the chain's start).  With a
    Gaussian process the deterministic path sees a start scan over the contact offset only (its own start
    searches the rest); emcee gets the whole scan, as with method="emcee"."""
    if noise == "gp":
        pytest.importorskip("celerite2")
        curve = simulate_real_like(5, n_points=400)
    seen = []

    def fails(mpost, starts, rng, **kw):
        seen.append(len(starts))
        rng.standard_normal(1000)
        return quadrature.Outcome(False, "forced to fail")

    monkeypatch.setattr(quadrature, "posterior", fails)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto = fit(curve, seed=7, max_steps=2000, noise=noise)
        mc = fit(curve, seed=7, method="emcee", max_steps=2000, noise=noise)
    assert auto.diagnostics["method"]["fallback"] == "forced to fail" and seen
    assert auto.diagnostics["start_scan"] == mc.diagnostics["start_scan"]
    if noise == "gp":
        assert mc.diagnostics["start_scan"]["nodes"] == [61, 25]      # the radius has a prior: scanned too
    assert np.allclose(auto.samples("T0"), mc.samples("T0"), rtol=1e-12)


def test_the_gp_deterministic_path_scans_the_contact_only():
    """The deterministic Gaussian-process fit's start scan covers the contact offset at the start's radius (61
    evaluations, not 61 x 25: the scan runs at a white-noise-like process, whose radius and contact basins the
    waves make; the nested sampler searches its own start)."""
    pytest.importorskip("celerite2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(simulate_real_like(3, n_points=600), seed=7, noise="gp")
    assert r.diagnostics["method"]["method"] == PosteriorPath.NESTED_LAPLACE
    assert r.diagnostics["start_scan"]["nodes"] == [61, 1]


def test_the_gp_on_a_clean_curve_gives_up_newton_early_where_the_ratio_is_flat(monkeypatch):
    """The default Gaussian process on a white-noise curve: its amplitude ratio's conditional is flat down to the
    prior's floor at every length, Newton's method finds no mode at the nodes, and each used to run 40 iterations
    twice (600-1000 evaluations each) before the simplex - 5 s of a 7 s fit.  After a node without a mode the next
    gets one short try (SECTION_RETRY_ITER, no frame) and the simplex; the fit stays deterministic and calibrated."""
    calls = []
    real = quadrature._newton

    def newton(sm, z0, max_iter=40, frame=None):
        b, why, ev = real(sm, z0, max_iter=max_iter, frame=frame)
        if isinstance(sm, quadrature._Section):
            calls.append((max_iter, frame is not None, b is not None))
        return b, why, ev

    monkeypatch.setattr(quadrature, "_newton", newton)
    c = simulate_curve(T0=2e-4, K_A=0.2, radius=10e-6, noise_sd=5e-12, rng=100, n_points=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, seed=1)                                            # the default noise model
    d = r.diagnostics["method"]
    assert d["method"] == PosteriorPath.NESTED_LAPLACE and d["nested"]["simplex_nodes"] >= 3, d["nested"]
    assert all(it <= quadrature.SECTION_MAX_ITER for it, _, _ in calls)
    short = [c for c in calls if c[0] == quadrature.SECTION_RETRY_ITER]
    assert short and not any(framed for _, framed, _ in short)       # the short tries: from the coordinate steps
    # most nodes without a mode had only the short try (before: two full runs each)
    assert sum(1 for it, _, ok in calls if it == quadrature.SECTION_MAX_ITER and not ok) < len(short)
    for name in ("T0", "K_A"):
        assert r.summary.loc[name, "q05"] <= c.truth[name] <= r.summary.loc[name, "q95"]


def test_normal_factor_survives_a_schur_complement_rounded_below_zero():
    """The others' covariance given the exact amplitude, a Schur complement, can come out with an eigenvalue of
    -1e-30 by cancellation where T0 is correlated with K_A near 1: Cholesky raised LinAlgError mid-fit (a real
    force-map curve under the default GP).  The factor then comes from the eigenvalues floored at zero."""
    good = np.array([[[4.0, 1.0], [1.0, 2.0]]])
    L = quadrature._normal_factor(good)
    assert np.allclose(L, np.linalg.cholesky(good))                     # Cholesky where it works: same draws
    v = np.array([1.0, 1.0]) / np.sqrt(2.0)
    bad = np.stack([np.outer(v, v) - 1e-30 * np.eye(2), good[0]])       # rank one, rounded below zero
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(bad)
    L = quadrature._normal_factor(bad)
    assert np.all(np.isfinite(L))
    assert np.allclose(L @ np.swapaxes(L, 1, 2), bad, atol=1e-12)


@needs_afm_data
def test_a_force_map_curve_whose_conditional_covariance_rounds_below_zero_is_fitted():
    """The curve and seed on which fit_many's force-map example failed with 'Matrix is not positive definite'."""
    from bayes_ves import load_curve
    from bayes_ves.curves.preprocess import Preprocessing

    c = load_curve(AFM_DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map", settings=Preprocessing(n_points=400))[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, seed=5, radius=10e-6, max_steps=3000)
    assert r.flags.get("K_A") == "on_bound" and r.samples("K_A").size >= 500


def test_quadrature_refuses_what_it_cannot_do(curve):
    with pytest.raises(ComputationError, match="method='quadrature' does not apply"):
        fit(curve, seed=5, noise="student", method="quadrature")


def test_reproducible_from_the_seed(curve):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = fit(curve, seed=9), fit(curve, seed=9)
    assert np.allclose(a.samples("T0"), b.samples("T0"), rtol=1e-12)


def test_two_dimensional_grid_converges_on_a_real_like_curve():
    """d0 x radius (measured to 10 %) on a dense wavy curve: the grid converges to its 1 % rule within three
    halvings.  d0 lies along the first whitened axis, where a normal per cell erred by O(step) in its
    quantiles (0.09 sd at step 1/2, 0.045 at 1/4: the grid never converged and the profile sampler or
    emcee ran instead); the cells' exact CDFs there converge at once."""
    c = simulate_real_like(3001)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, seed=0, method="quadrature", noise="gaussian")
    d = r.diagnostics["method"]
    assert d["method"] == "grid" and d["parameters"] == ["d0", "log10_radius"], d
    assert d["quantile_error_sd"] < quadrature.QUANTILE_TOL
    assert [h["step"] for h in d["grid"]][-1] >= 0.25
    assert d["evaluations"] < 5000


def test_a_grid_that_cannot_converge_stops_before_its_last_halving(monkeypatch):
    """d0 x rho of an AR(1) curve (the whitened grid tried, as AR(1) does not by default: it takes the contact
    grid, bayes_ves.inference.contact_grid): the quantiles move 0.05-0.10 sd
    at step 1/2 and still 0.04 at 1/4 (limit 0.01), every time.  The step-1/4 grid (four times the cells) is
    skipped once the change at 1/2 exceeds GRID_GAIN x the limit, the record says why, and the posterior is the
    one the full grid's failure led to (the grid draws no random numbers)."""
    from bayes_ves.noise.ar1 import AR1Noise

    c = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6, noise_sd=20e-12,
                       d0=120e-9, ar1_rho=0.9, rng=300)
    gain = quadrature.GRID_GAIN
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        default = fit(c, seed=3, noise="ar1", max_draws=1000)
    # why AR(1) skips this grid (AR1Noise.rough_contact) for the one on the sample depths: the failure below
    assert "grid" not in default.diagnostics["method"]
    assert default.diagnostics["method"]["method"] == PosteriorPath.CONTACT_GRID
    monkeypatch.setattr(AR1Noise, "rough_contact", False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        short = fit(c, seed=3, noise="ar1", max_draws=1000)
        monkeypatch.setattr(quadrature, "GRID_GAIN", math.inf)
        full = fit(c, seed=3, noise="ar1", max_draws=1000)
    a, b = short.diagnostics["method"], full.diagnostics["method"]
    assert a["method"] == b["method"] == PosteriorPath.PROFILE_IMPORTANCE, (a["method"], b["method"])
    assert [h["step"] for h in a["grid"]] == [1.0, 0.5] and [h["step"] for h in b["grid"]] == [1.0, 0.5, 0.25]
    assert a["grid"][-1]["quantile_change_sd"] > gain * quadrature.QUANTILE_TOL
    assert "would not converge" in a["tried"][0] and "did not converge" in b["tried"][0]
    assert b["evaluations"] - a["evaluations"] == b["grid"][-1]["cells"] - b["grid"][-1]["reused"]
    assert np.allclose(short.samples("T0"), full.samples("T0"), rtol=1e-10)


def test_quantile_mcse_of_equal_weights_is_the_binomial_error():
    """Equal weights: the Monte Carlo error of the q-quantile is sqrt(q (1 - q) / n) / f(xi_q) (standard
    normal draws, and exponential ones beside their bound); with half the weight on a tenth of the draws it
    is larger."""
    rng = np.random.default_rng(8)
    n = 20000
    x = rng.standard_normal(n)
    errs = quadrature.quantile_mcse({"x": x}, np.zeros(n))["x"]
    for q, e in zip((0.05, 0.5, 0.95), errs, strict=True):
        xi = stats.norm.ppf(q)
        assert e == pytest.approx(math.sqrt(q * (1 - q) / n) / stats.norm.pdf(xi), rel=0.15), q
    lumpy = np.where(np.arange(n) < n // 10, math.log(9.0), 0.0)          # 10 % of the draws carry half
    assert quadrature.quantile_mcse({"x": x}, lumpy)["x"][1] > 1.4 * errs[1]
    # a density piled against a bound (exponential draws, the 5 % quantile 0.05 sd from zero): the density's
    # window is cut to the draws' range, not halved by it
    e = rng.exponential(size=n)
    err5 = quadrature.quantile_mcse({"e": e}, np.zeros(n))["e"][0]
    xi = stats.expon.ppf(0.05)
    assert err5 == pytest.approx(math.sqrt(0.05 * 0.95 / n) / stats.expon.pdf(xi), rel=0.15)


def test_draws_mcse_is_the_binomial_error_of_the_weighted_and_the_resampled_draws():
    """The error of the stored draws' quantiles: sqrt(q (1 - q) (1/ess + 1/n)) / f(xi_q), the worst over the
    parameters and quantiles (a constant parameter left out); beside a bound the density's window is cut to the
    draws' range."""
    rng = np.random.default_rng(9)
    n = 20000
    x, e = rng.standard_normal(n), rng.exponential(size=n)
    for ess in (n, 4.0 * n, 0.25 * n):
        got = quadrature.draws_mcse({"x": x, "flat": np.full(n, 2.0)}, ess)
        want = math.sqrt(0.05 * 0.95 * (1 / ess + 1 / n)) / stats.norm.pdf(stats.norm.ppf(0.05))
        assert got["parameter"] == "x" and got["quantile"] in (0.05, 0.95)
        assert got["worst"] == pytest.approx(want, rel=0.15), ess
    got = quadrature.draws_mcse({"x": x, "e": e}, n)
    # the exponential's 5 % quantile: 0.05 from its bound, its density 0.95 there (in sd units, sd = 1)
    assert got["parameter"] == "e" and got["quantile"] == 0.95
    assert got["worst"] == pytest.approx(math.sqrt(0.05 * 0.95 * 2 / n) / stats.expon.pdf(stats.expon.ppf(0.95)),
                                         rel=0.15)
    assert quadrature.draws_mcse({"flat": np.ones(10)}, 10.0) == {}


def test_the_stated_monte_carlo_error_of_a_grids_draws_is_their_scatter_between_seeds():
    """A grid's own error estimate is that of its distribution (its halvings: 0.005 sd); the summary's quantiles
    come from draws of it and carry their Monte Carlo error, which the result states (``draws_mcse_sd``, printed
    in the method line).  Over 24 seeds of one curve the worst quantile's scatter is what that says (measured on
    an unmeasured radius's K_A 95 %: 0.075 sd against 0.064 stated, where the grid said 0.005)."""
    c = _sim(21)
    qs, stated = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(24):
            r = fit(c, seed=seed, max_draws=1000, noise="gaussian")
            m = r.diagnostics["method"]
            assert m["method"] == PosteriorPath.GRID
            qs.append(r.summary[["q05", "median", "q95"]].values)
            stated.append(m["draws_mcse_sd"])
    names = list(r.summary.index)
    assert {s["parameter"] for s in stated} <= set(names)
    scatter = np.std(qs, axis=0, ddof=1) / r.summary[["sd"]].values        # (parameters, 3) in sd
    worst = float(np.median([s["worst"] for s in stated]))
    assert 0.04 < worst < 0.2 and m["quantile_error_sd"] < 0.3 * worst
    # the largest scatter over the parameters the draws carry (sds within a factor of about 1.3 over 24 seeds)
    assert 0.6 * worst < float(np.max(scatter)) < 1.6 * worst, (scatter.round(3), worst)
    assert "Monte Carlo error of the draws' quantiles up to about" in r.format_summary()


class _TruncatedNormal:
    """x ~ N(0, [[1, r], [r, 1]]) cut to x1 <= c by the prior box (a posterior that reaches its prior's bound, as
    an unmeasured radius's does at 50 um), in the shape the grid sees."""

    ndim, m, r, c = 2, 10**6, 0.6, 0.8
    lo, hi = np.array([-np.inf, -np.inf]), np.array([np.inf, 0.8])

    def evaluate(self, Z):
        Z = np.atleast_2d(Z)
        x0, x1 = Z.T
        lp = -0.5 * (x0**2 - 2 * self.r * x0 * x1 + x1**2) / (1 - self.r**2)
        w = Z.shape[0]
        aux = {"mean": np.zeros((w, 1)), "root": np.ones((w, 1, 1)), "Q": np.full(w, float(self.m)),
               "lo": np.ones(w), "hi": np.ones(w), "logh": np.zeros(w)}
        return np.where(x1 <= self.c, lp, -np.inf), aux


def test_sub_cells_are_the_cell_cut_into_parts_of_its_own_normal_mass():
    """The sub-cells of a cell tile it, their shares are each part's exact share of the normal's mass in the cell,
    and their normals' mixture has the cell's own truncated first two moments (the law of total variance)."""
    rng = np.random.default_rng(5)
    a = rng.uniform(-4.0, 2.0, size=(40, 2))
    b = a + rng.uniform(0.05, 2.5, size=(40, 2))
    a[0, 1], b[0, 1] = 6.0, 7.5                        # far in the tail, where the shares are ratios of tiny masses
    for split in (2, 3):
        sa, sb, src, share = quadrature._sub_cells(a, b, split)
        assert sa.shape == (40 * split**2, 2) and np.array_equal(np.bincount(src), np.full(40, split**2))
        np.testing.assert_allclose(np.bincount(src, share), 1.0, rtol=1e-12)
        exact = np.exp(cells.log_cell_mass(sa, sb) - cells.log_cell_mass(a, b)[src])
        np.testing.assert_allclose(share, np.prod(exact, axis=1), rtol=1e-10)
        # each sub-cell's box lies inside its cell, and their volumes add up to the cell's
        assert np.all(sa >= a[src] - 1e-15) and np.all(sb <= b[src] + 1e-15)
        np.testing.assert_allclose(np.bincount(src, np.prod(sb - sa, axis=1)), np.prod(b - a, axis=1), rtol=1e-12)
        m, v = cells.truncated_moments(sa, sb)
        m_cell, v_cell = cells.truncated_moments(a, b)
        mean = np.stack([np.bincount(src, share * m[:, k]) for k in range(2)], axis=1)
        second = np.stack([np.bincount(src, share * (v[:, k] + m[:, k] ** 2)) for k in range(2)], axis=1)
        np.testing.assert_allclose(mean, m_cell, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(second - mean**2, v_cell, rtol=1e-7, atol=1e-14)


def test_frame_change_is_the_shift_in_the_old_sd_or_the_log_sd_ratio():
    """What decides a second refit of the grid's frames: a basin's centre moved by so many of its old sd (along
    the worst whitened axis), or a sd of the new normal grown or shrunk by a factor exp(change)."""
    cov = np.array([[4.0, 1.2], [1.2, 1.0]])
    old = [quadrature._Basin(np.zeros(2), 0.0, cov)]
    assert quadrature._frame_change(old, [quadrature._Basin(np.zeros(2), 0.0, cov)]) == pytest.approx(0.0, abs=1e-12)
    shift = old[0].chol @ np.array([0.3, -0.7])
    assert quadrature._frame_change(old, [quadrature._Basin(shift, 0.0, cov)]) == pytest.approx(0.7, rel=1e-9)
    for factor in (1.6, 1 / 1.6):
        wider = [quadrature._Basin(np.zeros(2), 0.0, cov * factor**2)]
        assert quadrature._frame_change(old, wider) == pytest.approx(math.log(1.6), rel=1e-9)
    # two basins: the worst of them
    two = [*old, quadrature._Basin(np.ones(2), 0.0, cov)]
    moved = [old[0], quadrature._Basin(np.ones(2) + old[0].chol @ np.array([0.0, 0.5]), 0.0, cov)]
    assert quadrature._frame_change(two, moved) == pytest.approx(0.5, rel=1e-9)
    assert quadrature._frame_change(old, [quadrature._Basin(shift, 0.0, cov)]) > quadrature.REFIT_AGAIN


def test_grid_cells_cut_by_the_prior_box_follow_the_posterior_to_its_bound():
    """A cell the box's bound crosses keeps the part inside (evaluated at that part's centre): the grid's mass
    and quantiles of a normal cut by the bound converge at once.  Cells counted whole or not at all (by their
    centres) erred by O(step): x1's 95 % quantile 0.20 sd off at step 1, 0.02 at 1/4, 0.01 at 1/8 - an
    unmeasured radius's grid never met the 1 % rule.  (The cut cells' own error at step 1 is about 0.02 sd in x1's
    95 % quantile: the bound is slanted in z, the cut level within a cell is that at its centre.  One normal a cell
    showed 0.017, half of it cancelled by that normal's own error; sub-cells show 0.021, three a side 0.023.)"""
    t = _TruncatedNormal()
    basin = quadrature._Basin(np.zeros(2), 0.0, np.array([[1.0, t.r], [t.r, 1.0]]))
    pc = stats.norm.cdf(t.c)
    exact1 = stats.norm.ppf(np.array([0.05, 0.5, 0.95]) * pc)
    draws = stats.multivariate_normal([0, 0], [[1, t.r], [t.r, 1]]).rvs(400000, random_state=1)
    exact0 = np.quantile(draws[draws[:, 1] <= t.c, 0], [0.05, 0.5, 0.95])      # x0's: +-0.005
    for step, tol1 in ((1.0, 0.03), (0.5, 0.003), (0.25, 0.001)):
        g = quadrature._grid(t, [basin], step, 7.0)
        qs, _ = quadrature._grid_quantiles(t, g, [basin])
        # the cells' masses are in the frame's coordinates (dx = |L| dz) of exp(lp), lp unnormalised by 2 pi |L|
        mass = math.exp(float(np.logaddexp.reduce(g.logmass))) / (2 * math.pi)
        assert abs(mass - pc) < 0.01 * step**2, (step, mass, pc)
        assert np.all(np.abs(qs[1] - exact1) < tol1), (step, qs[1] - exact1)
        assert np.all(np.abs(qs[0] - exact0) < 0.02), (step, qs[0] - exact0)
    assert np.all(g.x[:, 1] <= t.c) and np.all(g.b[:, 1] <= (t.c - basin.chol[1, 0] * g.z[:, 0]) / basin.chol[1, 1]
                                                + 1e-12)


def _captured_grid(monkeypatch):
    """The scale-marginal target and basins the grid integrated, once a fit has run."""
    seen = {}
    real = quadrature._by_grid

    def spy(sm, basins, *args, **kw):
        seen["sm"], seen["basins"] = sm, basins
        return real(sm, basins, *args, **kw)

    monkeypatch.setattr(quadrature, "_by_grid", spy)
    return seen


@pytest.mark.parametrize(("sim", "last_step"), [(40, 0.125), (22, 0.0625)])
def test_an_unmeasured_radius_on_the_grid_is_the_brute_force_posterior(monkeypatch, sim, last_step):
    """White noise, the radius not measured: d0 x log10 radius on the grid, K_A skewed over two decades.  The grid
    converges with a third halving (step 1/8; sim 22, whose step 1/8 moved a quantile by 0.015 sd and which ran emcee
    before, with a fourth), and every parameter's 5/50/95 % quantiles agree within 0.1 sd with a
    brute-force rule on the same target: 300 x 300 nodes uniform in (d0, log10 radius) over the grid's support, the
    linear variables and the scale drawn exactly at each.  (Before, the profile sampler ran here: K_A's and the
    radius's 95 % quantiles 0.16 and 0.09 sd short of a 700 x 700 rule on another curve, with its own checks
    passing; it now declines an unmeasured radius.)"""
    seen = _captured_grid(monkeypatch)
    c = _sim(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        det = fit(c, seed=1, method="quadrature", noise="gaussian", radius=None, max_draws=4000)
    d = det.diagnostics["method"]
    assert d["method"] == "grid" and d["parameters"] == ["d0", "log10_radius"], d
    assert d["quantile_error_sd"] < quadrature.QUANTILE_TOL and d["grid"][-1]["step"] == last_step, d["grid"]
    sm, basins = seen["sm"], seen["basins"]
    assert sm.radius_unmeasured
    # the brute-force rule over where the grid's posterior lives
    g = quadrature._grid(sm, basins, 0.25, 7.0)
    live = np.isfinite(g.logmass) & (g.logmass > np.max(g.logmass) - 30.0)
    lo, hi = np.maximum(g.x[live].min(0), sm.lo), np.minimum(g.x[live].max(0), sm.hi)
    n = 300
    axes = [lo[k] + (np.arange(n) + 0.5) / n * (hi[k] - lo[k]) for k in range(2)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    lp, _ = sm.evaluate(X)
    rng = np.random.default_rng(3)
    w = np.exp(lp - np.logaddexp.reduce(lp))
    idx = rng.choice(X.shape[0], size=100000, p=w / w.sum())
    Z = X[idx] + (rng.uniform(size=(idx.size, 2)) - 0.5) * (hi - lo) / n
    lpz, aux = sm.evaluate(Z)
    v, logw = sm.draw(Z, aux, rng)
    logw = logw + lpz - lp[idx]                           # the jitter within a node's cell
    wz = np.exp(logw - np.logaddexp.reduce(logw))
    for name in ("T0", "K_A", "radius", "d0", "sigma", "baseline"):
        # positive parameters in log10: K_A's sd is set by a tail out to 1 N/m, where its 95 % quantile's density
        # is 0.03 per sd and 4000 draws leave it +-0.13 sd (in log10: +-0.03)
        pos = name in ("T0", "K_A", "radius", "sigma")
        a = np.log10(v[name]) if pos else v[name]
        o = np.argsort(a)
        cw = np.cumsum(wz[o])
        ref = np.array([a[o][np.searchsorted(cw, q)] for q in (0.05, 0.5, 0.95)])
        sd = math.sqrt(float(wz @ (a - wz @ a) ** 2))
        mine = np.log10(det.samples(name)) if pos else det.samples(name)
        dq = (np.quantile(mine, [0.05, 0.5, 0.95]) - ref) / sd
        assert np.all(np.abs(dq) < 0.1), (name, dq)
    # the halved grid evaluates only the cells beside those of the coarser grid that hold all but PRUNE_MASS of its
    # mass: under half of them (43 % here), with the quantiles of every cell to 1e-4 sd (3e-6 here), and the mass it
    # left out recorded
    assert all(0 < h["pruned_mass"] <= quadrature.PRUNE_MASS for h in d["grid"][1:]), d["grid"]
    coarse = quadrature._grid(sm, basins, 0.25, 9.0)
    whole = quadrature._grid(sm, basins, 0.125, 9.0)
    pruned = quadrature._grid(sm, basins, 0.125, 9.0, coarse)
    assert pruned.x.shape[0] < 0.5 * whole.x.shape[0] and 0 < pruned.pruned_mass <= quadrature.PRUNE_MASS
    (qw, sw), (qp, _) = quadrature._grid_quantiles(sm, whole, basins), quadrature._grid_quantiles(sm, pruned, basins)
    assert np.max(np.abs(qp - qw) / sw[:, None]) < 1e-4, np.max(np.abs(qp - qw) / sw[:, None])
    # the halved grid takes the evaluations at the coarser grid's nodes from it (a quarter of its cells in two
    # dimensions; none where the prior box cut a cell to another centre): what a fresh evaluation gives there
    assert 0.2 < pruned.reused / pruned.x.shape[0] < 0.3, (pruned.reused, pruned.x.shape)
    assert whole.reused == 0 and coarse.reused == 0
    lp_f, aux_f = sm.evaluate(pruned.x)
    np.testing.assert_allclose(pruned.lp, lp_f, rtol=1e-12, atol=0)
    for key, val in aux_f.items():
        np.testing.assert_allclose(pruned.aux[key], val, rtol=1e-12, atol=0, err_msg=key)


def test_the_profile_sampler_declines_an_unmeasured_radius(monkeypatch):
    """Where the grid does not converge with the radius unmeasured, the profile sampler is not tried (its tail
    quantiles were short there, its checks passing): method='quadrature' says so, auto runs emcee.  The grid is
    held to step 1/8, where sim 22's does not converge (0.015 sd; at 1/16 it does)."""
    monkeypatch.setattr(quadrature, "_STEPS", quadrature._STEPS[:4])
    c = _sim(22)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ComputationError, match="radius is not measured") as e:
            fit(c, seed=1, method="quadrature", noise="gaussian", radius=None)
    assert "grid" in str(e.value) and "profile-importance: declined" in str(e.value)


class _Ridge3:
    """A posterior in the shape the nested Laplace sampler sees: a length ``x`` on [-8, -5] piled against its
    upper bound (a normal N(-5.3, 0.4) truncated there), an amplitude ratio ``r`` on a bent ridge
    r | x ~ N(1.4 (x + 6) + 0.5 (x + 6)^2, 0.08), and d0 | r ~ N(5e-9 r, 20e-9) - the Gaussian process's
    length and amplitude towards the curve's span."""

    class nm:                                       # stands in for a noise model
        profiled, ratios = "gp_length", ("gp_sigma",)

    names, ndim, exact_k = ["d0", "log10_gp_length", "log10_gp_sigma_ratio"], 3, 0
    lo, hi = np.array([-5e-7, -8.0, -7.0]), np.array([5e-7, -5.0, 7.0])

    @staticmethod
    def ridge(x):
        return 1.4 * (x + 6.0) + 0.5 * (x + 6.0) ** 2

    def evaluate(self, Z):
        Z = np.atleast_2d(Z)
        d, x, r = Z.T
        lp = (-0.5 * ((x + 5.3) / 0.4) ** 2 - 0.5 * ((r - self.ridge(x)) / 0.08) ** 2
              - 0.5 * ((d - 5e-9 * r) / 20e-9) ** 2)
        inside = np.all((Z >= self.lo) & (Z <= self.hi), axis=1)
        return np.where(inside, lp, -np.inf), {}

    def fd_steps(self, z):
        return np.array([1e-10, 1e-3, 1e-3])

    def full_log_density(self, v, aux):
        return None                               # no posterior beyond this one: none at the draws

    def draw(self, Z, aux, rng):
        return {n: Z[:, k] for k, n in enumerate(self.names)}, np.zeros(Z.shape[0])

    def exact(self, rng, n):
        x = stats.truncnorm.rvs(-2.7 / 0.4, 0.3 / 0.4, loc=-5.3, scale=0.4, size=n, random_state=rng)
        r = self.ridge(x) + 0.08 * rng.standard_normal(n)
        return {"d0": 5e-9 * r + 20e-9 * rng.standard_normal(n), "log10_gp_length": x, "log10_gp_sigma_ratio": r}


def test_nested_laplace_follows_a_bent_ridge_into_a_bound():
    """The nested sampler on a known target: nodes of the length to its bound, the others' conditional
    Laplace approximation at each; the 5/50/95 % quantiles of every coordinate within 0.1 sd of the exact
    ones, and its own error estimate (the quantiles' Monte Carlo error) recorded and below its limit."""
    t = _Ridge3()
    rng = np.random.default_rng(4)
    rec = {"evaluations": 0}
    out = quadrature._finish(quadrature._by_nested(t, np.array([0.0, -6.5, 0.7]), rng, 1000, 1000.0, rec), rec,
                             rng, 2000, quadrature.MAX_K, 1000.0)
    assert out.ok, out.reason
    assert rec["nested"]["range"][1] == pytest.approx(-5.0)          # the nodes reach the bound
    assert rec["quantile_mcse_sd"]["worst"] <= quadrature.QUANTILE_MCSE_MAX
    ref = t.exact(np.random.default_rng(5), 400000)
    for name in t.names:
        a, b = out.values[name], ref[name]
        dq = (np.quantile(a, [0.05, 0.5, 0.95]) - np.quantile(b, [0.05, 0.5, 0.95])) / np.std(b)
        assert np.all(np.abs(dq) < 0.1), (name, dq)


class _Target:
    """A known posterior in the shape the importance path sees (``evaluate``, ``draw``, a prior box):
    x0 ~ Beta(2, 5) on [0, 1] (piled towards its lower bound), x1 ~ N(0, 1), x2 | x0 ~ N(4 x0, 0.3²)."""

    names, ndim, exact_k = ["x0", "x1", "x2"], 3, 0
    lo, hi = np.array([0.0, -np.inf, -np.inf]), np.array([1.0, np.inf, np.inf])

    def evaluate(self, Z):
        Z = np.atleast_2d(Z)
        x0, x1, x2 = Z.T
        with np.errstate(divide="ignore", invalid="ignore"):
            lp = np.log(x0) + 4.0 * np.log1p(-x0) - 0.5 * x1**2 - 0.5 * ((x2 - 4.0 * x0) / 0.3) ** 2
        inside = (x0 > 0) & (x0 < 1)
        return np.where(inside, lp, -np.inf), {}

    def draw(self, Z, aux, rng):
        return {n: Z[:, k] for k, n in enumerate(self.names)}, np.zeros(Z.shape[0])

    def full_log_density(self, v, aux):
        return None                               # no posterior beyond this one: none at the draws

    def fd_steps(self, z):
        return np.full(3, 1e-4)


def test_unbounded_coordinates_keep_the_density():
    """The logit coordinates of a finite prior box: z -> y -> z is the identity, and the density in y (the
    Jacobian included) integrates to what the density in z does (the Beta(2, 5) normaliser, 1/30)."""
    u = quadrature._Unbounded(_Target())
    z = np.array([[1e-6, -3.0, 2.0], [0.3, 0.0, 0.0], [1 - 1e-6, 5.0, -1.0]])
    assert np.allclose(u.to_z(u.to_y(z)), z, rtol=0, atol=1e-12)
    assert np.all(np.isinf(u.lo[:1])) and u.lo[1] == -np.inf
    y = np.linspace(-40.0, 40.0, 40001)
    Y = np.column_stack([y, np.zeros_like(y), 4.0 * quadrature.expit(y)])
    lp, _ = u.evaluate(Y)
    mass = np.trapezoid(np.exp(lp), y)
    assert mass == pytest.approx(1.0 / 30.0, rel=1e-6)
    h = u.fd_steps(np.array([8.0, 0.0, 3.9]))
    assert np.all(np.isfinite(h) & (h > 0) & (h <= 0.1 + 1e-15))


class _Ridge(_Target):
    """x0 ~ Beta(6, 1.3) on [0, 1] (piled against its upper bound), x1 | x0 ~ N(3 x0, 0.02²) (a ridge
    straight in x, correlated 0.999), x2 ~ N(0, 1)."""

    def evaluate(self, Z):
        Z = np.atleast_2d(Z)
        x0, x1, x2 = Z.T
        with np.errstate(divide="ignore", invalid="ignore"):
            lp = 5.0 * np.log(x0) + 0.3 * np.log1p(-x0) - 0.5 * ((x1 - 3.0 * x0) / 0.02) ** 2 - 0.5 * x2**2
        return np.where((x0 > 0) & (x0 < 1), lp, -np.inf), {}


def test_a_straight_ridge_stays_straight():
    """A ridge straight in z (x1 follows x0) against a bound of x0: in plain logit coordinates it bends
    and the Laplace mixture's weights are poor; sheared against x0 (:func:`_straighten`) the first
    proposal alone gives reliable weights, and the sheared map inverts exactly."""
    target = _Ridge()
    plain = quadrature._Unbounded(target)
    basins, _, _ = quadrature._basins(plain, [plain.to_y(np.array([0.8, 2.4, 0.0]))])
    straight, space, _ = quadrature._straighten(target, plain, basins)
    assert space is not plain and space.shear[1, 0] == pytest.approx(3.0, rel=0.05)
    z = np.array([[0.9, 2.5, 0.3], [0.2, -1.0, 2.0]])
    assert np.allclose(space.to_z(space.to_y(z)), z, rtol=0, atol=1e-12)

    def first_round(sp, bs):
        rec = {"evaluations": 0}
        saved = quadrature.ADAPT_ROUNDS
        try:
            quadrature.ADAPT_ROUNDS = 0
            quadrature._by_importance(sp, bs, np.random.default_rng(3), 3000, 1000.0, rec)
        finally:
            quadrature.ADAPT_ROUNDS = saved
        return rec["importance_rounds"][-1]

    bent, line = first_round(plain, basins), first_round(space, straight)
    assert line["pareto_k"] <= quadrature.MAX_K and line["importance_ess"] / line["draws"] > 0.3
    assert line["importance_ess"] > 2 * bent["importance_ess"]


class _TwoBasins(_Target):
    """Two basins on [0, 1]² x R: 70 % with x0 ~ Beta(6, 1.3) (piled at 1), x1 ~ N(0.6, 0.05²) and
    x2 | x0 ~ N(3 x0, 0.02²) (a ridge against x0's bound); 30 % with x0 ~ N(0.3, 0.05²), x1 ~ Beta(0.9, 30)
    (piled at 0) and x2 ~ N(0, 1)."""

    lo, hi = np.array([0.0, 0.0, -np.inf]), np.array([1.0, 1.0, np.inf])

    def evaluate(self, Z):
        from scipy.stats import beta, norm
        Z = np.atleast_2d(Z)
        x0, x1, x2 = Z.T
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (math.log(0.7) + beta.logpdf(x0, 6.0, 1.3) + norm.logpdf(x1, 0.6, 0.05)
                 + norm.logpdf(x2, 3.0 * x0, 0.02))
            b = math.log(0.3) + norm.logpdf(x0, 0.3, 0.05) + beta.logpdf(x1, 0.9, 30.0) + norm.logpdf(x2)
            lp = np.logaddexp(a, b)
        inside = (x0 > 0) & (x0 < 1) & (x1 > 0) & (x1 < 1)
        return np.where(inside, lp, -np.inf), {}


def test_straightening_keeps_every_basin():
    """A ridge against a bound in one basin, a coordinate piled at its bound in the other: the shear that
    straightens the first must not lose the second (a hostile review found 0 % where 30 % belongs, with
    k-hat and ESS passing); the importance draws give each basin its mass."""
    target = _TwoBasins()
    plain = quadrature._Unbounded(target)
    starts = [plain.to_y(np.array([0.85, 0.6, 2.55])), plain.to_y(np.array([0.3, 0.06, 0.0]))]
    basins, _, _ = quadrature._basins(plain, starts)
    assert len(basins) == 2
    straight, space, _ = quadrature._straighten(target, plain, basins)
    assert len(straight) == 2
    rec = {"evaluations": 0}
    out = quadrature._by_importance(space, straight, np.random.default_rng(5), 1000, 1000.0, rec)
    out = quadrature._finish(out, rec, np.random.default_rng(6), 4000, quadrature.MAX_K, 1000.0)
    assert out.ok, out.reason
    share = float(np.mean(out.values["x1"] < 0.3))
    assert abs(share - 0.3) < 0.04, share


def test_importance_sampler_refits_a_poor_laplace_proposal():
    """Laplace approximations far too narrow (sd a tenth of the truth's) give unreliable first weights; the
    refitted proposals recover the known posterior (x0's Beta(2, 5) mean and sd, x2's mean 4 E[x0]) with
    reliable weights; without the refits the same start is refused - the test can fail."""
    target = _Target()
    u = quadrature._Unbounded(target)
    mode = u.to_y(np.array([0.2, 0.0, 0.8]))
    narrow = quadrature._Basin(mode=mode, log_post=0.0, cov=np.diag([0.05, 0.1, 0.03]) ** 2)

    rec = {"evaluations": 0, "parameters": target.names}
    first = quadrature._by_importance(u, [narrow], np.random.default_rng(7), 1000, 1000.0, rec)
    out = quadrature._finish(first, rec, np.random.default_rng(8), 2000, quadrature.MAX_K, 1000.0)
    rounds = rec["importance_rounds"]
    assert rounds[0]["pareto_k"] > quadrature.MAX_K and len(rounds) > 1
    assert out.ok, out.reason
    x0, x2 = out.values["x0"], out.values["x2"]
    mean, sd = 2 / 7, math.sqrt(2 * 5 / (7**2 * 8))
    assert abs(x0.mean() - mean) < 0.1 * sd and abs(x0.std() - sd) < 0.1 * sd
    assert abs(x2.mean() - 4 * mean) < 0.15 * np.std(x2)
    # no refits: the Laplace mixture alone is refused by its own diagnostics
    saved = quadrature.ADAPT_ROUNDS
    try:
        quadrature.ADAPT_ROUNDS = 0
        rec = {"evaluations": 0, "parameters": target.names}
        alone = quadrature._by_importance(u, [narrow], np.random.default_rng(7), 1000, 1000.0, rec)
        assert not quadrature._finish(alone, rec, np.random.default_rng(8), 2000, quadrature.MAX_K, 1000.0).ok
    finally:
        quadrature.ADAPT_ROUNDS = saved


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_mixture_quantiles_are_the_mixtures_cdf_inverted(path):
    """The grid's quantiles of normal mixtures (Newton's steps inside a bracket) against the CDF inverted by
    halving 90 times: a skewed column, two lumps, a Student-t spread of means (K_A's long tail), a column of
    means 1e-7 with sds 1e-15 (the scale's units) - each within 1e-6 of its sd; on both paths of the mixture's
    CDF (the compiled one takes a cell 9 sds away whole or not at all)."""
    from scipy.special import ndtr

    from bayes_ves import compiled

    if path == "compiled" and not compiled.INSTALLED:
        pytest.skip("numba is not installed: only the numpy path exists")

    rng = np.random.default_rng(21)
    K = 3000
    w = rng.exponential(size=K)
    w /= w.sum()
    mu = np.column_stack([rng.gamma(2.0, size=K), np.where(rng.uniform(size=K) < 0.3, 4.0, 0.0) + rng.normal(size=K),
                          3.0 * rng.standard_t(2, size=K), 1e-7 + 1e-13 * rng.normal(size=K)])
    sd = np.column_stack([rng.uniform(0.05, 0.3, size=(K, 3)), np.full(K, 1e-15)])
    if path == "numpy":
        with compiled.disabled():
            got = cells.mixture_quantiles(w, mu, sd)
    else:
        got = cells.mixture_quantiles(w, mu, sd)
    lo, hi = np.min(mu - 10 * sd, axis=0)[:, None] + 0 * got, np.max(mu + 10 * sd, axis=0)[:, None] + 0 * got
    target = np.array(cells.QUANTILES)
    for _ in range(90):
        mid = 0.5 * (lo + hi)
        below = np.einsum("k,krq->rq", w, ndtr((mid[None] - mu[:, :, None]) / sd[:, :, None])) < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    total = np.sqrt(w @ (sd**2 + mu**2) - (w @ mu) ** 2)
    assert np.max(np.abs(got - 0.5 * (lo + hi)) / total[:, None]) < 1e-6


def test_cell_quantiles_are_the_cells_cdf_inverted():
    """The first parameter's quantiles from the cells' truncated normals (Newton's steps inside a bracket) against
    their exact CDF inverted by halving 90 times: adjacent cells of two basins on a 1-d lattice (the second
    far out on the right tail, where the CDF is taken from the mirrored side), with a gap between them - within
    1e-6 of the spread."""
    from scipy.special import ndtr

    rng = np.random.default_rng(4)
    edges = np.arange(-6.0, 6.01, 0.25)
    a1, b1 = edges[:-1], edges[1:]
    a = np.concatenate([a1, a1 + 30.0])                    # the second basin's cells in whitened units, far right
    b = np.concatenate([b1, b1 + 30.0])
    mode = np.concatenate([np.full(a1.size, 1e-7), np.full(a1.size, 1e-7 - 28.0 * 2e-8)])
    scale = np.concatenate([np.full(a1.size, 1e-8), np.full(a1.size, 2e-8)])
    w = np.exp(-0.5 * (0.5 * (a + b) - np.where(np.arange(a.size) < a1.size, 0.0, 30.0)) ** 2)
    w *= np.where(np.arange(a.size) < a1.size, 0.7, 0.3) * rng.uniform(0.8, 1.2, size=a.size)
    w /= w.sum()
    got = cells.cell_quantiles(w, a, b, mode, scale)

    right = a > 0                                          # its CDF from the upper tail, without cancellation

    def cdf(x):
        z = (x - mode) / scale
        with np.errstate(invalid="ignore", divide="ignore"):
            left_part = (ndtr(z) - ndtr(a)) / (ndtr(b) - ndtr(a))
            right_part = (ndtr(-a) - ndtr(-z)) / (ndtr(-a) - ndtr(-b))
        return w @ np.clip(np.where(right, right_part, left_part), 0.0, 1.0)

    lo, hi = np.full(3, np.min(mode + scale * a)), np.full(3, np.max(mode + scale * b))
    target = np.array(cells.QUANTILES)
    for _ in range(90):
        mid = 0.5 * (lo + hi)
        below = np.array([cdf(m) for m in mid]) < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    x_c = mode + scale * 0.5 * (a + b)
    spread = math.sqrt(w @ (x_c - w @ x_c) ** 2) + (w @ scale) * np.mean(b - a)      # the centres' sd and a cell
    assert np.max(np.abs(got - 0.5 * (lo + hi))) / spread < 1e-6


def _plateau_draws(rng, n):
    """Weighted draws of a posterior whose 95 % quantile sits on a wide plateau: 0.85 N(0, 1) + 0.15 U(0, 40),
    proposed from 0.5 N(0, 1.2²) + 0.5 U(-5, 45)."""
    pick = rng.uniform(size=n) < 0.5
    x = np.where(pick, rng.normal(0.0, 1.2, n), rng.uniform(-5.0, 45.0, n))
    logp = np.logaddexp(math.log(0.85) + stats.norm.logpdf(x), math.log(0.15) + stats.uniform.logpdf(x, 0.0, 40.0))
    logq = np.logaddexp(math.log(0.5) + stats.norm.logpdf(x, 0.0, 1.2),
                        math.log(0.5) + stats.uniform.logpdf(x, -5.0, 50.0))
    return {"x": x}, logp - logq


@pytest.mark.parametrize("rounds", ["as many as needed", "one of 3x"])
def test_more_draws_until_the_quantiles_error_passes(rounds):
    """The nested sampler's quantile error (:func:`quadrature.quantile_mcse`) misses its limit on a plateau
    (0.2 sd after 250 draws): more rounds of draws, sized by the error's 1/sqrt(n), bring it under the limit
    (0.09 after three) within MORE_FACTOR times the first draws, where one round of at most 3x more (the rule
    before) leaves it above (0.17) - the fallback to emcee on real-like curves 1003 and 1014.  The quantile is
    the plateau's."""
    rng = np.random.default_rng(11)
    first = quadrature.Outcome(True, values=_plateau_draws(rng, 250), record={"path": "nested-laplace"})
    sizes = []

    def more(n):
        sizes.append(n)
        return _plateau_draws(rng, n)

    first.record["_more"] = more
    rec = first.record
    saved = quadrature.MORE_ROUNDS, quadrature.MORE_FACTOR
    try:
        if rounds == "one of 3x":
            quadrature.MORE_ROUNDS, quadrature.MORE_FACTOR = 1, 4
        out = quadrature._finish(first, rec, np.random.default_rng(12), 1000, quadrature.MAX_K, 300.0)
    finally:
        quadrature.MORE_ROUNDS, quadrature.MORE_FACTOR = saved
    assert rec["n_proposals"] == 250 + sum(sizes)
    if rounds == "one of 3x":
        assert len(sizes) == 1 and not out.ok and "Monte Carlo error of the 95% quantile of x" in out.reason
        return
    assert out.ok, out.reason
    assert 1 <= len(sizes) <= quadrature.MORE_ROUNDS and rec["n_proposals"] <= quadrature.MORE_FACTOR * 250
    assert rec["quantile_mcse_sd"]["worst"] <= quadrature.QUANTILE_MCSE_MAX
    # the draws are the posterior's: its 95 % quantile, F(xi) = 0.95 on the plateau
    xi = np.quantile(out.values["x"], 0.95)
    assert abs(0.85 * stats.norm.cdf(xi) + 0.15 * xi / 40.0 - 0.95) < 0.02


def test_unknown_method_is_refused():
    with pytest.raises(BadValueError, match="method='mcmc'"):
        SamplerSettings(method="mcmc")


# -- the same posterior: long emcee runs of the same target on 13 configurations (slow) ----------------------
def _sim(seed, **kw):
    base = {"T0": 0.5e-3, "K_A": 0.05, "radius": 9e-6, "n_points": 1500, "max_depth_m": 4e-6, "noise_sd": 15e-12,
            "d0": -60e-9, "rng": seed}
    return simulate_curve(**{**base, **kw})


def _two_basin_curve():
    # a short baseline and a noisy onset: the start scan finds a second basin of the contact offset
    return _sim(31, noise_sd=60e-12, d0=250e-9, n_points=800)


EQUIVALENCE = {
    "white, radius known": (lambda: _sim(21), {"noise": "gaussian"}),
    "white, radius unknown": (lambda: _sim(22), {"noise": "gaussian", "radius": None}),
    "white, radius with sd": (lambda: _sim(23), {"noise": "gaussian", "radius_sd": 0.5e-6}),
    "white, half-angle uncertain": (lambda: _sim(24), {"noise": "gaussian", "half_angle_sd_deg": 2.0}),
    "white, sphere": (lambda: _sim(25, indenter=Sphere(2.5e-6)), {"noise": "gaussian", "indenter": Sphere(2.5e-6)}),
    "white, plate": (lambda: _sim(26, indenter=FlatPlate(), max_depth_m=2e-6), {"noise": "gaussian",
                                                                            "indenter": FlatPlate()}),
    "AR(1), radius known": (lambda: _sim(27, ar1_rho=0.8), {"noise": "ar1"}),
    "AR(1), radius unknown": (lambda: _sim(28, ar1_rho=0.8), {"noise": "ar1", "radius": None}),
    # three parameters left (d0, rho, radius): the importance sampler in coordinates without bounds
    "AR(1), radius with sd": (lambda: _sim(27, ar1_rho=0.8), {"noise": "ar1", "radius_sd": 0.5e-6}),
    "GP, waves": (lambda: _sim(29, waves_sd=30e-12, waves_length=0.4e-6), {"noise": "gp"}),
    "GP, real-like": (lambda: simulate_real_like(3, n_points=3000), {"noise": "gp"}),
    "GP, real-like, radius unknown": (lambda: simulate_real_like(4, n_points=3000), {"noise": "gp", "radius": None}),
    "two basins": (_two_basin_curve, {"noise": "gaussian"}),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(EQUIVALENCE))
def test_auto_is_the_emcee_posterior(case, record_property):
    """The default path (method="auto": deterministic where its checks pass) against emcee run to
    N >= 200 tau on the same target: the 5/50/95 % quantiles of every parameter agree within 0.1 sd
    (median) and 0.15 sd (5 and 95 %: both sides carry Monte Carlo error, ~0.05 sd each)."""
    make, kw = EQUIVALENCE[case]
    c = make()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        det = fit(c, seed=1, max_draws=4000, **kw)
        mc = fit(c, seed=2, method="emcee", max_steps=400000, **{"tau_factor": 200.0, "max_draws": 4000,
                                                                    **LONGER_RUN.get(case, {})}, **kw)
    path = det.diagnostics["method"]
    record_property("path", str(path["method"]))          # a plain str: xdist cannot send an enum
    if path["method"] == "emcee":
        # configurations the deterministic path declines until it matches emcee there (issue 21: the profile
        # and importance samplers with the radius unmeasured), and curves where a path's own checks send it to emcee
        assert "not measured" in path["fallback"] or kw.get("noise") == "gp", path["fallback"]
        return
    worst, dqs = _worst_difference(det, mc)
    record_property("worst_quantile_difference_sd", worst)
    print(f"{case}: path {path['method']}, worst quantile difference {worst:.3f} sd")
    if case in CLOSER_THAN_EMCEE:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            default = fit(c, seed=3, method="emcee", **kw)
            again = fit(c, seed=3, max_draws=4000, **kw)
        worst_default, _ = _worst_difference(default, mc)
        record_property("worst_default_emcee_sd", worst_default)
        # the deterministic path's tails scatter by ~0.1 sd between seeds (its own Monte Carlo error, the
        # summary's): the mean of two seeds' worst differences against one default emcee fit's, + 0.05
        mean_worst = 0.5 * (worst + _worst_difference(again, mc)[0])
        record_property("worst_quantile_difference_sd_two_seeds", mean_worst)
        assert mean_worst <= worst_default + 0.05, (case, worst, mean_worst, worst_default)
        return
    for name, dq in dqs.items():
        assert abs(dq[1]) < 0.1 and abs(dq[0]) < 0.15 and abs(dq[2]) < 0.15, (case, name, dq)


#: Cases where the deterministic path is not within those limits of the long run: it must be no farther from
#: it than a default emcee fit of the same curve (what a user got before; 0.05 sd for Monte Carlo error).
#: The strongly wavy curve: the nested Laplace sampler's T0 5 % and K_A 95 % quantiles come out 0.15-0.4 sd
#: off the long run, a default emcee fit's 0.5-0.7 sd.  The real-like curve: the baseline's 5 % quantile
#: 0.23 sd off, and so are two default emcee fits (0.23 and 0.22 sd, the first the baseline's 5 % quantile
#: in the same direction): the long run's own error there (2026-12-19).  2026-12-20: the deterministic path's
#: worst difference on the real-like curve at seeds 1-4: 0.14-0.21 sd (one run of seed 1 under pytest-xdist,
#: with other BLAS threads: 0.29); on the wavy curve 0.21-0.43 sd
#: 2026-12-20, the radius unmeasured (the nested sampler takes it since then, in the radius's logit): K_A's 95 %
#: quantile, in a tail out to 1 N/m, scatters by 0.15-0.2 sd between seeds of the nested sampler and of default emcee
#: fits alike - against two runs of N >= 400 tau the nested sampler's worst differences were 0.12-0.19 sd (seeds 1
#: and 3), a default emcee fit's 0.15-0.19
CLOSER_THAN_EMCEE = {"GP, waves", "GP, real-like", "GP, real-like, radius unknown"}


#: Cases whose long run must be longer to judge within 0.15 sd: with the radius unmeasured K_A's tail reaches 1 N/m,
#: and two runs of N >= 200 tau (4000 draws) and N >= 400 tau (6000) of the same curve differ by 0.13 sd (the
#: baseline's 5 % quantile); two of N >= 400 tau by 0.11.
LONGER_RUN = {"GP, real-like, radius unknown": {"tau_factor": 400.0, "max_draws": 20000}}


def _worst_difference(a_fit, b_fit) -> tuple[float, dict]:
    """The worst |difference| of the 5/50/95 % quantiles of every parameter of ``a_fit`` from ``b_fit``'s, in
    ``b_fit``'s posterior sd, and the differences by parameter."""
    worst, out = 0.0, {}
    for name in a_fit.parameters:
        a, b = a_fit.samples(name).ravel(), b_fit.samples(name).ravel()
        sd = np.std(b)
        if not sd > 0:
            continue
        out[name] = (np.quantile(a, [0.05, 0.5, 0.95]) - np.quantile(b, [0.05, 0.5, 0.95])) / sd
        worst = max(worst, float(np.max(np.abs(out[name]))))
    return worst, out


# -- the recorded states ------------------------------------------------------------------------------------
_RECORDS = {
    PosteriorPath.GRID: {"grid": [{"step": 0.25, "cells": 2401, "quantile_change_sd": 0.004}],
                         "quantile_error_sd": 0.004,
                         "draws_mcse_sd": {"worst": 0.07, "parameter": "K_A", "quantile": 0.95}},
    PosteriorPath.CONTACT_GRID: {"contact_grid": [{"rho_step_sd": 0.5, "d0_nodes": 300, "cells": 6000,
                                                   "quantile_change_sd": 0.006}], "quantile_error_sd": 0.006},
    PosteriorPath.IMPORTANCE: {"n_proposals": 3000},
    PosteriorPath.PROFILE_IMPORTANCE: {"profile": {"nodes": 241, "rounds": [{"draws": 800}, {"draws": 1600}]}},
    PosteriorPath.NESTED_LAPLACE: {"n_proposals": 3000, "nested": {"parameter": "log10_gp_length", "nodes": 30},
                                   "quantile_mcse_sd": {"worst": 0.08, "parameter": "T0", "quantile": 0.05}},
}


@pytest.mark.parametrize("path", [p for p in PosteriorPath if p.deterministic])
def test_every_deterministic_path_is_said_as_such(path):
    """The summary line of each deterministic path names it and its diagnostics - never the emcee line of
    a chain that did not run (the profile sampler's fits printed 'emcee: steps 0 x 4 walkers')."""
    m = {"method": path.value, "parameters": ["d0", "log10_radius"], "integrated_out": ["T0", "K_A", "sigma"],
         "pareto_k": 0.2, "importance_ess": 2500.0, "evaluations": 3000, **_RECORDS[path]}
    lines = method_lines({"method": m, "wall_time_s": 1.0})
    assert len(lines) == 1 and lines[0].startswith("deterministic posterior: ") and "emcee" not in lines[0]
    assert "Pareto k 0.20" in lines[0] and "d0, log10_radius" in lines[0]
    if path is PosteriorPath.GRID:     # the draws' error where recorded, else (files before it) the weighted draws'
        assert "Monte Carlo error of the draws' quantiles up to about 0.07 sd (K_A's 95%)" in lines[0]
    elif path is PosteriorPath.NESTED_LAPLACE:
        assert "quantiles' Monte Carlo error <= 0.08 sd" in lines[0]


def test_states_read_back_from_files_written_before_the_enums():
    assert Amplitudes.of("sampled (integration fell back)") is Amplitudes.FELL_BACK
    assert Amplitudes.of("integrated") is Amplitudes.INTEGRATED and Amplitudes.INTEGRATED == "integrated"
    assert PosteriorPath.of(None) is PosteriorPath.EMCEE and not PosteriorPath.EMCEE.deterministic
    assert {PosteriorPath.of(p.value) for p in PosteriorPath} == set(PosteriorPath)


def test_predicted_efficiency_is_the_efficiency_drawn():
    """``_Rounds.efficiency``, the ESS per draw a refitted proposal would give (what sizes the nested sampler's
    second round after its mixture weights are refitted), predicted from weighted draws of another proposal,
    against the efficiency drawing from it gives: a standard normal target, draws from a wide normal, predicted
    for a narrower and a shifted one."""

    class Normal1:
        def evaluate(self, Z):
            return stats.norm.logpdf(Z[:, 0]), {}

    rng = np.random.default_rng(11)
    rounds = quadrature._Rounds(Normal1(), {"evaluations": 0})
    rounds.add(rng.normal(0.0, 2.0, size=(20000, 1)), lambda Z: stats.norm.logpdf(Z[:, 0], 0.0, 2.0))
    for loc, scale in ((0.0, 1.3), (0.7, 1.5)):
        predicted = rounds.efficiency(lambda Z, m=loc, s=scale: stats.norm.logpdf(Z[:, 0], m, s))
        z = rng.normal(loc, scale, size=200000)
        w = np.exp(stats.norm.logpdf(z) - stats.norm.logpdf(z, loc, scale))
        drawn = w.sum() ** 2 / (w * w).sum() / z.size
        assert predicted == pytest.approx(drawn, rel=0.05), (loc, scale)
    assert rounds.efficiency(lambda Z: stats.norm.logpdf(Z[:, 0])) == pytest.approx(1.0, abs=0.01)


def _map_and_draws_lp(result):
    """The full posterior's log density at the summary's MAP and at every stored draw (sample_stats)."""
    from bayes_ves.results.replay import posterior_of

    lpost = posterior_of(result)
    x = lpost.pack({p.name: result.summary.loc[p.name, "map"] for p in lpost.params})
    return float(lpost(x[None, :])[0]), result.datatree["sample_stats"]["lp"].values


@pytest.mark.parametrize("noise", ["gaussian", "ar1", "gp"])
def test_sample_stats_lp_is_the_full_posterior_at_the_draws(curve, noise, tmp_path):
    """``sample_stats.lp`` is the full log-posterior at the stored draws, on every deterministic path: the
    importance paths (the GP's nested sampler, AR(1)'s profile sampler where it runs) know it with the fit, from the
    Gaussian blocks they drew the amplitudes from (a GP's integrated-out offset included); the grids (white noise's,
    AR(1)'s contact grid, whose draws' Gram rows are interpolated) defer it (1000 Gram rows, a fifth of a white-noise
    fit) to first use.  A file write and a pickle carry it; the MAP, the best of
    the path's conditional modes, the optimiser and (where known) the best draw, lies above every draw."""
    import pickle

    from bayes_ves.results.replay import _theta, posterior_of

    c = curve if noise != "ar1" else simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=800,
                                                    max_depth_m=6e-6, noise_sd=20e-12, ar1_rho=0.9, rng=7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, seed=1, method="quadrature", noise=noise)
    path = r.diagnostics["method"]["method"]
    assert path == {"gaussian": "grid", "ar1": "contact-grid", "gp": "nested-laplace"}[noise]
    deferred = noise in ("gaussian", "ar1")           # the grids' draws: their Gram rows interpolated
    assert ("sample_stats" not in r._tree.children) is deferred          # computed by the fit, or not
    pickled = pickle.loads(pickle.dumps(r))
    lpost = posterior_of(r)
    draws = r.draws()
    want = lpost(_theta(lpost, draws)).reshape(draws["d0"].shape)
    lp_map, lp = _map_and_draws_lp(r)
    np.testing.assert_allclose(lp, want, rtol=1e-9)
    assert lp_map >= lp.max() - 1e-6
    np.testing.assert_allclose(pickled._tree["sample_stats"]["lp"].values, lp, rtol=1e-12)
    loaded = load_result(r.to_netcdf(tmp_path / "r.nc"))
    np.testing.assert_allclose(loaded.datatree["sample_stats"]["lp"].values, lp, rtol=1e-12)
    if not deferred:
        return
    # a first use that is interrupted (Ctrl-C, an error) leaves the group pending, not lost
    again = pickle.loads(pickle.dumps(r))
    again._pending = {"sample_stats": lambda: (_ for _ in ()).throw(KeyboardInterrupt())}
    del again._tree["sample_stats"]
    with pytest.raises(KeyboardInterrupt):
        _ = again.datatree
    assert "sample_stats" in again._pending


def test_the_map_holds_an_amplitude_on_its_bound():
    """A real curve whose K_A piles on its prior's upper bound (the shipped JPK file at 8 µm): the conditional
    modes hold K_A at the bound and the others given it, with the residual sum there (the least-squares K_A lies
    beyond it: without that every candidate but the optimiser's start had zero density, and the MAP came out
    1300 nats below the best draw; without the residual sum's correction 0.34 nats below)."""
    from importlib.resources import files

    from bayes_ves.curves.loading import load_curve

    c = load_curve(str(files("bayes_ves") / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"))
    c = c[0] if isinstance(c, list) else c
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, radius=8e-6, noise="gaussian", seed=1)
    assert r.diagnostics["method"]["method"] == "grid" and r.flags.get("K_A")
    lp_map, lp = _map_and_draws_lp(r)
    assert lp_map >= lp.max() - 1e-6
    assert r.summary.loc["K_A", "map"] <= r.priors["K_A"].hi


def test_a_grid_whose_draws_leave_the_quantiles_noisy_says_so_and_more_draws_help():
    """The shipped JPK curve (a stiff cell, not a vesicle) under white noise: K_A piles on its prior's bound, so the
    amplitudes' prior weights leave most of the grid's mass to few draws (importance ESS ~400 of 16000) and d0's
    5 % quantile carries ~0.3 sd of Monte Carlo error, where the grid's halvings said 0.001.  The fit warns, names
    the fix, and four times the draws halve the error."""
    from importlib import resources

    from bayes_ves import load_curve
    from bayes_ves.errors import ConvergenceWarning

    curve = load_curve(resources.files("bayes_ves") / "data" / "fmt-jpk-fd_spot3-0192.jpk-force")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = fit(curve, noise="gaussian", radius=11.4e-6, seed=1)
        more = fit(curve, noise="gaussian", radius=11.4e-6, seed=1, max_draws=16000)
    m = r.diagnostics["method"]
    assert m["method"] == PosteriorPath.GRID and m["quantile_error_sd"] < 0.01
    err = m["draws_mcse_sd"]
    assert err["worst"] > quadrature.QUANTILE_MCSE_MAX
    said = [w for w in r.warnings if "Monte Carlo error of up to" in w]
    assert said and f"{err['worst']:.2f} sd" in said[0] and "--method emcee" in said[0] and "max_draws=" in said[0]
    assert any(issubclass(c.category, ConvergenceWarning) and "Monte Carlo error of up to" in str(c.message)
               for c in caught)
    assert more.diagnostics["method"]["draws_mcse_sd"]["worst"] < 0.65 * err["worst"]
