"""Fast forward model: universal tables of the exact solver, interpolated.

For a cone the force is (:ref:`theory-scale-invariance`)

    f(delta) = R_v [T0 G(x) + K_A H(x)],   x = delta / R_v,
    G = g(x),  H = g(x) eps(x),

with one pair of universal functions per half-angle for every vesicle radius.

Table.  ``G/x`` and ``H/x**3`` vary slowly with ``log x`` (like a power of
``1/log(1/x)`` as x -> 0).  They are stored as cubic Hermite pieces on an
*octave grid*: every power of two ``[2**e, 2**(e+1))`` from ``X_MIN`` to the
end of the domain is cut into 2**k equal buckets in x (k = 6; k = 8 in the top
two octaves, where G and H bend fast near the end of a blunt indenter's
domain).  A point is located from the bits of its float - exponent and top
mantissa bits - with no logarithm.  Below ``X_MIN`` the functions are held at
their first value: ``G ∝ x``, ``H ∝ x**3``.

Node values come from the exact solver on a grid uniform in ``log x``
(0.025; 0.003 over the last unit), through cubic splines in ``log x`` and their
derivatives.  Small strains are a difference of nearly equal areas in the
exact solver; here ``eps`` at small depths comes instead from the
virtual-work identity ``eps(x) = (1/4 pi) int_0^x g dx'``, which has no
cancellation, so that H keeps its relative accuracy down to ``X_MIN``.
Building a cone's table takes about 0.06 s.

Evaluation: ``f = x (a G/x + b x² H/x³)`` with ``a = R_v T0``, ``b = R_v K_A``:
integer bit arithmetic, eight gathers and two cubic polynomials per point,
in one fused loop with numba (:mod:`bayes_ves.physics._kernels`), else as whole-array
numpy passes.

A sphere indenter's table depends on the probe-to-vesicle radius ratio: it is
built per ratio on first use, so one call takes one vesicle radius.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from bayes_ves import compiled
from bayes_ves._validation import as_finite_array, check_radius
from bayes_ves.errors import BadValueError, ComputationError
from bayes_ves.physics import _kernels, solver
from bayes_ves.physics.indenters import Cone, Indenter
from bayes_ves.physics.reductions import Reduction, Squares

__all__ = ["X_MIN", "ForwardModel"]

#: Lowest tabulated depth ratio delta / R_v (1e-7 nm on a 10 µm vesicle).
X_MIN = 1e-14
_DU = 0.025                 # construction grid: step in u = log x ...
_FINE_SPAN = 1.0            # ... over all but the last unit of u,
_FINE_FACTOR = 8            # ... which has a step _DU / _FINE_FACTOR
_K_BITS = 6                 # octave grid: 2**6 buckets per octave ...
_K_BITS_TOP = 8             # ... 2**8 in the top two octaves
_DV = 0.02                  # step in log tan(theta) for the angle table (0.33° at 18°, 0.56° at 40°)
_EPS_SWITCH = 1e-6          # below this strain, eps from virtual work
_GEOMETRIC = math.inf       # strain limit meaning "only geometry ends the family"
_MANT_BITS = 52


def _construction_nodes(x_top: float) -> np.ndarray:
    """Nodes in u = log x where the exact solver is evaluated to build a table."""
    u_min, u_top = math.log(X_MIN), math.log(x_top)
    m1 = math.ceil((u_top - _FINE_SPAN - u_min) / _DU)
    u_s = u_top - _FINE_SPAN
    m2 = math.ceil(_FINE_SPAN / _DU * _FINE_FACTOR)
    return np.concatenate([np.linspace(u_min, u_s, m1 + 1)[:-1], np.linspace(u_s, u_top, m2 + 1)])


@dataclass(frozen=True)
class _Octaves:
    """The octave grid: bucket 0 is the constant piece below 2**e_min; then, for each
    octave e = e_min..e_max, 2**k[e] buckets starting at index off[e]."""

    e_min: int
    e_max: int
    k: np.ndarray           # (n_oct,) int64 bucket bits per octave
    off: np.ndarray         # (n_oct,) int64 index of each octave's first bucket
    n_buckets: int

    @classmethod
    def up_to(cls, x_top: float) -> _Octaves:
        e_min = math.floor(math.log2(X_MIN))
        e_max = math.floor(math.log2(x_top))
        es = np.arange(e_min, e_max + 1)
        k = np.where(2.0**es >= x_top / 4.0, _K_BITS_TOP, _K_BITS).astype(np.int64)
        off = 1 + np.concatenate([[0], np.cumsum(2**k)[:-1]]).astype(np.int64)
        return cls(e_min=e_min, e_max=e_max, k=k, off=off, n_buckets=int(1 + np.sum(2**k)))

    def bucket_ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Left and right end x of every bucket >= 1, and the octave scale 2**e."""
        lefts, rights, scales = [], [], []
        for e, k in zip(range(self.e_min, self.e_max + 1), self.k, strict=True):
            K = 2**int(k)
            j = np.arange(K)
            lefts.append(2.0**e * (1 + j / K))
            rights.append(2.0**e * (1 + (j + 1) / K))
            scales.append(np.full(K, 2.0**e / K))
        return np.concatenate(lefts), np.concatenate(rights), np.concatenate(scales)

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bucket index and local t in [0, 1] of each x > 0 (numpy path; x <= 0 -> bucket 0)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        v = x.view(np.int64)
        e = (v >> _MANT_BITS) - 1023
        m = v & ((1 << _MANT_BITS) - 1)
        low = (e < self.e_min) | (x <= 0)
        high = e > self.e_max
        o = np.clip(e - self.e_min, 0, self.k.size - 1)
        k = self.k[o]
        shift = _MANT_BITS - k
        i = self.off[o] + (m >> shift)
        t = (m & ((np.int64(1) << shift) - 1)) * np.exp2(-shift.astype(np.float64))
        i = np.where(low, 0, np.where(high, self.n_buckets - 1, i))
        t = np.where(low, 0.0, np.where(high, 1.0, t))
        return i, t

    def coefficients(self, sg: CubicSpline, sh: CubicSpline) -> np.ndarray:
        """(8, n_buckets) ascending-power cubic Hermite pieces in t of G/x and H/x³.

        ``sg``, ``sh``: splines of G/x and H/x³ in u = log x.
        """
        xa, xb, scale = self.bucket_ends()
        ua, ub = np.log(xa), np.log(xb)          # the last bucket may reach a little past the top:
        rows = []                                # the spline's cubic extrapolation covers it
        for sp in (sg, sh):
            ya, yb = sp(ua), sp(ub)
            # dy/dt = dy/du * du/dx * dx/dt, with dx/dt = bucket width
            da, db = sp(ua, 1) * scale / xa, sp(ub, 1) * scale / xb
            c2 = 3 * (yb - ya) - 2 * da - db
            c3 = 2 * (ya - yb) + da + db
            first = sp(self.e_min * math.log(2.0))      # continuous with the first bucket
            for k, piece in enumerate((ya, da, c2, c3)):
                rows.append(np.concatenate([[first if k == 0 else 0.0], piece]))
        return np.ascontiguousarray(np.stack(rows))

    def kernel_args(self) -> tuple:
        return (self.e_min, self.e_max, self.k, self.off)


