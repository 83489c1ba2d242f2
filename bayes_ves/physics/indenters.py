"""Axisymmetric indenters: cone, sphere (colloidal probe) and flat plate.

An indenter is described to the solver by what happens where the free membrane
meets it.  The membrane leaves the indenter tangentially at radius ``R_1``; for
a profile whose slope angle to the horizontal is ``phi(r)``, the contour angle
there is ``psi_c = pi + phi(R_1)`` and ``R_1`` solves

    -R_1 sin(phi(R_1)) = a (R_1**2 - R_i**2),

with ``a = dP / (2 T)``.  The solver works in units of ``1/a``; the methods
whose names start with ``contact`` take and return lengths in those units.
Public attributes are SI (metres) or carry their unit in their name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bayes_ves.errors import BadValueError

__all__ = ["Cone", "Contact", "FlatPlate", "Indenter", "Sphere", "indenter_from_dict", "indenter_to_dict"]


@dataclass(frozen=True)
class Contact:
    """Where the free membrane meets the indenter, in units of ``1/a``.

    Attributes
    ----------
    R_1 : ndarray
        Contact radius, shape (M,).
    phi_c : ndarray
        Slope angle of the indenter profile at ``R_1`` [rad], shape (M,);
        the contour angle there is ``pi + phi_c``.
    cap_height : ndarray
        Height of the contact ring above the indenter apex, shape (M,).
    cap_area : ndarray
        Membrane area wrapped on the indenter, shape (M,).
    cap_volume : ndarray
        Volume between the wrapped part and the contact plane, shape (M,).
    """

    R_1: np.ndarray
    phi_c: np.ndarray
    cap_height: np.ndarray
    cap_area: np.ndarray
    cap_volume: np.ndarray


class Indenter:
    """Base class of axisymmetric indenters (apex down, on the axis)."""

    #: Length that makes the shape family depend on a second dimensionless
    #: number (``None`` when the indenter has no length scale).
    length_scale: float | None = None

    def contact(self, lam: np.ndarray, rho: np.ndarray | None = None) -> Contact:
        """Contact with the free membrane, in units of ``1/a``.

        Parameters
        ----------
        lam : ndarray, shape (M,)
            ``a R_i``, the radius of the substrate contact disk in units of 1/a.
        rho : ndarray, shape (M,), optional
            ``a * length_scale`` for indenters with a length scale.
        """
        raise NotImplementedError

    def profile_height(self, r: np.ndarray) -> np.ndarray:
        """Height of the indenter surface above its apex [m] at radius ``r`` [m]."""
        raise NotImplementedError

    def max_profile_radius(self) -> float:
        """Largest radius [m] at which the profile is defined (``inf`` if none)."""
        return math.inf


#: Smallest half-angle of a cone [deg]: the sharpest AFM tips are about 5°; a value below this is most often an
#: angle in radians (0.31 rad = 17.8°).
MIN_HALF_ANGLE_DEG = 2.0


def _check_angle(half_angle_deg: float) -> float:
    try:
        value = float(half_angle_deg)
    except (TypeError, ValueError):
        raise BadValueError(
            f"half_angle_deg={half_angle_deg!r} is not a number; expected a "
            "half-opening angle in degrees in (0, 90]"
        ) from None
    if math.isfinite(value) and 0.0 < value < MIN_HALF_ANGLE_DEG:
        raise BadValueError(
            f"half_angle_deg={half_angle_deg!r} is below {MIN_HALF_ANGLE_DEG:g}°, sharper than any AFM tip: is it in "
            f"radians? {value:g} rad is {math.degrees(value):.3g}° - give the cone's half-opening angle in degrees "
            "(MLCT pyramids: about 18)"
        )
    if not math.isfinite(value) or not 0.0 < value <= 90.0:
        raise BadValueError(
            f"half_angle_deg={half_angle_deg!r} is outside (0, 90]; expected the "
            "cone's half-opening angle in degrees (MLCT pyramids: about 18)"
        )
    return value


class Cone(Indenter):
    """Conical indenter, apex down.

    Parameters
    ----------
    half_angle_deg : float
        Half-opening angle theta [deg], in (0, 90].  90 degrees is a flat plate.
    """

    def __init__(self, half_angle_deg: float = 18.0) -> None:
        self.half_angle_deg = _check_angle(half_angle_deg)
        self.theta = math.radians(self.half_angle_deg)

    def __repr__(self) -> str:
        return f"Cone(half_angle_deg={self.half_angle_deg!r})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.half_angle_deg == self.half_angle_deg

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.half_angle_deg))

    def contact(self, lam: np.ndarray, rho: np.ndarray | None = None) -> Contact:
        lam = np.asarray(lam, dtype=float)
        c, s = math.cos(self.theta), math.sin(self.theta)
        # R1 = [-cos θ + sqrt(cos²θ + 4λ²)] / 2, written without cancellation.
        R1 = 2.0 * lam**2 / (c + np.sqrt(c * c + 4.0 * lam**2))
        cot = c / s
        phi_c = np.full_like(lam, 0.5 * math.pi - self.theta)
        return Contact(
            R_1=R1,
            phi_c=phi_c,
            cap_height=R1 * cot,
            cap_area=math.pi * R1**2 / s,
            cap_volume=math.pi * R1**3 * cot / 3.0,
        )

    def profile_height(self, r: np.ndarray) -> np.ndarray:
        return np.abs(np.asarray(r, dtype=float)) / math.tan(self.theta)


class FlatPlate(Cone):
    """Flat plate pressed onto the vesicle (parallel-plate compression).

    The special case ``Cone(90)``: the top contact is a disk of radius ``R_1 = R_i``.
    """

    def __init__(self) -> None:
        super().__init__(90.0)

    def __repr__(self) -> str:
        return "FlatPlate()"

    def contact(self, lam: np.ndarray, rho: np.ndarray | None = None) -> Contact:
        lam = np.asarray(lam, dtype=float)
        zero = np.zeros_like(lam)
        return Contact(R_1=lam.copy(), phi_c=zero, cap_height=zero,
                       cap_area=math.pi * lam**2, cap_volume=zero.copy())

    def profile_height(self, r: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.asarray(r, dtype=float))


class Sphere(Indenter):
    """Spherical indenter (colloidal probe).

    Parameters
    ----------
    radius : float
        Probe radius R_p [m], > 0.
    """

    def __init__(self, radius: float) -> None:
        try:
            value = float(radius)
        except (TypeError, ValueError):
            raise BadValueError(f"Sphere radius={radius!r} is not a number; expected metres > 0") from None
        if not math.isfinite(value) or value <= 0.0:
            raise BadValueError(
                f"Sphere radius={radius!r} must be a finite length > 0 in metres "
                "(e.g. 2.5e-6 for a 2.5 µm colloidal probe)"
            )
        if value > 1e-2:
            raise BadValueError(
                f"Sphere radius={radius!r} m is larger than 1 cm; pass metres "
                "(2.5 µm is 2.5e-6)"
            )
        self.radius = value
        self.length_scale = value

    def __repr__(self) -> str:
        return f"Sphere(radius={self.radius!r})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.radius == self.radius

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.radius))

    def contact(self, lam: np.ndarray, rho: np.ndarray | None = None) -> Contact:
        if rho is None:
            raise BadValueError("Sphere.contact needs rho = a * R_p")
        lam = np.asarray(lam, dtype=float)
        rho = np.asarray(rho, dtype=float)
        # -R1²/ρ = R1² - λ²  =>  R1 = λ / sqrt(1 + 1/ρ)
        R1 = lam / np.sqrt(1.0 + 1.0 / rho)
        sin_phi = R1 / rho
        phi_c = np.arcsin(np.minimum(sin_phi, 1.0))
        # cap height ρ(1 - cos φ) written without cancellation
        cap_h = rho * sin_phi**2 / (1.0 + np.cos(phi_c))
        return Contact(
            R_1=R1,
            phi_c=phi_c,
            cap_height=cap_h,
            cap_area=2.0 * math.pi * rho * cap_h,
            cap_volume=math.pi * cap_h**2 * (3.0 * rho - cap_h) / 3.0,
        )

    def profile_height(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        R = self.radius
        return r**2 / (R + np.sqrt(np.maximum(R * R - r * r, 0.0)))

    def max_profile_radius(self) -> float:
        return self.radius


def indenter_to_dict(ind: Indenter) -> dict:
    """A plain-dict record of an indenter (stored in results and curves)."""
    if isinstance(ind, FlatPlate):
        return {"kind": "FlatPlate"}
    if isinstance(ind, Cone):
        return {"kind": "Cone", "half_angle_deg": ind.half_angle_deg}
    if isinstance(ind, Sphere):
        return {"kind": "Sphere", "radius": ind.radius}
    raise BadValueError(f"cannot record indenter {ind!r}")


def indenter_from_dict(d: dict) -> Indenter:
    """Inverse of :func:`indenter_to_dict`."""
    kind = d.get("kind")
    if kind == "FlatPlate":
        return FlatPlate()
    if kind == "Cone":
        return Cone(d["half_angle_deg"])
    if kind == "Sphere":
        return Sphere(d["radius"])
    raise BadValueError(f"unknown indenter record {d!r}")
