"""Assemble a :class:`~bayes_ves.results.result.FitResult` from a converged (or not) chain.

Summary and diagnostics come from the post-burn-in chain thinned by tau_min / 2
with arviz's rank-normalised R-hat and ESS (walkers as chains;
:mod:`bayes_ves.inference.rank_stats`) - the chain the convergence check judged, so
the R-hat and ESS printed are the ones it passed.  The stored posterior is
thinned further to at most ``max_draws`` draws; the checks (:mod:`bayes_ves.inference.checks`) take the
residuals from the MAP's curve.  Neither the posterior predictive (the noise model's draws) nor the pointwise
log-likelihood (draws x points, for LOO and compare) is computed here: the result computes them on first use,
as for a loaded file (a Student-t fit's checks need the predictive, which it then keeps); so does the
``sample_stats`` of a fit by the deterministic path's grid or importance samplers (the full
posterior's density at its draws), which is then stored, and the arviz DataTree itself is built on the result's
first use of it.  The result records the model
specification and sampler settings (:func:`bayes_ves.inference.config.canonical`) next to
the priors.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd

from bayes_ves._version import __version__
from bayes_ves.curves.curve import depth_order, repeated_points
from bayes_ves.errors import ConvergenceWarning, IdentifiabilityWarning, PriorConflictWarning
from bayes_ves.inference.checks import baseline_checks, model_checks, tilt_gain
from bayes_ves.inference.config import ModelSpec, SamplerSettings, canonical
from bayes_ves.inference.engine import Chain
from bayes_ves.inference.rank_stats import rank_diagnostics
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.physics.indenters import indenter_to_dict
from bayes_ves.priors.parameters import PARAMETERS, unit
from bayes_ves.results.identify import identifiability, prior_conflicts
from bayes_ves.results.replay import force_group, predictive_arrays, predictive_draw_index
from bayes_ves.results.result import FitResult, summary_json
from bayes_ves.results.states import Amplitudes

__all__ = ["LYSIS_STRAIN", "LYSIS_TENSION", "build_result"]

#: Area strain above which lipid bilayers typically lyse (2-5 %): a warning, not a limit.
LYSIS_STRAIN = 0.03
#: Membrane tension [N/m] above which lipid bilayers lyse (about 5-10 mN/m): a pre-stress whose whole 90 % interval
#: lies above it is no intact vesicle's - a warning, not a limit.
LYSIS_TENSION = 10e-3


def _physical_chain(lpost: LogPosterior, chain: np.ndarray) -> dict[str, np.ndarray]:
    """Dict of physical arrays (walkers, steps) for every sampled parameter."""
    steps, walkers, ndim = chain.shape
    v = lpost.unpack(chain.reshape(-1, ndim))
    return {p.name: v[p.name].reshape(steps, walkers).T for p in lpost.params}


def _summary_rows(draws: dict[str, np.ndarray], map_v: dict[str, float]) -> pd.DataFrame:
    """The summary table of draws (chain, draw) by name: the numbers of ``arviz_stats.summary`` (sd with
    ddof 1; rank-normalised split R-hat; bulk ESS; tail ESS at arviz's ``stats.ci_prob``) from
    :mod:`bayes_ves.inference.rank_stats`, every parameter in one pass (arviz-stats' array functions loop over
    the parameters: a tenth of a white-noise fit)."""
    from arviz_base import rcParams

    names = list(draws)
    a = np.stack([np.asarray(draws[n], dtype=float) for n in names])         # (P, chain, draw)
    flat = a.reshape(len(names), -1)
    q05, q50, q95 = np.quantile(flat, [0.05, 0.5, 0.95], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ess_bulk, ess_tail, r_hat = rank_diagnostics(a, rcParams["stats.ci_prob"])
    return pd.DataFrame({
        "mean": flat.mean(axis=1), "sd": flat.std(axis=1, ddof=1), "median": q50, "q05": q05, "q95": q95,
        "map": [map_v[n] for n in names], "ess_bulk": ess_bulk, "ess_tail": ess_tail, "r_hat": r_hat,
        "unit": [unit(n) for n in names],
    }, index=pd.Index(names))


def build_result(curve, lpost: LogPosterior, spec: ModelSpec, settings: SamplerSettings, chain: Chain,
                 diag: dict, start: dict, seed: int, rng: np.random.Generator,
                 baseline: np.ndarray | None = None, *, deferred_lp=None,
                 peaks: np.ndarray | None = None, basis=None) -> FitResult:
    """The result of a fit (see the module docstring).

    ``baseline`` (steps, walkers) [N]: draws of a baseline that ``lpost`` integrates out, one beside each of
    ``chain.samples`` (the deterministic path drew them with the amplitudes); None draws them here from
    their conditional posterior given each stored draw.

    ``deferred_lp``: for a chain without ``log_prob`` (the deterministic path), a callable returning it
    (steps, walkers), called when the result's ``sample_stats`` is first used.  ``peaks`` (K, P): sampling
    vectors of the deterministic path's own candidates for the mode; the MAP is the best of them, the
    optimiser's start and the chain's best draw where its density is known.  ``basis``: the
    :class:`~bayes_ves.inference.linear.ContactBasis` of the curve and priors that the signal checks scanned, which
    the drift check (:func:`~bayes_ves.inference.checks.tilt_gain`) scans again rather than build its own."""
    samples, lps = chain.samples, chain.log_prob
    burn, thin = chain.burn, chain.thin
    post_chain = samples[burn:]
    # the MAP: the best of the optimiser, the deterministic path's candidates (the amplitudes and the noise scale
    # at their conditional mode at the marginal posterior's modes; above the best of the draws by 0.1-0.4 nats on
    # white-noise and AR(1) curves) and, where the chain's density is known, its best draw
    x_opt = lpost.pack(start)
    cands = [x_opt[None, :]] + ([np.atleast_2d(peaks)] if peaks is not None else [])
    if lps is not None:
        cands.append(samples.reshape(-1, samples.shape[2])[int(np.argmax(lps.reshape(-1)))][None, :])
    cands = np.vstack(cands)
    cands = cands[np.all(np.isfinite(cands), axis=1)]          # an amplitude's mode below zero has no log
    x_best = cands[int(np.argmax(lpost(cands)))]
    map_v = {name: float(a[0]) for name, a in lpost.unpack(x_best[None, :]).items()}

    # stored draws: thinned to at most max_draws
    nwalk = post_chain.shape[1]
    per_chain = max(1, min(post_chain.shape[0] // thin, settings.max_draws // nwalk))
    idx = np.linspace(0, post_chain.shape[0] - 1, per_chain).round().astype(int)
    stored = post_chain[idx]                                   # (draws, walkers, ndim)
    posterior = _physical_chain(lpost, stored)
    flat = stored.transpose(1, 0, 2).reshape(-1, stored.shape[2])          # chain-major
    if lpost.marginal_baseline is not None:
        # the integrated-out baseline: one draw from its conditional posterior per stored draw
        posterior["baseline"] = (lpost.baseline_draws(flat, rng).reshape(nwalk, per_chain) if baseline is None
                                 else np.ascontiguousarray(np.asarray(baseline, dtype=float)[burn:][idx].T))
        map_v["baseline"] = float(lpost.baseline_draws(x_best, None)[0])
    # the summary: of the chain the convergence check judged (thinned by tau_min / 2), the integrated-out baseline
    # of the stored draws; where those are the chain (the deterministic paths' draws) in one pass (a second pass
    # and its concatenation cost 4 ms, a tenth of a white-noise fit)
    if thin == 1 and per_chain == post_chain.shape[0]:
        summary = _summary_rows(posterior, map_v)
    else:
        summary = _summary_rows(_physical_chain(lpost, post_chain[::thin]), map_v)
        if lpost.marginal_baseline is not None:
            summary = pd.concat([summary, _summary_rows({"baseline": posterior["baseline"]}, map_v)])
    lp_stored = None if lps is None else lps[burn:][idx].T
    # the deterministic path's density at the draws: computed when the result's datatree is first used
    pending = None if lps is not None else {
        "sample_stats": lambda: _lp_group(np.asarray(deferred_lp())[burn:][idx].T)}
    fm = lpost.force_model
    record = {
        "indenter": indenter_to_dict(fm.indenter), "noise": lpost.noise, "baseline": lpost.priors.baseline is not None,
        "tilt": lpost.priors.get("tilt") is not None,
        "seed": int(seed), "bayes_ves_version": __version__, "source": curve.source,
        "steps": list(curve.steps), "truth": curve.truth, "curve_radius": curve.radius,
        "curve_radius_sd": curve.radius_sd, "sampled": diag.get("sampled", lpost.names), "fixed": lpost.fixed,
        "integrated_out": diag["linear"]["integrated_out"]
        if Amplitudes.of(diag.get("linear", {}).get("method")) is Amplitudes.INTEGRATED
        else ([] if lpost.marginal_baseline is None else ["baseline"]),
        "model": fm.name, "force_model": fm.to_dict(), "model_spec": canonical(spec),
        "sampler_settings": canonical(settings), "initial_estimate": start,
        "predictive": {"seed": int(seed), "n_predictive": int(settings.n_predictive)},
        "units": {n: PARAMETERS[n].unit for n in posterior},
    }
    attrs = {"priors": json.dumps(lpost.priors.to_dict()), "settings": json.dumps(record, default=float)}
    # the checks: residuals from the MAP's curve, whitened at the posterior medians of the noise parameters
    # (a fixed noise parameter - rho = Fixed(0.9) - at its value: the draws do not carry it)
    med = {**{k: np.array([float(val)]) for k, val in lpost.fixed.items()},
           **{k: np.array([np.median(a)]) for k, a in posterior.items()}}
    v_map = lpost.unpack(x_best[None, :])
    if lpost.marginal_baseline is not None:
        v_map["baseline"] = np.array([map_v["baseline"]])
    model_curve = lpost.mean_force(v_map)[0][0]
    # the posterior predictive (evenly spaced stored draws of every walker, noise from a recorded seed) is derived
    # on first use by bayes_ves.results.replay, as for a loaded file; only a noise model without a normal one-step
    # predictive needs its replicates for the checks, which then keep them
    drawn = {}

    def replicates() -> np.ndarray:
        drawn["pick"] = predictive_draw_index(per_chain, nwalk, settings.n_predictive)
        drawn["yrep"] = predictive_arrays(lpost, posterior, drawn["pick"], seed)[1]
        return drawn["yrep"]

    diag["checks"] = model_checks(curve.force, model_curve, lpost.noise_model, med, replicates=replicates)
    base = baseline_checks(curve.depth, curve.force, model_curve,
                           map_v["d0"], tilt_fitted="tilt" in lpost.priors and not lpost.priors["tilt"].fixed,
                           tilt_gain=tilt_gain(lpost, basis))
    diag["checks"]["warnings"] += base.pop("warnings")
    diag["checks"]["baseline"] = base
    depends = {a: ("d0", *fm.geometry()) for a in fm.amplitudes}
    diag["identifiability"] = identifiability(posterior, lpost.params, depends=depends)
    flagged = [f["message"] for f in diag["identifiability"].values() if f["warn"]]
    warns = _warnings(summary, diag, lpost, map_v) + diag["checks"].pop("warnings")
    for w in warns:
        warnings.warn(w, ConvergenceWarning, stacklevel=4)
    for w in flagged:
        warnings.warn(w, IdentifiabilityWarning, stacklevel=4)
    conflicts = prior_conflicts(posterior, lpost.params)
    for w in conflicts:
        warnings.warn(w, PriorConflictWarning, stacklevel=4)
    warns += flagged + conflicts

    def tree():
        # the arviz DataTree, built on the result's first use of it (see FitResult): the predictive the checks
        # judged, where they needed one (the same arrays replay derives); the pointwise log-likelihood (draws x
        # points, for LOO) is computed on first use, by bayes_ves.results.replay as for a loaded file
        dt = _datatree(posterior, lp_stored, curve)
        if drawn:
            dt["posterior_predictive"] = force_group(drawn["yrep"].astype(np.float32), draw=drawn["pick"])
        dt.attrs["summary"] = summary_json(result.summary)
        dt.attrs["diagnostics"] = json.dumps(result.diagnostics)
        dt.attrs["warnings"] = json.dumps(result.warnings)
        return dt

    result = FitResult(datatree=tree, summary=summary, diagnostics=diag, warnings=warns, pending=pending,
                       attrs=attrs)
    return result


def _sample_group(xr, attrs: dict, values: dict[str, np.ndarray]):
    """A (chain, draw) group of arrays (chains, draws) by name, as ``arviz_base.from_dict`` makes it (integer
    chain and draw coordinates from 0, arviz's attributes) without its per-variable conventions pass (a tenth of
    a white-noise fit)."""
    n_chain, n_draw = next(iter(values.values())).shape
    return xr.Dataset({k: (("chain", "draw"), a) for k, a in values.items()},
                      coords={"chain": np.arange(n_chain), "draw": np.arange(n_draw)},
                      attrs={**attrs, "sample_dims": ["chain", "draw"]})


def _datatree(posterior, lp, curve):
    """The stored groups of a fit's arviz DataTree (see bayes_ves.results.result), as ``arviz_base.from_dict``
    makes them; ``lp`` (chains, draws) None leaves ``sample_stats`` out (:func:`_lp_group` makes it later)."""
    import xarray as xr
    from arviz_base import make_attrs

    attrs = make_attrs()
    obs = {"obs": np.arange(curve.n_points)}
    groups = {"posterior": _sample_group(xr, attrs, posterior),
              **({} if lp is None else {"sample_stats": _sample_group(xr, attrs, {"lp": lp})}),
              "observed_data": xr.Dataset({"force": (("obs",), np.asarray(curve.force))}, coords=obs,
                                          attrs={**attrs, "sample_dims": []}),
              "constant_data": xr.Dataset({"depth": (("obs",), np.asarray(curve.depth))}, coords=obs,
                                          attrs={**attrs, "sample_dims": []})}
    return xr.DataTree.from_dict(groups)


def _lp_group(lp: np.ndarray):
    """The ``sample_stats`` group (chains, draws) of :func:`_datatree`, on its own."""
    import xarray as xr
    from arviz_base import make_attrs

    return xr.DataTree(_sample_group(xr, make_attrs(), {"lp": lp}))


def _mode_warnings(summary: pd.DataFrame, scan: dict | None, *, deterministic: bool = False) -> list[str]:
    """A second basin of the start scan (:func:`bayes_ves.inference.start.scan_marginal`) that the posterior's
    90 % intervals leave out: the walkers explored one mode of a posterior that may have two (the deterministic
    path weighed both basins: the other holds too little mass for the intervals)."""
    out = []
    radius_free = "radius" in summary.index
    for m in (scan or {}).get("other_modes", []):
        outside = [name for name in ("d0", "radius") if name in summary.index
                   and not summary.loc[name, "q05"] <= m[name] <= summary.loc[name, "q95"]]
        if outside:
            gap = scan["best"]["log_post"] - m["log_post"]
            where = f"d0 = {m['d0']:.3g} m" + (f", radius = {m['radius']:.3g} m" if radius_free else "")
            what = ("the deterministic path weighed both basins, this one below the intervals' mass" if deterministic
                    else "the walkers explored one mode")
            fix = ("measure the radius (CLI --radius), record a longer baseline, or narrow the d0 prior" if radius_free
                   else "record a longer baseline before contact, or narrow the d0 prior")
            out.append(f"the posterior may have a second mode at {where} (log posterior {gap:.1f} below the best in "
                       f"the start scan, outside the 90 % interval of {' and '.join(outside)}): {what}; the data do "
                       f"not pin the contact{' and the radius' if radius_free else ''} down - {fix}")
            break
    return out


#: The smallest |rank correlation| of depth with stored position at which an order-following noise model (AR(1))
#: is not warned of: an approach curve is 1 (or -1), one with a depth readout jittering by a sample spacing 0.99+,
#: a shuffled one about 0.
ORDER_MIN = 0.9


def _warnings(summary: pd.DataFrame, diag: dict, lpost: LogPosterior, map_v: dict) -> list[str]:
    """Convergence warnings consistent with the engine's rule, and the physics of the deepest point."""
    out = [diag["linear"]["warning"]] if diag.get("linear", {}).get("warning") else []
    if not diag["converged"]:
        taus = [t for t in diag["tau"].values() if t is not None]
        need = f"{diag['tau_factor']:.0f} x tau = {diag['tau_factor'] * max(taus):.0f}" if taus else \
            f"{diag['tau_factor']:.0f} x tau"
        out.append(f"not converged within max_steps={diag['max_steps']}: N = {diag['n_steps']} steps; "
                   f"failed: {diag.get('failed') or 'see diagnostics'} (the rule: N >= {need}, tau growing by < "
                   f"{diag['tau_rtol']:.0%}, R-hat <= {diag['max_rhat']}, ESS >= {diag['min_ess']:.0f}); "
                   "raise max_steps")
        sampled = {p.name for p in lpost.params}
        for name, r in summary.iterrows():
            if name not in sampled:
                continue
            if r["r_hat"] > diag["max_rhat"]:
                out.append(f"r_hat of {name} is {r['r_hat']:.3f} > {diag['max_rhat']}")
            if r["ess_bulk"] < diag["min_ess"] or r["ess_tail"] < diag["min_ess"]:
                out.append(f"effective sample size of {name} is low (bulk {r['ess_bulk']:.0f}, "
                           f"tail {r['ess_tail']:.0f} < {diag['min_ess']:.0f})")
    by_emcee = diag.get("method", {}).get("method", "emcee") == "emcee"
    out += _mode_warnings(summary, diag.get("start_scan"), deterministic=not by_emcee)
    if not by_emcee and diag["method"].get("draws_warning"):      # the draws' Monte Carlo error above its limit
        out.append(diag["method"]["draws_warning"])
    if by_emcee and not 0.15 <= diag["acceptance"] <= 0.7:
        out.append(f"mean acceptance fraction {diag['acceptance']:.2f} is outside [0.15, 0.7]")
    # geometry: a spherical probe as large as the vesicle is more likely swapped or mistyped radii
    probe = getattr(lpost.force_model.indenter, "radius", None)
    ves = lpost.fixed.get("radius")
    if probe is not None and ves is not None and probe >= ves:
        out.append(f"the spherical probe (radius {probe * 1e6:.3g} µm) is as large as or larger than the vesicle "
                   f"(radius {ves * 1e6:.3g} µm): check the two radii and their units (CLI --sphere is the probe's "
                   "radius, --radius the vesicle's; colloidal probes are usually 1-10 µm); the tension model holds "
                   "for any size ratio, but such a pairing is usually a mistake")
    # data: points that repeat others exactly (a curve concatenated with itself) count twice and narrow the intervals
    # (the text loader refuses such a file; an array given to ForceCurve is taken as it is)
    curve = lpost.curve
    repeated = repeated_points(curve.depth, curve.force)
    if repeated:
        out.append(f"{repeated} of {curve.n_points} points repeat another point exactly (the same depth and force): "
                   "each counts as a measurement of its own, which narrows the intervals - a curve joined to a copy "
                   "of itself? Fit one copy (the text loader refuses such a file; np.unique(..., axis=0) removes "
                   "the copies)")
    # data: a noise model whose correlation follows the stored order, on points stored out of depth order
    order = depth_order(curve.depth) if lpost.noise_model.ordered else 1.0
    if abs(order) < ORDER_MIN:
        out.append(f"the points are not stored in depth order (the rank correlation of depth with position is "
                   f"{order:.2f}): noise={lpost.noise!r} correlates neighbours in the stored order, so its correlation "
                   "and the intervals describe that order, not the curve - sort the points by depth "
                   "(order = np.argsort(depth)) or fit noise='gp', whose correlation follows the depth")
    # physics: a pre-stress no intact bilayer holds (a cell, the substrate, a wrong radius or indenter)
    if "T0" in summary.index and summary.loc["T0", "q05"] > LYSIS_TENSION:
        out.append(f"T0's 90 % interval [{summary.loc['T0', 'q05'] * 1e3:.3g}, {summary.loc['T0', 'q95'] * 1e3:.3g}] "
                   f"mN/m lies above the tension at which lipid bilayers lyse (about 5-10 mN/m): no intact vesicle "
                   "holds it - the curve is probably not of a vesicle (a cell, the substrate), or the radius or the "
                   "indenter is wrong (check their units)")
    # physics: the strain at the deepest point for the MAP parameters
    deepest = float(np.max(lpost.curve.depth) - map_v["d0"])
    if deepest > 0:
        eps = lpost.force_model.area_strain(deepest, map_v)
        if eps is not None:
            diag["max_area_strain"] = eps
            if eps > LYSIS_STRAIN:
                out.append(f"the area strain at the deepest point is {eps:.1%}, past typical lysis strains "
                           f"(2-5 %): the membrane may have ruptured; consider cropping the curve")
    return out
