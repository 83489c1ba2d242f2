"""Recompute what a result does not store: its log-posterior, pointwise log-likelihood and predictive.

A result stores its posterior draws, the data and the records of how it was
fitted (force model, noise model, priors).  From those, :func:`posterior_of`
rebuilds the exact log-posterior, :func:`log_likelihood` the pointwise terms
LOO needs and :func:`posterior_predictive` the replicated data, whose noise
draws come from the seed recorded at fit time - so they are the ones the fit's
checks saw.  Functions take any object with ``settings``, ``priors``,
``curve``, ``indenter`` and ``draws()`` (a :class:`bayes_ves.results.result.FitResult`).
"""

from __future__ import annotations

import numpy as np

from bayes_ves.models import DEFAULT_MODEL, ForceModel, force_model, force_model_from_dict
from bayes_ves.models.likelihood import LogPosterior

__all__ = [
    "PREDICTIVE_SEED_STREAM",
    "force_group",
    "force_model_of",
    "log_likelihood",
    "posterior_of",
    "posterior_predictive",
    "predictive_arrays",
    "predictive_draw_index",
]

#: Second word of the seed sequence of the predictive's noise draws: default_rng([seed, this]).
PREDICTIVE_SEED_STREAM = 1


def force_model_of(result) -> ForceModel:
    """The force model a result was fitted with, rebuilt from its record."""
    s = result.settings
    if "force_model" in s:
        return force_model_from_dict(s["force_model"])
    # results written before the force-model record
    return force_model(s.get("model", DEFAULT_MODEL), result.indenter,
                       angle_free="half_angle_deg" in s.get("sampled", []))


def posterior_of(result) -> LogPosterior:
    """The log-posterior a result was sampled from."""
    return LogPosterior(result.curve, force_model_of(result), result.priors, noise=result.settings["noise"])


def _theta(lpost: LogPosterior, draws: dict) -> np.ndarray:
    """Sampling vectors (chain * draw, P), chain-major, of stored draws."""
    return np.column_stack([p.sampling(draws[p.name].reshape(-1)) for p in lpost.params])


def log_likelihood(result):
    """The ``log_likelihood`` group: pointwise terms (chain, draw, obs), float32."""
    lpost = posterior_of(result)
    draws = result.draws()
    shape = next(iter(draws.values())).shape
    return force_group(lpost.pointwise(_theta(lpost, draws)).reshape(*shape, -1).astype(np.float32))


def force_group(a: np.ndarray, draw: np.ndarray | None = None):
    """A (chain, draw, obs) group holding one variable ``force`` (draw coordinates default 0..)."""
    import xarray as xr

    draw = np.arange(a.shape[1]) if draw is None else draw
    return xr.DataTree(xr.Dataset({"force": (("chain", "draw", "obs"), a)},
                                  coords={"chain": np.arange(a.shape[0]), "draw": draw, "obs": np.arange(a.shape[2])}))


def predictive_draw_index(n_stored: int, n_chains: int, n_predictive: int) -> np.ndarray:
    """Evenly spaced stored draws of every chain used for the posterior predictive."""
    m = min(n_stored, max(1, -(-n_predictive // n_chains)))
    return np.unique(np.linspace(0, n_stored - 1, m).round().astype(int))


def predictive_arrays(lpost: LogPosterior, draws: dict, pick: np.ndarray, seed: int):
    """Model means and replicated data (chains, len(pick), N) [N], and the parameter rows used.

    ``draws``: stored draws by name, (chains, stored); ``pick``: draw indices; the noise draws
    come from ``default_rng([seed, PREDICTIVE_SEED_STREAM])``.
    """
    n_chains = next(iter(draws.values())).shape[0]
    sub = {k: a[:, pick].reshape(-1) for k, a in draws.items()}
    v = lpost.unpack(_theta(lpost, sub))
    if "baseline" in sub:                          # sampled, or drawn after being integrated out
        v["baseline"] = sub["baseline"]
    mean, _ = lpost.mean_force(v)
    rng = np.random.default_rng([int(seed), PREDICTIVE_SEED_STREAM])
    yrep = lpost.noise_model.draw(v, mean.shape[0], rng)
    yrep += mean                                   # in place (the same sums): one (W, N) array fewer
    return mean.reshape(n_chains, pick.size, -1), yrep.reshape(n_chains, pick.size, -1), v


def posterior_predictive(result):
    """The ``posterior_predictive`` group (chain, draw, obs), float32, as at fit time."""
    s = result.settings
    draws = result.draws()
    n_chains, n_stored = next(iter(draws.values())).shape
    rec = s.get("predictive", {"seed": s.get("seed", 0), "n_predictive": 200})
    pick = predictive_draw_index(n_stored, n_chains, int(rec["n_predictive"]))
    _, yrep, _ = predictive_arrays(posterior_of(result), draws, pick, int(rec["seed"]))
    return force_group(yrep.astype(np.float32), draw=pick)
