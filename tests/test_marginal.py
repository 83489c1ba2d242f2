"""The amplitudes integrated out exactly (bayes_ves.inference.marginal): identities and agreement with brute force.

* The marginal likelihood is the Gaussian integral of the full likelihood: at the conditional
  mean, ``log p(y|phi) = log p(y|phi, beta_hat) + log p(b_hat) + M/2 log 2pi - 1/2 log|A|``, and
  the full log-likelihood falls off as ``-1/2 dᵀ A d`` around it (its Hessian is A) - checked
  against the full likelihood's own code path (fused kernels, celerite) for white, AR(1) and GP
  noise, for the fast moment kernel and the column path, and for a partial integration.
* Sampling the reduced problem and drawing the amplitudes exactly (with the importance
  correction) gives the posterior that sampling everything gives.
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from bayes_ves import fit, simulate_curve, simulate_real_like
from bayes_ves.inference.config import ModelSpec, SamplerSettings
from bayes_ves.inference.marginal import MarginalPosterior, importance_ess, pareto_k, resample
from bayes_ves.inference.sampling import fit_spec, posterior_for
from bayes_ves.inference.start import initial_estimate
from bayes_ves.results.states import Amplitudes, PosteriorPath

NOISES = ["gaussian", "ar1", "gp"]


def _curve(noise, n=400, rng=3):
    return simulate_curve(T0=2e-4, K_A=0.08, radius=10e-6, n_points=n, rng=rng, noise_sd=20e-12,
                          ar1_rho=0.6 if noise == "ar1" else 0.0, waves_sd=30e-12 if noise == "gp" else 0.0,
                          waves_length=1e-6)


def _setup(noise, sample=(), radius=10e-6):
    if noise == "gp":
        pytest.importorskip("celerite2")
    c = _curve(noise)
    lp = posterior_for(c, ModelSpec(noise=noise, radius=radius))
    mp = MarginalPosterior(lp, sample=sample)
    start = initial_estimate(lp, polish=False)
    v = mp.unpack(mp.pack(start)[None, :])
    return c, lp, mp, v


def _full_loglike(mp, v, beta):
    """log p(y | phi, beta) from the noise model's own likelihood (not the Gram algebra)."""
    w = {k: np.atleast_1d(a).astype(float) for k, a in v.items()}
    for k, name in enumerate(mp.linear):
        w[name] = np.array([beta[k]])
    w.setdefault("baseline", np.zeros(1))
    return float(mp.noise_model.loglike(mp.force_model, mp.force, w)[0])


@pytest.mark.parametrize("noise", NOISES)
@pytest.mark.parametrize("sample", [(), ("T0",)])
def test_marginal_is_the_gaussian_integral(noise, sample):
    _, _, mp, v = _setup(noise, sample)
    mean, root, logml = mp.conditional(v)
    beta = mean[0]
    cov = root[0] @ root[0].T
    A = np.linalg.inv(cov)
    ll = _full_loglike(mp, v, beta)
    assert set(mp.nuisance_normal) == {"baseline", "tilt"}    # both baseline terms, normal priors

    def lp_nuisance(b):
        """The normal priors of the baseline's offset and tilt at b."""
        out = 0.0
        for name, (mu, prec) in mp.nuisance_normal.items():
            out += 0.5 * math.log(prec / (2 * math.pi)) - 0.5 * prec * (b[mp.linear.index(name)] - mu) ** 2
        return out

    lp_b = lp_nuisance(beta)
    m = len(mp.linear)
    expect = ll + lp_b + 0.5 * m * math.log(2 * math.pi) - 0.5 * np.linalg.slogdet(A)[1]
    assert logml[0] == pytest.approx(expect, abs=1e-6 * abs(expect) + 1e-6)
    # the full log-likelihood (+ baseline priors) is quadratic with Hessian A around beta_hat
    rng = np.random.default_rng(0)
    for _ in range(3):
        d = root[0] @ rng.standard_normal(m)              # one conditional sd away
        lpd = _full_loglike(mp, v, beta + d) + lp_nuisance(beta + d)
        assert lpd - (ll + lp_b) == pytest.approx(-0.5 * d @ A @ d, abs=1e-6 * (1 + abs(lpd)))


