"""A fused celerite log-likelihood over many walkers (optional numba).

celerite2's driver runs three calls per parameter row (build U and V, factorize,
solve), each with Python overhead, and keeps every matrix.  During sampling only the
log-likelihood is needed, so this kernel streams the same recursions of
Foreman-Mackey et al. (2017; celerite2's ``factor`` and ``solve_lower``) in one pass
per row, keeping the J x J state and nothing else:

    S_n = P_n (S_{n-1} + d_{n-1} W_{n-1}ᵀ W_{n-1}) P_n,     P_n = diag(exp(-c Δt_n))
    d_n = a_n - U_n S_n U_nᵀ,   W_n = (V_n - U_n S_n) / d_n
    f_n = P_n (f_{n-1} + W_{n-1} z_{n-1}),   z_n = y_n - U_n f_n

for complex terms (a_j, b_j, c_j, d_j): U_n = (a cos + b sin, a sin - b cos),
V_n = (cos, sin) of d_j t_n, and a_n = 1 + Σ a_j (unit white diagonal).  The result is
tested against celerite2 (:mod:`bayes_ves.noise.gp_algebra`), which stays the reference and the path
without numba (which path runs is decided in :mod:`bayes_ves.compiled`).

For the integrated-out amplitudes (:mod:`bayes_ves.inference.marginal`), :func:`celerite_gram` carries
the recursion for M columns, and :func:`matern_basis_gram` is its form for the one Matérn term
of ``noise="gp"`` with the columns (y, G, H, 1): the basis is evaluated from the forward
model's table row by row and the whole state lives in scalars (3.2x faster than building
the columns and calling :func:`celerite_gram`; 47 ns per point and row when written, 32 ns over
the 7800 rows of a real-like fit since it keeps what rows at one length, and at one length and
amplitude, share; with the decay and phase computed before the recursion, 33 ns at a new length and
24 ns at a kept one, 5000 points).  :func:`celerite_sample` draws the noise the same way (the
predictive's data).  Every kernel computes a row's decay and phase in a loop of its own before the
recursion (20-30 % faster than inside its loop; running two rows side by side in one loop, to overlap
their chains of dependent operations, was not faster: the loop is bound by its operations' throughput).
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.compiled import numba

if numba is not None:
    from bayes_ves.physics._kernels import _basis_row, _bucket_scales, _store5

__all__ = ["celerite_gram", "celerite_loglike", "celerite_sample", "matern_basis_gram"]

celerite_loglike = None
celerite_sample = None

if numba is not None:              # the one numba switch of the package: bayes_ves.compiled

    @numba.njit(cache=True)
    def _term_decay(t, c, d, rot, E, C, S):  # pragma: no cover - compiled
        """For one complex term (c, d) at the sorted points t (N,): E[i] = exp(-c (t_i - t_(i-1))) (E[0] = 1) and
        the phase (C[i], S[i]) = (cos, sin)(d t_i), advanced by rotation with Taylor-series step factors where
        ``rot`` (d Δt < 1e-3: error < 1e-20 per step), else by two trigonometric calls per point.  A loop of its
        own, before the recursion's (20-30 % faster than inside it)."""
        cs = math.cos(d * t[0])
        sn = math.sin(d * t[0])
        for i in range(t.shape[0]):
            dt = t[i] - t[i - 1] if i else 0.0
            E[i] = math.exp(-c * dt)
            if rot:
                xx = d * dt
                x2 = xx * xx
                cd = 1.0 - x2 * (0.5 - x2 / 24.0)
                sd = xx * (1.0 - x2 * (1.0 / 6.0 - x2 / 120.0))
                cs, sn = cs * cd - sn * sd, sn * cd + cs * sd
            else:
                cs = math.cos(d * t[i])
                sn = math.sin(d * t[i])
            C[i] = cs
            S[i] = sn

    @numba.njit(cache=True, error_model="numpy")
    def _celerite_pass(t, x, ac, bc, cc, dc, solve, ll, out):  # pragma: no cover - compiled
        """The celerite factorization of I + K_w (K = L D Lᵀ, L unit lower triangular) streamed row by row,
        with one of two products along it, both through ``f_n = P_n (f_{n-1} + W_{n-1} z_{n-1})``:

        * ``solve``: z = L⁻¹ x[w] (celerite2's ``solve_lower``, ``z_n = x_n - U_n f_n``) and
          ll[w] = log N(x[w] | 0, I + K_w); -inf where the factorization fails;
        * else: out[w] = L D^(1/2) x[w] (``z = D^(1/2) x``, celerite2's ``matmul_lower``,
          ``out_n = z_n + U_n f_n``), a draw of N(0, I + K_w) from standard normals x; the first row whose
          factorization fails is returned (-1 if none).

        Each term's decay and phase at every point come first, in a loop of their own (:func:`_term_decay`).
        """
        nw, n = x.shape
        jc = ac.shape[1]
        J = 2 * jc
        dtmax = 0.0
        for i in range(1, n):
            dtmax = max(dtmax, t[i] - t[i - 1])
        Ed = np.empty((jc, n))
        Cd = np.empty((jc, n))
        Sd = np.empty((jc, n))
        S = np.empty((J, J))
        U = np.empty(J)
        V = np.empty(J)
        Wp = np.empty(J)
        f = np.empty(J)
        tmp = np.empty(J)
        p = np.empty(J)
        log2pi = math.log(2.0 * math.pi)
        for w in range(nw):
            asum = 1.0
            for j in range(jc):
                asum += ac[w, j]
            S[:, :] = 0.0
            f[:] = 0.0
            # n = 0
            for j in range(jc):
                _term_decay(t, cc[w, j], dc[w, j], abs(dc[w, j]) * dtmax < 1e-3, Ed[j], Cd[j], Sd[j])
                V[2 * j] = Cd[j, 0]
                V[2 * j + 1] = Sd[j, 0]
            dprev = asum
            if not dprev > 0.0:
                if not solve:
                    return w
                ll[w] = -np.inf
                continue
            for k in range(J):
                Wp[k] = V[k] / dprev
            if solve:
                zprev = x[w, 0]
                quad = zprev * zprev / dprev
                logdet = math.log(dprev)
            else:
                zprev = math.sqrt(dprev) * x[w, 0]
                out[w, 0] = zprev
                quad = logdet = 0.0
            ok = True
            for i in range(1, n):
                for j in range(jc):
                    e = Ed[j, i]
                    cs = Cd[j, i]
                    sn = Sd[j, i]
                    p[2 * j] = e
                    p[2 * j + 1] = e
                    U[2 * j] = ac[w, j] * cs + bc[w, j] * sn
                    U[2 * j + 1] = ac[w, j] * sn - bc[w, j] * cs
                    V[2 * j] = cs
                    V[2 * j + 1] = sn
                # S <- P (S + d W W^T) P ;  f <- P (f + W z)
                for k in range(J):
                    f[k] = p[k] * (f[k] + Wp[k] * zprev)
                    for m in range(J):
                        S[k, m] = p[k] * p[m] * (S[k, m] + dprev * Wp[k] * Wp[m])
                # tmp = S U ; d = a - U tmp
                dn = asum
                for k in range(J):
                    s = 0.0
                    for m in range(J):
                        s += S[k, m] * U[m]
                    tmp[k] = s
                    dn -= U[k] * s
                if not dn > 0.0:
                    ok = False
                    break
                if solve:
                    z = x[w, i]
                    for k in range(J):
                        z -= U[k] * f[k]
                        Wp[k] = (V[k] - tmp[k]) / dn
                    quad += z * z / dn
                    logdet += math.log(dn)
                else:
                    z = math.sqrt(dn) * x[w, i]
                    yv = z
                    for k in range(J):
                        yv += U[k] * f[k]
                        Wp[k] = (V[k] - tmp[k]) / dn
                    out[w, i] = yv
                dprev = dn
                zprev = z
            if not solve:
                if not ok:
                    return w
                continue
            ll[w] = -0.5 * (quad + logdet + n * log2pi) if ok else -np.inf
        return -1

    @numba.njit(cache=True)
    def celerite_loglike(t, y, ac, bc, cc, dc, out):  # pragma: no cover - compiled
        """out[w] = log N(y[w] | 0, I + K_w) for rows w; -inf where the factorization fails.

        t (N,) sorted; y (W, N); ac, bc, cc, dc (W, Jc) complex-term coefficients (:func:`_celerite_pass`).
        """
        _celerite_pass(t, y, ac, bc, cc, dc, True, out, np.empty((0, 0)))

    @numba.njit(cache=True)
    def celerite_sample(t, ac, bc, cc, dc, eps, out):  # pragma: no cover - compiled
        """out[w] = L D^(1/2) eps[w], a draw of N(0, I + K_w) for rows w (K = L D Lᵀ; :func:`_celerite_pass`:
        the factorization of :func:`celerite_loglike` and celerite2's ``matmul_lower`` in one pass).

        t (N,) sorted; ac, bc, cc, dc (W, Jc) complex-term coefficients; eps (W, N) standard normals.
        Returns the first row whose factorization failed (d_n <= 0), or -1.
        """
        return _celerite_pass(t, eps, ac, bc, cc, dc, False, np.empty(0), out)


