"""White Gaussian noise of sd ``sigma`` [N]: the default noise model."""

from __future__ import annotations

import numpy as np

from bayes_ves.noise.base import LOG_SQRT_2PI, NoiseModel
from bayes_ves.physics.reductions import Squares

__all__ = ["GaussianNoise"]


class GaussianNoise(NoiseModel):
    """Independent normal errors of sd ``sigma``."""

    name = "gaussian"
    parameters = ("sigma",)
    description = ("white Gaussian noise, for clean data (faster than gp; on curves with slow waves or drift its "
                   "intervals are far too narrow - the residual check then advises gp)")
    better = "noise='gp' or noise='ar1' (CLI --noise gp or --noise ar1)"
    gaussian = True
    scale = "sigma"

    def reduction(self, v):
        return Squares()

    def moments_reduction(self, v):
        return Squares()

    def loglike(self, model, y, v):
        sigma = v["sigma"]
        sse, inside = model.residual_sums(self.depth, y, v, v["baseline"], tilt=v.get("tilt"),
                                          reduction=self.reduction(v))
        ll = -0.5 * sse / sigma**2 - self.n * np.log(sigma) - self.n * LOG_SQRT_2PI
        ll[~inside] = -np.inf
        return ll

    def pointwise(self, resid, v):
        sigma = v["sigma"][:, None]
        return -0.5 * (resid / sigma) ** 2 - np.log(sigma) - LOG_SQRT_2PI

    def innovation_sd(self, v):
        return float(np.median(v["sigma"]))

    def draw(self, v, n_rows, rng):
        e = rng.standard_normal((n_rows, self.n))
        e *= v["sigma"][:, None]                   # in place: one (W, N) array, not two
        return e

    def gram(self, X, v):
        sigma = np.asarray(v["sigma"], dtype=float)
        g = np.einsum("wna,wnb->wab", X, X) / sigma[:, None, None] ** 2
        return g, 2.0 * self.n * np.log(sigma)

    def gram_from_moments(self, M, v):
        sigma = np.asarray(v["sigma"], dtype=float)
        return M / sigma[:, None, None] ** 2, 2.0 * self.n * np.log(sigma)
