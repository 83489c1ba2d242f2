"""Curves with the pathologies of real GUV curves (bayes_ves.simulate_real_like): the generator,
and convergence and calibration of the default GP fit on them (reduced here; full: slow)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.stats import binom

import bayes_ves as bv
from bayes_ves import force_curve


def test_generator_has_the_pathologies():
    c = bv.simulate_real_like(7)
    t = c.truth
    assert c.n_points == 5000
    clean = force_curve(np.clip(c.depth - t["d0"], 0, None), T0=t["T0"], K_A=t["K_A"], radius=t["radius"],
                        indenter=c.indenter)
    resid = c.force - clean
    assert t["waves_rms"] == pytest.approx(0.005 * t["peak_force"])
    # smooth: lag-1 autocorrelation > 0.9 (0.97-1 on real curves with larger forces)
    r = resid - np.polyfit(c.depth, resid, 1) @ np.vstack([c.depth, np.ones_like(c.depth)])
    assert np.corrcoef(r[1:], r[:-1])[0, 1] > 0.9
    assert np.std(r) == pytest.approx(t["waves_rms"], rel=0.2)
    # the drift: the residual's linear trend over the curve
    slope = np.polyfit(c.depth, resid, 1)[0] * (c.depth[-1] - c.depth[0])
    assert abs(slope) == pytest.approx(t["drift"], rel=0.5)
    # the radius is "measured" with a 10 % error, and says so
    assert c.radius_sd == pytest.approx(0.1 * c.radius)
    assert c.radius != t["radius"]
    assert bv.simulate_real_like(7).force[100] == c.force[100]        # seeded


def _calibration(seeds, n_points):
    hits, conv = {"T0": 0, "K_A": 0}, 0
    for i in seeds:
        c = bv.simulate_real_like(i, n_points=n_points)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = bv.fit(c, noise="gp", radius=c.radius, radius_sd=c.radius_sd, seed=i)
        conv += bool(r.diagnostics["converged"])
        for p in hits:
            hits[p] += bool(r.summary.loc[p, "q05"] <= c.truth[p] <= r.summary.loc[p, "q95"])
    return hits, conv


def test_gp_calibration_real_like_reduced():
    """Three real-like curves under the default GP fit: all converge by the rule, and the 90 % intervals
    of T0 and K_A cover the truth on at least 2 of 3 (P = 0.97 for a calibrated fit)."""
    pytest.importorskip("celerite2")
    hits, conv = _calibration([501, 504, 508], 800)
    assert conv == 3
    assert hits["T0"] >= 2 and hits["K_A"] >= 2, hits


@pytest.mark.slow
def test_gp_calibration_real_like_full():
    """30 real-like curves: >= 95 % converge; coverage of T0 and K_A within the 99 % binomial band."""
    pytest.importorskip("celerite2")
    n = 30
    hits, conv = _calibration(range(600, 600 + n), 2000)
    lo = int(binom.ppf(0.005, n, 0.9))
    print(f"real-like GP calibration: {hits} of {n} covered (99 % band >= {lo}), {conv} converged")
    assert conv >= int(np.ceil(0.95 * n)) - 0  # 29 of 30
    assert hits["T0"] >= lo and hits["K_A"] >= lo, hits


def test_second_basin_is_found_and_reported():
    """With the radius unknown, AR(1) noise and no baseline tilt, curve 1010 (which drifts) has two basins
    in (d0, radius) at opposite prior corners (log posterior a few nats apart in the start scan): the scan
    finds both, the walkers start in the better one, and the result says that the posterior may have a
    second mode.  (With the default tilt the drift is absorbed and the second basin is gone.)"""
    c = bv.simulate_real_like(1010)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = bv.fit(c, noise="ar1", radius=None, seed=10, tilt=False)
    scan = r.diagnostics["start_scan"]
    assert scan["nodes"] == [61, 25]
    assert scan["other_modes"], scan
    best, other = scan["best"], scan["other_modes"][0]
    assert best["log_post"] - other["log_post"] < bv.inference.start.SECOND_MODE_NATS
    assert (best["d0"] - other["d0"]) * (best["radius"] - other["radius"]) > 0     # opposite corners
    assert any("second mode" in w for w in r.warnings), r.warnings


def test_other_maxima_separates_basins_from_ridges():
    from bayes_ves.inference.start import other_maxima

    x, y = np.meshgrid(np.linspace(-1, 1, 31), np.linspace(-1, 1, 21), indexing="ij")
    d0s, radii = np.linspace(-1, 1, 31), np.linspace(-1, 1, 21)
    two = np.maximum(-40 * ((x - 0.6) ** 2 + (y - 0.6) ** 2), -1.0 - 40 * ((x + 0.6) ** 2 + (y + 0.6) ** 2))
    best = np.unravel_index(np.argmax(two), two.shape)
    found = other_maxima(two, best, d0s, radii, two[best] - 5.0)
    assert len(found) == 1 and found[0]["d0"] == pytest.approx(-0.6, abs=0.05)
    ridge = -40 * (y - x) ** 2 + 0.5 * x                   # one curved ridge: no second basin
    best = np.unravel_index(np.argmax(ridge), ridge.shape)
    assert other_maxima(ridge, best, d0s, radii, ridge[best] - 5.0) == []


def _scan_of(lp, d0s, radii):
    """The best node and the other maxima of a scan grid, as scan_marginal reports them."""
    from bayes_ves.inference.start import SECOND_MODE_NATS, other_maxima

    best = np.unravel_index(int(np.argmax(lp)), lp.shape)
    return best, other_maxima(lp, best, d0s, radii, float(lp[best]) - SECOND_MODE_NATS)


def test_the_coarse_to_fine_scan_is_the_full_grids(monkeypatch):
    """scan_grid computes every second node, then the neighbours of the nodes within SCAN_REFINE_NATS of the best:
    on grids of the scan's shape with two basins, a ridge, a peak between coarse nodes (dropping 50 nats a node)
    and a corner outside the domain, the best node, the other maxima and every value within the margin are the
    full grid's, from fewer than 60 % of the nodes; with the refinement off they are not."""
    from bayes_ves.inference import start

    d0s, radii = np.linspace(-1, 1, 61), np.linspace(-1, 1, 25)
    x, y = np.meshgrid(d0s, radii, indexing="ij")
    step = d0s[1] - d0s[0]
    grids = {
        "two basins": np.maximum(-300 * ((x - 0.5) ** 2 + (y - 0.5) ** 2),
                                 -2.0 - 300 * ((x + 0.5) ** 2 + (y + 0.5) ** 2)),
        "ridge": -400 * (y - x) ** 2 + 3.0 * x,
        # its peak on an odd contact node and an odd radius node, 50 nats down at the nearest coarse nodes
        "narrow peak": -50 * (((x - d0s[31]) / step) ** 2 + ((y - radii[11]) / (radii[1] - radii[0])) ** 2),
        "outside the domain": np.where(x + y > 1.2, -np.inf, -200 * ((x - 0.3) ** 2 + (y - 0.2) ** 2)),
    }
    for name, full in grids.items():
        calls = []

        def evaluate(i, j, full=full, calls=calls):
            calls.append(i.size)
            return full[i, j]

        lp, computed = start.scan_grid(evaluate, full.shape)
        assert computed == sum(calls) < 0.6 * full.size, name
        assert _scan_of(lp, d0s, radii) == _scan_of(full, d0s, radii), name
        top = np.max(full)
        near = full >= top - start.SCAN_REFINE_NATS
        np.testing.assert_array_equal(lp[near], full[near], err_msg=name)
        assert np.all(lp[~near] <= top - start.SCAN_REFINE_NATS), name
    assert _scan_of(grids["two basins"], d0s, radii)[1], "the two-basin grid has a second maximum"
    monkeypatch.setattr(start, "SCAN_REFINE_NATS", -1.0)      # the coarse nodes alone miss the peak between them
    lp, _ = start.scan_grid(lambda i, j: grids["narrow peak"][i, j], grids["narrow peak"].shape)
    assert _scan_of(lp, d0s, radii)[0] != _scan_of(grids["narrow peak"], d0s, radii)[0]


