"""Gaussian-process noise (celerite2): exact algebra against dense matrices, then inference."""

import math
import sys

import numpy as np
import pytest
from scipy import linalg, stats

pytest.importorskip("celerite2", reason="the Gaussian-process noise model needs the 'gp' extra (celerite2)")

from bayes_ves import Cone, fit
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.errors import BadValueError
from bayes_ves.inference.checks import lag1
from bayes_ves.inference.default_priors import default_priors
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.noise.gp_algebra import MATERN_EPS_REL, GPNoise
from bayes_ves.physics.forward import ForwardModel

from support import quiet_fit

PARAMS = {"sigma": np.array([20e-12, 5e-12, 80e-12]), "gp_sigma": np.array([50e-12, 1e-10, 1e-13]),
          "gp_length": np.array([0.3e-6, 2e-6, 1e-8]), "ripple_sigma": np.array([30e-12, 1e-11, 2e-10]),
          "ripple_period": np.array([1e-6, 0.5e-6, 3e-6]), "ripple_q": np.array([10.0, 3.0, 80.0])}


def _depth(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return rng.permutation(np.sort(rng.uniform(-0.5e-6, 5e-6, n)))       # unsorted, like real tip positions


def _dense_reference(depth, v, k, ripple):
    """The covariance written out from the kernel formulas (not celerite2's terms)."""
    tau = np.abs(depth[:, None] - depth[None, :])
    x = math.sqrt(3) * tau / v["gp_length"][k]
    K = v["gp_sigma"][k] ** 2 * (1 + x) * np.exp(-x)
    if ripple:
        # SHO with Q > 1/2 (Foreman-Mackey et al. 2017, eq. 23); sigma² = S0 w0 Q
        w0, Q, s = 2 * math.pi / v["ripple_period"][k], v["ripple_q"][k], v["ripple_sigma"][k]
        eta = math.sqrt(1 - 1 / (4 * Q**2))
        K = K + s**2 * np.exp(-w0 * tau / (2 * Q)) * (np.cos(eta * w0 * tau)
                                                       + np.sin(eta * w0 * tau) / (2 * eta * Q))
    return K + v["sigma"][k] ** 2 * np.eye(depth.size)


@pytest.mark.parametrize("ripple", [False, True])
def test_likelihood_matches_dense_gaussian(ripple):
    depth = _depth()
    gp = GPNoise(depth, ripple=ripple)
    rng = np.random.default_rng(1)
    r = rng.standard_normal((3, depth.size)) * 60e-12
    ll = gp.loglike(r, PARAMS)
    for k in range(3):
        K = _dense_reference(depth, PARAMS, k, ripple)
        ref = stats.multivariate_normal(np.zeros(depth.size), K).logpdf(r[k])
        # celerite2's Matérn-3/2 is an approximation (eps); 1e-6 relative covers it and the algebra
        assert ll[k] == pytest.approx(ref, rel=1e-6, abs=1e-6), (k, ll[k], ref)
        assert np.allclose(gp.dense_covariance(PARAMS, k), K, rtol=0, atol=1e-6 * K[0, 0])
    # the pointwise terms are the sequential conditionals: they sum to the likelihood ...
    pw = gp.pointwise(r, PARAMS)
    assert np.allclose(pw.sum(axis=1), ll, rtol=1e-12, atol=1e-9)
    # ... and the one at the smallest depth is its marginal density
    i0 = int(np.argmin(depth))
    K = gp.dense_covariance(PARAMS, 0)
    assert pw[0, i0] == pytest.approx(stats.norm(0, math.sqrt(K[i0, i0])).logpdf(r[0, i0]), rel=1e-10)
    # and each equals the conditional density from the dense Cholesky factor of the sorted covariance
    o = np.argsort(depth, kind="stable")
    L = linalg.cholesky(K[np.ix_(o, o)], lower=True)
    z = linalg.solve_triangular(L, r[0, o], lower=True)
    dense_terms = stats.norm.logpdf(z) - np.log(np.diag(L))
    assert np.allclose(pw[0, o], dense_terms, rtol=1e-8, atol=1e-8)


def test_matern_approximation_error():
    """celerite2's Matérn-3/2 term is an approximation; with eps = MATERN_EPS_REL sqrt(3)/l it stays
    within 1e-7 of the exact kernel (unit variance) at every length."""
    from celerite2 import terms

    worst = 0.0
    for rho in np.geomspace(1e-4, 1.0, 9):          # lengths in units of the span
        tau = np.linspace(0, 1, 20001)
        x = math.sqrt(3) * tau / rho
        exact = (1 + x) * np.exp(-x)
        approx = terms.Matern32Term(sigma=1.0, rho=rho, eps=MATERN_EPS_REL * math.sqrt(3) / rho).get_value(tau)
        worst = max(worst, float(np.max(np.abs(approx - exact))))
    assert worst < 1e-7, worst


def test_sample_has_the_model_covariance():
    depth = _depth(40, seed=3)
    for ripple in (False, True):
        gp = GPNoise(depth, ripple=ripple)
        v = {k: np.repeat(a[:1], 40000) for k, a in PARAMS.items()}
        draws = gp.sample(v, np.random.default_rng(4))
        K = gp.dense_covariance(PARAMS, 0)
        C = draws.T @ draws / draws.shape[0]
        # standard error of a covariance entry: sqrt((K_ii K_jj + K_ij²) / n) <= sqrt(2/n) K_00 = 0.7 %
        assert np.max(np.abs(C - K)) < 6 * math.sqrt(2 / 40000) * np.max(np.diag(K))


@pytest.mark.parametrize("ripple", [False, True])
def test_compiled_sample_is_celerite2s(ripple):
    """The fused draw (factorization and L z in one numba pass) gives celerite2's draws from the same normals,
    over rows of different parameters; a covariance that does not factor is an error naming its row."""
    from bayes_ves import compiled
    if not compiled.INSTALLED:
        pytest.skip("numba not installed: celerite2 only")
    gp = GPNoise(_depth(300, seed=5), ripple=ripple)
    rng = np.random.default_rng(8)
    v = {k: a[:1] * np.exp(0.3 * rng.standard_normal(6)) for k, a in PARAMS.items()}
    fast = gp.sample(v, np.random.default_rng(2))
    with compiled.disabled():
        slow = gp.sample(v, np.random.default_rng(2))
    scale = np.sqrt(np.mean(slow**2, axis=1, keepdims=True))
    np.testing.assert_allclose(fast / scale, slow / scale, rtol=0, atol=1e-9)
    bad = {**v, "gp_sigma": np.where(np.arange(6) == 4, np.nan, v["gp_sigma"])}
    with pytest.raises(BadValueError, match="row 4"):
        gp.sample(bad, np.random.default_rng(2))


def test_offset_is_integrated_out_exactly():
    """With offset_sd the likelihood is the offset-free one integrated against N(0, sd²) (checked by
    quadrature), and offset_draws follow the dense Gaussian conditional."""
    from scipy import integrate

    depth = _depth(120, seed=9)
    v = {k: a[:1] for k, a in PARAMS.items()}
    sd = 3e-10
    plain, marg = GPNoise(depth, ripple=True), GPNoise(depth, ripple=True, offset_sd=sd)
    r = plain.sample(v, np.random.default_rng(10)) + 2e-10        # an offset of 2/3 sd
    ll_plain = lambda b: plain.loglike(r - b, v, backend="celerite2")[0]      # noqa: E731
    peak = ll_plain(2e-10)
    dens = lambda b: math.exp(ll_plain(b) - peak) * stats.norm(0, sd).pdf(b)  # noqa: E731
    val, _ = integrate.quad(dens, -6 * sd, 6 * sd, points=[2e-10], epsabs=0, epsrel=1e-11, limit=200)
    expected = peak + math.log(val)
    from bayes_ves import compiled

    for backend in ("celerite2", "numba") if compiled.INSTALLED else ("celerite2",):
        assert marg.loglike(r, v, backend=backend)[0] == pytest.approx(expected, abs=1e-6)
    K = marg.dense_covariance(v, 0)
    Ki = np.linalg.inv(K)
    one = np.ones(depth.size)
    mean, var = sd**2 * one @ Ki @ r[0], sd**2 - sd**4 * one @ Ki @ one
    assert marg.offset_draws(r, v, None)[0] == pytest.approx(mean, rel=1e-8)
    draws = np.array([marg.offset_draws(r, v, np.random.default_rng(i))[0] for i in range(4000)])
    assert abs(draws.mean() - mean) < 4 * math.sqrt(var / 4000)
    assert draws.std() == pytest.approx(math.sqrt(var), rel=0.05)


def test_innovations_are_white_for_gp_noise():
    depth = _depth(2000, seed=5)
    gp = GPNoise(depth, ripple=True)
    v = {k: a[:1] for k, a in PARAMS.items()}
    r = gp.sample(v, np.random.default_rng(6))
    raw = r[0, np.argsort(depth, kind="stable")]
    z = gp.innovations(r, v)[0]
    assert lag1(raw) > 0.5                     # the noise itself is strongly correlated
    assert abs(lag1(z)) < 3 / math.sqrt(2000)  # its innovations are white ...
    assert np.std(z) == pytest.approx(1.0, abs=0.05)   # ... with unit variance


def test_conditional_mean_recovers_the_waves():
    """Waves well above the white floor are recovered by the process' conditional mean, and it
    equals the dense formula K_gp (K_gp + sigma² I)⁻¹ r."""
    depth = _depth(400, seed=11)
    gp = GPNoise(depth, ripple=False)
    v = {"sigma": np.array([10e-12]), "gp_sigma": np.array([100e-12]), "gp_length": np.array([0.5e-6])}
    rng = np.random.default_rng(12)
    K = gp.dense_covariance(v, 0)
    Kgp = K - v["sigma"][0] ** 2 * np.eye(depth.size)
    waves = np.linalg.cholesky(Kgp + 1e-30 * np.eye(depth.size)) @ rng.standard_normal(depth.size)
    r = waves + rng.normal(0, 10e-12, depth.size)
    m = gp.conditional_mean(r, v)
    assert np.allclose(m, Kgp @ np.linalg.solve(K, r), rtol=0, atol=1e-6 * 100e-12)
    assert np.sqrt(np.mean((m - waves) ** 2)) < 0.5 * 10e-12       # better than the white floor itself


def test_bad_input_and_priors():
    with pytest.raises(ValueError, match="two distinct depths"):
        GPNoise(np.zeros(10), ripple=False)
    with pytest.raises(ValueError, match="NaN"):
        GPNoise(np.array([0.0, np.nan, 1.0]), ripple=False)
    with pytest.raises(ValueError, match="depth_step"):
        default_priors(5e-6, radius=1e-5, gp="gp")
    with pytest.raises(ValueError, match="gp='matern'"):
        default_priors(5e-6, radius=1e-5, gp="matern", depth_step=1e-9)
    p = default_priors(5e-6, radius=1e-5, gp="gp_ripple", depth_step=2.5e-9)
    assert (p.gp_length.lo, p.gp_length.hi) == (5e-9, 5e-6)
    assert (p.ripple_period.lo, p.ripple_period.hi) == (1e-8, 5e-6)
    c = simulate_curve(T0=5e-4, K_A=0.05, radius=10e-6, n_points=200, rng=0)
    with pytest.raises(ValueError, match="needs priors for"):
        LogPosterior(c, ForwardModel(Cone(18)), default_priors(5.5e-6, radius=1e-5, noise="gaussian"), noise="gp")


def test_missing_celerite2_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "celerite2", None)          # makes `import celerite2` fail
    c = simulate_curve(T0=5e-4, K_A=0.05, radius=10e-6, n_points=200, rng=0)
    with pytest.raises(ValueError, match=r"a requirement of bayes_ves .* pip install celerite2"):
        fit(c, noise="gp")


