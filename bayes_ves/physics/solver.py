"""Exact shape and force of a vesicle indented between a flat substrate and a tip.

The tension-based membrane model of Schäfer et al. (Soft Matter 2015, 11,
4487), with the typos of the printed equations corrected (:ref:`theory-paper`).  At
a given depth the vesicle shape is the member of a one-parameter family
(``lam = a R_i``) whose volume equals the undeformed sphere's; this module
finds it by Newton iteration on the exact quadrature of the family
(:mod:`bayes_ves.physics._family`), started from a cached table.  Nothing here is
interpolated: the table only supplies starting points.

Domain: depths from 0 up to where the indenter apex reaches the substrate, or
where the area strain reaches :data:`MAX_AREA_STRAIN`, or (sphere) where the
membrane would wrap the probe past its equator, whichever comes first.  Beyond
it the functions raise ``ValueError`` naming the largest allowed depth.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from bayes_ves._validation import as_finite_array, check_depths, check_nonneg_scalar, check_radius
from bayes_ves.errors import BadValueError, ComputationError
from bayes_ves.physics import _family
from bayes_ves.physics.indenters import Indenter

__all__ = [
    "MAX_AREA_STRAIN",
    "Domain",
    "Shape",
    "UniversalCurves",
    "depth_at_force",
    "domain",
    "force_curve",
    "max_depth",
    "shape_table",
    "solve_shape",
    "universal_curves",
]

#: Largest area strain the solver accepts.  Bilayers lyse at 2-5 % strain and
#: the linear law T = T0 + K_A eps means nothing far beyond; the bound only
#: keeps the shape family on a finite, well-tabulated range.
MAX_AREA_STRAIN = 0.25

_LAM_TABLE_MIN = 1e-9
_N_TABLE = 241
_NEWTON_TOL = 1e-14
_NEWTON_MAXIT = 40


@dataclass(frozen=True)
class Domain:
    """Geometric domain of the shape family for one indenter (and size ratio).

    Attributes
    ----------
    lam_max : float
        Largest ``a R_i``.
    x_max : float
        Largest depth / vesicle radius.
    area_strain_max : float
        Area strain at the end of the domain.
    reason : str
        What ends the domain.
    """

    lam_max: float
    x_max: float
    area_strain_max: float
    reason: str


@dataclass(frozen=True)
class UniversalCurves:
    """Universal curves of the shape family (see :func:`universal_curves`).

    All arrays have shape (M,): ``lam = a R_i``; ``x = delta / R_v``; ``area_strain``
    = (A - A_v)/A_v; ``g = f / (T R_v)``; ``R_i``, ``R_0``, ``R_1`` in units of R_v.
    """

    lam: np.ndarray
    x: np.ndarray
    area_strain: np.ndarray
    g: np.ndarray
    R_i: np.ndarray
    R_0: np.ndarray
    R_1: np.ndarray


def _ratio(indenter: Indenter, radius: float) -> float | None:
    if indenter.length_scale is None:
        return None
    return indenter.length_scale / radius


#: Largest contact radius on a spherical probe, as a fraction of its radius.  At
#: the equator (1.0) the shape has a square-root singularity in depth; 0.99 is
#: far beyond any experiment (R_1 = 0.99 R_p needs delta ~ R_v).
_MAX_WRAP = 0.99

_EDGE_REASONS = (
    "the indenter apex reaches the substrate",
    f"the area strain reaches MAX_AREA_STRAIN = {MAX_AREA_STRAIN}",
    f"the membrane's contact with the spherical probe reaches {_MAX_WRAP:g} of the probe radius",
)


def _margins(fam: _family.Family, indenter: Indenter, strain_limit: float = MAX_AREA_STRAIN) -> np.ndarray:
    """Distances to the domain's edges (> 0 inside), shape (3, M), NaN -> -1."""
    wrap = np.ones_like(fam.lam)
    if indenter.length_scale is not None:
        # sin(phi_c) = R_1 / rho; unclamped, so that the margin is continuous
        wrap = _MAX_WRAP - fam.R_1 / fam.rho
    m = np.stack([fam.height / fam.Rv, strain_limit - fam.eps, wrap])
    return np.where(np.isnan(m), -1.0, m)


def _margin(fam: _family.Family, indenter: Indenter, strain_limit: float = MAX_AREA_STRAIN) -> np.ndarray:
    return np.min(_margins(fam, indenter, strain_limit), axis=0)


