"""Fit one force curve: the start (:mod:`bayes_ves.inference.start`), the deterministic path or the MCMC
engine, the amplitudes drawn after it (:mod:`bayes_ves.inference.amplitudes`), the result.

The sampler only sees a log-probability callable (:class:`LogPosterior`);
nothing here knows the physics.  :func:`fit` takes the simple keyword form;
it builds a :class:`~bayes_ves.inference.config.ModelSpec` and
:class:`~bayes_ves.inference.config.SamplerSettings` and calls :func:`fit_spec`.

0. No-signal checks (:mod:`bayes_ves.inference.signal_checks`): a curve without an
   indentation, with the wrong sign or an impossible force scale is refused.
1. Start: scan the contact offset d0 over its prior range; for each d0 the
   force is linear in its amplitudes (T0, K_A; or E), so a non-negative least
   squares (closed form; baseline profiled out) gives the best amplitudes.  The
   noise model estimates its parameters from those residuals.
2. For Gaussian noise models (white, AR(1), the Gaussian processes) the amplitudes
   and the baseline are integrated out exactly (:mod:`bayes_ves.inference.marginal`): a
   Nelder-Mead polish of the marginal posterior, a finite-difference Hessian there
   (steps from :data:`bayes_ves.priors.parameters.PARAMETERS`) for the walkers, then
   :func:`bayes_ves.inference.engine.run` (emcee, DE moves) on the contact offset, geometry
   and noise only, until the convergence rule of :mod:`bayes_ves.inference.engine` holds or
   ``max_steps``.  The amplitudes are then drawn exactly from their conditional
   posterior with an importance correction for their priors (Pareto-k checked) and
   resampled.  An amplitude within a few sd of zero stays sampled; when the weights
   are unreliable everything is sampled directly, with a warning.  Other noise models
   (Student-t) and ``SamplerSettings(linear="sample")`` sample every parameter.
3. :func:`bayes_ves.inference.posterior.build_result`: summary, stored draws, predictive,
   checks, warnings.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError, ComputationError, ConvergenceWarning
from bayes_ves.inference import engine, marginal, quadrature
from bayes_ves.inference.amplitudes import AmplitudeRhat, draw_linear
from bayes_ves.inference.config import DEFAULT, FROM_CURVE, ModelSpec, SamplerSettings
from bayes_ves.inference.linear import contact_basis
from bayes_ves.inference.posterior import LYSIS_STRAIN, build_result
from bayes_ves.inference.signal_checks import check_force_range, check_signal
from bayes_ves.inference.start import initial_estimate, initial_walkers, polish_estimate, polish_marginal, scan_marginal
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.noise import DEFAULT_NOISE
from bayes_ves.physics.indenters import Indenter
from bayes_ves.priors.collection import Priors
from bayes_ves.results.result import FitResult
from bayes_ves.results.states import Amplitudes, PosteriorPath

__all__ = ["FROM_CURVE", "LYSIS_STRAIN", "ConvergenceWarning", "fit", "fit_spec", "initial_estimate",
           "posterior_for"]


# -- the fit ---------------------------------------------------------------------------
def posterior_for(curve: ForceCurve, spec: ModelSpec) -> LogPosterior:
    """The log-posterior of ``curve`` under the model ``spec``."""
    if not isinstance(curve, ForceCurve):
        raise BadValueError(f"curve must be a ForceCurve, got {type(curve).__name__}")
    pri = spec.priors_for(curve)
    return LogPosterior(curve, spec.force_model_for(curve, pri), pri, noise=spec.noise)


def _seed_value(seed) -> int:
    """The run's integer seed: ``seed`` itself, one draw from a Generator, or a fresh random one (None)."""
    if seed is None:
        return int(np.random.default_rng().integers(2**31 - 1))
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(2**31 - 1))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise BadValueError(f"seed={seed!r}: expected a non-negative integer, a numpy.random.Generator or None")
    return int(seed)


