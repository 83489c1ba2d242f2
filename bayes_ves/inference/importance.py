"""Pareto-smoothed importance sampling (PSIS; Vehtari, Simpson, Gelman, Yao & Gabry 2024, JMLR 25:72):
one place for the smoothing and its k-hat, used by the amplitudes' importance correction
(:mod:`bayes_ves.inference.marginal`), the deterministic posterior (:mod:`bayes_ves.inference.quadrature`)
and pooling."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import gammaln

from bayes_ves.inference.logsum import log_sum_exp

__all__ = ["psis", "psis_ess", "t_draws", "t_logpdf"]


def psis(logw: np.ndarray) -> tuple[np.ndarray, float]:
    """Pareto-smoothed importance sampling (Vehtari et al. 2024) of log weights (any shape, flattened):
    the smoothed, normalised log weights (same shape) and k-hat.

    arviz-stats' ``psislw`` takes the *negative* log weights (its LOO convention: log-likelihoods);
    ``pareto_khat(..., log_weights=True)`` fits the tail of the log weights themselves, not of the
    weights (arviz-stats 1.x does not pass the flag on), and reads a Pareto tail of index 0.67 as 0.1:
    not used here."""
    from arviz_stats.base import array_stats

    lw = np.asarray(logw, dtype=float)
    shape = lw.shape
    lw = lw.ravel()
    finite = np.isfinite(lw)
    if finite.sum() < 10:
        return np.full(shape, -np.inf), math.inf
    low = np.min(lw[finite]) - 50.0
    x = np.where(finite, lw, low) - np.max(lw[finite])
    if np.ptp(x) <= 1e-12 * max(1.0, float(np.max(np.abs(lw[finite])))):
        out = np.where(finite, -math.log(finite.sum()), -np.inf)
        return out.reshape(shape), 0.0        # equal weights: nothing to correct, no tail
    try:
        with np.errstate(all="ignore"):
            slw, k = array_stats.psislw(-x)
    except ValueError:                    # a tail of one repeated value: no tail fit, not judged reliable
        return np.where(finite, x, -np.inf).reshape(shape), math.inf
    slw = np.where(finite, np.asarray(slw, dtype=float), -np.inf)
    if not np.all(slw < np.inf) or np.isnan(slw).any():
        return np.where(finite, x, -np.inf).reshape(shape), math.inf
    slw = slw - log_sum_exp(slw)
    k = float(k)
    return slw.reshape(shape), (k if math.isfinite(k) else math.inf)


def psis_ess(logw: np.ndarray) -> tuple[np.ndarray, float, float]:
    """:func:`psis` and the importance ESS of the smoothed weights, ``1 / sum w²`` (0 without any)."""
    slw, k = psis(logw)
    fin = np.isfinite(slw)
    if not fin.any():
        return slw, math.inf, 0.0
    return slw, k, float(1.0 / np.sum(np.exp(2 * slw[fin])))


def t_draws(rng: np.random.Generator, mean: np.ndarray, chol: np.ndarray, n: int, dof: float) -> np.ndarray:
    """``n`` draws (n, P) of the multivariate t with location ``mean`` (P,) and scale matrix ``chol @ chol.T``."""
    z = rng.standard_normal((n, mean.size))
    return mean + (z @ chol.T) * np.sqrt(dof / rng.chisquare(dof, size=n))[:, None]


def t_logpdf(x: np.ndarray, mean: np.ndarray, chol: np.ndarray, dof: float) -> np.ndarray:
    """log density (n,) of the multivariate t at rows ``x`` (n, P)."""
    P = mean.size
    d = np.linalg.solve(chol, (np.atleast_2d(x) - mean).T)
    m2 = np.sum(d**2, axis=0)
    return (gammaln(0.5 * (dof + P)) - gammaln(0.5 * dof) - 0.5 * P * math.log(dof * math.pi)
            - np.sum(np.log(np.diag(chol))) - 0.5 * (dof + P) * np.log1p(m2 / dof))
