"""Student-t noise: scale ``sigma`` [N] and ``nu`` degrees of freedom (outliers)."""

from __future__ import annotations

import math

import numpy as np
from scipy import special

from bayes_ves.noise.base import NoiseModel
from bayes_ves.physics.reductions import Log1pSquares

__all__ = ["StudentNoise"]


class StudentNoise(NoiseModel):
    """Independent Student-t errors of scale ``sigma`` and ``nu`` degrees of freedom."""

    name = "student"
    parameters = ("sigma", "nu")
    description = "Student-t noise (outliers)"
    better = "noise='gp' or noise='ar1' (CLI --noise gp or --noise ar1)"

    @staticmethod
    def _const(nu, sigma):
        return special.gammaln((nu + 1) / 2) - special.gammaln(nu / 2) - 0.5 * np.log(nu * math.pi) - np.log(sigma)

    def reduction(self, v):
        return Log1pSquares(1.0 / (np.asarray(v["nu"], dtype=float) * np.asarray(v["sigma"], dtype=float) ** 2))

    def loglike(self, model, y, v):
        nu, sigma = v["nu"], v["sigma"]
        s, inside = model.residual_sums(self.depth, y, v, v["baseline"], tilt=v.get("tilt"),
                                        reduction=self.reduction(v))
        ll = self.n * self._const(nu, sigma) - 0.5 * (nu + 1) * s
        ll[~inside] = -np.inf
        return ll

    def pointwise(self, resid, v):
        nu, sigma = v["nu"][:, None], v["sigma"][:, None]
        return self._const(nu, sigma) - 0.5 * (nu + 1) * np.log1p((resid / sigma) ** 2 / nu)

    def draw(self, v, n_rows, rng):
        return v["sigma"][:, None] * rng.standard_t(v["nu"][:, None], size=(n_rows, self.n))

    def start(self, resid, priors):
        return {**super().start(resid, priors), "nu": 10.0}
