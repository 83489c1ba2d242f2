"""Issue 20: the baseline tilt, the baseline checks (drift, adhesion), flags that follow dependence,
keywords given with priors=, seeds as Generators, a probe larger than the vesicle.

The drift cases are the hostile trial's: the bundled Fig. 4-like curve (T0 0.76 mN/m, K_A 0.026
N/m) with a baseline drift of 50 and 200 pN/µm.  Without a tilt the fit missed the truth by far
with no warning; with the default tilt it recovers both within their 90 % intervals.
"""


import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.cli import build_parser
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.demo import demo_curve
from bayes_ves.errors import BadValueError
from bayes_ves.inference.default_priors import default_priors, prior_names
from bayes_ves.models.likelihood import Param
from bayes_ves.priors.distributions import Fixed, LogUniform
from bayes_ves.priors.parameters import PARAMETERS
from bayes_ves.results.identify import identifiability

from support import quiet_fit

PER_UM = 1e-12 / 1e-6          # 1 pN/µm in N/m


def _fit(curve, **kw):
    return quiet_fit(curve, ignore=Warning, **kw)


def _with(curve, force):
    return ForceCurve(curve.depth, force, radius=curve.radius, indenter=curve.indenter)


def _covers(result, name, truth):
    s = result.summary
    return s.loc[name, "q05"] <= truth <= s.loc[name, "q95"]


# -- the parameter and its switches -------------------------------------------------------
def test_tilt_is_a_default_parameter_with_its_prior_in_the_table():
    p = PARAMETERS["tilt"]
    assert p.unit == "N/m" and p.display_unit == "pN/µm" and not p.log10
    assert "tilt" in prior_names() and "tilt" not in prior_names(tilt=False)
    assert "tilt" not in prior_names(baseline=False)                   # a tilt goes with an offset
    pri = default_priors(5e-6, radius=10e-6, noise="gaussian")
    assert pri.tilt.sd == pytest.approx(1e-3) and pri.tilt.mu == 0.0
    assert "tilt" not in default_priors(5e-6, radius=10e-6, tilt=False, noise="gaussian")


def test_cli_no_tilt_switches_it_off():
    args = build_parser().parse_args(["fit", "x.csv", "--no-tilt"])
    assert args.no_tilt
    assert not build_parser().parse_args(["fit", "x.csv"]).no_tilt


def test_tilt_is_integrated_out_and_recorded():
    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=300, max_depth_m=2e-6, rng=4)
    r = _fit(c, seed=1, max_steps=2000)
    assert "tilt" in r.diagnostics["linear"]["integrated_out"]
    assert "tilt" in r.summary.index and r.settings["tilt"] is True
    off = _fit(c, seed=1, max_steps=2000, tilt=False)
    assert "tilt" not in off.summary.index and off.settings["tilt"] is False


def test_full_likelihood_subtracts_the_tilt():
    """The fused residual-sum kernel (and the numpy path) subtract tilt x depth: checked against the
    residuals written out."""
    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=200, max_depth_m=2e-6, rng=2)
    fm = bv.ForwardModel(bv.Cone(18.0))
    T0, K_A, R = np.array([5e-4, 4e-4]), np.array([0.1, 0.12]), np.full(2, 10e-6)
    d0, b, tilt = np.array([0.0, 2e-8]), np.array([1e-11, -2e-11]), np.array([3e-5, -1e-4])
    got, inside = fm.residual_sums(c.depth, c.force, T0, K_A, R, d0, b, tilt=tilt)
    f = np.array([fm.force(c.depth, T0[k], K_A[k], R[k], shift=d0[k]) for k in range(2)])
    r = c.force[None, :] - b[:, None] - tilt[:, None] * c.depth[None, :] - f
    np.testing.assert_allclose(got, np.sum(r**2, axis=1), rtol=1e-9)
    assert inside.all()


# -- drift: the trial's cases ------------------------------------------------------------------
@pytest.mark.parametrize("drift_pn_per_um", [50.0, 200.0])
def test_drift_is_absorbed_by_the_default_tilt(drift_pn_per_um):
    c = demo_curve()
    truth = c.truth
    slope = drift_pn_per_um * PER_UM
    drifted = _with(c, c.force + slope * (c.depth - c.depth.min()))
    r = _fit(drifted, seed=2)
    assert r.diagnostics["converged"]
    assert _covers(r, "T0", truth["T0"]) and _covers(r, "K_A", truth["K_A"])
    assert _covers(r, "tilt", slope)
    assert not [w for w in r.warnings if "drift" in w]