@dataclass(frozen=True)
class _Table:
    domain: Domain
    u: np.ndarray           # log lam
    v: np.ndarray           # log x
    eps: np.ndarray
    g: np.ndarray
    u_of_v: CubicSpline
    dudv: CubicSpline


@functools.lru_cache(maxsize=128)
def shape_table(indenter: Indenter, size_ratio: float | None, strain_limit: float = MAX_AREA_STRAIN) -> _Table:
    """Domain and starting table; ``strain_limit=inf`` gives the purely geometric domain."""
    grid = np.logspace(-3.0, 4.0, 141)
    fam = _family.evaluate(grid, indenter, size_ratio)
    m = _margin(fam, indenter, strain_limit)
    out = np.nonzero(m <= 0.0)[0]
    if out.size == 0 or out[0] == 0:
        raise ComputationError(f"could not bracket the domain of {indenter!r} (size ratio {size_ratio})")
    k = out[0]

    def margin(lam: float) -> float:
        return float(_margin(_family.evaluate(np.array([lam]), indenter, size_ratio), indenter, strain_limit)[0])

    lam_max = brentq(margin, grid[k - 1], grid[k], xtol=1e-15, rtol=1e-15)
    lam_max *= 1.0 - 1e-13            # stay on the inside
    edge = _family.evaluate(np.array([lam_max]), indenter, size_ratio)
    reason = _EDGE_REASONS[int(np.argmin(_margins(edge, indenter, strain_limit)[:, 0]))]
    dom = Domain(lam_max=lam_max, x_max=float(edge.x[0]),
                 area_strain_max=float(edge.eps[0]), reason=reason)

    lam = np.logspace(math.log10(_LAM_TABLE_MIN), math.log10(lam_max), _N_TABLE)
    fam = _family.evaluate(lam, indenter, size_ratio)
    v = np.log(fam.x)
    if not np.all(np.diff(v) > 0):
        raise ComputationError(f"depth is not monotonic in the shape parameter for {indenter!r}")
    u = np.log(lam)
    spline = CubicSpline(v, u)
    return _Table(domain=dom, u=u, v=v, eps=fam.eps, g=fam.g, u_of_v=spline,
                  dudv=spline.derivative())


def _start(tab: _Table, v: np.ndarray, u_nodes: np.ndarray | None = None,
           v_nodes: np.ndarray | None = None) -> tuple[np.ndarray, CubicSpline]:
    """Starting log-lam for target log-values ``v`` and the slope spline du/dv."""
    if v_nodes is None:
        spl, der = tab.u_of_v, tab.dudv
        v_nodes = tab.v
    else:
        spl = CubicSpline(v_nodes, u_nodes)
        der = spl.derivative()
    v0 = v_nodes[0]
    u = np.where(v >= v0, spl(np.maximum(v, v0)), spl(v0) + (v - v0) * der(v0))
    return u, der


def _newton(tab: _Table, indenter: Indenter, size_ratio: float | None, target: np.ndarray,
            quantity, v_nodes: np.ndarray | None = None) -> _family.Family:
    """Find lam with quantity(family member) == target (> 0), by Newton in log-log."""
    v_t = np.log(target)
    u, der = _start(tab, v_t, tab.u if v_nodes is not None else None, v_nodes)
    v_lo, v_hi = (tab.v[0], tab.v[-1]) if v_nodes is None else (v_nodes[0], v_nodes[-1])
    # a bracket [lo, hi] in log lam kept around each root (the quantities are
    # increasing in lam): a Newton step that leaves it is replaced by bisection
    lo = np.full_like(u, -np.inf)
    hi = np.full_like(u, math.log(tab.domain.lam_max) + 1e-9)
    for _ in range(_NEWTON_MAXIT):
        fam = _family.evaluate(np.exp(u), indenter, size_ratio)
        r = quantity(fam) / target - 1.0
        if not np.all(np.isfinite(r)):
            raise ComputationError("non-finite residual in the shape solver; this is a bug")
        if np.max(np.abs(r)) <= _NEWTON_TOL:
            return fam
        lo = np.where(r < 0.0, u, lo)
        hi = np.where(r > 0.0, u, hi)
        v = np.clip(v_t + np.log1p(r), v_lo, v_hi)
        step = u - np.log1p(r) * der(v)
        inside = (step >= lo) & (step <= hi)
        mid = np.where(np.isfinite(lo), 0.5 * (lo + hi), hi - 1.0)
        done = np.abs(r) <= _NEWTON_TOL
        u = np.where(done, u, np.where(inside, step, mid))
    raise ComputationError(f"shape solver did not converge (worst residual {np.max(np.abs(r)):.3g})")