def _virtual_work_strain(u: np.ndarray, gx: CubicSpline) -> np.ndarray:
    """eps(x_j) = (1/4pi) int_0^{x_j} g dx = (1/4pi) int_{-inf}^{u_j} e^{2u} (g/x)(u) du."""
    t, w = np.polynomial.legendre.leggauss(10)
    t, w = 0.5 * (t + 1.0), 0.5 * w
    a, b = u[:-1, None], u[1:, None]
    q = a + (b - a) * t
    pieces = np.sum(np.exp(2.0 * q) * gx(q) * w, axis=1) * (b - a)[:, 0]
    tail = math.exp(2.0 * u[0]) * (gx(u[0]) / 2.0 - gx(u[0], 1) / 4.0)
    return (tail + np.concatenate([[0.0], np.cumsum(pieces)])) / (4.0 * math.pi)


def _exact_splines(indenter: Indenter, size_ratio: float | None, strain_limit: float,
                   x_top: float) -> tuple[CubicSpline, CubicSpline]:
    """Splines in u = log x of the exact G/x and H/x³ (G = g, H = g eps)."""
    u = _construction_nodes(x_top)
    x = np.exp(u)
    fam = solver.family_at(x, indenter, size_ratio, strain_limit)
    gx = CubicSpline(u, fam.g / x)
    eps = fam.eps.copy()
    small = eps < _EPS_SWITCH
    if np.any(small):
        vw = _virtual_work_strain(u, gx)
        k = int(np.nonzero(small)[0][-1]) + 1          # first node with eps >= switch
        if k < x.size and abs(vw[k] / eps[k] - 1.0) > 1e-7:
            raise ComputationError(f"virtual-work strain disagrees with the exact one ({vw[k]!r} vs {eps[k]!r})")
        eps[small] = vw[small]
    return gx, CubicSpline(u, fam.g * eps / x**3)


