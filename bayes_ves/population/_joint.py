"""Joint hierarchical model: every vesicle's parameters and the hyperparameters in one run.

For small studies (up to about 6 vesicles; emcee struggles past ~50 dimensions).
T0 or K_A of a vesicle whose data are weak for it (its own posterior wider than
half the population spread first estimated from the vesicles' medians) is
non-centred, ``log10 T0_j = mu_T + tau_T z_T,j`` with ``z ~ Normal(0, 1)``;
those of well-measured vesicles are centred (sampled directly under the
population density), which mixes far better when the data dominate.  The other
parameters of each vesicle (contact offset, noise, baseline, ...) keep the
priors of its own fit.  As in the two-stage method the population density is
not renormalised to the interim box: each vesicle's (log10 T0, log10 K_A) stays inside
the support of its own interim prior, as in the two-stage method.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.errors import BadValueError, NumericalError
from bayes_ves.inference import engine
from bayes_ves.population.hierarchy import hyper_log_prior
from bayes_ves.results.replay import posterior_of

__all__ = ["sample_joint"]

#: Centre a vesicle's T0 or K_A when its own posterior sd is below this fraction of the first
#: estimate of the population spread (its data dominate); else non-centre it.
_CENTRE_RATIO = 0.5


def _log_normal2_rows(theta, mu, tau, rho):
    """log N(theta_w; mu_w, Sigma_w) row by row: all arrays (W, 2) / (W,) -> (W,)."""
    d = (theta - mu) / tau
    q = (d[:, 0] ** 2 - 2 * rho * d[:, 0] * d[:, 1] + d[:, 1] ** 2) / (1 - rho**2)
    return -0.5 * q - np.log(2 * math.pi * tau[:, 0] * tau[:, 1] * np.sqrt(1 - rho**2))


def sample_joint(results, layout, gidx, bounds, *, seed=0, nwalkers=None, steps=4000, progress=False,
                 max_factor=8, supports=None):
    """emcee over (hyperparameters, per-vesicle parameters); returns the hyperparameter chain.

    Parameters
    ----------
    results : list of FitResult
    layout : bayes_ves.population.hierarchy.Layout
    gidx : list of int
        Group index of each result.
    bounds : ndarray, shape (2, 2)
        Range of the group means (log10 T0, log10 K_A; columns lo, hi).
    supports : ndarray, shape (M, 2, 2), optional
        Each vesicle's interim support in log10 (``VesiclePosterior.support``; may hold
        infinities); default ``bounds`` for every vesicle.
    seed, nwalkers, steps, progress, max_factor
        Sampler settings (the run may be extended to ``max_factor * steps``).

    Returns
    -------
    chain : ndarray, shape (draws, walkers, hyperparameters)
    extra : dict
    diagnostics : dict
    """

    if len(results) > 8:
        raise BadValueError(f"the joint mode is for small studies (<= 8 vesicles); got {len(results)}: "
                            "use method='two-stage'")
    posts = [posterior_of(r) for r in results]
    supports = np.broadcast_to(bounds, (len(results), 2, 2)) if supports is None else np.asarray(supports, float)
    if supports.shape != (len(results), 2, 2):
        raise BadValueError(f"supports must have shape ({len(results)}, 2, 2), got {supports.shape}")
    nh = len(layout.names)
    blocks, start = [], nh
    for lp in posts:
        names = lp.names
        if names[:2] != ["log10_T0", "log10_K_A"]:
            raise BadValueError("joint pooling needs T0 and K_A sampled in every fit")
        blocks.append((start, start + len(names)))
        start += len(names)
    ndim = start

    def log_prob(X):
        X = np.atleast_2d(X)
        alpha = X[:, :nh]
        lp = hyper_log_prior(layout, alpha, bounds)
        for (a, b), post, gi, cen, box in zip(blocks, posts, gidx, centred, supports, strict=True):
            ok = np.isfinite(lp)
            if not ok.any():
                break
            mu, tau, rho = layout.split(alpha[ok], gi)
            z = X[ok, a:b]
            theta = z.copy()
            if layout.correlated:
                if cen[0] or cen[1]:
                    add = _log_normal2_rows(theta[:, :2], mu, tau, rho)
                else:
                    theta[:, 0] = mu[:, 0] + tau[:, 0] * z[:, 0]
                    theta[:, 1] = mu[:, 1] + tau[:, 1] * (rho * z[:, 0] + np.sqrt(1 - rho**2) * z[:, 1])
                    add = -0.5 * (z[:, 0] ** 2 + z[:, 1] ** 2) - math.log(2 * math.pi)
            else:                      # diagonal: each of T0, K_A centred or not on its own
                add = np.zeros(z.shape[0])
                for i in range(2):
                    if cen[i]:
                        d = (theta[:, i] - mu[:, i]) / tau[:, i]
                        add += -0.5 * d**2 - np.log(tau[:, i])
                    else:
                        theta[:, i] = mu[:, i] + tau[:, i] * z[:, i]
                        add += -0.5 * z[:, i] ** 2
                add -= math.log(2 * math.pi)
            inside = np.all((theta[:, :2] >= box[:, 0]) & (theta[:, :2] <= box[:, 1]), axis=1)
            for k in range(2, b - a):
                add = add + post.params[k].log_prior(theta[:, k])
            add = np.where(inside, add, -np.inf)
            good = np.isfinite(add)
            if good.any():
                add[good] += post.loglike(post.unpack(theta[good]))
            sub = lp[ok]
            sub += add
            lp[ok] = sub
        if np.isnan(lp).any():
            raise NumericalError("joint log-probability is NaN; this is a bug")
        return lp

    rng = np.random.default_rng(seed)
    nwalkers = nwalkers or max(64, 2 * ndim + 2)
    # start: population from the vesicles' medians, vesicles at their own medians
    own = [np.column_stack([np.log10(r.samples("T0")), np.log10(r.samples("K_A"))]) for r in results]
    med = [np.median(o, axis=0) for o in own]
    own_sd = [np.std(o, axis=0) for o in own]
    x = np.zeros(ndim)
    for gi in range(len(layout.groups)):
        own = np.array([m for m, g in zip(med, gidx, strict=True) if g == gi])
        o = gi * layout.per_group
        x[o:o + 2] = own.mean(axis=0)
        x[o + 2:o + 4] = np.log10(np.clip(own.std(axis=0, ddof=1), 0.05, 2.0))
    centred = []
    scale = np.full(ndim, 0.02)
    for (a, _b), post, r, gi, m, sd in zip(blocks, posts, results, gidx, med, own_sd, strict=True):
        o = gi * layout.per_group
        cen = tuple(bool(v) for v in sd < _CENTRE_RATIO * 10 ** x[o + 2:o + 4])   # per parameter: data strong?
        if layout.correlated and any(cen):
            cen = (True, True)
        centred.append(cen)
        for i in range(2):
            if cen[i]:
                x[a + i] = m[i]
                scale[a + i] = 0.5 * sd[i]
            else:
                x[a + i] = (m[i] - x[o + i]) / 10 ** x[o + 2 + i]
        draws = r.draws()
        for k, p in enumerate(post.params[2:], start=2):
            v = np.median(draws[p.name])
            x[a + k] = math.log10(v) if p.log10 else v
    for (a, _b), post in zip(blocks, posts, strict=True):
        for k, p in enumerate(post.params[2:], start=2):
            if p.name == "d0":
                scale[a + k] = 2e-9
            elif p.name == "baseline":
                scale[a + k] = 1e-12
            elif p.name == "tilt":
                scale[a + k] = 1e-6                # 1 pN/µm
            elif p.name == "radius":
                scale[a + k] = 1e-8
    p0 = engine.place_walkers(log_prob, x, scale, nwalkers, rng, shrink=0.5, tries=30)
    rule = engine.Rule(max_steps=max_factor * steps, min_steps=steps, check_every=steps)
    run = engine.run(log_prob, p0, seed=seed, rule=rule, watch=slice(0, nh), progress=progress, desc="joint")
    chain = run.posterior()[:, :, :nh]
    names = list(layout.names) + [f"vesicle_{k}" for k in range(ndim - nh)]
    diag = run.diagnostics(names)
    diag["tau"] = {n: diag["tau"][n] for n in layout.names}
    finite = run.tau[np.isfinite(run.tau)]
    diag.update({"tau_max_all": float(finite.max()) if finite.size else None, "n_walkers": nwalkers, "ndim": ndim,
                 "centred": centred})
    return chain, {"joint_ndim": ndim, "centred": centred}, diag