@pytest.mark.parametrize("radius", [10e-6, None])
@pytest.mark.parametrize("noise", ["gaussian", "ar1"])
def test_moment_kernel_matches_the_columns(noise, radius, monkeypatch):
    """The fused moment kernel (the basis in scratch columns, summed as vectors) and the column path give the
    same Gram matrices, over rows whose contact offsets span the prior range and whose radii differ."""
    _, _, mp, v = _setup(noise, radius=radius)
    x = mp.pack({k: float(a[0]) for k, a in v.items()})
    rows = x * (1.0 + 0.02 * np.random.default_rng(4).standard_normal((5, x.size)))
    i = mp.names.index("d0")
    rows[:3, i] = [mp.priors["d0"].lo, 0.0, mp.priors["d0"].hi]
    v = mp.unpack(np.vstack([x, rows]))
    fast = mp.gram(v)
    assert np.all(fast[2])
    monkeypatch.setattr(type(mp.force_model), "moments", lambda self, *a, **k: None)
    slow = mp.gram(v)
    np.testing.assert_allclose(fast[0], slow[0], rtol=1e-9, atol=0)
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-12)


@pytest.mark.parametrize("radius", [10e-6, None])
def test_fused_matern_gram_matches_the_columns(radius, monkeypatch):
    """The fused Matérn kernel (basis computed inside the celerite recursion) and the column path
    give the same Gram matrices and log-determinants, over rows of different contact offsets, radii
    and GP parameters - and over runs of rows at one length (the kernel keeps their decay and phase from
    the row before) and at one length and amplitude (it keeps the factorization and the columns (y, 1, tilt))
    whose contact offsets span the prior range (more or fewer points before the contact) and whose radii
    differ.  Each row alone, with nothing kept, gives the same numbers bit for bit."""
    pytest.importorskip("celerite2")
    from bayes_ves import compiled
    if not compiled.INSTALLED:
        pytest.skip("numba not installed: the column path only")
    _, _, mp, v = _setup("gp", radius=radius)
    x = mp.pack({k: float(a[0]) for k, a in v.items()})
    rows = x * (1.0 + 0.02 * np.random.default_rng(5).standard_normal((6, x.size)))
    same = np.repeat(rows[2:3], 4, axis=0)                 # one length, the contact moved
    i = mp.names.index("d0")
    lo, hi = mp.priors["d0"].lo, mp.priors["d0"].hi
    same[:, i] = [lo, 0.5 * (lo + hi), hi, same[0, i]]
    if "radius" in mp.names:
        same[:, mp.names.index("radius")] *= [1.0, 1.1, 0.9, 1.05]
    rows = np.vstack([rows[:3], same, rows[3:]])
    v = mp.unpack(rows)
    fast = mp.gram(v)
    for w in range(rows.shape[0]):
        alone = mp.gram(mp.unpack(rows[w:w + 1]))
        assert np.array_equal(alone[0][0], fast[0][w]) and np.array_equal(alone[1][0], fast[1][w]), w
    monkeypatch.setattr(type(mp.noise_model), "gram_from_table", lambda self, *a, **k: None)
    slow = mp.gram(v)
    assert np.array_equal(fast[2], slow[2])
    scale = np.sqrt(np.einsum("wii->wi", slow[0]))
    np.testing.assert_allclose(fast[0] / (scale[:, :, None] * scale[:, None, :]),
                               slow[0] / (scale[:, :, None] * scale[:, None, :]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-12)


def test_gp_gram_backends_agree():
    pytest.importorskip("celerite2")
    from bayes_ves import compiled
    if not compiled.INSTALLED:
        pytest.skip("numba not installed: one backend only")
    _, _, mp, v = _setup("gp")
    X, _ = mp.columns(v)
    a = mp.noise_model.gp.gram(X, v, backend="numba")
    b = mp.noise_model.gp.gram(X, v, backend="celerite2")
    np.testing.assert_allclose(a[0], b[0], rtol=1e-8)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-10)


