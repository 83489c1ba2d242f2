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
