"""Fused evaluation kernels for the forward model (optional numba).

The numpy evaluation in :mod:`bayes_ves.physics.forward` makes some 25 whole-array
passes per call and is memory-bound.  With numba installed
(``pip install bayes_ves[fast]``) the same arithmetic - the depth ratio, the
bucket from the float's exponent and mantissa bits, eight gathers, two cubic
polynomials - runs in one fused loop.  A point is located without a logarithm
(a scalar ``log`` costs ~4 ns in a numba loop; the bit arithmetic ~0.5 ns).
The loops are written out in each kernel: a shared inlined helper made them
six times slower.

Both paths are tested against each other; which one runs is decided in
:mod:`bayes_ves.compiled` (``BAYES_VES_NO_NUMBA=1``, :func:`bayes_ves.compiled.disabled`).
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.compiled import numba

__all__ = ["basis_moments", "basis_rows", "force_angle_rows", "force_rows", "residual_sums", "small_cholesky",
           "store5"]

force_rows = None
basis_rows = None
force_angle_rows = None
residual_sums = None
basis_moments = None
small_cholesky = None
store5 = None

if numba is not None:
    _MANT = (1 << 52) - 1

    @numba.njit(cache=True, inline="always")
    def _locate(bits, e_min, e_max, kk, off, n_b):  # pragma: no cover - compiled
        """Bucket index and t in [0, 1) from the bits of a positive double."""
        e = (bits >> 52) - 1023
        if e < e_min:
            return 0, 0.0
        if e > e_max:
            return n_b - 1, 1.0
        o = e - e_min
        shift = 52 - kk[o]
        m = bits & _MANT
        low = m & ((1 << shift) - 1)
        return off[o] + (m >> shift), low * (1.0 / (1 << shift))

    @numba.njit(cache=True)
    def force_rows(depth, shift, invr, a, b, coef, e_min, e_max, kk, off, out):  # pragma: no cover
        """out[w, j] = f at x = (depth[., j] - shift[w]) invr[w]; 0 for x <= 0.

        ``depth`` has one row, or one per output row.
        """
        W, N = out.shape
        one = depth.shape[0] == 1
        n_b = coef.shape[1]
        buf = np.empty(1)
        bi = buf.view(np.int64)
        for w in range(W):
            dw = 0 if one else w
            sw, rw, aw, bw = shift[w], invr[w], a[w], b[w]
            for j in range(N):
                x = (depth[dw, j] - sw) * rw
                if x <= 0.0:
                    out[w, j] = 0.0
                    continue
                buf[0] = x
                i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                out[w, j] = x * (aw * g + bw * x * x * h)

    @numba.njit(cache=True)
    def basis_rows(depth, shift, invr, rad, coef, e_min, e_max, kk, off, G, H):  # pragma: no cover - compiled
        """G[w, j] = R x g(x) and H[w, j] = R x³ h(x) at x = (depth[., j] - shift[w]) invr[w], R = rad[w];
        0 for x <= 0: both columns in one pass over the table.  ``depth`` has one row, or one per output row."""
        W, N = G.shape
        one = depth.shape[0] == 1
        n_b = coef.shape[1]
        buf = np.empty(1)
        bi = buf.view(np.int64)
        for w in range(W):
            dw = 0 if one else w
            sw, rw, Rw = shift[w], invr[w], rad[w]
            for j in range(N):
                x = (depth[dw, j] - sw) * rw
                if x <= 0.0:
                    G[w, j] = 0.0
                    H[w, j] = 0.0
                    continue
                buf[0] = x
                i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                G[w, j] = x * (Rw * g)
                H[w, j] = x * (Rw * x * x * h)

    @numba.njit(cache=True)
    def residual_sums(depth, y, shift, invr, a, b, base, slope, tc, c, mode, coef, e_min, e_max, kk, off,
                      out):  # pragma: no cover - compiled
        """Per row w: sum_j r² (mode 0), sum_j log1p(c[w] r²) (mode 1), or the AR(1) form
        (the modes are :attr:`bayes_ves.physics.reductions.Reduction.kernel` of Squares, Log1pSquares,
        AR1Innovations)
        (1 - c²) r_0² + sum_j (r_j - c r_{j-1})² (mode 2); r = y_j - base[w] - slope[w] tc_j
        - f(x_wj) (the baseline's offset and tilt; ``tc`` the tilt column, the depth axis [m]).

        The force is never stored: one pass over the data per row.
        """
        W = out.shape[0]
        N = y.shape[0]
        one = depth.shape[0] == 1
        n_b = coef.shape[1]
        buf = np.empty(1)
        bi = buf.view(np.int64)
        for w in range(W):
            dw = 0 if one else w
            sw, rw, aw, bw, bb, cw = shift[w], invr[w], a[w], b[w], base[w], c[w]
            sl = slope[w]
            acc = 0.0
            prev = 0.0
            for j in range(N):
                x = (depth[dw, j] - sw) * rw
                f = 0.0
                if x > 0.0:
                    buf[0] = x
                    i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                    g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                    h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                    f = x * (aw * g + bw * x * x * h)
                r = y[j] - bb - sl * tc[j] - f
                if mode == 0:
                    acc += r * r
                elif mode == 1:
                    acc += math.log1p(cw * r * r)
                else:                       # AR(1): (1 - rho²) r_0² + sum (r_j - rho r_{j-1})²
                    if j == 0:
                        acc += (1.0 - cw * cw) * r * r
                    else:
                        e = r - cw * prev
                        acc += e * e
                prev = r
            out[w] = acc

    @numba.njit(cache=True, inline="always")
    def _store5(out, w, s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34,
                s44):  # pragma: no cover - compiled
        """Write the 15 sums of a symmetric 5 x 5 matrix into out[w] (outside the per-point loop)."""
        out[w, 0, 0] = s00
        out[w, 0, 1] = out[w, 1, 0] = s01
        out[w, 0, 2] = out[w, 2, 0] = s02
        out[w, 0, 3] = out[w, 3, 0] = s03
        out[w, 0, 4] = out[w, 4, 0] = s04
        out[w, 1, 1] = s11
        out[w, 1, 2] = out[w, 2, 1] = s12
        out[w, 1, 3] = out[w, 3, 1] = s13
        out[w, 1, 4] = out[w, 4, 1] = s14
        out[w, 2, 2] = s22
        out[w, 2, 3] = out[w, 3, 2] = s23
        out[w, 2, 4] = out[w, 4, 2] = s24
        out[w, 3, 3] = s33
        out[w, 3, 4] = out[w, 4, 3] = s34
        out[w, 4, 4] = s44

    @numba.njit(cache=True)
    def _white_moments(depth, y, tc, shift, invr, rad, coef, e_min, e_max, kk, off, out):  # pragma: no cover
        """:func:`basis_moments` of mode 0 (``sum_j X_j X_jᵀ``): the sums of (y, 1, tc) alone once for all rows,
        and per row only the points in contact and the nine sums with G or H in them."""
        W = out.shape[0]
        N = y.shape[0]
        n_b = coef.shape[1]
        buf = np.empty(1)
        bi = buf.view(np.int64)
        s00 = s03 = s04 = s33 = s34 = s44 = 0.0
        for j in range(N):
            s00 += y[j] * y[j]
            s03 += y[j]
            s04 += y[j] * tc[j]
            s33 += 1.0
            s34 += tc[j]
            s44 += tc[j] * tc[j]
        for w in range(W):
            sw, rw, Rw = shift[w], invr[w], rad[w]
            s01 = s02 = s11 = s12 = s13 = s14 = s22 = s23 = s24 = 0.0
            for j in range(N):
                x = (depth[0, j] - sw) * rw
                if x > 0.0:
                    buf[0] = x
                    i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                    g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                    h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                    x1 = Rw * x * g
                    x2 = Rw * x * x * x * h
                    x0, x4 = y[j], tc[j]
                    s01 += x0 * x1
                    s02 += x0 * x2
                    s11 += x1 * x1
                    s12 += x1 * x2
                    s13 += x1
                    s14 += x1 * x4
                    s22 += x2 * x2
                    s23 += x2
                    s24 += x2 * x4
            _store5(out, w, s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34, s44)

    @numba.njit(cache=True)
    def basis_moments(depth, y, tc, shift, invr, rad, c, mode, coef, e_min, e_max, kk, off,
                      out):  # pragma: no cover - compiled
        """Per row w, the 5 x 5 moments of the columns X_j = (y_j, G_j, H_j, 1, tc_j), G = R x g(x),
        H = R x³ h(x) at x = (depth_j - shift[w]) invr[w], R = rad[w], tc the baseline tilt's column
        (the depth axis [m]): sum_j X_j X_jᵀ (mode 0) or the AR(1) form
        (1 - c²) X_0 X_0ᵀ + sum_j e_j e_jᵀ, e_j = X_j - c X_{j-1} (mode 2).

        The basis is never stored: one pass over the data per row, scalar accumulators.
        """
        W = out.shape[0]
        N = y.shape[0]
        n_b = coef.shape[1]
        buf = np.empty(1)
        bi = buf.view(np.int64)
        if mode == 0:
            _white_moments(depth, y, tc, shift, invr, rad, coef, e_min, e_max, kk, off, out)
            return
        for w in range(W):
            sw, rw, Rw = shift[w], invr[w], rad[w]
            cw = c[w] if mode == 2 else 0.0
            s00 = s01 = s02 = s03 = s04 = s11 = s12 = s13 = s14 = s22 = s23 = s24 = s33 = s34 = s44 = 0.0
            p0 = p1 = p2 = p3 = p4 = 0.0
            for j in range(N):
                x = (depth[0, j] - sw) * rw
                x0 = y[j]
                x1 = 0.0
                x2 = 0.0
                x4 = tc[j]
                if x > 0.0:
                    buf[0] = x
                    i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                    g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                    h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                    x1 = Rw * x * g
                    x2 = Rw * x * x * x * h
                if j == 0 and mode == 2:
                    q = math.sqrt(1.0 - cw * cw)
                    e0, e1, e2, e3, e4 = q * x0, q * x1, q * x2, q, q * x4
                else:
                    e0, e1, e2 = x0 - cw * p0, x1 - cw * p1, x2 - cw * p2
                    e3, e4 = 1.0 - cw * p3, x4 - cw * p4
                p0, p1, p2, p3, p4 = x0, x1, x2, 1.0, x4
                s00 += e0 * e0
                s01 += e0 * e1
                s02 += e0 * e2
                s03 += e0 * e3
                s04 += e0 * e4
                s11 += e1 * e1
                s12 += e1 * e2
                s13 += e1 * e3
                s14 += e1 * e4
                s22 += e2 * e2
                s23 += e2 * e3
                s24 += e2 * e4
                s33 += e3 * e3
                s34 += e3 * e4
                s44 += e4 * e4
            _store5(out, w, s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34, s44)

    store5 = _store5

    @numba.njit(cache=True)
    def small_cholesky(A, b, ok, Linv, u, x, logdiag):  # pragma: no cover - compiled
        """Per row of small SPD matrices A (W, m, m): L = chol(A), Linv = L⁻¹, u = L⁻¹ b,
        x = A⁻¹ b, logdiag = sum log L_ii; ok[w] set False where A is not positive definite."""
        W, m = b.shape
        L = np.empty((m, m))
        for w in range(W):
            if not ok[w]:
                continue
            L[:, :] = 0.0
            good = True
            for i in range(m):
                for j in range(i + 1):
                    acc = A[w, i, j]
                    for k in range(j):
                        acc -= L[i, k] * L[j, k]
                    if i == j:
                        if not acc > 0.0:
                            good = False
                            break
                        L[i, i] = math.sqrt(acc)
                    else:
                        L[i, j] = acc / L[j, j]
                if not good:
                    break
            if not good:
                ok[w] = False
                continue
            ld = 0.0
            for i in range(m):
                ld += math.log(L[i, i])
            logdiag[w] = ld
            for i in range(m):                      # u = L⁻¹ b
                acc = b[w, i]
                for k in range(i):
                    acc -= L[i, k] * u[w, k]
                u[w, i] = acc / L[i, i]
            for i in range(m - 1, -1, -1):          # x = L⁻ᵀ u
                acc = u[w, i]
                for k in range(i + 1, m):
                    acc -= L[k, i] * x[w, k]
                x[w, i] = acc / L[i, i]
            for c in range(m):                      # Linv = L⁻¹ (lower)
                for i in range(m):
                    acc = 1.0 if i == c else 0.0
                    for k in range(i):
                        acc -= L[i, k] * Linv[w, k, c]
                    Linv[w, i, c] = acc / L[i, i] if i >= c else 0.0

    @numba.njit(cache=True)
    def force_angle_rows(depth, shift, invr, a, b, nodes, k, wts, e_min, e_max, kk, off,
                         out):  # pragma: no cover - compiled
        """As force_rows, with coefficients mixed per row from angle nodes k[w]..k[w]+3.

        The mixed coefficients of the last bucket are kept: depths along a
        curve are ordered, so most points reuse them.
        """
        W, N = out.shape
        one = depth.shape[0] == 1
        n_b = nodes.shape[2]
        c = np.empty(8)
        buf = np.empty(1)
        bi = buf.view(np.int64)
        for w in range(W):
            dw = 0 if one else w
            sw, rw, aw, bw = shift[w], invr[w], a[w], b[w]
            kw = k[w]
            w0, w1, w2, w3 = wts[0, w], wts[1, w], wts[2, w], wts[3, w]
            last = -1
            for j in range(N):
                x = (depth[dw, j] - sw) * rw
                if x <= 0.0:
                    out[w, j] = 0.0
                    continue
                buf[0] = x
                i, t = _locate(bi[0], e_min, e_max, kk, off, n_b)
                if i != last:
                    for r in range(8):
                        c[r] = (w0 * nodes[kw, r, i] + w1 * nodes[kw + 1, r, i]
                                + w2 * nodes[kw + 2, r, i] + w3 * nodes[kw + 3, r, i])
                    last = i
                g = ((c[3] * t + c[2]) * t + c[1]) * t + c[0]
                h = ((c[7] * t + c[6]) * t + c[5]) * t + c[4]
                out[w, j] = x * (aw * g + bw * x * x * h)
