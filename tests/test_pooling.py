"""Hierarchical pooling: recovery, two-stage vs joint, calibration, bad input."""

import warnings

import numpy as np
import pytest
from scipy import stats

from bayes_ves import Cone, fit
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.sampling import ConvergenceWarning
from bayes_ves.population.pooling import PoolingWarning, VesiclePosterior, pool
from bayes_ves.priors.collection import Fixed, LogUniform, Normal, Priors, Uniform

# a wide interim prior for synthetic posteriors (the default fit priors are narrower)
INTERIM = (LogUniform(1e-9, 1.0), LogUniform(1e-5, 1e3))


def _study(rng, groups, n_draws=1000, n_per_group=7):
    """Synthetic posteriors: vesicle truths from the population, Gaussian measurement error."""
    members, labels = [], []
    for g, (mu, tau, err) in groups.items():
        for j in range(n_per_group):
            theta = mu + tau * rng.standard_normal(2)
            obs = theta + err * rng.standard_normal(2)
            members.append(VesiclePosterior(f"{g}{j}", obs + err * rng.standard_normal((n_draws, 2)), INTERIM))
            labels.append(g)
    return members, labels


POP = {"bare": (np.array([-3.15, -1.4]), np.array([0.1, 0.2]), 0.05),
       "actin": (np.array([-3.3, -0.6]), np.array([0.15, 0.4]), 0.05)}


def test_recovers_group_means_and_spreads():
    """Truths inside the posterior intervals: group means in the 90 % interval; spreads, which 12
    vesicles pin down loosely (the sample sd of 12 draws scatters by 20 %), in the 98 % interval.
    How often intervals cover is measured by the calibration tests below."""
    members, labels = _study(np.random.default_rng(4), POP, n_per_group=12)
    r = pool(members, labels, seed=2)
    post = r.datatree["posterior"]
    for g, (mu, tau, _) in POP.items():
        row = r.table.loc[g]
        for i, par in enumerate(("T0", "K_A")):
            assert row[f"mu_log10_{par}_q05"] <= mu[i] <= row[f"mu_log10_{par}_q95"], (g, par)
            lt = np.asarray(post[f"log10_tau_{par}__{g}"]).ravel()
            lo, hi = 10 ** np.quantile(lt, [0.01, 0.99])
            assert lo <= tau[i] <= hi, (g, par, lo, hi)
    c = r.comparison.set_index("parameter")
    assert c.loc["K_A", "contrast"] == "actin - bare"                     # reference: the first group seen
    assert r.groups[0] == "bare"
    assert c.loc["K_A", "p_positive"] > 0.99 and c.loc["K_A", "q05"] > 0
    assert c.loc["K_A", "ratio"] == pytest.approx(10 ** c.loc["K_A", "diff_log10"])
    assert set(r.vesicles["group"]) == {"bare", "actin"} and (r.vesicles["ess"] > 100).all()
    assert r.predictive.loc["actin", "K_A_q95"] > r.predictive.loc["bare", "K_A_q95"]
    assert "P(> 0)" in r.format()


def test_shrinkage_pulls_noisy_vesicles_to_their_group(tmp_path):
    rng = np.random.default_rng(4)
    members, labels = _study(rng, {"g": (np.array([-3.2, -1.3]), np.array([0.05, 0.05]), 0.01)})
    # one vesicle measured badly, far from the group: its shrunken estimate moves towards the group
    members.append(VesiclePosterior("noisy", np.array([-3.2, -0.9]) + 0.4 * rng.standard_normal((1000, 2)), INTERIM))
    labels.append("g")
    r = pool(members, labels, seed=1)
    v = r.vesicles.loc["noisy"]
    group_median = r.table.loc["g", "K_A_median"]
    assert abs(np.log10(v["K_A_pooled"] / group_median)) < 0.5 * abs(np.log10(v["K_A_own"] / group_median))
    path = r.to_netcdf(tmp_path / "pooled.nc")
    import xarray as xr

    back = xr.open_datatree(path, engine="h5netcdf")
    assert "posterior" in back.children and "table" in back.attrs