_fit = quiet_fit


def _wavy(seed, n=200, ripple=0.0):
    """Slow waves (squared-exponential, not the Matérn-3/2 the model assumes) on a white floor."""
    rng = np.random.default_rng(seed)
    KA = 10 ** rng.uniform(-1.6, -1.0)
    T0 = 10 ** rng.uniform(-3.5, -3.0)
    c = simulate_curve(T0=T0, K_A=KA, radius=rng.uniform(9e-6, 13e-6), n_points=n, max_depth_m=5e-6,
                       noise_sd=30e-12, waves_sd=120e-12, waves_length=0.3e-6, ripple_amplitude=ripple,
                       ripple_period=1.3e-6, d0=rng.uniform(-1e-7, 1e-7), rng=rng)
    return c, T0, KA


def _coverage(n, seed):
    """90 % intervals of K_A and T0 on wavy curves: the GP model covers at the nominal rate
    (99 % binomial bounds); the white model does not."""
    hits = {"gaussian": 0, "gp": 0}
    for i in range(n):
        c, T0, KA = _wavy(seed + i)
        for noise in hits:
            r = _fit(c, seed=i, noise=noise, max_steps=30000)
            ok = all(r.summary.loc[p, "q05"] <= t <= r.summary.loc[p, "q95"] for p, t in (("K_A", KA), ("T0", T0)))
            hits[noise] += int(ok)
            if noise == "gp":
                assert not r.diagnostics["checks"]["structured"], r.diagnostics["checks"]
            else:
                assert r.diagnostics["checks"]["structured"]
                assert any("noise='gp'" in w for w in r.warnings)
    # both parameters inside: nominal rate >= 0.8 (0.9 each, positively dependent)
    lo, _ = stats.binom.interval(0.99, n, 0.8)
    print(f"GP coverage: {hits} of {n} (99 % bound >= {lo:.0f})")
    assert hits["gp"] >= lo, hits
    assert hits["gaussian"] <= hits["gp"] - max(2, n // 4), hits
    return hits


def test_gp_coverage_reduced():
    _coverage(4, seed=100)


@pytest.mark.slow
def test_gp_coverage_full():
    _coverage(30, seed=200)


def test_gp_fit_pipeline_and_cli(tmp_path, capsys):
    """A short GP fit end to end: parameters with units, stored conditional terms, netCDF, plots,
    compare and the command line (a plumbing test; the statistics are tested above)."""
    from bayes_ves.cli import main
    from bayes_ves.plots import plot_corner, plot_fit
    from bayes_ves.results.compare import compare
    from bayes_ves.results.result import load_result

    csv = tmp_path / "wavy.csv"
    assert main(["simulate", str(csv), "--T0", "0.5mN/m", "--K-A", "0.05", "--radius", "10um", "--points", "200",
                 "--max-depth", "5um", "--noise", "30pN", "--waves", "100pN", "--waves-length", "0.3um",
                 "--ripple", "60pN", "--ripple-period", "1.2um", "--seed", "2"]) == 0
    assert "slow waves of sd 100 pN" in capsys.readouterr().out
    out = tmp_path / "out"
    assert main(["fit", str(csv), "--noise", "gp_ripple", "--seed", "1", "--max-steps", "1500", "--out",
                 str(out), "--no-plots"]) == 0
    r = load_result(out / "wavy.nc")
    assert r.settings["noise"] == "gp_ripple"
    # T0, K_A and the baseline were integrated out of the likelihood and drawn afterwards: still in
    # the results (an amplitude near zero may stay sampled)
    assert "baseline" in r.settings["integrated_out"] and "baseline" not in r.settings["sampled"]
    assert "K_A" in r.settings["integrated_out"] or "log10_K_A" in r.settings["sampled"]
    assert "baseline" in r.summary.index and r.draws()["baseline"].size == r.draws()["T0"].size
    for name, unit in (("gp_sigma", "N"), ("gp_length", "m"), ("ripple_sigma", "N"), ("ripple_period", "m"),
                       ("ripple_q", "1")):
        assert r.summary.loc[name, "unit"] == unit
        assert r.summary.loc[name, "q05"] > 0
    ll = r.datatree["log_likelihood"]["force"].values
    assert ll.shape[-1] == 200 and np.all(np.isfinite(ll))
    plot_fit(r)
    plot_corner(r)
    w = _fit(r.curve, seed=1, max_steps=1500)
    table = compare({"gp": r, "white": w})
    assert "smaller depths" in table.loc["gp", "note"]
    assert main(["compare", str(out / "wavy.nc"), str(w.to_netcdf(tmp_path / "w.nc"))]) == 0
    assert "Gaussian-process fits enter with conditional" in capsys.readouterr().out


@pytest.mark.parametrize("ripple", [False, True])
def test_fused_kernel_matches_celerite2(ripple):
    from bayes_ves import compiled

    if not compiled.INSTALLED:
        pytest.skip("numba is not installed (extra 'fast'): the celerite2 path is the only one")
    depth = _depth(500, seed=7)
    gp = GPNoise(depth, ripple=ripple)
    rng = np.random.default_rng(8)
    # 40 parameter rows spread over the default prior ranges
    v = {"sigma": 10 ** rng.uniform(-11.5, -10, 40), "gp_sigma": 10 ** rng.uniform(-13, -9, 40),
         "gp_length": 10 ** rng.uniform(-8, -5.3, 40), "ripple_sigma": 10 ** rng.uniform(-13, -9.5, 40),
         "ripple_period": 10 ** rng.uniform(-7.5, -5.3, 40), "ripple_q": 10 ** rng.uniform(0, 2, 40)}
    r = rng.standard_normal((40, 500)) * 1e-10
    a = gp.loglike(r, v, backend="numba")
    b = gp.loglike(r, v, backend="celerite2")
    assert np.all(np.isfinite(b))
    # the two round differently at large amplitude ratios (gp_sigma/sigma ~ 200 at short lengths):
    # there celerite2 is off the dense reference by up to 4e-4, the fused kernel by 1e-5
    assert np.allclose(a, b, rtol=2e-7, atol=1e-6), np.max(np.abs(a - b) / np.abs(b))
    worst = np.argsort(-np.abs(a - b))[:4]
    for k in worst:
        ref = stats.multivariate_normal(np.zeros(500), gp.dense_covariance(v, k)).logpdf(r[k])
        assert abs(a[k] - ref) <= 1e-8 * abs(ref) + 1e-6 or abs(a[k] - ref) < abs(b[k] - ref), (k, a[k], b[k], ref)


def test_the_gaussian_process_is_the_default_everywhere():
    """One default noise model (bayes_ves.noise.DEFAULT_NOISE) for the library, its building blocks, the command
    line and batches - not one place left on white noise."""
    import inspect

    import bayes_ves as bv
    from bayes_ves.batch.run import fit_many
    from bayes_ves.cli import build_parser
    from bayes_ves.inference.default_priors import prior_names
    from bayes_ves.noise import DEFAULT_NOISE, NOISE_MODELS

    assert DEFAULT_NOISE == "gp" and DEFAULT_NOISE in NOISE_MODELS
    assert inspect.signature(fit).parameters["noise"].default == DEFAULT_NOISE
    assert inspect.signature(LogPosterior).parameters["noise"].default == DEFAULT_NOISE
    assert bv.ModelSpec().noise == DEFAULT_NOISE
    assert build_parser().parse_args(["fit", "x.csv"]).noise == DEFAULT_NOISE
    assert "noise" not in inspect.signature(fit_many).parameters          # passed on to fit: its default
    assert {"gp_sigma", "gp_length"} <= set(prior_names())
    c = simulate_curve(T0=5e-4, K_A=0.05, radius=10e-6, n_points=200, rng=0)
    p = default_priors(float(np.ptp(c.depth)), radius=1e-5, depth_step=float(np.median(np.diff(c.depth))))
    assert p == bv.ModelSpec(radius=1e-5).priors_for(c)                   # the same priors by both roads
    # white-noise priors given to a default fit: refused, with the model they fit and both fixes
    white = default_priors(float(np.ptp(c.depth)), radius=1e-5, noise="gaussian")
    with pytest.raises(ValueError, match=r"missing \['gp_sigma', 'gp_length'\]: these priors are for "
                                         r"noise='gaussian' - pass noise='gaussian'.*priors_for\(curve\)"):
        fit(c, priors=white)
    with pytest.raises(ValueError, match=r"depth_step=None .* the Gaussian-process noise \(the default\)"):
        default_priors(float(np.ptp(c.depth)), radius=1e-5)
