"""Fit one force curve: deterministic start, emcee, convergence, arviz result.

The sampler only sees a log-probability callable (:class:`LogPosterior`);
nothing here knows the physics.

1. Start: scan the contact offset d0 over its prior range; for each d0 the
   force is linear in (T0, K_A), so a two-column non-negative least squares
   (closed form; baseline profiled out) gives the best pair.  A Nelder-Mead
   polish of the full log-posterior follows, then a finite-difference Hessian
   there gives a Laplace covariance to draw the walkers from.
2. emcee with ``vectorize=True`` and differential-evolution moves (not emcee's
   DE-snooker, which is biased: see ``_moves``), seeded through a legacy
   ``RandomState`` state derived from ``seed``.
3. Run in blocks until N >= ``tau_factor`` x tau for every parameter, tau
   changed by less than ``tau_rtol`` since the last block, and R-hat <= 1.01
   and bulk ESS >= 400 (across walkers), or ``max_steps``.
4. Burn-in 2 x max tau, thinning tau_min / 2; the stored posterior is thinned
   further to at most ``max_draws`` draws; summary and diagnostics from the
   post-burn-in chain thinned by tau_min / 2 through arviz (walkers as chains) -
   the chain the convergence check judged.
"""

from __future__ import annotations

import json
import math
import time
import warnings

import numpy as np
import pandas as pd

from ._version import __version__
from .data import ForceCurve
from .errors import ConvergenceWarning
from .forward import ForwardModel
from .indenters import Cone, Indenter
from .likelihood import NOISE_MODELS, LogPosterior
from .priors import Normal, Priors, Uniform, default_priors
from .results import UNITS, FitResult, _summary_json, indenter_to_dict

__all__ = ["FROM_CURVE", "LYSIS_STRAIN", "ConvergenceWarning", "fit", "initial_estimate"]

#: Sentinel: take the vesicle radius (and its sd) from the curve's metadata.
FROM_CURVE = "from curve"
#: Area strain above which lipid bilayers typically lyse (2-5 %): a warning, not a limit.
LYSIS_STRAIN = 0.03


def _moves():
    """emcee moves: differential evolution only.

    emcee 3.1.6's DESnookerMove is not reversible (it scales the step by sqrt of the
    distance to the anchor walker: ``u = delta / sqrt(norm)``); in a test against an exact
    grid posterior a 0.8/0.2 DE/snooker mixture gave a 35 % too narrow posterior of a
    population mean, while DEMove alone and the stretch move were right
    (tests/test_pooling.py::test_two_stage_matches_exact_grid).
    """
    import emcee

    return emcee.moves.DEMove()


def run_extended(log_prob, p0: np.ndarray, *, seed: int | None, steps: int, max_steps: int,
                 watch: slice = slice(None), progress: bool = False):
    """emcee (DE moves, vectorized) for ``steps``, extended by ``steps`` until N >= 50 tau of the
    ``watch``-ed parameters or ``max_steps``; returns the sampler and the final tau."""
    import emcee

    nwalkers, ndim = p0.shape
    sampler = emcee.EnsembleSampler(nwalkers, ndim, log_prob, vectorize=True, moves=_moves())
    state = emcee.State(p0, random_state=np.random.RandomState((seed or 0) % 2**32).get_state())
    sampler.run_mcmc(state, steps, progress=progress)
    tau = sampler.get_autocorr_time(tol=0)
    while sampler.iteration < 50 * np.max(tau[watch]) and sampler.iteration < max_steps:
        sampler.run_mcmc(None, steps, progress=progress)
        tau = sampler.get_autocorr_time(tol=0)
    return sampler, tau