def fit_spec(curve: ForceCurve, spec: ModelSpec, settings: SamplerSettings | None = None, *,
             seed: int | np.random.Generator | None = None, progress: bool = False) -> FitResult:
    """Posterior of one curve under the model ``spec``, sampled as ``settings`` say.

    Parameters
    ----------
    curve : ForceCurve
    spec : ModelSpec
    settings : SamplerSettings, optional
    seed : int or numpy.random.Generator, optional
        Makes the run reproducible; drawn at random (and recorded) if omitted.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    FitResult
    """
    settings = settings or SamplerSettings()
    seed = _seed_value(seed)
    lpost = posterior_for(curve, spec)
    if settings.nwalkers is not None and settings.nwalkers < 2 * lpost.ndim:
        raise BadValueError(f"nwalkers={settings.nwalkers} must be at least 2 x {lpost.ndim} parameters "
                            f"({lpost.names})")
    rng = np.random.default_rng(seed)
    max_steps = settings.max_steps or spec.noise_class().default_max_steps
    rule = engine.Rule(max_steps=max_steps, check_every=settings.check_every, tau_factor=settings.tau_factor,
                       tau_rtol=settings.tau_rtol, max_rhat=settings.max_rhat, min_ess=settings.min_ess)
    t_start = time.perf_counter()
    check_force_range(curve)                       # the force's unit first: its message names the likely mistake
    # one basis for the signal check's scans and the start's (their minima: coarse to fine)
    basis = contact_basis(lpost.force_model, lpost.priors, curve.depth, curve.force, coarse=True)
    signal = check_signal(lpost, basis=basis)
    start = initial_estimate(lpost, polish=False, basis=basis)
    linear = {"method": Amplitudes.SAMPLED}
    mpost = None
    scan = None
    path = {"method": PosteriorPath.EMCEE, "requested": settings.method}
    if settings.linear == "integrate" and marginal.integrable(lpost):
        mpost = marginal.MarginalPosterior(lpost)
        # a noise model with a profiled parameter (the Gaussian process) on the deterministic path: the contact
        # offset only - the scan runs at the least-squares start's noise (a GP at two point spacings: white),
        # where the waves make basins of their own, and that path searches the contact at its own start; the
        # whole scan before emcee, as for method="emcee"
        quick = settings.method != "emcee" and spec.noise_class().profiled is not None
        scanned, scan = scan_marginal(mpost, start, radii=not quick)
        if settings.method != "emcee":
            det = _deterministic(curve, lpost, mpost, spec, settings, start, scanned, scan, seed, rng, t_start,
                                 signal, basis)
            if isinstance(det, FitResult):
                return det
            path["fallback"] = det
            if quick:
                scanned, scan = scan_marginal(mpost, start)
            # the fallback is the emcee fit of this seed (method="emcee" gives the same draws): the random
            # numbers the deterministic path used are not carried into the chain's start
            rng = np.random.default_rng(seed)
        # polish from the least-squares start and from the scan's best node; keep the better
        cands = [polish_marginal(mpost, start)] + ([polish_marginal(mpost, scanned)] if scanned is not start else [])
        start = max(cands, key=lambda c: float(mpost(mpost.pack(c)[None, :])[0]))
        near_zero = marginal.to_sample(mpost, start)
        if near_zero:
            # the first with a prior above zero enters by quadrature (exact; the quadrature is in log a), any
            # other stays sampled (a prior floored at zero, T0 ~ Uniform(0, ...), asked for exact= and raised)
            exact = next((a for a in near_zero if mpost.priors[a].lo > 0), None)
            mpost = marginal.MarginalPosterior(lpost, exact=exact, sample=tuple(a for a in near_zero if a != exact))
            for a in mpost.sampled_amplitudes:          # sampled from a start inside its prior (least squares: < 0)
                p, eps = mpost.priors[a], 1e-3
                if not p.lo < start[a] < p.hi:
                    span = p.hi - p.lo
                    start = {**start, a: float(np.clip(start[a], p.lo + eps * span, p.hi - eps * span))}
            start = polish_marginal(mpost, start)
    elif settings.method != "emcee":
        path["fallback"] = ("the amplitudes cannot be integrated out (noise={!r}{})".format(
            lpost.noise, ", linear='sample'" if settings.linear != "integrate" else ""))
    if settings.method == "quadrature":
        raise ComputationError(f"method='quadrature' does not apply to this curve: {path['fallback']}; use "
                               "method='auto' (CLI --method auto) to fall back to emcee, or method='emcee'")
    if mpost is not None:
        nwalkers = settings.walkers_for(mpost.ndim, True)
        p0 = initial_walkers(mpost, mpost.pack(start), nwalkers, rng)
        check = AmplitudeRhat(mpost, rng, settings.max_rhat)
        chain = engine.run(mpost.with_conditional, p0, seed=seed, rule=rule, progress=progress, accept=check,
                           blobs=mpost.blob_size)
        diag = chain.diagnostics(mpost.names)
        if chain.converged and check.draws is not None:
            draws, linear = check.draws, check.info          # the draws the check judged
        else:
            draws, linear = draw_linear(mpost, chain.posterior(), rng, chain.posterior_blobs())
        if draws is None or linear["importance_ess"] < settings.min_ess:
            bound = draws is None or not linear["pareto_k"] <= marginal.PARETO_K_MAX
            cause = ("their posterior presses on a prior bound" if bound else
                     "too few effective draws (a chain cut short by max_steps, or a min_ess above the draws a "
                     "chain this long gives)")
            linear["warning"] = (
                f"the importance weights of the integrated-out {', '.join(mpost.linear)} are unreliable "
                f"(Pareto k = {linear['pareto_k']:.2f}, limit {marginal.PARETO_K_MAX}; importance ESS "
                f"{linear['importance_ess']:.0f}, need {settings.min_ess:.0f}): {cause}; sampled them directly "
                "instead")
            linear["method"] = Amplitudes.FELL_BACK
        else:
            D, W, _ = draws.shape
            lp = lpost(draws.reshape(D * W, -1)).reshape(D, W)
            chain = dataclasses.replace(chain, samples=draws, log_prob=lp, burn=0, thin=1, blobs=None)
    if linear["method"] is not Amplitudes.INTEGRATED:
        if linear["method"] is Amplitudes.SAMPLED:
            start = polish_estimate(lpost, start)
        nwalkers = settings.walkers_for(lpost.ndim, False)
        p0 = initial_walkers(lpost, lpost.pack(start), nwalkers, rng)
        chain = engine.run(lpost, p0, seed=seed, rule=rule, progress=progress)
        diag = chain.diagnostics(lpost.names)
    diag["linear"] = linear
    diag["method"] = path
    diag["start_scan"] = scan
    diag["sampled"] = mpost.names if linear["method"] is Amplitudes.INTEGRATED else lpost.names
    diag["wall_time_s"] = time.perf_counter() - t_start
    diag["n_walkers"] = nwalkers
    diag["signal"] = signal
    return build_result(curve, lpost, spec, settings, chain, diag, start, seed, rng, basis=basis)