def test_gp_gram_equals_dense_algebra():
    """Xᵀ C⁻¹ X and log|C| against the dense covariance (O(N³), small N)."""
    pytest.importorskip("celerite2")
    _, _, mp, v = _setup("gp")
    X, _ = mp.columns(v)
    gram, logdet = mp.noise_model.gram(X, v)
    C = mp.noise_model.gp.dense_covariance(v, 0, offset=False)
    np.testing.assert_allclose(gram[0], X[0].T @ np.linalg.solve(C, X[0]), rtol=1e-6)
    assert logdet[0] == pytest.approx(np.linalg.slogdet(C)[1], rel=1e-9)


def test_importance_tools():
    rng = np.random.default_rng(1)
    assert pareto_k(0.2 * rng.standard_normal((8, 400))) < 0.5
    assert pareto_k(rng.standard_cauchy((8, 400)) * 3) > 0.7
    # systematic resampling reproduces a weighted mean
    x = rng.standard_normal((4, 2000))
    logw = -0.5 * (x - 1.0) ** 2 + 0.5 * x**2                # N(0,1) draws reweighted to N(1,1)
    idx = resample(logw, rng)
    xs = np.take_along_axis(x, idx, axis=1)
    assert abs(xs.mean() - 1.0) < 0.08
    assert 0 < importance_ess(logw) < x.size


def _quantiles(res, names):
    post = res.datatree["posterior"]
    return {n: np.quantile(np.asarray(post[n]).ravel(), [0.05, 0.5, 0.95]) for n in names}


# AR(1) sampled in full with the baseline's tilt mixes slowly along the T0 - tilt ridge (tau ~360 steps for
# log10 T0; 150000 steps left R-hat at 1.07 on one machine); without the tilt it converges in 2000 steps.  So
# AR(1) is compared without the tilt, white noise with it: the tilt's integration is the same algebra.
@pytest.mark.parametrize("noise", ["gaussian", "ar1"])
def test_integrated_matches_brute_force(noise):
    """Same posterior from the integrated sampler and from sampling every parameter: medians and 90 %
    bounds of T0, K_A, d0 agree within a fifth of a posterior sd (Monte Carlo error ~ sd/20)."""
    c = _curve(noise, n=600, rng=11)
    tilt = noise == "gaussian"
    spec = ModelSpec(noise=noise, radius=10e-6, tilt=tilt)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = fit_spec(c, spec, SamplerSettings(linear="integrate", max_draws=4000), seed=1)
        b = fit(c, radius=10e-6, noise=noise, tilt=tilt, linear="sample", max_draws=4000, seed=2, max_steps=40000)
    assert a.diagnostics["linear"]["method"] == "integrated"
    assert b.diagnostics["linear"]["method"] == "sampled"
    assert a.diagnostics["converged"] and b.diagnostics["converged"]
    names = ["T0", "K_A", "d0", "sigma", "baseline"] + (["tilt"] if tilt else ["rho"])
    qa, qb = _quantiles(a, names), _quantiles(b, names)
    for n in names:
        sd = float(b.summary.loc[n, "sd"])
        assert np.all(np.abs(qa[n] - qb[n]) < 0.2 * sd), (n, qa[n], qb[n], sd)
    # fewer steps: the reduced problem mixes faster
    assert a.diagnostics["n_steps"] < b.diagnostics["n_steps"]


