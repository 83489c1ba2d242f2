"""The amplitudes integrated out exactly: a small, well-conditioned problem for the sampler.

The force is linear in its amplitudes and the baseline's offset and tilt,
``F = b + b' depth + sum_k a_k B_k(depth; d0, radius, angle)`` (T0 and K_A for the tension
model, E for Hertz), and for every Gaussian noise model (white, AR(1), the
Gaussian processes; ``NoiseModel.gaussian``) the likelihood is Gaussian in
``beta = (a, b, b')`` given the other parameters ``phi`` (contact offset, geometry,
noise).  With ``X = [B, 1, depth]`` and the noise covariance ``C(phi)``::

    A = Xᵀ C⁻¹ X + P,        beta_hat = A⁻¹ (Xᵀ C⁻¹ y + P m),
    log p(y | phi) = -1/2 (yᵀC⁻¹y + mᵀPm - beta_hatᵀ A beta_hat) - 1/2 log|C| - N/2 log 2π
                     - 1/2 log|A| + M/2 log 2π  [+ 1/2 log|P| - M_P/2 log 2π],

exactly, under a flat prior on the amplitudes and the baseline's normal priors
(precision ``P``, mean ``m``; the default priors of the offset and the tilt are normal and
enter exactly).  The sampler (:mod:`bayes_ves.inference.engine`) then explores ``phi`` only, and
``beta | phi, y`` is normal ``N(beta_hat, A⁻¹)``: drawn exactly afterwards.

The amplitudes' own priors (log-uniform, positive) are not flat.  The sampler's
target is tilted by ``h(phi) = prod_k pi_k(t_k)``, the prior density at the
conditional mean ``t_k = beta_hat_k`` (kept at least one conditional sd above
zero for positive priors, and inside the prior range), and the draws carry the
importance weight ``w = prod_k pi_k(a_k) / h(phi)`` (zero outside the prior
support): the exact ratio of the target to what was sampled, for any positive
``h``; the tilt only makes the weights nearly equal.  The
Pareto-k of the log-weights (Vehtari et al. 2015, PSIS) says whether the weights
are usable (k <= 0.7); the draws are then resampled to equal weights within each
walker.  When they are not (a posterior against the positivity bound, an
amplitude the data hardly constrain), :func:`bayes_ves.inference.sampling.fit_spec` samples
the amplitudes directly instead, and says so.

An amplitude whose conditional mean lies within ``Z_MIN`` conditional sds of zero (T0 of a
curve whose waves or noise hide the pre-stress), of a bound of its prior, or beyond one (K_A
asked below the prior's floor by a curve whose radius is not measured) would make those weights
uneven or all zero: its prior enters exactly instead, by quadrature - ``E[pi(a)]`` under its
conditional normal on a grid in log(a) joins the sampler's target, and the amplitude is drawn
from its exact conditional ``pi(a) N(a; m, s)`` by inverse CDF, the other amplitudes normal
given it.

Integrating the amplitudes out also removes the ridge between the radius and
K_A (and T0) from what the sampler sees: the conditional mean of K_A follows the
radius exactly.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from bayes_ves import compiled
from bayes_ves.errors import BadValueError, NumericalError
from bayes_ves.inference.importance import psis
from bayes_ves.models.likelihood import LogPosterior, Param, physical_values, sampling_vector
from bayes_ves.noise import noise_model
from bayes_ves.physics import _kernels
from bayes_ves.priors.distributions import Normal

__all__ = ["NUISANCE", "PARETO_K_MAX", "Z_MIN", "MarginalPosterior", "importance_ess", "integrable",
           "integrated_offset", "pareto_k", "prior_at_means", "psis", "resample", "solve_block", "to_sample"]

_LOG2PI = math.log(2.0 * math.pi)
#: The baseline's linear terms (offset [N], tilt [N/m]), integrated out with the amplitudes.
NUISANCE = ("baseline", "tilt")
#: Smallest distance, in conditional sds at the start, of an amplitude's conditional mean from zero
#: (positive priors) and from its prior's bounds for it to be integrated out with importance
#: weights; nearer, its prior enters by quadrature.  6, not 4: on real-like GP curves T0 at z = 4.8
#: and 5.4 at the start still reached z ~ 1 across the posterior of the contact offset, the weights
#: became uneven (importance ESS 1533 of 6006) and the drawn amplitudes' R-hat held the fit at
#: 29119 steps (152 s); by quadrature 6544 steps (52 s), the same intervals.
Z_MIN = 6.0
#: Largest Pareto-k of the importance weights accepted (Vehtari et al.: above 0.7 unreliable).
PARETO_K_MAX = 0.7


def integrable(lpost: LogPosterior) -> bool:
    """Whether the amplitudes of ``lpost`` can be integrated out (Gaussian noise, a free amplitude)."""
    noise_cls = noise_model(lpost.noise)
    free = [a for a in lpost.force_model.amplitudes if a not in lpost.fixed]
    return bool(noise_cls.gaussian and free)


class MarginalPosterior:
    """log p(phi | y): the posterior of ``lpost`` with its amplitudes (and baseline) integrated out.

    Parameters
    ----------
    lpost : LogPosterior
        The full posterior (its priors, force and noise models); the noise model must
        be Gaussian (:func:`integrable`).
    sample : tuple of str
        Amplitudes to keep sampled rather than integrated out.
    exact : str, optional
        One integrated-out amplitude whose prior enters by quadrature instead of an importance
        weight (one whose posterior reaches towards zero, where the weights would be uneven):
        its marginal ``E[pi(a)]`` under the conditional normal is computed on a grid in log(a)
        and it is drawn from its exact conditional by inverse CDF.

    Notes
    -----
    Same calling convention as :class:`~bayes_ves.models.likelihood.LogPosterior`: rows of
    ``theta`` (W, P), columns :attr:`names` (the non-linear parameters of ``lpost``).
    """

    def __init__(self, lpost: LogPosterior, *, sample: tuple[str, ...] = (), exact: str | None = None) -> None:
        if not integrable(lpost):
            raise BadValueError(f"noise={lpost.noise!r} with {lpost.force_model!r}: the amplitudes cannot be "
                                "integrated out (a Gaussian noise model and a free amplitude are needed)")
        self.full = lpost
        self.force_model = lpost.force_model
        self.priors, self.curve, self.noise = lpost.priors, lpost.curve, lpost.noise
        self.depth, self.force = lpost.depth, lpost.force
        fm = lpost.force_model
        unknown = [a for a in sample if a not in fm.amplitudes or a in lpost.fixed]
        if unknown:
            raise BadValueError(f"sample={unknown}: not free amplitudes of {fm!r}")
        self.amplitudes = [a for a in fm.amplitudes if a not in lpost.fixed and a not in sample]
        if not self.amplitudes:
            raise BadValueError("nothing left to integrate out: every amplitude is fixed or sampled")
        #: the baseline's free linear terms (offset, tilt), integrated out with the amplitudes
        self.nuisance = [n for n in NUISANCE if lpost.priors.get(n) is not None and not lpost.priors[n].fixed]
        self.baseline_free = "baseline" in self.nuisance
        #: name -> (mean, precision) of a nuisance term's normal prior entering exactly (the others
        #: enter by importance weights)
        self.nuisance_normal = {}
        for n in self.nuisance:
            b = lpost.priors[n]
            if isinstance(b, Normal) and math.isinf(b.lo) and math.isinf(b.hi):
                self.nuisance_normal[n] = (float(b.mu), 1.0 / float(b.sd) ** 2)
        self.baseline_normal = self.nuisance_normal.get("baseline")
        #: the integrated-out variables, in column order
        self.linear = [*self.amplitudes, *self.nuisance]
        self.noise_model = noise_model(lpost.noise)(self.depth)
        self.params: list[Param] = [p for p in lpost.params if p.name not in self.linear]
        self.sampled_amplitudes = tuple(sample)
        self.fixed = {k: v for k, v in lpost.fixed.items()}
        if exact is not None and (exact not in self.amplitudes or not lpost.priors[exact].lo > 0):
            raise BadValueError(f"exact={exact!r}: expected an integrated-out amplitude with a positive prior")
        self.exact = exact
        self._exact_k = None if exact is None else self.linear.index(exact)
        self._weighted = [(k, lpost.priors[n]) for k, n in enumerate(self.linear)
                          if n not in self.nuisance_normal and n != exact]
        self.marginal_baseline = None
        # columns of the moments: y, every amplitude's basis, 1, depth
        self._all = list(fm.amplitudes)

    # -- parameters (the LogPosterior convention) ----------------------------------------
    @property
    def names(self) -> list[str]:
        return [p.sample_name for p in self.params]

    @property
    def ndim(self) -> int:
        return len(self.params)

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Physical values (W,) of the sampled and fixed parameters (not the integrated-out ones)."""
        return physical_values(self.params, self.fixed, theta)

    def pack(self, values: dict[str, float]) -> np.ndarray:
        return sampling_vector(self.params, values)

    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(theta)
        lp = np.zeros(theta.shape[0])
        for k, p in enumerate(self.params):
            lp += p.log_prior(theta[:, k])
        return lp

    # -- the Gaussian block ----------------------------------------------------------------
    def columns(self, v: dict) -> tuple[np.ndarray, np.ndarray]:
        """Columns [y, every amplitude's basis..., 1, depth] (W, N, 3 + K) and the in-domain flag (W,)."""
        fm, n = self.force_model, self.depth.size
        w = v["d0"].shape[0]
        zero, one = np.zeros(w), np.ones(w)
        cols = np.empty((w, n, 3 + len(self._all)))
        inside = np.ones(w, dtype=bool)
        base = {**v, **{a: zero for a in self._all}}
        cols[:, :, 0] = self.force
        for k, a in enumerate(self._all):
            f, ok = fm.force(self.depth, {**base, a: one}, v["d0"])
            cols[:, :, 1 + k] = f
            inside &= ok
        cols[:, :, -2] = 1.0
        cols[:, :, -1] = self.depth[None, :]
        return cols, inside

    def _column(self, name: str) -> int:
        """Index of a linear variable's column in [y, bases..., 1, depth]."""
        K = len(self._all)
        return {"baseline": 1 + K, "tilt": 2 + K}.get(name) or 1 + self._all.index(name)

    def _projection(self, v: dict) -> np.ndarray:
        """T (W, 1 + M, 3 + K): [y - known part, integrated columns] = T [y, bases, 1, depth]."""
        w = v["d0"].shape[0]
        K = len(self._all)
        T = np.zeros((w, 1 + len(self.linear), 3 + K))
        T[:, 0, 0] = 1.0
        for k, a in enumerate(self._all):
            if a not in self.amplitudes:                     # fixed or sampled: a known part of the force
                T[:, 0, 1 + k] = -v[a]
        for name in NUISANCE:                                # a fixed offset or tilt: known too
            if name not in self.nuisance and name in v:
                T[:, 0, self._column(name)] = -v[name]
        for m, name in enumerate(self.linear):
            T[:, 1 + m, self._column(name)] = 1.0
        return T

    def gram(self, v: dict, moments: tuple[np.ndarray, np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Xᵀ C⁻¹ X (W, 1 + M, 1 + M) of [y - known part, integrated columns], log|C| (W,), in-domain (W,).

        ``moments``: the force model's moments (W, 5, 5) of the rows in the noise model's form
        (:meth:`~bayes_ves.noise.base.NoiseModel.moments_reduction`) and their in-domain flag (W,), where the
        caller has them (:mod:`bayes_ves.inference.contact_grid` builds them from three passes a geometry)."""
        nm = self.noise_model
        got = moments
        # fast paths the force model offers for the form the noise model declares (None where it has none)
        if got is None and (form := nm.moments_reduction(v)) is not None:
            got = self.force_model.moments(self.depth, self.force, v, reduction=form)
        if got is not None:
            M, inside = got
            gram, logdet = nm.gram_from_moments(M, v)
        elif (table := self.force_model.basis_table(self.depth, v)) is not None \
                and (fused := nm.gram_from_table(self.force, v, table[0])) is not None:
            (gram, logdet), inside = fused, table[1]
        else:
            X, inside = self.columns(v)
            gram, logdet = nm.gram(X, v)
        # the projection is the same for every row unless an amplitude is sampled (its value enters it); with every
        # linear variable free and in the columns' order it is the identity
        T = self._projection(v if self.sampled_amplitudes else {k: np.atleast_1d(a)[:1] for k, a in v.items()})
        if T.shape[0] == 1 and T.shape[1] == T.shape[2] and np.array_equal(T[0], np.eye(T.shape[1])):
            return gram, logdet, inside
        return T @ gram @ np.swapaxes(T, 1, 2), logdet, inside

    def conditional(self, v: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The normal conditional of the integrated-out variables given rows ``v``.

        Returns
        -------
        mean : ndarray, shape (W, M)
            ``beta_hat`` in physical units (columns :attr:`linear`).
        root : ndarray, shape (W, M, M)
            ``R`` with ``R Rᵀ = A⁻¹`` (the conditional covariance); draws are ``mean + R z``.
        log_marginal : ndarray, shape (W,)
            ``log p(y | phi)`` (-inf outside the domain or where the block is singular).
        """
        gram, logdet_c, inside = self.gram(v)
        n, m = self.depth.size, len(self.linear)
        s = gram[:, 0, 0].copy()
        bvec = gram[:, 1:, 0].copy()
        A = gram[:, 1:, 1:].copy()
        const = -0.5 * n * _LOG2PI + 0.5 * m * _LOG2PI
        for name, (mu, prec) in self.nuisance_normal.items():
            j = self.linear.index(name)
            A[:, j, j] += prec
            bvec[:, j] += prec * mu
            s += prec * mu * mu
            const += 0.5 * math.log(prec) - 0.5 * _LOG2PI
        mean, root, quad, logdet_a, good = solve_block(A, bvec, s, inside & np.isfinite(logdet_c))
        logml = -0.5 * quad - 0.5 * logdet_c - 0.5 * logdet_a + const
        good &= np.isfinite(logml)
        logml[~good] = -np.inf
        return mean, root, logml

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Log-posterior of each row of ``theta`` (W, P) -> (W,), the amplitudes integrated out."""
        return self.with_conditional(theta)[0]

    @property
    def blob_size(self) -> int:
        """Numbers per row that :meth:`with_conditional` returns beside the log-posterior."""
        m = len(self.linear)
        return m + m * m

    def with_conditional(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The log-posterior (W,) and, per row, the conditional moments of the integrated-out
        variables packed as (W, :attr:`blob_size`): the mean, then the root ``R`` (``R Rᵀ = A⁻¹``)
        row by row - what :meth:`draw` needs (``cond=``), kept by the sampler as emcee blobs.
        Rows outside the prior support get zeros."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.shape[1] != self.ndim:
            raise BadValueError(f"theta has {theta.shape[1]} columns; this posterior has {self.ndim}: {self.names}")
        if np.isnan(theta).any():
            raise NumericalError(f"NaN in the parameters passed to the log-posterior: {theta}")
        m = len(self.linear)
        lp = self.log_prior(theta)
        blob = np.zeros((theta.shape[0], self.blob_size))
        ok = np.isfinite(lp)
        if np.any(ok):
            mean, root, logml = self.conditional(self.unpack(theta[ok]))
            lp[ok] += logml + self._tilt(mean, root)
            blob[ok, :m] = mean
            blob[ok, m:] = root.reshape(-1, m * m)
        if np.isnan(lp).any():
            bad = theta[np.isnan(lp)][0]
            raise NumericalError(f"log-posterior is NaN at {dict(zip(self.names, bad, strict=True))}; "
                                 "this is a bug, please report it")
        return lp, blob

    def _tilt(self, mean: np.ndarray, root: np.ndarray, *, exact: bool = True) -> np.ndarray:
        """log h(phi) (W,): the weighted priors at the conditional means (see the module docstring), and
        (``exact``) log E[pi(a)] of the amplitude entering by quadrature."""
        out = np.zeros(mean.shape[0])
        sd = np.sqrt(np.sum(root * root, axis=2))
        if self.exact is not None and exact:
            out += self.exact_log_mean(mean[:, self._exact_k], sd[:, self._exact_k])
        return prior_at_means(self._weighted, mean, sd, out)

    _N_GRID = 257
    #: Gauss-Legendre nodes in log(a) of :meth:`exact_log_mean`: within 1e-5 nats of a 20001-point rule on
    #: 3000 random (mean, sd) pairs and on a scan of sd/mean (48 nodes: 1e-3 where the range spans decades
    #: below m - 9 s; the 257-point trapezoid of :meth:`exact_grid`: 8e-4), at a quarter of the trapezoid's
    #: cost - the log-posterior evaluates it at every row and scale node.
    _N_GAUSS = 64

    def _exact_range(self, m: np.ndarray, s: np.ndarray):
        """log(a) limits (W,) (W,) of the exact amplitude's conditional ``pi(a) N(a; m, s)``: the prior range
        where N is not negligible - m +- 9 s, or, where m lies beyond a bound of the prior, from that bound to
        where N has fallen 40.5 nats below its value there (``m +- s sqrt(z² + 81)``, z the bound's distance
        in sd: 9 s at z = 0, 40 s / z far out; before, the range shrank to nothing as z reached 9 from below,
        and the log mean fell by up to 7 nats) - and the rows (W,) where it is empty or undefined."""
        prior = self.priors[self.exact]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            z_lo, z_hi = (prior.lo - m) / s, (m - prior.hi) / s
            lo = np.where(z_hi > 0, m - s * np.sqrt(z_hi * z_hi + 81.0), m - 9.0 * s)
            hi = np.where(z_lo > 0, m + s * np.sqrt(z_lo * z_lo + 81.0), m + 9.0 * s)
        lo, hi = np.maximum(prior.lo, lo), np.minimum(prior.hi, hi)
        bad = ~(hi > lo) | ~np.isfinite(m) | ~(s > 0)
        lo, hi = np.where(bad, prior.lo, lo), np.where(bad, prior.lo * 1.0001, hi)
        return np.log(lo), np.log(hi), bad

    def _defined(self, m: np.ndarray, s: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``m``, ``s`` with the rows :meth:`_exact_range` found undefined (a mean not finite, a zero sd: their
        result is set to -inf) at the prior's lower bound and unit sd, so that no NaN arises on the way."""
        return np.where(bad, self.priors[self.exact].lo, m), np.where(bad, 1.0, s)

    def _exact_log_density(self, logs: np.ndarray, m: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """log pi(a) N(a; m, s) in log(a) at nodes ``logs`` (W, G), and its row maximum (W, 1) (0 if none)."""
        prior = self.priors[self.exact]
        a = np.clip(np.exp(logs), prior.lo, prior.hi)    # exp(log(hi)) may round above hi, where pi is 0
        with np.errstate(divide="ignore"):
            ld = prior.logpdf(a) + logs - 0.5 * ((a - m[:, None]) / s[:, None]) ** 2 \
                - np.log(s)[:, None] - 0.5 * _LOG2PI
        top = np.max(ld, axis=1, keepdims=True)
        return ld, np.where(np.isfinite(top), top, 0.0)

    def exact_grid(self, m: np.ndarray, s: np.ndarray):
        """The exact amplitude's conditional under its prior on a grid: nodes a (W, G) in log spacing
        over the prior range where N(a; m, s) is not negligible, the log density log pi(a) N(a; m, s)
        in log(a) (W, G), and log E[pi(a)] (W,) by the trapezoid rule in log(a) (for the draws; the
        log-posterior uses the more accurate :meth:`exact_log_mean`)."""
        llo, lhi, bad = self._exact_range(m, s)
        u = np.linspace(0.0, 1.0, self._N_GRID)[None, :]
        logs = llo[:, None] + u * (lhi - llo)[:, None]
        ld, top = self._exact_log_density(logs, *self._defined(m, s, bad))
        f = np.exp(ld - top)
        du = (logs[:, 1] - logs[:, 0])[:, None]
        cells = 0.5 * (f[:, 1:] + f[:, :-1]) * du
        with np.errstate(divide="ignore"):
            logE = np.log(np.sum(cells, axis=1)) + top[:, 0]
        logE[bad] = -np.inf
        return logs, cells, logE

    #: Rows of :meth:`exact_log_mean` per block: its (rows x nodes) temporaries stay in the cache (a block of
    #: 13600 rows took 42 ms, blocks of 512 26 ms; the same numbers).
    _ROWS_PER_BLOCK = 512

    def exact_log_mean(self, m: np.ndarray, s: np.ndarray) -> np.ndarray:
        """log E[pi(a)] (W,) of the exact amplitude under N(a; m, s): Gauss-Legendre in log(a) over
        the range of :meth:`exact_grid` (:data:`_N_GAUSS` nodes); -inf where that range is empty."""
        b = self._ROWS_PER_BLOCK
        if m.shape[0] > b:
            return np.concatenate([self.exact_log_mean(m[i:i + b], s[i:i + b]) for i in range(0, m.shape[0], b)])
        llo, lhi, bad = self._exact_range(m, s)
        x, w = _gauss_legendre(self._N_GAUSS)
        logs = llo[:, None] + x[None, :] * (lhi - llo)[:, None]
        ld, top = self._exact_log_density(logs, *self._defined(m, s, bad))
        with np.errstate(divide="ignore"):
            logE = np.log(np.exp(ld - top) @ w * (lhi - llo)) + top[:, 0]
        logE[bad] = -np.inf
        return logE

    def draw_exact(self, m, s, rng):
        """Draws of the exact amplitude from pi(a) N(a; m, s) (W,), by inverse CDF on the grid (linear
        within a cell in log(a))."""
        logs, cells, _ = self.exact_grid(m, s)
        c = np.cumsum(cells, axis=1)
        c /= c[:, -1:]
        q = rng.uniform(size=m.shape)
        j = np.sum(c < q[:, None], axis=1)              # searchsorted (left) in each row
        j = np.minimum(j, cells.shape[1] - 1)
        prev = np.where(j > 0, c[np.arange(m.size), j - 1], 0.0)
        frac = (q - prev) / np.maximum(c[np.arange(m.size), j] - prev, 1e-300)
        return np.exp(logs[np.arange(m.size), j] + frac * (logs[:, 1] - logs[:, 0]))

    # -- exact draws -----------------------------------------------------------------------
    def draw(self, theta: np.ndarray, rng: np.random.Generator,
             cond: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """One draw of the integrated-out variables per row of ``theta`` from their conditional
        posterior under the flat prior, and its log importance weight (W,) (``-inf`` outside the
        amplitudes' prior support).  Returns (physical values of every parameter, log-weights).

        ``cond`` (W, :attr:`blob_size`): the rows' conditional moments as :meth:`with_conditional`
        packed them (the sampler's blobs), instead of computing them again."""
        theta = np.atleast_2d(theta)
        v = self.unpack(theta)
        m = len(self.linear)
        if cond is not None:
            cond = np.asarray(cond, dtype=float).reshape(theta.shape[0], self.blob_size)
            mean, root = cond[:, :m].copy(), cond[:, m:].reshape(-1, m, m)
            if not (np.all(np.isfinite(cond)) and np.all(np.abs(np.einsum("wii->wi", root)) > 0)):
                raise NumericalError("a stored draw lies outside the support of the marginal posterior")
        else:
            mean, root, logml = self.conditional(v)
            if not np.all(np.isfinite(logml)):
                raise NumericalError("a stored draw lies outside the support of the marginal posterior")
        if self.exact is None:
            beta = mean + np.einsum("wij,wj->wi", root, rng.standard_normal(mean.shape))
        else:
            # the exact amplitude from its conditional under its prior, the rest normal given it
            q = self._exact_k
            cov = np.einsum("wik,wjk->wij", root, root)
            sq = np.sqrt(cov[:, q, q])
            aq = self.draw_exact(mean[:, q], sq, rng)
            gain = cov[:, :, q] / cov[:, q, q][:, None]                      # (W, M)
            cmean = mean + gain * (aq - mean[:, q])[:, None]
            ccov = cov - gain[:, :, None] * cov[:, q, :][:, None, :]
            rest = [k for k in range(mean.shape[1]) if k != q]
            beta = cmean.copy()
            if rest:
                sub = ccov[:, rest][:, :, rest]
                L = np.linalg.cholesky(sub + 1e-300 * np.eye(len(rest)))
                beta[:, rest] += np.einsum("wij,wj->wi", L, rng.standard_normal((mean.shape[0], len(rest))))
            beta[:, q] = aq
        for k, name in enumerate(self.linear):
            v[name] = beta[:, k]
        logw = -self._tilt(mean, root, exact=False)
        for k, prior in self._weighted:
            logw += prior.logpdf(beta[:, k])
        return v, logw

    def full_log_posterior(self, v: dict[str, np.ndarray]) -> np.ndarray:
        """The full posterior's log density (W,) at physical values ``v`` (W,) of its parameters and of the
        integrated-out variables, from the Gaussian block of each row: ``(y - X beta)ᵀ C⁻¹ (y - X beta)`` from
        the Gram matrix.  A baseline the full posterior integrates out (a Gaussian process's offset term,
        :attr:`~bayes_ves.models.likelihood.LogPosterior.marginal_baseline`) is integrated here as there,
        ``b ~ N(mu_b, sd_b²)`` exactly (Woodbury and the determinant lemma).  The same numbers as calling
        :attr:`full` (tested), without factorising the covariance with that extra term: half the time for a
        Gaussian process."""
        full = self.full
        rows = self.full_rows(v)
        lp = full.log_prior(rows)
        ok = np.isfinite(lp)
        if not np.any(ok):
            return lp
        w = int(np.sum(ok))
        vv = {**{k: np.full(w, float(x)) for k, x in self.fixed.items()},
              **{k: np.asarray(a)[ok] for k, a in v.items()}}
        gram, logdet, inside = self.gram(vv)
        u = np.zeros((w, 1 + len(self.linear)))
        u[:, 0] = 1.0
        for m, name in enumerate(self.linear):
            u[:, 1 + m] = -vv[name]
        if full.marginal_baseline is not None:            # the residual relative to the offset's prior mean
            mu_b, sd_b = full.marginal_baseline
            j = 1 + self.linear.index("baseline")
            u[:, j] = -mu_b
        ll = -0.5 * np.einsum("wi,wij,wj->w", u, gram, u)
        if full.marginal_baseline is not None:            # the offset integrated out: Woodbury, determinant lemma
            ll += integrated_offset(np.einsum("wj,wj->w", gram[:, j, :], u), gram[:, j, j], sd_b)
        ll = ll - 0.5 * logdet - 0.5 * self.depth.size * _LOG2PI
        lp[ok] += np.where(inside & np.isfinite(ll), ll, -np.inf)
        if np.isnan(lp).any():
            raise NumericalError("the full log-posterior is NaN at a draw; this is a bug, please report it")
        return lp

    def full_rows(self, v: dict[str, np.ndarray]) -> np.ndarray:
        """Sampling vectors (W, P_full) of the full posterior :attr:`full` at physical values ``v``."""
        with np.errstate(invalid="ignore", divide="ignore"):     # zero-weight rows may be negative
            return np.column_stack([p.sampling(v[p.name]) for p in self.full.params])




@functools.cache
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes (n,) on [0, 1] and their weights (n,)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def integrated_offset(g1: np.ndarray, g11: np.ndarray, sd_b: float) -> np.ndarray:
    """What integrating an offset ``b ~ N(mu_b, sd_b²)`` out of a Gaussian log-likelihood adds to it (W,):
    with ``r`` the residual at ``b = mu_b``, ``g1 = 1ᵀ C⁻¹ r`` (W,) and ``g11 = 1ᵀ C⁻¹ 1`` (W,), the
    covariance ``C + sd_b² 1 1ᵀ`` by Woodbury and the determinant lemma:
    ``g1² / (2 (g11 + 1/sd_b²)) - log(1 + sd_b² g11) / 2``.  ``sd_b`` in the force's unit [N]."""
    return 0.5 * g1 * g1 / (g11 + 1.0 / sd_b**2) - 0.5 * np.log1p(sd_b**2 * g11)


def prior_at_means(weighted, mean: np.ndarray, sd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """log h (W,): the priors ``(k, prior)`` of ``weighted`` at the conditional means ``mean[:, k]``,
    kept at least one conditional sd ``sd[:, k]`` above zero for positive priors and inside the prior
    range, added to ``out``; -inf where not finite."""
    out = np.zeros(mean.shape[0]) if out is None else out
    for k, prior in weighted:
        t = mean[:, k]
        if prior.lo >= 0:
            t = np.maximum(t, sd[:, k])
        t = np.clip(t, prior.lo, prior.hi)
        with np.errstate(divide="ignore"):
            out += prior.logpdf(t)
    return np.where(np.isfinite(out), out, -np.inf)

def solve_block(A: np.ndarray, bvec: np.ndarray, s: np.ndarray, good: np.ndarray):
    """The Gaussian block of every row: ``A`` (W, M, M) the precision of the linear variables,
    ``bvec`` (W, M) = Xᵀ C⁻¹ y (+ P m), ``s`` (W,) = yᵀ C⁻¹ y (+ mᵀ P m), ``good`` (W,) rows to solve.

    Returns
    -------
    mean : ndarray, shape (W, M)
        ``A⁻¹ b``.
    root : ndarray, shape (W, M, M)
        ``R`` with ``R Rᵀ = A⁻¹``.
    quad : ndarray, shape (W,)
        ``s - bᵀ A⁻¹ b``: the generalised residual sum at the conditional mean.
    logdet_a : ndarray, shape (W,)
        ``log|A|``.
    good : ndarray of bool, shape (W,)
        Rows that were solved (``A`` finite and positive definite).
    """
    m = A.shape[1]
    good = np.array(good, dtype=bool)
    if compiled.enabled():
        # the whole block in one loop (the numpy steps below cost 1 us a row of the contact grid's lattices)
        w = A.shape[0]
        mean, root, quad, logdet_a = np.empty((w, m)), np.empty((w, m, m)), np.empty(w), np.empty(w)
        _kernels.solve_blocks(np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(bvec, dtype=float),
                              np.ascontiguousarray(s, dtype=float), good, mean, root, quad, logdet_a)
        return mean, root, quad, logdet_a, good
    # Jacobi scaling: amplitudes [N/m] and the baseline [N] differ by ten orders of magnitude
    dg = np.sqrt(np.abs(np.einsum("wii->wi", A)))
    good &= np.all(dg > 0, axis=1) & np.all(np.isfinite(A), axis=(1, 2))
    dg = np.where(good[:, None], dg, 1.0)
    As = A / (dg[:, :, None] * dg[:, None, :])
    As[~good] = np.eye(m)
    bs = np.where(good[:, None], bvec / dg, 0.0)
    try:
        L = np.linalg.cholesky(As)
    except np.linalg.LinAlgError:
        L = np.empty_like(As)
        for k in range(As.shape[0]):
            try:
                L[k] = np.linalg.cholesky(As[k])
            except np.linalg.LinAlgError:
                L[k], good[k] = np.eye(m), False
    u = np.linalg.solve(L, bs[:, :, None])[:, :, 0]              # L⁻¹ b_s
    xs = np.linalg.solve(np.swapaxes(L, 1, 2), u[:, :, None])[:, :, 0]
    logdiag = np.sum(np.log(np.einsum("wii->wi", L)), axis=1)
    linv = np.linalg.inv(L)
    # a row that is not positive definite: as the compiled path (mean and root 0, quad = s)
    bad = ~good
    u[bad], xs[bad], logdiag[bad], linv[bad] = 0.0, 0.0, 0.0, 0.0
    mean = xs / dg
    quad = s - np.sum(u * u, axis=1)
    logdet_a = 2.0 * logdiag + 2.0 * np.sum(np.log(dg), axis=1)
    # A⁻¹ = D⁻¹ L⁻ᵀ L⁻¹ D⁻¹  ->  R = D⁻¹ L⁻ᵀ
    root = np.swapaxes(linv, 1, 2) / dg[:, :, None]
    return mean, root, quad, logdet_a, good


def to_sample(mpost: MarginalPosterior, start: dict) -> tuple[str, ...]:
    """Amplitudes whose conditional normal at ``start`` reaches a bound of their prior: a conditional
    mean within ``Z_MIN`` conditional sds of zero (positive priors), of the prior's lower bound, of its
    upper bound, or beyond one (the data ask for a K_A below the prior's floor).  Their prior must
    enter exactly (the first by quadrature, any other sampled): the importance weights of a truncated
    normal would be uneven or all zero."""
    v = mpost.unpack(mpost.pack(start)[None, :])
    mean, root, logml = mpost.conditional(v)
    if not np.isfinite(logml[0]):
        return ()
    sd = np.sqrt(np.sum(root[0] ** 2, axis=1))
    out = []
    for k, name in enumerate(mpost.linear):
        if name in NUISANCE:
            continue
        p, m, z = mpost.priors[name], float(mean[0, k]), Z_MIN * float(sd[k])
        if (p.lo >= 0 and m < z) or m < p.lo + z or m > p.hi - z:
            out.append(name)
    return tuple(out)


def pareto_k(logw: np.ndarray) -> float:
    """Pareto k-hat of log importance weights (any shape): the PSIS reliability diagnostic; 0 for
    equal weights (the amplitudes' priors all entered exactly: by quadrature, sampled, or normal)."""
    return psis(logw)[1]


def resample(logw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling within each walker: indices (walkers, draws) into the draw axis,
    in order, with each walker's draws' weights normalized over that walker."""
    nw, nd = logw.shape
    out = np.empty((nw, nd), dtype=int)
    for j in range(nw):
        lw = logw[j]
        if not np.any(np.isfinite(lw)):
            raise NumericalError("every importance weight of a walker is zero")
        w = np.exp(lw - np.max(lw))
        c = np.cumsum(w / w.sum())
        c[-1] = 1.0
        out[j] = np.searchsorted(c, (rng.uniform() + np.arange(nd)) / nd)
    return out


def importance_ess(logw: np.ndarray) -> float:
    """Kish effective sample size of importance weights (any shape)."""
    lw = logw[np.isfinite(logw)]
    if lw.size == 0:
        return 0.0
    w = np.exp(lw - lw.max())
    return float(w.sum() ** 2 / np.sum(w * w))