def _deterministic(curve, lpost, mpost, spec, settings, start, scanned, scan, seed, rng, t_start, signal, basis):
    """The deterministic path (:mod:`bayes_ves.inference.quadrature`): a FitResult, or the reason (str) it did
    not apply or its diagnostics failed."""
    starts = [scanned, start]
    for m in (scan or {}).get("other_modes", []):
        node = {**scanned, "d0": m["d0"]}
        if "radius" in mpost.names:
            node["radius"] = m["radius"]
        starts.append(node)
    out = quadrature.posterior(mpost, starts, rng, n_draws=max(1000, settings.max_draws))
    if not out.ok:
        return out.reason
    n_chains, n_all = 4, len(next(iter(out.values.values())))
    D = n_all // n_chains
    kept = {name: np.asarray(a)[:D * n_chains] for name, a in out.values.items()}      # equal weights

    def as_chains(a):                                       # (n_chains * D, ...) -> (D, n_chains, ...)
        return np.ascontiguousarray(np.swapaxes(a.reshape(n_chains, D, *a.shape[1:]), 0, 1))

    samples = as_chains(mpost.full_rows(kept))
    rule = engine.Rule(max_steps=1)
    # the full posterior's density at the draws (sample_stats.lp): the importance paths know it from the Gaussian
    # blocks they drew the amplitudes from (no Gram matrix more: 0.2 s of a 2 s GP fit); with it the best draw
    # joins the MAP's candidates (the nested sampler's own candidates missed it on 6 of 15 GP curves, by up to
    # 3.8 nats).  The grid's draws come from cells (their blocks interpolated): there from the draws' Gram
    # matrices, on first use of the result's datatree or a file write (1000 Gram rows, 15-20 ms of a 100 ms
    # white-noise fit; the grid's own candidates for the MAP beat the best draw on every curve tried)
    deferred = out.lp is None
    lp = None if deferred else as_chains(np.asarray(out.lp)[:D * n_chains])
    chain = engine.Chain(samples=samples, log_prob=lp, tau=np.full(samples.shape[2], np.nan), converged=True,
                         burn=0, thin=1, rule=rule)
    rec = out.record
    diag = {"converged": True, "n_steps": 0, "burn": 0, "thin": 1, "tau": {n: None for n in lpost.names},
            "tau_history": [], "acceptance": math.nan, "acceptance_per_walker": [], "tau_factor": settings.tau_factor,
            "tau_rtol": settings.tau_rtol, "max_steps": 0, "max_rhat": settings.max_rhat, "min_ess": settings.min_ess,
            "rhat_check": None, "ess_check": None, "repairs": [], "failed": "",
            "method": {**rec, "method": PosteriorPath(rec["path"]), "requested": settings.method},
            "linear": {"method": Amplitudes.INTEGRATED, "integrated_out": [*mpost.linear, mpost.noise_model.scale],
                       "kept_sampled": [], "by_quadrature": None, "pareto_k": rec["pareto_k"],
                       "importance_ess": rec["importance_ess"], "n_draws": int(n_all),
                       "zero_weight_fraction": 0.0},
            "start_scan": scan, "sampled": list(quadrature.ScaleMarginal(mpost).names),
            "wall_time_s": time.perf_counter() - t_start, "n_walkers": n_chains, "signal": signal}
    # the baseline drawn with the amplitudes (a Gaussian process integrates it out of lpost: drawn again otherwise)
    base = as_chains(kept["baseline"]) if lpost.marginal_baseline is not None and "baseline" in kept else None
    return build_result(curve, lpost, spec, settings, chain, diag, start, seed, rng, baseline=base,
                        deferred_lp=(lambda: as_chains(mpost.full_log_posterior(kept))) if deferred else None,
                        peaks=mpost.full_rows(out.peaks) if out.peaks is not None else None, basis=basis)


