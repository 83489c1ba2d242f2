"""The amplitudes after an MCMC run over the rest: drawn exactly from their conditional posterior with an
importance correction for their priors (Pareto k-hat checked, :mod:`bayes_ves.inference.marginal`), and
the check the engine runs on them before it accepts convergence (:class:`AmplitudeRhat`)."""

from __future__ import annotations

import numpy as np

from bayes_ves.inference import engine, marginal
from bayes_ves.results.states import Amplitudes

__all__ = ["AmplitudeRhat", "draw_linear"]


def draw_linear(mpost, post: np.ndarray, rng: np.random.Generator, blobs: np.ndarray | None = None):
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


class AmplitudeRhat:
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
        self.draws, self.info = draw_linear(self.mpost, post, self.rng, blobs)
        if self.draws is None:
            return ""
        rhat, _ = engine.chain_diagnostics(self.draws)
        self.info["rhat_drawn"] = rhat
        self.first = self.first or n_steps
        if rhat <= self.max_rhat or n_steps >= 3 * self.first:
            return ""
        return f"with the amplitudes drawn, R-hat {rhat:.3f} > {self.max_rhat}"