# -- deterministic start -----------------------------------------------------------
def _nnls2(G, H, y, baseline: bool):
    """Row-wise min ||y - b - a G - c H||² over a, c >= 0 (b free if baseline); (K, N) inputs."""
    if baseline:
        G = G - G.mean(axis=1, keepdims=True)
        H = H - H.mean(axis=1, keepdims=True)
        y = y - y.mean()
    Sgg, Shh, Sgh = np.sum(G * G, 1), np.sum(H * H, 1), np.sum(G * H, 1)
    Sgy, Shy, Syy = G @ y, H @ y, float(y @ y)
    det = Sgg * Shh - Sgh**2
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (Shh * Sgy - Sgh * Shy) / det
        c = (Sgg * Shy - Sgh * Sgy) / det
        both = (a >= 0) & (c >= 0) & (det > 0)
        sse_both = np.where(both, Syy - a * Sgy - c * Shy, np.inf)
        a1 = np.where(Sgg > 0, np.maximum(Sgy / Sgg, 0), 0.0)
        sse_a = Syy - a1 * Sgy
        c1 = np.where(Shh > 0, np.maximum(Shy / Shh, 0), 0.0)
        sse_c = Syy - c1 * Shy
    choice = np.argmin(np.stack([sse_both, sse_a, sse_c]), axis=0)
    A = np.choose(choice, [np.where(both, a, 0), a1, np.zeros_like(a1)])
    C = np.choose(choice, [np.where(both, c, 0), np.zeros_like(c1), c1])
    sse = np.choose(choice, [sse_both, sse_a, sse_c])
    return A, C, np.maximum(sse, 0.0)


def _d0_grid(prior, n=241):
    if isinstance(prior, Uniform):
        return np.linspace(prior.lo, prior.hi, n)
    if isinstance(prior, Normal):
        lo, hi = max(prior.lo, prior.mu - 4 * prior.sd), min(prior.hi, prior.mu + 4 * prior.sd)
        return np.linspace(lo, hi, n)
    return np.array([prior.median()])


def initial_estimate(lpost: LogPosterior) -> dict[str, float]:
    """Deterministic point estimate: d0 scan with linear least squares, then Nelder-Mead.

    Returns physical values of every parameter (the approximate MAP).
    """
    from scipy.optimize import minimize

    pri = lpost.priors
    curve = lpost.curve
    R = pri.radius.median()
    theta_kw = {}
    if pri.half_angle_deg is not None and not pri.half_angle_deg.fixed:
        theta_kw = {"half_angle_deg": pri.half_angle_deg.median()}
    d0s = _d0_grid(pri.d0)
    dmax = lpost.model.max_depth(R, theta_kw.get("half_angle_deg"))
    d0s = d0s[np.max(curve.depth) - d0s <= dmax]
    if d0s.size == 0:
        raise ValueError(f"the curve's depths ({np.max(curve.depth):.4g} m) exceed the model's domain "
                         f"({dmax:.4g} m) for every contact offset in the prior; crop the curve")
    G, H = lpost.model.basis(curve.depth, R, shift=d0s, **theta_kw)
    baseline = pri.baseline is not None
    T0, KA, sse = _nnls2(G, H, curve.force, baseline)
    k = int(np.argmin(sse))
    start = {"d0": d0s[k], "radius": R, "sigma": math.sqrt(sse[k] / curve.n_points)}
    if lpost.physics == "hertz":
        start["E"] = T0[k]
    else:
        start["T0"], start["K_A"] = T0[k], KA[k]
    resid = curve.force - T0[k] * G[k] - KA[k] * H[k]
    if baseline:
        start["baseline"] = float(np.mean(resid))
    if theta_kw:
        start["half_angle_deg"] = theta_kw["half_angle_deg"]
    if pri.nu is not None:
        start["nu"] = 10.0
    if pri.rho is not None:
        r = resid - resid.mean()
        start["rho"] = float(np.clip(np.dot(r[1:], r[:-1]) / np.dot(r, r), pri.rho.lo + 0.01, pri.rho.hi - 0.01))
    if pri.gp_sigma is not None:
        start.update(_gp_start(curve.depth, resid - resid.mean(), pri))
    # keep the start strictly inside the prior support
    for name in ("T0", "K_A", "E", "sigma", "gp_sigma", "gp_length", "ripple_sigma", "ripple_period", "ripple_q"):
        p = getattr(pri, name)
        if p is not None and name in start:
            start[name] = float(np.clip(start[name], p.lo * 1.001, p.hi * 0.999))
    x0 = lpost.pack(start)

    def nlp(x):
        v = lpost(x[None, :])[0]
        return -v if np.isfinite(v) else 1e300

    if not np.isfinite(lpost(x0[None, :])[0]):
        raise ValueError(f"the initial estimate {start} has zero posterior density; check priors and units")
    res = minimize(nlp, x0, method="Nelder-Mead",
                   options={"maxiter": 4000, "maxfev": 8000, "xatol": 1e-10, "fatol": 1e-9, "adaptive": True})
    best = res.x if res.fun <= nlp(x0) else x0
    out = {name: float(v[0]) for name, v in lpost.unpack(best[None, :]).items()}
    return out


