"""Gaussian-process noise along the depth axis, through celerite2 (O(N) per evaluation).

The residual ``r = F - model`` of a force curve is modelled as white noise of
sd ``sigma`` [N] plus a stationary Gaussian process in the depth coordinate d [m]:

* ``noise="gp"``: a Matérn-3/2 process with amplitude ``gp_sigma`` [N] and length
  ``gp_length`` [m], ``k(τ) = gp_sigma² (1 + √3 τ/ℓ) exp(-√3 τ/ℓ)``: slow waves;
* ``noise="gp_ripple"``: plus a damped, stochastically driven harmonic oscillator
  (celerite2's ``SHOTerm``) with amplitude ``ripple_sigma`` [N], undamped period
  ``ripple_period`` [m] and quality factor ``ripple_q`` (nearly periodic for large Q):
  the optical-interference ripple of the baseline.

celerite2 (Foreman-Mackey et al. 2017) factorizes such covariances in O(N J²),
J = 2 (Matérn) or 4 (with the ripple).  It is an optional dependency: ``pip install
bayes_ves[gp]``.

Numerics.  The process is evaluated in units of ``sigma`` (so the diagonal is exactly 1
and the factorization is well conditioned) and of the depth span.  celerite2's
Matérn-3/2 term is an approximation, a complex term of frequency ``eps``; we set
``eps = MATERN_EPS_REL · √3/ℓ``, which keeps the kernel within 1e-7 gp_sigma² of the
exact one at every length (tested) and the term's coefficients bounded (a fixed
``eps`` makes them grow as 1/ℓ and costs digits at short lengths).  Points enter in order of
increasing depth (celerite needs sorted coordinates); the likelihood does not depend
on the order.  A factorization that fails numerically (only at amplitude ratios far
outside any real curve) gives ``-inf`` for that row and is counted in
:attr:`GPNoise.n_failed`.

A constant offset with a normal prior, b ~ N(mu_b, sd_b²), is Gaussian too: with
``offset_sd=sd_b`` it is integrated out exactly by a constant covariance term sd_b²
(a celerite term with c = d = 0), which removes the offset's strong coupling to the
process' long waves from the sampler; :meth:`GPNoise.offset_draws` then draws b from its
conditional posterior given the other parameters, so results still carry it.

Pointwise terms (for LOO) are the sequential conditionals ``log p(r_i | r_j, d_j < d_i)``,
which sum to the likelihood; they are returned in the curve's own order.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves import compiled
from bayes_ves.errors import BadValueError

__all__ = ["MATERN_EPS_REL", "GPNoise", "require_celerite2"]

#: celerite2's Matérn-3/2 approximation parameter relative to the term's rate √3/ℓ.
MATERN_EPS_REL = 3e-4
_LOG2PI = math.log(2.0 * math.pi)
_EMPTY = np.empty(0)


def require_celerite2():
    """Import celerite2, or raise a ValueError saying how to install it."""
    try:
        import celerite2
        import celerite2.driver
        import celerite2.terms
    except ImportError as e:
        raise BadValueError("Gaussian-process noise (noise='gp' or 'gp_ripple') needs celerite2: "
                            "a requirement of bayes_ves that is missing from this environment: "
                            "pip install celerite2 (or reinstall bayes_ves)") from e
    return celerite2


class GPNoise:
    """Gaussian-process noise of one curve's residuals.

    Parameters
    ----------
    depth : ndarray, shape (N,)
        The curve's depth axis [m] (any order; at least two distinct values).
    ripple : bool
        Add the SHO ripple term to the Matérn-3/2 term.
    offset_sd : float, optional
        Prior sd [N] of a constant offset integrated out of the likelihood (residuals
        passed in are then relative to its prior mean).

    Notes
    -----
    Parameter dicts ``v`` hold arrays of shape (W,) in SI units: ``sigma``,
    ``gp_sigma``, ``gp_length`` and, with the ripple, ``ripple_sigma``,
    ``ripple_period``, ``ripple_q``.
    """

    def __init__(self, depth: np.ndarray, *, ripple: bool, offset_sd: float | None = None) -> None:
        require_celerite2()
        if offset_sd is not None and not (math.isfinite(offset_sd) and offset_sd > 0):
            raise BadValueError(f"offset_sd={offset_sd!r} must be a positive force in newtons")
        self.offset_sd = offset_sd
        depth = np.asarray(depth, dtype=float)
        if depth.ndim != 1 or depth.size < 2:
            raise BadValueError(f"depth must be a 1-d array of >= 2 points, got shape {depth.shape}")
        if not np.all(np.isfinite(depth)):
            raise BadValueError("depth contains NaN or inf")
        self.ripple = bool(ripple)
        self.order = np.argsort(depth, kind="stable")
        self.inverse = np.empty_like(self.order)
        self.inverse[self.order] = np.arange(depth.size)
        d = depth[self.order]
        self.span = float(d[-1] - d[0])
        if not self.span > 0:
            raise BadValueError("a Gaussian process along the depth needs at least two distinct depths")
        self.t = np.ascontiguousarray((d - d[0]) / self.span)
        self.depth_sorted = np.ascontiguousarray(d)
        self.n = depth.size
        self._ones = np.ones(self.n)
        self.n_failed = 0

    # -- one row -----------------------------------------------------------------------
    def kernel(self, v: dict, k: int, *, offset: bool = True):
        """The celerite2 kernel of row k in scaled units (force / sigma, depth / span)."""
        from celerite2 import terms

        s = float(v["sigma"][k])
        rho = float(v["gp_length"][k]) / self.span
        term = terms.Matern32Term(sigma=float(v["gp_sigma"][k]) / s, rho=rho, eps=MATERN_EPS_REL * math.sqrt(3.0) / rho)
        if self.ripple:
            term = term + terms.SHOTerm(sigma=float(v["ripple_sigma"][k]) / s,
                                        rho=float(v["ripple_period"][k]) / self.span, Q=float(v["ripple_q"][k]))
        if offset and self.offset_sd is not None:
            term = term + terms.RealTerm(a=(self.offset_sd / s) ** 2, c=0.0)
        return term

    def _coefficients(self, v: dict, offset: bool = True) -> tuple[np.ndarray, ...]:
        """celerite complex-term coefficients (a, b, c, d) of every row, each shape (W, Jc), scaled units.

        The same as celerite2's ``Matern32Term`` and (underdamped, Q > 1/2) ``SHOTerm``
        ``get_coefficients``, computed for all rows at once (the term objects cost ~25 µs each).
        """
        s = np.asarray(v["sigma"], dtype=float)
        var = (np.asarray(v["gp_sigma"], dtype=float) / s) ** 2
        w0 = math.sqrt(3.0) * self.span / np.asarray(v["gp_length"], dtype=float)
        a, b, c, d = [var], [var / MATERN_EPS_REL], [w0], [MATERN_EPS_REL * w0]
        if self.ripple:
            q = np.asarray(v["ripple_q"], dtype=float)
            if np.any(q <= 0.5):
                raise BadValueError(f"ripple_q must be > 1/2 (an underdamped ripple), got {q[q <= 0.5][0]!r}")
            rvar = (np.asarray(v["ripple_sigma"], dtype=float) / s) ** 2
            w1 = 2.0 * math.pi * self.span / np.asarray(v["ripple_period"], dtype=float)
            f = np.sqrt(4.0 * q**2 - 1.0)
            cc = 0.5 * w1 / q
            a, b, c, d = [*a, rvar], [*b, rvar / f], [*c, cc], [*d, cc * f]
        if offset and self.offset_sd is not None:          # constant: a complex term with b = c = d = 0
            z = np.zeros_like(s)
            a, b, c, d = [*a, (self.offset_sd / s) ** 2], [*b, z], [*c, z], [*d, z]
        return tuple(np.ascontiguousarray(np.stack(x, axis=1)) for x in (a, b, c, d))

    def _factor(self, coef, k: int):
        from celerite2 import driver

        ac, bc, cc, dc = (x[k] for x in coef)
        J = 2 * ac.size
        c = np.repeat(cc, 2)
        a, U, V = driver.get_celerite_matrices(_EMPTY, ac, bc, dc, self.t, self._ones, np.empty(self.n),
                                                np.empty((self.n, J)), np.empty((self.n, J)))
        try:
            d, W = driver.factor(self.t, c, a, U, V, a, V)
        except driver.LinAlgError:
            self.n_failed += 1
            return None
        if not np.all(d > 0):
            self.n_failed += 1
            return None
        return c, U, W, d

    def _whiten(self, fac, r_scaled: np.ndarray) -> np.ndarray:
        """L^{-1} r for residuals in sorted order and sigma units, shape (N,)."""
        from celerite2 import driver

        c, U, W, _ = fac
        y = np.ascontiguousarray(r_scaled[:, None])
        return driver.solve_lower(self.t, c, U, W, y, np.empty_like(y))[:, 0]

    # -- vectorized over rows ------------------------------------------------------------
    def loglike(self, resid: np.ndarray, v: dict, *, backend: str | None = None) -> np.ndarray:
        """Log-likelihood of each row of residuals, shape (W, N) -> (W,).

        ``backend``: "numba" (the fused kernel of :mod:`bayes_ves.noise._gp_kernel`; the default where
        :func:`bayes_ves.compiled.enabled`, and usable by name wherever numba is installed) or "celerite2".
        """
        from bayes_ves.noise import _gp_kernel

        resid = np.atleast_2d(resid)
        sig = np.asarray(v["sigma"], dtype=float)
        coef = self._coefficients(v)
        backend = backend or ("numba" if compiled.enabled() else "celerite2")
        if backend == "numba":
            if not compiled.INSTALLED:             # asked for by name: runs even inside compiled.disabled()
                raise BadValueError("backend='numba' needs numba (pip install 'bayes_ves[fast]'; "
                                    "BAYES_VES_NO_NUMBA unset)")
            y = np.ascontiguousarray(resid[:, self.order] / sig[:, None])
            out = np.empty(resid.shape[0])
            _gp_kernel.celerite_loglike(self.t, y, *coef, out)
            self.n_failed += int(np.sum(np.isneginf(out)))
            return out - self.n * np.log(sig)
        if backend != "celerite2":
            raise BadValueError(f"backend={backend!r}: expected 'numba' or 'celerite2'")
        return self.pointwise(resid, v).sum(axis=1)

    def gram(self, X: np.ndarray, v: dict, *, backend: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per row w, ``X[w]ᵀ C_w⁻¹ X[w]`` (W, M, M) and ``log|C_w|`` (W,) for columns X (W, N, M) in
        the curve's order, C_w the white-plus-process covariance of row w (no offset term).

        ``log|C|`` is ``-inf`` where the factorization fails.  ``backend`` as in :meth:`loglike`.
        """
        from bayes_ves.noise import _gp_kernel

        X = np.asarray(X, dtype=float)
        nw, _, M = X.shape
        sig = np.asarray(v["sigma"], dtype=float)
        Y = np.ascontiguousarray(X[:, self.order, :] / sig[:, None, None])
        coef = self._coefficients(v, offset=False)
        gram = np.empty((nw, M, M))
        logdet = np.empty(nw)
        backend = backend or ("numba" if compiled.enabled() else "celerite2")
        if backend == "numba":
            if not compiled.INSTALLED:             # asked for by name: runs even inside compiled.disabled()
                raise BadValueError("backend='numba' needs numba (pip install 'bayes_ves[fast]'; "
                                    "BAYES_VES_NO_NUMBA unset)")
            _gp_kernel.celerite_gram(self.t, Y, *coef, gram, logdet)
        elif backend == "celerite2":
            from celerite2 import driver

            for k in range(nw):
                fac = self._factor(coef, k)
                if fac is None:
                    gram[k], logdet[k] = 0.0, -np.inf
                    continue
                c, U, W, d = fac
                Z = driver.solve_lower(self.t, c, U, W, Y[k], np.empty_like(Y[k]))
                gram[k] = (Z / d[:, None]).T @ Z
                logdet[k] = float(np.sum(np.log(d)))
        else:
            raise BadValueError(f"backend={backend!r}: expected 'numba' or 'celerite2'")
        self.n_failed += int(np.sum(np.isneginf(logdet)))
        return gram, logdet + 2.0 * self.n * np.log(sig)

    def basis_gram(self, y: np.ndarray, v: dict, table: tuple):
        """:meth:`gram` of the columns X = (y, G, H, 1, depth) (y (N,) [N] in the curve's order; G, H the
        forward model's basis at each row's ``radius`` and contact offset ``d0``; the depth [m] the
        baseline tilt's column), the basis computed inside the fused kernel
        :func:`bayes_ves.noise._gp_kernel.matern_basis_gram` from ``table``
        (:meth:`bayes_ves.physics.forward.ForwardModel.basis_table`).  Returns (gram (W, 5, 5), log|C| (W,)),
        or None where that kernel does not apply (no numba, the ripple term, an offset term).
        """
        from bayes_ves.noise import _gp_kernel

        if not compiled.enabled() or self.ripple or self.offset_sd is not None:
            return None
        sig = np.asarray(v["sigma"], dtype=float)
        radius = np.ascontiguousarray(v["radius"], dtype=float)
        coef = self._coefficients(v, offset=False)
        nw = sig.size
        gram = np.empty((nw, 5, 5))
        logdet = np.empty(nw)
        ys = np.ascontiguousarray(np.asarray(y, dtype=float)[self.order])
        _gp_kernel.matern_basis_gram(self.t, self.depth_sorted, ys, self.depth_sorted,
                                     np.ascontiguousarray(v["d0"], dtype=float),
                                     1.0 / radius, radius, 1.0 / sig, *coef, *table, gram, logdet)
        self.n_failed += int(np.sum(np.isneginf(logdet)))
        return gram, logdet + 2.0 * self.n * np.log(sig)

    def _rows(self, resid: np.ndarray, v: dict, *, offset: bool = True):
        """Per row k: (k, z, d, sigma_k) with z = L⁻¹ r / sigma_k in depth order and d the factor's
        diagonal, or (k, None, None, sigma_k) where the factorization fails."""
        sig = np.asarray(v["sigma"], dtype=float)
        coef = self._coefficients(v, offset=offset)
        for k in range(resid.shape[0]):
            fac = self._factor(coef, k)
            if fac is None:
                yield k, None, None, sig[k]
            else:
                yield k, self._whiten(fac, resid[k, self.order] / sig[k]), fac[3], sig[k]

    def pointwise(self, resid: np.ndarray, v: dict) -> np.ndarray:
        """Sequential conditional terms log p(r_i | r at smaller depths), shape (W, N), curve order."""
        resid = np.atleast_2d(resid)
        out = np.empty_like(resid, dtype=float)
        for k, z, d, s in self._rows(resid, v):
            if z is None:
                out[k] = -np.inf
                continue
            terms = -0.5 * (z * z / d + np.log(d) + _LOG2PI) - math.log(s)
            out[k] = terms[self.inverse]
        return out

    def innovations(self, resid: np.ndarray, v: dict) -> np.ndarray:
        """Standardized innovations (L D^1/2)^-1 r / sigma, shape (W, N), in depth order.

        White (iid standard normal) when the noise model is right.  Residuals here are
        from a mean that includes the offset (the offset term is left out).
        """
        resid = np.atleast_2d(resid)
        out = np.full(resid.shape, np.nan)
        for k, z, d, _ in self._rows(resid, v, offset=False):
            if z is None:
                raise BadValueError(f"the GP covariance of row {k} is numerically not positive definite")
            out[k] = z / np.sqrt(d)
        return out

    def sample(self, v: dict, rng: np.random.Generator) -> np.ndarray:
        """Noise draws (white plus GP, no offset) [N] for each parameter row, shape (W, N), curve order: with numba
        in one fused pass per row (:func:`bayes_ves.noise._gp_kernel.celerite_sample`), else by celerite2's
        factor and ``matmul_lower``; the same normals either way (row by row)."""
        from celerite2 import driver

        sig = np.asarray(v["sigma"], dtype=float)
        out = np.empty((sig.size, self.n))
        coef = self._coefficients(v, offset=False)
        if compiled.enabled():
            from bayes_ves.noise import _gp_kernel

            # the same normals in the same order as the loop below (row by row), the same algebra in one pass
            eps = rng.standard_normal((sig.size, self.n))
            bad = _gp_kernel.celerite_sample(self.t, *coef, eps, out)
            if bad >= 0:
                self.n_failed += 1
                raise BadValueError(f"the GP covariance of row {bad} is numerically not positive definite")
            out *= sig[:, None]
            return out[:, self.inverse]
        for k in range(sig.size):
            fac = self._factor(coef, k)
            if fac is None:
                raise BadValueError(f"the GP covariance of row {k} is numerically not positive definite")
            c, U, W, d = fac
            z = np.ascontiguousarray((rng.standard_normal(self.n) * np.sqrt(d))[:, None])
            # matmul_lower adds the strictly lower part to its output: start from z for L z
            y = driver.matmul_lower(self.t, c, U, W, z, z.copy())[:, 0]
            out[k] = sig[k] * y[self.inverse]
        return out

    def offset_draws(self, resid: np.ndarray, v: dict, rng: np.random.Generator | None) -> np.ndarray:
        """Draws of the integrated-out offset from its conditional posterior, one per row [N].

        ``resid`` (W, N) are relative to the offset's prior mean; returns that mean's
        correction: with K the covariance including the offset term, b | r is normal with
        mean sd² 1ᵀK⁻¹r and variance sd² - sd⁴ 1ᵀK⁻¹1.  ``rng=None`` gives the means.
        """
        from celerite2 import driver

        if self.offset_sd is None:
            raise BadValueError("offset_draws needs GPNoise(..., offset_sd=...)")
        resid = np.atleast_2d(resid)
        sig = np.asarray(v["sigma"], dtype=float)
        coef = self._coefficients(v)
        out = np.empty(resid.shape[0])
        for k in range(resid.shape[0]):
            fac = self._factor(coef, k)
            if fac is None:
                raise BadValueError(f"the GP covariance of row {k} is numerically not positive definite")
            c, U, W, d = fac
            Y = np.ascontiguousarray(np.column_stack([resid[k, self.order] / sig[k], np.ones(self.n)]))
            Z = driver.solve_lower(self.t, c, U, W, Y, np.empty_like(Y)) / d[:, None]
            Z = driver.solve_upper(self.t, c, U, W, Z, np.empty_like(Z))     # K⁻¹ [r, 1] (scaled)
            q = (self.offset_sd / sig[k]) ** 2
            mean = q * Z[:, 0].sum()
            var = max(q - q * q * Z[:, 1].sum(), 0.0)
            draw = mean if rng is None else mean + math.sqrt(var) * rng.standard_normal()
            out[k] = draw * sig[k]
        return out

    def conditional_mean(self, resid: np.ndarray, v: dict, k: int = 0) -> np.ndarray:
        """The correlated part of the noise inferred from residuals (N,) for row k of ``v`` [N].

        The mean of the Gaussian process (without the white part and the offset) given
        the residuals from a mean that includes the offset, in the curve's order.
        """
        import celerite2

        resid = np.asarray(resid, dtype=float)
        if resid.shape != (self.n,):
            raise BadValueError(f"resid has shape {resid.shape}; expected ({self.n},)")
        s = float(v["sigma"][k])
        gp = celerite2.GaussianProcess(self.kernel(v, k, offset=False), t=self.t, diag=self._ones)
        return gp.predict(resid[self.order] / s)[self.inverse] * s

    def dense_covariance(self, v: dict, k: int = 0, *, offset: bool = True) -> np.ndarray:
        """The full covariance matrix [N²] of row k in the curve's order (for tests; O(N²) memory)."""
        tt = self.t[self.inverse]
        K = self.kernel(v, k, offset=offset).get_value(tt[:, None] - tt[None, :]) + np.eye(self.n)
        return K * float(v["sigma"][k]) ** 2