def _exact_reference(prior, m, s):
    """log E[pi(a)] for a ~ N(m, s) and the conditional CDF of a, by scipy's adaptive quadrature."""
    from scipy import integrate, stats

    def f(a):
        return np.exp(prior.logpdf(np.array([a]))[0]) * stats.norm.pdf(a, m, s)

    pts = np.geomspace(max(prior.lo, m - 12 * s), min(prior.hi, max(m + 12 * s, prior.lo + 60 * s)), 30)
    pairs = list(itertools.pairwise(pts))
    ref = sum(integrate.quad(f, a, b, limit=200, epsabs=0)[0] for a, b in pairs)

    def cdf(x):
        return sum(integrate.quad(f, a, min(b, x), limit=200, epsabs=0)[0] for a, b in pairs if a < x) / ref

    return math.log(ref), cdf


def test_exact_amplitude_quadrature():
    """The quadrature amplitude: log E[pi(a)] under its conditional normal against scipy's quad (the
    log-posterior's Gauss-Legendre rule and the draws' trapezoid grid), and its draws against the exact
    conditional's quantiles."""
    _, lp, _, _ = _setup("gaussian")
    mp = MarginalPosterior(lp, exact="T0")
    prior = mp.priors["T0"]
    # the last: the normal's bulk entirely below the prior range (a flat-plate fit of a cone curve)
    # then the normal's bulk just inside 9 sd below the prior's floor and above its ceiling, where the range
    # shrank to nothing (log E fell by up to 7 nats) before the range followed the tail
    lo, hi = mp.priors["T0"].lo, mp.priors["T0"].hi
    for m, s in ((3e-5, 1e-5), (2e-4, 4e-6), (-1e-5, 1e-5), (2e-6, 1e-5), (-1.2e-4, 1e-5),
                 (lo - 8.99e-6, 1e-6), (lo - 8.9999e-6, 1e-6), (hi + 8.99e-3, 1e-3)):
        _, _, logE = mp.exact_grid(np.array([m]), np.array([s]))
        ref, cdf = _exact_reference(prior, m, s)
        assert logE[0] == pytest.approx(ref, abs=3e-3), (m, s)              # the draws' trapezoid grid
        assert mp.exact_log_mean(np.array([m]), np.array([s]))[0] == pytest.approx(ref, abs=2e-5), (m, s)
        draws = mp.draw_exact(np.full(20000, m), np.full(20000, s), np.random.default_rng(0))
        for q in (0.1, 0.5, 0.9):
            assert cdf(np.quantile(draws, q)) == pytest.approx(q, abs=0.015), (m, s, q)


def test_near_zero_amplitude_is_exact_and_agrees():
    """T0 within a few sd of zero enters by quadrature; the posterior matches sampling everything."""
    c = simulate_curve(T0=2e-5, K_A=0.08, radius=10e-6, n_points=500, rng=5, noise_sd=200e-12)
    spec = ModelSpec(noise="gaussian", radius=10e-6)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = fit_spec(c, spec, SamplerSettings(linear="integrate", max_draws=4000, method="emcee"), seed=3)
        b = fit_spec(c, spec, SamplerSettings(linear="sample", max_draws=4000), seed=4)
    assert a.diagnostics["linear"]["by_quadrature"] == "T0" and a.diagnostics["linear"]["kept_sampled"] == []
    for n in ("K_A", "d0"):
        sd = float(b.summary.loc[n, "sd"])
        qa, qb = _quantiles(a, [n])[n], _quantiles(b, [n])[n]
        assert np.all(np.abs(qa - qb) < 0.2 * sd), (n, qa, qb)
    qa, qb = _quantiles(a, ["T0"])["T0"], _quantiles(b, ["T0"])["T0"]
    assert np.all(np.abs(np.log10(qa) - np.log10(qb)) < 0.15), (qa, qb)


