"""The vectorized log-posterior against straightforward formulas."""

import numpy as np
import pytest
from scipy import stats

from bayes_ves import Cone
from bayes_ves import force_curve as exact_force
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.default_priors import default_priors
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.physics.forward import ForwardModel


@pytest.fixture(scope="module")
def curve():
    return simulate_curve(T0=7.6e-4, K_A=0.026, radius=11.4e-6, n_points=400, d0=5e-8, rng=0)


def _post(curve, **kw):
    kw.setdefault("noise", "student" if kw.get("student_t") else "gaussian")
    pri = default_priors(float(np.ptp(curve.depth)), radius=curve.radius, **kw)
    return LogPosterior(curve, ForwardModel(Cone(18)), pri, noise="student" if kw.get("student_t") else "gaussian")


def _theta(lp, n=6, seed=0):
    rng = np.random.default_rng(seed)
    base = {"T0": 7.6e-4, "K_A": 0.026, "d0": 5e-8, "sigma": 2e-11, "baseline": 1e-12, "tilt": 3e-5, "nu": 5.0}
    rows = []
    for _ in range(n):
        v = {k: val * (1 + 0.05 * rng.standard_normal()) if k != "d0" else val + 1e-8 * rng.standard_normal()
             for k, val in base.items()}
        rows.append(lp.pack(v))
    return np.array(rows)


def _model_force(curve, v, exact=False):
    if exact:
        return exact_force(np.clip(curve.depth - v["d0"], 0, None), T0=v["T0"], K_A=v["K_A"], radius=curve.radius,
                           indenter=Cone(18)) + v["baseline"] + v["tilt"] * curve.depth
    fm = ForwardModel(Cone(18))
    return fm.force(curve.depth - v["d0"], v["T0"], v["K_A"], curve.radius) + v["baseline"] + v["tilt"] * curve.depth


def test_gaussian_matches_direct_formula(curve):
    lp = _post(curve)
    th = _theta(lp)
    got = lp(th)
    for row, g in zip(th, got, strict=True):
        v = {k: float(a[0]) for k, a in lp.unpack(row[None, :]).items()}
        # with the exact solver's force the sums differ by the forward model's 1e-8 error:
        # |d ll| ~ sqrt(N) sigma 1e-8 f / sigma^2 ~ 1e-4 here
        ll_exact = np.sum(stats.norm.logpdf(curve.force, loc=_model_force(curve, v, exact=True), scale=v["sigma"]))
        assert g - float(lp.log_prior(row[None, :])[0]) == pytest.approx(ll_exact, abs=1e-3)
        f = _model_force(curve, v)
        ll = np.sum(stats.norm.logpdf(curve.force, loc=f, scale=v["sigma"]))
        assert g == pytest.approx(ll + float(lp.log_prior(row[None, :])[0]), rel=1e-9)
    # pointwise terms add up to the likelihood
    pw = lp.pointwise(th)
    np.testing.assert_allclose(pw.sum(axis=1) + lp.log_prior(th), got, rtol=1e-10)


def test_student_matches_scipy(curve):
    lp = _post(curve, student_t=True)
    th = _theta(lp, n=4, seed=1)
    got = lp(th)
    for row, g in zip(th, got, strict=True):
        v = {k: float(a[0]) for k, a in lp.unpack(row[None, :]).items()}
        f = _model_force(curve, v)
        ll = np.sum(stats.t.logpdf(curve.force, df=v["nu"], loc=f, scale=v["sigma"]))
        assert g == pytest.approx(ll + float(lp.log_prior(row[None, :])[0]), rel=1e-9)


def test_outside_support_and_domain_is_minus_inf(curve):
    lp = _post(curve)
    th = _theta(lp, n=3)
    th[0, lp.names.index("log10_T0")] = 2.0            # T0 = 100 N/m: outside the prior
    th[1, lp.names.index("d0")] = -0.64e-6              # inside the prior ...
    big = lp.curve.depth.max() + 0.64e-6
    assert big < lp.model.max_depth(curve.radius)       # ... and the domain: finite
    out = lp(th)
    assert out[0] == -np.inf and np.isfinite(out[1]) and np.isfinite(out[2])
    # a tiny vesicle makes the deepest point leave the model's domain: -inf, not an error
    small = simulate_curve(T0=7.6e-4, K_A=0.026, radius=3.2e-6, n_points=100, max_depth_m=6.3e-6, rng=1)
    lq = _post(small)
    t = lq.pack({"T0": 7.6e-4, "K_A": 0.026, "d0": -0.2e-6, "sigma": 2e-11, "baseline": 0.0, "tilt": 0.0})
    assert lq(t[None, :])[0] == -np.inf


def test_nan_raises(curve):
    lp = _post(curve)
    th = _theta(lp, n=2)
    th[1, 0] = np.nan
    with pytest.raises(FloatingPointError, match="NaN"):
        lp(th)
    with pytest.raises(ValueError, match="columns"):
        lp(th[:, :3])
