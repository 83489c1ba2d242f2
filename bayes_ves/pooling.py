"""Hierarchical pooling of vesicles into groups, and group comparison.

Model: per group g, ``(log10 T0_j, log10 K_A_j) ~ Normal(mu_g, Sigma_g)`` with
``Sigma_g = diag(tau_T^2, tau_K^2)`` (``correlated=True`` adds a correlation
``rho_g``).

Hyperpriors (documented defaults):

* ``mu_g``: uniform over the vesicles' interim prior support in log10 (for the
  default priors, T0 in [-6, -1], K_A in [-3, 1]);
* ``tau``: half-normal with scale 1 dex, sampled as log10 tau in [-3, 1];
* ``rho``: uniform on (-1, 1).

Two-stage method (default; Hogg, Myers & Bovy 2010, ApJ 725, 2166): each
vesicle's posterior draws ``theta_jk`` were made under a known interim prior
``p0``; the population likelihood is

    L(alpha) = prod_j (1/K) sum_k p(theta_jk | alpha) / p0(theta_jk),

sampled with emcee over the hyperparameters.  The effective number of draws
behind each vesicle's term, ``(sum w)^2 / sum w^2`` with
``w = p(theta_jk | alpha) / p0``, is reported (at the posterior median
hyperparameters) and a warning names vesicles below ``min_ess``: their term
then rests on a few draws (a population much narrower than the vesicle's own
posterior).

Joint method (``method="joint"``, small studies, up to about 6 vesicles): all
vesicle parameters and the hyperparameters in one emcee run, with T0 and K_A
non-centred (``log10 T0_j = mu + tau z_j``).
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import logsumexp

from . import engine
from .errors import BadValueError, NumericalError
from .models import DEFAULT_MODEL
from .population import TAU_SCALE_DEX, Layout, hyper_log_prior, log_normal2
from .priors import Prior

__all__ = ["TAU_SCALE_DEX", "PoolResult", "PoolingWarning", "VesiclePosterior", "pool"]

_PARS = ("T0", "K_A")


class PoolingWarning(UserWarning):
    """Few effective draws behind a vesicle's term, or a sampler diagnostic."""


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
        Why its fit may be unreliable: not converged, T0 or K_A on a prior bound or not
        identified (:mod:`bayes_ves.identify`); empty when none.
    """

    name: str
    samples: np.ndarray
    interim: tuple
    issues: tuple = ()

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
            raise BadValueError(f"{self.name}: some draws lie outside their interim prior")

    @classmethod
    def from_result(cls, result, name: str | None = None) -> VesiclePosterior:
        """From a :class:`~bayes_ves.results.FitResult` (its recorded priors are the interim prior)."""
        pri = result.priors
        model = result.settings.get("model", DEFAULT_MODEL)
        draws = result.draws()
        for par in _PARS:
            if par not in draws:
                raise BadValueError(f"{name or result!r}: pooling compares T0 and K_A of tension-model fits; this fit "
                                    f"(model={model!r}) has no posterior of {par} (it was not sampled)")
        samples = np.column_stack([np.log10(result.samples(p)) for p in _PARS])
        issues = [] if result.diagnostics.get("converged", True) else ["fit not converged"]
        issues += [f"{k} {v.replace('_', ' ')}" for k, v in result.flags.items() if k in _PARS]
        return cls(name or result.settings.get("source", "vesicle"), samples, (pri.T0, pri.K_A), tuple(issues))

    def support(self) -> np.ndarray:
        """Interim support in log10, shape (2, 2): rows T0, K_A; columns lo, hi."""
        return np.array([[math.log10(p.lo), math.log10(p.hi)] for p in self.interim])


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
        self.bounds = np.concatenate([[0], np.cumsum(self.K)])

    def log_terms(self, mu, tau, rho):
        """log (1/K_j) sum_k N(theta_jk | alpha) / p0(theta_jk) per walker and vesicle: (W, M)."""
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
    """

    datatree: object
    groups: list
    table: pd.DataFrame
    comparison: pd.DataFrame
    vesicles: pd.DataFrame
    predictive: pd.DataFrame
    warnings: list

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
        out += [f"warning: {w}" for w in self.warnings]
        return "\n".join(out)

    def to_netcdf(self, path):
        from .fileio import atomic_write

        for key in ("table", "comparison", "vesicles", "predictive"):
            self.datatree.attrs[key] = json.dumps(getattr(self, key).to_dict(orient="split"), default=str)
        self.datatree.attrs["warnings"] = json.dumps(self.warnings)
        return atomic_write(path, lambda tmp: self.datatree.to_netcdf(tmp, engine="h5netcdf"))