def _gp_start(depth, resid, pri) -> dict[str, float]:
    """Moment estimates of the Gaussian-process noise parameters from least-squares residuals.

    White part from successive differences, the rest of the variance to the Matérn term,
    its length from where the residual autocorrelation falls below 1/2; the ripple from the
    periodogram's peak (a tenth of the correlated variance, Q = 10).
    """
    order = np.argsort(depth, kind="stable")
    r, d = resid[order], depth[order]
    h = float(np.median(np.diff(d)))
    var = float(np.dot(r, r) / r.size)
    white = float(np.mean(np.diff(r) ** 2) / 2)
    start = {"sigma": math.sqrt(max(min(white, var), 1e-300))}
    corr = max(var - white, 0.05 * var)
    start["gp_sigma"] = math.sqrt(corr)
    n = r.size
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    below = np.flatnonzero(acf[1:] < 0.5 * acf[0]) if acf[0] > 0 else np.array([])
    start["gp_length"] = (1 + int(below[0]) if below.size else n // 4) * h
    if pri.ripple_sigma is not None:
        spec = np.abs(np.fft.rfft(r)) ** 2
        freq = np.fft.rfftfreq(r.size, d=h)
        k = 1 + int(np.argmax(spec[1:]))
        start["ripple_period"] = 1.0 / freq[k]
        start["ripple_sigma"] = math.sqrt(0.1 * corr)
        start["ripple_q"] = 10.0
    return start


def _steps(lpost: LogPosterior, x: np.ndarray) -> np.ndarray:
    """Finite-difference steps per sampling variable."""
    h = np.empty(lpost.ndim)
    v = lpost.unpack(x[None, :])
    for k, p in enumerate(lpost.params):
        if p.log10:
            h[k] = 1e-3
        elif p.name == "d0":
            h[k] = 1e-10
        elif p.name == "baseline":
            h[k] = 1e-3 * float(v["sigma"][0])
        elif p.name == "radius":
            h[k] = 1e-4 * abs(x[k])
        else:
            h[k] = 1e-3 * max(abs(x[k]), 1.0)
    return h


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
    if cov is None:
        cov = np.diag((10 * _steps(lpost, x)) ** 2)
    L = np.linalg.cholesky(cov)
    p0 = x + rng.standard_normal((nwalkers, lpost.ndim)) @ L.T
    for _ in range(50):
        bad = ~np.isfinite(lpost(p0))
        if not bad.any():
            return p0
        L *= 0.7
        p0[bad] = x + rng.standard_normal((int(bad.sum()), lpost.ndim)) @ L.T
    raise RuntimeError("could not place the walkers inside the posterior's support")


# -- the fit ---------------------------------------------------------------------------
def _resolve_priors(curve, radius, radius_sd, indenter, half_angle_sd_deg, priors, noise, baseline,
                    model="tension"):
    if radius is FROM_CURVE or (isinstance(radius, str) and radius == FROM_CURVE):
        if curve.radius is None:
            raise ValueError("the curve has no vesicle radius: pass radius=<metres> (measured) or "
                             "radius=None (not measured: log-uniform 2-50 µm prior)")
        radius = curve.radius
        if radius_sd is None:
            radius_sd = curve.radius_sd
    elif radius is not None:
        radius = float(radius)
        if not (math.isfinite(radius) and 0 < radius <= 1e-3):
            raise ValueError(f"radius={radius!r} must be in (0, 1e-3] metres (e.g. 11.4e-6), or None")
    if radius_sd is not None and not (math.isfinite(float(radius_sd)) and float(radius_sd) > 0):
        raise ValueError(f"radius_sd={radius_sd!r} must be > 0 metres")
    if priors is not None:
        if not isinstance(priors, Priors):
            raise ValueError("priors must be a bayes_ves.priors.Priors (see default_priors)")
        return priors
    span = float(np.ptp(curve.depth))
    cone = isinstance(indenter, Cone) and indenter.half_angle_deg < 90
    if half_angle_sd_deg is not None and not cone:
        raise ValueError("half_angle_sd_deg needs a cone indenter")
    gp = noise if noise in ("gp", "gp_ripple") else None
    step = float(np.median(np.diff(np.sort(curve.depth)))) if gp else None
    pri = default_priors(span, radius=radius, radius_sd=radius_sd,
                         half_angle_deg=indenter.half_angle_deg if cone else 18.0,
                         half_angle_sd_deg=half_angle_sd_deg, baseline=baseline, student_t=(noise == "student"),
                         ar1=(noise == "ar1"), hertz=(model == "hertz"), gp=gp, depth_step=step)
    if not cone:
        pri = Priors(**{**pri.__dict__, "half_angle_deg": None})
    return pri


def fit(curve: ForceCurve, *, radius=FROM_CURVE, radius_sd: float | None = None,
        indenter: Indenter | None = None, half_angle_sd_deg: float | None = None,
        priors: Priors | None = None, noise: str = "gaussian", baseline: bool = True, model: str = "tension",
        seed: int | None = None, nwalkers: int = 32, max_steps: int | None = None, check_every: int = 100,
        tau_factor: float = 50.0, tau_rtol: float = 0.01, max_rhat: float = 1.01, min_ess: float = 400.0,
        max_draws: int = 1000, n_predictive: int = 200, progress: bool = False) -> FitResult:
    """Posterior of T0 and K_A (with contact offset and noise) for one force curve.

    Parameters
    ----------
    curve : ForceCurve
        Depth relative to a first contact estimate [m] and force [N].
    radius : float or None, optional
        Vesicle radius [m].  Default: the curve's ``radius``.  ``None`` means
        "not measured" and samples it under a log-uniform 2-50 µm prior.
    radius_sd : float, optional
        Uncertainty of a measured radius [m]: the radius is then sampled under
        a normal prior.  Default: the curve's ``radius_sd``.
    indenter : Indenter, optional
        Default: the curve's indenter, else ``Cone(18)``.
    half_angle_sd_deg : float, optional
        Uncertainty of the cone's half-angle [deg]: sampled under a normal
        prior truncated to [10°, 40°].
    priors : Priors, optional
        Replace the defaults (:func:`bayes_ves.priors.default_priors`).
    noise : {"gaussian", "student", "ar1", "gp", "gp_ripple"}
        White Gaussian, Student-t (outliers), AR(1) along the curve (slow waves), or
        white plus a Gaussian process along the depth (celerite2, extra ``gp``):
        Matérn-3/2 (slow waves), with "gp_ripple" plus an SHO term (interference ripple).
    baseline : bool
        Sample a constant baseline offset b.
    model : {"tension", "hertz"}
        The tension-based membrane model, or the conical Hertz/Sneddon model
        (Young's modulus E; for comparison with :func:`bayes_ves.compare.compare`).
    seed : int, optional
        Makes the run reproducible; drawn at random (and recorded) if omitted.
    nwalkers : int
        emcee walkers (>= 2 x the number of parameters).
    max_steps : int, optional
        Step cap; a run that hits it warns (ConvergenceWarning).  Default 20000, and
        60000 for Gaussian-process noise (whose posteriors mix more slowly: tau ~ 300).
    check_every : int
        Steps between convergence checks.
    tau_factor, tau_rtol : float
        Converged when steps >= tau_factor * tau for every parameter, tau
        changed by less than tau_rtol since the last check ...
    max_rhat, min_ess : float
        ... and the post-burn-in chain has R-hat <= max_rhat and bulk ESS >=
        min_ess for every parameter.
    max_draws : int
        Most posterior draws stored (and pointwise log-likelihoods).
    n_predictive : int
        Posterior-predictive draws stored.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    FitResult
    """
    if not isinstance(curve, ForceCurve):
        raise ValueError(f"curve must be a ForceCurve, got {type(curve).__name__}")
    indenter = indenter if indenter is not None else (curve.indenter or Cone(18.0))
    if not isinstance(indenter, Indenter):
        raise ValueError(f"indenter={indenter!r} is not an Indenter")
    if model not in ("tension", "hertz"):
        raise ValueError(f"model={model!r}: expected 'tension' or 'hertz'")
    if noise not in NOISE_MODELS:
        raise ValueError(f"noise={noise!r}: expected one of {NOISE_MODELS}")
    pri = _resolve_priors(curve, radius, radius_sd, indenter, half_angle_sd_deg, priors, noise, baseline, model)
    angle_free = pri.half_angle_deg is not None and not pri.half_angle_deg.fixed
    if model == "hertz":
        from .hertz import HertzCone

        if angle_free:
            raise ValueError("the Hertz comparison model takes a fixed half-angle")
        model_obj = HertzCone(indenter)
    elif angle_free:
        if not isinstance(indenter, Cone):
            raise ValueError("a sampled half-angle needs a cone indenter")
        model_obj = ForwardModel(indenter, half_angle_range_deg=(10.0, 40.0))
    else:
        model_obj = ForwardModel(indenter)
    if model == "tension" and indenter.length_scale is not None and not pri.radius.fixed:
        raise ValueError(f"{indenter!r}: a spherical probe needs a fixed (measured) vesicle radius")
    lpost = LogPosterior(curve, model_obj, pri, noise=noise)
    ndim = lpost.ndim
    if nwalkers < 2 * ndim:
        raise ValueError(f"nwalkers={nwalkers} must be at least 2 x {ndim} parameters")
    if seed is None:
        seed = int(np.random.default_rng().integers(2**31 - 1))
    rng = np.random.default_rng(seed)
    if max_steps is None:
        max_steps = 60000 if lpost.gp is not None else 20000
    if not (isinstance(max_steps, int | np.integer) and max_steps > 0):
        raise ValueError(f"max_steps={max_steps!r} must be a positive integer")

    t_start = time.perf_counter()
    start = initial_estimate(lpost)
    x_map = lpost.pack(start)
    p0 = _initial_walkers(lpost, x_map, nwalkers, rng)
    chain, lps, diag = _run_emcee(lpost, p0, seed, max_steps, check_every, tau_factor, tau_rtol, progress,
                                  max_rhat, min_ess)
    diag["wall_time_s"] = time.perf_counter() - t_start
    diag["n_walkers"] = nwalkers
    return _build_result(curve, lpost, indenter, pri, chain, lps, diag, start, seed, noise, max_draws,
                         n_predictive, rng)


def _chain_diagnostics(chain: np.ndarray) -> tuple[float, float]:
    """Worst rank-normalized split R-hat and smallest bulk ESS of a (steps, walkers, ndim) chain."""
    import arviz_stats as azs

    # arviz on raw arrays: say which axis is the chain (walkers) and which the draw (steps)
    rhat = azs.rhat(chain, chain_axis=1, draw_axis=0)
    ess = azs.ess(chain, chain_axis=1, draw_axis=0)
    return float(np.max(rhat)), float(np.min(ess))


def _run_emcee(lpost, p0, seed, max_steps, check_every, tau_factor, tau_rtol, progress,
               max_rhat=1.01, min_ess=400.0):
    import emcee

    nwalkers, ndim = p0.shape
    sampler = emcee.EnsembleSampler(nwalkers, ndim, lpost, vectorize=True,
                                    moves=_moves())
    state = emcee.State(p0, random_state=np.random.RandomState(seed % (2**32)).get_state())
    tau_prev = None
    converged = False
    history = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_steps, desc="emcee", unit="step")
    try:
        next_check = check_every
        while sampler.iteration < max_steps:
            n = min(next_check - sampler.iteration, max_steps - sampler.iteration)
            state = sampler.run_mcmc(state, n, progress=False)
            if bar is not None:
                bar.update(n)
            tau = sampler.get_autocorr_time(tol=0)
            history.append((sampler.iteration, float(np.max(tau))))
            if bar is not None:
                bar.set_postfix(tau=f"{np.max(tau):.1f}", need=int(tau_factor * np.max(tau)))
            if tau_prev is not None and np.all(np.isfinite(tau)):
                stable = np.all(np.abs(tau - tau_prev) / tau < tau_rtol)
                if stable and sampler.iteration >= tau_factor * np.max(tau):
                    # on the chain thinned by tau_min / 2: the ESS barely changes and the check costs
                    # ~tau/2 times less (unthinned, it took 5 s at 30000 steps x 32 walkers x 7)
                    thin = max(1, int(0.5 * np.min(tau)))
                    rhat, ess = _chain_diagnostics(sampler.get_chain(discard=int(2 * np.max(tau)), thin=thin))
                    history[-1] += (rhat, ess)
                    if rhat <= max_rhat and ess >= min_ess:
                        converged = True
                        break
            tau_prev = tau
            # skip checks that cannot pass (no earlier than ~90 % of tau_factor x tau), and space
            # them geometrically (>= 5 % of the chain) so long runs spend O(log N) checks
            next_check = sampler.iteration + max(check_every, sampler.iteration // 20,
                                                 int(0.9 * tau_factor * np.max(tau)) - sampler.iteration)
    finally:
        if bar is not None:
            bar.close()
    tau = sampler.get_autocorr_time(tol=0)
    n_steps = sampler.iteration
    burn = math.ceil(2 * np.max(tau))
    thin = max(1, int(0.5 * np.min(tau)))
    if burn >= n_steps - 10:
        burn = n_steps // 2
    chain = sampler.get_chain()            # (steps, walkers, ndim)
    lps = sampler.get_log_prob()           # (steps, walkers)
    diag = {
        "converged": bool(converged), "n_steps": int(n_steps), "burn": burn, "thin": thin,
        "tau": {name: float(t) for name, t in zip(lpost.names, tau, strict=True)},
        "tau_history": history, "acceptance": float(np.mean(sampler.acceptance_fraction)),
        "acceptance_per_walker": [float(a) for a in sampler.acceptance_fraction],
        "tau_factor": tau_factor, "tau_rtol": tau_rtol, "max_steps": max_steps, "max_rhat": max_rhat,
        "min_ess": min_ess,
    }
    return chain, lps, diag


