"""The contact grid (bayes_ves.inference.contact_grid): AR(1)'s deterministic posterior over d0 x rho.

Its premises are tested as identities (the moments are a quadratic in rho; log p(d0 | rho) is smooth between sample
depths and kinked at them), its quantiles against its own draws, its posterior against the profile sampler's on the
same curves (a long emcee run in the slow equivalence test of test_quadrature), and its refusals."""

import math
import warnings

import numpy as np
import pytest

from bayes_ves import fit
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference import contact_grid, marginal, quadrature
from bayes_ves.inference.config import ModelSpec
from bayes_ves.inference.sampling import posterior_for
from bayes_ves.physics.reductions import AR1Innovations
from bayes_ves.results.result import method_lines
from bayes_ves.results.states import PosteriorPath

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _curve(rng=300, **kw):
    base = {"T0": 0.76e-3, "K_A": 0.026, "radius": 11.4e-6, "n_points": 1200, "max_depth_m": 6e-6,
            "noise_sd": 20e-12, "d0": 120e-9, "ar1_rho": 0.9, "rng": rng}
    return simulate_curve(**{**base, **kw})


def _scale_marginal(c):
    return quadrature.ScaleMarginal(marginal.MarginalPosterior(posterior_for(c, ModelSpec(radius=11.4e-6,
                                                                                          noise="ar1"))))