celerite_gram = None

if numba is not None:
    @numba.njit(cache=True, error_model="numpy")
    def celerite_gram(t, y, ac, bc, cc, dc, gram, logdet):  # pragma: no cover - compiled
        """gram[w] = Yᵀ (I + K_w)⁻¹ Y and logdet[w] = log|I + K_w| for the columns Y = y[w] (N, M).

        The recursion of :func:`celerite_loglike` carried for M right-hand sides at once
        (f is J x M); ``logdet`` is -inf where the factorization fails.
        """
        nw, n, M = y.shape
        jc = ac.shape[1]
        J = 2 * jc
        dtmax = 0.0
        for i in range(1, n):
            dtmax = max(dtmax, t[i] - t[i - 1])
        Ed = np.empty((jc, n))
        Cd = np.empty((jc, n))
        Sd = np.empty((jc, n))
        S = np.empty((J, J))
        U = np.empty(J)
        V = np.empty(J)
        Wp = np.empty(J)
        f = np.empty((J, M))
        tmp = np.empty(J)
        p = np.empty(J)
        zprev = np.empty(M)
        z = np.empty(M)
        G = np.empty((M, M))
        for w in range(nw):
            asum = 1.0
            for j in range(jc):
                asum += ac[w, j]
            S[:, :] = 0.0
            f[:, :] = 0.0
            G[:, :] = 0.0
            for j in range(jc):
                _term_decay(t, cc[w, j], dc[w, j], abs(dc[w, j]) * dtmax < 1e-3, Ed[j], Cd[j], Sd[j])
                V[2 * j] = Cd[j, 0]
                V[2 * j + 1] = Sd[j, 0]
            dprev = asum
            if not dprev > 0.0:
                gram[w, :, :] = 0.0
                logdet[w] = -np.inf
                continue
            for k in range(J):
                Wp[k] = V[k] / dprev
            for m in range(M):
                zprev[m] = y[w, 0, m]
            for a in range(M):
                for b in range(M):
                    G[a, b] += zprev[a] * zprev[b] / dprev
            ld = math.log(dprev)
            ok = True
            for i in range(1, n):
                for j in range(jc):
                    e = Ed[j, i]
                    cs = Cd[j, i]
                    sn = Sd[j, i]
                    p[2 * j] = e
                    p[2 * j + 1] = e
                    U[2 * j] = ac[w, j] * cs + bc[w, j] * sn
                    U[2 * j + 1] = ac[w, j] * sn - bc[w, j] * cs
                    V[2 * j] = cs
                    V[2 * j + 1] = sn
                for k in range(J):
                    for m in range(M):
                        f[k, m] = p[k] * (f[k, m] + Wp[k] * zprev[m])
                    for m in range(J):
                        S[k, m] = p[k] * p[m] * (S[k, m] + dprev * Wp[k] * Wp[m])
                dn = asum
                for k in range(J):
                    s = 0.0
                    for m in range(J):
                        s += S[k, m] * U[m]
                    tmp[k] = s
                    dn -= U[k] * s
                if not dn > 0.0:
                    ok = False
                    break
                for m in range(M):
                    zz = y[w, i, m]
                    for k in range(J):
                        zz -= U[k] * f[k, m]
                    z[m] = zz
                for k in range(J):
                    Wp[k] = (V[k] - tmp[k]) / dn
                for a in range(M):
                    za = z[a] / dn
                    for b in range(a, M):
                        G[a, b] += za * z[b]
                ld += math.log(dn)
                dprev = dn
                for m in range(M):
                    zprev[m] = z[m]
            if ok:
                for a in range(M):
                    for b in range(M):
                        gram[w, a, b] = G[a, b] if b >= a else G[b, a]
                logdet[w] = ld
            else:
                gram[w, :, :] = 0.0
                logdet[w] = -np.inf


