"""The force is linear in its amplitudes: closed-form least squares for the start and the checks.

For a fixed contact offset and geometry, ``F = b + b' depth + sum_k a_k B_k(depth)``;
:func:`nnls2` solves the two-amplitude non-negative least squares (the baseline's offset
and tilt profiled out) row by row for many contact offsets at once,
:func:`baseline_columns` gives the baseline's columns of a fit, :func:`baseline_fit` the
least-squares baseline of residuals, and :func:`d0_grid` the offsets to scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.priors.distributions import Normal, Uniform

__all__ = ["COARSE_STRIDE", "REFINED_MINIMA", "ContactBasis", "ContactScan", "NnlsMoments", "baseline_columns",
           "baseline_fit", "contact_basis", "d0_grid", "nnls2", "nnls2_moments", "nnls2_of_moments", "nnls2_solve",
           "scan_contact"]


def _baseline_terms(priors) -> list[str]:
    """The baseline's free terms of a fit with ``priors``, in column order: "baseline" (the offset), "tilt"."""
    return [n for n in ("baseline", "tilt") if priors.get(n) is not None and not priors[n].fixed]


def baseline_columns(priors, depth: np.ndarray) -> np.ndarray | None:
    """The baseline's columns (N, m) of a fit with ``priors``: 1 for a free offset, the depth [m] for
    a free tilt (in that order); None when the baseline has neither."""
    cols = [np.ones(depth.size) if n == "baseline" else np.asarray(depth, dtype=float) for n in _baseline_terms(priors)]
    return np.column_stack(cols) if cols else None


def baseline_fit(resid: np.ndarray, priors, depth: np.ndarray) -> dict[str, float]:
    """Least-squares baseline of residuals (N,) [N]: {"baseline": offset [N], "tilt": slope [N/m]} for
    the free terms of ``priors``."""
    X = baseline_columns(priors, depth)
    if X is None:
        return {}
    coef = np.linalg.lstsq(X, resid, rcond=None)[0]
    return {n: float(c) for n, c in zip(_baseline_terms(priors), coef, strict=True)}


@dataclass(frozen=True)
class NnlsMoments:
    """What :func:`nnls2` needs of its columns whatever the data: the inner products of G and H (K,) with the
    baseline profiled out, and an orthonormal basis Q (N, m) of the baseline's columns (None for none)."""

    Sgg: np.ndarray
    Shh: np.ndarray
    Sgh: np.ndarray
    Q: np.ndarray | None


def nnls2_moments(G, H, baseline) -> NnlsMoments:
    """The data-free part of :func:`nnls2` (same arguments but ``y``): computed once, it serves every
    data vector fitted with the same columns (the signal checks fit a curve, its negation and the start)."""
    if baseline is True:
        baseline = np.ones((G.shape[1], 1))
    Sgg, Shh, Sgh = np.einsum("kn,kn->k", G, G), np.einsum("kn,kn->k", H, H), np.einsum("kn,kn->k", G, H)
    Q = None
    if baseline is not None and baseline is not False:
        Q, _ = np.linalg.qr(np.asarray(baseline, dtype=float))
        gq, hq = G @ Q, H @ Q                                  # (K, m)
        Sgg, Shh, Sgh = Sgg - np.einsum("km,km->k", gq, gq), Shh - np.einsum("km,km->k", hq, hq), \
            Sgh - np.einsum("km,km->k", gq, hq)
    return NnlsMoments(Sgg, Shh, Sgh, Q)


def nnls2_solve(m: NnlsMoments, G, H, y):
    """:func:`nnls2` of ``y`` (N,) from the columns' moments ``m`` (:func:`nnls2_moments` of G, H)."""
    Sgg, Shh, Sgh = m.Sgg, m.Shh, m.Sgh
    if m.Q is not None:
        y = y - m.Q @ (m.Q.T @ y)                              # the data projected (G·Py = PG·Py: exact)
    return _nnls_choice(Sgg, Shh, Sgh, G @ y, H @ y, float(y @ y))


def _nnls_choice(Sgg, Shh, Sgh, Sgy, Shy, Syy):
    """The two-amplitude non-negative least squares from the (baseline-profiled) inner products: both
    amplitudes free where both come out >= 0, else the better of one alone (the other at 0); (K,) each."""
    det = Sgg * Shh - Sgh**2
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (Shh * Sgy - Sgh * Shy) / det
        c = (Sgg * Shy - Sgh * Sgy) / det
        both = (a >= 0) & (c >= 0) & (det > 0)
        sse_both = np.where(both, Syy - a * Sgy - c * Shy, np.inf)
        a1 = np.where(Sgg > 0, np.maximum(Sgy / Sgg, 0), 0.0)
        sse_a = Syy - a1 * Sgy
        c1 = np.where(Shh > 0, np.maximum(Shy / Shh, 0), 0.0)
        sse_c = Syy - c1 * Shy
    choice = np.argmin(np.stack([sse_both, sse_a, sse_c]), axis=0)
    A = np.choose(choice, [np.where(both, a, 0), a1, np.zeros_like(a1)])
    C = np.choose(choice, [np.where(both, c, 0), np.zeros_like(c1), c1])
    sse = np.choose(choice, [sse_both, sse_a, sse_c])
    return A, C, np.maximum(sse, 0.0)