def _fit(c, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit(c, noise="ar1", **kw)


def test_ar1_moments_are_a_quadratic_in_rho():
    """(1 - rho²) X_0 X_0ᵀ + sum (X_j - rho X_{j-1})(...)ᵀ from three values of rho (AR1Noise.quadratic) equals the
    kernel's at five others, to rounding: what lets the grid take rho at a pass per contact offset."""
    sm = _scale_marginal(_curve())
    nodes = contact_grid._Nodes(sm, 0, 1, np.array([120e-9, 0.9]), 0.9, 0.03, {"evaluations": 0})
    d0 = np.array([-50e-9, 100e-9, 130e-9, 400e-9])
    C, inside = nodes._quadratic(d0)
    fm, mp = sm.mpost.force_model, sm.mpost
    for rho in (-0.3, 0.0, 0.5, 0.87, 0.99):
        want, _ = fm.moments(mp.depth, mp.force, {"radius": np.full(d0.size, 11.4e-6), "d0": d0},
                             reduction=AR1Innovations(np.full(d0.size, rho)))
        got, _ = nodes.moments(C, inside, np.full(d0.size, rho))
        scale = np.sqrt(np.abs(np.einsum("wii->wi", want)))
        np.testing.assert_allclose(got / (scale[:, :, None] * scale[:, None, :]),
                                   want / (scale[:, :, None] * scale[:, None, :]), atol=1e-9)
    assert sm.nm.quadratic == "rho"


def test_the_contact_offsets_density_is_kinked_at_the_samples_and_smooth_between():
    """The premise of the grid's nodes: at fixed rho, log p(d0 | y) along d0 is smooth between neighbouring sample
    depths and kinked at each - its second differences on a fine mesh over five sample spacings are flat between
    the samples and spike at them (the cells of the whitened grid lay across such kinks)."""
    c = _curve()
    sm = _scale_marginal(c)
    depth = np.unique(sm.mpost.depth)
    k = int(np.searchsorted(depth, 100e-9))
    x = np.linspace(depth[k - 2] + 1e-12, depth[k + 3] - 1e-12, 2001)
    lp, _ = sm.evaluate(np.column_stack([x, np.full(x.size, 0.9)]))
    d2 = np.abs(np.diff(lp, 2))
    samples = depth[k - 1:k + 3]                          # the four samples inside the mesh
    step = x[1] - x[0]
    near = np.min(np.abs(x[1:-1, None] - samples[None, :]), axis=1) <= 1.5 * step
    spikes = np.array([d2[np.abs(x[1:-1] - d) <= 1.5 * step].max() for d in samples])
    assert spikes.min() > 100 * np.median(d2), spikes
    assert d2[~near].max() < 0.2 * spikes.min(), (d2[~near].max(), spikes)


def test_the_grid_is_the_default_for_ar1_and_says_so():
    c = _curve()
    r = _fit(c, seed=1)
    m = r.diagnostics["method"]
    assert m["method"] == PosteriorPath.CONTACT_GRID, m.get("tried")
    assert m["parameters"] == ["d0", "rho"] and m["quantile_error_sd"] < quadrature.QUANTILE_TOL
    levels = m["contact_grid"]
    assert [e["rho_step_sd"] for e in levels][:2] == list(contact_grid.RHO_STEPS[:2])
    assert levels[-1]["d0_nodes"] > levels[0]["d0_nodes"] and m["evaluations"] < 6000
    # the range of d0 reaches beyond the posterior's draws on both sides
    d0 = r.samples("d0")
    assert m["d0_range"][0] < d0.min() and d0.max() < m["d0_range"][1]
    line = method_lines(r.diagnostics)[0]
    assert line.startswith("deterministic posterior: grid over d0, rho (d0 on ") and "sample depths" in line


def test_the_grids_quantiles_are_its_draws_quantiles():
    """The error estimate compares quantiles the grid computes from its cells (each rho cell a truncated normal;
    the linear variables a normal a cell; the scale in sub-cells, log Q quadratic across them): those must be the
    quantiles of the density the grid draws from.  40000 draws of the last level (their prior weights left out:
    the quantiles are those of the density with the linear variables' priors at their conditional means) against
    them, within 0.03 sd (their Monte Carlo error is about 0.01 sd at the 5 and 95 %); the scale's, computed with
    one sub-cell a cell and log Q straight, came out 0.05 sd off on a curve with rho 0.98."""
    c = _curve(rng=303, ar1_rho=0.95)
    sm = _scale_marginal(c)
    rec = {"evaluations": 0}
    seen = {}
    real = contact_grid._Level.draws

    def keep(level, n, rng):
        seen["level"] = level
        return real(level, n, rng)

    start = {"T0": 0.76e-3, "K_A": 0.026, "d0": 120e-9, "sigma": 2e-11, "rho": 0.95, "baseline": 0.0, "tilt": 0.0}
    basins, _, _ = quadrature._basins(sm, [sm.pack(start)])
    contact_grid._Level.draws = keep
    try:
        found, why = contact_grid.contact_grid(sm, basins, np.random.default_rng(1), 1000, 0.01, rec)
    finally:
        contact_grid._Level.draws = real
    assert found is not None, why
    level = seen["level"]
    q, sds = level.quantiles()
    v, logw = level.draws(40000, np.random.default_rng(2))
    w = np.isfinite(logw).astype(float)
    names = [*sm.names, *sm.linear, "sigma"]
    for row, name in enumerate(names):
        x = v[name]
        order = np.argsort(x)
        cw = np.cumsum(w[order]) / w.sum()
        drawn = np.interp([0.05, 0.5, 0.95], cw, x[order])
        assert np.max(np.abs(drawn - q[row])) / sds[row] < 0.03, (name, (drawn - q[row]) / sds[row])


def test_the_grid_agrees_with_the_profile_sampler(monkeypatch):
    """The same posterior by the two deterministic paths of AR(1) (the profile sampler: importance weights that
    correct any roughness), 4000 draws each: every 5/50/95 % quantile within 0.15 sd (both carry about 0.03 sd
    of Monte Carlo error; the grid's own error is below 0.01).  On a curve that starts in contact (d0 below the
    first sample) too, where one cell from the prior's bound to the first sample put the baseline's 5 % quantile
    0.88 sd off."""
    for c in (_curve(rng=301), _curve(rng=5, n_points=2000, noise_sd=100e-12)):
        grid = _fit(c, seed=1, max_draws=4000)
        assert grid.diagnostics["method"]["method"] == PosteriorPath.CONTACT_GRID
        with monkeypatch.context() as mp:
            mp.setattr(quadrature, "contact_grid", lambda *a, **k: (None, "switched off"))
            prof = _fit(c, seed=1, max_draws=4000)
        assert prof.diagnostics["method"]["method"] == PosteriorPath.PROFILE_IMPORTANCE
        for name in grid.parameters:
            a, b = grid.samples(name).ravel(), prof.samples(name).ravel()
            dq = (np.quantile(a, [0.05, 0.5, 0.95]) - np.quantile(b, [0.05, 0.5, 0.95])) / np.std(b)
            assert np.max(np.abs(dq)) < 0.15, (name, dq)


def test_intervals_are_capped():
    base = np.array([0.0, 1.0, 1.5, 4.0])
    out = contact_grid._capped(base, 1.0)
    assert np.all(np.isin(base, out)) and np.max(np.diff(out)) <= 1.0 + 1e-12
    np.testing.assert_allclose(out, [0.0, 1.0, 1.5, 1.5 + 2.5 / 3, 1.5 + 5.0 / 3, 4.0])
    assert contact_grid._capped(base, math.inf) is base
    np.testing.assert_array_equal(contact_grid._every_other(5), [0, 2, 4])
    np.testing.assert_array_equal(contact_grid._every_other(4), [0, 2, 3])


def test_a_grid_too_large_declines_to_the_profile_sampler_and_says_why(monkeypatch):
    monkeypatch.setattr(contact_grid, "MAX_NODES", 20)
    r = _fit(_curve(), seed=1)
    m = r.diagnostics["method"]
    assert m["method"] == PosteriorPath.PROFILE_IMPORTANCE
    assert any(t.startswith("contact-grid: the contact offset's range spans") and "(more than 20;" in t
               for t in m["tried"]), m["tried"]
    lines = method_lines(r.diagnostics)                 # the summary says why, not only the diagnostics
    assert len(lines) == 2 and lines[1].startswith("before it: contact-grid: the contact offset's range spans")
    assert "quantile_error_sd" not in m                 # the declined grid's error is not this result's


def test_rho_against_its_bound_declines_cleanly():
    """A correlation against rho's upper bound (0.995): the grid - whose cells the bound cuts - either converges or
    declines to the profile sampler, saying why; no numpy warning either way."""
    c = _curve(rng=11, n_points=2000, ar1_rho=0.995)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        warnings.simplefilter("error", RuntimeWarning)
        r = fit(c, noise="ar1", seed=1)
    m = r.diagnostics["method"]
    assert m["method"] in (PosteriorPath.CONTACT_GRID, PosteriorPath.PROFILE_IMPORTANCE), m
    if m["method"] is PosteriorPath.PROFILE_IMPORTANCE:
        assert any(t.startswith("contact-grid: ") for t in m["tried"]), m["tried"]
    else:
        assert m["quantile_error_sd"] < quadrature.QUANTILE_TOL
    assert r.summary.loc["rho", "q95"] <= 0.995


def test_the_three_values_of_rho_stay_inside_its_prior_box():
    """The quadratic is taken from rho at the basin's mode and 3 sd either side, moved inside the prior box: a
    basin at 0.994 with sd 0.01 put one at 1.024, where the AR(1) moments are NaN (rho = 1 has no stationary form):
    every node's density came out -inf, and the grid declined for want of mass."""
    c = _curve(rng=11, n_points=600, ar1_rho=0.99)
    sm = _scale_marginal(c)
    basin = quadrature._Basin(np.array([120e-9, 0.994]), 0.0, np.diag([30e-9, 0.01]) ** 2)
    rec = {"evaluations": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        found, why = contact_grid.contact_grid(sm, [basin], np.random.default_rng(1), 1000, 0.01, rec)
    assert found is not None or "no posterior mass" not in why, why


def test_a_fixed_rho_or_contact_offset():
    """rho fixed (its prior Fixed(0.9)): the fit runs (the checks whitened the residuals at a rho the draws do not
    carry: KeyError) on the profile sampler over d0; d0 fixed: nothing rough is left, and the grid over rho runs
    (it fell back to emcee)."""
    from bayes_ves.inference.default_priors import default_priors
    from bayes_ves.priors.distributions import Fixed

    c = _curve(n_points=800)
    for fixed, path in (({"rho": Fixed(0.9)}, PosteriorPath.PROFILE_IMPORTANCE), ({"d0": Fixed(120e-9)},
                                                                                 PosteriorPath.GRID)):
        priors = default_priors(float(np.ptp(c.depth)), radius=c.radius, ar1=True).replace(**fixed)
        r = _fit(c, seed=1, priors=priors)
        assert r.diagnostics["method"]["method"] == path, r.diagnostics["method"]
        assert not set(fixed) & set(r.parameters)
        assert r.diagnostics["checks"]["coverage"] is not None


@pytest.mark.parametrize("order", ["shuffled", "descending", "jittered"])
def test_points_out_of_depth_order_are_warned_of_under_ar1(order):
    """AR(1) correlates neighbours in the stored order: a shuffled curve came out rho 0.02 and T0's interval five
    times too narrow without a word.  Now a warning; a curve stored by decreasing depth, or with a depth readout
    jittering by a sample spacing, is in order."""
    from bayes_ves import ForceCurve
    from bayes_ves.curves.curve import depth_order

    c = _curve(n_points=600)
    rng = np.random.default_rng(0)
    idx = {"shuffled": rng.permutation(c.n_points), "descending": np.arange(c.n_points)[::-1],
           "jittered": np.arange(c.n_points)}[order]
    depth = c.depth[idx] + (rng.normal(0.0, 1.0, c.n_points) * np.median(np.diff(c.depth)) if order == "jittered"
                            else 0.0)
    moved = ForceCurve(depth=depth, force=c.force[idx], radius=c.radius)
    r = _fit(moved, seed=1, max_draws=1000)
    said = [w for w in r.warnings if "not stored in depth order" in w]
    assert bool(said) is (order == "shuffled"), (order, depth_order(depth), r.warnings)
    if said:
        assert "np.argsort" in said[0] and "noise='gp'" in said[0]