def test_two_stage_matches_exact_grid():
    """Well-measured vesicles: the hyperposterior of (mu, log10 tau) is known on a grid."""
    theta = np.array([-3.281, -3.188, -3.214, -3.279])
    rng = np.random.default_rng(0)
    members = [VesiclePosterior(f"v{j}", np.column_stack([t + 0.003 * rng.standard_normal(1000),
                                                          -1.3 + 0.003 * rng.standard_normal(1000)]), INTERIM)
               for j, t in enumerate(theta)]
    r = pool(members, ["g"] * 4, seed=1, steps=6000)
    mu = np.linspace(-3.9, -2.6, 1200)[:, None]
    lt = np.linspace(-3, 1, 1200)[None, :]
    tau = 10**lt
    ll = sum(-0.5 * ((t - mu) / tau) ** 2 - np.log(tau) for t in theta) - 0.5 * tau**2 + np.log(tau)
    p = np.exp(ll - ll.max())
    p /= p.sum()
    post = r.datatree["posterior"]
    x = np.asarray(post["mu_log10_T0__g"]).ravel()
    y = np.asarray(post["log10_tau_T0__g"]).ravel()
    for draws, grid, weights in ((x, mu[:, 0], p.sum(1)), (y, lt[0], p.sum(0))):
        cdf = np.cumsum(weights)
        iqr = np.interp(0.75, cdf, grid) - np.interp(0.25, cdf, grid)
        for q in (0.05, 0.25, 0.5, 0.75, 0.95):
            # quantiles (not the sd: the mean's marginal has heavy tails at large spreads); with an
            # ESS of ~5000 the Monte Carlo error is ~0.03 IQR centrally, ~0.15 IQR at 5 % and 95 %.
            # (emcee's biased DE-snooker mixture missed these by 0.3-0.5 IQR.)
            tol = 0.1 if 0.2 < q < 0.8 else 0.3
            assert np.quantile(draws, q) == pytest.approx(np.interp(q, cdf, grid), abs=tol * iqr), q


def test_low_effective_draws_warn():
    rng = np.random.default_rng(5)
    members, labels = _study(rng, {"g": (np.array([-3.2, -1.3]), np.array([0.01, 0.01]), 0.001)}, n_draws=200)
    members.append(VesiclePosterior("wide", np.array([-3.2, -1.3]) + 1.0 * rng.standard_normal((200, 2)), INTERIM))
    labels.append("g")
    with pytest.warns(PoolingWarning, match="wide: only"):
        pool(members, labels, seed=1)


def test_bad_input():
    rng = np.random.default_rng(6)
    members, labels = _study(rng, POP)
    with pytest.raises(ValueError, match="single vesicle"):
        pool(members[:8], labels[:8])
    with pytest.raises(ValueError, match="no group given"):
        pool(members[:2], {"b.nc": "x"})
    with pytest.raises(ValueError, match=r"a\.nc does not exist"):       # a string is a result file
        pool(["a.nc"], {"b.nc": "x"})
    with pytest.raises(ValueError, match="group labels"):
        pool(members, labels[:-1])
    with pytest.raises(ValueError, match="no interim prior"):
        VesiclePosterior("fixed", np.zeros((100, 2)) - 3, (Fixed(1e-3), INTERIM[1]))
    with pytest.raises(ValueError, match="outside their interim prior"):
        VesiclePosterior("out", np.full((100, 2), 3.0), INTERIM)
    with pytest.raises(ValueError, match="method"):
        pool(members, labels, method="magic")