def nnls2(G, H, y, baseline):
    """Row-wise min ||y - X beta - a G - c H||² over a, c >= 0 and free beta; (K, N) inputs.

    ``baseline``: the baseline's columns X (N, m) (:func:`baseline_columns`), None for none; True is
    the offset alone (a column of ones), False none.  The baseline is profiled out with the projection
    P = I - QQᵀ (Q an orthonormal basis of its columns): the data are projected, and the columns' inner
    products corrected (u·Pv = u·v - (Qᵀu)·(Qᵀv)) without forming the projected (K, N) arrays.
    :func:`nnls2_moments` and :func:`nnls2_solve` are its two halves, for many ``y`` on the same columns."""
    return nnls2_solve(nnls2_moments(G, H, baseline), G, H, y)


def nnls2_of_moments(M: np.ndarray, baseline: tuple[int, ...] = (), sign: float = 1.0, level: float = 0.0):
    """:func:`nnls2` from the moments M (K, 5, 5) of the columns (y, G, H, 1, depth) of each row (a force
    model's :meth:`~bayes_ves.models.base.ForceModel.moments`), the columns ``baseline`` (of 3 and 4: the
    offset, the tilt) profiled out by their Schur complement; ``sign=-1`` fits -y, and ``level`` [N] is added
    to the data after the sign (moments taken of centred data: y = y_c + level).  The same minimum as
    :func:`nnls2` to rounding, without the (K, N) columns."""
    M = np.asarray(M, dtype=float)
    if sign < 0:
        flip = np.array([-1.0, 1.0, 1.0, 1.0, 1.0])
        M = M * flip[:, None] * flip[None, :]
    if level != 0.0:                                          # (y + level 1): T M Tᵀ, T = I + level e0 e3ᵀ
        M = M.copy()
        M[:, 0, :] += level * M[:, 3, :]
        M[:, :, 0] += level * M[:, :, 3]
    S = M[:, :3, :3]
    if baseline:
        b = list(baseline)
        MuB = M[:, :3][:, :, b]                                 # (K, 3, m)
        S = S - MuB @ np.linalg.solve(M[:, b][:, :, b], np.swapaxes(MuB, 1, 2))
    return _nnls_choice(S[:, 1, 1], S[:, 2, 2], S[:, 1, 2], S[:, 0, 1], S[:, 0, 2], S[:, 0, 0])


def d0_grid(prior, n: int = 241) -> np.ndarray:
    """Contact offsets [m] to scan over the prior of d0: its range, or +-4 sd of a normal prior."""
    if isinstance(prior, Uniform):
        return np.linspace(prior.lo, prior.hi, n)
    if isinstance(prior, Normal):
        lo, hi = max(prior.lo, prior.mu - 4 * prior.sd), min(prior.hi, prior.mu + 4 * prior.sd)
        return np.linspace(lo, hi, n)
    return np.array([prior.median()])