def _physical_chain(lpost, chain):
    """Dict of physical arrays (walkers, steps) for every sampled parameter."""
    steps, walkers, ndim = chain.shape
    v = lpost.unpack(chain.reshape(-1, ndim))
    names = [p.name for p in lpost.params]
    return {k: v[k].reshape(steps, walkers).T for k in names}


def _build_result(curve, lpost, indenter, pri, chain, lps, diag, start, seed, noise, max_draws,
                  n_predictive, rng) -> FitResult:
    # arviz-base/-stats directly: the arviz umbrella also imports matplotlib (1.5 s)
    import arviz_base as azb
    import arviz_stats as azs

    burn, thin = diag["burn"], diag["thin"]
    post_chain = chain[burn:]
    # summary and diagnostics on the post-burn-in chain thinned by tau_min / 2 - the chain the
    # convergence check judged, so the reported R-hat and ESS are the ones it passed; walkers as
    # chains, steps as draws
    full = _physical_chain(lpost, post_chain[::thin])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summ = azs.summary(azb.from_dict({"posterior": full}), ci_prob=0.9, ci_kind="eti", round_to="none")
    # MAP: the best of the optimiser and the chain
    flat_lp = lps.reshape(-1)
    k = int(np.argmax(flat_lp))
    x_best = chain.reshape(-1, chain.shape[2])[k]
    x_opt = lpost.pack(start)
    if lpost(x_opt[None, :])[0] > flat_lp[k]:
        x_best = x_opt
    map_v = {name: float(a[0]) for name, a in lpost.unpack(x_best[None, :]).items()}
    summary = pd.DataFrame({
        "mean": summ["mean"], "sd": summ["sd"], "q05": summ["eti90_lb"], "q95": summ["eti90_ub"],
        "map": [map_v[n] for n in summ.index], "ess_bulk": summ["ess_bulk"], "ess_tail": summ["ess_tail"],
        "r_hat": summ["r_hat"], "unit": [UNITS[n] for n in summ.index],
    })

    # stored draws: thinned to at most max_draws
    nwalk = post_chain.shape[1]
    per_chain = max(1, min(post_chain.shape[0] // thin, max_draws // nwalk))
    idx = np.linspace(0, post_chain.shape[0] - 1, per_chain).round().astype(int)
    stored = post_chain[idx]                                   # (draws, walkers, ndim)
    posterior = _physical_chain(lpost, stored)
    flat = stored.transpose(1, 0, 2).reshape(-1, stored.shape[2])          # chain-major
    ll = lpost.pointwise(flat).reshape(nwalk, per_chain, -1).astype(np.float32)
    b_stored = None
    if lpost.marginal_baseline is not None:
        # the integrated-out baseline: one draw from its conditional posterior per stored draw
        b_stored = lpost.baseline_draws(flat, rng).reshape(nwalk, per_chain)
        posterior["baseline"] = b_stored
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sb = azs.summary(azb.from_dict({"posterior": {"baseline": b_stored}}), ci_prob=0.9, ci_kind="eti",
                             round_to="none").loc["baseline"]
        row = pd.DataFrame({"mean": sb["mean"], "sd": sb["sd"], "q05": sb["eti90_lb"], "q95": sb["eti90_ub"],
                            "map": float(lpost.baseline_draws(x_best, None)[0]), "ess_bulk": sb["ess_bulk"],
                            "ess_tail": sb["ess_tail"], "r_hat": sb["r_hat"], "unit": UNITS["baseline"]},
                           index=["baseline"])
        summary = pd.concat([summary, row])
        map_v["baseline"] = float(row["map"].iloc[0])
    # thinned posterior predictive: evenly spaced stored draws of every walker
    m = min(per_chain, max(1, math.ceil(n_predictive / nwalk)))
    pp_draws = np.unique(np.linspace(0, per_chain - 1, m).round().astype(int))
    sub = stored[pp_draws].transpose(1, 0, 2).reshape(-1, stored.shape[2])
    v = lpost.unpack(sub)
    if b_stored is not None:
        v["baseline"] = b_stored[:, pp_draws].reshape(-1)
    mean, _ = lpost.mean_force(v)
    if lpost.gp is not None:
        eps = lpost.gp.sample(v, rng) / v["sigma"][:, None]
    elif noise == "student":
        eps = rng.standard_t(v["nu"][:, None], size=mean.shape)
    else:
        eps = rng.standard_normal(mean.shape)
        if noise == "ar1":                       # AR(1) along the curve with marginal sd 1
            rho = v["rho"]
            scale = np.sqrt(1.0 - rho**2)
            for i in range(1, eps.shape[1]):
                eps[:, i] = rho * eps[:, i - 1] + scale * eps[:, i]
    yrep = (mean + v["sigma"][:, None] * eps).reshape(nwalk, pp_draws.size, -1)
    lp_stored = lps[burn:][idx].T
    with warnings.catch_warnings():
        # 32 walkers x fewer stored draws makes arviz suspect swapped dims: they are not
        warnings.filterwarnings("ignore", message="Found chain dimension to be longer")
        dt = _datatree(azb, posterior, lp_stored, ll, yrep, curve)
    dt["posterior_predictive"] = dt["posterior_predictive"].to_dataset().assign_coords(draw=pp_draws)
    settings = {
        "indenter": indenter_to_dict(indenter), "noise": noise, "baseline": pri.baseline is not None,
        "seed": int(seed), "bayes_ves_version": __version__, "source": curve.source,
        "steps": list(curve.steps), "truth": curve.truth, "curve_radius": curve.radius,
        "curve_radius_sd": curve.radius_sd, "sampled": lpost.names, "fixed": lpost.fixed,
        "integrated_out": [] if lpost.marginal_baseline is None else ["baseline"],
        "model": lpost.physics,
        "initial_estimate": start, "units": UNITS,
    }
    dt.attrs["priors"] = json.dumps(pri.to_dict())
    dt.attrs["settings"] = json.dumps(settings, default=float)
    from .checks import model_checks

    whiten = None
    if lpost.gp is not None:
        med = {k: np.array([np.median(a)]) for k, a in v.items()}
        whiten = lambda r: lpost.gp.innovations(r[None, :], med)[0]     # noqa: E731
    diag["checks"] = model_checks(curve.force, mean.reshape(nwalk, pp_draws.size, -1), yrep, noise,
                                  v.get("rho"), whiten=whiten)
    warns = _warnings(summary, diag, lpost, map_v) + diag["checks"].pop("warnings")
    for w in warns:
        warnings.warn(w, ConvergenceWarning, stacklevel=3)
    result = FitResult(datatree=dt, summary=summary, diagnostics=diag, warnings=warns)
    result.datatree.attrs["summary"] = _summary_json(summary)
    result.datatree.attrs["diagnostics"] = json.dumps(diag)
    result.datatree.attrs["warnings"] = json.dumps(warns)
    return result


def _datatree(azb, posterior, lp, ll, yrep, curve):
    """The arviz DataTree of a fit (see bayes_ves.results)."""
    return azb.from_dict(
        {
            "posterior": posterior,
            "sample_stats": {"lp": lp},
            "log_likelihood": {"force": ll},
            "posterior_predictive": {"force": yrep.astype(np.float32)},
            "observed_data": {"force": np.asarray(curve.force)},
            "constant_data": {"depth": np.asarray(curve.depth)},
        },
        dims={"force": ["obs"], "depth": ["obs"]},
        coords={"obs": np.arange(curve.n_points)},
    )


def _warnings(summary, diag, lpost, map_v) -> list[str]:
    out = []
    if not diag["converged"]:
        out.append(f"not converged within max_steps={diag['max_steps']}: N = {diag['n_steps']} steps, "
                   f"need {diag['tau_factor']:.0f} x tau = {diag['tau_factor'] * max(diag['tau'].values()):.0f} "
                   f"and tau stable to {diag['tau_rtol']:.0%}, R-hat <= {diag['max_rhat']}, "
                   f"ESS >= {diag['min_ess']:.0f}; raise max_steps")
    for name, r in summary.iterrows():
        if r["r_hat"] > 1.01:
            out.append(f"r_hat of {name} is {r['r_hat']:.3f} > 1.01")
        if r["ess_bulk"] < 400 or r["ess_tail"] < 400:
            out.append(f"effective sample size of {name} is low (bulk {r['ess_bulk']:.0f}, "
                       f"tail {r['ess_tail']:.0f} < 400)")
    if not 0.15 <= diag["acceptance"] <= 0.7:
        out.append(f"mean acceptance fraction {diag['acceptance']:.2f} is outside [0.15, 0.7]")
    # physics: the strain at the deepest point for the MAP parameters
    deepest = float(np.max(lpost.curve.depth) - map_v["d0"])
    if deepest > 0 and lpost.physics == "tension":
        from .solver import solve_shape

        ind = lpost.model.indenter
        if "half_angle_deg" in map_v and isinstance(ind, Cone) and not math.isnan(map_v["half_angle_deg"]):
            ind = Cone(map_v["half_angle_deg"])
        try:
            eps = float(solve_shape(deepest, radius=map_v["radius"], indenter=ind).area_strain)
        except ValueError:
            eps = float("nan")
        diag["max_area_strain"] = eps
        if eps > LYSIS_STRAIN:
            out.append(f"the area strain at the deepest point is {eps:.1%}, past typical lysis strains "
                       f"(2-5 %): the membrane may have ruptured; consider cropping the curve")
    return out
