"""A fused kernel for the two-stage pooling's per-vesicle terms (optional numba).

For hyperparameter rows w and vesicles j it computes

    out[w, j] = log (1/K_j) sum_k exp(q_w(s_jk) - log p0(s_jk)),

with ``q_w`` the log-density of the group's bivariate normal written as a quadratic
polynomial in the centred draw ``s`` (coefficients from
:func:`bayes_ves.population.pooling._quadratic_coefficients`).  numpy needs about six whole-array
passes over a (rows x draws) matrix for this (~18 ns per row and draw); the fused loop
keeps each vesicle's draws in cache and makes two passes over them (the maximum, then
the sum of exponentials), in parallel over rows for large calls (:data:`PARALLEL_MIN_WORK`).
It is tested against the numpy path (the per-group draws' ``log_terms_numpy`` in :mod:`bayes_ves.population.pooling`);
which path runs is decided in :mod:`bayes_ves.compiled`.
"""

from __future__ import annotations

import numpy as np

from bayes_ves.compiled import numba

__all__ = ["PARALLEL_MIN_WORK", "log_terms", "log_terms_parallel"]

log_terms = None
log_terms_parallel = None
#: Rows x draws from which the threaded kernel is used: below it, thread start-up and (on a
#: loaded machine) contention cost more than they save; an emcee step is far below it.
PARALLEL_MIN_WORK = 2_000_000

if numba is not None:

    def _log_terms(coef, s0, s1, lp0, bounds, out):  # pragma: no cover - compiled
        """Fill ``out`` (W, M) with the log terms; ``coef`` (W, 6), draws ``s0, s1, lp0`` (N,),
        vesicle j's draws ``bounds[j]:bounds[j + 1]``."""
        W = coef.shape[0]
        M = bounds.shape[0] - 1
        for w in numba.prange(W):
            c0, c1, c2, c3, c4, c5 = coef[w, 0], coef[w, 1], coef[w, 2], coef[w, 3], coef[w, 4], coef[w, 5]
            for j in range(M):
                a, b = bounds[j], bounds[j + 1]
                top = -np.inf
                for k in range(a, b):
                    x, y = s0[k], s1[k]
                    q = x * (c0 * x + c2 * y + c3) + y * (c1 * y + c4) + c5 - lp0[k]
                    if q > top:
                        top = q
                acc = 0.0
                for k in range(a, b):
                    x, y = s0[k], s1[k]
                    q = x * (c0 * x + c2 * y + c3) + y * (c1 * y + c4) + c5 - lp0[k]
                    acc += np.exp(q - top)
                out[w, j] = top + np.log(acc / (b - a))

    log_terms = numba.njit(cache=True)(_log_terms)
    log_terms_parallel = numba.njit(cache=True, parallel=True)(_log_terms)
