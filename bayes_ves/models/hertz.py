"""Hertz/Sneddon contact of an elastic half-space, for comparison with the tension model.

An elastic half-space of Young's modulus E and Poisson ratio nu:

* a cone of half-angle theta (Sneddon 1965): ``F = (2/pi) E/(1 - nu²) tan(theta) delta²``;
* a sphere of radius R_p (Hertz): ``F = (4/3) E/(1 - nu²) sqrt(R_p) delta^(3/2)``.

It is what peers fit to cells and what the tension model replaces for
vesicles; :func:`bayes_ves.results.compare.compare` weighs the two on the same curve.
A flat plate has no Hertz counterpart.  The force is linear in E (its one
amplitude) and has no domain limit and no geometry parameter.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.models.base import ForceModel, is_sharp_cone
from bayes_ves.physics.indenters import Indenter, Sphere

__all__ = ["HertzModel"]


class HertzModel(ForceModel):
    """Hertz (sphere) or Sneddon (cone) force of an elastic half-space.

    Parameters
    ----------
    indenter : Cone (half-angle < 90°) or Sphere
    poisson : float
        Poisson ratio (0.5: incompressible).
    """

    name = "hertz"
    amplitudes = ("E",)
    description = "Hertz/Sneddon elastic half-space (Young's modulus E)"

    def __init__(self, indenter: Indenter, *, angle_free: bool = False, poisson: float = 0.5) -> None:
        super().__init__(indenter, angle_free=False)
        if angle_free:
            raise BadValueError("the Hertz comparison model takes a fixed half-angle")
        if not 0.0 <= poisson < 0.5 + 1e-12:
            raise BadValueError(f"poisson={poisson!r} must lie in [0, 0.5]")
        self.poisson = poisson
        if isinstance(indenter, Sphere):
            self.exponent = 1.5
            self.prefactor = 4.0 / 3.0 / (1.0 - poisson**2) * math.sqrt(indenter.radius)
        else:
            self.exponent = 2.0
            self.prefactor = 2.0 / math.pi / (1.0 - poisson**2) * math.tan(indenter.theta)

    @classmethod
    def applies_to(cls, indenter: Indenter) -> bool:
        return is_sharp_cone(indenter) or isinstance(indenter, Sphere)

    @classmethod
    def describes(cls) -> str:
        return "a cone with half-angle < 90° (Sneddon) or a sphere (Hertz); a flat plate has no Hertz model"

    def _g(self, depth, d0):
        x = np.atleast_2d(np.asarray(depth, dtype=float)) - np.reshape(d0, (-1, 1))
        return self.prefactor * np.clip(x, 0.0, None) ** self.exponent

    def force(self, depth, v, d0):
        f = np.reshape(v["E"], (-1, 1)) * self._g(depth, d0)
        return f, np.ones(f.shape[0], dtype=bool)

    def basis(self, depth, v, d0):
        return (self._g(depth, d0),)

    def to_dict(self):
        return {**super().to_dict(), "poisson": self.poisson}
