"""Fit one force curve: deterministic start, the MCMC engine, the result.

The sampler only sees a log-probability callable (:class:`LogPosterior`);
nothing here knows the physics.  :func:`fit` takes the simple keyword form;
it builds a :class:`~bayes_ves.config.ModelSpec` and
:class:`~bayes_ves.config.SamplerSettings` and calls :func:`fit_spec`.

0. No-signal checks (:mod:`bayes_ves.signal_checks`): a curve without an
   indentation, with the wrong sign or an impossible force scale is refused.
1. Start: scan the contact offset d0 over its prior range; for each d0 the
   force is linear in its amplitudes (T0, K_A; or E), so a non-negative least
   squares (closed form; baseline profiled out) gives the best amplitudes.  The
   noise model estimates its parameters from those residuals.  A Nelder-Mead
   polish of the full log-posterior follows, then a finite-difference Hessian
   there (steps from :data:`bayes_ves.parameters.PARAMETERS`) gives a Laplace
   covariance to draw the walkers from.
2. :func:`bayes_ves.engine.run` (emcee, DE moves) until the convergence rule of
   :mod:`bayes_ves.engine` holds or ``max_steps``.
3. :func:`bayes_ves.posterior.build_result`: summary, stored draws, predictive,
   checks, warnings.
"""

from __future__ import annotations

import time

import numpy as np

from . import engine
from .config import FROM_CURVE, ModelSpec, SamplerSettings
from .data import ForceCurve
from .errors import BadValueError, ConvergenceWarning
from .indenters import Indenter
from .likelihood import LogPosterior
from .linear import scan_contact
from .parameters import PARAMETERS
from .posterior import LYSIS_STRAIN, build_result
from .priors import Priors
from .results import FitResult
from .signal_checks import check_signal

__all__ = ["FROM_CURVE", "LYSIS_STRAIN", "ConvergenceWarning", "fit", "fit_spec", "initial_estimate",
           "posterior_for"]


# -- deterministic start -----------------------------------------------------------
def initial_estimate(lpost: LogPosterior) -> dict[str, float]:
    """Deterministic point estimate: d0 scan with linear least squares, then Nelder-Mead.

    Returns physical values of every parameter (the approximate MAP).
    """
    from scipy.optimize import minimize

    pri, curve, fm = lpost.priors, lpost.curve, lpost.force_model
    scan = scan_contact(fm, pri, curve.depth, curve.force)
    k = scan.best
    amps = (scan.a[k], scan.c[k])[:scan.n_amplitudes]
    start = {"d0": scan.d0[k], **scan.geometry, **dict(zip(fm.amplitudes, amps, strict=True))}
    resid = curve.force - scan.a[k] * scan.G[k] - scan.c[k] * scan.H[k]
    if pri.baseline is not None:
        start["baseline"] = float(np.mean(resid))
        resid = resid - start["baseline"]
    start.update(lpost.noise_model.start(resid, pri))
    # keep the start strictly inside the prior support of log10 parameters
    for name in list(start):
        p = pri.get(name)
        if p is not None and PARAMETERS[name].log10 and not p.fixed:
            start[name] = float(np.clip(start[name], p.lo * 1.001, p.hi * 0.999))
    x0 = lpost.pack(start)

    def nlp(x):
        v = lpost(x[None, :])[0]
        return -v if np.isfinite(v) else 1e300

    if not np.isfinite(lpost(x0[None, :])[0]):
        raise BadValueError(f"the initial estimate {start} has zero posterior density; check priors and units")
    res = minimize(nlp, x0, method="Nelder-Mead",
                   options={"maxiter": 4000, "maxfev": 8000, "xatol": 1e-10, "fatol": 1e-9, "adaptive": True})
    best = res.x if res.fun <= nlp(x0) else x0
    return {name: float(v[0]) for name, v in lpost.unpack(best[None, :]).items()}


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


# -- the fit ---------------------------------------------------------------------------
def posterior_for(curve: ForceCurve, spec: ModelSpec) -> LogPosterior:
    """The log-posterior of ``curve`` under the model ``spec``."""
    if not isinstance(curve, ForceCurve):
        raise BadValueError(f"curve must be a ForceCurve, got {type(curve).__name__}")
    pri = spec.priors_for(curve)
    return LogPosterior(curve, spec.force_model_for(curve, pri), pri, noise=spec.noise)


