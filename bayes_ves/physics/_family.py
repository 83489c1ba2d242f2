"""The dimensionless shape family of a vesicle squeezed between substrate and indenter.

Lengths here are in units of ``1/a`` with ``a = dP / (2T)``; the family is
labelled by ``lam = a R_i`` (and, for an indenter with a length scale, by
``rho = a * length_scale``).  Along the whole free contour

    r sin(psi) = r**2 - lam**2,     ds/dpsi = r**2 / (r**2 + lam**2),

(docs/theory.rst, "The free contour and its first integral").  Every quantity is
computed as a *deviation from the unit sphere* (the ``lam -> 0`` limit) with integrands that contain no differences
of nearly equal numbers, so that area strains of 1e-20 keep their digits.

Quadrature: near ``psi = 0`` and ``psi = pi`` the integrands vary on a scale
``lam``; there we substitute ``sin(psi) = 2 lam sinh(w)``, which makes
``r = lam exp(+-w)`` exact and the integrands smooth on a scale of one in
``w``, and use panels of Gauss-Legendre nodes in ``w``.  Away from those points
plain Gauss-Legendre in ``psi`` converges geometrically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bayes_ves.errors import BadValueError, ComputationError
from bayes_ves.physics.indenters import Indenter

__all__ = ["S_SPLIT", "Family", "evaluate"]

#: sin(psi) at which the w-substitution hands over to plain Gauss-Legendre.
S_SPLIT = 0.3
_PANEL_W = 1.5       # largest panel length in w
_N_PANEL = 16        # Gauss nodes per w-panel
_N_PLAIN = 24        # Gauss nodes on the smooth middle segments
_PSI_SPLIT = math.asin(S_SPLIT)

_GL_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _gauss01(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    if n not in _GL_CACHE:
        x, w = np.polynomial.legendre.leggauss(n)
        _GL_CACHE[n] = (0.5 * (x + 1.0), 0.5 * w)
    return _GL_CACHE[n]


def _panel_nodes(upper: np.ndarray, n_panels: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (M, K) and weights (M, K) of ``n_panels`` equal panels on [0, upper]."""
    t, wt = _gauss01(_N_PANEL)
    k = np.arange(n_panels)[:, None]
    u = ((k + t[None, :]) / n_panels).ravel()          # (K,) on [0, 1]
    wu = np.broadcast_to(wt / n_panels, (n_panels, _N_PANEL)).ravel()
    return upper[:, None] * u[None, :], upper[:, None] * wu[None, :]


def _plain_nodes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, wt = _gauss01(_N_PLAIN)
    span = (hi - lo)[:, None]
    return lo[:, None] + span * t[None, :], span * wt[None, :]


@dataclass(frozen=True)
class Family:
    """Members of the shape family, all arrays of shape (M,), lengths in 1/a.

    ``delta_z = 2 - z_c`` and ``delta_area = A - 4 pi``, ``delta_volume =
    V - 4 pi / 3`` are deviations from the unit sphere.  ``Rv = a R_v`` is the
    radius of the sphere of equal volume, ``x = delta / R_v``, ``eps`` the
    area strain and ``g = f / (T R_v)``.
    """

    lam: np.ndarray
    rho: np.ndarray | None
    R_1: np.ndarray
    phi_c: np.ndarray
    cap_height: np.ndarray
    delta_z: np.ndarray
    delta_area: np.ndarray
    delta_volume: np.ndarray
    Rv: np.ndarray
    x: np.ndarray
    eps: np.ndarray
    g: np.ndarray

    @property
    def R_0(self) -> np.ndarray:
        """Equatorial radius, units 1/a (where psi = pi/2)."""
        return 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * self.lam**2))

    @property
    def height(self) -> np.ndarray:
        """Height of the indenter apex above the substrate, units 1/a."""
        return 2.0 - self.delta_z - self.cap_height

    @property
    def g_tip(self) -> np.ndarray:
        """Force on the indenter / (T R_v): pi R_1² dP + 2 pi R_1 T sin(phi_c)."""
        return 2.0 * math.pi * self.R_1 * (self.R_1 + np.sin(self.phi_c)) / self.Rv