def _fits(n, seed):
    rng = np.random.default_rng(seed)
    pri = Priors(T0=LogUniform(1e-5, 1e-2), K_A=LogUniform(1e-3, 1.0), d0=Uniform(-3e-7, 3e-7),
                 sigma=LogUniform(1e-12, 1e-9), radius=Fixed(10e-6), half_angle_deg=Fixed(18.0),
                 baseline=Normal(0.0, 1e-10))
    results = []
    for k in range(n):
        T0 = 10 ** rng.normal(-3.2, 0.1)
        KA = 10 ** rng.normal(-1.4, 0.15)
        curve = simulate_curve(T0=T0, K_A=KA, radius=10e-6, indenter=Cone(18), n_points=400, max_depth_m=5e-6,
                               noise_sd=20e-12, d0=rng.uniform(-1e-7, 1e-7), rng=rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            results.append(fit(curve, priors=pri, seed=k, max_draws=1000, noise="gaussian"))
    return results


def _two_stage_and_joint(joint_steps):
    results = _fits(4, seed=9)
    labels = ["g"] * 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        two = pool(results, labels, seed=1, steps=3000)
        joint = pool(results, labels, method="joint", seed=2, steps=joint_steps)
    a, b = two.datatree["posterior"], joint.datatree["posterior"]
    return [(name, np.asarray(a[name]).ravel(), np.asarray(b[name]).ravel()) for name in a.data_vars]


def test_two_stage_agrees_with_joint_reduced():
    """The default suite's version of :func:`test_two_stage_agrees_with_joint`: the joint run at 1500 steps (12000
    iterations, a third of the full test's 130 s) is not yet converged in its spreads (the group mean of T0's sd
    0.69 of the two-stage one), so only the centres are held to the full test's 0.15 sd and the spreads to a
    factor of 1.6 either way (a joint mode that lost a vesicle or a group's spread moves both by more)."""
    for name, x, y in _two_stage_and_joint(1500):
        pooled = np.sqrt(0.5 * (x.var() + y.var()))
        assert abs(x.mean() - y.mean()) < 0.15 * pooled + 0.01, name
        assert 1 / 1.6 < np.std(x) / np.std(y) < 1.6, name


@pytest.mark.slow
def test_two_stage_agrees_with_joint():
    """Four well-measured vesicles (the joint run then centres T0 and K_A and mixes well).

    With weakly measured K_A and so few vesicles the spread's lower tail is a funnel that
    emcee explores slowly in the joint mode; the two-stage method has no such problem."""
    for name, x, y in _two_stage_and_joint(4000):
        # Monte Carlo error of the difference of means (ESS ~ draws / (2 tau))... plus the two-stage
        # method's importance-sampling error: 0.15 posterior sd is well above both here
        assert abs(x.mean() - y.mean()) < 0.15 * np.sqrt(0.5 * (x.var() + y.var())) + 0.01, name
        assert np.std(x) == pytest.approx(np.std(y), rel=0.25), name


def _coverage(n_studies, seed):
    rng = np.random.default_rng(seed)
    hits, n = 0, 0
    for s in range(n_studies):
        # population drawn from the hyperprior's bulk; 6 vesicles per group
        pop = {g: (np.array([rng.uniform(-3.6, -2.8), rng.uniform(-1.8, -0.4)]),
                   np.abs(rng.normal(0, 0.3, 2)) + 0.03, 0.05) for g in ("a", "b")}
        members, labels = [], []
        for g, (mu, tau, err) in pop.items():
            for j in range(6):
                theta = mu + tau * rng.standard_normal(2)
                obs = theta + err * rng.standard_normal(2)
                members.append(VesiclePosterior(f"{g}{j}", obs + err * rng.standard_normal((400, 2)), INTERIM))
                labels.append(g)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PoolingWarning)
            r = pool(members, labels, seed=s, steps=1500)
        for g, (mu, _, _) in pop.items():
            row = r.table.loc[g]
            for i, par in enumerate(("T0", "K_A")):
                hits += int(row[f"mu_log10_{par}_q05"] <= mu[i] <= row[f"mu_log10_{par}_q95"])
                n += 1
    return hits, n


def test_calibration_reduced():
    hits, n = _coverage(6, seed=11)
    lo, hi = stats.binom.interval(0.99, n, 0.9)
    assert lo <= hits <= hi, f"{hits} of {n} 90 % intervals of group means cover the truth"


@pytest.mark.slow
def test_calibration_full():
    hits, n = _coverage(25, seed=12)
    lo, hi = stats.binom.interval(0.99, n, 0.9)
    assert lo <= hits <= hi, f"{hits} of {n} 90 % intervals of group means cover the truth"


# -- the two-stage hyperposterior: importance sampling, its fallback, the ensemble rule ---------------------------

def _diag(r):
    return r.diagnostics


