"""The force is linear in its amplitudes: closed-form least squares for the start and the checks.

For a fixed contact offset and geometry, ``F = b + sum_k a_k B_k(depth)``;
:func:`nnls2` solves the two-amplitude non-negative least squares (baseline
profiled out) row by row for many contact offsets at once, and
:func:`d0_grid` gives the offsets to scan.
"""

from __future__ import annotations

import numpy as np

from .distributions import Normal, Uniform

__all__ = ["d0_grid", "nnls2"]


def nnls2(G, H, y, baseline: bool):
    """Row-wise min ||y - b - a G - c H||² over a, c >= 0 (b free if baseline); (K, N) inputs."""
    if baseline:
        G = G - G.mean(axis=1, keepdims=True)
        H = H - H.mean(axis=1, keepdims=True)
        y = y - y.mean()
    Sgg, Shh, Sgh = np.sum(G * G, 1), np.sum(H * H, 1), np.sum(G * H, 1)
    Sgy, Shy, Syy = G @ y, H @ y, float(y @ y)
    det = Sgg * Shh - Sgh**2
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (Shh * Sgy - Sgh * Shy) / det
        c = (Sgg * Shy - Sgh * Sgy) / det
        both = (a >= 0) & (c >= 0) & (det > 0)
        sse_both = np.where(both, Syy - a * Sgy - c * Shy, np.inf)
        a1 = np.where(Sgg > 0, np.maximum(Sgy / Sgg, 0), 0.0)
        sse_a = Syy - a1 * Sgy
        c1 = np.where(Shh > 0, np.maximum(Shy / Shh, 0), 0.0)
        sse_c = Syy - c1 * Shy
    choice = np.argmin(np.stack([sse_both, sse_a, sse_c]), axis=0)
    A = np.choose(choice, [np.where(both, a, 0), a1, np.zeros_like(a1)])
    C = np.choose(choice, [np.where(both, c, 0), np.zeros_like(c1), c1])
    sse = np.choose(choice, [sse_both, sse_a, sse_c])
    return A, C, np.maximum(sse, 0.0)


def d0_grid(prior, n: int = 241) -> np.ndarray:
    """Contact offsets [m] to scan over the prior of d0: its range, or +-4 sd of a normal prior."""
    if isinstance(prior, Uniform):
        return np.linspace(prior.lo, prior.hi, n)
    if isinstance(prior, Normal):
        lo, hi = max(prior.lo, prior.mu - 4 * prior.sd), min(prior.hi, prior.mu + 4 * prior.sd)
        return np.linspace(lo, hi, n)
    return np.array([prior.median()])