def _free_contour_half(lam: np.ndarray, n_panels: int):
    """Deviation integrals over psi in [0, pi/2] (the free contour's first quarter).

    Returns (dz, dA, dV) of shape (M,): the deficit of z, the excess of area and
    of volume relative to the unit sphere's first quarter.
    """
    WA = np.arcsinh(S_SPLIT / (2.0 * lam))
    w, wt = _panel_nodes(WA, n_panels)
    L = lam[:, None]
    ew = np.exp(w)
    e2 = ew * ew
    sh = np.sinh(w)
    S = 2.0 * L * sh
    jac = 2.0 * L * np.cosh(w) / np.sqrt(1.0 - S * S) * wt
    dz = np.sum(2.0 * L * sh / (e2 + 1.0) * jac, axis=1)
    dA = np.sum(2.0 * math.pi * L / (ew * (e2 + 1.0)) * jac, axis=1)
    dV = np.sum(2.0 * math.pi * L**3 * sh * (e2 + 1.0 - 1.0 / e2) / (e2 + 1.0) * jac, axis=1)

    psi, wp = _plain_nodes(np.full_like(lam, _PSI_SPLIT), np.full_like(lam, 0.5 * math.pi))
    S = np.sin(psi)
    L2 = L * L
    r = 0.5 * (S + np.sqrt(S * S + 4.0 * L2))
    D = r * r + L2
    dz = dz + np.sum(S * L2 / D * wp, axis=1)
    dA = dA + np.sum(2.0 * math.pi * L2 * L2 / (r * D) * wp, axis=1)
    dV = dV + np.sum(math.pi * L2 * S * (r * S + L2 * (1.0 + S / r)) / D * wp, axis=1)
    return dz, dA, dV


def _wrapped_segment(lam: np.ndarray, phi_c: np.ndarray, n_panels: int):
    """Integrals over psi = pi + phi, phi in [0, phi_c] (from the top to the indenter).

    Returns (dz, A, V): the drop in z (>= 0), the area and the (negative) volume
    contribution ``int pi r² sin(psi) ds``.
    """
    phi1 = np.minimum(phi_c, _PSI_SPLIT)
    WC = np.arcsinh(np.sin(phi1) / (2.0 * lam))
    w, wt = _panel_nodes(WC, n_panels)
    L = lam[:, None]
    ew = np.exp(w)
    e2 = ew * ew
    sh = np.sinh(w)
    S = 2.0 * L * sh
    jac = 2.0 * L * np.cosh(w) / np.sqrt(1.0 - S * S) * wt
    dz = np.sum(2.0 * L * sh / (e2 + 1.0) * jac, axis=1)
    A = np.sum(2.0 * math.pi * L / (ew * (e2 + 1.0)) * jac, axis=1)
    V = -np.sum(2.0 * math.pi * L**3 * sh / (e2 * (e2 + 1.0)) * jac, axis=1)

    phi, wp = _plain_nodes(phi1, phi_c)
    S = np.sin(phi)
    L2 = L * L
    r = 2.0 * L2 / (S + np.sqrt(S * S + 4.0 * L2))
    D = r * r + L2
    r2D = r * r / D
    dz = dz + np.sum(S * r2D * wp, axis=1)
    A = A + np.sum(2.0 * math.pi * r * r2D * wp, axis=1)
    V = V - np.sum(math.pi * S * r * r * r2D * wp, axis=1)
    return dz, A, V


def _n_panels(lam: np.ndarray) -> int:
    wmax = float(np.arcsinh(S_SPLIT / (2.0 * np.min(lam))))
    return max(1, math.ceil(wmax / _PANEL_W))


