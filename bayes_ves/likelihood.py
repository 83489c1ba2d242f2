"""The vectorized log-posterior of one force curve.

Model: ``F(d) = b + f(d - d0)`` with ``f`` the tension-model force (zero before
contact) - or, for comparison, the conical Hertz/Sneddon force with Young's
modulus E - observed with noise of scale ``sigma``: Gaussian; Student-t with
``nu`` degrees of freedom; or AR(1) along the curve (in the stored order, i.e.
acquisition order) with lag-one correlation ``rho`` and marginal sd ``sigma``,
whose exact likelihood is O(N):

    log L = -r_0²/(2 s²) - sum_{i>0} (r_i - rho r_{i-1})² / (2 s² (1 - rho²))
            - N log s - (N - 1)/2 log(1 - rho²) - N/2 log(2 pi);

or white noise plus a Gaussian process along the depth axis (``"gp"``: Matérn-3/2;
``"gp_ripple"``: plus an SHO ripple term), through celerite2 (see :mod:`bayes_ves.gp`).
Parameters are sampled in ``log10`` for T0, K_A, E, sigma, nu and the Gaussian-process
amplitudes, lengths and quality factor; ``theta`` has shape (W, P), one row per walker.

With Gaussian-process noise a baseline under a (untruncated) normal prior is integrated
out exactly (a constant covariance term, see :mod:`bayes_ves.gp`) instead of sampled:
:attr:`LogPosterior.marginal_baseline` then holds its prior (mean, sd).

Outside the prior support, or beyond the model's domain, the log-posterior is
``-inf``.  A NaN is a bug and raises ``FloatingPointError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from .data import ForceCurve
from .forward import ForwardModel
from .priors import LogUniform, Normal, Prior, Priors, Uniform

__all__ = ["NOISE_MODELS", "LogPosterior", "Param"]

NOISE_MODELS = ("gaussian", "student", "ar1", "gp", "gp_ripple")
_GP_PARAMS = ("gp_sigma", "gp_length", "ripple_sigma", "ripple_period", "ripple_q")
_LOG10_PARAMS = ("T0", "K_A", "E", "sigma", "nu", *_GP_PARAMS)
_ORDER = ("T0", "K_A", "E", "d0", "sigma", "baseline", "radius", "half_angle_deg", "nu", "rho", *_GP_PARAMS)


@dataclass(frozen=True)
class Param:
    """One sampled parameter: its physical name, prior and sampling variable."""

    name: str
    prior: Prior
    log10: bool

    @property
    def sample_name(self) -> str:
        return f"log10_{self.name}" if self.log10 else self.name

    def physical(self, z: np.ndarray) -> np.ndarray:
        return 10.0**z if self.log10 else z

    def sampling(self, v: np.ndarray) -> np.ndarray:
        return np.log10(v) if self.log10 else v

    def log_prior(self, z: np.ndarray) -> np.ndarray:
        return self.prior.logpdf_log10(z) if self.log10 else self.prior.logpdf(z)


def _uniform_box(p: Param) -> tuple[float, float] | None:
    """Bounds if the prior is uniform in the sampling variable (LogUniform sampled in log10)."""
    if p.log10 and isinstance(p.prior, LogUniform):
        return math.log10(p.prior.lo), math.log10(p.prior.hi)
    if not p.log10 and isinstance(p.prior, Uniform):
        return p.prior.lo, p.prior.hi
    return None


class LogPosterior:
    """log p(theta | curve) up to a constant, for arrays of walkers.

    Parameters
    ----------
    curve : ForceCurve
    model : ForwardModel
        With ``half_angle_range_deg`` when the half-angle is sampled.
    priors : Priors
    noise : {"gaussian", "student", "ar1", "gp", "gp_ripple"}
    """

    def __init__(self, curve: ForceCurve, model: ForwardModel, priors: Priors, *, noise: str = "gaussian") -> None:
        if noise not in NOISE_MODELS:
            raise ValueError(f"noise={noise!r}: expected one of {NOISE_MODELS}")
        if (noise == "student") != (priors.nu is not None):
            raise ValueError("Student-t noise needs a prior for nu (and the other noise models none)")
        if (noise == "ar1") != (priors.rho is not None):
            raise ValueError("AR(1) noise needs a prior for rho (and the other noise models none)")
        gp_needed = {"gp": ("gp_sigma", "gp_length"), "gp_ripple": _GP_PARAMS}.get(noise, ())
        for name in _GP_PARAMS:
            if (name in gp_needed) != (getattr(priors, name) is not None):
                raise ValueError(f"noise={noise!r} needs priors for {list(gp_needed) or 'no GP parameters'}; "
                                 f"{name} is {'missing' if name in gp_needed else 'set'}")
        self.physics = "hertz" if priors.E is not None else "tension"
        self.curve, self.model, self.priors, self.noise = curve, model, priors, noise
        self.depth = np.ascontiguousarray(curve.depth)
        self.force = np.ascontiguousarray(curve.force)
        self.params: list[Param] = []
        self.fixed: dict[str, float] = {}
        b = priors.baseline
        self.marginal_baseline = None
        if noise in ("gp", "gp_ripple") and isinstance(b, Normal) and math.isinf(b.lo) and math.isinf(b.hi):
            self.marginal_baseline = (float(b.mu), float(b.sd))
        for name in _ORDER:
            prior = getattr(priors, name)
            if prior is None or (name == "baseline" and self.marginal_baseline is not None):
                continue
            if prior.fixed:
                self.fixed[name] = float(prior.value)
            else:
                self.params.append(Param(name, prior, name in _LOG10_PARAMS))
        if self.physics == "tension" and "half_angle_deg" not in self.fixed and model.half_angle_range_deg is None:
            raise ValueError("a sampled half-angle needs ForwardModel(..., half_angle_range_deg=...)")
        self._const = -0.5 * math.log(2.0 * math.pi)
        self.gp = None
        if noise in ("gp", "gp_ripple"):
            from .gp import GPNoise

            self.gp = GPNoise(self.depth, ripple=(noise == "gp_ripple"),
                              offset_sd=None if self.marginal_baseline is None else self.marginal_baseline[1])
        self._box_lo = np.full(self.ndim, -np.inf)
        self._box_hi = np.full(self.ndim, np.inf)
        self._box_logc = 0.0
        self._other = []
        for k, p in enumerate(self.params):
            box = _uniform_box(p)
            if box is None:
                self._other.append(k)
            else:
                self._box_lo[k], self._box_hi[k] = box
                self._box_logc -= math.log(box[1] - box[0])

    @property
    def names(self) -> list[str]:
        """Names of the sampling variables, in column order."""
        return [p.sample_name for p in self.params]

    @property
    def ndim(self) -> int:
        return len(self.params)

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Physical values of every parameter, shape (W,) (fixed ones broadcast)."""
        theta = np.atleast_2d(theta)
        out = {p.name: p.physical(theta[:, k]) for k, p in enumerate(self.params)}
        for name, v in self.fixed.items():
            out[name] = np.full(theta.shape[0], v)
        out.setdefault("baseline", np.zeros(theta.shape[0]))
        return out

    def pack(self, values: dict[str, float]) -> np.ndarray:
        """Sampling vector from physical values (missing sampled names raise KeyError)."""
        return np.array([float(p.sampling(np.float64(values[p.name]))) for p in self.params])

    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(theta)
        # uniform densities in the sampling variable (the defaults for T0, K_A, d0, sigma)
        # are one vectorised box test; the others are evaluated one by one
        inside = np.all((theta >= self._box_lo) & (theta <= self._box_hi), axis=1)
        lp = np.where(inside, self._box_logc, -np.inf)
        for k in self._other:
            lp += self.params[k].log_prior(theta[:, k])
        return lp

    def mean_force(self, v: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Model force (W, N) at physical parameters and the in-domain flag (W,)."""
        if self.physics == "hertz":
            f = self.model.force(self.depth, v["E"], shift=v["d0"])
            inside = np.ones(f.shape[0], dtype=bool)
        else:
            theta_kw = {} if "half_angle_deg" in self.fixed else {"half_angle_deg": v["half_angle_deg"]}
            f, inside = self.model.force(self.depth, v["T0"], v["K_A"], v["radius"], shift=v["d0"],
                                         out_of_domain="mask", **theta_kw)
        f += v["baseline"][:, None]
        return f, inside

    def _sums(self, v, **kw):
        if self.physics == "hertz":
            return self.model.residual_sums(self.depth, self.force, v["E"], v["d0"], v["baseline"], **kw)
        theta_kw = {} if "half_angle_deg" in self.fixed else {"half_angle_deg": v["half_angle_deg"]}
        return self.model.residual_sums(self.depth, self.force, v["T0"], v["K_A"], v["radius"], v["d0"],
                                        v["baseline"], **theta_kw, **kw)

    def _gp_resid(self, f: np.ndarray) -> np.ndarray:
        """Residuals for the GP likelihood: relative to the integrated-out baseline's prior mean."""
        mu = 0.0 if self.marginal_baseline is None else self.marginal_baseline[0]
        return self.force[None, :] - f - mu

    def baseline_draws(self, theta: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Draws of the integrated-out baseline given each row of ``theta`` (its conditional
        posterior; ``rng=None``: conditional means), shape (W,) [N]."""
        if self.marginal_baseline is None:
            raise ValueError("the baseline is sampled (or absent) in this posterior, not integrated out")
        v = self.unpack(np.atleast_2d(theta))
        f, _ = self.mean_force(v)
        return self.marginal_baseline[0] + self.gp.offset_draws(self._gp_resid(f), v, rng)

    def _loglike(self, v: dict[str, np.ndarray]) -> np.ndarray:
        """Summed log-likelihood per row (-inf outside the model's domain)."""
        sigma = v["sigma"]
        n = self.force.size
        if self.gp is not None:
            f, inside = self.mean_force(v)
            ll = np.full(f.shape[0], -np.inf)
            if np.any(inside):
                sub = {k: a[inside] for k, a in v.items()}
                ll[inside] = self.gp.loglike(self._gp_resid(f[inside]), sub)
            return ll
        if self.noise == "gaussian":
            sse, inside = self._sums(v)
            ll = -0.5 * sse / sigma**2 - n * np.log(sigma) + n * self._const
        elif self.noise == "student":
            nu = v["nu"]
            s, inside = self._sums(v, scale=1.0 / (nu * sigma**2))
            ll = n * (special.gammaln((nu + 1) / 2) - special.gammaln(nu / 2) - 0.5 * np.log(nu * math.pi)
                      - np.log(sigma)) - 0.5 * (nu + 1) * s
        else:
            rho = v["rho"]
            one = 1.0 - rho**2
            s, inside = self._sums(v, ar1=rho)
            ll = -0.5 * s / (sigma**2 * one) - n * np.log(sigma) - 0.5 * (n - 1) * np.log(one) + n * self._const
        ll[~inside] = -np.inf
        return ll

    def pointwise(self, theta: np.ndarray) -> np.ndarray:
        """Pointwise log-likelihood (W, N) (for LOO); -inf rows outside the domain.

        For AR(1) noise these are the conditional terms log p(r_i | r_{i-1}); for
        Gaussian-process noise log p(r_i | r at smaller depths).
        """
        theta = np.atleast_2d(theta)
        v = self.unpack(theta)
        f, inside = self.mean_force(v)
        resid = self.force[None, :] - f
        sigma = v["sigma"][:, None]
        if self.gp is not None:
            out = self.gp.pointwise(self._gp_resid(f), v)
        elif self.noise == "gaussian":
            out = -0.5 * (resid / sigma) ** 2 - np.log(sigma) + self._const
        elif self.noise == "student":
            nu = v["nu"][:, None]
            out = (special.gammaln((nu + 1) / 2) - special.gammaln(nu / 2) - 0.5 * np.log(nu * math.pi)
                   - np.log(sigma) - 0.5 * (nu + 1) * np.log1p((resid / sigma) ** 2 / nu))
        else:
            # conditional terms: r_0 given nothing, r_i given r_{i-1} (they sum to the likelihood)
            rho = v["rho"][:, None]
            s2 = sigma**2 * (1.0 - rho**2)
            out = np.empty_like(resid)
            out[:, :1] = -0.5 * (resid[:, :1] / sigma) ** 2 - np.log(sigma) + self._const
            e = resid[:, 1:] - rho * resid[:, :-1]
            out[:, 1:] = -0.5 * e**2 / s2 - 0.5 * np.log(s2) + self._const
        out[~inside] = -np.inf
        return out

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Log-posterior of each row of ``theta`` (W, P) -> (W,)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.shape[1] != self.ndim:
            raise ValueError(f"theta has {theta.shape[1]} columns; this posterior has {self.ndim}: {self.names}")
        if np.isnan(theta).any():
            raise FloatingPointError(f"NaN in the parameters passed to the log-posterior: {theta}")
        lp = self.log_prior(theta)
        ok = np.isfinite(lp)
        if np.any(ok):
            lp[ok] += self._loglike(self.unpack(theta[ok]))
        if np.isnan(lp).any():
            bad = theta[np.isnan(lp)][0]
            raise FloatingPointError(f"log-posterior is NaN at {dict(zip(self.names, bad, strict=True))}; "
                                     "this is a bug, please report it")
        return lp
