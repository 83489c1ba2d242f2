"""Calibration: truths drawn from the prior the fit uses; 90 % intervals must cover ~90 %.

A reduced version (30 curves of 600 points) runs in CI; ``make test-slow`` runs 100
curves of 2000 points.  Coverage counts must lie inside the central 99 % binomial
interval for n curves and p = 0.9 (a false alarm about once in 30 runs for the three
parameters together; the seeds are fixed, so a run is reproducible).
"""

import warnings

import numpy as np
import pytest
from scipy import stats

from bayes_ves import Cone, fit
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.sampling import ConvergenceWarning
from bayes_ves.priors.collection import Fixed, LogUniform, Normal, Priors, Uniform

PARAMS = ("T0", "K_A", "d0")


def _study(n_curves: int, n_points: int, seed: int):
    rng = np.random.default_rng(seed)
    hits = dict.fromkeys(PARAMS, 0)
    pit = {k: [] for k in PARAMS}
    for i in range(n_curves):
        radius = rng.uniform(8e-6, 15e-6)
        pri = Priors(T0=LogUniform(2e-4, 1.5e-3), K_A=LogUniform(0.015, 0.5), d0=Uniform(-2e-7, 2e-7),
                     sigma=LogUniform(1e-11, 4e-11), radius=Fixed(radius), half_angle_deg=Fixed(18.0),
                     baseline=Normal(0.0, 1e-10))
        truth = {k: float(getattr(pri, k).sample(rng, 1)[0]) for k in ("T0", "K_A", "d0", "sigma", "baseline")}
        curve = simulate_curve(T0=truth["T0"], K_A=truth["K_A"], radius=radius, indenter=Cone(18),
                               n_points=n_points, max_depth_m=5e-6, noise_sd=truth["sigma"],
                               d0=truth["d0"], baseline=truth["baseline"], rng=rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            r = fit(curve, priors=pri, seed=1000 + i, noise="gaussian")
        for k in PARAMS:
            row = r.summary.loc[k]
            hits[k] += int(row["q05"] <= truth[k] <= row["q95"])
            pit[k].append(float(np.mean(r.samples(k) < truth[k])))
    return hits, pit


def _check(hits, pit, n):
    lo, hi = stats.binom.interval(0.99, n, 0.9)
    print(f"white calibration: {dict(hits)} of {n} covered (99 % band {lo:.0f}-{hi:.0f}); rank KS p "
          f"{ {k: round(float(stats.kstest(pit[k], 'uniform').pvalue), 3) for k in PARAMS} }")
    for k in PARAMS:
        assert lo <= hits[k] <= hi, f"{k}: {hits[k]} of {n} 90 % intervals cover the truth; expected {lo}-{hi}"
        # and the posterior ranks of the truth look uniform (Kolmogorov-Smirnov, 1 % level)
        assert stats.kstest(pit[k], "uniform").pvalue > 0.01, f"{k}: ranks of the truth are not uniform"


def test_calibration_reduced():
    hits, pit = _study(30, 600, seed=2024)
    _check(hits, pit, 30)


@pytest.mark.slow
def test_calibration_full():
    hits, pit = _study(100, 2000, seed=77)
    _check(hits, pit, 100)