def _assemble(lam, rho, indenter: Indenter, half, n_panels) -> Family:
    dz_h, dA_h, dV_h = half
    con = indenter.contact(lam, rho)
    dz_c, A_c, V_c = _wrapped_segment(lam, con.phi_c, n_panels)
    delta_z = 2.0 * dz_h + dz_c
    delta_area = math.pi * lam**2 + 2.0 * dA_h + A_c + con.cap_area
    delta_volume = 2.0 * dV_h + V_c - con.cap_volume
    with np.errstate(invalid="ignore"):  # outside the domain: NaN, caught by callers
        lv = np.log1p(3.0 * delta_volume / (4.0 * math.pi))
    Rv = np.exp(lv / 3.0)
    # delta = 2 Rv - h = 2 (Rv - 1) + (2 - z_c) + cap height
    delta = 2.0 * np.expm1(lv / 3.0) + delta_z + con.cap_height
    eps = np.expm1(np.log1p(delta_area / (4.0 * math.pi)) - 2.0 * lv / 3.0)
    return Family(
        lam=lam, rho=rho, R_1=con.R_1, phi_c=con.phi_c, cap_height=con.cap_height,
        delta_z=delta_z, delta_area=delta_area, delta_volume=delta_volume,
        Rv=Rv, x=delta / Rv, eps=eps, g=2.0 * math.pi * lam**2 / Rv,
    )


def evaluate(lam: np.ndarray, indenter: Indenter, size_ratio: float | None = None) -> Family:
    """Evaluate the shape family; members are grouped by the number of w-panels they need.

    See :func:`_evaluate_group` for the parameters.
    """
    lam = np.atleast_1d(np.asarray(lam, dtype=float))
    if lam.size == 0:
        raise BadValueError("evaluate needs at least one lam")
    with np.errstate(divide="ignore"):
        need = np.maximum(1, np.ceil(np.arcsinh(S_SPLIT / (2.0 * lam)) / _PANEL_W)).astype(int)
    counts = np.unique(need)
    if counts.size == 1:
        return _evaluate_group(lam, indenter, size_ratio)
    parts = [(need == c, _evaluate_group(lam[need == c], indenter, size_ratio)) for c in counts]
    merged = {}
    for name in Family.__dataclass_fields__:
        if parts[0][1].__dict__[name] is None:
            merged[name] = None
            continue
        out = np.empty(lam.shape)
        for sel, fam in parts:
            out[sel] = getattr(fam, name)
        merged[name] = out
    return Family(**merged)


