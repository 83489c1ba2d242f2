"""Configuration as data: the model specification and the sampler settings.

:class:`ModelSpec` says *what* is fitted (indenter, force model, noise model,
priors or the knobs of the default priors: radius and angle uncertainty,
baseline); :class:`SamplerSettings` says *how* it is sampled (walkers, the
convergence rule, what is stored).  Both are small frozen, keyword-only
dataclasses; :func:`canonical` turns them (and indenters, priors,
preprocessing settings) into plain JSON-able data, which results record and
batches hash, so that equal settings hash equally whatever their repr.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.units import parse_length
from bayes_ves.errors import BadValueError
from bayes_ves.inference.default_priors import default_priors, prior_names
from bayes_ves.inference.engine import Rule
from bayes_ves.models import DEFAULT_MODEL, FORCE_MODELS, ForceModel, force_model
from bayes_ves.noise import DEFAULT_NOISE, NoiseModel, noise_model
from bayes_ves.physics.indenters import Cone, Indenter, indenter_to_dict
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.parameters import HALF_ANGLE_RANGE_DEG, HALF_ANGLE_RANGE_TEXT, RADIUS_PRIOR_TEXT

__all__ = ["DEFAULT", "FROM_CURVE", "METHODS", "ModelSpec", "SamplerSettings", "canonical", "canonical_hash"]

#: Sentinel: take the vesicle radius (and its sd) from the curve's metadata.
FROM_CURVE = "from curve"


class _Default:
    """The sentinel :data:`DEFAULT`."""

    def __repr__(self) -> str:
        return "<the SamplerSettings default>"


#: Sentinel for a setting left out: its default is :class:`SamplerSettings`'s (written there alone).
DEFAULT = _Default()
_UNMEASURED = ("unknown", "none", "unmeasured")


def _radius_value(radius):
    """FROM_CURVE, None (not measured) or a radius in metres; strings with units are parsed."""
    if radius is None or (isinstance(radius, str) and radius == FROM_CURVE):
        return radius
    if isinstance(radius, str):
        if radius.strip().lower() in _UNMEASURED:
            return None
        radius = parse_length(radius, name="radius")
    try:
        radius = float(radius)
    except (TypeError, ValueError):
        raise BadValueError(f"radius={radius!r} must be a length in metres (e.g. 11.4e-6 or '11.4um'), "
                            "None (not measured) or left out (from the curve)") from None
    if not (math.isfinite(radius) and 0 < radius <= 1e-3):
        raise BadValueError(f"radius={radius!r} must be in (0, 1e-3] metres (e.g. 11.4e-6), or None")
    return radius


def _positive(name, value, unit):
    if value is None:
        return None
    if isinstance(value, str) and unit == "m":
        value = parse_length(value, name=name)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise BadValueError(f"{name}={value!r} must be a number [{unit}]") from None
    if not (math.isfinite(value) and value > 0):
        raise BadValueError(f"{name}={value!r} must be > 0 [{unit}]")
    return value


@dataclass(frozen=True, kw_only=True)
class ModelSpec:
    """What is fitted to a curve.

    Attributes
    ----------
    indenter : Indenter or None
        None: the curve's indenter, else ``Cone(18)``.
    model : str
        Force model, a key of :data:`bayes_ves.models.FORCE_MODELS` ("tension", "hertz").
    noise : str
        Noise model, a key of :data:`bayes_ves.noise.NOISE_MODELS`.
    radius : float, None or FROM_CURVE
        Vesicle radius [m] (strings with units such as "11.4um" are parsed); None:
        not measured (log-uniform prior, :data:`bayes_ves.priors.parameters.RADIUS_RANGE_M`); FROM_CURVE:
        the curve's metadata.
    radius_sd : float, optional
        Uncertainty of a measured radius [m] (normal prior); default: the curve's.
    half_angle_sd_deg : float, optional
        Uncertainty of a cone's half-angle [deg] (normal prior within
        :data:`bayes_ves.priors.parameters.HALF_ANGLE_RANGE_DEG`).
    baseline : bool
        Fit a baseline force offset.
    tilt : bool
        Fit a baseline tilt (a slope along the depth axis [N/m]: drift, virtual deflection) with the
        offset; on by default, integrated out exactly like the offset.
    priors : Priors, optional
        Replace the default priors entirely.  The keywords that set priors (``radius``, ``radius_sd``,
        ``half_angle_sd_deg``, ``baseline=False``, ``tilt=False``) may come with it only where they
        agree with it; a disagreement is refused (:meth:`priors_for`), never silently resolved.
    """

    indenter: Indenter | None = None
    model: str = DEFAULT_MODEL
    noise: str = DEFAULT_NOISE
    radius: float | str | None = FROM_CURVE
    radius_sd: float | None = None
    half_angle_sd_deg: float | None = None
    baseline: bool = True
    tilt: bool = True
    priors: Priors | None = None

    def __post_init__(self):
        if self.indenter is not None and not isinstance(self.indenter, Indenter):
            raise BadValueError(f"indenter={self.indenter!r} is not an Indenter; use Cone(...), Sphere(...) "
                                "or FlatPlate()")
        if self.model not in FORCE_MODELS:
            raise BadValueError(f"model={self.model!r}: expected one of {sorted(FORCE_MODELS)}")
        noise_model(self.noise)
        object.__setattr__(self, "radius", _radius_value(self.radius))
        object.__setattr__(self, "radius_sd", _positive("radius_sd", self.radius_sd, "m"))
        object.__setattr__(self, "half_angle_sd_deg", _positive("half_angle_sd_deg", self.half_angle_sd_deg, "deg"))
        if self.radius is None and self.radius_sd is not None:
            raise BadValueError(f"radius_sd={self.radius_sd!r} needs a measured radius; with radius=None (not "
                                f"measured) the radius has a {RADIUS_PRIOR_TEXT} prior: drop radius_sd, or give "
                                "the radius")
        for name in ("baseline", "tilt"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise BadValueError(f"{name}={getattr(self, name)!r}: expected True or False")
        if self.priors is not None and not isinstance(self.priors, Priors):
            raise BadValueError("priors must be a bayes_ves.priors.collection.Priors (see default_priors)")

    # -- resolved for one curve ------------------------------------------------------
    def indenter_for(self, curve: ForceCurve) -> Indenter:
        """The indenter used for ``curve``."""
        return self.indenter if self.indenter is not None else (curve.indenter or Cone(18.0))

    def noise_class(self) -> type[NoiseModel]:
        return noise_model(self.noise)

    def radius_for(self, curve: ForceCurve) -> tuple[float | None, float | None]:
        """(radius, radius_sd) [m] for ``curve``.

        Raises
        ------
        BadValueError
            The curve holds no radius and none was given, or the radius's sd exceeds the radius (a measurement
            that says nothing, most often micrometres passed as metres).
        """
        if self.radius == FROM_CURVE:
            if curve.radius is None:
                raise BadValueError("the curve has no vesicle radius: pass radius=<metres> (measured) or "
                                    f"radius=None (not measured: {RADIUS_PRIOR_TEXT} prior)")
            radius, sd = curve.radius, self.radius_sd if self.radius_sd is not None else curve.radius_sd
        else:
            radius, sd = self.radius, self.radius_sd
        if radius is not None and sd is not None and sd > radius:
            raise BadValueError(f"radius_sd={sd!r} m is larger than the radius {radius!r} m: its normal prior "
                                "would be flat between 0.2x and 5x the radius, not a measurement; pass both in "
                                "metres (e.g. radius=11.4e-6, radius_sd=0.5e-6), or radius=None if the radius was "
                                "not measured")
        return radius, sd

    def priors_for(self, curve: ForceCurve) -> Priors:
        """The priors of a fit of ``curve``: ``priors`` if given, else the documented defaults
        (:mod:`bayes_ves.priors.parameters`) of the force and noise models' parameters.

        With ``priors`` given, a prior-setting keyword left at its default is ignored; one given
        explicitly must agree with ``priors`` (``radius=20e-6`` with a radius prior of 11.4 µm is
        refused with a message naming both)."""
        if self.priors is not None:
            self._check_keywords_agree(curve)
            return self.priors
        return self._default_priors(curve)

    def _check_keywords_agree(self, curve: ForceCurve) -> None:
        """Refuse prior-setting keywords given together with ``priors`` that disagree with it."""
        pri = self.priors
        from_curve = self.radius == FROM_CURVE and self.radius_sd is None and curve.radius is not None
        asked = {"radius": self.radius != FROM_CURVE or self.radius_sd is not None or from_curve,
                 "half_angle_deg": self.half_angle_sd_deg is not None}
        for name, given in asked.items():
            if not given or (name == "radius" and "radius" not in pri and from_curve):
                continue
            if name == "radius" and from_curve:
                keywords = (f"the curve's radius {curve.radius!r} m (its metadata, or load_curve(radius=))"
                            + (f" with radius_sd {curve.radius_sd!r} m" if curve.radius_sd else ""))
            else:
                keywords = (f"radius={self.radius!r}" + (f", radius_sd={self.radius_sd!r}" if self.radius_sd else "")
                            if name == "radius" else f"half_angle_sd_deg={self.half_angle_sd_deg!r}")
            implied = dataclasses.replace(self, priors=None)._default_priors(curve).get(name)
            mine = pri.get(name)
            if implied is None or mine is None or implied.to_dict() != mine.to_dict():
                raise BadValueError(
                    f"{keywords} and priors= disagree: it implies the {name} prior {implied!r}, priors= "
                    f"holds {mine!r}.  Give one of them: drop the keyword (or pass the radius you mean, radius=...), "
                    f"or set the prior in priors= (priors.replace({name}=...)); neither is silently preferred")
        for name, on in (("baseline", self.baseline), ("tilt", self.tilt)):
            if not on and pri.get(name) is not None:
                raise BadValueError(f"{name}=False and priors= with a {name} prior ({pri[name]!r}) disagree: drop "
                                    f"{name}=False, or leave the {name} out of priors= "
                                    f"(priors.replace({name}=None))")

    def _default_priors(self, curve: ForceCurve) -> Priors:
        indenter = self.indenter_for(curve)
        fm_cls = FORCE_MODELS[self.model]
        if not fm_cls.applies_to(indenter):
            raise BadValueError(f"model={self.model!r} does not apply to {indenter!r}: it describes "
                                f"{fm_cls.describes()}")
        names = prior_names(self.model, indenter, self.noise, baseline=self.baseline, tilt=self.tilt)
        if self.half_angle_sd_deg is not None:
            if "half_angle_deg" not in names:
                raise BadValueError(f"half_angle_sd_deg: the {self.model} model on {indenter!r} has no half-angle "
                                    "parameter (a sampled angle needs a cone and the tension model)")
            lo, hi = HALF_ANGLE_RANGE_DEG
            if not lo <= indenter.half_angle_deg <= hi:
                raise BadValueError(f"half_angle_sd_deg: a sampled half-angle must lie in {HALF_ANGLE_RANGE_TEXT}; "
                                    f"the cone's is {indenter.half_angle_deg:g}°: fix the angle (drop "
                                    "half_angle_sd_deg, CLI --half-angle-sd)")
        radius, radius_sd = self.radius_for(curve) if "radius" in names else (None, None)
        step = None
        depth = np.sort(curve.depth)
        if any(n in names for n in ("gp_length", "ripple_period")):
            step = float(np.median(np.diff(depth)))
        return default_priors(float(depth[-1] - depth[0]), radius=radius, radius_sd=radius_sd,
                              half_angle_sd_deg=self.half_angle_sd_deg, baseline=self.baseline, tilt=self.tilt,
                              depth_step=step,
                              indenter=indenter, noise=self.noise, model=self.model)

    def force_model_for(self, curve: ForceCurve, priors: Priors) -> ForceModel:
        """The force model, its half-angle sampled when its prior is not fixed."""
        angle = priors.half_angle_deg
        return force_model(self.model, self.indenter_for(curve), angle_free=angle is not None and not angle.fixed)


#: How a posterior is explored (:attr:`SamplerSettings.method`).
METHODS = ("auto", "quadrature", "emcee")


@dataclass(frozen=True, kw_only=True)
class SamplerSettings:
    """How a posterior is sampled (see :mod:`bayes_ves.inference.engine` for the convergence rule).

    Attributes
    ----------
    nwalkers : int or None
        emcee walkers (at least twice the number of sampled parameters); None: 32 when the
        amplitudes are sampled, max(12, 2 x sampled parameters + 4) when they are integrated out
        (the rule's N >= 50 tau fixes the steps, so fewer walkers cost proportionally less).
    max_steps : int or None
        Cap on steps; None: the noise model's default (20000; 60000 for GP noise).
    check_every : int
        Smallest spacing of convergence checks [steps].
    tau_factor, tau_rtol, max_rhat, min_ess : float
        Converged when N >= tau_factor x tau for every parameter, the largest tau grew
        by less than tau_rtol since the last check, R-hat <= max_rhat and bulk ESS >= min_ess.
    max_draws : int
        Posterior draws stored in the result (all walkers together).
    n_predictive : int
        Posterior-predictive replicates stored.
    linear : {"integrate", "sample"}
        "integrate" (default): for Gaussian noise models, integrate the amplitudes and the
        baseline out exactly and draw them afterwards (:mod:`bayes_ves.inference.marginal`; falls back
        to "sample" when the importance weights are unreliable); "sample": sample them with
        the other parameters.
    method : {"auto", "quadrature", "emcee"}
        How the posterior over the parameters left after the exact integrations is explored.
        "auto" (default): the deterministic path (:mod:`bayes_ves.inference.quadrature`: the noise scale
        integrated out analytically, a grid in 1-2 dimensions, Pareto-smoothed importance sampling
        in more) where it applies and its own diagnostics pass, emcee otherwise - the result and
        its summary say which ran and why; "quadrature": the deterministic path or an error naming
        why it does not apply; "emcee": always the MCMC engine.
    """

    nwalkers: int | None = None
    max_steps: int | None = None
    # the convergence rule's defaults are the engine's (written once, in bayes_ves.inference.engine.Rule)
    check_every: int = Rule.check_every
    tau_factor: float = Rule.tau_factor
    tau_rtol: float = Rule.tau_rtol
    max_rhat: float = Rule.max_rhat
    min_ess: float = Rule.min_ess
    max_draws: int = 1000
    n_predictive: int = 200
    linear: str = "integrate"
    method: str = "auto"

    @classmethod
    def with_defaults(cls, **given) -> SamplerSettings:
        """Settings from keywords, each left at :data:`DEFAULT` taking this class's default (so that
        :func:`bayes_ves.fit` and the batch functions need not repeat the defaults)."""
        return cls(**{k: v for k, v in given.items() if v is not DEFAULT})

    def walkers_for(self, ndim: int, integrated: bool) -> int:
        """The number of walkers for ``ndim`` sampled parameters (see ``nwalkers``)."""
        if self.nwalkers is not None:
            return int(self.nwalkers)
        return max(12, 2 * ndim + 4) if integrated else max(32, 2 * ndim + 2)

    def __post_init__(self):
        if self.linear not in ("integrate", "sample"):
            raise BadValueError(f"linear={self.linear!r}: expected 'integrate' or 'sample'")
        if self.method not in METHODS:
            raise BadValueError(f"method={self.method!r}: expected one of {', '.join(map(repr, METHODS))}")
        for name in ("nwalkers", "check_every", "max_draws", "n_predictive"):
            v = getattr(self, name)
            if name == "nwalkers" and v is None:
                continue
            if not (isinstance(v, int | np.integer) and v > 0):
                raise BadValueError(f"{name}={v!r} must be a positive integer")
        if self.max_steps is not None and not (isinstance(self.max_steps, int | np.integer) and self.max_steps > 0):
            raise BadValueError(f"max_steps={self.max_steps!r} must be a positive integer")
        for name in ("tau_factor", "tau_rtol", "max_rhat", "min_ess"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise BadValueError(f"{name}={v!r} must be a positive number")
        if self.max_rhat < 1.0:
            raise BadValueError(f"max_rhat={self.max_rhat!r} can never be met (R-hat is at least about 1): give a "
                                "limit >= 1, e.g. 1.01 (the default)")


def canonical(obj):
    """Plain JSON-able data of settings: dataclasses field by field, indenters and priors as their
    records, numpy scalars as numbers, tuples as lists.  Equal settings give equal data."""
    if isinstance(obj, Indenter):
        return indenter_to_dict(obj)
    if isinstance(obj, Priors):
        return {"Priors": obj.to_dict()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {type(obj).__name__: {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                                     if f.init}}
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, list | tuple):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    if hasattr(obj, "to_dict"):
        return canonical(obj.to_dict())
    raise BadValueError(f"cannot record the setting {obj!r} ({type(obj).__name__}) canonically")


def canonical_hash(obj) -> str:
    """SHA-256 of the canonical JSON of ``obj`` (:func:`canonical`)."""
    return hashlib.sha256(json.dumps(canonical(obj), sort_keys=True).encode()).hexdigest()

