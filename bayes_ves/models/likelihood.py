"""The vectorized log-posterior of one force curve, assembled from declared components.

Model: ``F(d) = b + b' d + f(d - d0)`` (baseline offset b and tilt b') with ``f`` a force model
(:mod:`bayes_ves.models`: the tension model, or for comparison Hertz/Sneddon) and the residuals under a
noise model (:mod:`bayes_ves.noise`: white, Student-t, AR(1), Gaussian processes).
Every parameter is declared in :data:`bayes_ves.priors.parameters.PARAMETERS`, which
says whether it is sampled in ``log10``; ``theta`` has shape (W, P), one row per
walker, columns :attr:`LogPosterior.names`.

A noise model that can (the Gaussian processes) integrates a baseline under an
untruncated normal prior out of the likelihood exactly instead of sampling it:
:attr:`LogPosterior.marginal_baseline` then holds its prior (mean, sd), and
:meth:`LogPosterior.baseline_draws` draws it afterwards.

Outside the prior support, or beyond the force model's domain, the
log-posterior is ``-inf``.  A NaN is a bug and raises ``FloatingPointError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError, NumericalError
from bayes_ves.models import ForceModel, TensionModel, is_sharp_cone
from bayes_ves.noise import DEFAULT_NOISE, NOISE_MODELS, NoiseModel, noise_model
from bayes_ves.physics.forward import ForwardModel
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.distributions import LogUniform, Normal, Prior, Uniform
from bayes_ves.priors.parameters import PARAMETERS

__all__ = ["NOISE_MODELS", "LogPosterior", "Param"]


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


def physical_values(params: list[Param], fixed: dict[str, float], theta: np.ndarray) -> dict[str, np.ndarray]:
    """Physical values (W,) of the sampled ``params`` (columns of ``theta`` (W, P)) and of the
    ``fixed`` ones, broadcast."""
    theta = np.atleast_2d(theta)
    out = {p.name: p.physical(theta[:, k]) for k, p in enumerate(params)}
    for name, v in fixed.items():
        out[name] = np.full(theta.shape[0], v)
    return out


def sampling_vector(params: list[Param], values: dict[str, float]) -> np.ndarray:
    """The sampling vector of ``params`` from physical values (a missing name raises KeyError)."""
    return np.array([float(p.sampling(np.float64(values[p.name]))) for p in params])


def _uniform_box(p: Param) -> tuple[float, float] | None:
    """Bounds if the prior is uniform in the sampling variable (LogUniform sampled in log10)."""
    if p.log10 and isinstance(p.prior, LogUniform):
        return math.log10(p.prior.lo), math.log10(p.prior.hi)
    if not p.log10 and isinstance(p.prior, Uniform):
        return p.prior.lo, p.prior.hi
    return None


def _as_force_model(model, priors: Priors) -> ForceModel:
    """A ForceModel; a bare ForwardModel is the tension model on its tables."""
    if isinstance(model, ForceModel):
        return model
    if isinstance(model, ForwardModel):
        free = priors.half_angle_deg is not None and not priors.half_angle_deg.fixed
        if free and model.half_angle_range_deg is None:
            raise BadValueError("a sampled half-angle needs ForwardModel(..., half_angle_range_deg=...)")
        return TensionModel(model.indenter, angle_free=free and is_sharp_cone(model.indenter), forward=model)
    raise BadValueError(f"model={model!r}: expected a bayes_ves.models.ForceModel (or a ForwardModel)")


class LogPosterior:
    """log p(theta | curve) up to a constant, for arrays of walkers.

    Parameters
    ----------
    curve : ForceCurve
    model : ForceModel or ForwardModel
        The force model (:func:`bayes_ves.models.force_model`); a ForwardModel is
        the tension model (with ``half_angle_range_deg`` when the half-angle is sampled).
    priors : Priors
        One prior for every parameter of the force and noise models, and optionally
        the baseline; nothing else.
    noise : str or NoiseModel subclass
        A name of :data:`bayes_ves.noise.NOISE_MODELS`.
    """

    def __init__(self, curve: ForceCurve, model, priors: Priors, *, noise: str = DEFAULT_NOISE) -> None:
        if not isinstance(curve, ForceCurve):
            raise BadValueError(f"curve must be a ForceCurve, got {type(curve).__name__}")
        if not isinstance(priors, Priors):
            raise BadValueError("priors must be a bayes_ves.priors.collection.Priors (see default_priors)")
        noise_cls = noise_model(noise)
        noise_cls.check_available()
        self.force_model = _as_force_model(model, priors)
        self.model = getattr(self.force_model, "forward", self.force_model)
        self._check_priors(priors, noise_cls)
        self.physics = self.force_model.name
        self.curve, self.priors, self.noise = curve, priors, noise_cls.name
        self.depth = np.ascontiguousarray(curve.depth)
        self.force = np.ascontiguousarray(curve.force)
        b = priors.baseline
        self.marginal_baseline = None
        if noise_cls.integrates_baseline and isinstance(b, Normal) and math.isinf(b.lo) and math.isinf(b.hi):
            self.marginal_baseline = (float(b.mu), float(b.sd))
        self.noise_model: NoiseModel = noise_cls(self.depth, offset=self.marginal_baseline)
        self.params: list[Param] = []
        self.fixed: dict[str, float] = {}
        for name, prior in priors.items():
            if name == "baseline" and self.marginal_baseline is not None:
                continue
            if prior.fixed:
                self.fixed[name] = float(prior.value)
            else:
                self.params.append(Param(name, prior, PARAMETERS[name].log10))
        if getattr(self.force_model, "needs_fixed_radius", False) and "radius" not in self.fixed:
            raise BadValueError(f"{self.force_model.indenter!r}: a spherical probe needs a fixed (measured) "
                                "vesicle radius")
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

    def _check_priors(self, priors: Priors, noise_cls) -> None:
        fm = self.force_model
        need = (*fm.parameters, *noise_cls.parameters)
        missing = [n for n in need if n not in priors]
        extra = [n for n in priors if n not in need and n not in ("baseline", "tilt")]
        if missing or extra:
            what = f"the {fm.name} model on {fm.indenter!r} with noise={noise_cls.name!r}"
            raise BadValueError(f"{what} needs priors for {list(need)} (and optionally baseline, tilt); "
                                + (f"missing {missing}" if missing else "") + ("; " if missing and extra else "")
                                + (f"not parameters of this model: {extra}" if extra else "")
                + _noise_hint(priors, noise_cls, missing))
        free_angle = "half_angle_deg" in priors and not priors["half_angle_deg"].fixed
        if free_angle != fm.angle_free:
            raise BadValueError("a sampled half-angle needs the force model built with angle_free=True "
                                "(ForwardModel(..., half_angle_range_deg=...)), and a fixed one angle_free=False")

    # -- parameters ------------------------------------------------------------------
    @property
    def gp(self):
        """The Gaussian-process algebra (:class:`bayes_ves.noise.gp_algebra.GPNoise`) of GP noise models, else None."""
        return getattr(self.noise_model, "gp", None)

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
        out = physical_values(self.params, self.fixed, theta)
        out.setdefault("baseline", np.zeros(theta.shape[0]))
        return out

    def pack(self, values: dict[str, float]) -> np.ndarray:
        """Sampling vector from physical values (missing sampled names raise KeyError)."""
        return sampling_vector(self.params, values)

    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(theta)
        # uniform densities in the sampling variable (the defaults for T0, K_A, d0, sigma)
        # are one vectorised box test; the others are evaluated one by one
        inside = np.all((theta >= self._box_lo) & (theta <= self._box_hi), axis=1)
        lp = np.where(inside, self._box_logc, -np.inf)
        for k in self._other:
            lp += self.params[k].log_prior(theta[:, k])
        return lp

    # -- model -----------------------------------------------------------------------
    def mean_force(self, v: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Model force (W, N) at physical parameters and the in-domain flag (W,)."""
        f, inside = self.force_model.force(self.depth, v, v["d0"])
        f += v["baseline"][:, None]
        if "tilt" in v:
            f += v["tilt"][:, None] * self.depth[None, :]
        return f, inside

    def residuals(self, v: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (W, N) the noise model sees (relative to an integrated-out baseline's prior mean)
        and the in-domain flag (W,)."""
        f, inside = self.mean_force(v)
        mu = 0.0 if self.marginal_baseline is None else self.marginal_baseline[0]
        return self.force[None, :] - f - mu, inside

    def baseline_draws(self, theta: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Draws of the integrated-out baseline given each row of ``theta`` (its conditional
        posterior; ``rng=None``: conditional means), shape (W,) [N]."""
        if self.marginal_baseline is None:
            raise BadValueError("the baseline is sampled (or absent) in this posterior, not integrated out")
        v = self.unpack(np.atleast_2d(theta))
        r, _ = self.residuals(v)
        return self.marginal_baseline[0] + self.noise_model.offset_draws(r, v, rng)

    def loglike(self, v: dict[str, np.ndarray]) -> np.ndarray:
        """Summed log-likelihood (W,) at physical parameter rows ``v`` (:meth:`unpack`); -inf outside
        the model's domain."""
        return self.noise_model.loglike(self.force_model, self.force, v)

    def pointwise(self, theta: np.ndarray) -> np.ndarray:
        """Pointwise log-likelihood (W, N) (for LOO); -inf rows outside the domain.

        For AR(1) noise these are the conditional terms log p(r_i | r_{i-1}); for
        Gaussian-process noise log p(r_i | r at smaller depths).
        """
        v = self.unpack(np.atleast_2d(theta))
        r, inside = self.residuals(v)
        out = self.noise_model.pointwise(r, v)
        out[~inside] = -np.inf
        return out

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Log-posterior of each row of ``theta`` (W, P) -> (W,)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.shape[1] != self.ndim:
            raise BadValueError(f"theta has {theta.shape[1]} columns; this posterior has {self.ndim}: {self.names}")
        if np.isnan(theta).any():
            raise NumericalError(f"NaN in the parameters passed to the log-posterior: {theta}")
        lp = self.log_prior(theta)
        ok = np.isfinite(lp)
        if np.any(ok):
            lp[ok] += self.loglike(self.unpack(theta[ok]))
        if np.isnan(lp).any():
            bad = theta[np.isnan(lp)][0]
            raise NumericalError(f"log-posterior is NaN at {dict(zip(self.names, bad, strict=True))}; "
                                 "this is a bug, please report it")
        return lp


def _noise_hint(priors: Priors, noise_cls, missing: list[str]) -> str:
    """The fix, when ``priors`` are another noise model's: which model they fit, and how to get this one's."""
    if not missing:
        return ""
    fits = [m for m in NOISE_MODELS.values() if m is not noise_cls and all(n in priors for n in m.parameters)
            and not any(n in priors for n in set(noise_cls.parameters) - set(m.parameters))]
    if not fits:
        return ""
    best = max(fits, key=lambda m: len(m.parameters))
    default = " (the default)" if noise_cls.name == DEFAULT_NOISE else ""
    return (f": these priors are for noise={best.name!r} - pass noise={best.name!r} to fit with them, or take "
            f"noise={noise_cls.name!r}{default}'s priors from ModelSpec(noise={noise_cls.name!r}, ...).priors_for("
            "curve) and replace entries there")
