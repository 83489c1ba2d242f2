"""AR(1) noise along the curve (stored, i.e. acquisition, order).

Lag-one correlation ``rho`` and marginal sd ``sigma`` [N]; the exact O(N)
likelihood is::

    log L = -r_0²/(2 s²) - sum_{i>0} (r_i - rho r_{i-1})² / (2 s² (1 - rho²))
            - N log s - (N - 1)/2 log(1 - rho²) - N/2 log(2 pi),

fused into the forward model's residual-sum kernel.  Its pointwise terms are the
conditionals log p(r_i | r_{i-1}), which sum to the likelihood.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves import compiled
from bayes_ves.noise.base import LOG_SQRT_2PI, NoiseModel
from bayes_ves.physics.reductions import AR1Innovations

__all__ = ["AR1Noise"]


def _filter_numpy(eps: np.ndarray, rho: np.ndarray, scale: np.ndarray) -> None:
    """In place, row by row: ``e_i = rho e_(i-1) + scale eps_i`` (W, N), one rho and scale per row."""
    for i in range(1, eps.shape[1]):
        eps[:, i] = rho * eps[:, i - 1] + scale * eps[:, i]


_filter_compiled = None
if compiled.numba is not None:            # the one numba switch of the package: bayes_ves.compiled

    @compiled.numba.njit(cache=True)
    def _filter_compiled(eps, rho, scale):  # pragma: no cover - compiled
        """:func:`_filter_numpy`, the same operations in the same order (no fused multiply-add)."""
        for w in range(eps.shape[0]):
            r, s = rho[w], scale[w]
            for i in range(1, eps.shape[1]):
                eps[w, i] = r * eps[w, i - 1] + s * eps[w, i]


class AR1Noise(NoiseModel):
    """Stationary AR(1) errors: correlation ``rho`` between neighbours, marginal sd ``sigma``."""

    name = "ar1"
    parameters = ("sigma", "rho")
    description = "AR(1) noise along the curve (short-range correlation; on slow waves it saturates and misses: use gp)"
    pointwise_note = "conditional terms log p(r_i | r_i-1)"
    compare_note = "AR(1) fits enter with conditional pointwise terms log p(r_i | r_i-1)"
    better = "noise='gp' (or 'gp_ripple' for a periodic ripple; CLI --noise gp)"
    whitens = True
    gaussian = True
    scale = "sigma"
    #: the innovations difference neighbours, and every point that crosses the contact steps their sum: the
    #: d0 x rho grid's halvings moved a quantile by 0.05-0.10 sd at step 1/2 and 0.04 at 1/4 (limit 0.01) on every
    #: AR(1) curve of bench_fit (10 of 10) and bench_real_like (40 of 40), a third of the fit spent before the
    #: profile sampler ran
    rough_contact = True
    #: (1 - rho²) X_0 X_0ᵀ + sum (X_j - rho X_{j-1})(...)ᵀ is a quadratic in rho
    quadratic = "rho"
    ordered = True

    def reduction(self, v):
        return AR1Innovations(np.asarray(v["rho"], dtype=float))

    def moments_reduction(self, v):
        return self.reduction(v)

    def loglike(self, model, y, v):
        sigma, rho = v["sigma"], v["rho"]
        one = 1.0 - rho**2
        s, inside = model.residual_sums(self.depth, y, v, v["baseline"], tilt=v.get("tilt"),
                                        reduction=self.reduction(v))
        ll = -0.5 * s / (sigma**2 * one) - self.n * np.log(sigma) - 0.5 * (self.n - 1) * np.log(one) \
            - self.n * LOG_SQRT_2PI
        ll[~inside] = -np.inf
        return ll

    def pointwise(self, resid, v):
        sigma, rho = v["sigma"][:, None], v["rho"][:, None]
        s2 = sigma**2 * (1.0 - rho**2)
        out = np.empty_like(resid)
        out[:, :1] = -0.5 * (resid[:, :1] / sigma) ** 2 - np.log(sigma) - LOG_SQRT_2PI
        e = resid[:, 1:] - rho * resid[:, :-1]
        out[:, 1:] = -0.5 * e**2 / s2 - 0.5 * np.log(s2) - LOG_SQRT_2PI
        return out

    def gram(self, X, v):
        sigma, rho = np.asarray(v["sigma"], dtype=float), np.asarray(v["rho"], dtype=float)
        one = 1.0 - rho**2
        E = X[:, 1:, :] - rho[:, None, None] * X[:, :-1, :]          # innovations of each column
        g = (np.einsum("wa,wb->wab", X[:, 0, :], X[:, 0, :]) + np.einsum("wna,wnb->wab", E, E) / one[:, None, None]) \
            / sigma[:, None, None] ** 2
        return g, 2.0 * self.n * np.log(sigma) + (self.n - 1) * np.log(one)

    def gram_from_moments(self, M, v):
        sigma, rho = np.asarray(v["sigma"], dtype=float), np.asarray(v["rho"], dtype=float)
        one = 1.0 - rho**2
        return M / (sigma**2 * one)[:, None, None], 2.0 * self.n * np.log(sigma) + (self.n - 1) * np.log(one)

    def whiten(self, resid, v):
        rho = float(np.median(v["rho"]))
        return resid[1:] - rho * resid[:-1]

    def innovation_sd(self, v):
        rho = float(np.median(v["rho"]))
        return float(np.median(v["sigma"])) * math.sqrt(1.0 - rho**2)

    def draw(self, v, n_rows, rng):
        eps = rng.standard_normal((n_rows, self.n))
        rho = np.ascontiguousarray(np.broadcast_to(np.asarray(v["rho"], dtype=float), (n_rows,)))
        scale = np.sqrt(1.0 - rho**2)
        (_filter_compiled if compiled.enabled() else _filter_numpy)(eps, rho, scale)
        eps *= v["sigma"][:, None]
        return eps

    def start(self, resid, priors):
        r = resid - resid.mean()
        lo, hi = priors.rho.lo, priors.rho.hi
        rho = float(np.clip(np.dot(r[1:], r[:-1]) / max(float(np.dot(r, r)), 1e-300), lo + 0.01, hi - 0.01))
        return {**super().start(resid, priors), "rho": rho}
