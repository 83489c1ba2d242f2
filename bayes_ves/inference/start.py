"""The start of a fit: where the posterior is before any sampling.

:func:`initial_estimate` scans the contact offset over its prior range (for each d0 the force is linear in
its amplitudes: a non-negative least squares, the baseline profiled out) and takes the noise model's
moment estimates from the residuals; :func:`scan_marginal` does the same on the posterior with the
amplitudes integrated out and records the other basins it finds; the polishes (Nelder-Mead) and a
finite-difference Laplace covariance place the walkers.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.inference import engine, marginal
from bayes_ves.inference.linear import ContactBasis, baseline_fit, scan_contact
from bayes_ves.models.likelihood import LogPosterior
from bayes_ves.priors.parameters import PARAMETERS

__all__ = ["NM_FATOL", "SCAN_REFINE_NATS", "SECOND_MODE_NATS", "initial_estimate", "initial_walkers",
           "other_maxima", "polish_estimate", "polish_marginal", "scan_grid", "scan_marginal"]


# -- deterministic start -----------------------------------------------------------
def initial_estimate(lpost: LogPosterior, *, polish: bool = True,
                     basis: ContactBasis | None = None) -> dict[str, float]:
    """Deterministic point estimate: d0 scan with linear least squares, then (``polish``) Nelder-Mead.

    ``basis``: the scan's columns (:func:`~bayes_ves.inference.linear.contact_basis` of the curve with
    ``lpost``'s force model and priors), when the caller has them already.

    Returns physical values of every parameter (the approximate MAP).
    """
    pri, curve, fm = lpost.priors, lpost.curve, lpost.force_model
    scan = scan_contact(fm, pri, curve.depth, curve.force, basis=basis)
    k = scan.best
    amps = (scan.a[k], scan.c[k])[:scan.n_amplitudes]
    start = {"d0": scan.d0[k], **scan.geometry, **dict(zip(fm.amplitudes, amps, strict=True))}
    resid = scan.residual(curve.force)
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
    return polish_estimate(lpost, start) if polish else {**start, **lpost.fixed}


#: The polishes stop when the simplex's log densities lie within this many nats of its best (no tolerance on the
#: coordinates, whose units differ: metres, log10, logits).  A start for the walkers and their Laplace
#: covariance needs no more; 1e-9 nats with 1e-10 on the coordinates took 2000-3700 evaluations a polish on the
#: contract curves (2-5 s with a ripple term), most of them within 1e-3 nats of the end, and as many again from a
#: start already within 1e-3 nats.
NM_FATOL = 1e-6


def _nelder_mead(post, x0: np.ndarray) -> np.ndarray:
    """Nelder-Mead from x0 on the log-posterior callable ``post`` until the simplex's log densities lie within
    :data:`NM_FATOL` nats of its best; the better of the two."""
    from scipy.optimize import minimize

    def nlp(x):
        v = post(x[None, :])[0]
        return -v if np.isfinite(v) else 1e300

    res = minimize(nlp, x0, method="Nelder-Mead",
                   options={"maxiter": 4000, "maxfev": 8000, "xatol": math.inf, "fatol": NM_FATOL, "adaptive": True})
    return res.x if res.fun <= nlp(x0) else x0


def polish_estimate(lpost: LogPosterior, start: dict) -> dict[str, float]:
    """Nelder-Mead on the full log-posterior from ``start``."""
    best = _nelder_mead(lpost, lpost.pack(start))
    return {name: float(v[0]) for name, v in lpost.unpack(best[None, :]).items()}


def polish_marginal(mpost, start: dict) -> dict[str, float]:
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
#: The scan over contact offset x radius runs coarse to fine (:func:`scan_grid`): every node next to one within
#: this many nats of the best is computed, until none is left.  A node the rule leaves out lies this far below the
#: best at each computed neighbour: within 5 nats of the best it would need a drop of more than 55 nats within
#: one node spacing (a 61st of the contact's prior range, 14 % of radius), several times the steepest of the test
#: scans.
SCAN_REFINE_NATS = 60.0


def scan_grid(evaluate, shape: tuple[int, int]) -> tuple[np.ndarray, int]:
    """A log density on a grid of ``shape``, coarse to fine: every second node of each axis (and the last), then,
    until none is left, the nodes next to (8 neighbours) one within :data:`SCAN_REFINE_NATS` of the best so far.

    ``evaluate(i, j)`` returns the log density (n,) at the nodes of index arrays ``i``, ``j`` (n,).  Nodes left
    out are ``-inf``.  Every node within the margin of the best has all its neighbours computed, so the best node,
    the nodes within :data:`SECOND_MODE_NATS` of it, their flood fill and their local maxima
    (:func:`other_maxima`) are the full grid's wherever the density falls less than the margin between
    neighbours.  Returns the grid and the number of nodes computed.
    """
    lp = np.full(shape, -np.inf)
    done = np.zeros(shape, dtype=bool)
    todo = np.zeros(shape, dtype=bool)
    todo[::2, ::2] = True
    todo[-1, ::2] = todo[::2, -1] = todo[-1, -1] = True
    while np.any(todo):
        i, j = np.nonzero(todo)
        lp[i, j] = evaluate(i, j)
        done |= todo
        finite = np.isfinite(lp)
        if not np.any(finite):
            break
        near = finite & (lp >= float(np.max(lp[finite])) - SCAN_REFINE_NATS)
        grown = near.copy()
        grown[1:] |= near[:-1]
        grown[:-1] |= near[1:]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        todo = grown & ~done
    return lp, int(done.sum())


def scan_marginal(mpost, start: dict, *, radii: bool = True) -> tuple[dict, dict]:
    """A global look before the local polish: the marginal posterior on a grid of contact offsets
    (the d0 prior range, 61 nodes) x vesicle radii (25 nodes in log spacing over a sampled radius's
    prior range, else - or with ``radii=False`` - the start's radius), the other parameters at ``start``.
    With radii the grid runs coarse to fine (:func:`scan_grid`): 400-800 of its 1525 nodes on white-noise test
    curves, the others far below the best (most of them where the posterior is flat over the grid).

    Returns the best node as a start (when it beats ``start``) and a record: the nodes, how many were computed,
    the best value, and any other local maximum of the grid within :data:`SECOND_MODE_NATS` of the best and
    separated from it (a posterior with two basins: the walkers start in the better one, and the
    fit warns).  Cost: 61 marginal evaluations, up to 1525 with radii.
    """
    from bayes_ves.inference.linear import d0_grid

    pri = mpost.priors
    sampled = set(mpost.names)
    if "d0" not in sampled:
        return start, None
    d0s = d0_grid(pri.d0, 61)
    rp = pri.get("radius")
    radii = (np.geomspace(rp.lo, rp.hi, 25) if radii and "radius" in sampled and math.isfinite(rp.lo) and rp.lo > 0
             and math.isfinite(rp.hi) else np.array([start.get("radius", math.nan)]))
    scalars = {name: float(v) for name, v in start.items() if np.ndim(v) == 0}

    def evaluate(i, j):
        # the nodes' rows, the other parameters at the start (each packed on its own)
        nodes = {name: np.full(i.size, v) for name, v in scalars.items()}
        nodes["d0"] = d0s[i]
        if "radius" in start:
            nodes["radius"] = radii[j]
        return mpost(np.column_stack([p.sampling(nodes[p.name]) for p in mpost.params]))

    if radii.size > 1:
        lp, computed = scan_grid(evaluate, (d0s.size, radii.size))
    else:
        i = np.arange(d0s.size)
        lp, computed = evaluate(i, np.zeros_like(i)).reshape(d0s.size, 1), int(d0s.size)
    x0 = mpost.pack(start)
    lp0 = float(mpost(x0[None, :])[0])
    rec = {"nodes": [int(d0s.size), int(radii.size)], "computed": computed, "start_log_post": lp0}
    if not np.any(np.isfinite(lp)):
        return start, rec
    i, j = np.unravel_index(int(np.nanargmax(np.where(np.isfinite(lp), lp, -np.inf))), lp.shape)
    best = float(lp[i, j])
    rec["best"] = {"d0": float(d0s[i]), "radius": float(radii[j]), "log_post": best}
    rec["other_modes"] = other_maxima(lp, (i, j), d0s, radii, best - SECOND_MODE_NATS)
    if best > lp0:
        start = {**start, "d0": float(d0s[i])}
        if "radius" in sampled:
            start["radius"] = float(radii[j])
    return start, rec


def other_maxima(lp, best, d0s, radii, floor) -> list[dict]:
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


def initial_walkers(lpost, x, nwalkers, rng):
    cov = _laplace(lpost, x)
    chol = np.diag(10 * _steps(lpost, x)) if cov is None else np.linalg.cholesky(cov)
    return engine.place_walkers(lpost, x, chol, nwalkers, rng)
