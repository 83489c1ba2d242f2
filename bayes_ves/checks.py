"""Model checks attached to every fit: is the noise model adequate?

* coverage: the fraction of data points inside the 90 % posterior-predictive
  band (near 0.9 when the model and noise model are adequate).  For Gaussian-process
  fits the marginal band says little (the fitted process absorbs the waves, so the data
  sit well inside it): there it is the one-step-ahead band, the fraction of standardized
  innovations within the central 90 % of N(0, 1);
* lag-one autocorrelation of the residuals from the posterior-median model
  (for AR(1) fits: of the innovations r_i - rho r_{i-1}; for Gaussian-process fits:
  of the standardized innovations (L D^1/2)^-1 r in depth order);
* a Wald-Wolfowitz runs test on the residual signs (too few runs: structure).

A warning names the better noise model when the residuals are structured.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

__all__ = ["lag1", "model_checks", "runs_test"]


def lag1(r: np.ndarray) -> float:
    """Lag-one autocorrelation of a 1-d array."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    den = float(np.dot(r, r))
    return float(np.dot(r[1:], r[:-1]) / den) if den > 0 else 0.0


def runs_test(r: np.ndarray) -> tuple[float, float]:
    """Wald-Wolfowitz runs test on the signs of r (about the median): z and two-sided p."""
    s = np.asarray(r) > np.median(r)
    n1, n2 = int(s.sum()), int((~s).sum())
    n = n1 + n2
    if n1 == 0 or n2 == 0:
        return 0.0, 1.0
    runs = 1 + int(np.count_nonzero(s[1:] != s[:-1]))
    mu = 2.0 * n1 * n2 / n + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n**2 * (n - 1.0))
    z = (runs - mu) / math.sqrt(var) if var > 0 else 0.0
    return float(z), float(special.erfc(abs(z) / math.sqrt(2.0)))


def model_checks(y: np.ndarray, mean: np.ndarray, yrep: np.ndarray, noise, v: dict, *,
                 band: float = 0.9) -> dict:
    """Checks of a fit from posterior draws of the mean curve and of replicated data.

    Parameters
    ----------
    y : ndarray, shape (N,)
        The data [N].
    mean : ndarray, shape (..., N)
        Model mean curves of posterior draws [N].
    yrep : ndarray, shape (..., N)
        Posterior-predictive replicates [N].
    noise : NoiseModel
        The fit's noise model (bound to the curve): it whitens the residuals
        (:meth:`~bayes_ves.noise.base.NoiseModel.whiten`) and names the better model.
    v : dict
        Posterior medians of the parameters, arrays of shape (1,).
    band : float
        Central probability of the predictive band.

    Returns
    -------
    dict with coverage, coverage_kind, lag1, runs_z, runs_p, structured, warnings (list of str)
    """
    y = np.asarray(y, dtype=float)
    m = np.median(np.reshape(mean, (-1, y.size)), axis=0)
    rep = np.reshape(yrep, (-1, y.size))
    lo, hi = np.quantile(rep, [0.5 - band / 2, 0.5 + band / 2], axis=0)
    coverage = float(np.mean((y >= lo) & (y <= hi)))
    kind = "posterior-predictive"
    r = np.asarray(noise.whiten(y - m, v), dtype=float)
    if noise.one_step_coverage:
        coverage = float(np.mean(np.abs(r) <= special.ndtri(0.5 + band / 2)))
        kind = "one-step-ahead predictive"
    a1 = lag1(r)
    z, p = runs_test(r)
    warns = []
    structured = p < 1e-3 and a1 > 0.2
    if structured:
        what = "innovations" if noise.whitens else "residuals"
        if noise.better is not None:
            advice = (f"either the noise is correlated - refit with {noise.better}, whose intervals are "
                      "honest - or the force model misfits the curve (compare models with bayes-ves compare)")
        else:
            advice = ("the richest noise model leaves structure: the force model probably misfits the curve "
                      "(compare models with bayes-ves compare; crop the curve)")
        warns.append(f"the {what} are structured (lag-1 autocorrelation {a1:.2f}, runs test z = {z:.1f}, "
                     f"p = {p:.2g}): {advice}")
    if not 0.8 <= coverage <= 0.97:
        warns.append(f"{coverage:.0%} of the data lie in the {band:.0%} {kind} band "
                     f"(expected about {band:.0%})")
    return {"coverage": coverage, "coverage_kind": kind, "lag1": a1, "runs_z": z, "runs_p": p,
            "structured": bool(structured), "warnings": warns}
