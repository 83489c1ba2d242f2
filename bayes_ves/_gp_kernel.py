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
tested against celerite2 (:mod:`bayes_ves.gp`), which stays the reference and the path
without numba (``BAYES_VES_NO_NUMBA=1`` forces it, as for :mod:`bayes_ves._kernels`).
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import HAVE_NUMBA

__all__ = ["HAVE_NUMBA", "celerite_gram", "celerite_loglike"]

celerite_loglike = None

if HAVE_NUMBA:              # the one numba switch of the package: bayes_ves._kernels
    import numba

    @numba.njit(cache=True)
    def celerite_loglike(t, y, ac, bc, cc, dc, out):  # pragma: no cover - compiled
        """out[w] = log N(y[w] | 0, I + K_w) for rows w; -inf where the factorization fails.

        t (N,) sorted; y (W, N); ac, bc, cc, dc (W, Jc) complex-term coefficients.
        A term whose phase step d Δt stays below 1e-3 (the Matérn term always) advances
        cos/sin by rotation with Taylor-series step factors
        instead of two trigonometric calls per point (error < 1e-20 per step).
        """
        nw, n = y.shape
        jc = ac.shape[1]
        J = 2 * jc
        dtmax = 0.0
        for i in range(1, n):
            dtmax = max(dtmax, t[i] - t[i - 1])
        cs_ = np.empty(jc)
        sn_ = np.empty(jc)
        rot = np.empty(jc, dtype=np.bool_)
        S = np.empty((J, J))
        U = np.empty(J)
        V = np.empty(J)
        Wp = np.empty(J)
        f = np.empty(J)
        tmp = np.empty(J)
        p = np.empty(J)
        c = np.empty(J)
        log2pi = math.log(2.0 * math.pi)
        for w in range(nw):
            asum = 1.0
            for j in range(jc):
                asum += ac[w, j]
                c[2 * j] = cc[w, j]
                c[2 * j + 1] = cc[w, j]
            S[:, :] = 0.0
            f[:] = 0.0
            # n = 0
            for j in range(jc):
                cs = math.cos(dc[w, j] * t[0])
                sn = math.sin(dc[w, j] * t[0])
                V[2 * j] = cs
                V[2 * j + 1] = sn
                cs_[j] = cs
                sn_[j] = sn
                rot[j] = abs(dc[w, j]) * dtmax < 1e-3
            dprev = asum
            if not dprev > 0.0:
                out[w] = -np.inf
                continue
            for k in range(J):
                Wp[k] = V[k] / dprev
            zprev = y[w, 0]
            quad = zprev * zprev / dprev
            logdet = math.log(dprev)
            ok = True
            for i in range(1, n):
                dt = t[i] - t[i - 1]
                for j in range(jc):
                    e = math.exp(-c[2 * j] * dt)
                    p[2 * j] = e
                    p[2 * j + 1] = e
                    if rot[j]:
                        x = dc[w, j] * dt
                        x2 = x * x
                        cd = 1.0 - x2 * (0.5 - x2 / 24.0)
                        sd = x * (1.0 - x2 * (1.0 / 6.0 - x2 / 120.0))
                        cs = cs_[j] * cd - sn_[j] * sd
                        sn = sn_[j] * cd + cs_[j] * sd
                    else:
                        arg = dc[w, j] * t[i]
                        cs = math.cos(arg)
                        sn = math.sin(arg)
                    cs_[j] = cs
                    sn_[j] = sn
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
                z = y[w, i]
                for k in range(J):
                    z -= U[k] * f[k]
                    Wp[k] = (V[k] - tmp[k]) / dn
                quad += z * z / dn
                logdet += math.log(dn)
                dprev = dn
                zprev = z
            out[w] = -0.5 * (quad + logdet + n * log2pi) if ok else -np.inf


celerite_gram = None

if HAVE_NUMBA:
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
        cs_ = np.empty(jc)
        sn_ = np.empty(jc)
        rot = np.empty(jc, dtype=np.bool_)
        S = np.empty((J, J))
        U = np.empty(J)
        V = np.empty(J)
        Wp = np.empty(J)
        f = np.empty((J, M))
        tmp = np.empty(J)
        p = np.empty(J)
        c = np.empty(J)
        zprev = np.empty(M)
        z = np.empty(M)
        G = np.empty((M, M))
        for w in range(nw):
            asum = 1.0
            for j in range(jc):
                asum += ac[w, j]
                c[2 * j] = cc[w, j]
                c[2 * j + 1] = cc[w, j]
            S[:, :] = 0.0
            f[:, :] = 0.0
            G[:, :] = 0.0
            for j in range(jc):
                cs = math.cos(dc[w, j] * t[0])
                sn = math.sin(dc[w, j] * t[0])
                V[2 * j] = cs
                V[2 * j + 1] = sn
                cs_[j] = cs
                sn_[j] = sn
                rot[j] = abs(dc[w, j]) * dtmax < 1e-3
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
                dt = t[i] - t[i - 1]
                for j in range(jc):
                    e = math.exp(-c[2 * j] * dt)
                    p[2 * j] = e
                    p[2 * j + 1] = e
                    if rot[j]:
                        x = dc[w, j] * dt
                        x2 = x * x
                        cd = 1.0 - x2 * (0.5 - x2 / 24.0)
                        sd = x * (1.0 - x2 * (1.0 / 6.0 - x2 / 120.0))
                        cs = cs_[j] * cd - sn_[j] * sd
                        sn = sn_[j] * cd + cs_[j] * sd
                    else:
                        arg = dc[w, j] * t[i]
                        cs = math.cos(arg)
                        sn = math.sin(arg)
                    cs_[j] = cs
                    sn_[j] = sn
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