@dataclass
class ContactScan:
    """The best linear fit over contact offsets: the offsets scanned (K,), the geometry used, per offset the
    non-negative amplitudes and residual sum of squares (K,), and the scan's columns (``basis``;
    :meth:`columns` of one offset)."""

    a: np.ndarray
    c: np.ndarray
    sse: np.ndarray
    basis: ContactBasis

    @property
    def d0(self) -> np.ndarray:
        return self.basis.d0

    @property
    def geometry(self) -> dict:
        return self.basis.geometry

    @property
    def n_amplitudes(self) -> int:
        return self.basis.n_amplitudes

    @property
    def best(self) -> int:
        return int(np.argmin(self.sse))

    def columns(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The two amplitude columns (N,) at offset ``k`` (the second zero for one-amplitude models)."""
        return self.basis.columns(k)

    def residual(self, force: np.ndarray) -> np.ndarray:
        """``force`` (N,) [N] less the amplitudes' fit at the best offset (the baseline not removed)."""
        k = self.best
        g, h = self.columns(k)
        return force - self.a[k] * g - self.c[k] * h


#: A coarse :class:`ContactBasis`'s stride over the offsets, and how many of its scans' local minima it refines.
COARSE_STRIDE, REFINED_MINIMA = 4, 3


class ContactBasis:
    """The amplitude columns of a force model over contact offsets: the offsets (K,), the geometry (the
    priors' medians) and the number of amplitudes.  One basis serves every scan of the same depths,
    geometry and offsets.

    Where the force model has moments (:meth:`~bayes_ves.models.base.ForceModel.moments`: the tension
    model with numba), a scan of the data ``force`` given here - or of its negation - runs on the moments of
    (y, G, H, 1, depth) per offset, computed once without storing the columns (K x N x 2 floats: 7.7 MB for
    a 2000-point curve); other scans build the columns ``G``, ``H`` (K, N) on first use.  The moments are
    those of the data less their mean: a baseline offset far above the noise (a 1 µN offset under 5 pN of
    noise) would otherwise leave the sums of squares too few digits for the fit's residual; a free offset
    absorbs the shift exactly, and a fit without one adds it back (:func:`nnls2_of_moments`'s ``level``).
    ``coarse``: the moments of every :data:`COARSE_STRIDE`-th offset only, the others computed as scans need them
    (:func:`contact_basis`)."""

    def __init__(self, force_model, depth: np.ndarray, d0: np.ndarray, geometry: dict,
                 force: np.ndarray | None = None, *, coarse: bool = False) -> None:
        self.force_model, self.depth, self.d0, self.geometry = force_model, np.asarray(depth, dtype=float), d0, \
            geometry
        self.n_amplitudes = len(force_model.amplitudes)
        self._nnls: dict = {}
        self._columns = None
        self.force, self.M, self.level, self.done = None, None, 0.0, None
        if force is not None and self.n_amplitudes == 2:
            y = np.array(force, dtype=float)                # a copy: later scans are compared with it
            level = float(np.mean(y))
            first = np.unique(np.r_[np.arange(0, d0.size, COARSE_STRIDE), d0.size - 1]) if coarse \
                else np.arange(d0.size)
            got = self._moments(y - level, first)
            if got is not None:
                self.force, self.level = y, level
                self.M = np.full((d0.size, 5, 5), np.nan)
                self.M[first] = got
                self.done = np.zeros(d0.size, dtype=bool)
                self.done[first] = True

    def _moments(self, yc: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
        """The moments (len(rows), 5, 5) of the centred data ``yc`` at the offsets ``rows``, or None."""
        d0 = np.asarray(self.d0, dtype=float)[rows]
        v = {**{k: np.full(d0.size, float(x)) for k, x in self.geometry.items()}, "d0": d0}
        got = self.force_model.moments(self.depth, np.ascontiguousarray(yc), v)
        return None if got is None else got[0]

    def _fit_moments(self, cols: tuple, sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`nnls2_of_moments` over the offsets; a coarse basis (``coarse=True``: every
        :data:`COARSE_STRIDE`-th offset first) computes the moments of the offsets around the
        :data:`REFINED_MINIMA` lowest local minima of the rows it has, until those minima's neighbours are all
        in; rows it never computed get sse ``inf`` (amplitudes 0)."""
        level = 0.0 if 3 in cols else sign * self.level
        while True:
            rows = np.flatnonzero(self.done)
            a, c, sse = nnls2_of_moments(self.M[rows], cols, sign, level)
            if rows.size == self.d0.size:
                return a, c, sse
            pad = np.r_[np.inf, sse, np.inf]
            minima = np.flatnonzero((sse <= pad[:-2]) & (sse <= pad[2:]))
            minima = minima[np.argsort(sse[minima], kind="stable")[:REFINED_MINIMA]]
            # the offsets between each minimum's computed neighbours
            edge = np.r_[-1, rows, self.d0.size]
            want = np.zeros(self.d0.size, dtype=bool)
            for i in minima:
                want[edge[i] + 1:edge[i + 2]] = True
            new = np.flatnonzero(want & ~self.done)
            if new.size == 0:
                out = [np.zeros(self.d0.size), np.zeros(self.d0.size), np.full(self.d0.size, np.inf)]
                for full, part in zip(out, (a, c, sse), strict=True):
                    full[rows] = part
                return out[0], out[1], out[2]
            self.M[new] = self._moments(self.force - self.level, new)
            self.done[new] = True

    def _built(self) -> tuple[np.ndarray, np.ndarray]:
        if self._columns is None:
            basis = self.force_model.basis(self.depth, self.geometry, self.d0)
            self._columns = (basis[0], basis[1]) if len(basis) == 2 else (basis[0], np.zeros_like(basis[0]))
        return self._columns

    @property
    def G(self) -> np.ndarray:
        return self._built()[0]

    @property
    def H(self) -> np.ndarray:
        return self._built()[1]

    def columns(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The two amplitude columns (N,) at offset ``k`` (the second zero for one-amplitude models): the
        numbers of row k of :attr:`G` and :attr:`H`."""
        if self._columns is not None:
            return self._columns[0][k], self._columns[1][k]
        basis = self.force_model.basis(self.depth, self.geometry, self.d0[k:k + 1])
        return basis[0][0], (basis[1][0] if len(basis) == 2 else np.zeros(self.depth.size))

    def moments(self, baseline: np.ndarray | None) -> NnlsMoments:
        """:func:`nnls2_moments` of the columns with the baseline's columns ``baseline`` (N, m) or None,
        computed once per baseline."""
        key = None if baseline is None else (baseline.shape, np.ascontiguousarray(baseline).tobytes())
        if key not in self._nnls:
            self._nnls[key] = nnls2_moments(self.G, self.H, baseline)
        return self._nnls[key]

    def fit(self, force: np.ndarray, priors):
        """:func:`nnls2` of ``force`` at every offset, with the baseline of ``priors`` profiled out: on the
        moments where ``force`` is this basis's data or its negation (and the baseline is the offset and, or,
        the tilt along this basis's depths), on the columns otherwise."""
        if self.M is not None:
            sign = 1.0 if np.array_equal(force, self.force) else (-1.0 if np.array_equal(force, -self.force)
                                                                   else 0.0)
            if sign:
                return self._fit_moments(tuple({"baseline": 3, "tilt": 4}[n] for n in _baseline_terms(priors)), sign)
        return nnls2_solve(self.moments(baseline_columns(priors, self.depth)), self.G, self.H, force)


def contact_basis(force_model, priors, depth: np.ndarray, force: np.ndarray | None = None, *,
                  coarse: bool = False) -> ContactBasis:
    """The columns :func:`scan_contact` fits: offsets over the prior of d0, at the geometry's prior medians.
    ``force`` (N,): the data the scans will fit (and its negation), which then run on the columns' moments
    (see :class:`ContactBasis`).  ``coarse``: the scans of ``force`` (and its negation) find their minimum coarse
    to fine (every :data:`COARSE_STRIDE`-th offset, then every offset around the :data:`REFINED_MINIMA` lowest
    local minima of what is computed; 70-110 of 241 rows), for callers that need a scan's minimum and where it
    lies, not its profile: the full scan's minimum wherever its lowest offset lies beside one of those minima (a
    smooth profile: on every curve tested), above it otherwise, never below; the offsets left out get sse ``inf``.

    Raises BadValueError when every offset puts the curve beyond the model's domain.
    """
    geo, d0s = _contact_offsets(force_model, priors, depth)
    return ContactBasis(force_model, depth, d0s, geo, force, coarse=coarse)


def _contact_offsets(force_model, priors, depth: np.ndarray) -> tuple[dict, np.ndarray]:
    """The geometry (prior medians) and the contact offsets of :func:`contact_basis`."""
    geo = {name: priors[name].median() for name in force_model.geometry()}
    d0s = d0_grid(priors.d0)
    dmax = force_model.max_depth(geo)
    d0s = d0s[np.max(depth) - d0s <= dmax]
    if d0s.size == 0:
        shape = (f"a vesicle of radius {geo['radius']:.4g} m" if "radius" in geo else "this vesicle") + \
            (f" under {force_model.indenter!r}" if getattr(force_model, "indenter", None) is not None else "")
        raise BadValueError(f"the curve's depths ({np.max(depth):.4g} m) exceed the model's domain "
                            f"({dmax:.4g} m, for {shape}) for every contact offset in the prior: check the radii "
                            "and their units (the vesicle's: radius=, CLI --radius 11.4um; a spherical probe's: "
                            "CLI --sphere 2.5um), or crop the curve (max_force=, CLI --max-force 20nN)")
    return geo, d0s


def scan_contact(force_model, priors, depth: np.ndarray, force: np.ndarray, *,
                 basis: ContactBasis | None = None) -> ContactScan:
    """Scan the contact offset over its prior range at the geometry's prior medians and fit the
    amplitudes by :func:`nnls2` (the baseline's offset and tilt profiled out when the priors have them).

    ``basis``: the columns of :func:`contact_basis` for these depths and priors (computed when omitted;
    pass it to scan one curve several times, e.g. with and without a tilt, or the force negated).

    Raises BadValueError when every offset puts the curve beyond the model's domain.
    """
    b = contact_basis(force_model, priors, depth, force) if basis is None else basis
    a, c, sse = b.fit(force, priors)
    return ContactScan(a=a, c=c, sse=sse, basis=b)
