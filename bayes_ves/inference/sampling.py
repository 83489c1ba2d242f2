"""Fit one force curve: deterministic start, the MCMC engine, the result.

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
from bayes_ves.inference.config import DEFAULT, FROM_CURVE, ModelSpec, SamplerSettings
from bayes_ves.inference.linear import baseline_fit, scan_contact
from bayes_ves.inference.posterior import LYSIS_STRAIN, build_result
from bayes_ves.inference.signal_checks import check_signal
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.physics.indenters import Indenter
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.parameters import PARAMETERS
from bayes_ves.results.result import FitResult
from bayes_ves.results.states import Amplitudes, PosteriorPath

__all__ = ["FROM_CURVE", "LYSIS_STRAIN", "ConvergenceWarning", "fit", "fit_spec", "initial_estimate",
           "posterior_for"]


# -- deterministic start -----------------------------------------------------------
def initial_estimate(lpost: LogPosterior, *, polish: bool = True) -> dict[str, float]:
    """Deterministic point estimate: d0 scan with linear least squares, then (``polish``) Nelder-Mead.

    Returns physical values of every parameter (the approximate MAP).
    """
    pri, curve, fm = lpost.priors, lpost.curve, lpost.force_model
    scan = scan_contact(fm, pri, curve.depth, curve.force)
    k = scan.best
    amps = (scan.a[k], scan.c[k])[:scan.n_amplitudes]
    start = {"d0": scan.d0[k], **scan.geometry, **dict(zip(fm.amplitudes, amps, strict=True))}
    resid = curve.force - scan.a[k] * scan.G[k] - scan.c[k] * scan.H[k]
    base = baseline_fit(resid, pri, curve.depth)
    start.update(base)
    resid = resid - base.get("baseline", 0.0) - base.get("tilt", 0.0) * curve.depth
    start.update(lpost.noise_model.start(resid, pri))
    # keep the start strictly inside the prior support of log10 parameters
    for name in list(start):
        p = pri.get(name)
        if p is not None and PARAMETERS[name].log10 and not p.fixed:
            start[name] = float(np.clip(start[name], p.lo * 1.001, p.hi * 0.999))
    x0 = lpost.pack(start)
    if not np.isfinite(lpost(x0[None, :])[0]):
        raise BadValueError(f"the initial estimate {start} has zero posterior density; check priors and units")
    return _polish(lpost, start) if polish else {**start, **lpost.fixed}


def _nelder_mead(post, x0: np.ndarray) -> np.ndarray:
    """Nelder-Mead from x0 on the log-posterior callable ``post``; the better of the two."""
    from scipy.optimize import minimize

    def nlp(x):
        v = post(x[None, :])[0]
        return -v if np.isfinite(v) else 1e300

    res = minimize(nlp, x0, method="Nelder-Mead",
                   options={"maxiter": 4000, "maxfev": 8000, "xatol": 1e-10, "fatol": 1e-9, "adaptive": True})
    return res.x if res.fun <= nlp(x0) else x0


def _polish(lpost: LogPosterior, start: dict) -> dict[str, float]:
    """Nelder-Mead on the full log-posterior from ``start``."""
    best = _nelder_mead(lpost, lpost.pack(start))
    return {name: float(v[0]) for name, v in lpost.unpack(best[None, :]).items()}


def _polish_marginal(mpost, start: dict) -> dict[str, float]:
    """Nelder-Mead on the marginal posterior (the non-linear parameters), the amplitudes and baseline
    then at their conditional mean (amplitudes kept inside their priors)."""
    x = _nelder_mead(mpost, mpost.pack(start))
    v = mpost.unpack(x[None, :])
    mean, _, _ = mpost.conditional(v)
    out = {name: float(a[0]) for name, a in v.items()}
    for k, name in enumerate(mpost.linear):
        val = float(mean[0, k])
        p = mpost.priors[name]
        if name not in marginal.NUISANCE:
            val = float(np.clip(val, p.lo * 1.001 if p.lo > 0 else p.lo, p.hi * 0.999))
        out[name] = val
    for name in marginal.NUISANCE:
        if name in start and name not in out:
            out[name] = start[name]
    return out


#: A second basin of the start scan within this many nats of the best is reported (a possible mode).
SECOND_MODE_NATS = 5.0


def _scan_marginal(mpost, start: dict) -> tuple[dict, dict]:
    """A global look before the local polish: the marginal posterior on a grid of contact offsets
    (the d0 prior range, 61 nodes) x vesicle radii (25 nodes in log spacing over a sampled radius's
    prior range, else the start's radius), the other parameters at ``start``.

    Returns the best node as a start (when it beats ``start``) and a record: the nodes, the best
    value, and any other local maximum of the grid within :data:`SECOND_MODE_NATS` of the best and
    separated from it (a posterior with two basins: the walkers start in the better one, and the
    fit warns).  Cost: ~1500 marginal evaluations (0.4 s for a 5000-point GP curve).
    """
    from bayes_ves.inference.linear import d0_grid

    pri = mpost.priors
    sampled = set(mpost.names)
    if "d0" not in sampled:
        return start, None
    d0s = d0_grid(pri.d0, 61)
    rp = pri.get("radius")
    radii = (np.geomspace(rp.lo, rp.hi, 25) if "radius" in sampled and math.isfinite(rp.lo) and rp.lo > 0
             and math.isfinite(rp.hi) else np.array([start.get("radius", math.nan)]))
    rows = []
    for d in d0s:
        for r in radii:
            node = {**start, "d0": float(d)}
            if "radius" in start:
                node["radius"] = float(r)
            rows.append(mpost.pack(node))
    lp = mpost(np.array(rows)).reshape(d0s.size, radii.size)
    x0 = mpost.pack(start)
    lp0 = float(mpost(x0[None, :])[0])
    rec = {"nodes": [int(d0s.size), int(radii.size)], "start_log_post": lp0}
    if not np.any(np.isfinite(lp)):
        return start, rec
    i, j = np.unravel_index(int(np.nanargmax(np.where(np.isfinite(lp), lp, -np.inf))), lp.shape)
    best = float(lp[i, j])
    rec["best"] = {"d0": float(d0s[i]), "radius": float(radii[j]), "log_post": best}
    rec["other_modes"] = _other_maxima(lp, (i, j), d0s, radii, best - SECOND_MODE_NATS)
    if best > lp0:
        start = {**start, "d0": float(d0s[i])}
        if "radius" in sampled:
            start["radius"] = float(radii[j])
    return start, rec


def _other_maxima(lp, best, d0s, radii, floor) -> list[dict]:
    """Local maxima of a grid (8 neighbours) above ``floor`` whose path to the best node dips below
    ``floor`` (separate basins, not bumps on one ridge), by a flood fill of the region above it."""
    ok = np.isfinite(lp) & (lp >= floor)
    region = np.zeros_like(ok)
    stack = [best]
    while stack:
        a, b = stack.pop()
        if not (0 <= a < lp.shape[0] and 0 <= b < lp.shape[1]) or region[a, b] or not ok[a, b]:
            continue
        region[a, b] = True
        stack.extend((a + da, b + db) for da in (-1, 0, 1) for db in (-1, 0, 1) if da or db)
    out = []
    pad = np.pad(np.where(np.isfinite(lp), lp, -np.inf), 1, constant_values=-np.inf)
    for a, b in zip(*np.nonzero(ok & ~region), strict=True):
        window = pad[a:a + 3, b:b + 3]
        if lp[a, b] >= np.max(window):
            out.append({"d0": float(d0s[a]), "radius": float(radii[b]), "log_post": float(lp[a, b])})
    out.sort(key=lambda m: -m["log_post"])
    return out[:3]


def _steps(lpost: LogPosterior, x: np.ndarray) -> np.ndarray:
    """Finite-difference steps per sampling variable (the parameter table's rule)."""
    sigma = float(lpost.unpack(x[None, :])["sigma"][0])
    return np.array([PARAMETERS[p.name].step(float(x[k]), sigma) for k, p in enumerate(lpost.params)])


def _laplace(lpost: LogPosterior, x: np.ndarray) -> np.ndarray | None:
    """Covariance from the finite-difference Hessian at x, or None if not positive definite."""
    n = lpost.ndim
    h = _steps(lpost, x)
    pts = [x]
    for i in range(n):
        for j in range(i, n):
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                p = x.copy()
                p[i] += si * h[i]
                p[j] += sj * h[j]
                pts.append(p)
    lp = lpost(np.array(pts))
    if not np.all(np.isfinite(lp)):
        return None
    Hm = np.zeros((n, n))
    k = 1
    for i in range(n):
        for j in range(i, n):
            pp, pm, mp, mm = lp[k:k + 4]
            Hm[i, j] = Hm[j, i] = (pp - pm - mp + mm) / (4 * h[i] * h[j])
            k += 4
    try:
        cov = np.linalg.inv(-Hm)
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None
    return cov


def _initial_walkers(lpost, x, nwalkers, rng):
    cov = _laplace(lpost, x)
    chol = np.diag(10 * _steps(lpost, x)) if cov is None else np.linalg.cholesky(cov)
    return engine.place_walkers(lpost, x, chol, nwalkers, rng)


def _draw_linear(mpost, post: np.ndarray, rng: np.random.Generator, blobs: np.ndarray | None = None):
    """Exact draws of the integrated-out amplitudes for a post-burn-in chain (D, W, P), importance-weighted
    by their priors and resampled within each walker: the draws in the full posterior's variables
    (D', W, P_full) (None when the weights are unreliable) and the record of the step.  ``blobs``
    (D, W, K): the chain's stored conditional moments (:meth:`MarginalPosterior.with_conditional`)."""
    D, W, P = post.shape
    cap = max(1, -(-6000 // W))                                  # enough for the importance ESS
    if D > cap:
        pick = np.linspace(0, D - 1, cap).round().astype(int)
        post = post[pick]
        blobs = None if blobs is None else blobs[pick]
        D = cap
    cond = None if blobs is None else blobs.transpose(1, 0, 2).reshape(W * D, -1)
    v, logw = mpost.draw(post.transpose(1, 0, 2).reshape(-1, P), rng, cond=cond)
    logw = logw.reshape(W, D)
    k = marginal.pareto_k(logw)
    ess = marginal.importance_ess(logw)
    info = {"method": Amplitudes.INTEGRATED, "integrated_out": list(mpost.linear),
            "kept_sampled": list(mpost.sampled_amplitudes), "by_quadrature": mpost.exact, "pareto_k": k,
            "importance_ess": ess, "n_draws": int(D * W),
            "zero_weight_fraction": float(np.mean(~np.isfinite(logw)))}
    if not (k <= marginal.PARETO_K_MAX and np.all(np.any(np.isfinite(logw), axis=1))):
        return None, info
    idx = marginal.resample(logw, rng)                           # (W, D)
    rows = mpost.full_rows(v).reshape(W, D, -1)
    rows = np.take_along_axis(rows, idx[:, :, None], axis=1)     # resampled, in order
    return np.ascontiguousarray(rows.transpose(1, 0, 2)), info   # (D, W, P_full)


class _AmplitudeRhat:
    """The engine's further criterion for an integrated-out run: with the amplitudes drawn and
    resampled, R-hat of every parameter within the rule (so the summary, computed on the same draws,
    agrees with it).  Sampling goes on while it fails, up to three times the steps at which the rest
    of the rule first held; then the run is accepted and the R-hat recorded
    (``diagnostics["linear"]["rhat_drawn"]``).  Unreliable weights are left to the fallback."""

    def __init__(self, mpost, rng: np.random.Generator, max_rhat: float) -> None:
        self.mpost, self.rng, self.max_rhat = mpost, rng, max_rhat
        self.draws = self.info = None
        self.first = None

    def __call__(self, post: np.ndarray, n_steps: int, blobs: np.ndarray | None = None) -> str:
        self.draws, self.info = _draw_linear(self.mpost, post, self.rng, blobs)
        if self.draws is None:
            return ""
        rhat, _ = engine.chain_diagnostics(self.draws)
        self.info["rhat_drawn"] = rhat
        self.first = self.first or n_steps
        if rhat <= self.max_rhat or n_steps >= 3 * self.first:
            return ""
        return f"with the amplitudes drawn, R-hat {rhat:.3f} > {self.max_rhat}"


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
    signal = check_signal(lpost)
    start = initial_estimate(lpost, polish=False)
    linear = {"method": Amplitudes.SAMPLED}
    mpost = None
    scan = None
    path = {"method": PosteriorPath.EMCEE, "requested": settings.method}
    if settings.linear == "integrate" and marginal.integrable(lpost):
        mpost = marginal.MarginalPosterior(lpost)
        scanned, scan = _scan_marginal(mpost, start)
        if settings.method != "emcee":
            det = _deterministic(curve, lpost, mpost, spec, settings, start, scanned, scan, seed, rng, t_start,
                                 signal)
            if isinstance(det, FitResult):
                return det
            path["fallback"] = det
        # polish from the least-squares start and from the scan's best node; keep the better
        cands = [_polish_marginal(mpost, start)] + ([_polish_marginal(mpost, scanned)] if scanned is not start else [])
        start = max(cands, key=lambda c: float(mpost(mpost.pack(c)[None, :])[0]))
        near_zero = marginal.to_sample(mpost, start)
        if near_zero:
            # the first enters by quadrature (exact), any other stays sampled
            mpost = marginal.MarginalPosterior(lpost, exact=near_zero[0], sample=near_zero[1:])
            start = _polish_marginal(mpost, start)
    elif settings.method != "emcee":
        path["fallback"] = ("the amplitudes cannot be integrated out (noise={!r}{})".format(
            lpost.noise, ", linear='sample'" if settings.linear != "integrate" else ""))
    if settings.method == "quadrature":
        raise ComputationError(f"method='quadrature' does not apply to this curve: {path['fallback']}; use "
                               "method='auto' (CLI --method auto) to fall back to emcee, or method='emcee'")
    if mpost is not None:
        nwalkers = settings.walkers_for(mpost.ndim, True)
        p0 = _initial_walkers(mpost, mpost.pack(start), nwalkers, rng)
        check = _AmplitudeRhat(mpost, rng, settings.max_rhat)
        chain = engine.run(mpost.with_conditional, p0, seed=seed, rule=rule, progress=progress, accept=check,
                           blobs=mpost.blob_size)
        diag = chain.diagnostics(mpost.names)
        if chain.converged and check.draws is not None:
            draws, linear = check.draws, check.info          # the draws the check judged
        else:
            draws, linear = _draw_linear(mpost, chain.posterior(), rng, chain.posterior_blobs())
        if draws is None or linear["importance_ess"] < settings.min_ess:
            linear["warning"] = (
                f"the importance weights of the integrated-out {', '.join(mpost.linear)} are unreliable "
                f"(Pareto k = {linear['pareto_k']:.2f}, limit {marginal.PARETO_K_MAX}; importance ESS "
                f"{linear['importance_ess']:.0f}, need {settings.min_ess:.0f}): their posterior presses on a prior "
                "bound; sampled them directly instead")
            linear["method"] = Amplitudes.FELL_BACK
        else:
            D, W, _ = draws.shape
            lp = lpost(draws.reshape(D * W, -1)).reshape(D, W)
            chain = dataclasses.replace(chain, samples=draws, log_prob=lp, burn=0, thin=1, blobs=None)
    if linear["method"] is not Amplitudes.INTEGRATED:
        if linear["method"] is Amplitudes.SAMPLED:
            start = _polish(lpost, start)
        nwalkers = settings.walkers_for(lpost.ndim, False)
        p0 = _initial_walkers(lpost, lpost.pack(start), nwalkers, rng)
        chain = engine.run(lpost, p0, seed=seed, rule=rule, progress=progress)
        diag = chain.diagnostics(lpost.names)
    diag["linear"] = linear
    diag["method"] = path
    diag["start_scan"] = scan
    diag["sampled"] = mpost.names if linear["method"] is Amplitudes.INTEGRATED else lpost.names
    diag["wall_time_s"] = time.perf_counter() - t_start
    diag["n_walkers"] = nwalkers
    diag["signal"] = signal
    return build_result(curve, lpost, spec, settings, chain, diag, start, seed, rng)



def _deterministic(curve, lpost, mpost, spec, settings, start, scanned, scan, seed, rng, t_start, signal):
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
    rows = mpost.full_rows(out.values)                      # (n, P_full), equal weights
    n_chains = 4
    D = rows.shape[0] // n_chains
    samples = np.ascontiguousarray(rows[:D * n_chains].reshape(n_chains, D, -1).transpose(1, 0, 2))
    lp = lpost(samples.reshape(D * n_chains, -1)).reshape(D, n_chains)
    rule = engine.Rule(max_steps=1)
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
                       "importance_ess": rec["importance_ess"], "n_draws": int(rows.shape[0]),
                       "zero_weight_fraction": 0.0},
            "start_scan": scan, "sampled": list(quadrature.ScaleMarginal(mpost).names),
            "wall_time_s": time.perf_counter() - t_start, "n_walkers": n_chains, "signal": signal}
    return build_result(curve, lpost, spec, settings, chain, diag, start, seed, rng)


def fit(curve: ForceCurve, *, radius=FROM_CURVE, radius_sd: float | None = None,
        indenter: Indenter | None = None, half_angle_sd_deg: float | None = None,
        priors: Priors | None = None, noise: str = "gaussian", baseline: bool = True, tilt: bool = True,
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
    noise : {"gaussian", "student", "ar1", "gp", "gp_ripple"}
        A noise model of :data:`bayes_ves.noise.NOISE_MODELS`: white Gaussian,
        Student-t (outliers), AR(1) along the curve (slow waves), or white plus a
        Gaussian process along the depth (celerite2, extra ``gp``): Matérn-3/2
        (slow waves), with "gp_ripple" plus an SHO term (interference ripple).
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