@pytest.mark.parametrize("make, kw, share", [
    (lambda: bv.simulate_curve(T0=0.5e-3, K_A=0.05, radius=9e-6, n_points=1500, max_depth_m=4e-6,
                               noise_sd=15e-12, d0=-60e-9, rng=22), {"noise": "gaussian"}, 0.6),
    (lambda: bv.simulate_real_like(1010, n_points=2000), {"noise": "ar1", "tilt": False}, 1.0),
], ids=["white", "AR(1) two basins"])
def test_the_scan_of_a_fit_is_the_full_grids(make, kw, share, monkeypatch):
    """The start scan of a fit with the radius unmeasured, coarse to fine and over the full grid in one call: the
    same start, best node and other modes; on the white-noise curve from fewer than 60 % of the 1525 nodes (on
    the drifting AR(1) curve, whose posterior is flat over much of the grid, from most of them)."""
    from bayes_ves.inference import marginal, start
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.sampling import posterior_for

    c = make()
    lpost = posterior_for(c, ModelSpec(radius=None, **kw))
    mpost = marginal.MarginalPosterior(lpost)
    first = start.initial_estimate(lpost, polish=False)
    scanned, rec = start.scan_marginal(mpost, first)

    def every_node(evaluate, shape):
        i, j = np.indices(shape)
        return evaluate(i.ravel(), j.ravel()).reshape(shape), i.size

    monkeypatch.setattr(start, "scan_grid", every_node)
    scanned_full, full = start.scan_marginal(mpost, first)
    assert scanned == scanned_full
    assert rec["best"] == full["best"] and rec["other_modes"] == full["other_modes"]
    assert full["computed"] == 1525 and rec["computed"] <= share * 1525
