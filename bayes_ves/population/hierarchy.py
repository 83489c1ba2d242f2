"""The population model shared by the two-stage and the joint pooling.

Per group g, ``(log10 T0_j, log10 K_A_j) ~ Normal(mu_g, Sigma_g)``; the
hyperparameters of each group sit in a :class:`Layout`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LOG10_TAU_BOUNDS", "TAU_SCALE_DEX", "Layout", "hyper_log_prior", "log_normal2"]

#: Scale of the half-normal hyperprior of the population spreads [dex].
TAU_SCALE_DEX = 1.0
#: Range of log10 tau [dex] sampled.
LOG10_TAU_BOUNDS = (-3.0, 1.0)


@dataclass
class Layout:
    """Where each group's hyperparameters (mu_T0, mu_K_A, log10 tau_T0, log10 tau_K_A[, rho]) sit."""

    groups: list
    correlated: bool
    names: list = field(default_factory=list)

    def __post_init__(self):
        for g in self.groups:
            self.names += [f"mu_log10_T0[{g}]", f"mu_log10_K_A[{g}]", f"log10_tau_T0[{g}]", f"log10_tau_K_A[{g}]"]
            if self.correlated:
                self.names.append(f"rho[{g}]")

    @property
    def per_group(self) -> int:
        return 5 if self.correlated else 4

    def split(self, alpha: np.ndarray, gi: int):
        """mu (W, 2), tau (W, 2), rho (W,) of group gi from hyperparameters (W, P)."""
        o = gi * self.per_group
        mu = alpha[:, o:o + 2]
        tau = 10.0 ** alpha[:, o + 2:o + 4]
        rho = alpha[:, o + 4] if self.correlated else np.zeros(alpha.shape[0])
        return mu, tau, rho


def log_normal2(theta, mu, tau, rho):
    """log N(theta; mu, Sigma) for theta (K, 2) and hyperparameters per walker -> (W, K)."""
    d = (theta[None, :, :] - mu[:, None, :]) / tau[:, None, :]
    r = rho[:, None]
    q = (d[..., 0] ** 2 - 2 * r * d[..., 0] * d[..., 1] + d[..., 1] ** 2) / (1 - r**2)
    return -0.5 * q - np.log(2 * math.pi * tau[:, 0] * tau[:, 1] * np.sqrt(1 - rho**2))[:, None]


def hyper_log_prior(layout: Layout, alpha: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Log hyperprior (W,) of hyperparameter rows alpha (W, P): uniform mu within ``bounds`` (2, 2),
    half-normal tau (scale TAU_SCALE_DEX) sampled in log10 tau, uniform rho."""
    lp = np.zeros(alpha.shape[0])
    for gi in range(len(layout.groups)):
        mu, tau, rho = layout.split(alpha, gi)
        o = gi * layout.per_group
        lt = alpha[:, o + 2:o + 4]
        ok = np.all((mu >= bounds[:, 0]) & (mu <= bounds[:, 1]), axis=1)
        ok &= np.all((lt >= LOG10_TAU_BOUNDS[0]) & (lt <= LOG10_TAU_BOUNDS[1]), axis=1)
        ok &= np.abs(rho) < 1
        # half-normal on tau, sampled in log10 tau (Jacobian tau ln 10)
        lp += np.where(ok, np.sum(-0.5 * (tau / TAU_SCALE_DEX) ** 2 + np.log(tau), axis=1), -np.inf)
    return lp
