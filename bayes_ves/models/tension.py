"""The tension-based membrane model (Schäfer et al. 2015) for every axisymmetric indenter.

``f(delta) = R_v [T0 G(x) + K_A H(x)]``, ``x = delta / R_v``: linear in the
amplitudes T0 and K_A [N/m], evaluated by the interpolated exact solver
(:class:`bayes_ves.physics.forward.ForwardModel`).  Geometry: the vesicle radius, and
for a sharp cone its half-angle (sampled within
:data:`bayes_ves.priors.parameters.HALF_ANGLE_RANGE_DEG` when ``angle_free``).  A
spherical probe's tables depend on the probe-to-vesicle radius ratio, so it
needs a fixed (measured) vesicle radius.
"""

from __future__ import annotations

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.models.base import ForceModel, is_sharp_cone
from bayes_ves.physics.forward import ForwardModel
from bayes_ves.physics.indenters import Cone, Indenter
from bayes_ves.priors.parameters import HALF_ANGLE_RANGE_DEG

__all__ = ["TensionModel"]


class TensionModel(ForceModel):
    """Tension-based membrane model for a cone, a sphere or a flat plate."""

    name = "tension"
    amplitudes = ("T0", "K_A")
    description = "tension-based membrane model (pre-stress T0, area compressibility K_A)"

    def __init__(self, indenter: Indenter, *, angle_free: bool = False,
                 forward: ForwardModel | None = None) -> None:
        super().__init__(indenter, angle_free=angle_free)
        if angle_free and not is_sharp_cone(indenter):
            raise BadValueError(f"a sampled half-angle needs a cone indenter, not {indenter!r}")
        if forward is None:
            forward = ForwardModel(indenter, half_angle_range_deg=HALF_ANGLE_RANGE_DEG if angle_free else None)
        self.forward = forward

    @classmethod
    def applies_to(cls, indenter: Indenter) -> bool:
        return isinstance(indenter, Indenter)

    @classmethod
    def describes(cls) -> str:
        return "every axisymmetric indenter (Cone, Sphere, FlatPlate)"

    @property
    def needs_fixed_radius(self) -> bool:
        """A spherical probe's table depends on the radius ratio: one radius per call."""
        return self.indenter.length_scale is not None

    @classmethod
    def geometry_of(cls, indenter: Indenter) -> tuple[str, ...]:
        return ("radius", "half_angle_deg") if is_sharp_cone(indenter) else ("radius",)

    def _angle(self, v):
        return {"half_angle_deg": v["half_angle_deg"]} if self.angle_free else {}

    def force(self, depth, v, d0):
        return self.forward.force(depth, v["T0"], v["K_A"], v["radius"], shift=d0, out_of_domain="mask",
                                  **self._angle(v))

    def basis(self, depth, v, d0):
        return self.forward.basis(depth, v["radius"], shift=d0, **self._angle(v))

    def residual_sums(self, depth, y, v, baseline, *, tilt=None, reduction=None):
        return self.forward.residual_sums(depth, y, v["T0"], v["K_A"], v["radius"], v["d0"], baseline,
                                          tilt=tilt, reduction=reduction, **self._angle(v))

    def moments(self, depth, y, v, *, reduction=None):
        if self.angle_free:
            return None
        return self.forward.basis_moments(depth, y, v["radius"], v["d0"], reduction=reduction)

    def basis_table(self, depth, v):
        if self.angle_free:
            return None
        return self.forward.basis_table(depth, v["radius"], v["d0"])

    def max_depth(self, v):
        return self.forward.max_depth(float(v["radius"]),
                                      float(v["half_angle_deg"]) if self.angle_free else None)

    def area_strain(self, depth, v):
        # the basis's H / G: R g(x) eps(x) over R g(x) (tests/test_forward.py: the solver's strain within 1e-7)
        geo = {k: np.array([float(v[k])]) for k in ("radius", *(("half_angle_deg",) if self.angle_free else ()))}
        try:
            G, H = self.forward.basis(np.array([float(depth)]), geo["radius"], shift=np.zeros(1), **self._angle(geo))
        except ValueError:
            return None
        g, h = float(G.reshape(-1)[0]), float(H.reshape(-1)[0])
        return h / g if g > 0.0 else 0.0

    def deepest_shape(self, depth, v):
        from bayes_ves.physics.solver import solve_shape

        ind = Cone(float(v["half_angle_deg"])) if self.angle_free else self.indenter
        try:
            return solve_shape(depth, radius=float(v["radius"]), indenter=ind)
        except ValueError:
            return None