@dataclass(frozen=True)
class _Table:
    grid: _Octaves
    coef: np.ndarray        # (8, n_buckets)
    x_max: float            # where the solver's domain ends (MAX_AREA_STRAIN applies)


@functools.lru_cache(maxsize=64)
def _table(indenter: Indenter, size_ratio: float | None) -> _Table:
    x_max = solver.shape_table(indenter, size_ratio).domain.x_max
    grid = _Octaves.up_to(x_max)
    coef = grid.coefficients(*_exact_splines(indenter, size_ratio, solver.MAX_AREA_STRAIN, x_max))
    return _Table(grid=grid, coef=coef, x_max=x_max)


def _angle_var(theta_deg):
    """Interpolation variable for the half-angle: log tan(theta) (small angles enter as 1/tan)."""
    return np.log(np.tan(np.radians(theta_deg)))


@dataclass(frozen=True)
class _AngleTable:
    v: np.ndarray                  # (K,) uniform nodes in log tan(theta)
    grid: _Octaves                 # common to all angles
    coef: np.ndarray               # (K, 8, n_buckets)
    x_top: float


@functools.lru_cache(maxsize=8)
def _angle_table(lo: float, hi: float) -> _AngleTable:
    v_lo, v_hi = float(_angle_var(lo)), float(_angle_var(hi))
    n = math.ceil((v_hi - v_lo) / _DV)
    dv = (v_hi - v_lo) / n
    v = v_lo + dv * np.arange(-1, n + 2)          # one node of padding on each side
    thetas = np.degrees(np.arctan(np.exp(v)))
    # one grid up to the smallest geometric edge over the nodes (the family
    # continues past MAX_AREA_STRAIN, which is applied to the interpolated strain)
    x_top = min(solver.shape_table(Cone(float(t)), None, _GEOMETRIC).domain.x_max for t in thetas)
    grid = _Octaves.up_to(x_top)
    coefs = [grid.coefficients(*_exact_splines(Cone(float(t)), None, _GEOMETRIC, x_top)) for t in thetas]
    return _AngleTable(v=v, grid=grid, coef=np.stack(coefs), x_top=x_top)


