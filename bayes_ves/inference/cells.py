"""Normal cells: the standard normal truncated to intervals - its mass, moments and draws - and the quantiles of
mixtures of such cells, computed (Newton's steps on the exact CDF), not drawn.

Shared by the deterministic posteriors' grids (:mod:`bayes_ves.inference.quadrature`,
:mod:`bayes_ves.inference.contact_grid`).  Every function works on arrays of cells at once.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import log_ndtr, ndtr, ndtri

from bayes_ves import compiled

__all__ = ["QUANTILES", "cell_quantiles", "log_cell_mass", "mixture_quantiles", "tail_side", "truncated_draw",
           "truncated_moments"]

#: The reported quantiles (5, 50, 95 %) whose change a grid's refinement is judged by.
QUANTILES = (0.05, 0.5, 0.95)


def tail_side(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intervals ``[a, b]`` mirrored onto the left tail where they lie mostly right of zero (no cancellation in
    the normal's CDF far out): ``flip`` and the mirrored ``lo``, ``hi``."""
    flip = (a + b) > 0
    return flip, np.where(flip, -b, a), np.where(flip, -a, b)


def log_cell_mass(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """log of the standard normal's mass in ``[a, b]`` (any shape), from the near tail."""
    _, lo, hi = tail_side(a, b)
    la, lb = log_ndtr(lo), log_ndtr(hi)
    with np.errstate(divide="ignore"):
        return lb + np.log1p(-np.exp(la - lb))


def truncated_draw(a: np.ndarray, b: np.ndarray, uniform: np.ndarray) -> np.ndarray:
    """Standard normals truncated to the cells ``[a, b]`` by inverse CDF (from the near tail: no cancellation
    far out)."""
    flip, lo, hi = tail_side(a, b)
    pl, ph = ndtr(lo), ndtr(hi)
    z = np.clip(ndtri(pl + uniform * (ph - pl)), lo, hi)
    return np.where(flip, -z, z)


def truncated_moments(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean and the variance of a standard normal truncated to ``[a, b]`` (any shape)."""
    flip, lo, hi = tail_side(a, b)            # the cell on the left tail: no cancellation
    Z = ndtr(hi) - ndtr(lo)
    pa, pb = np.exp(-0.5 * lo * lo), np.exp(-0.5 * hi * hi)
    k = 1.0 / math.sqrt(2 * math.pi)
    m = k * (pa - pb) / Z
    var = 1.0 + k * (lo * pa - hi * pb) / Z - m * m
    return np.where(flip, -m, m), np.maximum(var, 0.0)


def _bisections(span: np.ndarray, sd: np.ndarray | float) -> int:
    """Halvings of the brackets ``span`` down to 1e-6 of the distributions' sds ``sd`` (at most 60)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.max(np.asarray(span, dtype=float) / np.maximum(np.asarray(sd, dtype=float), 1e-300))
    return int(min(60, max(1, math.ceil(math.log2(max(ratio, 1.0) / 1e-6))))) if np.isfinite(ratio) else 60


def _safe_newton(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, live: np.ndarray, excess: np.ndarray,
                 pdf: np.ndarray, tol) -> np.ndarray:
    """One safeguarded Newton step of the roots ``x[live]`` of CDF - target (``excess`` at them, the density
    ``pdf``), in place: each bracket ``[lo, hi]`` narrowed to the side of its root, a step leaving it a bisection
    instead; returns the roots still moving by ``tol`` or more."""
    below = excess < 0
    lo[live] = np.where(below, x[live], lo[live])
    hi[live] = np.where(below, hi[live], x[live])
    with np.errstate(divide="ignore", invalid="ignore"):
        new = x[live] - excess / pdf
    new = np.where((new >= lo[live]) & (new <= hi[live]), new, 0.5 * (lo[live] + hi[live]))
    done = np.abs(new - x[live]) < tol
    x[live] = np.where(done, x[live], new)
    return live[~done]


#: Beyond this many of its sds from a point a cell's normal adds its whole weight (or nothing) to the mixture's CDF
#: there and nothing to its density (erfc(9 / sqrt 2) = 2e-19 of the cell's weight), without an erfc or an exp.
_FAR_SD = 9.0


def _mixture_cdf_numpy(w, mu, inv, x, col):
    """The mixture's CDF and density (L,), (L,) at the points ``x`` (L,) of columns ``col`` (L,)."""
    u = (x[None, :] - mu[:, col]) * inv[:, col]                               # (K, L)
    cdf = w @ ndtr(u)
    u *= u
    u *= -0.5
    return cdf, w @ (np.exp(u) * inv[:, col]) / math.sqrt(2 * math.pi)


_mixture_cdf_compiled = None
if compiled.numba is not None:

    @compiled.numba.njit(cache=True)
    def _mixture_cdf_compiled(w, mu, inv, x, col):  # pragma: no cover - compiled
        """:func:`_mixture_cdf_numpy` in one loop, a cell :data:`_FAR_SD` sds or more from a point taken whole
        (or not at all) there."""
        K = w.size
        L = x.size
        cdf = np.zeros(L)
        pdf = np.zeros(L)
        r2 = 1.0 / math.sqrt(2.0)
        c2 = 1.0 / math.sqrt(2.0 * math.pi)
        for l in range(L):
            c = col[l]
            xl = x[l]
            acc, dens = 0.0, 0.0
            for k in range(K):
                u = (xl - mu[k, c]) * inv[k, c]
                if u >= _FAR_SD:
                    acc += w[k]
                elif u > -_FAR_SD:
                    acc += w[k] * 0.5 * math.erfc(-u * r2)
                    dens += w[k] * math.exp(-0.5 * u * u) * inv[k, c]
            cdf[l] = acc
            pdf[l] = dens * c2
        return cdf, pdf


def mixture_quantiles(w: np.ndarray, mu: np.ndarray, sd: np.ndarray, q=QUANTILES,
                       start: np.ndarray | None = None) -> np.ndarray:
    """Quantiles of the normal mixtures sum_c w_c N(mu_cr, sd_cr), one per column r (``w`` (K,) normalised;
    ``mu``, ``sd`` (K, R)); returns (R, len(q)).  Newton's steps on the mixture's CDF from the weighted quantile
    of the cells' means, inside a bracket that every step narrows (a step leaving it bisects instead), until a
    step moves less than 1e-6 of the mixture's sd; each quantile stops on its own.  Two to six passes over the
    cells where halving the bracket took 27 (a grid of 11000 cells spent 100 ms a call on it).  ``start`` (R,
    len(q)): the quantiles of a grid of twice the step, where the caller has them (a pass or two fewer)."""
    sd = np.maximum(sd, 1e-300)
    K, R = mu.shape
    nq = len(q)
    target = np.tile(np.asarray(q, dtype=float), R)                      # the pairs (r, q), r-major
    col = np.repeat(np.arange(R), nq)
    lo = np.repeat(np.min(mu - 10 * sd, axis=0), nq)
    hi = np.repeat(np.max(mu + 10 * sd, axis=0), nq)
    m1 = w @ mu
    total = np.sqrt(np.maximum(w @ (sd * sd + mu * mu) - m1 * m1, 0.0))
    tol = np.maximum(1e-6 * total, 1e-300)[col]
    if start is not None and np.all(np.isfinite(start)):
        x = np.asarray(start, dtype=float).reshape(-1).copy()
    else:
        # the start: the weighted quantile of the cells' means (near the answer; from the moment-matched normal's
        # quantile the first step on K_A's long tail overshot to the bracket's end, and halving crawled back: 12
        # passes)
        order = np.argsort(mu, axis=0)
        cw = np.cumsum(w[order], axis=0)
        x = np.empty(R * nq)
        for m in range(R * nq):
            r = col[m]
            x[m] = mu[order[min(int(np.searchsorted(cw[:, r], target[m])), K - 1), r], r]
    x = np.clip(x, lo, hi)
    live = np.arange(R * nq)
    inv = 1.0 / sd
    if compiled.enabled():
        kernel = _mixture_cdf_compiled
        w, mu, inv = (np.ascontiguousarray(a, dtype=float) for a in (w, mu, inv))
    else:
        kernel = _mixture_cdf_numpy
    for _ in range(_bisections(hi[::nq] - lo[::nq], total)):
        cdf, pdf = kernel(w, mu, inv, x[live], col[live])
        live = _safe_newton(x, lo, hi, live, cdf - target[live], pdf, tol[live])
        if live.size == 0:
            break
    return x.reshape(R, nq)


def cell_quantiles(w, a, b, mode, scale, q=QUANTILES, start: np.ndarray | None = None) -> np.ndarray:
    """Quantiles of x = mode + scale z, z a standard normal truncated to each cell ``[a, b]`` with mass ``w``:
    Newton's steps on the exact CDF from the weighted quantile of the cells' centres, inside a bracket that every
    step narrows (a step leaving it bisects instead), until a step moves less than 1e-6 of the spread; each
    quantile stops on its own (bisection to that resolution took 40 passes over the cells: a fifth of a
    two-dimensional grid's fit).  ``start`` (len(q),): a grid of twice the step's quantiles, where the caller has
    them."""
    flip, lo_z, hi_z = tail_side(a, b)        # cells on the right tail from the left one: no cancellation
    pa, pb = ndtr(lo_z), ndtr(hi_z)
    mass = np.maximum(pb - pa, 1e-300)
    target = np.asarray(q, dtype=float)
    lo = np.full(target.size, float(np.min(mode + scale * a)))
    hi = np.full(target.size, float(np.max(mode + scale * b)))
    x_c = mode + scale * 0.5 * (a + b)
    m1 = float(w @ x_c)
    spread = math.sqrt(max(float(w @ (x_c - m1) ** 2), 0.0)) + float(w @ np.abs(scale)) * float(np.mean(b - a))
    tol = max(1e-6 * spread, 1e-300)
    if start is not None and np.all(np.isfinite(start)):
        x = np.asarray(start, dtype=float).copy()
    else:                                       # the weighted quantile of the cells' centres
        order = np.argsort(x_c)
        x = x_c[order[np.minimum(np.searchsorted(np.cumsum(w[order]), target), x_c.size - 1)]]
    x = np.clip(x, lo, hi)
    live = np.arange(target.size)
    for _ in range(_bisections(hi[0] - lo[0], spread)):
        zc = (x[live][:, None] - mode[None, :]) / scale[None, :]          # (live, K)
        frac = np.clip((ndtr(np.where(flip, -zc, zc)) - pa) / mass, 0.0, 1.0)
        cdf = np.where(flip, 1.0 - frac, frac) @ w
        dens = np.where((zc >= a) & (zc <= b), np.exp(-0.5 * zc * zc), 0.0) / (scale * mass)
        pdf = dens @ w / math.sqrt(2 * math.pi)
        live = _safe_newton(x, lo, hi, live, cdf - target[live], pdf, tol)
        if live.size == 0:
            break
    return x

