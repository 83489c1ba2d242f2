"""The conical Hertz/Sneddon model, for comparison with the tension model.

An elastic half-space of Young's modulus E and Poisson ratio nu indented by a
cone of half-angle theta (Sneddon 1965):

    F(delta) = (2 / pi) * E / (1 - nu**2) * tan(theta) * delta**2.

It is what peers fit to cells and what the tension model replaces for
vesicles; :func:`bayes_ves.compare.compare` weighs the two on the same curve.
"""

from __future__ import annotations

import math

import numpy as np

from .forward import residual_sums_numpy
from .indenters import Cone

__all__ = ["HertzCone"]


class HertzCone:
    """F = (2/pi) E/(1 - nu²) tan(theta) delta² for delta > 0, else 0.

    Parameters
    ----------
    indenter : Cone
    poisson : float
        Poisson ratio (0.5: incompressible).
    """

    half_angle_range_deg = None

    def __init__(self, indenter: Cone, poisson: float = 0.5) -> None:
        if not isinstance(indenter, Cone) or indenter.half_angle_deg >= 90:
            raise ValueError("the Hertz/Sneddon comparison model needs a cone with half-angle < 90°")
        if not 0.0 <= poisson < 0.5 + 1e-12:
            raise ValueError(f"poisson={poisson!r} must lie in [0, 0.5]")
        self.indenter = indenter
        self.poisson = poisson
        self.prefactor = 2.0 / math.pi / (1.0 - poisson**2) * math.tan(indenter.theta)

    def __repr__(self) -> str:
        return f"HertzCone({self.indenter!r}, poisson={self.poisson})"

    def max_depth(self, radius, half_angle_deg=None) -> float:
        return math.inf

    def basis(self, depth, radius=None, *, shift=None, half_angle_deg=None):
        """(G, zeros) with force = E * G [G in m²]."""
        x = np.atleast_2d(np.asarray(depth, dtype=float)) - (0.0 if shift is None else np.reshape(shift, (-1, 1)))
        G = self.prefactor * np.clip(x, 0.0, None) ** 2
        return G, np.zeros_like(G)

    def force(self, depth, E, shift=None):
        """Force [N] at depth [m] for moduli E [Pa] (W,) -> (W, N)."""
        G, _ = self.basis(depth, shift=shift)
        return np.reshape(E, (-1, 1)) * G

    def residual_sums(self, depth, y, E, shift, baseline, *, scale=None, ar1=None):
        """As ForwardModel.residual_sums; never outside a domain."""
        r = y[None, :] - baseline[:, None] - self.force(depth, E, shift)
        mode = 0 if scale is None and ar1 is None else (1 if ar1 is None else 2)
        c = np.zeros(r.shape[0]) if mode == 0 else np.asarray(scale if mode == 1 else ar1, dtype=float)
        return residual_sums_numpy(r, c, mode), np.ones(r.shape[0], dtype=bool)