def fit(curve: ForceCurve, *, radius=FROM_CURVE, radius_sd: float | None = None,
        indenter: Indenter | None = None, half_angle_sd_deg: float | None = None,
        priors: Priors | None = None, noise: str = DEFAULT_NOISE, baseline: bool = True, tilt: bool = True,
        model: str = "tension", seed: int | np.random.Generator | None = None, nwalkers: int | None = DEFAULT,
        max_steps: int | None = DEFAULT, check_every: int = DEFAULT,
        tau_factor: float = DEFAULT, tau_rtol: float = DEFAULT, max_rhat: float = DEFAULT, min_ess: float = DEFAULT,
        max_draws: int = DEFAULT, n_predictive: int = DEFAULT, linear: str = DEFAULT, method: str = DEFAULT,
        progress: bool = False) -> FitResult:
    """Posterior of T0 and K_A (with contact offset and noise) for one force curve.

    Parameters
    ----------
    curve : ForceCurve
        Depth relative to a first contact estimate [m] and force [N].
    radius : float, str or None, optional
        Vesicle radius [m] (or a string with a unit, "11.4um").  Default: the
        curve's ``radius``.  ``None`` (or "unknown") means "not measured" and
        samples it under a log-uniform 2-50 µm prior.
    radius_sd : float, optional
        Uncertainty of a measured radius [m]: the radius is then sampled under
        a normal prior.  Default: the curve's ``radius_sd``.
    indenter : Indenter, optional
        ``Cone(theta)``, ``Sphere(radius)`` or ``FlatPlate()``.  Default: the
        curve's indenter, else ``Cone(18)``.
    half_angle_sd_deg : float, optional
        Uncertainty of the cone's half-angle [deg]: sampled under a normal
        prior truncated to [10°, 40°].
    priors : Priors, optional
        Replace the defaults (:mod:`bayes_ves.priors.parameters`).  ``radius``, ``radius_sd``,
        ``half_angle_sd_deg``, ``baseline=False`` and ``tilt=False`` given with it must agree with it
        (a disagreement raises BadValueError naming both).
    noise : {"gp", "gaussian", "student", "ar1", "gp_ripple"}
        A noise model of :data:`bayes_ves.noise.NOISE_MODELS`.  Default "gp"
        (:data:`~bayes_ves.noise.DEFAULT_NOISE`): white noise plus a Matérn-3/2
        Gaussian process along the depth (celerite2), the model calibrated on
        curves with the smooth waves and drift of real ones; it nests white noise
        as its amplitude goes to zero.  "gaussian": white noise only, for clean
        data (faster; on wavy curves its intervals are far too
        narrow).  "student": Student-t (outliers); "ar1": AR(1) along the curve;
        "gp_ripple": the GP plus an SHO term (interference ripple).
    baseline : bool
        Fit a constant baseline offset b [N].
    tilt : bool
        Fit a baseline tilt b' [N/m] (the baseline's slope along the depth axis: drift, virtual
        deflection) with the offset; on by default.  Both are integrated out exactly for Gaussian
        noise models.  ``tilt=False`` (CLI ``--no-tilt``) for curves whose baseline was levelled.
    model : {"tension", "hertz"}
        A force model of :data:`bayes_ves.models.FORCE_MODELS`: the tension-based
        membrane model, or Hertz/Sneddon (Young's modulus E; a cone or a sphere;
        for comparison with :func:`bayes_ves.results.compare.compare`).
    seed : int or numpy.random.Generator, optional
        Makes the run reproducible; drawn at random (and recorded) if omitted.  A Generator gives
        the run's integer seed (one draw from it, recorded in the result).
    nwalkers : int, optional
        emcee walkers (>= 2 x the number of sampled parameters); default 32, or
        max(12, 2 x sampled parameters + 4) when the amplitudes are integrated out.
    max_steps : int, optional
        Cap on steps (default 20000; 60000 for GP noise).
    check_every, tau_factor, tau_rtol, max_rhat, min_ess
        The convergence rule (:mod:`bayes_ves.inference.engine`): N >= tau_factor x tau, the
        largest tau no longer growing by tau_rtol, R-hat <= max_rhat, bulk ESS >= min_ess
        (defaults 100, 50, 0.05, 1.01, 400).  Every setting from ``nwalkers`` to ``method`` left out
        takes its default from :class:`~bayes_ves.inference.config.SamplerSettings`, the one place they are
        written.
    max_draws : int
        Posterior draws stored (all walkers together).
    n_predictive : int
        Posterior-predictive replicates stored (for plots and checks).
    linear : {"integrate", "sample"}
        "integrate": for Gaussian noise models, integrate T0, K_A (or E) and the
        baseline out exactly and draw them afterwards (:mod:`bayes_ves.inference.marginal`);
        "sample": sample them with the other parameters.
    method : {"auto", "quadrature", "emcee"}
        "auto" (default): the deterministic path (:mod:`bayes_ves.inference.quadrature`; the noise scale
        integrated out analytically, then a grid over 1-2 parameters or Pareto-smoothed importance
        sampling over more, each with its own error estimate) where it applies and its diagnostics
        pass, else emcee; ``result.diagnostics["method"]`` and the summary say which ran and why.
        "quadrature": the deterministic path or a ComputationError naming why not; "emcee": the
        MCMC engine (:mod:`bayes_ves.inference.engine`) always.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    FitResult
    """
    spec = ModelSpec(indenter=indenter, model=model, noise=noise, radius=radius, radius_sd=radius_sd,
                     half_angle_sd_deg=half_angle_sd_deg, baseline=baseline, tilt=tilt, priors=priors)
    settings = SamplerSettings.with_defaults(
        nwalkers=nwalkers, max_steps=max_steps, check_every=check_every, tau_factor=tau_factor, tau_rtol=tau_rtol,
        max_rhat=max_rhat, min_ess=min_ess, max_draws=max_draws, n_predictive=n_predictive, linear=linear,
        method=method)
    return fit_spec(curve, spec, settings, seed=seed, progress=progress)