def test_unreliable_weights_fall_back_to_sampling(monkeypatch):
    """Weights whose Pareto-k exceeds the limit are not used: the fit samples every parameter and says so."""
    import bayes_ves.inference.marginal as marginal
    from bayes_ves.errors import ConvergenceWarning

    monkeypatch.setattr(marginal, "PARETO_K_MAX", -10.0)       # no weights pass
    c = _curve("gaussian", n=300, rng=2)
    with pytest.warns(ConvergenceWarning, match="importance weights .* are unreliable"):
        # every parameter sampled mixes slowly (tau ~180 steps): 20000 steps met the rule on one set of
        # library versions and not on the next (R-hat 1.012); the run stops when it converges
        r = fit(c, radius=10e-6, seed=1, method="emcee", max_steps=60000, noise="gaussian")
    lin = r.diagnostics["linear"]
    assert lin["method"] == Amplitudes.FELL_BACK and lin["pareto_k"] > -10
    assert "log10_T0" in r.settings["sampled"] and r.settings["integrated_out"] == []
    # every parameter sampled (six, correlated; tau ~ 220 steps): the rule is met near 20000 steps on one build,
    # while on another - the last bits of the start differ - the split R-hat of T0 hovers at 1.011-1.013 up to
    # the cap (a fluctuation of order chains / ESS), and the fit says so; anything worse is a failure
    d = r.diagnostics
    assert d["converged"] or (d["n_steps"] == 60000 and float(r.summary["r_hat"].max()) < 1.02), (
        d["n_steps"], r.summary["r_hat"].max())


def test_amplitude_far_below_its_prior_range_is_flagged_not_fatal():
    """A cone curve fitted as a flat plate: K_A's conditional mean lies 8 sd below zero.  The fit runs
    (K_A's prior tail by quadrature) and flags K_A on its bound instead of failing to place walkers."""
    from bayes_ves import FlatPlate

    c = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=300, rng=1, noise_sd=20e-12)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, radius=11.4e-6, indenter=FlatPlate(), seed=1, max_steps=3000)
    assert r.flags.get("K_A") == "on_bound"


def test_amplitude_asked_below_its_prior_floor_enters_by_quadrature():
    """A curve whose K_A (5e-4 N/m, 77 conditional sd above zero) lies below the default prior's floor
    (1e-3 N/m): the conditional normal of K_A lies wholly outside the prior range, so integrating it
    out with importance weights would give all-zero weights (the fit used to fall back to sampling
    everything, and not converge).  Its prior enters by quadrature instead: the fit converges, the
    draws stay inside the prior, and K_A is flagged on its bound."""
    c = simulate_curve(T0=3e-4, K_A=5e-4, radius=10e-6, n_points=800, rng=4, noise_sd=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, radius=10e-6, seed=2, noise="gaussian")
    lin = r.diagnostics["linear"]
    assert lin["method"] == "integrated" and lin["by_quadrature"] == "K_A", lin
    assert r.diagnostics["converged"]
    assert r.summary.loc["K_A", "q05"] >= 1e-3
    assert r.flags.get("K_A") == "on_bound", r.flags


@pytest.mark.parametrize("exact", [None, "T0"])
def test_draws_from_stored_moments_equal_recomputed(exact):
    """The conditional moments the sampler keeps (with_conditional's blobs) give the same draws and
    weights as computing them again, for the normal draw and the quadrature amplitude."""
    _, lp, _, v = _setup("gaussian")
    mp = MarginalPosterior(lp, exact=exact)
    x = mp.pack({k: float(a[0]) for k, a in v.items()})
    rows = x * (1.0 + 0.01 * np.random.default_rng(1).standard_normal((9, x.size)))
    lp_rows, blob = mp.with_conditional(rows)
    np.testing.assert_array_equal(lp_rows, mp(rows))
    a, wa = mp.draw(rows, np.random.default_rng(4))
    b, wb = mp.draw(rows, np.random.default_rng(4), cond=blob)
    np.testing.assert_allclose(wa, wb, rtol=1e-12)
    for name in mp.linear:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12)
    with pytest.raises(FloatingPointError, match="outside the support"):
        mp.draw(rows[:1], np.random.default_rng(4), cond=np.zeros((1, mp.blob_size)))