def _lagrange4(theta_deg: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First node index k (W,) and 4-point Lagrange weights (4, W) for nodes k..k+3 (in log tan)."""
    step = nodes[1] - nodes[0]
    s = (_angle_var(theta_deg) - nodes[0]) / step
    k = np.clip(np.floor(s).astype(np.intp) - 1, 0, nodes.size - 4)
    r = s - k
    w = np.stack([-(r - 1) * (r - 2) * (r - 3) / 6, r * (r - 2) * (r - 3) / 2,
                  -r * (r - 1) * (r - 3) / 2, r * (r - 1) * (r - 2) / 6])
    return k, w


def _reduced_basis(grid: _Octaves, coef: np.ndarray, x: np.ndarray):
    """G/x and H/x³ at x (any shape; x <= 0 gets the X_MIN values); numpy path."""
    i, t = grid.locate(x)
    out = []
    for c0, c1, c2, c3 in (coef[:4], coef[4:]):
        a = np.take(c3, i)
        a *= t
        a += np.take(c2, i)
        a *= t
        a += np.take(c1, i)
        a *= t
        a += np.take(c0, i)
        out.append(a)
    return out[0], out[1]


class ForwardModel:
    """Fast f(delta) for one indenter, from precomputed universal tables.

    Parameters
    ----------
    indenter : Indenter
        ``Cone``, ``FlatPlate`` or ``Sphere``.
    half_angle_range_deg : (float, float), optional
        For a cone: also build a table over half-angles in this range (within
        [2, 43] degrees), so that ``force`` and ``basis`` accept a half-angle
        per parameter set (``half_angle_deg=``).  Building it takes about 1 s.

    Notes
    -----
    Accuracy against the exact solver: relative error below 1e-8 in force and
    in the basis functions from ``x = 1e-12`` to the end of the domain; the
    test suite measures the worst case at random depths and angles off the
    nodes.  Tables are cached in memory, per indenter.
    """

    def __init__(self, indenter: Indenter, *, half_angle_range_deg: tuple[float, float] | None = None) -> None:
        if not isinstance(indenter, Indenter):
            raise BadValueError(f"indenter={indenter!r} is not an Indenter; use Cone(...), Sphere(...) or FlatPlate()")
        self.indenter = indenter
        self.half_angle_range_deg = None
        self._angles = None
        if half_angle_range_deg is not None:
            if not isinstance(indenter, Cone) or indenter.half_angle_deg == 90.0:
                raise BadValueError("half_angle_range_deg needs a Cone indenter")
            lo, hi = (float(v) for v in half_angle_range_deg)
            if not (2.0 <= lo < hi <= 43.0):
                raise BadValueError(
                    f"half_angle_range_deg={half_angle_range_deg!r}: expected 2 <= low < high <= 43 degrees")
            if not lo <= indenter.half_angle_deg <= hi:
                raise BadValueError(f"the indenter's half-angle {indenter.half_angle_deg} is outside "
                                    f"half_angle_range_deg={half_angle_range_deg!r}")
            self.half_angle_range_deg = (lo, hi)
            self._angles = _angle_table(lo, hi)
        self._fixed = _table(indenter, None) if indenter.length_scale is None else None

    def __repr__(self) -> str:
        extra = "" if self._angles is None else f", half_angle_range_deg={self.half_angle_range_deg!r}"
        return f"ForwardModel({self.indenter!r}{extra})"

    # -- tables ----------------------------------------------------------------
    def _table_for(self, radius: np.ndarray) -> _Table:
        if self._fixed is not None:
            return self._fixed
        r = np.unique(radius)
        if r.size != 1:
            raise BadValueError(
                f"{self.indenter!r}: the table depends on probe radius / vesicle radius, so one call "
                f"takes one vesicle radius; got {r.size} different values")
        return _table(self.indenter, self.indenter.length_scale / check_radius(float(r[0])))

    def max_depth(self, radius: float, half_angle_deg: float | None = None) -> float:
        """Largest depth [m] inside the model's domain for a vesicle of ``radius`` [m]."""
        radius = check_radius(radius)
        if half_angle_deg is not None:
            self._check_angles(np.asarray(half_angle_deg, dtype=float))
            return solver.max_depth(radius=radius, indenter=Cone(float(half_angle_deg)))
        return self._table_for(np.asarray(radius)).x_max * radius

    def _check_angles(self, theta: np.ndarray) -> None:
        if self._angles is None:
            raise BadValueError("half_angle_deg per parameter set needs "
                                "ForwardModel(..., half_angle_range_deg=(lo, hi))")
        lo, hi = self.half_angle_range_deg
        bad = ~((theta >= lo) & (theta <= hi))
        if np.any(bad):
            raise BadValueError(f"half_angle_deg contains {theta[bad].ravel()[0]!r}; "
                                f"this model's range is [{lo}, {hi}] degrees")

    # -- evaluation ------------------------------------------------------------
    def _prepare(self, depth, radius, shift, half_angle_deg, T0=0.0, K_A=0.0):
        """Depths as (D, N) rows and one value per row of every parameter."""
        depth = as_finite_array("depth", depth, unit="m")
        if depth.ndim not in (1, 2):
            raise BadValueError(f"depth must have shape (N,) or (W, N), got {depth.shape}")
        radius = as_finite_array("radius", radius, unit="m")
        if np.any(radius <= 0):
            raise BadValueError(f"radius must be > 0 m, got {float(radius[radius <= 0].ravel()[0])!r}")
        if np.any(radius > 1e-3):
            raise BadValueError(f"radius {float(np.max(radius))!r} m is more than 1 mm: did you pass micrometres?")
        shift = as_finite_array("shift", 0.0 if shift is None else shift, unit="m")
        T0 = as_finite_array("T0", T0, unit="N/m")
        K_A = as_finite_array("K_A", K_A, unit="N/m")
        for name, v in (("T0", T0), ("K_A", K_A)):
            if np.any(v < 0):
                raise BadValueError(f"{name} contains {float(v[v < 0].ravel()[0])!r}; expected values >= 0 N/m")
        theta = None
        if half_angle_deg is not None:
            theta = as_finite_array("half_angle_deg", half_angle_deg)
            self._check_angles(theta)
        params = [radius, shift, T0, K_A] + ([] if theta is None else [theta])
        pshape = np.broadcast_shapes(*(a.shape for a in params))
        if len(pshape) > 1:
            raise BadValueError(f"parameters must be scalars or 1-d arrays (one per parameter set), got shape {pshape}")
        d2 = np.atleast_2d(depth)
        rows = max(d2.shape[0], pshape[0] if pshape else 1)
        if d2.shape[0] not in (1, rows):
            raise BadValueError(f"depth has {d2.shape[0]} rows but the parameters have {rows} values")
        out_shape = depth.shape if (depth.ndim == 1 and not pshape) else (rows, d2.shape[1])
        per_row = [np.ascontiguousarray(np.broadcast_to(a, pshape).reshape(-1) * np.ones(rows)) for a in params]
        radius_r, shift_r, T0_r, KA_r = per_row[:4]
        theta_r = per_row[4] if theta is not None else None
        return np.ascontiguousarray(d2), out_shape, radius_r, shift_r, T0_r, KA_r, theta_r

    def _x(self, d2, shift_r, radius_r):
        return (d2 - shift_r[:, None]) * (1.0 / radius_r)[:, None]

    def _inside(self, d2, shift_r, radius_r, theta_r) -> np.ndarray:
        """Per row: all depths inside the domain."""
        if d2.shape[1] == 0:
            return np.ones(radius_r.shape, dtype=bool)
        xmax = (np.max(d2, axis=1) - shift_r) / radius_r
        if theta_r is None:
            return xmax <= self._table_for(radius_r).x_max * (1.0 + 1e-12)
        # the angle table: the strain bound applies to the interpolated strain
        # eps = H / G = x² (H/x³) / (G/x) at each row's deepest point
        gx, hx = self._reduced_angles(np.maximum(xmax, 0.0)[:, None], theta_r)
        eps = np.maximum(xmax, 0.0) ** 2 * hx[:, 0] / gx[:, 0]
        # tolerances: round-off at the apex limit, interpolation error (< 1e-7) at the strain bound
        return (xmax <= self._angles.x_top * (1.0 + 1e-12)) & (eps <= solver.MAX_AREA_STRAIN * (1.0 + 1e-7))

    def _reduced_angles(self, x2, theta_r):
        """G/x and H/x³ at x2 (W, N), one half-angle per row; numpy path."""
        at = self._angles
        k, w = _lagrange4(theta_r, at.v)
        i, t = at.grid.locate(x2)
        out = []
        for rows in ((0, 1, 2, 3), (4, 5, 6, 7)):
            c = [sum(w[m][:, None] * at.coef[k[:, None] + m, r, i] for m in range(4)) for r in rows]
            out.append(((c[3] * t + c[2]) * t + c[1]) * t + c[0])
        return out[0], out[1]

    def _combine(self, d2, shift_r, radius_r, a_r, b_r, theta_r) -> np.ndarray:
        """Rows of a x (G/x) + b x³ (H/x³), zero for x <= 0; shape (rows, N)."""
        rows = radius_r.size
        if compiled.enabled():
            out = np.empty((rows, d2.shape[1]))
            invr = 1.0 / radius_r
            if theta_r is None:
                tab = self._table_for(radius_r)
                g = tab.grid
                _kernels.force_rows(d2, shift_r, invr, a_r, b_r, tab.coef, *g.kernel_args(), out)
            else:
                at, g = self._angles, self._angles.grid
                k, w = _lagrange4(theta_r, at.v)
                _kernels.force_angle_rows(d2, shift_r, invr, a_r, b_r, at.coef, k, np.ascontiguousarray(w),
                                          *g.kernel_args(), out)
            return out
        x = np.maximum(self._x(d2, shift_r, radius_r), 0.0)
        if theta_r is None:
            tab = self._table_for(radius_r)
            gx, hx = _reduced_basis(tab.grid, tab.coef, x)
        else:
            gx, hx = self._reduced_angles(x, theta_r)
        gx *= a_r[:, None]
        hx *= x
        hx *= x
        hx *= b_r[:, None]
        gx += hx
        gx *= x
        return gx

    def _raise_outside(self, d2, shift_r, radius_r, theta_r, inside):
        w = int(np.argmin(inside))
        th = None if theta_r is None else float(theta_r[w])
        dmax = self.max_depth(float(radius_r[w]), th)
        deepest = float(np.max(d2[w if d2.shape[0] > 1 else 0]) - shift_r[w])
        raise BadValueError(
            f"depth {deepest:.6g} m is beyond the model's domain: the largest allowed depth is {dmax:.6g} m "
            f"for radius {radius_r[w]:.6g} m{'' if th is None else f' and half-angle {th:g}°'}")

    def residual_sums(self, depth: np.ndarray, y: np.ndarray, T0: np.ndarray, K_A: np.ndarray,
                      radius: np.ndarray, shift: np.ndarray, baseline: np.ndarray, *,
                      tilt: np.ndarray | None = None, half_angle_deg: np.ndarray | None = None,
                      reduction: Reduction | None = None):
        """Fast path for likelihoods: per parameter set, the sum over points of the noise model's
        ``reduction`` (:mod:`bayes_ves.physics.reductions`; default :class:`~bayes_ves.physics.reductions.Squares`,
        ``sum r²``) of r = y - baseline - tilt depth - f(depth - shift), and the in-domain flag
        (``tilt`` [N/m] (W,): the baseline's slope along the depth axis; None: 0).  Fused with the
        force in one pass where the reduction has a kernel (and numba is installed), from the
        residuals otherwise.

        Unchecked: ``depth`` and ``y`` (N,) and the parameters (W,) must be finite
        float arrays (the likelihood validates them once).  Rows outside the
        domain get a sum of ``inf``.
        """
        reduction = Squares() if reduction is None else reduction
        d2 = depth.reshape(1, -1)
        radius = np.ascontiguousarray(radius, dtype=float)
        inside = self._inside(d2, shift, radius, half_angle_deg)
        a, b = radius * T0, radius * K_A
        slope = np.zeros(radius.shape) if tilt is None else np.ascontiguousarray(tilt, dtype=float)
        if compiled.enabled() and half_angle_deg is None and reduction.kernel is not None:
            tab = self._table_for(radius)
            out = np.empty(radius.shape)
            _kernels.residual_sums(d2, y, np.ascontiguousarray(shift, dtype=float), 1.0 / radius, a, b,
                                   np.ascontiguousarray(baseline, dtype=float), slope,
                                   np.ascontiguousarray(depth, dtype=float), reduction.coefficients(radius.size),
                                   reduction.kernel, tab.coef, *tab.grid.kernel_args(), out)
        else:
            r = y[None, :] - baseline[:, None] - slope[:, None] * d2 - self._combine(d2, shift, radius, a, b,
                                                                                   half_angle_deg)
            out = reduction.reduce(r)
        out[~inside] = np.inf
        return out, inside

    def basis_moments(self, depth: np.ndarray, y: np.ndarray, radius: np.ndarray, shift: np.ndarray, *,
                      reduction: Reduction | None = None):
        """Fast path for the integrated-out amplitudes: per parameter set, the moments (W, 5, 5) of the
        columns (y, G, H, 1, depth) (the last two: the baseline's offset and tilt) in the form of
        ``reduction`` (default :class:`~bayes_ves.physics.reductions.Squares`: ``sum_j X_j X_jᵀ``;
        :class:`~bayes_ves.physics.reductions.AR1Innovations`:
        ``(1 - rho²) X_0 X_0ᵀ + sum (X_j - rho X_{j-1})(...)ᵀ``) and the in-domain flag, or None
        without numba or for a reduction without a moments kernel (callers then build the columns).
        Not for a sampled angle.

        Unchecked, as :meth:`residual_sums`.
        """
        reduction = Squares() if reduction is None else reduction
        if not compiled.enabled() or not reduction.moments_kernel:
            return None
        d2 = depth.reshape(1, -1)
        radius = np.ascontiguousarray(radius, dtype=float)
        shift = np.ascontiguousarray(shift, dtype=float)
        inside = self._inside(d2, shift, radius, None)
        tab = self._table_for(radius)
        out = np.empty((radius.size, 5, 5))
        _kernels.basis_moments(d2, y, np.ascontiguousarray(depth, dtype=float), shift, 1.0 / radius, radius,
                               reduction.coefficients(radius.size), reduction.kernel, tab.coef,
                               *tab.grid.kernel_args(), out)
        return out, inside

    def basis_table(self, depth: np.ndarray, radius: np.ndarray, shift: np.ndarray):
        """For fused kernels that compute the basis themselves (:mod:`bayes_ves.noise._gp_kernel`): the
        table arguments ``(coef, e_min, e_max, kk, off)`` of the one radius in ``radius`` (W,) and
        the in-domain flag (W,) of each row at contact offsets ``shift`` (W,), or None without
        numba.  The basis is ``G = R x g(x)``, ``H = R x³ h(x)`` at ``x = (depth - shift) / R``
        with ``g, h`` the cubic pieces of ``coef``.  Not for a sampled angle.
        """
        if not compiled.enabled():
            return None
        radius = np.ascontiguousarray(radius, dtype=float)
        shift = np.ascontiguousarray(shift, dtype=float)
        inside = self._inside(np.asarray(depth, dtype=float).reshape(1, -1), shift, radius, None)
        tab = self._table_for(radius)
        return (tab.coef, *tab.grid.kernel_args()), inside

    def force(self, depth, T0, K_A, radius, *, shift=None, half_angle_deg=None, out_of_domain: str = "raise"):
        """Force [N] at indentation depth(s) for one or many parameter sets.

        Parameters
        ----------
        depth : array_like, shape (N,) or (W, N)
            Indentation depth [m]; depths <= 0 (before contact) give zero force.
        T0, K_A : float or array_like, shape (W,)
            Pre-stress and area compressibility modulus [N/m].
        radius : float or array_like, shape (W,)
            Vesicle radius [m].
        shift : float or array_like, shape (W,), optional
            Contact offset [m] subtracted from ``depth`` per parameter set:
            the force is ``f(depth - shift)``.
        half_angle_deg : float or array_like, shape (W,), optional
            Cone half-angle per parameter set [deg] (needs ``half_angle_range_deg``).
        out_of_domain : {"raise", "mask"}
            "raise": a depth beyond the domain raises ``ValueError``.  "mask":
            return ``(force, inside)``, ``inside`` a boolean per parameter set
            (shape (W,), or () for scalar parameters); rows outside are 0.

        Returns
        -------
        force : ndarray, shape (W, N), or (N,) when depth is (N,) and all parameters are scalars
        """
        if out_of_domain not in ("raise", "mask"):
            raise BadValueError(f"out_of_domain={out_of_domain!r}: expected 'raise' or 'mask'")
        d2, shape, radius_r, shift_r, T0_r, KA_r, theta_r = self._prepare(depth, radius, shift, half_angle_deg,
                                                                           T0, K_A)
        inside = self._inside(d2, shift_r, radius_r, theta_r)
        if out_of_domain == "raise" and not np.all(inside):
            self._raise_outside(d2, shift_r, radius_r, theta_r, inside)
        f = self._combine(d2, shift_r, radius_r, radius_r * T0_r, radius_r * KA_r, theta_r)
        if out_of_domain == "raise":
            return f.reshape(shape)
        f[~inside] = 0.0
        return f.reshape(shape), (inside if len(shape) == 2 else inside[0])

    def basis(self, depth, radius, *, shift=None, half_angle_deg=None) -> tuple[np.ndarray, np.ndarray]:
        """Basis functions (G, H) [m] with ``force = T0 * G + K_A * H``.

        Parameters
        ----------
        depth : array_like, shape (N,) or (W, N)
            Indentation depth [m].
        radius : float or array_like, shape (W,)
            Vesicle radius [m].
        shift : float or array_like, optional
            Contact offset [m] subtracted from ``depth``.
        half_angle_deg : float or array_like, optional

        Returns
        -------
        G, H : ndarray
            ``R_v g(x)`` and ``R_v g(x) eps(x)``, zero for depth <= 0.
        """
        d2, shape, radius_r, shift_r, _, _, theta_r = self._prepare(depth, radius, shift, half_angle_deg)
        inside = self._inside(d2, shift_r, radius_r, theta_r)
        if not np.all(inside):
            self._raise_outside(d2, shift_r, radius_r, theta_r, inside)
        if compiled.enabled() and theta_r is None:      # both columns in one pass (the same numbers)
            G, H = (np.empty((radius_r.size, d2.shape[1])) for _ in range(2))
            tab = self._table_for(radius_r)
            _kernels.basis_rows(d2, shift_r, 1.0 / radius_r, radius_r, tab.coef, *tab.grid.kernel_args(), G, H)
            return G.reshape(shape), H.reshape(shape)
        zero = np.zeros_like(radius_r)
        G = self._combine(d2, shift_r, radius_r, radius_r, zero, theta_r)
        H = self._combine(d2, shift_r, radius_r, zero, radius_r, theta_r)
        return G.reshape(shape), H.reshape(shape)