matern_basis_gram = None

if numba is not None:
    @numba.njit(cache=True, error_model="numpy")
    def matern_basis_gram(t, ds, y, tc, shift, invr, rad, invsig, ac, bc, cc, dc, coef, e_min, e_max, kk, off,
                          gram, logdet):  # pragma: no cover - compiled
        """:func:`celerite_gram` for one complex term (the Matérn-3/2 process) and the columns
        X = (y, G, H, 1, tc) / sigma, the basis never stored beyond the row.

        t (N,) the scaled sorted depths; ds (N,) the same depths [m], y (N,) the forces [N] and
        tc (N,) the baseline tilt's column (the depth axis [m]) in that order; per row w: the contact
        offset shift, 1 / radius (invr), the radius (rad), 1 / sigma (invsig) and the term
        coefficients ac..dc (W, 1); coef and the grid arguments
        are the forward model's table (:func:`bayes_ves.physics._kernels.basis_moments`).  The basis is
        G = R x g(x), H = R x³ h(x) at x = (ds - shift) / R (zero for x <= 0), built per row in scratch
        columns from the contact on (:func:`bayes_ves.physics._kernels._basis_row`, the same numbers as in the
        recursion's loop).  Everything of the recursion lives in scalars; log|C| is accumulated as products of
        16 factors.  What does not depend on the row's contact offset and radius is kept from the last row
        that finished: at its (c, d) - the length - the decay and the phase at each point; at its whole
        (a, b, c, d, 1 / sigma) - every row of a contact offset's profile - the factorization itself and the
        columns (y, 1, tc), so that such a row runs only the recursions of G and H, from its contact on.  The
        points before the contact (G = H = 0 there, and so their part of the state) carry (y, 1, tc) alone.
        The same operations on the same numbers throughout, so the same results bit for bit.
        """
        nw = shift.shape[0]
        n = t.shape[0]
        dtmax = 0.0
        for i in range(1, n):
            dtmax = max(dtmax, t[i] - t[i - 1])
        scale = _bucket_scales(kk)
        xs = np.empty(n)
        gcol = np.empty(n)
        hcol = np.empty(n)
        # the decay and the phase at each point depend on the process's length alone (c, d): kept from the last
        # row with the same (c, d) - every row of a section at one length, of a contact offset's profile
        ek = np.empty(n)
        ck = np.empty(n)
        sk = np.empty(n)
        c_kept = d_kept = np.nan
        # the factorization and the fixed columns' solve at each point, kept from the last row with the same
        # (a, b, c, d, 1 / sigma): U, 1 / d_n, W after the point, z0 / d_n, z3, z4; and the fixed columns' sums
        u0k = np.empty(n)
        u1k = np.empty(n)
        invk = np.empty(n)
        w0k = np.empty(n)
        w1k = np.empty(n)
        q0k = np.empty(n)
        z3k = np.empty(n)
        z4k = np.empty(n)
        a_kept = b_kept = iv_kept = np.nan
        k00 = k03 = k04 = k33 = k34 = k44 = k_ld = 0.0
        for w in range(nw):
            a, b, c, d = ac[w, 0], bc[w, 0], cc[w, 0], dc[w, 0]
            asum = 1.0 + a
            sw, rw, Rw, iv = shift[w], invr[w], rad[w], invsig[w]
            rot = abs(d) * dtmax < 1e-3
            block = 16 if asum < 1e15 else 1
            if not asum > 0.0:
                gram[w, :, :] = 0.0
                logdet[w] = -np.inf
                continue
            kept = c == c_kept and d == d_kept
            whole = kept and a == a_kept and b == b_kept and iv == iv_kept
            c_kept, d_kept = np.nan, np.nan           # until this row has filled the arrays
            # the points before contact (depth <= shift, sorted): the basis columns G, H and their state are zero
            # there, and only (y, 1, tc) are carried
            ic = np.searchsorted(ds, sw, side="right")
            _basis_row(ds[ic:], sw, rw, Rw, coef, e_min, e_max, kk, off, scale, xs[ic:], gcol[ic:], hcol[ic:])
            z1 = z2 = 0.0
            g01 = g02 = g11 = g12 = g13 = g14 = g22 = g23 = g24 = 0.0
            f01 = f02 = f11 = f12 = 0.0
            if whole:
                # the factorization and the fixed columns are the kept row's: G and H from the contact on
                w0 = w0k[ic - 1] if ic > 0 else 0.0
                w1 = w1k[ic - 1] if ic > 0 else 0.0
                for i in range(ic, n):
                    e = ek[i]
                    f01 = e * (f01 + w0 * z1)
                    f02 = e * (f02 + w0 * z2)
                    f11 = e * (f11 + w1 * z1)
                    f12 = e * (f12 + w1 * z2)
                    U0 = u0k[i]
                    U1 = u1k[i]
                    z1 = gcol[i] * iv - U0 * f01 - U1 * f11
                    z2 = hcol[i] * iv - U0 * f02 - U1 * f12
                    inv = invk[i]
                    q0, z3, z4 = q0k[i], z3k[i], z4k[i]
                    q1, q2 = z1 * inv, z2 * inv
                    g01 += q0 * z1
                    g02 += q0 * z2
                    g11 += q1 * z1
                    g12 += q1 * z2
                    g13 += q1 * z3
                    g14 += q1 * z4
                    g22 += q2 * z2
                    g23 += q2 * z3
                    g24 += q2 * z4
                    w0 = w0k[i]
                    w1 = w1k[i]
                c_kept, d_kept = c, d
                _store5(gram, w, k00, g01, g02, k03, k04, g11, g12, g13, g14, g22, g23, g24, k33, k34, k44)
                logdet[w] = k_ld
                continue
            a_kept = b_kept = iv_kept = np.nan
            # the state before point 0: zero (point 0 is then the loop's first step, with dt = 0)
            cs = math.cos(d * t[0])
            sn = math.sin(d * t[0])
            dprev = 0.0
            w0 = w1 = 0.0
            z0 = z3 = z4 = 0.0
            g00 = g03 = g04 = g33 = g34 = g44 = 0.0
            ld = 0.0
            prod = 1.0
            cnt = 0
            s00 = s01 = s11 = 0.0
            f00 = f03 = f04 = 0.0
            f10 = f13 = f14 = 0.0
            ok = True
            if not kept:
                # the decay and the phase first, in a loop of their own (the same operations, so the same
                # numbers; the loop below then runs at 24 rather than 30 ns a point).
                # :func:`_term_decay` written out: called here, the kernel ran 5-20 % slower in each of four
                # alternating runs, even at a kept length, where the call does not run (it changes how the
                # whole loop compiles)
                for i in range(n):
                    dt = t[i] - t[i - 1] if i else 0.0
                    ek[i] = math.exp(-c * dt)
                    if rot:
                        xx = d * dt
                        x2 = xx * xx
                        cd = 1.0 - x2 * (0.5 - x2 / 24.0)
                        sd = xx * (1.0 - x2 * (1.0 / 6.0 - x2 / 120.0))
                        cs, sn = cs * cd - sn * sd, sn * cd + cs * sd
                    else:
                        cs = math.cos(d * t[i])
                        sn = math.sin(d * t[i])
                    ck[i] = cs
                    sk[i] = sn
            for i in range(n):
                e = ek[i]
                cs = ck[i]
                sn = sk[i]
                U0 = a * cs + b * sn
                U1 = a * sn - b * cs
                # f <- P (f + W z_prev);  S <- P (S + d W Wᵀ) P
                f00 = e * (f00 + w0 * z0)
                f03 = e * (f03 + w0 * z3)
                f04 = e * (f04 + w0 * z4)
                f10 = e * (f10 + w1 * z0)
                f13 = e * (f13 + w1 * z3)
                f14 = e * (f14 + w1 * z4)
                e2 = e * e
                s00 = e2 * (s00 + dprev * w0 * w0)
                s01 = e2 * (s01 + dprev * w0 * w1)
                s11 = e2 * (s11 + dprev * w1 * w1)
                t0 = s00 * U0 + s01 * U1
                t1 = s01 * U0 + s11 * U1
                dn = asum - U0 * t0 - U1 * t1
                if not dn > 0.0:
                    ok = False
                    break
                z0 = y[i] * iv - U0 * f00 - U1 * f10
                z3 = iv - U0 * f03 - U1 * f13
                z4 = tc[i] * iv - U0 * f04 - U1 * f14
                inv = 1.0 / dn
                q0, q3 = z0 * inv, z3 * inv
                if i >= ic:
                    f01 = e * (f01 + w0 * z1)
                    f02 = e * (f02 + w0 * z2)
                    f11 = e * (f11 + w1 * z1)
                    f12 = e * (f12 + w1 * z2)
                    z1 = gcol[i] * iv - U0 * f01 - U1 * f11
                    z2 = hcol[i] * iv - U0 * f02 - U1 * f12
                    q1, q2 = z1 * inv, z2 * inv
                    g01 += q0 * z1
                    g02 += q0 * z2
                    g11 += q1 * z1
                    g12 += q1 * z2
                    g13 += q1 * z3
                    g14 += q1 * z4
                    g22 += q2 * z2
                    g23 += q2 * z3
                    g24 += q2 * z4
                w0 = (cs - t0) * inv
                w1 = (sn - t1) * inv
                u0k[i] = U0
                u1k[i] = U1
                invk[i] = inv
                w0k[i] = w0
                w1k[i] = w1
                q0k[i] = q0
                z3k[i] = z3
                z4k[i] = z4
                g00 += q0 * z0
                g03 += q0 * z3
                g04 += q0 * z4
                g33 += q3 * z3
                g34 += q3 * z4
                g44 += z4 * z4 * inv
                prod *= dn
                cnt += 1
                if cnt == block:
                    ld += math.log(prod)
                    prod = 1.0
                    cnt = 0
                dprev = dn
            if ok:
                c_kept, d_kept = c, d
                ld += math.log(prod)
                a_kept, b_kept, iv_kept = a, b, iv
                k00, k03, k04, k33, k34, k44, k_ld = g00, g03, g04, g33, g34, g44, ld
                _store5(gram, w, g00, g01, g02, g03, g04, g11, g12, g13, g14, g22, g23, g24, g33, g34, g44)
                logdet[w] = ld
            else:
                gram[w, :, :] = 0.0
                logdet[w] = -np.inf