def fit_spec(curve: ForceCurve, spec: ModelSpec, settings: SamplerSettings | None = None, *,
             seed: int | None = None, progress: bool = False) -> FitResult:
    """Posterior of one curve under the model ``spec``, sampled as ``settings`` say.

    Parameters
    ----------
    curve : ForceCurve
    spec : ModelSpec
    settings : SamplerSettings, optional
    seed : int, optional
        Makes the run reproducible; drawn at random (and recorded) if omitted.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    FitResult
    """
    settings = settings or SamplerSettings()
    lpost = posterior_for(curve, spec)
    if settings.nwalkers < 2 * lpost.ndim:
        raise BadValueError(f"nwalkers={settings.nwalkers} must be at least 2 x {lpost.ndim} parameters "
                            f"({lpost.names})")
    if seed is None:
        seed = int(np.random.default_rng().integers(2**31 - 1))
    rng = np.random.default_rng(seed)
    max_steps = settings.max_steps or spec.noise_class().default_max_steps
    rule = engine.Rule(max_steps=max_steps, check_every=settings.check_every, tau_factor=settings.tau_factor,
                       tau_rtol=settings.tau_rtol, max_rhat=settings.max_rhat, min_ess=settings.min_ess)
    t_start = time.perf_counter()
    signal = check_signal(lpost)
    start = initial_estimate(lpost)
    p0 = _initial_walkers(lpost, lpost.pack(start), settings.nwalkers, rng)
    chain = engine.run(lpost, p0, seed=seed, rule=rule, progress=progress)
    diag = chain.diagnostics(lpost.names)
    diag["wall_time_s"] = time.perf_counter() - t_start
    diag["n_walkers"] = settings.nwalkers
    diag["signal"] = signal
    return build_result(curve, lpost, spec, settings, chain, diag, start, seed, rng)


def fit(curve: ForceCurve, *, radius=FROM_CURVE, radius_sd: float | None = None,
        indenter: Indenter | None = None, half_angle_sd_deg: float | None = None,
        priors: Priors | None = None, noise: str = "gaussian", baseline: bool = True, model: str = "tension",
        seed: int | None = None, nwalkers: int = 32, max_steps: int | None = None, check_every: int = 100,
        tau_factor: float = 50.0, tau_rtol: float = 0.05, max_rhat: float = 1.01, min_ess: float = 400.0,
        max_draws: int = 1000, n_predictive: int = 200, progress: bool = False) -> FitResult:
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
        Replace the defaults (:mod:`bayes_ves.parameters`).
    noise : {"gaussian", "student", "ar1", "gp", "gp_ripple"}
        A noise model of :data:`bayes_ves.noise.NOISE_MODELS`: white Gaussian,
        Student-t (outliers), AR(1) along the curve (slow waves), or white plus a
        Gaussian process along the depth (celerite2, extra ``gp``): Matérn-3/2
        (slow waves), with "gp_ripple" plus an SHO term (interference ripple).
    baseline : bool
        Sample a constant baseline offset b.
    model : {"tension", "hertz"}
        A force model of :data:`bayes_ves.models.FORCE_MODELS`: the tension-based
        membrane model, or Hertz/Sneddon (Young's modulus E; a cone or a sphere;
        for comparison with :func:`bayes_ves.compare.compare`).
    seed : int, optional
        Makes the run reproducible; drawn at random (and recorded) if omitted.
    nwalkers : int
        emcee walkers (>= 2 x the number of sampled parameters).
    max_steps : int, optional
        Cap on steps (default 20000; 60000 for GP noise).
    check_every, tau_factor, tau_rtol, max_rhat, min_ess
        The convergence rule (:mod:`bayes_ves.engine`): N >= tau_factor x tau, the
        largest tau no longer growing by tau_rtol, R-hat <= max_rhat, bulk ESS >= min_ess.
    max_draws : int
        Posterior draws stored (all walkers together).
    n_predictive : int
        Posterior-predictive replicates stored (for plots and checks).
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    FitResult
    """
    spec = ModelSpec(indenter=indenter, model=model, noise=noise, radius=radius, radius_sd=radius_sd,
                     half_angle_sd_deg=half_angle_sd_deg, baseline=baseline, priors=priors)
    settings = SamplerSettings(nwalkers=nwalkers, max_steps=max_steps, check_every=check_every,
                               tau_factor=tau_factor, tau_rtol=tau_rtol, max_rhat=max_rhat, min_ess=min_ess,
                               max_draws=max_draws, n_predictive=n_predictive)
    return fit_spec(curve, spec, settings, seed=seed, progress=progress)