def test_importance_sampling_agrees_with_emcee(monkeypatch):
    """The default path (importance sampling) and emcee give the same hyperposterior: quantiles of
    the group means within 0.1 (median) and 0.15 (5 %, 95 %) posterior sd; both runs have a few
    thousand effective draws (Monte Carlo error of a difference of 5 % quantiles ~0.05 sd)."""
    from bayes_ves.population import pooling

    monkeypatch.setattr(pooling, "MIN_IMPORTANCE_ESS", 3000.0)       # a more precise answer than the default's
    members, labels = _study(np.random.default_rng(21), POP, n_draws=500, n_per_group=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        imp = pool(members, labels, seed=3, importance_draws=16000)
        mc = pool(members, labels, seed=4, sampler="emcee", steps=3000)
    assert _diag(imp)["method"] == "importance" and _diag(imp)["fallback_reason"] is None
    assert _diag(imp)["pareto_k"] <= 0.7 and _diag(imp)["importance_ess"] >= 3000
    assert _diag(mc)["method"] == "emcee" and _diag(mc)["converged"]
    a, b = imp.datatree["posterior"], mc.datatree["posterior"]
    for name in [v for v in a.data_vars if v.startswith("mu_")]:
        x, y = np.asarray(a[name]).ravel(), np.asarray(b[name]).ravel()
        sd = np.std(y)
        for q, tol in ((0.05, 0.15), (0.5, 0.1), (0.95, 0.15)):
            assert abs(np.quantile(x, q) - np.quantile(y, q)) < tol * sd, (name, q)
        assert np.std(x) == pytest.approx(sd, rel=0.1), name
    assert "importance sampling, Pareto k-hat" in imp.format() and "hyperposterior: emcee" in mc.format()


def test_importance_fallback_is_recorded_and_printed():
    members, labels = _study(np.random.default_rng(22), {"g": POP["bare"]}, n_draws=300, n_per_group=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        r = pool(members, labels, seed=1, importance_draws=16, steps=500)     # far too few draws for ESS 1000
    d = _diag(r)
    assert d["method"] == "emcee" and d["converged"]
    assert "importance ESS" in d["fallback_reason"] and d["importance_ess"] < 1000 and d["n_draws"] == 8 * 16 // 2
    assert d["nested_rhat"] <= 1.01 and d["wall_time_s"] > 0 and d["sampling_time_s"] > 0
    assert "fell back from importance sampling unreliable (" in r.format() and "ESS 0 < 1000" in r.format()
    import json

    assert json.loads(r.datatree.attrs["diagnostics"])["fallback_reason"] == d["fallback_reason"]
    with pytest.raises(ValueError, match="sampler="):
        pool(members, labels, sampler="grid")


def test_importance_sampling_is_reproducible_from_the_seed():
    members, labels = _study(np.random.default_rng(23), POP, n_draws=300, n_per_group=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        a, b = (pool(members, labels, seed=7) for _ in range(2))
        c = pool(members, labels, seed=8)
    assert _diag(a)["method"] == "importance"
    np.testing.assert_allclose(a.table.to_numpy(float), b.table.to_numpy(float), rtol=1e-9)
    np.testing.assert_allclose(a.vesicles.drop(columns="group").to_numpy(float),
                               b.vesicles.drop(columns="group").to_numpy(float), rtol=1e-9)
    assert not np.allclose(a.table.to_numpy(float), c.table.to_numpy(float), rtol=1e-9, atol=0)
    # the same answer within Monte Carlo error
    assert a.table.loc["bare", "mu_log10_K_A"] == pytest.approx(c.table.loc["bare", "mu_log10_K_A"], abs=0.03)


def test_fused_kernel_matches_numpy():
    """The pooling's fused per-vesicle kernel and its numpy path (bayes_ves.compiled.disabled) give the same
    hyperposterior, with unequal draw counts per vesicle."""
    from bayes_ves import compiled

    if not compiled.INSTALLED:
        pytest.skip("numba is not installed (extra 'fast'): the numpy path is the only one")
    members, labels = _study(np.random.default_rng(24), {"g": POP["actin"]}, n_draws=120, n_per_group=4)
    members.append(VesiclePosterior("odd", members[0].samples[:77] + 0.1, INTERIM))     # unequal draw counts
    labels.append("g")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        fast = pool(members, labels, seed=3)
        with compiled.disabled():
            slow = pool(members, labels, seed=3)
    assert _diag(fast)["method"] == _diag(slow)["method"]
    np.testing.assert_allclose(fast.table.to_numpy(float), slow.table.to_numpy(float), rtol=1e-7, atol=1e-12)


def test_nested_rhat():
    from bayes_ves.inference.engine import nested_rhat

    rng = np.random.default_rng(0)
    chain = rng.standard_normal((400, 32, 2))
    assert nested_rhat(chain) < 1.01
    chain[:, :8, 1] += 1.0                                   # one superchain of walkers elsewhere
    assert nested_rhat(chain) > 1.05
    with pytest.raises(ValueError, match="superchains"):
        nested_rhat(chain[:, :3])


def _quantiles_on_grid(obs, err, q=(0.05, 0.5, 0.95)):
    """The two-stage hyperposterior of one group and parameter in expectation over the vesicles' normal draws
    (each term N(obs_j; mu, tau² + err²)), uniform mu, half-normal tau (1 dex) in log10 tau on [-3, 1], by
    quadrature: the quantiles of mu and of log10 tau."""
    mu = obs.mean() + 0.02 * np.sinh(np.linspace(-7.0, 7.0, 4001))     # fine at the core, out to +-11 dex
    lt = np.linspace(-3.0, 1.0, 2001)
    tau = 10.0 ** lt
    var = tau[:, None, None] ** 2 + err**2                                   # (tau, 1, 1)
    ll = (-0.5 * (obs[None, None, :] - mu[None, :, None]) ** 2 / var - 0.5 * np.log(var)).sum(axis=2)
    lp = ll + np.log(tau)[:, None] - 0.5 * tau[:, None] ** 2
    p = np.exp(lp - lp.max()) * np.gradient(mu)[None, :]                    # mass per node (tau, mu)

    def quant(marg, x):
        c = np.cumsum(marg) / marg.sum()
        return np.interp(q, c, x)

    return quant(p.sum(axis=0), mu), quant(p.sum(axis=1), lt)


def test_small_groups_below_their_errors_are_no_funnel():
    """Three vesicles a group, every one at the group's value (spread 0), measured to 0.01 dex: the spread's
    posterior runs from 10^-3 dex to the errors, and the group mean's width follows it (a funnel).  The
    importance sampler, in coordinates that centre the mean on its conditional given the spread, takes it
    (it fell back to 70 s of an unconverged emcee) and agrees with quadrature of the same model."""
    rng = np.random.default_rng(5)
    err = 0.01
    truth = {"a": np.array([-3.3, -1.5]), "b": np.array([-3.0, -1.5])}
    members, labels, obs = [], [], {}
    for g, mu in truth.items():
        obs[g] = mu + err * rng.standard_normal((3, 2))
        for j in range(3):
            members.append(VesiclePosterior(f"{g}{j}", obs[g][j] + err * rng.standard_normal((1000, 2)), INTERIM))
            labels.append(g)
    r = pool(members, labels, seed=3)
    d = r.diagnostics
    assert d["method"] == "importance" and d["fallback_reason"] is None
    assert d["pareto_k"] <= 0.7 and d["importance_ess"] >= 1000
    post = r.datatree["posterior"]
    for g in truth:
        for i, par in enumerate(("T0", "K_A")):
            q_mu, q_tau = _quantiles_on_grid(obs[g][:, i], err)
            x = np.asarray(post[f"mu_log10_{par}__{g}"]).ravel()
            got = np.quantile(x, (0.05, 0.5, 0.95))
            # in its sd, were it normal: the median within 0.1, the 5 and 95 % within 0.5 (its tails are long: at
            # an importance ESS of 1300 the 5 % quantile moves by 0.35 between seeds; 64000 draws agree to 0.1)
            scale = (q_mu[2] - q_mu[0]) / 3.29
            assert np.all(np.abs(got - q_mu) < np.array([0.5, 0.1, 0.5]) * scale), (g, par, got, q_mu)
            t = np.asarray(post[f"log10_tau_{par}__{g}"]).ravel()
            got_t = np.quantile(t, (0.05, 0.5, 0.95))
            assert np.all(np.abs(got_t - q_tau) < np.array([0.3, 0.15, 0.3]) * t.std()), (g, par, got_t, q_tau)
