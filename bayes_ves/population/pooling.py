"""Hierarchical pooling of vesicles into groups, and group comparison.

Model: per group g, ``(log10 T0_j, log10 K_A_j) ~ Normal(mu_g, Sigma_g)`` with
``Sigma_g = diag(tau_T^2, tau_K^2)`` (``correlated=True`` adds a correlation
``rho_g``).

Hyperpriors (documented defaults):

* ``mu_g``: uniform over the union of the vesicles' interim prior supports in
  log10, from the lowest lower bound to the highest upper bound (for the default
  priors, T0 in [-6, -1], K_A in [-3, 1]); a side no interim prior bounds (a
  normal prior) is closed at the default prior's bound or 1 dex beyond the
  outermost draw, whichever is further out;
* ``tau``: half-normal with scale 1 dex, sampled as log10 tau in [-3, 1];
* ``rho``: uniform on (-1, 1).

Two-stage method (default; Hogg, Myers & Bovy 2010, ApJ 725, 2166): each
vesicle's posterior draws ``theta_jk`` were made under a known interim prior
``p0``; the population likelihood is

    L(alpha) = prod_j (1/K) sum_k p(theta_jk | alpha) / p0(theta_jk),

evaluated for many hyperparameter rows at once (a fused numba kernel,
:mod:`bayes_ves.population._pool_kernel`, when numba is installed).  Each vesicle's term integrates
over its own interim support only: the population density is not renormalised
to it, which is right when the data confine the vesicle inside its prior (a
posterior piled on a prior bound is flagged, see ``exclude_unreliable``).
Vesicles fitted under different priors (an informative K_A prior for one, the
defaults for the others) pool: the reweighting divides each one's draws by its
own prior.  The effective number of draws
behind each vesicle's term, ``(sum w)^2 / sum w^2`` with
``w = p(theta_jk | alpha) / p0``, is reported (at the posterior median
hyperparameters) and a warning names vesicles below ``min_ess``: their term
then rests on a few draws (a population much narrower than the vesicle's own
posterior).

How the two-stage hyperposterior (4 to 10 dimensions: mu and log10 tau per group
and parameter, rho with ``correlated=True``) is sampled, and which rule judges it
(``pool(..., sampler="auto")``, the default):

* **importance sampling** (deterministic given the seed): the mode (L-BFGS-B), the
  Laplace covariance there (central-difference Hessian), and rounds of n/2, n, 2n,
  4n draws (``importance_draws`` n, 8000 by default) from a multivariate t (3
  degrees of freedom; each rho as atanh(rho), each group mean non-centred on its
  conditional normal approximation given the spread, so that a small group whose
  spread is below its vesicles' errors is no funnel), the first at the Laplace
  approximation with its scale x 1.5, each next at the previous round's weighted
  mean and covariance (scale x 1.2).  The weights are Pareto-smoothed (PSIS,
  ``arviz_stats``).  **The rule**: the first round whose Pareto k-hat is <= 0.7
  and whose importance ESS (of the smoothed weights) is >= 1000 is the answer;
  its draws are resampled to equal weights (systematic resampling), which feed
  everything reported (means, spreads, differences and P(> 0), shrunken
  per-vesicle values, effective draws per vesicle, the predictive);
* **emcee**, when no round passes (or no interior mode with a negative-definite
  Hessian exists), or with ``sampler="emcee"``: the engine's rule
  (:mod:`bayes_ves.inference.engine`: N >= 50 tau with tau stable, ensemble ESS >= 400)
  with a rule for the ensemble in place of the per-walker R-hat: the **nested
  R-hat** (Margossian et al. 2024) over 4 superchains of walkers <= 1.01, and the
  per-walker R-hat <= 1.1 only as a screen for a stray walker.  emcee's walkers
  are not independent chains, and asking each of 32+ short walkers for R-hat
  <= 1.01 made the run last ~2.5 times the 50 tau the other criteria need.

``PoolResult.diagnostics`` (and ``datatree.attrs["diagnostics"]``) records the
path ("method": "importance" or "emcee"), "fallback_reason", "pareto_k",
"importance_ess", "n_draws", the rounds, "sampling_time_s" and "wall_time_s";
``format()`` prints a line saying which path ran and, for a fallback, why.

Joint method (``method="joint"``, small studies, up to about 6 vesicles): all
vesicle parameters and the hyperparameters in one emcee run, with T0 and K_A
non-centred (``log10 T0_j = mu + tau z_j``), each vesicle's inside its own
interim support.

The same fit given twice (under two names: identical draws) is pooled once,
with a warning naming both; two different fits of the same curve are refused
(see ``duplicates``).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bayes_ves import compiled
from bayes_ves.errors import BadValueError, BayesVesError, BayesVesWarning, ComputationError, NumericalError
from bayes_ves.inference import engine
from bayes_ves.inference._finite_differences import derivatives, stencil
from bayes_ves.inference.importance import psis_ess, t_draws, t_logpdf
from bayes_ves.inference.logsum import log_sum_exp
from bayes_ves.models import DEFAULT_MODEL
from bayes_ves.population import _pool_kernel
from bayes_ves.population.groups import short_list
from bayes_ves.population.hierarchy import LOG10_TAU_BOUNDS, TAU_SCALE_DEX, Layout, hyper_log_prior, log_normal2
from bayes_ves.priors.collection import Prior
from bayes_ves.priors.parameters import PARAMETERS, PriorContext

__all__ = ["DUPLICATES", "IMPORTANCE_DRAWS", "MIN_IMPORTANCE_ESS", "PARETO_K_MAX", "SAMPLERS", "TAU_SCALE_DEX",
           "ImportanceError", "PoolResult", "PoolingWarning", "VesiclePosterior", "issue_text", "load_pool", "pool"]

_PARS = ("T0", "K_A")


#: Values of ``duplicates`` in :func:`pool`.
DUPLICATES = ("keep-one", "refuse", "pool")

#: Samplers of the two-stage hyperposterior (``pool(..., sampler=...)``).
SAMPLERS = ("auto", "emcee")
#: Draws of the importance sampler (and equal-weight draws it returns).
IMPORTANCE_DRAWS = 8000
#: The importance sampler's answer is used when its Pareto k-hat is at most this ...
PARETO_K_MAX = 0.7
#: ... and its importance ESS (of the Pareto-smoothed weights) at least this; else emcee.
MIN_IMPORTANCE_ESS = 1000.0
#: The emcee path's ensemble rule: nested R-hat over this many superchains of walkers ...
N_SUPERCHAINS = 4
#: ... at most this ...
NESTED_RHAT_MAX = 1.01
#: ... and the per-walker R-hat, a screen for a stray walker, at most this.
WALKER_RHAT_MAX = 1.1
#: Degrees of freedom of the multivariate-t proposals.
_T_DF = 3.0
#: Importance rounds at most (of n/2, n, 2n, 4n draws for ``importance_draws`` n).
_ROUNDS = 4
#: Scale factors of the first (Laplace) proposal and of the adapted ones: the hyperposterior of a
#: small group is wider than its Laplace approximation (its spreads' lower tails are long).
_INFLATE = (1.5, 1.2)
#: log10 tau and atanh(rho) limits of the optimizer (inside the hyperprior's support).
_Z_MAX = 5.0
#: Limits of the optimizer for a group mean in its non-centred coordinate (sd of its conditional normal
#: approximation from the vesicles' means; the hyperprior's own range applies in the density).
_Z_MU_MAX = 50.0


class PoolingWarning(BayesVesWarning):
    """Few effective draws behind a vesicle's term, unreliable or duplicated vesicles, or a sampler
    diagnostic."""


def issue_text(parameter: str, flag: str) -> str:
    """A fit's flag on T0 or K_A (``FitResult.flags``) in words, for the pooling screen.

    Parameters
    ----------
    parameter : str
        "T0" or "K_A".
    flag : str
        "on_bound", "not_identified", or "conditional:<names>" (the parameter is determined only
        given ``<names>``, ``+``-joined, which the data do not determine, e.g. the radius on its
        prior bound).

    Returns
    -------
    str
        E.g. "K_A not identified", "T0 conditional on radius (not determined)",
        "K_A conditional on radius and d0 (not determined)".
    """
    if flag.startswith("conditional"):
        names = [n.strip() for n in flag.partition(":")[2].split("+") if n.strip()] or ["another parameter"]
        others = names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"
        return f"{parameter} conditional on {others} (not determined)"
    return f"{parameter} {flag.replace('_', ' ')}"


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass
class VesiclePosterior:
    """One vesicle's posterior draws of (log10 T0, log10 K_A) and its interim prior.

    Attributes
    ----------
    name : str
    samples : ndarray, shape (K, 2)
        Draws of log10 T0 and log10 K_A (T0, K_A in N/m).
    interim : tuple of Prior
        The priors of T0 and K_A (physical variables) the draws were made under.
    issues : tuple of str
        Why its fit may be unreliable: not converged, T0 or K_A on a prior bound, not
        identified, or conditional on a parameter the data do not determine
        (:mod:`bayes_ves.results.identify`); empty when none.
    input_id : str
        Fingerprint of the fitted curve (its depth and force arrays; "" when unknown): two
        results of one curve are one vesicle.
    result : FitResult, optional
        The fit the draws come from (the joint method needs it).
    draws_id : str
        Fingerprint of ``samples`` (set on creation): identical draws are the same fit.
    """

    name: str
    samples: np.ndarray
    interim: tuple
    issues: tuple = ()
    input_id: str = ""
    result: object = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        self.samples = np.asarray(self.samples, dtype=float)
        if self.samples.ndim != 2 or self.samples.shape[1] != 2 or self.samples.shape[0] < 50:
            raise BadValueError(f"{self.name}: samples must have shape (K >= 50, 2), got {self.samples.shape}")
        if not np.all(np.isfinite(self.samples)):
            raise BadValueError(f"{self.name}: non-finite posterior draws")
        for p, par in zip(self.interim, _PARS, strict=True):
            if not isinstance(p, Prior) or p.fixed:
                raise BadValueError(f"{self.name}: {par} has no interim prior (it was held fixed): pooling needs "
                                    "the prior each vesicle's draws were made under")
        self.log_p0 = sum(p.logpdf_log10(self.samples[:, i]) for i, p in enumerate(self.interim))
        if not np.all(np.isfinite(self.log_p0)):
            bad = [f"{par} prior {p!r}" for i, (p, par) in enumerate(zip(self.interim, _PARS, strict=True))
                   if not np.all(np.isfinite(p.logpdf_log10(self.samples[:, i])))]
            raise BadValueError(f"{self.name}: some draws lie outside their interim prior ({', '.join(bad)}): "
                                "pooling needs the prior each vesicle's draws were made under; give the priors "
                                "of its fit")
        self.draws_id = _digest(self.samples)

    @classmethod
    def from_result(cls, result, name: str | None = None) -> VesiclePosterior:
        """From a :class:`~bayes_ves.results.result.FitResult` (its recorded priors are the interim prior)."""
        pri = result.priors
        model = result.settings.get("model", DEFAULT_MODEL)
        draws = result.draws()
        for par in _PARS:
            if par not in draws:
                raise BadValueError(f"{name or result!r}: pooling compares T0 and K_A of tension-model fits; this fit "
                                    f"(model={model!r}) has no posterior of {par} (it was not sampled)")
        samples = np.column_stack([np.log10(result.samples(p)) for p in _PARS])
        issues = [] if result.diagnostics.get("converged", True) else ["fit not converged"]
        issues += [issue_text(k, str(v)) for k, v in result.flags.items() if k in _PARS]
        try:
            curve = result.curve
            input_id = _digest(curve.depth, curve.force)
        except (BayesVesError, KeyError):       # a stored curve that cannot be rebuilt: no fingerprint
            input_id = ""
        return cls(name or result.settings.get("source", "vesicle"), samples, (pri.T0, pri.K_A), tuple(issues),
                   input_id=input_id, result=result)

    def support(self) -> np.ndarray:
        """Interim support in log10, shape (2, 2): rows T0, K_A; columns lo, hi (``-inf`` / ``inf`` where
        the prior leaves a side open, e.g. a normal prior in N/m)."""
        out = np.empty((2, 2))
        for i, p in enumerate(self.interim):
            lo, hi = float(p.lo), float(p.hi)
            out[i, 0] = math.log10(lo) if lo > 0 else -math.inf
            out[i, 1] = math.log10(hi) if 0 < hi < math.inf else math.inf
        return out


def _quadratic_coefficients(mu, tau, rho):
    """Coefficients (W, 6) of log N(s; mu, Sigma) as a polynomial in (s0², s1², s0 s1, s0, s1, 1)."""
    t0, t1 = tau[:, 0], tau[:, 1]
    m0, m1 = mu[:, 0], mu[:, 1]
    k = -0.5 / (1.0 - rho**2)
    c01 = rho / (t0 * t1)
    return np.column_stack([
        k / t0**2, k / t1**2, -2.0 * k * c01,
        k * (-2.0 * m0 / t0**2 + 2.0 * m1 * c01), k * (-2.0 * m1 / t1**2 + 2.0 * m0 * c01),
        k * (m0**2 / t0**2 + m1**2 / t1**2 - 2.0 * m0 * m1 * c01)
        - np.log(2.0 * math.pi * t0 * t1 * np.sqrt(1.0 - rho**2)),
    ])


class _GroupDraws:
    """All draws of one group's vesicles as polynomial features, for one matrix product per call.

    Draws are centred on the group's mean first (the expansion of the quadratic
    form then loses no digits).
    """

    def __init__(self, members):
        self.centre = np.mean([m.samples.mean(axis=0) for m in members], axis=0)
        self.K = np.array([m.samples.shape[0] for m in members])
        s = np.concatenate([m.samples for m in members]) - self.centre
        self.features = np.column_stack([s[:, 0] ** 2, s[:, 1] ** 2, s[:, 0] * s[:, 1], s[:, 0], s[:, 1],
                                         np.ones(s.shape[0])])                     # (sum K, 6)
        self.log_p0 = np.concatenate([m.log_p0 for m in members])
        self.bounds = np.concatenate([[0], np.cumsum(self.K)]).astype(np.int64)
        self.s0, self.s1 = np.ascontiguousarray(s[:, 0]), np.ascontiguousarray(s[:, 1])

    def log_terms(self, mu, tau, rho):
        """log (1/K_j) sum_k N(theta_jk | alpha) / p0(theta_jk) per walker and vesicle: (W, M).

        The fused kernel (:mod:`bayes_ves.population._pool_kernel`) when numba is installed, else numpy
        (:meth:`log_terms_numpy`)."""
        if not compiled.enabled():
            return self.log_terms_numpy(mu, tau, rho)
        coef = np.ascontiguousarray(_quadratic_coefficients(mu - self.centre, tau, rho))
        out = np.empty((coef.shape[0], self.K.size))
        big = coef.shape[0] * self.s0.size >= _pool_kernel.PARALLEL_MIN_WORK
        (_pool_kernel.log_terms_parallel if big else _pool_kernel.log_terms)(coef, self.s0, self.s1, self.log_p0,
                                                                              self.bounds, out)
        return out

    def log_terms_numpy(self, mu, tau, rho):
        """:meth:`log_terms` in numpy (the reference of the fused kernel)."""
        q = _quadratic_coefficients(mu - self.centre, tau, rho) @ self.features.T - self.log_p0   # (W, sum K)
        if np.all(self.K == self.K[0]):                    # the usual case: one reshape, no loop
            blk = q.reshape(q.shape[0], self.K.size, self.K[0])
            top = blk.max(axis=2)
            return top + np.log(np.exp(blk - top[:, :, None]).sum(axis=2)) - math.log(self.K[0])
        out = np.empty((q.shape[0], self.K.size))
        for j, (a, b) in enumerate(zip(self.bounds[:-1], self.bounds[1:], strict=True)):
            blk = q[:, a:b]
            top = blk.max(axis=1)
            out[:, j] = top + np.log(np.exp(blk - top[:, None]).sum(axis=1)) - math.log(b - a)
        return out


def _two_stage_log_prob(layout, members, member_group, bounds):
    draws = [_GroupDraws([m for m, g in zip(members, member_group, strict=True) if g == gi])
             for gi in range(len(layout.groups))]

    def log_prob(alpha):
        alpha = np.atleast_2d(alpha)
        lp = hyper_log_prior(layout, alpha, bounds)
        ok = np.isfinite(lp)
        if not np.any(ok):
            return lp
        a = alpha[ok]
        total = np.zeros(a.shape[0])
        for gi, gd in enumerate(draws):
            total += gd.log_terms(*layout.split(a, gi)).sum(axis=1)
        lp[ok] += total
        if np.isnan(lp).any():
            raise NumericalError("pooled log-probability is NaN; this is a bug")
        return lp

    return log_prob


@dataclass
class PoolResult:
    """The pooled inference.

    Attributes
    ----------
    datatree : xarray.DataTree
        arviz data: posterior of the hyperparameters (log10 units) and derived
        group quantities; root attributes hold the table, members and settings.
    groups : list of str
    table : pandas.DataFrame
        Group means and spreads, in log10 and N/m, with 90 % intervals.
    comparison : pandas.DataFrame
        Differences between groups (second minus first, ...): log10 difference,
        90 % interval, P(difference > 0), ratio of group medians.
    vesicles : pandas.DataFrame
        Per vesicle: own and shrunken estimates (median, 5 %, 95 %) of T0 and
        K_A [N/m], and the effective number of draws behind its term.
    predictive : pandas.DataFrame
        Per group: median and 90 % interval for a new vesicle [N/m].
    warnings : list of str
    diagnostics : dict
        How the hyperposterior was sampled (also in ``datatree.attrs["diagnostics"]``, JSON):
        "method" ("importance" or "emcee"), "fallback_reason" (why importance sampling was not
        used; None when it was, or when emcee was asked for), "pareto_k", "importance_ess" and
        "n_draws" of the importance sampler (None when it did not run), "sampling_time_s" and
        "wall_time_s"; for emcee the engine's numbers (steps, tau, R-hat, nested R-hat, ...).
    """

    datatree: object
    groups: list
    table: pd.DataFrame
    comparison: pd.DataFrame
    vesicles: pd.DataFrame
    predictive: pd.DataFrame
    warnings: list
    diagnostics: dict = field(default_factory=dict)

    def sampler_text(self) -> str:
        """One line: which path sampled the hyperposterior, its diagnostics, and why (a fallback)."""
        d = self.diagnostics
        t = d.get("wall_time_s")
        took = f", {t:.1f} s" if t is not None else ""
        if d.get("method") == "importance":
            return (f"hyperposterior: importance sampling, Pareto k-hat {d['pareto_k']:.2f} (<= {PARETO_K_MAX}), "
                    f"ESS {d['importance_ess']:.0f} of {d['n_draws']} draws (>= {MIN_IMPORTANCE_ESS:.0f}){took}")
        rhat = d.get("nested_rhat")
        line = (f"hyperposterior: emcee, {d.get('n_steps', 0)} steps x {d.get('n_walkers', '?')} walkers"
                + (f", nested R-hat {rhat:.3f}" if rhat is not None else "")
                + ("" if d.get("converged", True) else ", not converged") + took)
        if d.get("fallback_reason"):
            line += f"; fell back from {d['fallback_reason']}"
        return line

    def format(self) -> str:
        """Printed summary: group table, comparison, predictive, per-vesicle shrinkage."""
        out = ["population per group (log10 of N/m; medians in N/m)"]
        for g, r in self.table.iterrows():
            out.append(f"  {g:10s} T0: median {r['T0_median']:.3g} N/m [{r['T0_q05']:.3g}, {r['T0_q95']:.3g}], "
                       f"spread {r['tau_T0_dex']:.2g} dex [{r['tau_T0_q05']:.2g}, {r['tau_T0_q95']:.2g}]")
            out.append(f"  {'':10s} K_A: median {r['K_A_median']:.3g} N/m [{r['K_A_q05']:.3g}, "
                       f"{r['K_A_q95']:.3g}], spread {r['tau_K_A_dex']:.2g} dex [{r['tau_K_A_q05']:.2g}, "
                       f"{r['tau_K_A_q95']:.2g}]")
        if len(self.comparison):
            out.append("group differences (log10; ratio of group medians)")
            for _, r in self.comparison.iterrows():
                out.append(f"  {r['parameter']:4s} {r['contrast']}: {r['diff_log10']:+.3f} dex "
                           f"[{r['q05']:+.3f}, {r['q95']:+.3f}], P(> 0) = {r['p_positive']:.3f}, "
                           f"ratio {r['ratio']:.3g} [{r['ratio_q05']:.3g}, {r['ratio_q95']:.3g}]")
        out.append("new vesicle (posterior predictive, N/m)")
        for g, r in self.predictive.iterrows():
            out.append(f"  {g:10s} T0 {r['T0_median']:.3g} [{r['T0_q05']:.3g}, {r['T0_q95']:.3g}]  "
                       f"K_A {r['K_A_median']:.3g} [{r['K_A_q05']:.3g}, {r['K_A_q95']:.3g}]")
        out.append("vesicles: own -> shrunken K_A median [N/m] (effective draws)")
        for name, r in self.vesicles.iterrows():
            out.append(f"  {str(name)[-30:]:30s} {r['group']:10s} {r['K_A_own']:.3g} -> {r['K_A_pooled']:.3g}"
                       f"  ({r['ess']:.0f})")
        if self.diagnostics:
            out.append(self.sampler_text())
        out += [f"warning: {w}" for w in self.warnings]
        return "\n".join(out)

    def __repr__(self) -> str:
        """One line: the groups and their sizes, and each difference with P(> 0)."""
        from bayes_ves._display import pool_repr

        return pool_repr(self)

    def _repr_html_(self) -> str:
        """The notebook view: the group table, the differences with P(> 0), the sampler, warnings and
        the K_A forest plot."""
        from bayes_ves._display import pool_html

        return pool_html(self)

    def to_netcdf(self, path):
        """Write the pooled result to ``path`` (netCDF, atomically); :func:`load_pool` reads it back."""
        from bayes_ves.fileio import atomic_write

        for key in ("table", "comparison", "vesicles", "predictive"):
            self.datatree.attrs[key] = json.dumps(getattr(self, key).to_dict(orient="split"), default=str)
        self.datatree.attrs["warnings"] = json.dumps(self.warnings)
        return atomic_write(path, lambda tmp: self.datatree.to_netcdf(tmp, engine="h5netcdf"))


def load_pool(path) -> PoolResult:
    """Read a pooled result written by :meth:`PoolResult.to_netcdf` (``bayes-ves pool``'s ``pooled.nc``).

    Parameters
    ----------
    path : str or Path
        The file, or the folder ``bayes-ves pool --out`` wrote it to.

    Returns
    -------
    PoolResult

    Raises
    ------
    ResultFileError
        No such file, a fit result (read by ``load_result``), or a file that is not a pooled result.
    """
    from pathlib import Path

    import pandas as pd
    import xarray as xr

    from bayes_ves.errors import ResultFileError

    def not_pooled(exc: Exception) -> ResultFileError:
        return ResultFileError(f"{path} is not a pooled result bayes-ves pool wrote ({type(exc).__name__}: "
                               f"{str(exc)[:160]}); give the pooled.nc of 'bayes-ves pool ... --out FOLDER'")

    path = Path(path)
    if path.is_dir():
        if not (path / "pooled.nc").is_file():
            raise ResultFileError(f"{path} is a folder without a pooled.nc: give the pooled.nc that bayes-ves pool "
                                  "wrote (its --out folder)")
        path = path / "pooled.nc"
    if not path.is_file():
        raise ResultFileError(f"{path} does not exist: give the pooled.nc of 'bayes-ves pool ... --out FOLDER'")
    try:
        dt = xr.open_datatree(path, engine="h5netcdf")
        dt.load()
        dt.close()
    except Exception as exc:  # h5py/xarray raise many kinds for a foreign or damaged file
        raise not_pooled(exc) from None
    attrs = dt.attrs
    if "summary" in attrs and "table" not in attrs:
        raise ResultFileError(f"{path} is a fit result, not a pooled one: read it with bayes_ves.load_result")
    try:
        frames = {k: pd.DataFrame(**json.loads(attrs[k])) for k in ("table", "comparison", "vesicles", "predictive")}
        settings = json.loads(attrs["settings"])
    except Exception as exc:  # a missing record or one that is not JSON
        raise not_pooled(exc) from None
    return PoolResult(datatree=dt, groups=list(settings.get("groups", frames["table"].index)), table=frames["table"],
                      comparison=frames["comparison"], vesicles=frames["vesicles"], predictive=frames["predictive"],
                      warnings=json.loads(attrs.get("warnings", "[]")),
                      diagnostics=json.loads(attrs.get("diagnostics", "{}")))


def _group_keys(r) -> list[str]:
    """The names a dict of groups may know a result by, in the order they are looked up: a string itself, a
    VesiclePosterior's name; a FitResult's file name and stem (where it was read from or written to a file),
    its input file name, that name's stem and the stem's ``.nc`` (a groups file of result names for results
    fitted in memory, bayes_ves.read_groups')."""
    if isinstance(r, str | VesiclePosterior):
        return [r if isinstance(r, str) else r.name]
    from pathlib import Path

    from bayes_ves.population.groups import result_names

    names = result_names(r)
    keys = [names.get("file"), names.get("stem"), names.get("input")]
    if names.get("input"):
        stem = Path(names["input"]).stem
        keys += [stem, stem + ".nc"]
    return list(dict.fromkeys(k for k in keys if k))


def _members_from(results, groups):
    from pathlib import Path

    from bayes_ves.results.result import load_result

    results = [load_result(r) if isinstance(r, str | Path) else r for r in results]
    if isinstance(groups, dict):
        keys = [_group_keys(r) for r in results]
        found = [next((k for k in ks if k in groups), None) for ks in keys]
        missing = [ks[0] if ks else "?" for ks, k in zip(keys, found, strict=True) if k is None]
        if missing:
            raise BadValueError(f"no group given for {short_list(repr(k) for k in missing)} (groups has "
                                f"{short_list(repr(k) for k in groups)}): give a group per result")
        labels = [groups[k] for k in found]
    else:
        labels = list(groups)
    if len(labels) != len(results):
        raise BadValueError(f"{len(results)} results but {len(labels)} group labels: give one group per result")
    for k, g in enumerate(labels):
        if g is None or (isinstance(g, float) and math.isnan(g)) or not str(g).strip():
            who = results[k].name if isinstance(results[k], VesiclePosterior) else \
                results[k].settings.get("source", "") or f"result {k}"
            raise BadValueError(f"the group of {who!r} (result {k}) is missing ({g!r}): give every vesicle a "
                                "group, or leave the vesicle out")
    members = []
    for k, r in enumerate(results):
        if isinstance(r, VesiclePosterior):
            members.append(r)
        else:
            members.append(VesiclePosterior.from_result(r, name=f"{k}:{r.settings.get('source', '')}"))
    return members, [str(g) for g in labels]


def _quant(x, q=(0.05, 0.5, 0.95)):
    return np.quantile(x, q)


def pool(results, groups, *, method: str = "two-stage", correlated: bool = False, seed: int | None = 0,
         nwalkers: int | None = None, steps: int = 2000, min_ess: float = 50.0, progress: bool = False,
         reference: str | None = None, exclude_unreliable: bool = False, duplicates: str = "keep-one",
         sampler: str = "auto", importance_draws: int = IMPORTANCE_DRAWS) -> PoolResult:
    """Pool vesicles into groups and compare the groups.

    Parameters
    ----------
    results : iterable of FitResult, VesiclePosterior or result file (str or Path, read by ``load_result``)
        The vesicles' fits; each may have been made under priors of its own (an informative
        K_A prior for some, the defaults for others): the reweighting divides by each one's.
    groups : list of str (one per result), or dict name -> group
        A dict (e.g. :func:`bayes_ves.read_groups`') is looked up by a VesiclePosterior's name, or by a
        FitResult's file name or stem (where it was read from or written to a file), its input file name, that
        name's stem or the stem's ``.nc`` (for the command line's stricter matching see
        :func:`bayes_ves.population.groups.match_groups`).
    method : {"two-stage", "joint"}
    correlated : bool
        Sample a correlation between log10 T0 and log10 K_A per group.
    seed : int, optional
    nwalkers : int, optional
        Default: 4 x the number of hyperparameters (at least 32).
    steps : int
        emcee steps (the run is extended until N >= 50 tau).
    min_ess : float
        Warn for vesicles with fewer effective draws behind their term.
    progress : bool
    reference : str, optional
        Group the others are compared with (default: the first in order of appearance).
    exclude_unreliable : bool
        Leave out vesicles whose fit did not converge or whose T0 or K_A is not identified,
        sits on a prior bound or is conditional on an undetermined parameter
        (``VesiclePosterior.issues``).  Default: pool them, with a warning naming them.
    duplicates : {"keep-one", "refuse", "pool"}
        The same fit given more than once (identical draws, e.g. a result file copied under
        another name): ``"keep-one"`` pools it once and warns, naming the copies; ``"refuse"``
        raises; ``"pool"`` pools every copy as a vesicle of its own (counting one vesicle several
        times: only for tests of the machinery).  Copies in different groups, and different
        fits of the same curve, are refused unless ``"pool"``.
    sampler : {"auto", "emcee"}
        How the two-stage hyperposterior is sampled: ``"auto"`` by importance sampling, falling
        back to emcee when its Pareto k-hat exceeds 0.7 or its ESS is below 1000 (the reason is
        recorded and printed); ``"emcee"`` by emcee only (for checks).  The joint method always
        runs emcee.
    importance_draws : int
        Draws n of the importance sampler's standard round (rounds of n/2, n, 2n, 4n at most).

    Returns
    -------
    PoolResult
    """
    t_start = time.perf_counter()
    if method not in ("two-stage", "joint"):
        raise BadValueError(f"method={method!r}: expected 'two-stage' or 'joint'")
    if sampler not in SAMPLERS:
        raise BadValueError(f"sampler={sampler!r}: expected one of {', '.join(map(repr, SAMPLERS))}")
    if not (isinstance(importance_draws, int | np.integer) and importance_draws >= 16):
        raise BadValueError(f"importance_draws={importance_draws!r}: expected an integer >= 16")
    if duplicates not in DUPLICATES:
        raise BadValueError(f"duplicates={duplicates!r}: expected one of {', '.join(map(repr, DUPLICATES))}")
    results = list(results)
    if not results:
        raise BadValueError("pool needs at least two vesicles per group; got no results")
    members, labels = _members_from(results, groups)
    spellings: dict[str, list[str]] = {}
    for g in dict.fromkeys(labels):
        spellings.setdefault(g.strip().casefold(), []).append(g)
    case_notes = [f"groups {' and '.join(map(repr, names))} differ only in case or spaces: they are pooled as "
                  "different groups; give them one spelling if they are one group"
                  for names in spellings.values() if len(names) > 1]
    members, labels, notes = _deduplicate(members, labels, duplicates)
    notes = case_notes + notes
    members, labels, screened = _screen(members, labels, exclude_unreliable)
    notes += screened
    order = list(dict.fromkeys(labels))
    if reference is not None:
        if reference not in order:
            raise BadValueError(f"reference group {reference!r} is not among the groups "
                                f"({short_list(map(repr, order))}): give one of them (CLI --reference)")
        order.remove(reference)
        order.insert(0, reference)
    counts = {g: labels.count(g) for g in order}
    small = [g for g, c in counts.items() if c < 2]
    if small:
        raise BadValueError(f"group(s) {short_list(map(repr, small))} have a single vesicle: a population spread "
                            "needs at least 2 (better 5 or more) vesicles per group"
                            + (f" ({'; '.join(notes)})" if notes else ""))
    gidx = [order.index(g) for g in labels]
    bounds = _mu_bounds(members)
    layout = Layout(order, correlated)
    if method == "joint":
        from bayes_ves.population._joint import sample_joint

        bare = [m.name for m in members if m.result is None]
        if bare:
            raise BadValueError(f"method='joint' rebuilds each vesicle's posterior from its fit, but "
                                f"{short_list(bare)} {'is' if len(bare) == 1 else 'are'} bare draws (a "
                                "VesiclePosterior made without a FitResult): pass the FitResults "
                                "(VesiclePosterior.from_result), or use method='two-stage'")
        supports = np.array([m.support() for m in members])
        chain_alpha, extra, diag = sample_joint([m.result for m in members], layout, gidx, bounds, seed=seed,
                                                nwalkers=nwalkers, steps=steps, progress=progress,
                                                supports=supports)
        diag["method"] = "emcee"
        t_sampled = time.perf_counter()
    else:
        log_prob = _two_stage_log_prob(layout, members, gidx, bounds)
        chain_alpha, diag = _sample_two_stage(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps,
                                              progress, sampler, importance_draws)
        extra = {}
        t_sampled = time.perf_counter()
    diag["sampling_time_s"] = t_sampled - t_start
    out = _summarise(layout, members, labels, gidx, chain_alpha, diag, method, min_ess, extra)
    out.diagnostics["wall_time_s"] = time.perf_counter() - t_start
    out.datatree.attrs["diagnostics"] = json.dumps(out.diagnostics)
    for w in notes:
        warnings.warn(w, PoolingWarning, stacklevel=2)
    out.warnings[:0] = notes
    return out


def _deduplicate(members, labels, mode: str):
    """Pool each fit once: copies (identical draws) are kept once, or refused; fits of one curve refused."""
    if mode == "pool":
        return members, labels, []
    first: dict[str, int] = {}
    of_curve: dict[str, int] = {}
    keep, copies, refits = [], [], []
    for i, m in enumerate(members):
        j = first.get(m.draws_id)
        if j is not None:
            if labels[i] != labels[j]:
                raise BadValueError(f"{members[j].name} and {m.name} are the same fit (identical draws) but in "
                                    f"different groups, {labels[j]!r} and {labels[i]!r}: a vesicle belongs to one "
                                    "group; delete the copy (CLI: and its row of --groups)")
            copies.append((i, j))
            continue
        first[m.draws_id] = i
        if m.input_id:
            if m.input_id in of_curve:
                refits.append((i, of_curve[m.input_id]))
            of_curve.setdefault(m.input_id, i)
        keep.append(i)
    if refits:
        pairs = [f"{members[j].name} and {members[i].name}" for i, j in refits]
        what = f"{pairs[0]} are" if len(pairs) == 1 else f"{short_list(pairs, sep='; ')}: each pair are"
        raise BadValueError(f"{what} two different fits of the same curve (identical force data): a vesicle may be "
                            "pooled only once; pool one fit per curve (the one with the model and priors you want)")
    if not copies:
        return members, labels, []
    listing = short_list([f"{members[i].name} (a copy of {members[j].name})" for i, j in copies])
    if mode == "refuse":
        raise BadValueError(f"{listing}: the same fit (identical draws) given more than once would be pooled as "
                            "several vesicles: give each fit once (delete the copies), or pool with "
                            "duplicates='keep-one'")
    note = (f"{len(copies)} result(s) are copies of another fit (identical draws) and were pooled once, as the "
            f"first: {listing}; delete the copies (CLI: and their rows of --groups)")
    return [members[i] for i in keep], [labels[i] for i in keep], [note]


def _screen(members, labels, exclude: bool):
    """Name the vesicles with unreliable fits; leave them out if ``exclude``."""
    bad = [(m, g) for m, g in zip(members, labels, strict=True) if m.issues]
    if not bad:
        return members, labels, []
    listing = short_list([f"{m.name} ({', '.join(m.issues)})" for m, _ in bad], sep="; ")
    if not exclude:
        return members, labels, [f"{len(bad)} of {len(members)} vesicles have unreliable fits and are pooled anyway: "
                                 f"{listing}; refit them, or leave them out with exclude_unreliable=True "
                                 "(CLI --exclude-unreliable)"]
    kept = [(m, g) for m, g in zip(members, labels, strict=True) if not m.issues]
    counts = {g: sum(1 for _, h in kept if h == g) for g in dict.fromkeys(labels)}
    short = [g for g, c in counts.items() if c < 2]
    if short:
        raise BadValueError(f"leaving out the unreliable fits ({listing}) leaves group(s) "
                            f"{short_list(map(repr, short))} with fewer than 2 vesicles: refit them (longer runs, a "
                            "measured radius) or pool without exclude_unreliable (CLI --exclude-unreliable)")
    return [m for m, _ in kept], [g for _, g in kept], [f"left out {len(bad)} vesicles with unreliable fits: {listing}"]


def _mu_bounds(members) -> np.ndarray:
    """Range (2, 2) of the group means in log10: rows T0, K_A; from the lowest to the highest bound of the
    vesicles' interim supports (an open side: the default prior's bound or 1 dex past the outermost draw)."""
    sup = np.array([m.support() for m in members])                     # (M, 2, 2)
    lo, hi = sup[:, :, 0].min(axis=0), sup[:, :, 1].max(axis=0)
    draws_lo = np.min([m.samples.min(axis=0) for m in members], axis=0)
    draws_hi = np.max([m.samples.max(axis=0) for m in members], axis=0)
    ctx = PriorContext(depth_span=1e-6)
    for i, par in enumerate(_PARS):
        default = PARAMETERS[par].default(ctx)
        if not math.isfinite(lo[i]):
            lo[i] = min(math.log10(default.lo), draws_lo[i] - 1.0)
        if not math.isfinite(hi[i]):
            hi[i] = max(math.log10(default.hi), draws_hi[i] + 1.0)
    return np.column_stack([lo, hi])


def _start(layout, members, gidx, bounds):
    """Hyperparameters from the vesicles' posterior medians: the walkers' centre (inside ``bounds``)."""
    x = []
    for gi in range(len(layout.groups)):
        own = np.array([np.median(m.samples, axis=0) for m, g in zip(members, gidx, strict=True) if g == gi])
        mu = np.clip(own.mean(axis=0), bounds[:, 0], bounds[:, 1])
        tau = np.clip(own.std(axis=0, ddof=1), 0.05, 2.0)
        x += [*mu, *np.log10(tau)] + ([0.0] if layout.correlated else [])
    return np.array(x)




class ImportanceError(ComputationError):
    """The importance sampler cannot be set up (no interior mode, a Hessian that is not negative
    definite): the caller falls back to emcee."""


class _Unconstrained:
    """The two-stage hyperposterior in coordinates u where a multivariate t fits: alpha, with each
    rho replaced by atanh(rho) (Jacobian 1 - rho^2) and each group mean mu taken relative to its
    conditional normal approximation given the spread (non-centred): ``mu = m(tau) + sqrt(v(tau)) z``
    with ``v(tau) = 1 / sum_j 1 / (tau² + s_j²)`` and ``m(tau) = v(tau) sum_j m_j / (tau² + s_j²)`` from the
    group's vesicles' posterior means ``m_j`` and variances ``s_j²`` (Jacobian ``sqrt(v)``).  A small group
    whose spread is below its vesicles' errors makes a funnel in (mu, log10 tau) - mu's width set by tau
    above the errors and by the errors below them - that a t in alpha fits badly (6 clean vesicles of two
    groups: importance ESS 632 of 32000 draws, then 70 s of emcee); in (z, log10 tau) it is near
    rectangular.  The weights correct whatever the transform leaves."""

    def __init__(self, layout, log_prob, bounds, n_draws_total, members, gidx):
        self.layout, self.log_prob = layout, log_prob
        P = len(layout.names)
        self.rho_cols = ([gi * layout.per_group + 4 for gi in range(len(layout.groups))]
                         if layout.correlated else [])
        lo, hi = np.full(P, -_Z_MAX), np.full(P, _Z_MAX)
        self.centred = []                      # (mu column, log10 tau column, m_j (M,), s_j² (M,))
        for gi in range(len(layout.groups)):
            o = gi * layout.per_group
            lo[o + 2:o + 4], hi[o + 2:o + 4] = LOG10_TAU_BOUNDS
            own = [m.samples for m, g in zip(members, gidx, strict=True) if g == gi]
            means = np.array([s.mean(axis=0) for s in own])
            variances = np.array([s.var(axis=0, ddof=1) for s in own])
            for i in range(2):
                self.centred.append((o + i, o + 2 + i, means[:, i], variances[:, i]))
                lo[o + i], hi[o + i] = -_Z_MU_MAX, _Z_MU_MAX
        self.lo, self.hi = lo, hi
        # rows per call: keeps the numpy path's (rows x draws) matrices near 32 MB
        self.chunk = max(8, int(4e6 // max(1, n_draws_total)))
        self.n_eval = 0

    def _conditional(self, log10_tau, means, variances):
        """m(tau), v(tau) (W,) of one group mean at log10 tau (W,).  A t draw far outside the spread's box
        (its density is zero there) is taken at a bound of a wider one, so that the transform stays finite."""
        lt = np.clip(log10_tau, LOG10_TAU_BOUNDS[0] - 10.0, LOG10_TAU_BOUNDS[1] + 10.0)
        w = 1.0 / (10.0 ** (2.0 * lt)[:, None] + variances[None, :])
        v = 1.0 / w.sum(axis=1)
        return v * (w @ means), v

    def to_alpha(self, u):
        a = np.array(u, dtype=float, copy=True)
        if self.rho_cols:
            a[:, self.rho_cols] = np.tanh(a[:, self.rho_cols])
        for cm, ct, means, variances in self.centred:
            m, v = self._conditional(a[:, ct], means, variances)
            a[:, cm] = m + np.sqrt(v) * a[:, cm]
        return a

    def to_u(self, alpha):
        u = np.array(alpha, dtype=float, copy=True)
        if self.rho_cols:
            u[:, self.rho_cols] = np.arctanh(np.clip(u[:, self.rho_cols], -0.999, 0.999))
        for cm, ct, means, variances in self.centred:
            m, v = self._conditional(u[:, ct], means, variances)
            u[:, cm] = (u[:, cm] - m) / np.sqrt(v)
        return u

    def __call__(self, u):
        u = np.atleast_2d(u)
        a = self.to_alpha(u)
        # a spread outside its box has no density: not evaluated (a t draw far out would overflow 10^log10 tau)
        tau_cols = [ct for _, ct, _, _ in self.centred]
        inside = np.all((u[:, tau_cols] >= LOG10_TAU_BOUNDS[0]) & (u[:, tau_cols] <= LOG10_TAU_BOUNDS[1]), axis=1)
        out = np.full(u.shape[0], -np.inf)
        rows = np.flatnonzero(inside)
        for i in range(0, rows.size, self.chunk):
            out[rows[i:i + self.chunk]] = self.log_prob(a[rows[i:i + self.chunk]])
        if self.rho_cols:
            with np.errstate(divide="ignore"):             # |rho| rounded to 1: outside the support
                out += np.sum(np.log1p(-a[:, self.rho_cols] ** 2), axis=1)
        for _, ct, means, variances in self.centred:
            out += 0.5 * np.log(self._conditional(u[:, ct], means, variances)[1])
        self.n_eval += u.shape[0]
        return out


def _mode(f, x0):
    """Maximum of ``f`` (L-BFGS-B, central-difference gradient in one vectorized call)."""
    from scipy.optimize import minimize

    P, h = x0.size, 1e-5
    lo, hi = f.lo + 1e-4, f.hi - 1e-4
    E = h * np.eye(P)

    def fun(x):
        v = f(np.vstack([x, x + E, x - E]))
        if not np.all(np.isfinite(v)):
            return 1e300, np.zeros(P)
        return -v[0], -(v[1:P + 1] - v[P + 1:]) / (2 * h)

    res = minimize(fun, np.clip(x0, lo, hi), jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)),
                   options={"maxiter": 1000})
    if not np.isfinite(res.fun) or res.fun >= 1e300:
        raise ImportanceError("the optimizer found no finite hyperposterior density")
    return res.x, -float(res.fun)


def _hessian(f, x, h):
    """Central-difference Hessian of ``f`` at ``x`` with steps ``h`` (P,), in one vectorized call."""
    pts = stencil(x, h)
    if np.any(pts < f.lo) or np.any(pts > f.hi):
        raise ImportanceError("the hyperposterior's mode lies at the edge of its support (a spread at its "
                              f"lower bound, 10^{LOG10_TAU_BOUNDS[0]:g} dex, or a mean at its range's end)")
    v = f(pts)
    if not np.all(np.isfinite(v)):
        raise ImportanceError("the hyperposterior density is not finite around its mode")
    return derivatives(v, h)[2]


def _laplace(f, x):
    """Covariance -H^-1 at the mode ``x`` (Hessian with steps of 1e-3, then of 0.1 sd)."""
    h = np.full(x.size, 1e-3)
    for _ in range(2):
        H = _hessian(f, x, h)
        try:
            np.linalg.cholesky(-H)
        except np.linalg.LinAlgError:
            raise ImportanceError("the Hessian at the hyperposterior's mode is not negative definite (a flat "
                                  "or multimodal hyperposterior)") from None
        cov = np.linalg.inv(-H)
        h = np.clip(0.1 * np.sqrt(np.diag(cov)), 1e-5, 0.05)
    return 0.5 * (cov + cov.T)


def _in_alpha(f: _Unconstrained, u: np.ndarray, cov: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """A covariance ``cov`` of the coordinates u at ``u`` carried to alpha (J cov Jᵀ, J = d alpha / d u by
    central differences)."""
    E = h * np.eye(u.size)
    J = (f.to_alpha(u + E) - f.to_alpha(u - E)).T / (2 * h)
    return J @ cov @ J.T


def _t_draws(rng, mean, chol, n):
    return t_draws(rng, mean, chol, n, _T_DF)


def _t_logpdf(x, mean, chol):
    return t_logpdf(x, mean, chol, _T_DF)


def _psis(logw):
    """Pareto-smoothed normalized log weights, k-hat and ESS of raw log weights (n,); -inf allowed."""
    if np.isfinite(logw).sum() < 100:
        return np.full(logw.shape, -np.inf), math.inf, 0.0
    return psis_ess(logw)


def _moments(x, logw):
    w = np.exp(logw - log_sum_exp(logw))
    m = w @ x
    d = x - m
    return m, (d * w[:, None]).T @ d


def _importance(layout, log_prob, members, gidx, bounds, seed, n_draws):
    """The two-stage hyperposterior by importance sampling; returns (chain (n/4, 4, P), diagnostics).

    Mode (L-BFGS-B), Laplace covariance (finite-difference Hessian), then up to ``_ROUNDS`` rounds
    of n/2, n, 2n, ... draws (n = ``n_draws``) from a multivariate t (``_T_DF`` degrees of freedom):
    the first at the Laplace approximation (scale x ``_INFLATE[0]``), each next at the previous
    round's weighted mean and covariance (scale x ``_INFLATE[1]``).  Each round's weights are
    Pareto-smoothed (PSIS); the first round with k-hat <= PARETO_K_MAX and ESS >= MIN_IMPORTANCE_ESS
    is returned (else the last), its draws resampled to equal weights (systematic resampling) and
    shaped like a chain of 4 walkers.  The caller judges k-hat and ESS.

    Parameters
    ----------
    layout, log_prob, members, gidx, bounds
        The two-stage model (:func:`_two_stage_log_prob`) and its hyperparameter ranges.
    seed : int or None
    n_draws : int

    Returns
    -------
    chain : ndarray, shape (draws / 4, 4, P)
    diagnostics : dict

    Raises
    ------
    ImportanceError
        When there is no interior mode with a negative-definite Hessian.
    """
    rng = np.random.default_rng(None if seed is None else [int(seed) % 2**32, 11])
    f = _Unconstrained(layout, log_prob, bounds, int(sum(m.samples.shape[0] for m in members)), members, gidx)
    x0 = f.to_u(_start(layout, members, gidx, bounds)[None, :])[0]
    mode, lp_mode = _mode(f, x0)
    cov = _laplace(f, mode)
    lap = np.linalg.cholesky(cov)
    # rounds of n/2, n, 2n, 4n draws: the first from a t at the Laplace approximation, each next from a
    # t at the previous round's weighted moments; the first round whose k-hat and ESS pass is the answer
    mean, chol, rounds = mode, _INFLATE[0] * lap, []
    for r in range(_ROUNDS):
        n = max(8, int(n_draws * 2.0 ** (r - 1)))
        x = _t_draws(rng, mean, chol, n)
        lp = f(x)
        sm, k, ess = _psis(lp - _t_logpdf(x, mean, chol))
        rounds.append({"n_draws": n, "pareto_k": k, "importance_ess": ess})
        if k <= PARETO_K_MAX and ess >= MIN_IMPORTANCE_ESS:
            break
        if not (k <= 1.0 and ess > 2 * mean.size):
            continue                            # weights too uneven to adapt to: the same proposal, more draws
        m1, c1 = _moments(x, sm)
        try:
            chol = _INFLATE[1] * np.linalg.cholesky(c1)
        except np.linalg.LinAlgError:
            continue
        mean = m1
    n_out = 4 * (x.shape[0] // 4)
    cw = np.cumsum(np.exp(sm))
    if not cw[-1] > 0:                       # no usable weight (too few draws): uniform; rejected by k-hat
        cw = np.arange(1.0, cw.size + 1)
    cw /= cw[-1]
    idx = np.minimum(np.searchsorted(cw, (rng.uniform() + np.arange(n_out)) / n_out), x.shape[0] - 1)
    draws = f.to_alpha(x[rng.permutation(idx)])
    names = list(layout.names)
    diag = {"method": "importance", "fallback_reason": None, "converged": True, "failed": "", "pareto_k": k,
            "importance_ess": ess,
            "n_draws": int(x.shape[0]), "n_equal_weight_draws": int(n_out),
            "n_outside_support": int(np.sum(~np.isfinite(lp))), "log_prob_evaluations": int(f.n_eval),
            "proposal": (f"multivariate t (df {_T_DF:g}) at the Laplace approximation (scale x {_INFLATE[0]:g}), "
                         f"then at the previous round's weighted moments (scale x {_INFLATE[1]:g}); rho as "
                         "atanh(rho), each group mean non-centred on its conditional normal approximation given "
                         "the spread"),
            "rounds": rounds,
            "mode": dict(zip(names, f.to_alpha(mode[None, :])[0].tolist(), strict=True)),
            "log_prob_mode": lp_mode,
            "laplace_sd": dict(zip(names, np.sqrt(np.diag(_in_alpha(f, mode, cov))).tolist(), strict=True)),
            "pareto_k_max": PARETO_K_MAX, "min_importance_ess": MIN_IMPORTANCE_ESS, "n_steps": 0}
    return draws.reshape(n_out // 4, 4, -1), diag


def _sample_two_stage(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress, sampler,
                      importance_draws):
    """The two-stage hyperposterior: importance sampling, or emcee when asked or when its diagnostics
    fail; returns (chain (draws, chains, P), diagnostics with "method" and any "fallback_reason")."""
    if sampler == "emcee":
        chain, diag = _run(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress)
        diag.update(fallback_reason=None, pareto_k=None, importance_ess=None, n_draws=None)
        return chain, diag
    attempt = {}
    try:
        chain, diag = _importance(layout, log_prob, members, gidx, bounds, seed, importance_draws)
    except ImportanceError as e:
        reason = f"importance sampling not set up: {e}"
    else:
        k, ess = diag["pareto_k"], diag["importance_ess"]
        if k <= PARETO_K_MAX and ess >= MIN_IMPORTANCE_ESS:
            return chain, diag
        fails = ([f"Pareto k-hat {k:.2f} > {PARETO_K_MAX}"] if not k <= PARETO_K_MAX else []) + (
            [f"importance ESS {ess:.0f} < {MIN_IMPORTANCE_ESS:.0f}"] if not ess >= MIN_IMPORTANCE_ESS else [])
        reason = f"importance sampling unreliable ({' and '.join(fails)} after {diag['n_draws']} draws)"
        attempt = diag
    chain, diag = _run(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress)
    diag.update(fallback_reason=reason, pareto_k=attempt.get("pareto_k"),
                importance_ess=attempt.get("importance_ess"), n_draws=attempt.get("n_draws"),
                importance_rounds=attempt.get("rounds"))
    return chain, diag


def _run(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress):
    ndim = len(layout.names)
    nwalkers = nwalkers or max(32, 4 * ndim)
    rng = np.random.default_rng(seed)
    centre = _start(layout, members, gidx, bounds)
    p0 = engine.place_walkers(log_prob, centre, np.full(ndim, 0.05), nwalkers, rng, shrink=0.75, tries=30)
    # the ensemble rule: the engine's tau and ESS criteria, a per-walker R-hat only as a screen for a
    # stray walker (<= 1.1), and the nested R-hat over 4 superchains of walkers <= 1.01
    rule = engine.Rule(max_steps=10 * steps, min_steps=steps, check_every=max(100, steps // 4),
                       max_rhat=WALKER_RHAT_MAX)
    seen = {}

    def accept(chain, n_steps, blobs):
        seen["nested_rhat"] = r = engine.nested_rhat(chain, N_SUPERCHAINS)
        return "" if r <= NESTED_RHAT_MAX else f"nested R-hat {r:.3f} > {NESTED_RHAT_MAX}"

    run = engine.run(log_prob, p0, seed=0 if seed is None else seed, rule=rule, progress=progress, desc="pool",
                     accept=accept)
    diag = run.diagnostics(list(layout.names))
    diag["n_walkers"] = nwalkers
    diag["nested_rhat"] = seen.get("nested_rhat")
    diag["nested_rhat_max"] = NESTED_RHAT_MAX
    diag["n_superchains"] = N_SUPERCHAINS
    diag["method"] = "emcee"
    return run.posterior(), diag


def _summarise(layout, members, labels, gidx, chain, diag, method, min_ess, extra) -> PoolResult:
    import arviz_base as azb
    import arviz_stats as azs

    flat = chain.reshape(-1, chain.shape[2])
    warns = []
    rows, pred_rows = {}, {}
    rng = np.random.default_rng(0)
    per_group = {}
    for gi, g in enumerate(layout.groups):
        mu, tau, rho = layout.split(flat, gi)
        per_group[g] = (mu, tau, rho)
        r = {}
        for i, par in enumerate(_PARS):
            q = _quant(mu[:, i])
            r[f"mu_log10_{par}"] = q[1]
            r[f"mu_log10_{par}_q05"], r[f"mu_log10_{par}_q95"] = q[0], q[2]
            r[f"{par}_median"], r[f"{par}_q05"], r[f"{par}_q95"] = 10 ** q[1], 10 ** q[0], 10 ** q[2]
            t = _quant(tau[:, i])
            r[f"tau_{par}_dex"], r[f"tau_{par}_q05"], r[f"tau_{par}_q95"] = t[1], t[0], t[2]
        if layout.correlated:
            t = _quant(rho)
            r["rho"], r["rho_q05"], r["rho_q95"] = t[1], t[0], t[2]
        r["n_vesicles"] = labels.count(g)
        rows[g] = r
        # predictive for a new vesicle of this group
        z = rng.standard_normal((mu.shape[0], 2))
        new = np.column_stack([mu[:, 0] + tau[:, 0] * z[:, 0],
                               mu[:, 1] + tau[:, 1] * (rho * z[:, 0] + np.sqrt(1 - rho**2) * z[:, 1])])
        pr = {}
        for i, par in enumerate(_PARS):
            q = 10 ** _quant(new[:, i])
            pr[f"{par}_median"], pr[f"{par}_q05"], pr[f"{par}_q95"] = q[1], q[0], q[2]
        pred_rows[g] = pr
    table = pd.DataFrame.from_dict(rows, orient="index")
    predictive = pd.DataFrame.from_dict(pred_rows, orient="index")
    comp = []
    ref = layout.groups[0]
    for g in layout.groups[1:]:
        for i, par in enumerate(_PARS):
            d = per_group[g][0][:, i] - per_group[ref][0][:, i]
            q = _quant(d)
            comp.append({"parameter": par, "contrast": f"{g} - {ref}", "diff_log10": q[1], "q05": q[0], "q95": q[2],
                         "p_positive": float(np.mean(d > 0)), "ratio": 10 ** q[1], "ratio_q05": 10 ** q[0],
                         "ratio_q95": 10 ** q[2]})
    comparison = pd.DataFrame(comp)
    # shrunken per-vesicle estimates and effective draws behind each term
    sub = flat[rng.choice(flat.shape[0], size=min(400, flat.shape[0]), replace=False)]
    med = np.median(flat, axis=0)[None, :]
    ves = {}
    for m, gi, g in zip(members, gidx, labels, strict=True):
        mu, tau, rho = layout.split(med, gi)
        lw = (log_normal2(m.samples, mu, tau, rho) - m.log_p0[None, :])[0]
        w = np.exp(lw - lw.max())
        ess = float(w.sum() ** 2 / np.sum(w**2))
        mu_s, tau_s, rho_s = layout.split(sub, gi)
        lws = log_normal2(m.samples, mu_s, tau_s, rho_s) - m.log_p0[None, :]
        ws = np.exp(lws - log_sum_exp(lws, axis=1, keepdims=True)).mean(axis=0)
        row = {"group": g, "ess": ess}
        for i, par in enumerate(_PARS):
            own = 10 ** _quant(m.samples[:, i])
            row[f"{par}_own"], row[f"{par}_own_q05"], row[f"{par}_own_q95"] = own[1], own[0], own[2]
            srt = np.argsort(m.samples[:, i])
            cw = np.cumsum(ws[srt])
            cw /= cw[-1]
            pq = 10 ** np.interp([0.05, 0.5, 0.95], cw, m.samples[srt, i])
            row[f"{par}_pooled"], row[f"{par}_pooled_q05"], row[f"{par}_pooled_q95"] = pq[1], pq[0], pq[2]
        ves[m.name] = row
        if method == "two-stage" and ess < min_ess:
            warns.append(f"vesicle {m.name}: only {ess:.0f} effective draws behind its term (< {min_ess:.0f}); "
                         "its posterior is much wider than the population: fit it with more stored draws")
    vesicles = pd.DataFrame.from_dict(ves, orient="index")
    d = diag
    if not d["converged"]:
        warns.append(f"the hyperparameter chain did not converge within {d['n_steps']} steps: {d['failed']}")
    post = {}
    draws = chain.transpose(1, 0, 2)                                  # (walkers, draws, ndim)
    for k, name in enumerate(layout.names):
        post[name.replace("[", "__").replace("]", "")] = draws[:, :, k]
    for gi, g in enumerate(layout.groups[1:], start=1):
        for i, par in enumerate(_PARS):
            a = draws[:, :, gi * layout.per_group + i] - draws[:, :, i]
            post[f"diff_log10_{par}__{g}_minus_{layout.groups[0]}"] = a
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dt = azb.from_dict({"posterior": post})
        summ = azs.summary(dt, ci_prob=0.9, ci_kind="eti", round_to="none")
    if d.get("method") == "importance":
        # resampled independent draws: no chain to judge; their ESS is the importance ESS
        d["r_hat_max"], d["ess_bulk_min"] = None, d["importance_ess"]
    else:
        d["r_hat_max"] = float(summ["r_hat"].max())
        d["ess_bulk_min"] = float(summ["ess_bulk"].min())
    dt.attrs["settings"] = json.dumps({"method": method, "groups": layout.groups, "correlated": layout.correlated,
                                       "members": [m.name for m in members], "labels": labels,
                                       "tau_scale_dex": TAU_SCALE_DEX, **extra})
    dt.attrs["diagnostics"] = json.dumps(d)
    for w in warns:
        warnings.warn(w, PoolingWarning, stacklevel=3)
    return PoolResult(datatree=dt, groups=layout.groups, table=table, comparison=comparison, vesicles=vesicles,
                      predictive=predictive, warnings=warns, diagnostics=d)