def _members_from(results, groups):
    if isinstance(groups, dict):
        labels = []
        for r in results:
            key = r if isinstance(r, str) else getattr(r, "name", None)
            if key not in groups:
                raise BadValueError(f"no group given for {key!r}")
            labels.append(groups[key])
    else:
        labels = list(groups)
    if len(labels) != len(results):
        raise BadValueError(f"{len(results)} results but {len(labels)} group labels")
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
         reference: str | None = None, exclude_unreliable: bool = False) -> PoolResult:
    """Pool vesicles into groups and compare the groups.

    Parameters
    ----------
    results : list of FitResult or VesiclePosterior
    groups : list of str (one per result), or dict name -> group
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
        Leave out vesicles whose fit did not converge or whose T0 or K_A is not identified
        or sits on a prior bound (``VesiclePosterior.issues``).  Default: pool them, with a
        warning naming them.

    Returns
    -------
    PoolResult
    """
    if method not in ("two-stage", "joint"):
        raise BadValueError(f"method={method!r}: expected 'two-stage' or 'joint'")
    if not results:
        raise BadValueError("pool needs at least two vesicles per group")
    members, labels = _members_from(results, groups)
    if exclude_unreliable and method == "joint":
        keep = [not m.issues for m in members]
        results = [r for r, k in zip(results, keep, strict=True) if k]
    members, labels, notes = _screen(members, labels, exclude_unreliable)
    order = list(dict.fromkeys(labels))
    if reference is not None:
        if reference not in order:
            raise BadValueError(f"reference group {reference!r} is not among the groups {order}")
        order.remove(reference)
        order.insert(0, reference)
    counts = {g: labels.count(g) for g in order}
    small = [g for g, c in counts.items() if c < 2]
    if small:
        raise BadValueError(f"group(s) {small} have a single vesicle: a population spread needs at least 2 "
                            "(better 5 or more) vesicles per group")
    gidx = [order.index(g) for g in labels]
    supports = np.array([m.support() for m in members])
    bounds = np.column_stack([supports[:, :, 0].max(axis=0), supports[:, :, 1].min(axis=0)])
    layout = Layout(order, correlated)
    if method == "joint":
        from ._joint import sample_joint

        chain_alpha, extra, diag = sample_joint(results, layout, gidx, bounds, seed=seed, nwalkers=nwalkers,
                                                steps=steps, progress=progress)
    else:
        log_prob = _two_stage_log_prob(layout, members, gidx, bounds)
        chain_alpha, diag = _run(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress)
        extra = {}
    out = _summarise(layout, members, labels, gidx, chain_alpha, diag, method, min_ess, extra)
    for w in notes:
        warnings.warn(w, PoolingWarning, stacklevel=2)
    out.warnings[:0] = notes
    return out


def _screen(members, labels, exclude: bool):
    """Name the vesicles with unreliable fits; leave them out if ``exclude``."""
    bad = [(m, g) for m, g in zip(members, labels, strict=True) if m.issues]
    if not bad:
        return members, labels, []
    listing = "; ".join(f"{m.name} ({', '.join(m.issues)})" for m, _ in bad)
    if not exclude:
        return members, labels, [f"{len(bad)} of {len(members)} vesicles have unreliable fits and are pooled anyway: "
                                 f"{listing}; refit them, or leave them out with exclude_unreliable=True "
                                 "(CLI --exclude-unreliable)"]
    kept = [(m, g) for m, g in zip(members, labels, strict=True) if not m.issues]
    counts = {g: sum(1 for _, h in kept if h == g) for g in dict.fromkeys(labels)}
    short = [g for g, c in counts.items() if c < 2]
    if short:
        raise BadValueError(f"leaving out the unreliable fits ({listing}) leaves group(s) {short} with fewer than 2 "
                            "vesicles: refit them (longer runs, a measured radius) or pool without "
                            "exclude_unreliable")
    return [m for m, _ in kept], [g for _, g in kept], [f"left out {len(bad)} vesicles with unreliable fits: {listing}"]


def _start(layout, members, gidx, bounds):
    """Hyperparameters from the vesicles' posterior medians: the walkers' centre."""
    x = []
    for gi in range(len(layout.groups)):
        own = np.array([np.median(m.samples, axis=0) for m, g in zip(members, gidx, strict=True) if g == gi])
        mu = own.mean(axis=0)
        tau = np.clip(own.std(axis=0, ddof=1), 0.05, 2.0)
        x += [*mu, *np.log10(tau)] + ([0.0] if layout.correlated else [])
    return np.array(x)


def _run(layout, log_prob, members, gidx, bounds, seed, nwalkers, steps, progress):
    ndim = len(layout.names)
    nwalkers = nwalkers or max(32, 4 * ndim)
    rng = np.random.default_rng(seed)
    centre = _start(layout, members, gidx, bounds)
    p0 = engine.place_walkers(log_prob, centre, np.full(ndim, 0.05), nwalkers, rng, shrink=0.75, tries=30)
    rule = engine.Rule(max_steps=10 * steps, min_steps=steps, check_every=steps)
    run = engine.run(log_prob, p0, seed=seed, rule=rule, progress=progress, desc="pool")
    diag = run.diagnostics(list(layout.names))
    diag["n_walkers"] = nwalkers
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
        ws = np.exp(lws - logsumexp(lws, axis=1, keepdims=True)).mean(axis=0)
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
    d["r_hat_max"] = float(summ["r_hat"].max())
    d["ess_bulk_min"] = float(summ["ess_bulk"].min())
    dt.attrs["settings"] = json.dumps({"method": method, "groups": layout.groups, "correlated": layout.correlated,
                                       "members": [m.name for m in members], "labels": labels,
                                       "tau_scale_dex": TAU_SCALE_DEX, **extra})
    dt.attrs["diagnostics"] = json.dumps(d)
    for w in warns:
        warnings.warn(w, PoolingWarning, stacklevel=3)
    return PoolResult(datatree=dt, groups=layout.groups, table=table, comparison=comparison, vesicles=vesicles,
                      predictive=predictive, warnings=warns)

