"""The deterministic posterior: the noise scale integrated out analytically, then a grid or
Pareto-smoothed importance sampling over the few parameters left.

With the amplitudes and the baseline integrated out (:mod:`bayes_ves.inference.marginal`), a Gaussian
noise model whose covariance is ``s² C₁(psi)`` (:attr:`~bayes_ves.noise.base.NoiseModel.scale`;
further amplitudes written as ratios to ``s``, :attr:`~bayes_ves.noise.base.NoiseModel.ratios`)
leaves, under a flat prior on the ``M`` linear variables ``beta``, ::

    p(y | phi, s) = (2 pi s²)^(-(N-M)/2) |C₁|^(-1/2) |Xᵀ C₁⁻¹ X|^(-1/2) exp(-Q / (2 s²)),

``Q`` the generalised residual sum at the conditional mean.  Under the log-uniform prior of ``s``
on ``[a, b]`` (intersected, for each ratio ``r``, with the amplitude's own log-uniform range
divided by ``r``: the joint prior of the scale and the amplitude is kept exactly) the integral
over ``s`` is ::

    (pi Q)^(-m/2) Gamma(m/2) [P(m/2, Q/2a²) - P(m/2, Q/2b²)] / (2 ln(b/a)),   m = N - M,

with ``P`` the regularised incomplete gamma function (``../shared/DESIGN.md`` §3a), and ``s | phi, y``
is a truncated inverse-gamma: ``u = Q / 2s²`` is Gamma(m/2) truncated to ``[Q/2b², Q/2a²]``, drawn
exactly by inverse CDF; then ``beta | s, phi, y ~ N(beta_hat, s² (Xᵀ C₁⁻¹ X)⁻¹)``.  The priors of
``beta`` (the amplitudes' log-uniform priors, the baseline's and tilt's normal priors) enter by
importance weights ``pi(beta) / h(phi)``, ``h`` those priors at the conditional mean (as in
:mod:`bayes_ves.inference.marginal`), whose Pareto k-hat is checked.

What is left, ``phi`` (the contact offset; ρ; the GP's log ratio and length; the radius; the
half-angle), has 1-5 dimensions:

* **1-2 dimensions: a grid.** Around each basin (Newton on finite-difference derivatives from
  every start the start scan found; basins closer than 3 sd merged) the grid is uniform in the
  basin's whitened coordinates ``z`` (Laplace covariance ``L Lᵀ``, refitted to a grid of step 1's own
  moments - a second time where the first refit moved it far, :data:`REFIT_AGAIN`), cells of width ``h`` over
  ``|z| <= 6`` (widened while the edge cells carry mass).  Each cell's mass is the ratio of the
  posterior to the Laplace normal at its centre times the normal's mass of the cell, so the rule is
  exact for a normal posterior; a node belongs to the basin nearest in that basin's metric.  The
  step is halved (``h`` = 1, 1/2, 1/4, 1/8, 1/16) until halving it moves every reported quantile (5, 50,
  95 % of every parameter, the amplitudes and the noise scale included) by less than
  :data:`QUANTILE_TOL` of its sd; that change is recorded as the grid's error estimate.  The quantiles are
  computed, not drawn: the contact offset's from the cells' exact CDFs, the others' from a normal per sub-cell
  (:data:`QUANTILE_SPLIT` a side) with its exact first two moments.  The draws from the grid (what the summary's
  quantiles are taken from) carry a Monte Carlo error besides, stated (:func:`draws_mcse`) and warned of above
  :data:`QUANTILE_MCSE_MAX`.  When only
  the last halving is left and the change would have to shrink more than :data:`GRID_GAIN`-fold in
  it, the grid stops (it would fail) and the next path runs.  A cell that a bound of the prior box crosses
  keeps the part inside, evaluated at its centre (:func:`_box_cut`): a posterior that reaches its bound - an
  unmeasured radius at 50 um - is followed up to it.  With the radius unmeasured a 2-d grid halves twice more.
  A halved grid evaluates only the cells beside the coarser grid's mass (:data:`PRUNE_MASS`; the mass left out
  is recorded).
* **3 or more: importance sampling** from a mixture of multivariate-t distributions (4 degrees of
  freedom) at the basins' Laplace approximations, Pareto-smoothed (PSIS; Vehtari, Simpson, Gelman,
  Yao & Gabry 2024, JMLR 25:72); k-hat <= :data:`MAX_K` and importance ESS >= :data:`MIN_ESS`
  required.  Basins, Laplace approximations and proposals live in coordinates without bounds
  (``logit`` of the position in each finite prior box, the Jacobian in the density): a posterior
  piled against a bound - the Gaussian process's length at the curve's span - stays a bump there.
  Where the first weights fail, up to :data:`ADAPT_ROUNDS` proposals refitted to the weighted draws
  join the mixture (adaptive multiple importance sampling, every draw weighted against the mixture
  of all rounds).
* **A noise model with a profiled parameter** (:attr:`~bayes_ves.noise.base.NoiseModel.profiled`: the
  Gaussian process's length): **nested Laplace** (:func:`_by_nested`; Rue, Martino & Chopin 2009) -
  nodes of it over its prior range, the others' conditional Laplace approximation at each and the
  contact offset's profile at some, a proposal that follows the length-amplitude ridge node by node
  into the length's bound; judged by k-hat, the ESS and the Monte Carlo error of every reported
  quantile (:func:`quantile_mcse`, at most :data:`QUANTILE_MCSE_MAX` sd).  An unmeasured radius is taken in
  the logit of its box there.  The profile and importance samplers decline an unmeasured radius
  (:data:`_UNMEASURED_RADIUS` says why).

Draws are resampled to equal weights.  Whatever does not pass is returned with its reason, and the
caller (:func:`bayes_ves.inference.sampling.fit_spec`, ``method="auto"``) runs emcee instead and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import expit, gammainc, gammaincc, gammaincinv, gammaln, logit

from bayes_ves.errors import BadNameError, BadValueError, BayesVesError
from bayes_ves.inference._finite_differences import derivatives, stencil
from bayes_ves.inference.cells import (
    QUANTILES,
    cell_quantiles,
    log_cell_mass,
    mixture_quantiles,
    truncated_draw,
    truncated_moments,
)
from bayes_ves.inference.contact_grid import contact_grid
from bayes_ves.inference.importance import psis_ess, t_logpdf
from bayes_ves.inference.logsum import log_sum_exp
from bayes_ves.inference.marginal import (
    NUISANCE,
    Z_MIN,
    MarginalPosterior,
    integrated_offset,
    prior_at_means,
    solve_block,
)
from bayes_ves.models.likelihood import physical_values
from bayes_ves.priors.distributions import LogUniform
from bayes_ves.priors.parameters import PARAMETERS

__all__ = ["GRID_MAX_DIM", "MAX_K", "MIN_ESS", "QUANTILE_TOL", "Outcome", "ScaleMarginal", "draws_mcse", "posterior"]

#: Largest number of parameters left that a grid integrates (more: importance sampling).
GRID_MAX_DIM = 2
#: Largest Pareto k-hat of the importance weights accepted (PSIS: above 0.7 unreliable).
MAX_K = 0.7
#: Smallest importance ESS accepted on the importance-sampling path.
MIN_ESS = 1000.0
#: The grid is refined until halving its step moves every reported quantile by less than this many sd.
QUANTILE_TOL = 0.01
#: The largest Monte Carlo error (in the parameter's sd) of a reported quantile (5, 50, 95 %) of the nested
#: Laplace sampler's weighted draws (:func:`quantile_mcse`): more draws up to it, emcee beyond.  About the
#: error of the tail quantiles of a default emcee fit (bulk ESS >= 400).
QUANTILE_MCSE_MAX = 0.15
#: More draws for that error (or for the ESS): up to :data:`MORE_ROUNDS` rounds, each sized by the error's
#: 1/sqrt(n) from the last estimate (itself noisy), up to :data:`MORE_FACTOR` times the first rounds' draws in
#: all.  Emcee, the fallback, took 62 and 28 s on the two real-like curves (1003, 1014) that one round of 3x
#: left at 0.17 and 0.23 sd; two rounds more (8000 and 12600 GP evaluations, 2 and 4 s) brought them to 0.11
#: and 0.07.  Emcee's own error there would be larger: these 95 % quantiles sit on wide plateaus (0.17-0.23 sd
#: at an importance ESS of 3000 scales to about 0.5 sd at a bulk ESS of 400).
MORE_ROUNDS, MORE_FACTOR = 3, 8
_STEPS = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: The largest shrink of the quantile change in one halving of the step that a grid is counted on to show
#: (grids that converge show 4-8x: d0 x half-angle 0.036 -> 0.005 sd).  When only the last halving is left and
#: the change would have to shrink more than this, the grid stops there: its last halving, 2^P times the
#: cells of all the steps before it, would fail (d0 x rho of AR(1) curves: 0.05-0.10 sd at step 1/2 and
#: 0.04 at 1/4, every time)
GRID_GAIN = 6.0
#: A halved grid evaluates only the cells beside the fewest cells of the grid before it that hold all but this
#: share of its mass (adaptive refinement where the mass is).  Mass delta left out moves a quantile by at most
#: delta / f(quantile): 1e-4 sd even where the density there is 0.01 per sd (a plateau), a hundredth of
#: QUANTILE_TOL.  The share left out is recorded per step (``pruned_mass``).  On white curves with the radius
#: unmeasured it cut the cells of the step 1/8 from 21000 to 6000 and left every quantile change of the halvings
#: the same to 1e-4 sd.
PRUNE_MASS = 1e-6
#: The grid's quantiles take each cell as this many sub-cells along every axis, each a normal with its exact
#: first two moments: the cell's own distribution (the basin's normal truncated to the cell, the linear variables
#: interpolated across it) is the same, but one normal a cell misplaces the quantiles of every parameter but the
#: first (whose cells' CDFs are exact) by O(step²).
QUANTILE_SPLIT = 2
#: The basins' frames are refitted to the grid's own moments at step 1 a second time where the first refit moved
#: one by this much (:func:`_frame_change`: 0.4 sd, or a sd by a factor 1.5) - its moments were then taken in a poor
#: frame.  On the equivalence curves and the bench's the first refit moved them by 0.06-0.47 sd and factors of
#: 0.87-1.65, the second by at most 0.01 sd and 5 %.
REFIT_AGAIN = 0.4
_T_DOF = 4.0
#: Nodes of the scale's conditional over which an exact amplitude's prior is averaged.
EXACT_NODES = 8
#: Parameters sampled linearly elsewhere that this path takes in log10.
LOGGED = ("radius",)


class NotApplicable(BayesVesError):
    """The deterministic path does not apply to this posterior (the reason is the message)."""


#: Rounds of rejection of :func:`_truncated_gamma` before the inverse CDF takes the rows left.
_GAMMA_ROUNDS = 3


def _truncated_gamma(shape: float, a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw (W,) of Gamma(shape) truncated to [a, b] per row (a, b (W,)): untruncated draws kept where
    they fall inside (the scale's prior interval lies far beyond the mass on most curves: the inverse CDF,
    ``gammaincinv``, cost a tenth of a white-noise fit), :data:`_GAMMA_ROUNDS` rounds, then the inverse CDF
    for the rows left.  Exact either way: a row's draw is accepted or left on its own round's outcome."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = np.full(a.shape, np.nan)
    left = np.arange(a.size)
    for _ in range(_GAMMA_ROUNDS):
        if not left.size:
            return out
        g = rng.standard_gamma(shape, size=left.size)
        hit = (g >= a[left]) & (g <= b[left])
        out[left[hit]] = g[hit]
        left = left[~hit]
    if left.size:
        c_lo, c_hi = gammainc(shape, a[left]), gammainc(shape, b[left])
        out[left] = gammaincinv(shape, c_lo + rng.uniform(size=left.size) * (c_hi - c_lo))
    return out


class ScaleMarginal:
    """log p(phi | y) with the amplitudes, the baseline and the noise scale integrated out.

    Parameters
    ----------
    mpost : MarginalPosterior
        The posterior with the amplitudes and the baseline integrated out; its noise model must
        declare a scale (:attr:`~bayes_ves.noise.base.NoiseModel.scale`) under a log-uniform prior.

    Raises
    ------
    NotApplicable
        Naming why (no scale, a prior of another form, an amplitude kept sampled or by quadrature).
    """

    def __init__(self, mpost: MarginalPosterior) -> None:
        nm = mpost.noise_model
        if nm.scale is None:
            raise NotApplicable(f"noise={mpost.noise!r} has no overall scale to integrate out")
        if mpost.sampled_amplitudes:
            raise NotApplicable("more than one amplitude's conditional posterior reaches a bound of its prior "
                                f"({', '.join([mpost.exact or '', *mpost.sampled_amplitudes]).strip(', ')})")
        if len(nm.ratios) > 1 or (nm.ratios and nm.profiled is None):
            # a single Matern term is integrated by nested Laplace over its length (_by_nested); with one
            # Laplace approximation the process's amplitude came out 0.39 sd short at its 95 % quantile on a
            # real-like curve while k-hat and ESS passed.  Two covariance terms (the ripple's besides) are not
            # yet verified against emcee
            raise NotApplicable(f"noise={mpost.noise!r}: the deterministic path is not yet verified against emcee "
                                "for more than one Gaussian-process term")
        self.mpost, self.nm = mpost, nm
        byname = {p.name: p for p in mpost.params}
        if nm.profiled is not None and nm.profiled not in byname:
            # the nested sampler needs its node parameter; one Laplace approximation is not verified here
            raise NotApplicable(f"{nm.profiled} is fixed: the deterministic path integrates Gaussian-process "
                                "noise over its length")
        #: the radius is not measured (its log-uniform prior over 2-50 um): its posterior and K_A's are skewed over
        #: a decade or more, out to the prior's bound.  The grid (a third halving in two dimensions) and the nested
        #: sampler apply; the profile and importance samplers do not (:data:`_UNMEASURED_RADIUS`)
        self.radius_unmeasured = "radius" in byname and isinstance(byname["radius"].prior, LogUniform)
        names = [nm.scale, *nm.ratios]
        for name in names:
            p = byname.get(name)
            if p is None:
                raise NotApplicable(f"{name} is fixed")
            if not (p.log10 and isinstance(p.prior, LogUniform)):
                raise NotApplicable(f"the prior of {name} is {p.prior!r}, not log-uniform")
        self.scale_bounds = (byname[nm.scale].prior.lo, byname[nm.scale].prior.hi)
        self.ratio_bounds = [(byname[r].prior.lo, byname[r].prior.hi) for r in nm.ratios]
        self.params = [p for p in mpost.params if p.name not in names]
        #: parameters sampled linearly by emcee that this path takes in log10 (a positive geometry
        #: parameter whose posterior is skewed: the radius), its Jacobian entering the prior
        self.logged = [p.name in LOGGED and not p.log10 and p.prior.lo >= 0 for p in self.params]
        self.ratio_names = list(nm.ratios)
        self.names = [f"log10_{p.name}" if lg else p.sample_name
                      for p, lg in zip(self.params, self.logged, strict=True)] + [f"log10_{r}_ratio"
                                                                                  for r in self.ratio_names]
        self.ndim = len(self.names)
        self.n, self.k = mpost.depth.size, len(mpost.linear)
        self.m = self.n - self.k
        if self.m < 2:
            raise NotApplicable(f"{self.n} points for {self.k} linear variables")
        self.linear = list(mpost.linear)
        self.priors = [mpost.priors[name] for name in self.linear]
        #: the amplitude whose prior enters by quadrature (its conditional reaches towards a bound):
        #: ``E[pi(a) | s, phi]`` averaged over the scale's conditional at :data:`EXACT_NODES` quantiles
        self.exact_k = None if mpost.exact is None else self.linear.index(mpost.exact)
        lo = [p.prior.lo for p in self.params] + [math.log10(g0 / self.scale_bounds[1])
                                                   for g0, _ in self.ratio_bounds]
        hi = [p.prior.hi for p in self.params] + [math.log10(g1 / self.scale_bounds[0])
                                                   for _, g1 in self.ratio_bounds]
        for k, p in enumerate(self.params):
            if p.log10 or self.logged[k]:
                lo[k], hi[k] = math.log10(p.prior.lo) if p.prior.lo > 0 else -math.inf, math.log10(p.prior.hi)
        self.lo, self.hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        self._const = -math.log(2.0 * math.log(self.scale_bounds[1] / self.scale_bounds[0])) \
            - sum(math.log(math.log(g1 / g0)) for g0, g1 in self.ratio_bounds) + gammaln(0.5 * self.m)

    # -- variables -------------------------------------------------------------------------
    def pack(self, values: dict) -> np.ndarray:
        """The vector ``phi`` (P,) of physical values (scale and ratio amplitudes included)."""
        x = [math.log10(float(values[p.name])) if lg else float(p.sampling(np.float64(values[p.name])))
             for p, lg in zip(self.params, self.logged, strict=True)]
        s = float(values[self.nm.scale])
        return np.array(x + [math.log10(float(values[r]) / s) for r in self.ratio_names])

    def unit_rows(self, Z: np.ndarray) -> dict:
        """Physical values (W,) at unit scale of rows ``Z`` (W, P)."""
        Z = np.atleast_2d(Z)
        p = len(self.params)
        X = Z[:, :p].copy()
        for k, lg in enumerate(self.logged):
            if lg:
                X[:, k] = 10.0 ** X[:, k]
        v = physical_values(self.params, self.mpost.fixed, X)
        return self.nm.unit_scale(v, {r: 10.0 ** Z[:, p + i] for i, r in enumerate(self.ratio_names)})

    def scale_interval(self, v: dict) -> tuple[np.ndarray, np.ndarray]:
        """The interval (W,), (W,) of the scale the priors allow at the rows' ratios."""
        a, b = self.scale_bounds
        w = v["d0"].shape[0]
        lo, hi = np.full(w, a), np.full(w, b)
        for r, (g0, g1) in zip(self.ratio_names, self.ratio_bounds, strict=True):
            lo = np.maximum(lo, g0 / v[r])
            hi = np.minimum(hi, g1 / v[r])
        return lo, hi

    # -- density -----------------------------------------------------------------------------
    def evaluate(self, Z: np.ndarray, moments: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, dict]:
        """log p(phi | y) + log h(phi) (W,) up to a constant, and what the draws need per row:
        ``mean`` (W, M), ``root`` (W, M, M) at unit scale, ``Q``, ``lo``, ``hi``, ``logh``, and ``logdet1``
        (log|C₁|) and ``log_prior`` (of phi) for :meth:`profile` (W,).  ``moments``: the rows' moments and
        in-domain flag where the caller has them (:meth:`~bayes_ves.inference.marginal.MarginalPosterior.gram`)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        W, M = Z.shape[0], self.k
        lp = np.zeros(W)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for k, p in enumerate(self.params):
                if self.logged[k]:
                    x = 10.0 ** Z[:, k]
                    lp += p.prior.logpdf(x) + np.log(x * math.log(10.0))
                else:
                    lp += p.log_prior(Z[:, k])
        lp = np.where(np.isnan(lp), -np.inf, lp)
        inside = np.all((Z >= self.lo) & (Z <= self.hi), axis=1)
        lp[~inside] = -np.inf
        ok = np.isfinite(lp)
        every = bool(ok.all())
        if every:                           # the rows' own arrays below (no masked copies: the grids' lattices)
            aux = {"log_prior": lp.copy()}
        else:
            aux = {"mean": np.zeros((W, M)), "root": np.zeros((W, M, M)), "Q": np.ones(W), "lo": np.ones(W),
                   "hi": np.ones(W), "logh": np.zeros(W), "logdet1": np.zeros(W), "log_prior": lp.copy()}
        if not ok.any():
            return lp, aux
        v = self.unit_rows(Z[ok])
        gram, logdet1, domain = self.mpost.gram(v, None if moments is None else (moments[0][ok], moments[1][ok]))
        mean, root, quad, logdet_a, good = solve_block(gram[:, 1:, 1:], gram[:, 1:, 0], gram[:, 0, 0],
                                                       domain & np.isfinite(logdet1))
        lo, hi = self.scale_interval(v)
        good &= (quad > 0) & (hi > lo)
        quad = np.where(good, quad, 1.0)
        half = 0.5 * self.m
        x_hi, x_lo = quad / (2.0 * hi * hi), quad / (2.0 * lo * lo)
        # the Gamma(m/2) mass between them, from the tail that keeps the digits
        upper = x_hi > half
        mass = np.empty(quad.shape)        # each row's own tail only: a function costs 0.3 us at m/2 ~ 1000
        lower = ~upper
        mass[upper] = gammaincc(half, x_hi[upper]) - gammaincc(half, x_lo[upper])
        mass[lower] = gammainc(half, x_lo[lower]) - gammainc(half, x_hi[lower])
        good &= mass > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            logml = -half * np.log(math.pi * quad) - 0.5 * logdet1 - 0.5 * logdet_a + np.log(mass) + self._const
        logh = self._logh(mean, root, np.sqrt(quad / self.m))
        if self.exact_k is not None:
            logh = logh + self._log_exact(mean, root, quad, lo, hi)
        val = np.where(good, logml + logh, -np.inf)
        rows = {"mean": mean, "root": root, "Q": quad, "lo": lo, "hi": hi, "logh": logh, "logdet1": logdet1}
        if every:
            aux.update(rows)
            lp += val
        else:
            for key, a in rows.items():
                aux[key][ok] = a
            lp[ok] += val
        if np.isnan(lp).any():
            raise BadValueError(f"the scale-marginal posterior is NaN at {Z[np.isnan(lp)][0]}: a bug, please report it")
        return lp, aux

    def _scale_nodes(self, quad, lo, hi, p):
        """Scales (W, J) at the probabilities ``p`` (J,) of s | phi, y (the truncated inverse gamma)."""
        half = 0.5 * self.m
        c_lo, c_hi = gammainc(half, quad / (2.0 * hi * hi)), gammainc(half, quad / (2.0 * lo * lo))
        u = gammaincinv(half, c_lo[:, None] + np.asarray(p)[None, :] * (c_hi - c_lo)[:, None])
        return np.clip(np.sqrt(quad[:, None] / (2.0 * np.maximum(u, 1e-300))), lo[:, None], hi[:, None])

    def _log_exact_at(self, mean, root, s):
        """log E[pi(a) | s, phi] (W,) of the exact amplitude at scales ``s`` (W,)."""
        q = self.exact_k
        return self._log_exact_of(mean[:, q], s * np.sqrt(np.sum(root[:, q, :] ** 2, axis=1)))

    def _log_exact_of(self, m, sd):
        """log E[pi(a)] (W,) of the exact amplitude under N(a; m, sd) (-inf where undefined)."""
        valid = np.isfinite(m) & np.isfinite(sd) & (sd > 0)
        out = np.full(m.shape, -np.inf)
        if valid.any():
            out[valid] = self.mpost.exact_log_mean(m[valid], sd[valid])
        return out

    def _log_exact(self, mean, root, quad, lo, hi):
        """log E_s[E[pi(a) | s, phi]] (W,): the exact amplitude's prior averaged over the scale's
        conditional, at :data:`EXACT_NODES` equal-probability nodes."""
        p = (np.arange(EXACT_NODES) + 0.5) / EXACT_NODES
        sj = self._scale_nodes(quad, lo, hi, p)
        # every row and node in one call (a call per node cost more than the integrals, on the Newton's single rows)
        q = self.exact_k
        unit = np.sqrt(np.sum(root[:, q, :] ** 2, axis=1))
        logs = self._log_exact_of(np.repeat(mean[:, q], EXACT_NODES),
                                  (sj * unit[:, None]).reshape(-1)).reshape(mean.shape[0], EXACT_NODES)
        with np.errstate(divide="ignore"):
            return log_sum_exp(logs, axis=1) - math.log(EXACT_NODES)

    def _logh(self, mean, root, s_hat):
        """log h(phi): the linear variables' priors at their conditional means (positive amplitudes at
        least one conditional sd above zero, inside the prior range)."""
        sd = s_hat[:, None] * np.sqrt(np.sum(root * root, axis=2))
        return prior_at_means([(k, p) for k, p in enumerate(self.priors) if k != self.exact_k], mean, sd)

    def z_scores(self, aux: dict, row: int) -> dict[str, tuple[float, float, float]]:
        """Per amplitude at one row: its conditional mean's distance in conditional sds from zero
        (positive priors), from its prior's lower and from its upper bound."""
        s_hat = math.sqrt(aux["Q"][row] / self.m)
        sd = s_hat * np.sqrt(np.sum(aux["root"][row] ** 2, axis=1))
        out = {}
        for k, (name, prior) in enumerate(zip(self.linear, self.priors, strict=True)):
            if name in NUISANCE:
                continue
            m = float(aux["mean"][row, k])
            out[name] = (m / sd[k] if prior.lo >= 0 else math.inf, (m - prior.lo) / sd[k], (prior.hi - m) / sd[k])
        return out

    def fd_steps(self, z: np.ndarray) -> np.ndarray:
        """Finite-difference steps (P,) at ``z``: each parameter's own, 1e-4 in a log10, 1e-3 in a log ratio."""
        steps = [1e-4 if self.logged[k] else PARAMETERS[p.name].step(float(z[k]), 1.0)
                 for k, p in enumerate(self.params)]
        return np.array(steps + [1e-3] * len(self.ratio_names))

    # -- draws ---------------------------------------------------------------------------------
    def _held(self, aux: dict) -> tuple[np.ndarray, np.ndarray]:
        """The linear variables' conditional mode under their priors' bounds (W, M) and the residual sum there
        (W,), from :meth:`evaluate`'s ``aux``: an amplitude whose least-squares value lies outside its prior (K_A
        beyond its upper bound on a curve that does not reach the stretching regime) at that bound, the others
        at their conditional mode given it, one bound at a time; the residual sum
        ``Q + (b - b_hat)ᵀ A (b - b_hat)`` with ``A⁻¹ = root rootᵀ``."""
        mean = np.array(aux["mean"], dtype=float)
        cov = np.einsum("wik,wjk->wij", aux["root"], aux["root"])
        for k, prior in enumerate(self.priors):
            lo, hi = getattr(prior, "lo", -math.inf), getattr(prior, "hi", math.inf)
            out = ((mean[:, k] < lo) | (mean[:, k] > hi)) & (cov[:, k, k] > 0)
            if not out.any():
                continue
            gain, cov[out] = _given(cov[out], k)
            mean[out] += gain * (np.clip(mean[out, k], lo, hi) - mean[out, k])[:, None]
            mean[out, k] = np.clip(mean[out, k], lo, hi)
        quad = np.array(aux["Q"], dtype=float)
        moved = np.any(mean != aux["mean"], axis=1)
        if moved.any():
            with np.errstate(all="ignore"):
                x = np.linalg.solve(aux["root"][moved], (mean - aux["mean"])[moved][:, :, None])[:, :, 0]
            quad[moved] += np.sum(x * x, axis=1)
        return mean, quad

    def profile(self, aux: dict) -> np.ndarray:
        """The full posterior's log density (W,) at :meth:`conditional_mode`, up to a constant and the linear
        variables' priors: ``log pi(phi) - N/2 log Q - 1/2 log|C₁|`` from the rows' ``aux`` of :meth:`evaluate`,
        Q at the amplitudes held to their priors' bounds (a ranking of rows for the full posterior's mode)."""
        _, quad = self._held(aux)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = aux["log_prior"] - 0.5 * self.n * np.log(quad) - 0.5 * aux["logdet1"]
        return np.where(np.isfinite(out) & np.isfinite(aux["logh"]), out, -np.inf)

    def conditional_mode(self, Z: np.ndarray, aux: dict | None = None) -> dict:
        """Physical values (W,) of every parameter at rows ``Z`` (W, P), the linear variables and the scale at
        the mode of their conditional posterior given the rows: the generalised least-squares amplitudes held to
        their priors' bounds (:meth:`_held`), and the scale ``s² = Q / N`` that maximises ``s^-N exp(-Q / 2 s²)``
        (flat in log s, the coordinate it is sampled in), inside its prior interval.  ``aux``:
        :meth:`evaluate`'s at ``Z``, when the caller has it."""
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        if aux is None:
            _, aux = self.evaluate(Z)
        mean, quad = self._held(aux)
        s = np.clip(np.sqrt(quad / self.n), aux["lo"], aux["hi"])
        v = self.nm.scaled(self.unit_rows(np.clip(Z, self.lo, self.hi)), s)
        for k, name in enumerate(self.linear):
            v[name] = mean[:, k]
        return v

    def draw(self, Z: np.ndarray, aux: dict, rng: np.random.Generator, *, mean: np.ndarray | None = None,
             quad: np.ndarray | None = None) -> tuple[dict, np.ndarray]:
        """One draw of the scale and the linear variables per row of ``Z`` (W, P) from their exact
        conditionals (``aux`` from :meth:`evaluate` for these rows; ``mean``/``quad`` override the
        conditional mean and residual sum, e.g. interpolated within a grid cell).  Returns physical
        values of every parameter and the log importance weights ``log pi(beta) - log h(phi)`` (W,)."""
        mean = aux["mean"] if mean is None else mean
        quad = aux["Q"] if quad is None else np.maximum(quad, 1e-300)
        lo, hi = aux["lo"], aux["hi"]
        u = _truncated_gamma(0.5 * self.m, quad / (2.0 * hi * hi), quad / (2.0 * lo * lo), rng)
        s = np.sqrt(quad / (2.0 * np.maximum(u, 1e-300)))
        s = np.clip(s, lo, hi)
        root = aux["root"]
        logw = -aux["logh"].copy()
        if self.exact_k is None:
            beta = mean + s[:, None] * np.einsum("wij,wj->wi", root, rng.standard_normal(mean.shape))
        else:
            # the exact amplitude from pi(a) N(a; m, s² v) by inverse CDF, the rest normal given it; its
            # weight E[pi | s] / E_s[E[pi | s]] (the target averaged the prior over the scale)
            q = self.exact_k
            cov1 = np.einsum("wik,wjk->wij", root, root)
            sd1 = np.sqrt(cov1[:, q, q])
            valid = np.isfinite(aux["logh"]) & (sd1 > 0) & np.isfinite(mean[:, q])
            prior = self.priors[q]
            aq = np.full(mean.shape[0], prior.lo)            # rows outside the support: weight zero below
            if valid.any():
                aq[valid] = self.mpost.draw_exact(mean[valid, q], s[valid] * sd1[valid], rng)
            logw[~valid] = -np.inf
            cov1[~valid] = np.eye(cov1.shape[1])
            sd1 = np.where(valid, sd1, 1.0)
            logw += self._log_exact_at(mean, root, s)
            gain, ccov = _given(cov1, q)
            beta = np.where(valid[:, None], mean, 0.0) + gain * (aq - np.where(valid, mean[:, q], aq))[:, None]
            rest = [k for k in range(mean.shape[1]) if k != q]
            if rest:
                ccov = ccov[:, rest][:, :, rest]
                L = _normal_factor(ccov * (s * s)[:, None, None])
                beta[:, rest] += np.einsum("wij,wj->wi", L, rng.standard_normal((mean.shape[0], len(rest))))
            beta[:, q] = aq
        # rows outside the prior box (a proposal's tails) carry zero weight: their values at the box's edge
        inside = np.all((Z >= self.lo) & (Z <= self.hi), axis=1)
        logw[~inside] = -np.inf
        v = self.nm.scaled(self.unit_rows(np.clip(Z, self.lo, self.hi)), s)
        for k, name in enumerate(self.linear):
            v[name] = beta[:, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            for k, prior in enumerate(self.priors):
                if k != self.exact_k:
                    logw += prior.logpdf(beta[:, k])
        return v, np.where(np.isfinite(logw), logw, -np.inf)


    def full_log_density(self, v: dict, aux: dict) -> np.ndarray:
        """The full posterior's log density (W,) at draws ``v`` of :meth:`draw` made with the rows' own ``aux``
        (not an interpolated mean or residual sum), from the Gaussian block at unit scale and ``C = s² C₁``:
        ``(y - X beta)ᵀ C⁻¹ (y - X beta) = (Q + |R⁻¹ (beta - mean)|²) / s²``, no Gram matrix again.  A baseline
        the full posterior integrates out (a Gaussian process's offset term) enters as there, at its prior mean,
        with ``Xᵀ C⁻¹ (y - X beta) = R⁻ᵀ R⁻¹ (mean - beta) / s²``.  The numbers of
        :meth:`~bayes_ves.inference.marginal.MarginalPosterior.full_log_posterior` (tested), in a hundredth of
        the time for a Gaussian process."""
        mp = self.mpost
        lp = mp.full.log_prior(mp.full_rows(v))
        s = np.asarray(v[self.nm.scale], dtype=float)
        beta = np.column_stack([np.asarray(v[name], dtype=float) for name in self.linear])
        root = aux["root"]
        with np.errstate(divide="ignore", invalid="ignore"):
            sign, _ = np.linalg.slogdet(root)
        ok = np.isfinite(lp) & (sign != 0) & np.isfinite(aux["logdet1"]) & (aux["Q"] > 0) & (s > 0)
        ok &= np.all(np.isfinite(beta), axis=1)
        lp = np.where(ok, lp, -np.inf)
        if not ok.any():
            return lp
        base = mp.full.marginal_baseline
        b = beta[ok]
        if base is not None:                               # the residual relative to the offset's prior mean
            jb = self.linear.index("baseline")
            b[:, jb] = base[0]
        rinv = np.linalg.inv(root[ok])
        r = np.einsum("wij,wj->wi", rinv, b - aux["mean"][ok])
        n, s2 = mp.depth.size, s[ok] ** 2
        ll = (-0.5 * (aux["Q"][ok] + np.sum(r * r, axis=1)) / s2 - 0.5 * aux["logdet1"][ok]
              - 0.5 * n * np.log(s2) - 0.5 * n * _LOG2PI)
        if base is not None:                               # the offset integrated out: Woodbury, determinant lemma
            ll += integrated_offset(np.einsum("wk,wk->w", rinv[:, :, jb], r) / s2,
                                    np.sum(rinv[:, :, jb] ** 2, axis=1) / s2, base[1])
        lp[ok] += np.where(np.isfinite(ll), ll, -np.inf)
        return lp


def _given(cov: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Of normal rows with covariances ``cov`` (W, M, M): the regression of every variable on variable ``k``
    (W, M) - the gain of its conditional mean per unit of ``k`` - and their covariances given ``k`` (W, M, M)."""
    gain = cov[:, :, k] / cov[:, k, k][:, None]
    return gain, cov - gain[:, :, None] * cov[:, k, :][:, None, :]


def _normal_factor(cov: np.ndarray) -> np.ndarray:
    """Factors ``L`` (..., n, n) with ``L L^T = cov`` for normal draws, from the symmetric part's eigenvalues
    floored at zero.  The others' covariance given the exact amplitude is a Schur complement: where T0 is
    correlated with K_A and the baseline near 1 it can come out with eigenvalues of -1e-30 by cancellation, and
    Cholesky raised LinAlgError mid-fit (a force-map curve with K_A on its prior's bound, under the default GP).
    Cholesky where it succeeds (the draws of a seed unchanged), else the eigenvalues."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    try:
        return np.linalg.cholesky(sym + 1e-300 * np.eye(sym.shape[-1]))
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(sym)
        return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


# -- the search for basins ------------------------------------------------------------------
def _derivatives(sm: ScaleMarginal, z: np.ndarray, h: np.ndarray):
    """Value, gradient and Hessian at ``z`` by central differences (one vectorized evaluation)."""
    lp, _ = sm.evaluate(stencil(z, h))
    if not np.all(np.isfinite(lp)):
        return lp[0], None, None
    return derivatives(lp, h)


@dataclass
class _Basin:
    mode: np.ndarray
    log_post: float
    cov: np.ndarray

    @property
    def chol(self) -> np.ndarray:
        return np.linalg.cholesky(self.cov)


class _Unbounded:
    """The scale-marginal posterior in coordinates without bounds (Stan's unconstrained parametrisation):
    ``x = logit((z - lo) / (hi - lo))`` in each coordinate of ``logit`` (default: each whose prior box is
    finite on both sides), the others as they are, the density carrying the Jacobian.  A posterior piled
    against a bound of its box (the Gaussian process's length at the curve's span) is a skewed bump in
    these coordinates that a Laplace normal and a multivariate t cover; in ``z`` the normal spills over
    the bound.  ``shear`` (P, P; nonzero only in the rows of the coordinates without a logit and the
    columns of those with one) straightens a ridge the logit would bend: ``z = x + shear (x - anchor)``
    before the logit is undone, so a coordinate correlated with a logit one (the Gaussian process's
    amplitude with its length, 0.999) is measured from the ridge's line (unit-triangular: no Jacobian).
    What :func:`_newton` and :func:`_by_importance` need: ``evaluate``, ``draw``, ``fd_steps``,
    ``lo``/``hi``, ``names``, ``ndim``; the rest is the scale-marginal posterior's."""

    def __init__(self, sm: ScaleMarginal, logit: np.ndarray | None = None, shear: np.ndarray | None = None,
                 anchor: np.ndarray | None = None) -> None:
        self.sm = sm
        self.names, self.ndim = sm.names, sm.ndim
        self.box = np.isfinite(sm.lo) & np.isfinite(sm.hi)
        if logit is not None:
            self.box &= np.asarray(logit, dtype=bool)
        self.base = np.where(self.box, sm.lo, 0.0)
        self.width = np.where(self.box, sm.hi - sm.lo, 1.0)
        self.shear = shear
        self.anchor = np.zeros(sm.ndim) if anchor is None else np.asarray(anchor, dtype=float)
        # a sheared coordinate's box is slanted in these coordinates: rows outside it have zero density
        self.sheared = np.zeros(sm.ndim, bool) if shear is None else np.any(shear != 0, axis=1)
        self.lo = np.where(self.box | self.sheared, -np.inf, sm.lo)
        self.hi = np.where(self.box | self.sheared, np.inf, sm.hi)

    def __getattr__(self, name):
        if name.startswith("__") or "sm" not in self.__dict__:       # copy and pickle ask before __init__
            raise BadNameError(f"{type(self).__name__} has no attribute {name!r}")
        return getattr(self.__dict__["sm"], name)

    def z_covariance(self, y: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """A covariance (P, P) in these coordinates at ``y`` carried to ``z`` (the delta method)."""
        J = np.diag(self.dz_dy(y))
        if self.shear is not None:
            J = (np.eye(self.ndim) + self.shear) @ J
        return J @ cov @ J.T

    def to_z(self, Y: np.ndarray) -> np.ndarray:
        Y = np.asarray(Y, dtype=float)
        X = np.where(self.box, self.base + self.width * expit(Y), Y)
        return X if self.shear is None else X + (X - self.anchor) @ self.shear.T

    def to_y(self, Z: np.ndarray) -> np.ndarray:
        Z = np.asarray(Z, dtype=float)
        if self.shear is not None:              # the logit coordinates are not sheared: x = z there
            Z = Z - (Z - self.anchor) @ self.shear.T
        p = np.clip((Z - self.base) / self.width, 1e-12, 1.0 - 1e-12)
        return np.where(self.box, logit(p), Z)

    def dz_dy(self, Y: np.ndarray) -> np.ndarray:
        Y = np.asarray(Y, dtype=float)
        return np.where(self.box, self.width * expit(Y) * expit(-Y), 1.0)

    def evaluate(self, Y: np.ndarray) -> tuple[np.ndarray, dict]:
        Y = np.atleast_2d(np.asarray(Y, dtype=float))
        lp, aux = self.sm.evaluate(self.to_z(Y))
        jac = np.where(self.box, np.log(self.width) - np.logaddexp(0.0, Y) - np.logaddexp(0.0, -Y), 0.0)
        return lp + jac.sum(axis=1), aux

    def draw(self, Y: np.ndarray, aux: dict, rng: np.random.Generator, **kw) -> tuple[dict, np.ndarray]:
        return self.sm.draw(self.to_z(Y), aux, rng, **kw)

    def conditional_mode(self, Y: np.ndarray, aux: dict | None = None) -> dict:
        return self.sm.conditional_mode(self.to_z(Y), aux)

    def fd_steps(self, y: np.ndarray) -> np.ndarray:
        h = self.sm.fd_steps(self.to_z(y))
        return np.where(self.box, np.minimum(h / np.maximum(self.dz_dy(y), 1e-300), 0.1), h)


def _derivatives_in_frame(sm, z: np.ndarray, L: np.ndarray, hu: float):
    """Value, gradient and Hessian in ``z`` from central differences along the columns of the frame ``L``
    (steps ``hu`` of each column): along a ridge (the Gaussian process's length against its amplitude,
    correlated 0.98) steps along the coordinate axes leave the ridge and measure nothing of it."""
    P = z.size
    u = np.full(P, float(hu))
    lp, _ = sm.evaluate(z[None, :] + stencil(np.zeros(P), u) @ L.T)
    if not np.all(np.isfinite(lp)):
        return lp[0], None, None
    f0, g_u, H_u = derivatives(lp, u)
    Linv = np.linalg.inv(L)
    return f0, Linv.T @ g_u, Linv.T @ H_u @ Linv


def _inside_step(sm, z: np.ndarray, L: np.ndarray, hu: float) -> float:
    """``hu`` shrunk so that every stencil point stays inside the prior box."""
    reach = np.abs(L)
    if L.shape[1] > 1:                                   # the pair points reach two columns at once
        top2 = -np.sort(-reach, axis=1)[:, :2]
        reach = top2.sum(axis=1)
    else:
        reach = reach[:, 0]
    room = np.minimum(z - sm.lo, sm.hi - z) / 1.01
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(reach > 0, room / (hu * reach), np.inf)
    f = float(np.min(ratio))
    return hu * min(1.0, f) if f > 0 else hu


#: Largest widening of the first finite-difference stencil (in its own steps) where the density is rough or flat.
MAX_STENCIL = 1e4


def _newton(sm: ScaleMarginal, z0: np.ndarray, max_iter: int = 40,
            frame: np.ndarray | None = None) -> tuple[_Basin | None, str, int]:
    """The mode and Laplace covariance of the basin of ``z0``: damped Newton steps on finite-difference
    derivatives taken in the frame of the current Laplace covariance (its Cholesky columns), steps half a
    Laplace sd - the curvature averaged over the posterior's width, not the local one: the log density is
    rough on small scales in the contact offset (each data point the contact passes), and its local
    curvature can be a hundred times the width's; and along a ridge only steps in its own frame measure
    it.  Steps stay inside the prior box.  Returns (basin or None, why not, evaluations)."""
    z = np.array(z0, dtype=float)
    h0 = sm.fd_steps(z)
    L = np.diag(h0)              # the frame: unit steps along its columns; at first the coordinate steps
    hu, laplace = 1.0, False
    if frame is not None:        # a Laplace frame known already (a neighbouring section's Cholesky factor)
        L, hu, laplace = np.array(frame, dtype=float), 0.5, True
    evals = 0
    why = "no finite posterior density around the start"
    for _ in range(max_iter):
        step = _inside_step(sm, z, L, hu)
        f0, g, H = _derivatives_in_frame(sm, z, L, step)
        evals += 1 + 2 * z.size * z.size
        if g is None:
            if not np.isfinite(f0):
                return None, why, evals
            hu *= 0.25
            if hu < 1e-6:
                return None, "the posterior density is not finite around its mode", evals
            continue
        try:
            cov = np.linalg.inv(-H)
            L_new = np.linalg.cholesky(cov)
            delta = cov @ g
            alphas = np.array([1.0, 0.5, 0.25, 0.1, 0.03, 0.0])
        except np.linalg.LinAlgError:
            # uphill along the gradient's signs in the frame, as far as it climbs (a start on a plateau -
            # the Gaussian process's length at two point spacings, where it is white noise - is far from
            # the mode in units of the finite-difference steps)
            cov = None
            delta = L @ (np.sign(L.T @ g) * 3.0 * step)
            alphas = np.array([300.0, 100.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.0])
            if laplace:
                hu *= 0.5                        # a curvature averaged over less of a skewed posterior
        cand = z[None, :] + alphas[:, None] * delta[None, :]
        lp, _ = sm.evaluate(cand)
        evals += alphas.size
        best = int(np.argmax(np.where(np.isfinite(lp), lp, -np.inf)))
        z = cand[best]
        why = "Newton's method found no mode with a negative-definite Hessian"
        if cov is None:
            if not laplace and not lp[best] > f0 and hu < MAX_STENCIL:
                hu *= 4.0      # rough at the finite-difference steps (d0 between data points), or flat: wider
            continue
        # settled: the new covariance within 20 % in sd of the frame's, and the last step < 0.05 sd
        if laplace:
            w = np.linalg.solve(L, np.linalg.solve(L, cov).T)
            ev = np.linalg.eigvalsh(0.5 * (w + w.T))
            settled = bool(np.all((ev >= 1 / 1.44) & (ev <= 1.44)))
        else:
            settled = False
        L, hu, laplace = L_new, 0.5, True
        moved = np.linalg.solve(L, alphas[best] * delta)
        if settled and np.all(np.abs(moved) <= 0.05):
            sd = np.sqrt(np.diag(cov))
            at = [sm.names[k] for k in range(z.size) if z[k] - sd[k] < sm.lo[k] or z[k] + sd[k] > sm.hi[k]]
            if at:
                return None, f"the posterior reaches a prior bound within one sd of its mode ({', '.join(at)})", evals
            return _Basin(z, float(f0), cov), "", evals
    return None, why, evals


#: A coordinate whose mode lies within this many (Laplace) sd of a bound of its box is kept in logit
#: coordinates when the others are straightened against it (:func:`_straighten`).
NEAR_BOUND_SD = 3.0
#: A coordinate correlated more than this with one near a bound is sheared against it (:func:`_straighten`).
SHEAR_CORRELATION = 0.5


def _straighten(sm: ScaleMarginal, space: _Unbounded, basins: list[_Basin]) -> tuple[list[_Basin], _Unbounded, int]:
    """The basins again in coordinates where a coordinate correlated with one that lies near a bound of its
    box (at any basin) is sheared against it - its regression on it at the best basin, from its Laplace
    covariance carried back to ``z`` - instead of taken in logit: a ridge straight in ``z`` stays straight.
    Returns the basins, their space and the evaluations; the given ones where nothing needs a shear or
    Newton's method does not find every basin again."""
    best = max(basins, key=lambda b: b.log_post)
    near = np.zeros(sm.ndim, bool)
    for b in basins:
        zb, sd = space.to_z(b.mode), np.sqrt(np.diag(space.z_covariance(b.mode, b.cov)))
        near |= space.box & (np.minimum(zb - sm.lo, sm.hi - zb) < NEAR_BOUND_SD * sd)
    zm = space.to_z(best.mode)
    cz = space.z_covariance(best.mode, best.cov)
    sd = np.sqrt(np.diag(cz))
    K = np.flatnonzero(near)
    if K.size == 0:
        return basins, space, 0
    corr = np.abs(cz[:, K]) / np.outer(sd, sd[K])
    shear_rows = np.flatnonzero(~near & (np.max(corr, axis=1) > SHEAR_CORRELATION))
    if shear_rows.size == 0:
        return basins, space, 0
    shear = np.zeros((sm.ndim, sm.ndim))
    shear[np.ix_(shear_rows, K)] = cz[np.ix_(shear_rows, K)] @ np.linalg.inv(cz[np.ix_(K, K)])
    logit = np.ones(sm.ndim, bool)
    logit[shear_rows] = False
    new = _Unbounded(sm, logit=logit, shear=shear, anchor=zm)
    out, evals = [], 0
    for b in basins:
        nb, _, n = _newton(new, new.to_y(space.to_z(b.mode)))
        evals += n
        if nb is not None:
            out.append(nb)
    return (out, new, evals) if len(out) == len(basins) else (basins, space, evals)


def _mahalanobis(b: _Basin, x: np.ndarray) -> np.ndarray:
    d = x - b.mode
    return np.einsum("...i,ij,...j->...", d, np.linalg.inv(b.cov), d)


def _basins(sm: ScaleMarginal, starts: list[np.ndarray]) -> tuple[list[_Basin], str, int]:
    out, why, evals = [], "", 0
    tried: list[np.ndarray] = []
    for z0 in starts:
        # inside a basin found, or (nearly) the same start again (the scan's best node is the least-squares start)
        if any(_mahalanobis(b, z0) < 9.0 for b in out) or \
                any(np.all(np.abs(z0 - t) <= 10.0 * sm.fd_steps(t)) for t in tried):
            continue
        tried.append(z0)
        b, reason, n = _newton(sm, z0)
        evals += n
        if b is None:
            why = why or reason
            continue
        if any(_mahalanobis(o, b.mode) < 9.0 or _mahalanobis(b, o.mode) < 9.0 for o in out):
            continue
        out.append(b)
    return out, why, evals


# -- the grid ----------------------------------------------------------------------------------
@dataclass
class _Grid:
    step: float
    width: float
    z: np.ndarray            # (K, P) where each cell is evaluated, in the owning basin's whitened coordinates
    x: np.ndarray            # (K, P) the same in phi
    owner: np.ndarray        # (K,)
    logmass: np.ndarray      # (K,)
    aux: dict
    node: np.ndarray         # (K, P) the cell's place on the mesh (its centre before the prior box cut it)
    a: np.ndarray            # (K, P) the cell: [a, b] in every whitened coordinate
    b: np.ndarray
    jac: dict = field(default_factory=dict)    # d mean / d z and d Q / d z per cell
    edge_mass: float = 0.0
    pruned_mass: float = 0.0  # at most this share of the mass lies in cells left out (``_grid``'s ``parent``)
    lattice: list = field(default_factory=list)   # per basin (n,) * P: log mass on the mesh (``_parent_log_mass``)
    lp: np.ndarray | None = None   # (K,) the scale-marginal log density at ``x`` (what a halved grid reuses)
    reused: int = 0                # cells whose evaluation was taken from an earlier grid (``_grid``)


def _box_cut(mode: np.ndarray, L: np.ndarray, lo: np.ndarray, hi: np.ndarray, mesh: np.ndarray, step: float):
    """The cells ``mesh ± step/2`` of a basin (mode, lower-triangular frame ``L``) cut to the prior box
    ``[lo, hi]``: in whitened coordinate r the box's bound on phi_r, given the cell's evaluation point in the
    coordinates before it (phi_r depends on z_0..z_r alone), is a bound on z_r.  A cell the bound crosses keeps
    the part inside and is evaluated at that part's centre: its mass then follows the posterior up to the bound
    (a posterior that reaches a bound - an unmeasured radius at 50 um - had its cells there counted whole or not
    at all, an error of the order of the step in the tail quantiles, which kept the grid from converging).
    Returns the intervals ``a``, ``b`` and the evaluation points ``e`` (K, P)."""
    a, b, e = mesh - step / 2, mesh + step / 2, mesh.copy()
    for r in range(mesh.shape[1]):
        if not (np.isfinite(lo[r]) or np.isfinite(hi[r])):
            continue
        base = mode[r] + e[:, :r] @ L[r, :r]
        with np.errstate(invalid="ignore"):
            a[:, r] = np.maximum(a[:, r], (lo[r] - base) / L[r, r])
            b[:, r] = np.minimum(b[:, r], (hi[r] - base) / L[r, r])
        cut = (a[:, r] > mesh[:, r] - step / 2) | (b[:, r] < mesh[:, r] + step / 2)
        e[:, r] = np.where(cut, 0.5 * (a[:, r] + b[:, r]), e[:, r])
    return a, b, e


def _parent_log_mass(parent: _Grid, j: int, nodes: np.ndarray) -> np.ndarray:
    """The largest log mass (K,) of basin ``j``'s cells of the coarser grid ``parent`` at the 2^P mesh nodes
    nearest each of ``nodes`` (K, P) (those within one of its steps in every coordinate): -inf where they were
    left out or lie outside the prior box, +inf where ``parent`` cannot judge (outside its mesh, or another
    basin's cells)."""
    P, h2 = nodes.shape[1], parent.step
    dense = parent.lattice[j]
    n2 = dense.shape[0]
    f = (nodes + parent.width) / h2
    lo, hi = np.floor(f + 1e-9).astype(int), np.ceil(f - 1e-9).astype(int)
    best = np.full(nodes.shape[0], -np.inf)
    for corner in np.ndindex(*([2] * P)):
        c = np.where(np.array(corner, dtype=bool), hi, lo)
        ok = np.all((c >= 0) & (c < n2), axis=1)
        val = np.full(nodes.shape[0], np.inf)
        val[ok] = dense[tuple(c[ok].T)]
        best = np.maximum(best, val)
    return best


def _prune_floor(logmass: np.ndarray) -> float:
    """The smallest log mass among the fewest cells of a grid that hold all but :data:`PRUNE_MASS` of its mass."""
    lm = np.sort(logmass[np.isfinite(logmass)])[::-1]
    cum = np.exp(np.logaddexp.accumulate(lm) - log_sum_exp(lm))
    return float(lm[min(int(np.searchsorted(cum, 1.0 - PRUNE_MASS)), lm.size - 1)])


def _lattice_keys(owner: np.ndarray, node: np.ndarray, step: float) -> np.ndarray:
    """One integer (K,) per cell: its basin and its mesh node counted in ``step`` (what a finer grid shares)."""
    idx = np.rint(node / step).astype(np.int64)
    key = owner.astype(np.int64)
    for k in range(node.shape[1]):
        key = key * (1 << 24) + (idx[:, k] + (1 << 23))
    return key


def _evaluate_reusing(sm: ScaleMarginal, z: np.ndarray, x: np.ndarray, owner: np.ndarray, node: np.ndarray,
                      step: float, sources: tuple[_Grid | None, ...]) -> tuple[np.ndarray, dict, int]:
    """:meth:`ScaleMarginal.evaluate` at the cells' points ``x`` (K, P), taking from ``sources`` (grids of the
    same basins and frames: the grid of twice the step, and one of this step over a narrower width) the rows
    evaluated at the very same point: the halved mesh holds the coarser one's nodes, so 1/2^P of its cells lie
    where the parent's did, and a widened grid holds all the narrower one's (a cell the prior box cuts is
    evaluated at its own cut centre, and is taken only where that centre is the source's, bit for bit).  ``x`` of
    the taken rows is set to the source's (the same point, the same bits).  Returns the log density (K,), the
    rows' ``aux`` and the number of rows taken."""
    K = x.shape[0]
    left = np.arange(K)
    taken = []
    for src in sources:
        if src is None or src.lp is None or left.size == 0:
            continue
        mine = _lattice_keys(owner[left], node[left], step)
        theirs = _lattice_keys(src.owner, src.node, step)
        order = np.argsort(theirs, kind="stable")
        pos = np.minimum(np.searchsorted(theirs[order], mine), order.size - 1)
        at = order[pos]
        same = (theirs[at] == mine) & np.all(src.z[at] == z[left], axis=1)
        if same.any():
            taken.append((left[same], src, at[same]))
            left = left[~same]
    if not taken:
        return (*sm.evaluate(x), 0)
    lp = np.empty(K)
    parts = []
    if left.size:
        lp[left], aux_new = sm.evaluate(x[left])
        parts.append((left, aux_new))
    for rows, src, at in taken:
        lp[rows] = src.lp[at]
        parts.append((rows, {key: val[at] for key, val in src.aux.items()}))
        x[rows] = src.x[at]
    aux = {}
    for key, val in parts[0][1].items():
        full = np.empty((K, *val.shape[1:]), dtype=val.dtype)
        for rows, part in parts:
            full[rows] = part[key]
        aux[key] = full
    return lp, aux, K - int(left.size)


def _grid(sm: ScaleMarginal, basins: list[_Basin], step: float, width: float, parent: _Grid | None = None,
          narrower: _Grid | None = None) -> _Grid:
    """The cells of ``step`` (in each basin's whitened sd) over ``± width`` around each basin, cut to the prior
    box, evaluated.  With ``parent`` (the grid of twice the step) only the cells beside the parent cells that hold
    all but :data:`PRUNE_MASS` of its mass are evaluated (:func:`_prune_floor`); the mass left out is at most that of
    the other parent cells (``pruned_mass``, of the total).  The cells evaluated in ``parent`` or in ``narrower``
    (this step's grid over a smaller width, widened because its edge held mass) are taken from them."""
    P = sm.ndim
    u = np.arange(-width, width + 1e-9, step)
    mesh = np.stack(np.meshgrid(*([u] * P), indexing="ij"), axis=-1).reshape(-1, P)
    parts = {key: [] for key in ("z", "x", "owner", "base", "node", "a", "b")}
    floor = -np.inf if parent is None else _prune_floor(parent.logmass)
    owned = []
    for j, b in enumerate(basins):
        x = b.mode + mesh @ b.chol.T
        keep = np.ones(len(x), dtype=bool)
        if len(basins) > 1:
            d = np.stack([_mahalanobis(o, x) for o in basins])
            keep = np.argmin(d, axis=0) == j
        own = keep.copy()
        if parent is not None:
            keep[keep] = _parent_log_mass(parent, j, mesh[keep]) >= floor
        lo, hi, e = _box_cut(b.mode, b.chol, sm.lo, sm.hi, mesh[keep], step)
        # cells wholly outside the box carry nothing, nor a sliver of a cell (rounding would make its mass zero)
        inside = np.all(hi - lo > 1e-9 * step, axis=1)
        lo, hi, e = lo[inside], hi[inside], e[inside]
        owned.append((own, np.flatnonzero(keep)[inside]))
        log_phi = -0.5 * np.sum(e * e, axis=1) - 0.5 * P * math.log(2 * math.pi)
        for key, val in (("z", e), ("x", b.mode + e @ b.chol.T), ("owner", np.full(e.shape[0], j)),
                         ("base", np.sum(log_cell_mass(lo, hi), axis=1) - log_phi), ("node", mesh[keep][inside]),
                         ("a", lo), ("b", hi)):
            parts[key].append(val)
    z, x, owner, base, node, a, b = (np.concatenate(parts[key]) for key in ("z", "x", "owner", "base", "node",
                                                                          "a", "b"))
    lp, aux, reused = _evaluate_reusing(sm, z, x, owner, node, step, (parent, narrower))
    logmass = lp + base
    edge = np.any(np.abs(node) >= width - 1e-9, axis=1)
    total = log_sum_exp(logmass) if np.any(np.isfinite(logmass)) else -np.inf
    edge_mass = float(np.exp(log_sum_exp(logmass[edge]) - total)) if np.any(np.isfinite(logmass[edge])) else 0.0
    g = _Grid(step, width, z, x, owner, logmass, aux, node, a, b, edge_mass=edge_mass, lp=lp, reused=reused)
    # per basin its cells' log mass on the mesh: -inf where a cell of its own was left out or lies outside the box,
    # +inf at another basin's nodes (what a finer grid's pruning judges by)
    start = 0
    for own, kept in owned:
        dense = np.where(own, -np.inf, np.inf)
        dense[kept] = np.where(np.isfinite(logmass[start:start + kept.size]), logmass[start:start + kept.size],
                               -np.inf)
        g.lattice.append(dense.reshape((u.size,) * P))
        start += kept.size
    if parent is not None:
        # at most the parent cells' mass below the floor (the cells beside a parent above it are kept)
        fin = parent.logmass[np.isfinite(parent.logmass)]
        lost = fin[fin < floor]
        g.pruned_mass = float(np.exp(log_sum_exp(lost) - log_sum_exp(fin))) if lost.size else 0.0
    g.jac = _cell_gradients(g, u, P, len(basins))
    return g


def _slope(a: np.ndarray, z: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``(a[i] - a[j]) / (z[i] - z[j])`` for cell values ``a`` (K, ...) and evaluation points ``z`` (K,) along
    one axis: divided by the distance of the evaluation points, not the step (a cell cut by the prior box is
    evaluated off its node)."""
    return (a[i] - a[j]) / (z[i] - z[j]).reshape((-1,) + (1,) * (a.ndim - 1))


def _cell_gradients(g: _Grid, u: np.ndarray, P: int, n_basins: int) -> dict:
    """Gradients in z of the conditional mean and the residual sum at every cell (central differences
    between neighbouring cells of the same basin; one-sided at the edges): the draws interpolate them
    within a cell."""
    n = u.size
    K, M = g.aux["mean"].shape
    dmean, dq = np.zeros((K, P, M)), np.zeros((K, P))
    valid = np.isfinite(g.logmass)
    for j in range(n_basins):
        sel = np.flatnonzero(g.owner == j)
        idx = np.rint((g.node[sel] + g.width) / g.step).astype(int)
        full = np.full((n,) * P, -1)
        full[tuple(idx.T)] = sel
        full[full >= 0] = np.where(valid[full[full >= 0]], full[full >= 0], -1)
        pad = np.pad(full, 1, constant_values=-1)
        for d in range(P):
            shift = [0] * P
            nb = {}
            for s in (1, -1):
                shift[d] = s
                sl = tuple(slice(1 + sh, 1 + sh + n) for sh in shift)
                nb[s] = pad[sl][tuple(idx.T)]                 # the neighbour's cell index, -1 if none
            up, dn = nb[1], nb[-1]
            both = (up >= 0) & (dn >= 0)
            only_up, only_dn = (up >= 0) & ~both, (dn >= 0) & ~both
            for key, out in (("mean", dmean), ("Q", dq)):
                a = g.aux[key]
                val = np.zeros((sel.size, *a.shape[1:]))
                val[both] = _slope(a, g.z[:, d], up[both], dn[both])
                val[only_up] = _slope(a, g.z[:, d], up[only_up], sel[only_up])
                val[only_dn] = _slope(a, g.z[:, d], sel[only_dn], dn[only_dn])
                out[sel, d] = val
    return {"mean": dmean, "Q": dq}


def _grid_draws(sm: ScaleMarginal, g: _Grid, basins: list[_Basin], n: int, rng: np.random.Generator):
    """``n`` draws from the grid: a cell by its mass, a point in it from the basin's normal truncated
    to the cell, the linear variables from the conditional interpolated to that point.  Returns
    (Z (n, P), values, log-weights (n,))."""
    w = np.exp(g.logmass - log_sum_exp(g.logmass))
    cells = rng.choice(w.size, size=n, p=w / w.sum())
    zc = g.z[cells]
    zz = truncated_draw(g.a[cells], g.b[cells], rng.uniform(size=zc.shape))
    chol = np.stack([b.chol for b in basins])
    modes = np.stack([b.mode for b in basins])
    own = g.owner[cells]
    Z = modes[own] + np.einsum("nij,nj->ni", chol[own], zz)
    dz = zz - zc
    aux = {k: a[cells] for k, a in g.aux.items()}
    mean = aux["mean"] + np.einsum("npm,np->nm", g.jac["mean"][cells], dz)
    quad = aux["Q"] + np.einsum("np,np->n", g.jac["Q"][cells], dz)
    v, logw = sm.draw(Z, aux, rng, mean=mean, quad=np.where(quad > 0, quad, aux["Q"]))
    return Z, v, logw


def _sub_cells(a: np.ndarray, b: np.ndarray, split: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each cell ``[a, b]`` (K, P) cut into ``split`` equal parts along every axis: the sub-cells' bounds
    (K split^P, P), the cell each comes from (K split^P,) and its share of the cell's normal mass."""
    K, P = a.shape
    frac = np.arange(split + 1) / split
    edges = a[:, :, None] + (b - a)[:, :, None] * frac                # (K, P, split + 1)
    lo, hi = edges[..., :-1], edges[..., 1:]
    log_share = log_cell_mass(lo, hi) - log_cell_mass(a, b)[..., None]  # (K, P, split)
    pick = np.stack(np.meshgrid(*([np.arange(split)] * P), indexing="ij"), axis=-1).reshape(-1, P)   # (S, P)
    axes = np.arange(P)
    sa, sb = lo[:, axes, pick], hi[:, axes, pick]                       # (K, S, P)
    share = np.exp(np.sum(log_share[:, axes, pick], axis=2))
    src = np.repeat(np.arange(K), pick.shape[0])
    return sa.reshape(-1, P), sb.reshape(-1, P), src, share.reshape(-1)


def _grid_quantiles(sm: ScaleMarginal, g: _Grid, basins: list[_Basin],
                    start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The reported quantiles (5, 50, 95 %) of every parameter of the grid's distribution: rows of
    (P + M + 1, 3) for phi, the linear variables and the scale, and their sds.  Computed, not drawn:
    each of :data:`QUANTILE_SPLIT`^P sub-cells of a cell is the normal with its exact first two moments (the
    basin's normal truncated to the sub-cell; the linear variables' conditional interpolated within it), and the
    first parameter's quantiles are those of the cells' exact CDFs.  ``start`` (P + M + 1, 3): the grid of twice
    the step's quantiles, where Newton's steps start."""
    cells = np.flatnonzero(np.isfinite(g.logmass))
    w_cell = np.exp(g.logmass[cells] - log_sum_exp(g.logmass[cells]))
    a_s, b_s, src, share = _sub_cells(g.a[cells], g.b[cells], QUANTILE_SPLIT)
    w = w_cell[src] * share
    ok = cells[src]                                # a sub-cell takes its cell's evaluation point and interpolants
    z = g.z[ok]
    m, var = truncated_moments(a_s, b_s)
    m = m - z                                      # the offset of the sub-cell's mean from its evaluation point
    chol = np.stack([b.chol for b in basins])[g.owner[ok]]          # (K, P, P)
    modes = np.stack([b.mode for b in basins])[g.owner[ok]]
    mus = [modes + np.einsum("kij,kj->ki", chol, z + m)]
    sds = [np.sqrt(np.einsum("kij,kj->ki", chol * chol, var))]
    aux = {key: a[ok] for key, a in g.aux.items()}
    dmean, dq = g.jac["mean"][ok], g.jac["Q"][ok]
    quad = aux["Q"] + np.einsum("kp,kp->k", dq, m)
    s_hat = np.sqrt(np.maximum(quad, 1e-300) / sm.m)
    cond_sd = s_hat[:, None] * np.sqrt(np.sum(aux["root"] ** 2, axis=2))
    mus.append(aux["mean"] + np.einsum("kpm,kp->km", dmean, m))
    sds.append(np.sqrt(cond_sd**2 + np.einsum("kpm,kp->km", dmean**2, var)))
    with np.errstate(over="ignore"):        # ds/dQ = s / 2Q: the scale's spread within a cell
        ds = np.nan_to_num((s_hat / (2.0 * np.maximum(quad, 1e-300))) ** 2 * np.einsum("kp,kp->k", dq**2, var),
                           posinf=0.0)
    mus.append(s_hat[:, None])
    sds.append(np.sqrt(s_hat**2 / (2 * sm.m) + ds)[:, None])
    mu, sd = np.concatenate(mus, axis=1), np.concatenate(sds, axis=1)       # (K, P + M + 1)
    qs = np.empty((mu.shape[1], len(QUANTILES)))
    qs[1:] = mixture_quantiles(w, mu[:, 1:], sd[:, 1:], start=None if start is None else start[1:])
    # the first parameter depends on the first whitened coordinate alone (the frames are lower-triangular
    # Cholesky factors): the cells' exact CDFs there (a normal per cell errs by O(step) in its quantiles,
    # which for d0 - nearly one cell wide along that axis - kept a 2-d grid from converging)
    own = g.owner[cells]
    mode0, scale0 = (np.array([b.mode[0] for b in basins])[own], np.array([b.chol[0, 0] for b in basins])[own])
    qs[0] = cell_quantiles(w_cell, g.a[cells, 0], g.b[cells, 0], mode0, scale0,
                           start=None if start is None else start[0])
    mean = w @ mu
    total_sd = np.sqrt(w @ (sd**2 + mu**2) - mean**2)
    return qs, total_sd


# -- the result ----------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What the deterministic path found.

    Attributes
    ----------
    ok : bool
        Its diagnostics passed: ``values`` are equal-weight posterior draws.
    reason : str
        Why not (empty when ``ok``).
    values : dict of ndarray, shape (n,)
        Physical values of every parameter, equal-weight draws.
    record : dict
        Path ("grid" or "importance"), grid steps and error estimate or k-hat and ESS, basins,
        evaluations (JSON-able).
    peaks : dict of ndarray, shape (k,)
        Physical values of every parameter at k candidates for the full posterior's mode: the linear
        variables and the scale at their conditional mode (:meth:`ScaleMarginal.conditional_mode`) at the best
        point the path found, at its basins' modes and a stencil of :data:`PEAK_STENCIL` about each, and at an
        importance path's proposals of :attr:`best`.
    lp : ndarray, shape (n,), optional
        The full posterior's log density at ``values`` where the path knows it without a Gram matrix more
        (:meth:`ScaleMarginal.full_log_density`: the importance paths, not the grid's cell-interpolated draws).
    best : tuple, optional
        An importance path's coordinates (the posterior object it drew in), its proposals (K, P) and their
        ``aux``: :attr:`peaks` takes the conditional modes of the :data:`PEAK_PROPOSALS` of highest
        :meth:`ScaleMarginal.profile` too.
    """

    ok: bool
    reason: str = ""
    values: dict | None = None
    record: dict = field(default_factory=dict)
    peaks: dict | None = None
    lp: np.ndarray | None = None
    best: tuple | None = None


def _bound_distance(z: float) -> str:
    """Words for an amplitude's conditional mean ``z`` conditional sds inside (or, negative, beyond) a bound."""
    return (f"the nearest mean {-z:.1f} sd beyond the bound" if z < 0 else
            f"the nearest mean only {z:.1f} sd inside the bound")


def _near_bound(sm: ScaleMarginal, aux: dict, ok: np.ndarray) -> tuple[str | None, float]:
    """The amplitude whose conditional mean comes nearest (1 % quantile over the rows ``ok``, in
    conditional sds) to zero or a bound of its prior, and that distance."""
    if not ok.any() or sm.exact_k is not None:
        return None, math.inf
    s_hat = np.sqrt(aux["Q"][ok] / sm.m)
    sd = s_hat[:, None] * np.sqrt(np.sum(aux["root"][ok] ** 2, axis=2))
    best, zmin = None, math.inf
    for k, (name, prior) in enumerate(zip(sm.linear, sm.priors, strict=True)):
        if name in NUISANCE:
            continue
        m = aux["mean"][ok, k]
        z = np.minimum((m - prior.lo) / sd[:, k], (prior.hi - m) / sd[:, k])
        if prior.lo >= 0:
            z = np.minimum(z, m / sd[:, k])
        q = float(np.quantile(z, 0.01))
        if q < zmin:
            best, zmin = name, q
    return best, zmin


_psis = psis_ess
_LOG2PI = math.log(2.0 * math.pi)


def _resample(slw: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: ``n`` indices, in random order."""
    c = np.cumsum(np.exp(slw - log_sum_exp(slw)))
    c[-1] = 1.0
    idx = np.searchsorted(c, (rng.uniform() + np.arange(n)) / n)
    return rng.permutation(idx)


def posterior(mpost: MarginalPosterior, starts: list[dict], rng: np.random.Generator, *, n_draws: int = 1000,
              max_k: float = MAX_K, min_ess: float = MIN_ESS, quantile_tol: float = QUANTILE_TOL,
              _skip: tuple[str, ...] = ()) -> Outcome:
    """The posterior of ``mpost`` by the deterministic path (see the module docstring).

    Parameters
    ----------
    mpost : MarginalPosterior
    starts : list of dict
        Physical values (every parameter of ``mpost``, the scale included) to start the search for
        basins from: the start scan's best node and its other basins, the least-squares start.
    rng : numpy.random.Generator
        For the draws.
    n_draws : int
        Equal-weight draws returned (at least 1000).
    max_k, min_ess, quantile_tol : float
        The diagnostics' limits.

    Returns
    -------
    Outcome
    """
    n_draws = max(int(n_draws), 1000)
    try:
        sm = ScaleMarginal(mpost)
    except NotApplicable as e:
        return Outcome(False, str(e))
    rec = {"parameters": sm.names, "integrated_out": [*sm.linear, sm.nm.scale], "evaluations": 0}
    zs = []
    for s in starts:
        try:
            zs.append(sm.pack(s))
        except (KeyError, ValueError, ZeroDivisionError):
            continue
    # three or more parameters (importance sampling): the basins in coordinates without bounds
    space = _Unbounded(sm) if sm.ndim > GRID_MAX_DIM else sm
    ys = [space.to_y(z) for z in zs] if space is not sm else zs
    # a noise model with a profiled parameter (the Gaussian process's length): nested Laplace, no basins
    nested = sm.nm.profiled is not None and f"log10_{sm.nm.profiled}" in sm.names
    basins, why, evals = ([], "it found no basin before", 0) if "laplace" in _skip or nested else _basins(space, ys)
    rec["evaluations"] += evals
    if basins and space is not sm:
        basins, space, evals = _straighten(sm, space, basins)
        rec["evaluations"] += evals
        rec["coordinates"] = {what: [n for n, b in zip(sm.names, mask, strict=True) if b]
                              for what, mask in (("logit", space.box), ("sheared", space.sheared))}
    basins.sort(key=lambda b: -b.log_post)
    if basins:
        top = basins[0].log_post
        basins = [b for b in basins if b.log_post > top - 30.0]
        z_best = space.to_z(basins[0].mode) if space is not sm else basins[0].mode
    else:
        lp0, _ = sm.evaluate(np.array(zs))
        if not np.any(np.isfinite(lp0)):
            return Outcome(False, why or "no finite posterior density at the starts", record=rec)
        z_best = zs[int(np.argmax(lp0))]
    rec["basins"] = []
    for b in basins:
        mode, sd = b.mode, np.sqrt(np.diag(b.cov))
        if space is not sm:                             # back in the parameters' own coordinates
            mode, sd = space.to_z(b.mode), np.sqrt(np.diag(space.z_covariance(b.mode, b.cov)))
        rec["basins"].append({"mode": dict(zip(sm.names, map(float, mode), strict=True)), "log_post": b.log_post,
                              "sd": dict(zip(sm.names, map(float, sd), strict=True))})
    _, aux0 = sm.evaluate(z_best[None, :])
    near = [(name, min(zs3)) for name, zs3 in sm.z_scores(aux0, 0).items() if min(zs3) < Z_MIN]
    if near and sm.exact_k is None:
        names = [n for n, _ in near]
        if len(near) > 1 or not mpost.priors[names[0]].lo > 0:
            return Outcome(False, f"the conditional posteriors of {', '.join(names)} reach bounds of their priors "
                                  f"({_bound_distance(min(z for _, z in near))}; this path needs {Z_MIN:g} sd)",
                           record=rec)
        # its prior enters exactly (by quadrature); the search for basins again, on that target
        rec["by_quadrature"] = names[0]
        out = posterior(MarginalPosterior(mpost.full, exact=names[0]), starts, rng, n_draws=n_draws, max_k=max_k,
                        min_ess=min_ess, quantile_tol=quantile_tol, _skip=() if basins else ("laplace",))
        out.record["by_quadrature"] = names[0]
        out.record["evaluations"] += rec["evaluations"]          # the search for basins before it
        return out
    tried = []

    def done(out: Outcome) -> Outcome:
        rec.pop("near_bound", None)
        modes = [z_best]
        steps = np.asarray(PEAK_STENCIL)[:, None, None] * np.eye(sm.ndim)          # (offsets, P, P)
        for b in basins:
            # each basin's mode and a stencil along each coordinate: an amplitude held at a prior bound moves the
            # full posterior's mode off the marginal one (0.34 nats on a real curve with K_A at its bound)
            mode = b.mode if space is sm else space.to_z(b.mode)
            sd = np.sqrt(np.diag(b.cov if space is sm else space.z_covariance(b.mode, b.cov)))
            modes += [mode, *(mode + (steps * sd).reshape(-1, sm.ndim))]
        peaks = sm.conditional_mode(np.clip(np.array(modes), sm.lo, sm.hi))
        if out.best is not None:                      # an importance path's best proposals, in its coordinates
            space_b, rows, aux_b = out.best
            top = np.argsort(-space_b.profile(aux_b))[:PEAK_PROPOSALS]
            more = space_b.conditional_mode(rows[top], {key: a[top] for key, a in aux_b.items()})
            peaks = {name: np.concatenate([a, more[name]]) for name, a in peaks.items()}
        out.peaks = peaks
        return out

    if nested:
        space_n, z_n = sm, z_best
        if sm.radius_unmeasured:
            # an unmeasured radius in the logit of its box: its conditional piled towards 50 um is a bump there.
            # In log10 radius every node's Newton mode lay within one sd of the bound (then a simplex, 130
            # evaluations a node one at a time), the proposal was thin in the radius's tail (K_A's 95 % quantile
            # 0.19-0.22 sd short of two long emcee runs at two seeds; in the logit -0.07 and +0.10), and the
            # first round's efficiency 10 % (63 % in the logit)
            space_n = _Unbounded(sm, logit=np.array([n == "log10_radius" for n in sm.names]))
            z_n = space_n.to_y(z_best)
            rec["coordinates"] = {"logit": ["log10_radius"], "sheared": []}
        out = _finish(_by_nested(space_n, z_n, rng, n_draws, min_ess, rec, max_k=max_k), rec, rng, n_draws, max_k,
                      min_ess)
        if out.ok:
            return done(out)
        tried.append(f"{rec['path']}: {out.reason}")
    elif basins and sm.ndim <= GRID_MAX_DIM and sm.nm.rough_contact and "d0" in sm.names:
        # (a fixed contact offset leaves no roughness: the grid below)
        if sm.ndim == 2 and sm.nm.quadratic in sm.names:
            # the grid on the sample depths, where the kinks are (bayes_ves.inference.contact_grid)
            found, why_not = contact_grid(sm, basins, rng, n_draws, quantile_tol, rec)
            out = _finish(Outcome(True, values=found, record=rec) if found is not None else
                          Outcome(False, why_not, record=rec), rec, rng, n_draws, max_k, min_ess)
            if out.ok:
                return done(out)
            tried.append(f"contact-grid: {out.reason}")
            rec.pop("quantile_error_sd", None)       # its levels stay in the record; the error is not the result's
        else:
            tried.append(f"grid: not tried: under noise={sm.mpost.noise!r} the contact offset's posterior is rough at "
                         "a fraction of its sd, where the grid's halvings do not converge")
    elif basins and (sm.ndim <= GRID_MAX_DIM or not sm.radius_unmeasured):
        found = (_by_grid(space, basins, rng, n_draws, quantile_tol, rec) if sm.ndim <= GRID_MAX_DIM else
                 _by_importance(space, basins, rng, n_draws, min_ess, rec, max_k=max_k))
        out = _finish(found, rec, rng, n_draws, max_k, min_ess)
        if out.ok:
            return done(out)
        tried.append(f"{rec['path']}: {out.reason}")
    else:
        tried.append(f"Laplace: {why}" if not basins else f"importance: {_UNMEASURED_RADIUS}")
    if sm.radius_unmeasured and not nested and "d0" in sm.names:
        tried.append(f"profile-importance: {_UNMEASURED_RADIUS}")
    elif "d0" in sm.names and not nested:
        out = _finish(_by_profile(sm, z_best, rng, n_draws, min_ess, rec), rec, rng, n_draws, max_k, min_ess)
        if out.ok:
            rec["tried"] = tried
            return done(out)
        tried.append(f"{rec['path']}: {out.reason}")
    rec["tried"] = tried
    name, z = rec.pop("near_bound", (None, math.inf))
    if name is not None and z < Z_MIN and mpost.priors[name].lo > 0:
        # across the draws an amplitude's conditional reaches towards a bound: its prior enters exactly
        out = posterior(MarginalPosterior(mpost.full, exact=name), starts, rng, n_draws=n_draws, max_k=max_k,
                        min_ess=min_ess, quantile_tol=quantile_tol, _skip=() if basins else ("laplace",))
        out.record["by_quadrature"] = name
        out.record["tried_before"] = tried
        out.record["evaluations"] += rec["evaluations"]          # the attempt before it
        return out
    return Outcome(False, "; ".join(tried), record=rec)


#: Why the profile and importance samplers decline an unmeasured radius.  Against a brute-force grid (490000
#: nodes over d0 x radius) of a white-noise curve the profile sampler's 95 % quantiles of K_A and of the radius came
#: out 0.16 and 0.09 sd short - its proposal thin in the radius's long tail - while k-hat (0.2), the ESS and the
#: quantiles' Monte Carlo error estimate (0.04 sd) passed; the grid at step 1/8 was within 0.01 sd.
_UNMEASURED_RADIUS = ("declined: the radius is not measured, and this sampler's tail quantiles were not the "
                      "posterior's there (its proposal thin in the radius's long tail)")


def quantile_mcse(values: dict, slw: np.ndarray, q=QUANTILES) -> dict[str, list[float]]:
    """The Monte Carlo standard error of each weighted quantile, in the parameter's sd: for self-normalised
    importance sampling ``sqrt(sum_i w_i^2 (1[x_i <= xi_q] - q)^2) / f(xi_q)`` (the delta method on the
    weighted CDF; Hesterberg 1995), ``w`` the normalised Pareto-smoothed weights, the density ``f`` from
    the weighted mass within 0.1 sd of the quantile (the window cut to the draws' range).  Per parameter: the
    errors at ``q``."""
    w = np.exp(slw - log_sum_exp(slw))
    live = w > 0                                     # zero-weight rows (outside the box) may hold anything
    out = {}
    for name, a in values.items():
        a = np.asarray(a, dtype=float).reshape(-1)
        if not np.all(np.isfinite(a[live])):
            raise BadValueError(f"non-finite draws of {name} with positive weight: a bug, please report it")
        o = np.argsort(a[live])
        x, ww = a[live][o], w[live][o]
        mean = ww @ x
        sd = math.sqrt(max(float(ww @ (x - mean) ** 2), 0.0))
        if not sd > 0:
            continue
        cw = np.cumsum(ww)
        errs = []
        for p in q:
            xi = x[min(int(np.searchsorted(cw, p)), x.size - 1)]
            # the window cut to the draws' range (a quantile beside a bound would halve the density), to at least
            # half its width (a parameter all but constant: its sd lost in the rounding of its values)
            width = max(min(xi + 0.1 * sd, x[-1]) - max(xi - 0.1 * sd, x[0]), 0.1 * sd)
            f = float(ww[np.abs(x - xi) < 0.1 * sd].sum()) / width
            var = float(np.sum(ww**2 * ((x <= xi) - p) ** 2))
            errs.append(math.sqrt(var) / (f * sd) if f > 0 else math.inf)
        out[name] = errs
    return out


def _worst_mcse(values: dict, slw: np.ndarray) -> dict:
    errs = quantile_mcse(values, slw)
    worst = max(errs, key=lambda n: max(errs[n]))
    return {"worst": float(max(errs[worst])), "parameter": worst,
            "quantile": float(QUANTILES[int(np.argmax(errs[worst]))])}


def draws_mcse(values: dict, ess: float, q=QUANTILES) -> dict:
    """The Monte Carlo error of the quantiles of ``n`` equal-weight draws ``values`` (name -> (n,)) resampled
    from weighted draws of importance ESS ``ess``, in each parameter's sd: ``sqrt(q (1 - q) (1/ess + 1/n)) /
    f(xi_q)`` - the weighted draws' error (:func:`quantile_mcse` with weights uncorrelated with the indicator) and
    the resampling's (multinomial; systematic resampling's is smaller) - the density ``f`` from the draws within
    0.1 sd of the quantile.  The error of what the summary prints where the path's own error estimate is not about
    draws (a grid's halvings: the grid's distribution, not the draws from it; its weights, the amplitudes' priors,
    are near even or uncorrelated with the quantiles' indicators there - where heavy weights sit in the bulk, as
    the nested sampler's can, 1/ess overstates the weighted part and :func:`quantile_mcse` is the estimate).
    Returns the worst: ``worst`` (sd), ``parameter`` and ``quantile``; empty where no parameter varies."""
    names = [n for n, a in values.items() if np.ptp(np.asarray(a, dtype=float)) > 0]
    if not names:
        return {}
    x = np.sort(np.stack([np.asarray(values[n], dtype=float).reshape(-1) for n in names]), axis=1)   # (P, n)
    P, n = x.shape
    sd = np.std(x, axis=1)
    qs = np.asarray(q, dtype=float)
    xi = x[:, np.minimum((qs * n).astype(int), n - 1)]                                # (P, Q)
    lo = np.maximum(xi - 0.1 * sd[:, None], x[:, :1])
    hi = np.minimum(xi + 0.1 * sd[:, None], x[:, -1:])
    width = np.maximum(hi - lo, 0.1 * sd[:, None])
    inside = np.stack([np.searchsorted(x[i], hi[i], side="right") - np.searchsorted(x[i], lo[i], side="left")
                       for i in range(P)])
    with np.errstate(divide="ignore"):
        err = np.sqrt(qs * (1.0 - qs) * (1.0 / max(ess, 1.0) + 1.0 / n)) / (inside / (n * width) * sd[:, None])
    i, j = np.unravel_index(int(np.argmax(err)), err.shape)
    return {"worst": float(err[i, j]), "parameter": names[i], "quantile": float(qs[j])}


#: The paths that judge themselves by their halvings (no ESS or Monte Carlo error limit on their weights).
_GRIDS = ("grid", "contact-grid")


def _finish(out: Outcome, rec: dict, rng, n_draws, max_k, min_ess) -> Outcome:
    """Pareto-smoothed weights of a path's weighted draws, their checks, equal-weight resampling.  A path
    that can draw more (``record["_more"]``, the nested sampler) draws more (:data:`MORE_ROUNDS`,
    :data:`MORE_FACTOR`) while the weights are reliable but the importance ESS or the quantiles' Monte Carlo
    error (:func:`quantile_mcse`) miss their limits, and is judged on that error too."""
    if not out.ok:
        return out
    v, logw, *known = out.values                    # (values, log weights[, full log density at them])
    lp = known[0] if known else None
    slw, k, ess = _psis(logw)
    more = out.record.pop("_more", None)
    grid = rec["path"] in _GRIDS                    # a grid has its own error estimate (its halvings)
    mcse = _worst_mcse(v, slw) if np.isfinite(k) and not grid else None
    if more is not None and k <= max_k and mcse is not None:
        cap = MORE_FACTOR * logw.size
        for _ in range(MORE_ROUNDS):
            grow = 0.0
            if 0 < ess < min_ess:
                grow = 1.3 * min_ess / ess - 1.0
            if mcse["worst"] > QUANTILE_MCSE_MAX:
                grow = max(grow, 1.2 * (mcse["worst"] / QUANTILE_MCSE_MAX) ** 2 - 1.0)
            n_more = int(min(cap - logw.size, math.ceil(logw.size * grow)))
            if grow <= 0 or n_more <= 0:
                break
            v2, logw2, *known = more(n_more)
            lp2 = known[0] if known else None
            v = {name: np.concatenate([v[name], v2[name]]) for name in v}
            logw = np.concatenate([logw, logw2])
            lp = None if lp is None or lp2 is None else np.concatenate([lp, lp2])
            slw, k, ess = _psis(logw)
            mcse = _worst_mcse(v, slw) if np.isfinite(k) else None
            if mcse is None or not k <= max_k:
                break
    rec.update({"pareto_k": k, "importance_ess": ess, "n_proposals": int(logw.size)})
    if mcse is not None:                             # weighted paths only (the grid has its own estimate)
        rec["quantile_mcse_sd"] = mcse
    if not k <= max_k:
        return Outcome(False, f"the importance weights are unreliable (Pareto k {k:.2f} > {max_k})", record=rec)
    if not grid and ess < min_ess:
        return Outcome(False, f"the importance ESS {ess:.0f} < {min_ess:.0f}", record=rec)
    if more is not None and mcse is not None and mcse["worst"] > QUANTILE_MCSE_MAX:
        return Outcome(False, f"the Monte Carlo error of the {mcse['quantile']:.0%} quantile of {mcse['parameter']} "
                              f"is {mcse['worst']:.2f} sd (limit {QUANTILE_MCSE_MAX:g}): the weights leave part of "
                              "the posterior to a few draws", record=rec)
    idx = _resample(slw, n_draws, rng)
    drawn = {name: np.asarray(a)[idx] for name, a in v.items()}
    # a grid's halvings judge its distribution, not the draws the summary's quantiles come from: their Monte Carlo
    # error (the weighted paths state and judge theirs, quantile_mcse_sd, on the weights themselves)
    if grid:
        rec["draws_mcse_sd"] = err = draws_mcse(drawn, ess)
        if err.get("worst", 0.0) > QUANTILE_MCSE_MAX:
            rec["draws_warning"] = (
                f"the quantiles carry a Monte Carlo error of up to {err['worst']:.2f} sd ({err['parameter']}'s "
                f"{err['quantile']:.0%}; limit {QUANTILE_MCSE_MAX:g}): few of the deterministic path's draws carry "
                f"the weight (importance ESS {ess:.0f} of {logw.size}) - typically where a parameter piles on a bound "
                "of its prior; refit with more draws (library: max_draws=) or by emcee (method='emcee', CLI "
                "--method emcee)")
    return Outcome(True, values=drawn, record=rec, best=out.best, lp=None if lp is None else lp[idx])


class _Section:
    """The scale-marginal posterior with one coordinate held at ``value`` (what :func:`_newton` needs)."""

    def __init__(self, sm: ScaleMarginal, k: int, value: float) -> None:
        self.sm, self.k, self.value = sm, k, float(value)
        self.keep = [i for i in range(sm.ndim) if i != k]
        self.lo, self.hi = sm.lo[self.keep], sm.hi[self.keep]
        self.names = [sm.names[i] for i in self.keep]
        self.ndim = len(self.keep)

    def full(self, Z: np.ndarray) -> np.ndarray:
        Z = np.atleast_2d(Z)
        out = np.empty((Z.shape[0], self.sm.ndim))
        out[:, self.keep] = Z
        out[:, self.k] = self.value
        return out

    def evaluate(self, Z):
        return self.sm.evaluate(self.full(Z))

    def fd_steps(self, z):
        return self.sm.fd_steps(self.full(z)[0])[self.keep]


#: Nodes of the contact offset's profile (coarse over the prior range, then over where it has mass).
PROFILE_NODES = 241


#: Rounds of adaptation of the profile proposal (and of the importance sampler's), and proposals per round
#: of the profile sampler.
ADAPT_ROUNDS, ADAPT_DRAWS = 3, 800
#: Smallest importance efficiency (ESS per draw) after the adaptation for the final rounds to be drawn.
MIN_EFFICIENCY = 0.07


#: Proposals of the highest profile density (:meth:`ScaleMarginal.profile`) whose conditional modes are
#: candidates for the full posterior's mode.
PEAK_PROPOSALS = 20
#: Offsets (in the basin's Laplace sd) along each coordinate from a basin's mode, where the conditional modes are
#: candidates too.
PEAK_STENCIL = (-1.0, -0.5, -0.25, 0.25, 0.5, 1.0)


class _Rounds:
    """The rounds of adaptive multiple importance sampling (Cornuet, Marin, Mira & Robert 2012): every draw
    so far (``Z``, ``lp``), weighted against the mixture of all rounds' proposals, each in proportion to its
    draws (``lq``); the Pareto-smoothed log weights ``slw``, their ``k`` and ``ess``, and the ``history``."""

    def __init__(self, sm, rec: dict) -> None:
        self.sm, self.rec = sm, rec
        self.logqs, self.sizes, self.Zs, self.lps, self.auxs, self.history = [], [], [], [], [], []

    @property
    def n(self) -> float:
        return float(sum(self.sizes))

    def add(self, Z: np.ndarray, logq) -> tuple[np.ndarray, dict]:
        """The draws ``Z`` (n, P) of a proposal whose log density is ``logq(Z)``: evaluated, and every
        draw's weight renewed.  Returns this round's log densities (n,) and what the draws need."""
        lpz, aux = self.sm.evaluate(Z)
        self.rec["evaluations"] += Z.shape[0]
        for store, x in ((self.logqs, logq), (self.sizes, Z.shape[0]), (self.Zs, Z), (self.lps, lpz),
                         (self.auxs, aux)):
            store.append(x)
        self.Z, self.lp = np.concatenate(self.Zs), np.concatenate(self.lps)
        self.lq = log_sum_exp(np.stack([math.log(m / self.n) + q(self.Z)
                                        for q, m in zip(self.logqs, self.sizes, strict=True)]), axis=0)
        self.slw, self.k, self.ess = _psis(self.lp - self.lq)
        self.history.append({"draws": int(self.Z.shape[0]), "pareto_k": self.k, "importance_ess": self.ess})
        return lpz, aux

    def efficiency(self, logq) -> float:
        """The importance efficiency (ESS per draw) a proposal of log density ``logq(Z)`` would have, from the
        weighted draws so far: ``1 / E_p[p / q]``, p the normalised target."""
        w = np.exp(self.slw - log_sum_exp(self.slw))
        logz = log_sum_exp(self.lp - self.lq) - math.log(self.lp.size)
        with np.errstate(invalid="ignore"):
            lr = np.where(w > 0, self.lp - logz - logq(self.Z), -np.inf)
        return float(1.0 / max(np.exp(log_sum_exp(lr, b=w)), 1.0))

    def adapt(self, state, draw, logq, refit, n_prop: int, min_ess: float, max_k: float,
              tune=None) -> tuple[object, int]:
        """Rounds from the proposal ``state`` (``draw(state, n)`` its draws, ``logq(state, Z)`` its log
        density) until the Pareto-smoothed weights are reliable (k-hat <= ``max_k``) and the ESS reaches 1.2 x
        ``min_ess`` (a margin: the linear variables' weights join later).  Rounds of a third of ``n_prop``:
        a poor first proposal costs little before its refits.  Reliable but too few: once more of the same
        (its mixture weights refitted by ``tune(state)`` where given), as many as its efficiency - so far, or as
        predicted from the weighted draws (:meth:`efficiency`) - asks for.  Else ``refit(state)`` - the next
        proposal from the weighted draws so far - up to :data:`ADAPT_ROUNDS` times; then the caller says why
        (k-hat or ESS), rather than after thousands more evaluations.  Returns the last state and the number of
        refits."""
        size, adapt_left, extended, refits = max(1000, n_prop // 3), ADAPT_ROUNDS, False, 0
        while True:
            self.add(draw(state, size), lambda Z, st=state: logq(st, Z))
            k, ess, n = self.k, self.ess, self.n
            if k <= max_k and ess >= 1.2 * min_ess:
                break
            if k <= max_k and ess / n >= MIN_EFFICIENCY and not extended:
                extended = True
                eff = ess / n
                if tune is not None:            # the same proposal, its mixture weights refitted to the draws
                    state = tune(state)
                    eff = min(max(eff, 0.8 * self.efficiency(lambda Z, st=state: logq(st, Z))), 1.0)
                size = int(min(4 * n_prop, max(n_prop // (3 if tune is None else 6),
                                               math.ceil((1.3 * min_ess - ess) / eff))))
                continue
            if adapt_left == 0:
                break
            adapt_left -= 1
            refits += 1
            state = refit(state)
            size = max(1000, n_prop // 3)
        self.rec["importance_rounds"] = self.history
        self.rec["importance_refits"] = refits
        return state, refits

    def aux(self) -> dict:
        return {key: np.concatenate([a[key] for a in self.auxs]) for key in self.auxs[0]}

    def finish(self, rng: np.random.Generator) -> Outcome:
        """Every parameter drawn at the draws, with their log importance weights; the amplitudes'
        nearness to a bound recorded."""
        aux = self.aux()
        self.rec["near_bound"] = _near_bound(self.sm, aux, np.isfinite(self.lp))
        v, logw_beta = self.sm.draw(self.Z, aux, rng)
        return Outcome(True, values=(v, self.lp - self.lq + logw_beta, self.sm.full_log_density(v, aux)),
                       record=self.rec, best=(self.sm, self.Z, aux))


def _nelder_mead(sec: _Section, x0: np.ndarray, rec: dict) -> np.ndarray:
    """The best point Nelder-Mead finds from ``x0`` (where Newton's method found no negative-definite
    Hessian: a ridge the data hardly determine)."""
    from scipy.optimize import minimize

    def nlp(x):
        v = sec.evaluate(x[None, :])[0][0]
        return -v if np.isfinite(v) else 1e300

    res = minimize(nlp, x0, method="Nelder-Mead", options={"maxfev": 400, "xatol": 1e-4, "fatol": 1e-3,
                                                            "adaptive": True})
    rec["evaluations"] += int(res.nfev)
    return res.x if res.fun <= nlp(x0) else x0


def _start_covariance(sec: _Section, psi: np.ndarray) -> np.ndarray:
    """A proposal covariance for the parameters other than d0 at ``psi``: the inverse of the negative
    finite-difference Hessian with its eigenvalues floored (a direction the data hardly determine - the
    Gaussian process's length against its amplitude - gets a wide proposal, not a failure)."""
    cap = np.where(np.isfinite(sec.hi - sec.lo), (sec.hi - sec.lo) / 4.0, 1.0)
    h = np.minimum(sec.fd_steps(psi) * 30.0, cap / 10.0)
    room = np.minimum(psi - sec.lo, sec.hi - psi) / 1.01
    h = np.minimum(h, np.where(room > 0, room, h))
    _, _, H = _derivatives(sec, psi, h)
    if H is None or not np.all(np.isfinite(H)):
        return np.diag(cap**2 / 4.0)
    lam, V = np.linalg.eigh(-0.5 * (H + H.T))
    lam = np.maximum(lam, 1.0 / float(np.max(cap)) ** 2)
    cov = (V / lam) @ V.T
    sd = np.sqrt(np.diag(cov))
    shrink = np.minimum(1.0, cap / sd)
    return cov * np.outer(shrink, shrink)


def _by_profile(sm, z_best, rng, n_draws, min_ess, rec) -> Outcome:
    """Adaptive importance sampling with a proposal built for a rough contact offset: d0 from a
    piecewise-constant density on a fine grid - its profile with the other parameters at the best
    point, then mixed with the weighted draws' histogram - and the others from a multivariate t whose
    mean follows d0 linearly (mean, slope and covariance refitted to the Pareto-smoothed weighted draws
    of each round).  The final weights correct everything; their k-hat and ESS judge it."""
    rec["path"] = "profile-importance"
    k = sm.names.index("d0")
    z_best = np.array(z_best, dtype=float)
    sec = _Section(sm, k, z_best[k])
    keep = sec.keep

    def profile(d):
        rows = np.repeat(z_best[None, :], d.size, axis=0)
        rows[:, k] = d
        return sm.evaluate(rows)[0]

    lo, hi = float(sm.lo[k]), float(sm.hi[k])
    d = np.linspace(lo, hi, PROFILE_NODES)
    lp = profile(d)
    rec["evaluations"] += d.size
    if not np.any(np.isfinite(lp)):
        return Outcome(False, "the contact offset's profile has no finite density", record=rec)
    top = float(np.max(lp[np.isfinite(lp)]))
    live = np.flatnonzero(np.isfinite(lp) & (lp > top - 25.0))
    step = d[1] - d[0]
    a, b = max(lo, d[live[0]] - 2 * step), min(hi, d[live[-1]] + 2 * step)
    d = np.linspace(a, b, PROFILE_NODES)
    lp = profile(d)
    rec["evaluations"] += d.size
    edges = np.concatenate([[a], 0.5 * (d[1:] + d[:-1]), [b]])
    width = np.diff(edges)
    finite = np.isfinite(lp)
    t = np.where(finite, 0.8 * (lp - np.max(lp[finite])), -np.inf)
    prof_mass = np.exp(t) * width
    prof_mass /= prof_mass.sum()
    mass = 0.95 * prof_mass + 0.05 * width / width.sum()
    psi_mean = z_best[keep]
    if keep:
        b_sec, _, ev = _newton(sec, psi_mean)
        rec["evaluations"] += ev
        psi_mean = b_sec.mode if b_sec is not None else _nelder_mead(sec, psi_mean, rec)
        z_best[keep] = psi_mean
    cov = _start_covariance(sec, psi_mean) if keep else np.zeros((0, 0))
    rec["evaluations"] += 1 + 2 * len(keep) ** 2
    state = {"mass": mass, "mean": psi_mean, "slope": np.zeros(len(keep)), "d_ref": float(z_best[k]), "cov": cov}
    scale = 1.3

    def propose(st, n):
        cell = rng.choice(d.size, size=n, p=st["mass"] / st["mass"].sum())
        Z = np.repeat(z_best[None, :], n, axis=0)
        Z[:, k] = edges[cell] + rng.uniform(size=n) * width[cell]
        if keep:
            chol = np.linalg.cholesky(st["cov"])
            centre = st["mean"][None, :] + np.outer(Z[:, k] - st["d_ref"], st["slope"])
            g = rng.chisquare(_T_DOF, size=n) / _T_DOF
            Z[:, keep] = centre + scale * (rng.standard_normal((n, len(keep))) @ chol.T) / np.sqrt(g)[:, None]
        return Z

    def logq(st, Z):
        cell = np.clip(np.searchsorted(edges, Z[:, k], side="right") - 1, 0, d.size - 1)
        out = np.log(st["mass"][cell] / st["mass"].sum() / width[cell])
        if keep:
            chol = np.linalg.cholesky(st["cov"])
            centre = st["mean"][None, :] + np.outer(Z[:, k] - st["d_ref"], st["slope"])
            out = out + _mvt_logpdf(Z[:, keep] - centre + st["mean"], st["mean"], scale * chol, _T_DOF)
        return out

    # adaptive multiple importance sampling: each round's proposal refitted to the weighted draws so far
    rounds = _Rounds(sm, rec)

    def run_round(st, n):
        return rounds.add(propose(st, n), lambda Z, st=st: logq(st, Z))

    for r in range(ADAPT_ROUNDS):
        lpz, aux = run_round(state, ADAPT_DRAWS)
        Zall, slw, ess = rounds.Z, rounds.slw, rounds.ess
        if r == 0:
            name, z = _near_bound(sm, aux, np.isfinite(lpz))
            if name is not None and z < Z_MIN:
                rec["near_bound"] = (name, z)
                return Outcome(False, f"the conditional posterior of {name} reaches a bound of its prior "
                                      f"({_bound_distance(z)}; this path needs {Z_MIN:g} sd)", record=rec)
        if not ess >= 30:
            continue
        w = np.exp(slw)
        cell = np.clip(np.searchsorted(edges, Zall[:, k], side="right") - 1, 0, d.size - 1)
        hist = np.bincount(cell, weights=w, minlength=d.size)
        state = dict(state, mass=0.45 * prof_mass + 0.5 * hist / hist.sum() + 0.05 * width / width.sum())
        if keep:
            dd = Zall[:, k]
            d_ref = float(w @ dd)
            var_d = float(w @ (dd - d_ref) ** 2)
            mean = w @ Zall[:, keep]
            dpsi = Zall[:, keep] - mean
            slope = (w @ (dpsi * (dd - d_ref)[:, None])) / var_d if var_d > 0 else np.zeros(len(keep))
            res = dpsi - np.outer(dd - d_ref, slope)
            new = np.einsum("n,ni,nj->ij", w, res, res)
            try:
                np.linalg.cholesky(new)
                state = dict(state, mean=mean, slope=slope, d_ref=d_ref, cov=new)
            except np.linalg.LinAlgError:
                pass
    last = rounds.history[-1]
    eff = last["importance_ess"] / last["draws"]
    if not eff >= MIN_EFFICIENCY:
        # hopeless within the budget: say so now rather than after thousands more evaluations
        return Outcome(False, f"the adapted proposal's efficiency is {eff:.1%} (ESS {last['importance_ess']:.0f} of "
                              f"{last['draws']} draws), too low for {min_ess:.0f} effective draws", record=rec)
    n_final = max(3 * n_draws, int(2.5 * min_ess), int(1.3 * min_ess / eff))
    for _ in range(2):
        run_round(state, n_final)
        if rounds.ess >= 1.2 * min_ess:
            break
    rec["profile"] = {"nodes": int(d.size), "range": [float(a), float(b)], "rounds": rounds.history}
    return rounds.finish(rng)


def _refit(g: _Grid, basins: list[_Basin]) -> list[_Basin]:
    """Each basin's frame moved to the mean and covariance of its cells (the grid's own moments): the
    ratio of the posterior to the frame's normal, which the cells evaluate at their centres, is then
    flatter than with the Laplace approximation at the mode."""
    m, var = truncated_moments(g.a, g.b)
    m = m - g.z
    out = []
    for j, b in enumerate(basins):
        sel = (g.owner == j) & np.isfinite(g.logmass)
        if sel.sum() < 3:
            out.append(b)
            continue
        w = np.exp(g.logmass[sel] - log_sum_exp(g.logmass[sel]))
        L = b.chol
        mu_c = b.mode + (g.z[sel] + m[sel]) @ L.T
        mean = w @ mu_c
        d = mu_c - mean
        within = np.einsum("k,kp,ip,jp->ij", w, var[sel], L, L)
        cov = np.einsum("k,ki,kj->ij", w, d, d) + within
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            out.append(b)
            continue
        out.append(_Basin(mean, b.log_post, cov))
    return out


def _frame_change(old: list[_Basin], new: list[_Basin]) -> float:
    """How far the frames moved: the largest shift of a basin's centre in its old frame's sd, or log of the
    factor by which a sd of the new frame's normal differs from the old's."""
    worst = 0.0
    for a, b in zip(old, new, strict=True):
        Li = np.linalg.inv(a.chol)
        ratio = np.linalg.eigvalsh(Li @ b.cov @ Li.T)
        worst = max(worst, float(np.max(np.abs(Li @ (b.mode - a.mode)))), float(np.max(np.abs(0.5 * np.log(ratio)))))
    return worst


def _by_grid(sm, basins, rng, n_draws, tol, rec) -> Outcome:
    rec["path"] = "grid"
    width = 6.0
    for refits in range(1, 3):            # the frames from the grid's own moments at h = 1, again if they moved far
        g = _grid(sm, basins, 1.0, 8.0)
        rec["evaluations"] += int(g.x.shape[0])
        if not np.any(np.isfinite(g.logmass)):
            return Outcome(False, "the grid found no posterior mass", record=rec)
        basins, moved = _refit(g, basins), basins
        rec["frame_refits"] = refits
        if _frame_change(moved, basins) < REFIT_AGAIN:
            break
    prev, stopped = None, ""
    history = []
    # two dimensions: a third and a fourth halving where the radius is unmeasured (its tail against its prior's
    # bound: d0 x radius converged there at step 1/8 on half of ten curves; with the cells pruned to the mass, step
    # 1/16 costs 13000 cells, and on sim 22 - 0.015 sd at 1/8, emcee before - it reached 0.0035 sd, 0.099 sd from a
    # run of N >= 200 tau, in 1.1 s), two elsewhere (d0 x rho of AR(1) curves would not)
    steps = _STEPS[:4 if sm.ndim == 1 else 5 if sm.radius_unmeasured else 3]
    parent = None
    for i, step in enumerate(steps):
        narrower = None
        for _ in range(4):
            g = _grid(sm, basins, step, width, parent, narrower)
            rec["evaluations"] += int(g.x.shape[0]) - g.reused
            if g.edge_mass < 1e-6 or width > 20:
                break
            width *= 1.5
            narrower = g
        if not np.any(np.isfinite(g.logmass)):
            return Outcome(False, "the grid found no posterior mass", record=rec)
        q, sd = _grid_quantiles(sm, g, basins, start=prev)         # from the coarser grid's: fewer Newton passes
        if prev is not None:
            err = float(np.max(np.abs(q - prev) / np.maximum(sd, 1e-300)[:, None]))
            history.append({"step": step, "cells": int(g.x.shape[0]), "reused": g.reused, "quantile_change_sd": err,
                            "pruned_mass": g.pruned_mass})
            if err < tol:
                break
            if i == len(steps) - 2 and err > GRID_GAIN * tol:
                # only the last halving is left, and it costs 2^P times this grid's cells
                stopped = (f"the grid would not converge: halving the step to {step:g} sd moved a quantile by "
                           f"{err:.3f} sd, and the last halving would have to shrink that {err / tol:.0f}-fold to "
                           f"reach the limit ({tol:g} sd), more than the {GRID_GAIN:g}-fold a converging grid shows")
                break
        else:
            history.append({"step": step, "cells": int(g.x.shape[0]), "reused": g.reused, "quantile_change_sd": None})
        prev, parent = q, g
    rec.update({"grid": history, "grid_width_sd": width, "edge_mass": g.edge_mass,
                "quantile_error_sd": history[-1]["quantile_change_sd"]})
    if stopped:
        return Outcome(False, stopped, record=rec)
    if history[-1]["quantile_change_sd"] is None or history[-1]["quantile_change_sd"] >= tol:
        return Outcome(False, f"the grid did not converge: halving the step to {history[-1]['step']:g} sd moved a "
                              f"quantile by {history[-1]['quantile_change_sd']:.3f} sd (limit {tol:g})", record=rec)
    if g.edge_mass >= 1e-6:
        return Outcome(False, f"the posterior reaches beyond {width:g} sd of its mode (edge mass {g.edge_mass:.1e})",
                       record=rec)
    _, v, logw = _grid_draws(sm, g, basins, 4 * n_draws, rng)
    return Outcome(True, values=(v, logw), record=rec)


_mvt_logpdf = t_logpdf


def _t_mixture_draw(comps: list[tuple[float, np.ndarray, np.ndarray]], n: int, rng: np.random.Generator):
    """``n`` draws (n, P) from a mixture of multivariate t (weight, mean, Cholesky factor of the scale)."""
    w = np.array([c[0] for c in comps])
    which = rng.choice(len(comps), size=n, p=w / w.sum())
    Z = np.empty((n, comps[0][1].size))
    for j, (_, mu, chol) in enumerate(comps):
        sel = which == j
        k = int(sel.sum())
        g = rng.chisquare(_T_DOF, size=k) / _T_DOF
        Z[sel] = mu + (rng.standard_normal((k, mu.size)) @ chol.T) / np.sqrt(g)[:, None]
    return Z


def _t_mixture_logpdf(comps: list[tuple[float, np.ndarray, np.ndarray]], Z: np.ndarray) -> np.ndarray:
    w = np.array([c[0] for c in comps])
    w = w / w.sum()
    return log_sum_exp(np.stack([math.log(wj) + _mvt_logpdf(Z, mu, chol, _T_DOF)
                                 for wj, (_, mu, chol) in zip(w, comps, strict=True)]), axis=0)


def _by_importance(sm, basins, rng, n_draws, min_ess, rec, max_k: float = MAX_K) -> Outcome:
    """Adaptive multiple importance sampling (Cornuet, Marin, Mira & Robert 2012): the first proposal a
    mixture of multivariate t at the basins' Laplace approximations; while the Pareto-smoothed weights are
    unreliable or too few, a t refitted to the weighted draws so far (its covariance widened by the
    weights' own spread) joins it, and every draw is weighted against the mixture of all rounds'
    proposals.  A direction the Laplace curvature measures too narrow (the contact offset, rough on the
    scale of the data's spacing and loose on the scale of its prior) is found by the first round's
    weights and covered by the next."""
    rec["path"] = "importance"
    n_prop = max(3 * n_draws, int(2.5 * min_ess))
    logdet = np.array([np.sum(np.log(np.diag(b.chol))) for b in basins])
    logmix = np.array([b.log_post for b in basins]) + logdet
    mix = np.exp(logmix - log_sum_exp(logmix))
    scale = 1.2                                     # a little wider than the Laplace normal
    laplace = [(float(m), b.mode, scale * b.chol) for m, b in zip(mix, basins, strict=True)]
    rounds = _Rounds(sm, rec)

    def refit(_):
        w = np.exp(rounds.slw - log_sum_exp(rounds.slw))
        mean = w @ rounds.Z
        d = rounds.Z - mean
        cov = np.einsum("n,ni,nj->ij", w, d, d) / max(1.0 - float(w @ w), 1e-12)
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            chol = 2.0 * laplace[0][2]
        # the refitted t, the same twice as wide (a tail the weights so far could not show) and the first
        # round's mixture (defensive components: Hesterberg 1995)
        return [(0.7, mean, 1.5 * chol), (0.15, mean, 3.0 * chol), *[(0.15 * wj, mu, c) for wj, mu, c in laplace]]

    rounds.adapt(laplace, lambda q, n: _t_mixture_draw(q, n, rng), lambda q, Z: _t_mixture_logpdf(q, Z), refit,
                 n_prop, min_ess, max_k)
    return rounds.finish(rng)


# -- nested Laplace over a covariance length ----------------------------------------------------------
#: The nested Laplace sampler's nodes: neighbouring nodes' log masses differ by at most this many nats
#: wherever the mass is within :data:`PROFILE_DROP` nats of the best node's.  (2 saves a third of the nodes'
#: evaluations, but the modes interpolated between coarser nodes left the contact offset's tail of real-like
#: curve 3 to a few draws: its 95 % quantile's Monte Carlo error 0.22 sd.)
PROFILE_NAT_STEP = 1.0
#: Where the sweep over the profiled parameter stops: this many nats below the best node.
PROFILE_DROP = 14.0
#: The most nodes of the profiled parameter.
PROFILE_MAX_NODES = 80


def _batched_t_logpdf(X: np.ndarray, mean: np.ndarray, chol: np.ndarray, dof: float) -> np.ndarray:
    """log density (n,) of multivariate t at rows ``X`` (n, P), each with its own ``mean`` (n, P) and
    Cholesky factor ``chol`` (n, P, P)."""
    P = X.shape[1]
    d = np.linalg.solve(chol, (X - mean)[:, :, None])[:, :, 0]
    m2 = np.sum(d * d, axis=1)
    logdet = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return (gammaln(0.5 * (dof + P)) - gammaln(0.5 * dof) - 0.5 * P * math.log(dof * math.pi) - logdet
            - 0.5 * (dof + P) * np.log1p(m2 / dof))


class _Nodes:
    """The profiled parameter's nodes ``v`` (J,) with, at each, the others' conditional mode (J, P-1) and
    Laplace covariance (J, P-1, P-1), and the Laplace log mass ``lm`` (J,) of the section."""

    def __init__(self, sm, k: int, rec: dict) -> None:
        self.sm, self.k, self.rec = sm, k, rec
        self.v, self.mode, self.cov, self.lm = [], [], [], []
        self.failed, self.simplex = 0, 0
        self.flat = False            # the last node's Newton found no mode: a flat direction, as on a clean curve

    def solve(self, value: float, psi0: np.ndarray, cov0: np.ndarray | None) -> bool:
        sec = _Section(self.sm, self.k, value)
        if self.flat:
            # the neighbour's conditional had no negative-definite Hessian (on a clean curve the process'
            # amplitude ratio is flat down to its prior's floor at every length): one short try, then the simplex
            b, _, ev = _newton(sec, psi0, max_iter=SECTION_RETRY_ITER)
            self.rec["evaluations"] += ev
        else:
            b, _, ev = _newton(sec, psi0, max_iter=SECTION_MAX_ITER,
                               frame=None if cov0 is None else np.linalg.cholesky(cov0))
            self.rec["evaluations"] += ev
            if b is None and cov0 is not None:      # the neighbour's frame misled it: from the coordinate steps
                b, _, ev = _newton(sec, psi0, max_iter=SECTION_MAX_ITER)
                self.rec["evaluations"] += ev
        self.flat = b is None
        if b is None:
            # Newton's method found no negative-definite Hessian (a rough contact offset, a flat direction):
            # the simplex's mode and a covariance with its eigenvalues floored, as the profile sampler's
            psi = _nelder_mead(sec, np.asarray(psi0, dtype=float), self.rec)
            f = float(sec.evaluate(psi[None, :])[0][0])
            self.rec["evaluations"] += 1 + 2 * psi.size ** 2
            if not np.isfinite(f):
                self.failed += 1
                return False
            b = _Basin(psi, f, _start_covariance(sec, psi))
            self.simplex += 1
        _, logdet = np.linalg.slogdet(b.cov)
        self.v.append(float(value))
        self.mode.append(b.mode)
        self.cov.append(b.cov)
        self.lm.append(b.log_post + 0.5 * logdet)
        return True

    def sorted(self):
        o = np.argsort(self.v)
        return (np.asarray(self.v)[o], np.asarray(self.mode)[o], np.asarray(self.cov)[o], np.asarray(self.lm)[o])


#: Newton iterations at a node of the nested sampler, and after a node where Newton found no mode.  On real-like
#: curves 400-404 a node's Newton settled within 13 iterations (225 evaluations); one that finds no mode ran
#: all 40 (600-1000 evaluations), twice per node - on a clean curve at every node (5 of a 6.8 s fit).
SECTION_MAX_ITER, SECTION_RETRY_ITER = 20, 8
#: Contact offsets of the start's search across the prior range (:func:`_start_node`).
START_D0_NODES = 41


def _start_node(sm, k: int, z_best: np.ndarray, rec: dict) -> np.ndarray:
    """``z_best`` with coordinate ``k`` and the ratios moved to the best of a coarse grid over their boxes
    (the others held): the least-squares start puts the Gaussian process's length at two point spacings,
    where it is white noise and its amplitude trades against the white noise's - a plateau for Newton.
    Then the contact offset across its prior range at that length and ratio, and, where it moved, the grid
    again there: the start scan, at white noise, may put the contact in a basin the waves make (on real-like
    curve 404 at its prior bound, 460 nm from the posterior, whose mass the nodes then missed)."""
    ratios = [i for i, n in enumerate(sm.names) if n.endswith("_ratio")]
    axes = [np.linspace(sm.lo[k], sm.hi[k], 13)] + [np.linspace(max(sm.lo[i], -4.0), min(sm.hi[i], 4.0), 17)
                                                    for i in ratios]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 1 + len(ratios))

    def best_of(rows, z, lp0):
        lp = sm.evaluate(rows)[0]
        rec["evaluations"] += rows.shape[0]
        j = int(np.argmax(np.where(np.isfinite(lp), lp, -np.inf)))
        return (rows[j], float(lp[j])) if np.isfinite(lp[j]) and lp[j] > lp0 else (z, lp0)

    def noise_grid(z, lp0):
        rows = np.repeat(z[None, :], grid.shape[0], axis=0)
        rows[:, [k, *ratios]] = grid
        return best_of(rows, z, lp0)

    lp0 = float(sm.evaluate(z_best[None, :])[0][0])
    rec["evaluations"] += 1
    z, lp = noise_grid(z_best, lp0)
    if "d0" in sm.names:
        i = sm.names.index("d0")
        rows = np.repeat(z[None, :], START_D0_NODES, axis=0)
        rows[:, i] = np.linspace(sm.lo[i], sm.hi[i], START_D0_NODES)
        z1, lp1 = best_of(rows, z, lp)
        if z1[i] != z[i]:
            z, lp = noise_grid(z1, lp1)
    return z


def _sweep(sm, k: int, z_best: np.ndarray, rec: dict) -> _Nodes | str:
    """Nodes of coordinate ``k`` from the best start outwards to either bound of its box or until the Laplace
    log mass has fallen :data:`PROFILE_DROP` nats below the best, then refined (midpoints) until neighbours
    differ by at most :data:`PROFILE_NAT_STEP` nats where the mass is within the drop.  A node whose
    conditional mode is not found is stepped over (at most two in a row).  A string: why not."""
    lo, hi = float(sm.lo[k]), float(sm.hi[k])
    keep = [i for i in range(sm.ndim) if i != k]
    nodes = _Nodes(sm, k, rec)
    z0 = _start_node(sm, k, np.asarray(z_best, dtype=float), rec)
    c = float(np.clip(z0[k], lo, hi))
    if not nodes.solve(c, z0[keep], None):
        return f"no conditional mode at {sm.names[k]} = {c:.3g}"
    h = (hi - lo) / 24.0
    for direction in (1.0, -1.0):
        prev, here, misses = 0, c, 0
        while len(nodes.v) < PROFILE_MAX_NODES:
            if here >= hi if direction > 0 else here <= lo:
                break
            here = float(np.clip(here + direction * h, lo, hi))
            if not nodes.solve(here, nodes.mode[prev], nodes.cov[prev]):
                misses += 1
                if misses > 2:
                    break
                continue
            prev, misses = len(nodes.v) - 1, 0
            if nodes.lm[-1] < max(nodes.lm) - PROFILE_DROP:
                break
    for _ in range(6):                                     # refine: midpoints where neighbours differ too much
        v, mode, cov, lm = nodes.sorted()
        top = float(np.max(lm))
        live = np.maximum(lm[1:], lm[:-1]) > top - PROFILE_DROP
        gap = np.flatnonzero(live & (np.abs(np.diff(lm)) > PROFILE_NAT_STEP) & (np.diff(v) > 1e-3 * h))
        if gap.size == 0 or len(nodes.v) + gap.size > PROFILE_MAX_NODES:
            break
        for g in gap:
            start = g if lm[g] >= lm[g + 1] else g + 1
            nodes.solve(0.5 * (v[g] + v[g + 1]), 0.5 * (mode[g] + mode[g + 1]), cov[start])
    return nodes


#: Nodes of the contact offset's conditional profile in the nested Laplace sampler (over its prior range),
#: the most length nodes it is computed at, and the share of the proposal drawn from it at first (then refitted
#: to the draws).  6 nodes, not 12: the same efficiency on real-like curves 400-404, 2400 fewer evaluations.
D0_PROFILE_NODES, D0_PROFILED_AT, D0_PROFILE_SHARE = 81, 6, 0.2
#: The smallest share of the contact offset's profile in the proposal once refitted to the draws.
D0_PROFILE_SHARE_MIN = 0.1
#: The share of the nested sampler's conditional drawn three times as wide (a defensive component).
WIDE_SHARE = 0.2
#: The nodes within this many nats of the best whose amplitudes' distance from their prior bounds decides whether
#: one enters by quadrature (:data:`~bayes_ves.inference.marginal.Z_MIN`): a hundredth of the peak's mass.
NODE_BULK_NATS = 4.6
#: Offsets of the Gaussian process's log10 amplitude ratio (in its conditional sd at the node) tried at each
#: d0 of the contact offset's profile, and the gain (nats) an offset must bring to be taken: a contact away
#: from the peak is explained by a larger process, whose amplitude moves with it.
RATIO_OFFSETS, RATIO_GAIN = (0.0, 1.5, 4.0), 0.5


def _by_nested(sm, z_best, rng, n_draws, min_ess, rec, max_k: float = MAX_K) -> Outcome:
    """Nested Laplace importance sampling over the noise model's profiled parameter (the Gaussian process's
    length, :attr:`~bayes_ves.noise.base.NoiseModel.profiled`), as INLA integrates over its hyperparameters
    (Rue, Martino & Chopin 2009).

    Nodes of the length across its prior range, at each the others' conditional mode and Laplace covariance
    (Newton, warm-started from the neighbour), and at some of them the contact offset's conditional profile
    over its whole prior range (with a Gaussian process the contact can have a plateau there, several nats
    below its peak but a hundred times wider, that no Laplace approximation sees).  The proposal draws the
    length from the nodes' Laplace masses (log-linear between nodes); the others from a multivariate t at the
    mode interpolated between the nodes, a share of it three times as wide, and a share with d0 from the
    nearest profile - a ridge that bends, or runs into the length's bound, is followed node by node.
    Adaptive: the masses mixed with the weighted draws' histogram and the t widened by their spread while
    the Pareto-smoothed weights are unreliable or too few.  The final weights correct everything."""
    rec["path"] = "nested-laplace"
    k = sm.names.index(f"log10_{sm.nm.profiled}")
    keep = [i for i in range(sm.ndim) if i != k]
    nodes = _sweep(sm, k, np.asarray(z_best, dtype=float), rec)
    if isinstance(nodes, str):
        return Outcome(False, nodes, record=rec)
    v, mode, cov, lm = nodes.sorted()
    rec["nested"] = {"parameter": sm.names[k], "nodes": int(v.size), "failed_nodes": nodes.failed,
                     "simplex_nodes": nodes.simplex,
                     "range": [float(v[0]), float(v[-1])]}
    if v.size < 3:
        return Outcome(False, f"{v.size} nodes of {sm.names[k]} (the others' conditional modes failed)", record=rec)
    lo, hi = float(sm.lo[k]), float(sm.hi[k])
    top = float(np.max(lm))
    if (v[0] > lo and lm[0] > top - PROFILE_DROP) or (v[-1] < hi and lm[-1] > top - PROFILE_DROP):
        return Outcome(False, f"the nodes of {sm.names[k]} stop with mass left beyond them "
                              f"({nodes.failed} conditional modes not found)", record=rec)
    if sm.exact_k is None:
        # an amplitude near a bound at the nodes that carry the mass: its importance weights would be uneven
        # (real-like curves 402 and 406: the quantiles' error missed its limit after 12000 draws); its prior
        # enters exactly instead, before the profiles and the draws are spent (posterior() runs it so)
        rows = np.empty((v.size, sm.ndim))
        rows[:, k], rows[:, keep] = v, mode
        lpn, auxn = sm.evaluate(rows)
        rec["evaluations"] += v.size
        name, z = _near_bound(sm, auxn, (lm > top - NODE_BULK_NATS) & np.isfinite(lpn))
        # only a prior above zero can enter by quadrature (posterior() reruns only those)
        if name is not None and z < Z_MIN and sm.priors[sm.linear.index(name)].lo > 0:
            rec["near_bound"] = (name, z)
            return Outcome(False, f"the conditional mean of {name} comes within {z:.1f} sd of a bound of its prior "
                                  f"at the nodes of {sm.names[k]}", record=rec)
    width = np.diff(v)
    chol = np.linalg.cholesky(cov)
    n_prop = max(3 * n_draws, int(2.5 * min_ess))
    P1 = len(keep)
    # the contact offset's conditional profile at up to D0_PROFILED_AT nodes with mass
    i0 = keep.index(sm.names.index("d0")) if "d0" in sm.names else None
    rest = [i for i in range(P1) if i != i0]
    if i0 is not None:
        d_lo, d_hi = float(sm.lo[keep[i0]]), float(sm.hi[keep[i0]])
        d_edges = np.linspace(d_lo, d_hi, D0_PROFILE_NODES + 1)
        d_mid = 0.5 * (d_edges[1:] + d_edges[:-1])
        live = np.flatnonzero(lm > top - PROFILE_DROP)
        at = np.unique(live[np.round(np.linspace(0, live.size - 1, min(D0_PROFILED_AT, live.size))).astype(int)])
        prof = np.empty((at.size, D0_PROFILE_NODES))
        roff = np.zeros((at.size, D0_PROFILE_NODES))
        ir = keep.index(sm.names.index(f"log10_{sm.nm.ratios[0]}_ratio"))
        offs = np.asarray(RATIO_OFFSETS)
        for r, j in enumerate(at):
            rows = np.empty((D0_PROFILE_NODES, sm.ndim))
            rows[:, k] = v[j]
            rows[:, keep] = mode[j]
            rows[:, keep[i0]] = d_mid
            shift = offs * math.sqrt(cov[j][ir, ir])
            R = np.repeat(rows[None], offs.size, axis=0)
            R[:, :, keep[ir]] += shift[:, None]
            lps = sm.evaluate(R.reshape(-1, sm.ndim))[0].reshape(offs.size, -1)
            rec["evaluations"] += lps.size
            lps = np.where(np.isfinite(lps), lps, -np.inf)
            at0 = lps[int(np.flatnonzero(offs == 0.0)[0])]
            b = np.argmax(lps, axis=0)
            lp = lps[b, np.arange(lps.shape[1])]
            better = lp > at0 + RATIO_GAIN                  # a shift only where it gains: not the roughness
            lp = np.where(better, lp, at0)
            roff[r] = np.where(better, shift[b], 0.0)
            if not np.any(np.isfinite(lp)):
                return Outcome(False, f"the contact offset's profile at {sm.names[k]} = {v[j]:.3g} has no finite "
                                      "density", record=rec)
            t = np.where(np.isfinite(lp), 0.8 * (lp - np.max(lp[np.isfinite(lp)])), -np.inf)
            p = np.exp(t)
            prof[r] = 0.95 * p / p.sum() + 0.05 / D0_PROFILE_NODES
        d_width = d_edges[1] - d_edges[0]
        rec["nested"]["d0_profiles"] = int(at.size)
    share = D0_PROFILE_SHARE if i0 is not None else 0.0
    # floored: a node hundreds of nats down beside one near the top would make a cell's mass 0 x inf
    st = {"lm": np.maximum(0.85 * (lm - top), -600.0), "scale": np.full(P1, 1.2), "mix": 0.05, "share": share}

    def cells(st):
        a, b = st["lm"][:-1], st["lm"][1:]
        s = (b - a) / width
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            pieces = np.where(np.abs(s * width) > 1e-9, np.exp(a) * np.expm1(s * width) / s, np.exp(a) * width)
        return s, pieces

    def length_logpdf(st, x):
        s, pieces = cells(st)
        j = np.clip(np.searchsorted(v, x, side="right") - 1, 0, v.size - 2)
        dens = (1 - st["mix"]) * np.exp(st["lm"][:-1][j] + s[j] * (x - v[j])) / pieces.sum() + st["mix"] / width.sum()
        return np.log(dens)

    def frame(st, x):
        j = np.clip(np.searchsorted(v, x, side="right") - 1, 0, v.size - 2)
        f = np.clip((x - v[j]) / width[j], 0.0, 1.0)
        centre = mode[j] + f[:, None] * (mode[j + 1] - mode[j])
        near = np.where(f < 0.5, j, j + 1)
        return centre, st["scale"][None, :, None] * chol[near]

    def profile_row(x):
        return np.abs(v[at][None, :] - x[:, None]).argmin(axis=1)

    def propose(st, n):
        s, pieces = cells(st)
        mass = (1 - st["mix"]) * pieces / pieces.sum() + st["mix"] * width / width.sum()
        j = rng.choice(width.size, size=n, p=mass / mass.sum())
        u = rng.uniform(size=n)
        uni = rng.uniform(size=n) < st["mix"] * (width[j] / width.sum()) / mass[j]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            t_exp = np.where(np.abs(s[j] * width[j]) > 1e-9, np.log1p(u * np.expm1(s[j] * width[j])) / s[j],
                             u * width[j])
        x = v[j] + np.clip(np.where(uni, u * width[j], t_exp), 0.0, width[j])
        centre, L = frame(st, x)
        g = rng.chisquare(_T_DOF, size=n) / _T_DOF
        wide = np.where(rng.uniform(size=n) < WIDE_SHARE, 3.0, 1.0)
        Z = np.empty((n, sm.ndim))
        Z[:, k] = x
        Z[:, keep] = centre + wide[:, None] * np.einsum("nij,nj->ni", L, rng.standard_normal((n, P1))) \
            / np.sqrt(g)[:, None]
        if st["share"] > 0:
            from_prof = np.flatnonzero(rng.uniform(size=n) < st["share"])
            row = profile_row(x[from_prof])
            c = (prof[row].cumsum(axis=1) < rng.uniform(size=(from_prof.size, 1))).sum(axis=1)
            c = np.minimum(c, D0_PROFILE_NODES - 1)
            Z[from_prof, keep[i0]] = d_edges[c] + rng.uniform(size=from_prof.size) * d_width
            Z[from_prof, keep[ir]] += roff[row, c]
        return Z

    def parts(st, Z):
        """log q of the length, of the others given it by the t pair, and by the profile (None without)."""
        x = Z[:, k]
        centre, L = frame(st, x)
        X = Z[:, keep]
        cond = np.logaddexp(math.log1p(-WIDE_SHARE) + _batched_t_logpdf(X, centre, L, _T_DOF),
                            math.log(WIDE_SHARE) + _batched_t_logpdf(X, centre, 3.0 * L, _T_DOF))
        if st["share"] == 0:
            return length_logpdf(st, x), cond, None
        LL = np.einsum("nij,nkj->nik", L, L)[:, rest][:, :, rest]
        Lr = np.linalg.cholesky(LL)
        c = np.clip(np.searchsorted(d_edges, X[:, i0], side="right") - 1, 0, D0_PROFILE_NODES - 1)
        row = profile_row(x)
        cen = centre.copy()
        cen[:, ir] += roff[row, c]
        marg = np.logaddexp(math.log1p(-WIDE_SHARE) + _batched_t_logpdf(X[:, rest], cen[:, rest], Lr, _T_DOF),
                            math.log(WIDE_SHARE) + _batched_t_logpdf(X[:, rest], cen[:, rest], 3.0 * Lr, _T_DOF))
        inside = (X[:, i0] >= d_lo) & (X[:, i0] <= d_hi)
        with np.errstate(divide="ignore"):
            pd = np.where(inside, np.log(prof[row, c] / d_width), -np.inf)
        return length_logpdf(st, x), cond, pd + marg

    def logq(st, Z):
        lx, cond, by_prof = parts(st, Z)
        if by_prof is not None:
            cond = np.logaddexp(math.log1p(-st["share"]) + cond, math.log(st["share"]) + by_prof)
        return lx + cond

    rounds = _Rounds(sm, rec)

    def refit(st):
        w = np.exp(rounds.slw - log_sum_exp(rounds.slw))
        Zall = rounds.Z
        j = np.clip(np.searchsorted(v, Zall[:, k], side="right") - 1, 0, v.size - 2)
        hist = np.bincount(j, weights=w, minlength=width.size)
        base = np.exp(st["lm"] - np.max(st["lm"]))
        node_mass = 0.5 * (base / base.sum())
        node_mass[:-1] += 0.25 * hist / max(hist.sum(), 1e-300)
        node_mass[1:] += 0.25 * hist / max(hist.sum(), 1e-300)
        centre, L = frame(st, Zall[:, k])
        r = np.linalg.solve(L, (Zall[:, keep] - centre)[:, :, None])[:, :, 0]
        spread = np.sqrt(np.maximum(w @ (r * r), 1e-6))
        return tune({"lm": np.log(np.maximum(node_mass, 1e-300)),
                     "scale": st["scale"] * np.clip(1.3 * spread, 0.8, 3.0), "mix": 0.1, "share": st["share"]})

    def tune(st):
        """The profile's share refitted to the weighted draws so far (the D-kernel update of population Monte
        Carlo, Douc, Guillin, Marin & Robert 2007): its responsibility for the posterior mass, within
        [:data:`D0_PROFILE_SHARE_MIN`, 1 - that]."""
        if st["share"] == 0:
            return st
        _, cond, by_prof = parts(st, rounds.Z)
        a, b = math.log1p(-st["share"]) + cond, math.log(st["share"]) + by_prof
        with np.errstate(invalid="ignore"):
            resp = np.where(np.isfinite(b), np.exp(b - np.logaddexp(a, b)), 0.0)
        w = np.exp(rounds.slw - log_sum_exp(rounds.slw))
        return {**st, "share": float(np.clip(w @ resp, D0_PROFILE_SHARE_MIN, 1.0 - D0_PROFILE_SHARE_MIN))}

    st, _ = rounds.adapt(st, propose, logq, refit, n_prop, min_ess, max_k, tune=tune)
    rec["nested"]["profile_share"] = st["share"]

    def more(n):
        # asked for by the quantiles' Monte Carlo error, which sits in the tails: from the proposal refitted to
        # the weighted draws (its scales set by their spread, widened where it reaches beyond them; on real-like
        # curves 3 and 406 a quarter of the draws the same proposal needed, and a fifth less error against long
        # emcee runs on four curves)
        refitted = refit(st)
        Z = propose(refitted, n)
        lpz, aux = sm.evaluate(Z)
        rec["evaluations"] += n
        vals, logw_beta = sm.draw(Z, aux, rng)
        return vals, lpz - logq(refitted, Z) + logw_beta, sm.full_log_density(vals, aux)

    out = rounds.finish(rng)
    rec["_more"] = more
    return out
