"""The force-model interface: what a model of the indentation force declares.

A force model gives the noise-free force ``f(depth - d0)`` [N] of a curve,
zero before contact, for arrays of parameter sets (one row per walker).  It
declares

* ``amplitudes``: the parameters the force is linear in, with :meth:`basis`
  giving the functions they multiply (``f = sum_k amplitude_k * basis_k``);
* :meth:`geometry`: the other parameters it reads (vesicle radius, cone angle);
* its domain (:meth:`max_depth`; rows beyond it are flagged, not evaluated);
* :meth:`applies_to`: the indenters it describes.

Parameter values come as a dict name -> array (W,) in SI units; every
parameter is declared in :data:`bayes_ves.priors.parameters.PARAMETERS`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.physics.indenters import Cone, Indenter, indenter_to_dict
from bayes_ves.physics.reductions import Reduction, Squares

__all__ = ["ForceModel", "is_sharp_cone"]


def is_sharp_cone(indenter: Indenter) -> bool:
    """A cone with half-angle < 90° (whose angle may be sampled); not a flat plate."""
    return isinstance(indenter, Cone) and indenter.half_angle_deg < 90.0


class ForceModel:
    """Base class of force models (see the module docstring).

    Parameters
    ----------
    indenter : Indenter
    angle_free : bool
        The cone half-angle is a sampled parameter (models that support it).
    """

    #: Registry key (``fit(..., model=name)``).
    name: ClassVar[str] = ""
    #: Parameters the force is linear in, in basis order.
    amplitudes: ClassVar[tuple[str, ...]] = ()
    #: One line for listings.
    description: ClassVar[str] = ""

    def __init__(self, indenter: Indenter, *, angle_free: bool = False) -> None:
        if not self.applies_to(indenter):
            raise BadValueError(f"the {self.name!r} force model does not apply to {indenter!r}: "
                                f"it describes {self.describes()}")
        self.indenter = indenter
        self.angle_free = bool(angle_free)

    @classmethod
    def applies_to(cls, indenter: Indenter) -> bool:
        """Whether this model describes ``indenter``."""
        raise NotImplementedError

    @classmethod
    def describes(cls) -> str:
        """The indenters it applies to, in words (for error messages)."""
        raise NotImplementedError

    @classmethod
    def geometry_of(cls, indenter: Indenter) -> tuple[str, ...]:
        """Non-amplitude parameters the force reads for ``indenter`` (besides the contact offset d0)."""
        return ()

    @classmethod
    def parameters_for(cls, indenter: Indenter) -> tuple[str, ...]:
        """Every parameter of the force for ``indenter``: amplitudes, d0, geometry."""
        return (*cls.amplitudes, "d0", *cls.geometry_of(indenter))

    def geometry(self) -> tuple[str, ...]:
        """Non-amplitude parameters the force reads (besides the contact offset d0)."""
        return self.geometry_of(self.indenter)

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every parameter of the force: amplitudes, d0, geometry."""
        return self.parameters_for(self.indenter)

    def force(self, depth: np.ndarray, v: dict, d0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force (W, N) [N] at ``depth`` (N,) [m] for parameter rows ``v``, and the in-domain flag (W,).

        Rows outside the domain are zero and flagged False.
        """
        raise NotImplementedError

    def basis(self, depth: np.ndarray, v: dict, d0: np.ndarray) -> tuple[np.ndarray, ...]:
        """Basis functions, one (K, N) array per amplitude, for K contact offsets ``d0`` (K,) and
        the geometry in ``v`` (floats): ``force = sum amplitude_k * basis_k``."""
        raise NotImplementedError

    def residual_sums(self, depth: np.ndarray, y: np.ndarray, v: dict, baseline: np.ndarray, *,
                      tilt: np.ndarray | None = None,
                      reduction: Reduction | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per row, the sum over points of the noise model's ``reduction`` (default ``sum r²``) of
        r = y - baseline - tilt depth - f (``tilt`` (W,) [N/m] or None), and the in-domain flag (sum
        ``inf`` outside).  The default computes the force and applies :meth:`Reduction.reduce`;
        models with fused kernels override it."""
        reduction = Squares() if reduction is None else reduction
        f, inside = self.force(depth, v, v["d0"])
        r = y[None, :] - np.reshape(baseline, (-1, 1)) - f
        if tilt is not None:
            r -= np.reshape(tilt, (-1, 1)) * np.asarray(depth, dtype=float)[None, :]
        out = reduction.reduce(r)
        out[~inside] = np.inf
        return out, inside

    def moments(self, depth: np.ndarray, y: np.ndarray, v: dict, *, reduction: Reduction | None = None):
        """Optional fast path: per row, the moments (W, 5, 5) of the columns (y, basis_1, basis_2, 1, depth)
        in the form of ``reduction`` (see :meth:`bayes_ves.physics.forward.ForwardModel.basis_moments`) and the
        in-domain flag; None when the model has none (the columns are then built from :meth:`force`)."""
        return None

    def basis_table(self, depth: np.ndarray, v: dict):
        """Optional fast path for fused kernels: the forward model's table arguments and the
        in-domain flag (:meth:`bayes_ves.physics.forward.ForwardModel.basis_table`) for the rows ``v``, or
        None when the model has none."""
        return None

    def max_depth(self, v: dict) -> float:
        """Largest indentation [m] inside the domain for the geometry in ``v`` (floats)."""
        return float("inf")

    def deepest_shape(self, depth: float, v: dict):
        """The membrane shape at indentation ``depth`` [m] (a :class:`bayes_ves.physics.solver.Shape`), or
        None when the model has no shape (elastic half-space)."""
        return None

    def area_strain(self, depth: float, v: dict) -> float | None:
        """The membrane's area strain (dimensionless) at indentation ``depth`` [m] for the geometry in ``v``
        (floats), or None when the model has no membrane (elastic half-space) or the depth lies outside its
        domain: :meth:`deepest_shape`'s ``area_strain`` without solving the shape."""
        return None

    def to_dict(self) -> dict:
        """Plain-dict record of the model (stored in results)."""
        return {"name": self.name, "indenter": indenter_to_dict(self.indenter), "angle_free": self.angle_free}

    def __repr__(self) -> str:
        extra = ", angle_free=True" if self.angle_free else ""
        return f"{type(self).__name__}({self.indenter!r}{extra})"
