"""Central finite differences in one vectorized evaluation: the stencil and what it gives.

The points are ``x``, then ``x ± h_i e_i`` for every i, then ``x ± h_i e_i ± h_j e_j`` for every
pair i < j (four each); one call of a vectorized function on them gives the value, the gradient and
the Hessian.  Used by the deterministic posterior (:mod:`bayes_ves.inference.quadrature`) and pooling.
"""

from __future__ import annotations

import numpy as np

__all__ = ["derivatives", "stencil"]


def _pairs(P: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(P) for j in range(i + 1, P)]


def stencil(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The points (1 + 2P + 2P(P-1), P) at which to evaluate a function of ``x`` (P,), steps ``h``."""
    P = x.size
    pts = [x]
    for i in range(P):
        for s in (1, -1):
            y = x.copy()
            y[i] += s * h[i]
            pts.append(y)
    for i, j in _pairs(P):
        for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            y = x.copy()
            y[i] += si * h[i]
            y[j] += sj * h[j]
            pts.append(y)
    return np.array(pts)


def derivatives(v: np.ndarray, h: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Value, gradient (P,) and Hessian (P, P) from the function's values ``v`` at :func:`stencil`."""
    P = h.size
    f0 = float(v[0])
    g = np.array([(v[1 + 2 * i] - v[2 + 2 * i]) / (2 * h[i]) for i in range(P)])
    H = np.zeros((P, P))
    for i in range(P):
        H[i, i] = (v[1 + 2 * i] - 2 * f0 + v[2 + 2 * i]) / h[i] ** 2
    base = 1 + 2 * P
    for n, (i, j) in enumerate(_pairs(P)):
        pp, pm, mp, mm = v[base + 4 * n: base + 4 * n + 4]
        H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * h[i] * h[j])
    return f0, g, H
