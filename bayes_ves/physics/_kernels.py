"""Fused evaluation kernels for the forward model (optional numba).

The numpy evaluation in :mod:`bayes_ves.physics.forward` makes some 25 whole-array
passes per call and is memory-bound.  With numba installed
(``pip install bayes_ves[fast]``) the same arithmetic - the depth ratio, the
bucket from the float's exponent and mantissa bits, eight gathers, two cubic
polynomials - runs in one fused loop.  A point is located without a logarithm
(a scalar ``log`` costs ~4 ns in a numba loop; the bit arithmetic ~0.5 ns).
The per-point loops of the force kernels are written out in each kernel: a shared
inlined helper made them six times slower.  The moments kernels instead build a
row's basis in scratch columns with one non-inlined helper (:func:`_basis_row`,
called once per row, without jumps in its loop) and sum over the columns as
vectors.

Both paths are tested against each other; which one runs is decided in
:mod:`bayes_ves.compiled` (``BAYES_VES_NO_NUMBA=1``, :func:`bayes_ves.compiled.disabled`).
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.compiled import numba

__all__ = ["basis_moments", "basis_rows", "force_angle_rows", "force_rows", "residual_sums", "solve_blocks",
           "store5"]

force_rows = None
basis_rows = None
force_angle_rows = None
residual_sums = None
basis_moments = None
solve_blocks = None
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
    def _basis_row(depth, sw, rw, Rw, coef, e_min, e_max, kk, off, scale, xs, G, H):  # pragma: no cover
        """G[j] = R x g(x) and H[j] = R x³ h(x) at x = (depth[j] - sw) rw, R = Rw; 0 for x <= 0.  The point is
        located as :func:`_locate` does - the same bucket and t bit for bit, ``scale[o]`` = 2^-(52 - kk[o]) -
        with selects in place of its early returns, so the loop has no jumps; ``xs`` (N,) is scratch."""
        N = G.shape[0]
        n_b = coef.shape[1]
        top = e_max - e_min
        bits = xs.view(np.int64)
        for j in range(N):
            xs[j] = (depth[j] - sw) * rw
        for j in range(N):
            x = xs[j]
            b = bits[j]
            e = (b >> 52) - 1023
            o = min(max(e - e_min, 0), top)
            s = 52 - kk[o]
            m = b & _MANT
            i = off[o] + (m >> s)
            t = (m & ((1 << s) - 1)) * scale[o]
            i = 0 if e < e_min else (n_b - 1 if e > e_max else i)
            t = 0.0 if e < e_min else (1.0 if e > e_max else t)
            g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
            h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
            inside = x > 0.0
            G[j] = Rw * x * g if inside else 0.0
            H[j] = Rw * x * x * x * h if inside else 0.0

    @numba.njit(cache=True)
    def _bucket_scales(kk):  # pragma: no cover - compiled
        """2^-(52 - kk[o]) per binade o: the t of :func:`_locate` is the mantissa's low bits times it."""
        scale = np.empty(kk.shape[0])
        for o in range(kk.shape[0]):
            scale[o] = 1.0 / (1 << (52 - kk[o]))
        return scale

    @numba.njit(cache=True)
    def basis_rows(depth, shift, invr, rad, coef, e_min, e_max, kk, off, G, H):  # pragma: no cover - compiled
        """G[w, j] = R x g(x) and H[w, j] = R x³ h(x) at x = (depth[., j] - shift[w]) invr[w], R = rad[w];
        0 for x <= 0: both columns in one pass over the table.  ``depth`` has one row, or one per output row."""
        W, N = G.shape
        one = depth.shape[0] == 1
        scale = _bucket_scales(kk)
        xs = np.empty(N)
        for w in range(W):
            _basis_row(depth[0 if one else w], shift[w], invr[w], rad[w], coef, e_min, e_max, kk, off, scale, xs,
                       G[w], H[w])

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

    @numba.njit(cache=True, fastmath={"reassoc"})
    def _white_sums(y, tc, G, H):  # pragma: no cover - compiled
        """The nine sums of sum_j X_j X_jᵀ, X = (y, G, H, 1, tc), with G or H in them (in any order: vectorised)."""
        s01 = s02 = s11 = s12 = s13 = s14 = s22 = s23 = s24 = 0.0
        for j in range(y.shape[0]):
            x0, x1, x2, x4 = y[j], G[j], H[j], tc[j]
            s01 += x0 * x1
            s02 += x0 * x2
            s11 += x1 * x1
            s12 += x1 * x2
            s13 += x1
            s14 += x1 * x4
            s22 += x2 * x2
            s23 += x2
            s24 += x2 * x4
        return s01, s02, s11, s12, s13, s14, s22, s23, s24

    @numba.njit(cache=True, fastmath={"reassoc"})
    def _ar1_sums(y, tc, G, H, c):  # pragma: no cover - compiled
        """The 15 sums of (1 - c²) X_0 X_0ᵀ + sum_{j>0} e_j e_jᵀ, e_j = X_j - c X_{j-1}, X = (y, G, H, 1, tc)."""
        q = math.sqrt(1.0 - c * c)
        e0, e1, e2, e3, e4 = q * y[0], q * G[0], q * H[0], q, q * tc[0]
        s00, s01, s02, s03, s04 = e0 * e0, e0 * e1, e0 * e2, e0 * e3, e0 * e4
        s11, s12, s13, s14 = e1 * e1, e1 * e2, e1 * e3, e1 * e4
        s22, s23, s24 = e2 * e2, e2 * e3, e2 * e4
        s33, s34, s44 = e3 * e3, e3 * e4, e4 * e4
        e3 = 1.0 - c
        for j in range(1, y.shape[0]):
            e0 = y[j] - c * y[j - 1]
            e1 = G[j] - c * G[j - 1]
            e2 = H[j] - c * H[j - 1]
            e4 = tc[j] - c * tc[j - 1]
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
        return s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34, s44

    @numba.njit(cache=True)
    def basis_moments(depth, y, tc, shift, invr, rad, c, mode, coef, e_min, e_max, kk, off,
                      out):  # pragma: no cover - compiled
        """Per row w, the 5 x 5 moments of the columns X_j = (y_j, G_j, H_j, 1, tc_j), G = R x g(x),
        H = R x³ h(x) at x = (depth_j - shift[w]) invr[w], R = rad[w], tc the baseline tilt's column
        (the depth axis [m]): sum_j X_j X_jᵀ (mode 0) or the AR(1) form
        (1 - c²) X_0 X_0ᵀ + sum_j e_j e_jᵀ, e_j = X_j - c X_{j-1} (mode 2).

        Per row the basis is built in two scratch columns (:func:`_basis_row`, a loop without jumps; kept for the
        next row where its geometry is the same) and the sums run over them as vectors (:func:`_white_sums`,
        :func:`_ar1_sums`; their order of addition is free, so the last bits differ from a sequential sum); in
        mode 0 the sums of (y, 1, tc) alone are taken once for all rows.  0.66x the time of one fused scalar loop
        per point.
        """
        W = out.shape[0]
        N = y.shape[0]
        scale = _bucket_scales(kk)
        xs = np.empty(N)
        G = np.empty(N)
        H = np.empty(N)
        s00 = s03 = s04 = s33 = s34 = s44 = 0.0
        if mode == 0:
            for j in range(N):
                s00 += y[j] * y[j]
                s03 += y[j]
                s04 += y[j] * tc[j]
                s33 += 1.0
                s34 += tc[j]
                s44 += tc[j] * tc[j]
        for w in range(W):
            # a row of the same geometry as the one before (the contact grid's rho at one contact offset) reuses
            # its basis
            if w == 0 or shift[w] != shift[w - 1] or invr[w] != invr[w - 1] or rad[w] != rad[w - 1]:
                _basis_row(depth[0], shift[w], invr[w], rad[w], coef, e_min, e_max, kk, off, scale, xs, G, H)
            if mode == 0:
                s01, s02, s11, s12, s13, s14, s22, s23, s24 = _white_sums(y, tc, G, H)
            else:
                s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34, s44 = _ar1_sums(
                    y, tc, G, H, c[w] if mode == 2 else 0.0)
            _store5(out, w, s00, s01, s02, s03, s04, s11, s12, s13, s14, s22, s23, s24, s33, s34, s44)

    store5 = _store5

    @numba.njit(cache=True)
    def solve_blocks(A, bvec, s, ok, mean, root, quad, logdet_a):  # pragma: no cover - compiled
        """Per row the Gaussian block of :func:`bayes_ves.inference.marginal.solve_block`, in one loop: A (W, m, m)
        Jacobi-scaled by d = sqrt|diag A|, L = chol(A_s), mean = A⁻¹ b, root = D⁻¹ L⁻ᵀ (root rootᵀ = A⁻¹),
        quad = s - |L⁻¹ b_s|², logdet_a = log|A|.  ``ok[w]`` is set False where A has a zero or non-finite
        diagonal, a non-finite entry, or is not positive definite; such a row gets mean 0, root 0, quad = s and
        logdet_a = 2 sum log d (d = 1 where the diagonal was unusable), as the numpy path."""
        W, m = bvec.shape
        L = np.empty((m, m))
        Li = np.empty((m, m))
        d = np.empty(m)
        u = np.empty(m)
        x = np.empty(m)
        for w in range(W):
            quad[w] = s[w]
            for i in range(m):
                mean[w, i] = 0.0
                for j in range(m):
                    root[w, i, j] = 0.0
            usable = ok[w]
            for i in range(m):
                di = math.sqrt(abs(A[w, i, i]))
                if not di > 0.0:
                    usable = False
                for j in range(m):
                    if not math.isfinite(A[w, i, j]):
                        usable = False
                d[i] = di
            if not usable:
                ok[w] = False
                logdet_a[w] = 0.0
                continue
            pd = 1.0
            for i in range(m):
                pd *= d[i]
            # one logarithm a row where the product is a normal float (a log costs as much as the Cholesky)
            if pd > 1e-300 and pd < 1e300:
                logdet_a[w] = 2.0 * math.log(pd)
            else:
                logd = 0.0
                for i in range(m):
                    logd += math.log(d[i])
                logdet_a[w] = 2.0 * logd
            good = True
            for i in range(m):
                for j in range(i + 1):
                    acc = A[w, i, j] / (d[i] * d[j])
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
            pl = 1.0
            uu = 0.0
            for i in range(m):                      # u = L⁻¹ b_s
                pl *= L[i, i]
                acc = bvec[w, i] / d[i]
                for k in range(i):
                    acc -= L[i, k] * u[k]
                u[i] = acc / L[i, i]
                uu += u[i] * u[i]
            if pl > 1e-300 and pl < 1e300:
                logdet_a[w] += 2.0 * math.log(pl)
            else:
                for i in range(m):
                    logdet_a[w] += 2.0 * math.log(L[i, i])
            quad[w] = s[w] - uu
            for i in range(m - 1, -1, -1):          # x = L⁻ᵀ u, mean = x / d
                acc = u[i]
                for k in range(i + 1, m):
                    acc -= L[k, i] * x[k]
                x[i] = acc / L[i, i]
                mean[w, i] = x[i] / d[i]
            for c in range(m):                      # L⁻¹ (lower), root[i, c] = L⁻¹[c, i] / d[i]
                for i in range(m):
                    acc = 1.0 if i == c else 0.0
                    for k in range(i):
                        acc -= L[i, k] * Li[k, c]
                    Li[i, c] = acc / L[i, i] if i >= c else 0.0
            for i in range(m):
                for c in range(m):
                    root[w, i, c] = Li[c, i] / d[i]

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