def _evaluate_group(lam: np.ndarray, indenter: Indenter, size_ratio: float | None = None) -> Family:
    """Evaluate the shape family at ``lam = a R_i`` (shape (M,), all > 0).

    Parameters
    ----------
    lam : ndarray, shape (M,)
        Dimensionless substrate contact radius.
    indenter : Indenter
    size_ratio : float, optional
        ``indenter.length_scale / R_v``; needed when the indenter has a length
        scale (sphere).  ``rho = a * length_scale`` is then found so that the
        vesicle volume matches: ``rho = size_ratio * (a R_v)``.
    """
    n_panels = _n_panels(lam)
    half = _free_contour_half(lam, n_panels)
    if indenter.length_scale is None:
        return _assemble(lam, None, indenter, half, n_panels)
    if size_ratio is None:
        raise BadValueError(f"{indenter!r} has a length scale: pass size_ratio = length / R_v")
    # rho = size_ratio * Rv(rho).  A few fixed-point steps land close (Rv depends
    # weakly on rho); then a bracketed Illinois iteration, robust at the kink
    # where the membrane reaches the probe's equator.
    def residual(r):
        fam = _assemble(lam, r, indenter, half, n_panels)
        return fam, size_ratio * fam.Rv - r

    rho = np.full_like(lam, size_ratio)
    for _ in range(3):
        fam, res = residual(rho)
        rho = np.where(np.isfinite(res), rho + res, rho)
    lo, hi = rho * (1.0 - 1e-3), rho * (1.0 + 1e-3)
    _, f_lo = residual(lo)
    _, f_hi = residual(hi)
    for _ in range(60):            # the residual decreases with rho: f_lo > 0 > f_hi
        bad_lo, bad_hi = f_lo <= 0.0, f_hi >= 0.0
        if not np.any(bad_lo | bad_hi):
            break
        lo = np.where(bad_lo, lo - 2.0 * (hi - lo), lo)
        hi = np.where(bad_hi, hi + 2.0 * (hi - lo), hi)
        lo = np.maximum(lo, 1e-300)
        _, f_lo = residual(lo)
        _, f_hi = residual(hi)
    side = np.zeros(lam.shape, dtype=int)
    for _ in range(200):
        rho = np.where(f_lo != f_hi, hi - f_hi * (hi - lo) / (f_hi - f_lo), 0.5 * (lo + hi))
        fam, res = residual(rho)
        # members outside the domain give NaN: they are left to the callers' checks
        done = ~np.isfinite(res) | (np.abs(res) <= 2e-15 * rho) | (hi - lo <= 4e-16 * rho)
        if np.all(done):
            return fam
        up = res > 0.0                       # root lies above rho
        f_hi = np.where(up & (side == 1), 0.5 * f_hi, f_hi)     # Illinois
        f_lo = np.where(~up & (side == -1), 0.5 * f_lo, f_lo)
        lo, f_lo = np.where(up, rho, lo), np.where(up, res, f_lo)
        hi, f_hi = np.where(up, hi, rho), np.where(up, f_hi, res)
        side = np.where(up, 1, -1)
    raise ComputationError(f"volume fixed point for {indenter!r} did not converge")


def free_contour(lam: float, phi_c: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Points (r, z) of the free contour of one family member, units 1/a.

    From the substrate contact (``r = lam``, ``z = 0``, ``psi = 0``) over the
    equator and the top (``psi = pi``) to the indenter contact
    (``psi = pi + phi_c``).  Points are spaced evenly in ``w`` where the contour
    bends on the scale ``lam`` and evenly in ``psi`` elsewhere; ``z`` is
    integrated panel by panel with Gauss-Legendre nodes.
    """
    lam = float(lam)
    if not lam > 0.0:
        raise BadValueError(f"free_contour needs lam > 0, got {lam!r}")
    n = max(int(n), 16)
    n_end = max(n // 8, 4)

    def w_psi(upper_s, count):
        W = math.asinh(upper_s / (2.0 * lam))
        return np.arcsin(np.minimum(2.0 * lam * np.sinh(np.linspace(0.0, W, count)), 1.0))

    lo = w_psi(S_SPLIT, n_end)                                   # [0, psi_split]
    mid = np.linspace(_PSI_SPLIT, math.pi - _PSI_SPLIT, n - 3 * n_end)[1:-1]
    hi = math.pi - lo[::-1]                                      # [pi - split, pi]
    phi1 = min(phi_c, _PSI_SPLIT)
    top = w_psi(math.sin(phi1), n_end)[1:]
    rest = np.linspace(phi1, phi_c, max(n_end, 2))[1:] if phi_c > phi1 else np.empty(0)
    psi = np.concatenate([lo, mid, hi, math.pi + top, math.pi + rest])

    def radius(p):
        s = np.sin(p)
        root = np.sqrt(s * s + 4.0 * lam * lam)
        return np.where(s >= 0.0, 0.5 * (s + root), 2.0 * lam * lam / (np.abs(s) + root))

    t, wt = _gauss01(8)
    a, b = psi[:-1, None], psi[1:, None]
    p = a + (b - a) * t[None, :]
    rp = radius(p)
    dz = np.sum(np.sin(p) * rp * rp / (rp * rp + lam * lam) * wt[None, :], axis=1) * (b - a)[:, 0]
    z = np.concatenate([[0.0], np.cumsum(dz)])
    return radius(psi), z
