"""The force is linear in its amplitudes: closed-form least squares for the start and the checks.

For a fixed contact offset and geometry, ``F = b + sum_k a_k B_k(depth)``;
:func:`nnls2` solves the two-amplitude non-negative least squares (baseline
profiled out) row by row for many contact offsets at once, and
:func:`d0_grid` gives the offsets to scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distributions import Normal, Uniform
from .errors import BadValueError

__all__ = ["ContactScan", "d0_grid", "nnls2", "scan_contact"]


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


@dataclass
class ContactScan:
    """The best linear fit over contact offsets: the offsets scanned (K,), the geometry used,
    the two amplitude columns (K, N) (the second zero for one-amplitude models), and per offset
    the non-negative amplitudes and residual sum of squares (K,)."""

    d0: np.ndarray
    geometry: dict
    G: np.ndarray
    H: np.ndarray
    a: np.ndarray
    c: np.ndarray
    sse: np.ndarray
    n_amplitudes: int

    @property
    def best(self) -> int:
        return int(np.argmin(self.sse))


def scan_contact(force_model, priors, depth: np.ndarray, force: np.ndarray) -> ContactScan:
    """Scan the contact offset over its prior range at the geometry's prior medians and fit the
    amplitudes by :func:`nnls2` (baseline profiled out when the priors have one).

    Raises BadValueError when every offset puts the curve beyond the model's domain.
    """
    geo = {name: priors[name].median() for name in force_model.geometry()}
    d0s = d0_grid(priors.d0)
    dmax = force_model.max_depth(geo)
    d0s = d0s[np.max(depth) - d0s <= dmax]
    if d0s.size == 0:
        raise BadValueError(f"the curve's depths ({np.max(depth):.4g} m) exceed the model's domain "
                            f"({dmax:.4g} m) for every contact offset in the prior; crop the curve")
    basis = force_model.basis(depth, geo, d0s)
    G, H = (basis[0], basis[1]) if len(basis) == 2 else (basis[0], np.zeros_like(basis[0]))
    a, c, sse = nnls2(G, H, force, priors.baseline is not None)
    return ContactScan(d0=d0s, geometry=geo, G=G, H=H, a=a, c=c, sse=sse, n_amplitudes=len(basis))