@pytest.mark.parametrize("drift_pn_per_um", [200.0, -50.0])
def test_drift_without_the_tilt_is_named(drift_pn_per_um):
    """tilt=False on a drifting curve: the fit is biased (T0 misses), and the baseline check says why
    and what to do.  A negative drift moves the fitted contact into the indentation, where the residuals
    before it hardly trend: the chi-square a tilt would gain still tells (the trial's -50 pN/µm case)."""
    c = demo_curve()
    r = _fit(_with(c, c.force + drift_pn_per_um * PER_UM * (c.depth - c.depth.min())), seed=2, tilt=False)
    assert not _covers(r, "T0", c.truth["T0"])
    drift = [w for w in r.warnings if "drifts" in w]
    assert drift and "--no-tilt" in drift[0] and "pN/µm" in drift[0]
    assert r.diagnostics["checks"]["baseline"]["drift"]["tilt_gain"] > 25


def test_clean_curve_has_no_baseline_warning():
    c = demo_curve()
    r = _fit(c, seed=2)
    base = r.diagnostics["checks"]["baseline"]
    assert abs(base["drift"]["t"]) < 5 and base["adhesion"]["z"] > -6
    assert not [w for w in r.warnings if "adhesion" in w or "drift" in w or "not straight" in w]


def test_adhesion_dip_is_named():
    """An adhesion dip of 0.3 nN over the 60 nm before contact (the trial's case)."""
    c = demo_curve()
    d0 = c.truth["d0"]
    dip = np.where((c.depth < d0) & (c.depth > d0 - 60e-9), -0.3e-9 * (c.depth - (d0 - 60e-9)) / 60e-9, 0.0)
    r = _fit(_with(c, c.force + dip), seed=2)
    adh = [w for w in r.warnings if "adhesion dip" in w]
    assert adh and "remove those points" in adh[0]
    assert r.diagnostics["checks"]["baseline"]["adhesion"]["z"] < -6


def test_baseline_checks_ignore_slow_waves():
    """Correlated waves before contact are neither a drift nor an adhesion dip: the checks judge the
    trend and the dip against the noise with its autocorrelation time."""
    from bayes_ves.inference.checks import baseline_checks

    rng = np.random.default_rng(7)
    d = np.linspace(-2e-6, 3e-6, 5000)
    waves = sum(3e-12 * np.sin(2 * np.pi * d / lam + ph) for lam, ph in ((1.3e-6, 0.4), (2.1e-6, 2.0), (2.9e-6, 5)))
    y = waves + 4e-12 * rng.standard_normal(d.size)
    out = baseline_checks(d, y, np.zeros_like(d), 0.0, tilt_fitted=True)
    assert not out["warnings"], out


# -- flags that follow dependence --------------------------------------------------------------
def test_amplitudes_are_conditional_on_a_flagged_radius():
    rng = np.random.default_rng(0)
    params = [Param("T0", LogUniform(1e-6, 1e-1), True), Param("radius", LogUniform(2e-6, 50e-6), False),
              Param("d0", bv.Uniform(-1e-6, 1e-6), False)]
    draws = {"T0": 10 ** rng.normal(-3, 0.01, 4000),
             "radius": np.minimum(50e-6, 49e-6 + 2e-6 * rng.random(4000)),       # piled on the upper bound
             "d0": rng.normal(0, 1e-8, 4000)}
    out = identifiability(draws, params, depends={"T0": ("d0", "radius")})
    assert out["radius"]["status"] == "on_bound"
    assert out["T0"]["status"] == "conditional" and out["T0"]["depends_on"] == ["radius"] and out["T0"]["warn"]
    assert "radius" in out["T0"]["message"] and "not a measurement" in out["T0"]["message"]
    # without the dependence, T0 on its own is determined
    assert identifiability(draws, params)["T0"]["status"] == "ok"