def family_at(x: np.ndarray, indenter: Indenter, size_ratio: float | None = None,
              strain_limit: float = MAX_AREA_STRAIN) -> _family.Family:
    """Exact family members at depth ratios ``x = delta / R_v`` (all > 0, inside the domain).

    For the forward model's tables; ``strain_limit=inf`` allows the family past
    :data:`MAX_AREA_STRAIN` up to the geometric edge.
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    tab = shape_table(indenter, size_ratio, strain_limit)
    if np.any(x <= 0) or np.any(x > tab.domain.x_max * (1.0 + 1e-12)):
        raise BadValueError(f"family_at needs 0 < x <= {tab.domain.x_max!r}")
    return _newton(tab, indenter, size_ratio, x, lambda f: f.x)


def domain(indenter: Indenter, *, radius: float | None = None) -> Domain:
    """The domain of the shape family for ``indenter``.

    Parameters
    ----------
    indenter : Indenter
    radius : float, optional
        Vesicle radius [m]; required for an indenter with a length scale (sphere).
    """
    ratio = None
    if indenter.length_scale is not None:
        if radius is None:
            raise BadValueError(f"domain of {indenter!r} depends on the vesicle radius: pass radius=")
        ratio = _ratio(indenter, check_radius(radius))
    return shape_table(indenter, ratio).domain


def max_depth(*, radius: float, indenter: Indenter) -> float:
    """Largest depth [m] the solver accepts for a vesicle of ``radius`` [m]."""
    radius = check_radius(radius)
    return domain(indenter, radius=radius).x_max * radius


@dataclass(frozen=True, eq=False)
class Shape:
    """Vesicle shapes at one or more depths (arrays of the depth's shape).

    Attributes
    ----------
    depth : ndarray
        Indentation depth delta [m].
    radius : float
        Radius of the undeformed vesicle R_v [m].
    indenter : Indenter
    lam : ndarray
        Shape parameter ``a R_i`` (dimensionless).
    R_i, R_0, R_1 : ndarray
        Radius of the substrate contact disk, equatorial radius and radius of
        the contact with the indenter [m].
    area_strain : ndarray
        (A - A_v) / A_v.
    pressure_ratio : ndarray
        dP / T [1/m] (equals 2a).
    tip_height : ndarray
        Height of the indenter apex above the substrate [m], = 2 R_v - depth.
    contact_height : ndarray
        Height of the ring where the membrane meets the indenter [m].
    force_factor : ndarray
        g = f / (T R_v), dimensionless.
    """

    depth: np.ndarray
    radius: float
    indenter: Indenter
    lam: np.ndarray
    R_i: np.ndarray
    R_0: np.ndarray
    R_1: np.ndarray
    area_strain: np.ndarray
    pressure_ratio: np.ndarray
    tip_height: np.ndarray
    contact_height: np.ndarray
    force_factor: np.ndarray
    _phi_c: np.ndarray

    def tension(self, T0: float, K_A: float) -> np.ndarray:
        """Membrane tension T = T0 + K_A eps [N/m]."""
        T0 = check_nonneg_scalar("T0", T0, "N/m", "1e-4 to 1e-3")
        K_A = check_nonneg_scalar("K_A", K_A, "N/m", "0.02 to 0.5")
        return T0 + K_A * self.area_strain

    def pressure(self, T0: float, K_A: float) -> np.ndarray:
        """Pressure difference dP = 2 a T [Pa]."""
        return self.tension(T0, K_A) * self.pressure_ratio

    def force(self, T0: float, K_A: float) -> np.ndarray:
        """Indentation force f = 2 pi a T R_i² = R_v T g [N]."""
        return self.radius * self.tension(T0, K_A) * self.force_factor

    @property
    def area(self) -> np.ndarray:
        """Membrane area [m²]."""
        return 4.0 * math.pi * self.radius**2 * (1.0 + self.area_strain)

    def contour(self, n: int = 400, *, index: int | tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outline of the right half of the vesicle, (r, z) in metres.

        From the axis along the substrate contact, the free contour, and back to
        the axis along the part wrapped on the indenter.

        Parameters
        ----------
        n : int
            Approximate number of points on the free contour.
        index : int or tuple, optional
            Which depth, when the shape holds several.
        """
        if self.depth.ndim and index is None:
            raise BadValueError(f"this shape holds {self.depth.size} depths: pass index=")
        sel = () if index is None else index
        lam = float(self.lam[sel])
        Rv = self.radius
        if lam == 0.0:
            t = np.linspace(-0.5 * math.pi, 0.5 * math.pi, n)
            return Rv * np.cos(t), Rv * (1.0 + np.sin(t))
        unit = float(self.R_i[sel]) / lam           # 1/a in metres
        r, z = _family.free_contour(lam, float(self._phi_c[sel]), n)
        r, z = r * unit, z * unit
        R1 = float(self.R_1[sel])
        rw = np.linspace(R1, 0.0, max(n // 10, 8))
        zw = float(self.tip_height[sel]) + self.indenter.profile_height(rw)
        rs = np.linspace(0.0, float(self.R_i[sel]), max(n // 10, 8))[:-1]
        return (np.concatenate([rs, r, rw[1:]]),
                np.concatenate([np.zeros_like(rs), z, zw[1:]]))


def _shape_from(depth: np.ndarray, radius: float, indenter: Indenter,
                fam: _family.Family | None, pos: np.ndarray) -> Shape:
    shape = depth.shape
    lam = np.zeros(shape)
    out = {k: np.zeros(shape) for k in ("R_i", "R_1", "eps", "g", "zc", "phi")}
    R_0 = np.full(shape, radius)
    pr = np.full(shape, 2.0 / radius)
    h = 2.0 * radius - depth
    zc = np.full(shape, 2.0 * radius)
    phi = np.zeros(shape)
    if fam is not None:
        unit = radius / fam.Rv
        lam[pos] = fam.lam
        out["R_i"][pos] = fam.lam * unit
        out["R_1"][pos] = fam.R_1 * unit
        out["eps"][pos] = fam.eps
        out["g"][pos] = fam.g
        R_0[pos] = fam.R_0 * unit
        pr[pos] = 2.0 / unit
        zc[pos] = (2.0 - fam.delta_z) * unit
        phi[pos] = fam.phi_c
    return Shape(depth=depth, radius=radius, indenter=indenter, lam=lam,
                 R_i=out["R_i"], R_0=R_0, R_1=out["R_1"], area_strain=out["eps"],
                 pressure_ratio=pr, tip_height=h, contact_height=zc,
                 force_factor=out["g"], _phi_c=phi)


def _check_indenter(indenter) -> Indenter:
    if not isinstance(indenter, Indenter):
        raise BadValueError(f"indenter={indenter!r} is not an Indenter; use Cone(...), Sphere(...) or FlatPlate()")
    return indenter


def solve_shape(depth, *, radius: float, indenter: Indenter) -> Shape:
    """Exact vesicle shape at indentation depth(s).

    Parameters
    ----------
    depth : float or array_like
        Indentation depth delta [m], >= 0, any shape.
    radius : float
        Radius of the undeformed vesicle R_v [m].
    indenter : Indenter
        ``Cone``, ``Sphere`` or ``FlatPlate``.

    Returns
    -------
    Shape
        Arrays of the shape of ``depth``.

    Raises
    ------
    ValueError
        For non-finite or negative depths, a bad radius, or a depth beyond the
        domain (the message names the largest allowed depth).
    """
    indenter = _check_indenter(indenter)
    radius = check_radius(radius)
    depth = check_depths(depth)
    ratio = _ratio(indenter, radius)
    tab = shape_table(indenter, ratio)
    x = depth / radius
    # the family continues smoothly past lam_max, so round-off in depth/radius
    # at the very edge (max_depth * radius / radius) is no reason to refuse
    if np.any(x > tab.domain.x_max * (1.0 + 1e-12)):
        worst = float(np.max(depth))
        dmax = tab.domain.x_max * radius
        hint = ""
        if worst > 1e-3:
            hint = (f"; {worst:.4g} m is more than a millimetre: depths must be in metres "
                    f"({worst:.4g} µm is {worst * 1e-6:.4g} m)")
        raise BadValueError(
            f"depth {worst:.10g} m is beyond the model's domain for {indenter!r} and radius "
            f"{radius:.6g} m: the largest allowed depth is {dmax:.10g} m "
            f"({dmax * 1e6:.10g} µm), where {tab.domain.reason}{hint}"
        )
    pos = x > 0.0
    fam = None
    if np.any(pos):
        fam = _newton(tab, indenter, ratio, x[pos], lambda f: f.x)
    return _shape_from(depth, radius, indenter, fam, pos)


def force_curve(depth, *, T0: float, K_A: float, radius: float, indenter: Indenter) -> np.ndarray:
    """Exact indentation force [N] at depth(s) [m].

    Parameters
    ----------
    depth : float or array_like
        Indentation depth [m], >= 0.
    T0 : float
        Pre-stress [N/m].
    K_A : float
        Area compressibility modulus [N/m].
    radius : float
        Vesicle radius [m].
    indenter : Indenter

    Returns
    -------
    ndarray
        Force [N], same shape as ``depth``.
    """
    T0 = check_nonneg_scalar("T0", T0, "N/m", "1e-4 to 1e-3")
    K_A = check_nonneg_scalar("K_A", K_A, "N/m", "0.02 to 0.5")
    return solve_shape(depth, radius=radius, indenter=indenter).force(T0, K_A)


def depth_at_force(force, *, T0: float, K_A: float, radius: float, indenter: Indenter) -> np.ndarray:
    """Indentation depth [m] at which the vesicle carries ``force`` [N].

    The force-controlled procedure of Schäfer et al. (2015, §2.5): for each
    force the shape parameter is found such that ``R_v (T0 + K_A eps) g = f``.

    Parameters
    ----------
    force : float or array_like
        Force [N], >= 0.
    T0, K_A : float
        Pre-stress and area compressibility modulus [N/m]; not both zero.
    radius : float
        Vesicle radius [m].
    indenter : Indenter

    Returns
    -------
    ndarray
        Depth [m], same shape as ``force``.
    """
    indenter = _check_indenter(indenter)
    radius = check_radius(radius)
    T0 = check_nonneg_scalar("T0", T0, "N/m", "1e-4 to 1e-3")
    K_A = check_nonneg_scalar("K_A", K_A, "N/m", "0.02 to 0.5")
    if T0 == 0.0 and K_A == 0.0:
        raise BadValueError("T0 and K_A are both 0: the membrane carries no force")
    force = as_finite_array("force", force, unit="N")
    if np.any(force < 0):
        raise BadValueError(f"force contains {float(force[force < 0].ravel()[0])!r} N; expected forces >= 0 N")
    ratio = _ratio(indenter, radius)
    tab = shape_table(indenter, ratio)
    y_nodes = radius * (T0 + K_A * tab.eps) * tab.g
    if np.any(force > y_nodes[-1]):
        raise BadValueError(
            f"force {float(np.max(force)):.6g} N is beyond the model's domain: the largest force "
            f"is {y_nodes[-1]:.6g} N at depth {tab.domain.x_max * radius:.6g} m, where {tab.domain.reason}"
        )
    depth = np.zeros(force.shape)
    pos = force > 0.0
    if np.any(pos):
        v_nodes = np.log(y_nodes)
        if not np.all(np.diff(v_nodes) > 0):
            raise ComputationError("force is not monotonic in depth; this is a bug")
        fam = _newton(tab, indenter, ratio, force[pos] / radius,
                      lambda f: (T0 + K_A * f.eps) * f.g, v_nodes=v_nodes - math.log(radius))
        depth[pos] = fam.x * radius
    return depth


def universal_curves(lam, *, indenter: Indenter, size_ratio: float | None = None) -> UniversalCurves:
    """The universal curves x(lam), eps(lam), g(lam) of the shape family.

    For a cone (or flat plate) they serve every vesicle radius:
    ``f(delta) = R_v [T0 g(x) + K_A g(x) eps(x)]`` with ``x = delta / R_v``.

    Parameters
    ----------
    lam : array_like
        ``a R_i`` > 0, shape (M,).
    indenter : Indenter
    size_ratio : float, optional
        Probe radius / vesicle radius, for a sphere indenter.
    """
    indenter = _check_indenter(indenter)
    lam = as_finite_array("lam", lam)
    if np.any(lam <= 0):
        raise BadValueError("lam must be > 0")
    if indenter.length_scale is not None and size_ratio is None:
        raise BadValueError(f"{indenter!r} needs size_ratio = probe radius / vesicle radius")
    dom = shape_table(indenter, size_ratio).domain
    if np.any(lam > dom.lam_max):
        raise BadValueError(f"lam {float(np.max(lam))!r} is beyond the domain: lam <= {dom.lam_max:.6g} ({dom.reason})")
    fam = _family.evaluate(np.ravel(lam), indenter, size_ratio)
    return UniversalCurves(lam=fam.lam, x=fam.x, area_strain=fam.eps, g=fam.g,
                           R_i=fam.lam / fam.Rv, R_0=fam.R_0 / fam.Rv, R_1=fam.R_1 / fam.Rv)