def test_equal_weights_are_reliable():
    """Every prior entered exactly (one amplitude by quadrature, the other sampled, the baseline
    normal): the importance weights are all equal - Pareto k 0, not 'unreliable' (that fell back to
    sampling everything: 171 s instead of 15 s for the noise-models example's GP fit)."""
    assert pareto_k(np.full((4, 50), -3.2)) == 0.0
    c = simulate_curve(T0=1e-5, K_A=0.005, radius=10e-6, n_points=300, rng=6, noise_sd=60e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, radius=10e-6, seed=1)
    lin = r.diagnostics["linear"]
    assert lin["by_quadrature"] and lin["kept_sampled"], lin
    assert lin["method"] == "integrated" and lin["pareto_k"] == 0.0, lin


@pytest.mark.parametrize("spec", [{"noise": "gp"}, {"noise": "gp", "radius": None}, {"noise": "gp", "tilt": False},
                                  {"noise": "gaussian"}, {"noise": "ar1"}], ids=str)
def test_full_log_posterior_from_the_gaussian_block(spec):
    """The full posterior's density at every parameter (what the deterministic path stores as each draw's lp)
    from the Gram matrix - a Gaussian process's integrated-out offset by Woodbury and the determinant lemma -
    equals calling the full posterior, which factorises the covariance with the offset's term."""
    if spec["noise"] == "gp":
        pytest.importorskip("celerite2")
    c = simulate_real_like(3, n_points=800)
    lp = posterior_for(c, ModelSpec(**spec))
    mp = MarginalPosterior(lp)
    rng = np.random.default_rng(0)
    centre = {"T0": 2e-4, "K_A": 0.05, "radius": 1e-5, "sigma": 5e-12, "gp_sigma": 2e-11, "gp_length": 1e-6,
              "rho": 0.5, "tilt": 1e-6, "baseline": 1e-12}
    names = [p.name for p in lp.params] + mp.linear
    v = {n: centre[n] * (1 + 0.05 * rng.standard_normal(6)) for n in centre if n in names}
    v["d0"] = 1e-8 * rng.standard_normal(6)
    direct = lp(mp.full_rows(v))
    assert np.all(np.isfinite(direct))
    assert np.allclose(mp.full_log_posterior(v), direct, rtol=1e-10, atol=1e-6)


def test_amplitude_prior_floored_at_zero():
    """T0 under a flat prior from zero, T0 ~ Uniform(0, 0.1) N/m: an amplitude near its floor cannot enter by
    quadrature (which is in log T0). With a Gaussian process the deterministic path keeps its importance
    weights (it sent it to quadrature, which raised); emcee samples it from a start inside the prior (the
    least-squares start below zero made the start's polish NaN)."""
    from bayes_ves.priors.distributions import Uniform

    pytest.importorskip("celerite2")
    c = simulate_real_like(1, n_points=600)
    priors = posterior_for(c, ModelSpec(noise="gp")).priors.replace(T0=Uniform(0.0, 0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(c, noise="gp", priors=priors, seed=1)
    assert r.diagnostics["method"]["method"] == PosteriorPath.NESTED_LAPLACE
    assert np.all(r.samples("T0") >= 0)
    w = simulate_curve(T0=2e-5, K_A=0.08, radius=10e-6, n_points=500, rng=5, noise_sd=200e-12)
    priors = posterior_for(w, ModelSpec(radius=10e-6)).priors.replace(T0=Uniform(0.0, 0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(w, radius=10e-6, priors=priors, seed=1, method="emcee", max_steps=4000)
    assert r.diagnostics["linear"]["kept_sampled"] == ["T0"] and r.diagnostics["linear"]["by_quadrature"] is None
    assert np.all(r.samples("T0") >= 0)