def test_unknown_radius_flags_t0_and_k_a_in_result_summary_and_manifest_row():
    """A curve too shallow to fix the radius: T0 and K_A are not printed as clean measurements."""
    from bayes_ves.batch.folder import manifest_numbers

    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=40e-6, n_points=400, max_depth_m=1.5e-6, rng=3)
    r = _fit(c, radius=None, seed=1)
    assert r.flags.get("radius") in ("on_bound", "not_identified")
    for amp in ("T0", "K_A"):
        assert amp in r.flags
        assert r.flags[amp] == "conditional:radius" or r.flags[amp] in ("on_bound", "not_identified")
    assert "conditional:radius" in r.flags.values()
    text = r.format_summary()
    assert "CONDITIONAL ON radius" in text
    assert "T0=conditional:radius" in manifest_numbers(r)["flags"] or "K_A=conditional:radius" in \
        manifest_numbers(r)["flags"]


# -- keywords with priors= ---------------------------------------------------------------------
def test_radius_keyword_disagreeing_with_priors_is_refused():
    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=11.4e-6, n_points=200, max_depth_m=2e-6, rng=1)
    span = float(np.ptp(c.depth))
    pri = default_priors(span, radius=11.4e-6, noise="gaussian")
    with pytest.raises(BadValueError, match=r"radius=2e-05 and priors= disagree.*11\.4|1\.14e-05"):
        bv.fit(c, radius=20e-6, priors=pri, max_steps=200, noise="gaussian")
    with pytest.raises(BadValueError, match="tilt=False and priors="):
        bv.fit(c, tilt=False, priors=pri, max_steps=200, noise="gaussian")
    with pytest.raises(BadValueError, match="half_angle_sd_deg"):
        bv.fit(c, half_angle_sd_deg=2.0, priors=pri, max_steps=200, noise="gaussian")
    # agreeing keywords are accepted, and so is priors= alone
    r = _fit(c, radius=11.4e-6, priors=pri, max_steps=300, seed=1, noise="gaussian")
    assert r.priors.radius == Fixed(11.4e-6)


# -- seeds --------------------------------------------------------------------------------------
def test_seed_may_be_a_generator():
    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=200, max_depth_m=2e-6, rng=1)
    a = _fit(c, seed=np.random.default_rng(42), max_steps=300)
    b = _fit(c, seed=np.random.default_rng(42), max_steps=300)
    assert isinstance(a.settings["seed"], int) and a.settings["seed"] == b.settings["seed"]
    np.testing.assert_allclose(a.draws()["T0"], b.draws()["T0"], rtol=1e-12)
    with pytest.raises(BadValueError, match="seed="):
        bv.fit(c, seed="one", max_steps=300)


# -- a probe larger than the vesicle -----------------------------------------------------------
def test_sphere_larger_than_the_vesicle_is_warned():
    c = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=200, max_depth_m=1e-6, rng=1,
                          indenter=bv.Sphere(2e-6))
    r = _fit(c, indenter=bv.Sphere(20e-6), radius=10e-6, seed=1, max_steps=300)
    assert [w for w in r.warnings if "larger than the vesicle" in w and "--sphere" in w]
    ok = _fit(c, indenter=bv.Sphere(2e-6), radius=10e-6, seed=1, max_steps=300)
    assert not [w for w in ok.warnings if "larger than the vesicle" in w]


def test_the_drift_check_scans_the_fits_own_basis_only_where_it_is_this_curves():
    """tilt_gain takes the fit's contact basis (the signal checks'; a 241-offset pass over the curve saved) and
    gives the same gain as with one of its own; a basis of other data or other depths is not taken."""
    from bayes_ves.inference.checks import tilt_gain
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.linear import contact_basis
    from bayes_ves.inference.sampling import posterior_for

    c = demo_curve()
    drifted = _with(c, c.force + 200.0 * PER_UM * (c.depth - c.depth.min()))
    lpost = posterior_for(drifted, ModelSpec(noise="gaussian", tilt=False))
    own = tilt_gain(lpost)
    assert own > 25
    fm, pri = lpost.force_model, lpost.priors
    basis = contact_basis(fm, pri, lpost.curve.depth, lpost.curve.force)
    assert tilt_gain(lpost, basis) == pytest.approx(own, rel=1e-9)
    # another curve's basis (the clean one: no drift) or another depth axis: the check builds its own
    for other in (contact_basis(fm, pri, c.depth, c.force), contact_basis(fm, pri, c.depth * 0.999, drifted.force)):
        assert tilt_gain(lpost, other) == pytest.approx(own, rel=1e-9)
