"""The priors of one fit: a named collection of :mod:`~bayes_ves.distributions`.

The sampler works in ``log10`` of the positive scale parameters (see
:data:`bayes_ves.parameters.PARAMETERS`); :meth:`Prior.logpdf_log10` gives the
density there, Jacobian included.  The default priors, and why, are documented
in :mod:`bayes_ves.parameters`, which declares every parameter once;
:func:`default_priors` assembles them for one curve.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

from .distributions import Fixed, LogUniform, Normal, Prior, Uniform, prior_from_dict
from .errors import BadNameError, BadValueError
from .parameters import PARAMETERS, RADIUS_RANGE_M, PriorContext

__all__ = [
    "RADIUS_UNMEASURED",
    "Fixed",
    "LogUniform",
    "Normal",
    "Prior",
    "Priors",
    "Uniform",
    "default_priors",
    "prior_from_dict",
    "prior_names",
]

#: Default prior of the vesicle radius when it was not measured [m].
RADIUS_UNMEASURED = LogUniform(*RADIUS_RANGE_M)


class Priors(Mapping):
    """The priors of one fit, by parameter name (a read-only mapping).

    ``Priors(T0=LogUniform(1e-6, 0.1), K_A=..., d0=..., sigma=..., radius=Fixed(1e-5))``;
    a parameter given as ``None`` (or not given) is absent from the model.  Names are
    those of :data:`bayes_ves.parameters.PARAMETERS`; ``priors.T0`` is ``priors["T0"]``,
    and ``None`` for an absent parameter of the table.
    """

    __slots__ = ("_priors",)

    def __init__(self, mapping: Mapping | None = None, /, **priors: Prior | None) -> None:
        items = {**dict(mapping or {}), **priors}
        unknown = sorted(set(items) - set(PARAMETERS))
        if unknown:
            raise BadValueError(f"unknown parameter(s) {unknown} in Priors; the parameters are {sorted(PARAMETERS)}")
        out = {}
        for name in PARAMETERS:                     # the table's order
            p = items.get(name)
            if p is None:
                continue
            if not isinstance(p, Prior):
                raise BadValueError(f"the prior of {name} must be a bayes_ves.priors.Prior (Uniform, LogUniform, "
                                    f"Normal, Fixed), got {p!r}")
            out[name] = p
        object.__setattr__(self, "_priors", out)

    def __setattr__(self, name, value):
        raise BadNameError("Priors is immutable: use priors.replace(name=prior)")

    def __getitem__(self, name: str) -> Prior:
        return self._priors[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._priors)

    def __len__(self) -> int:
        return len(self._priors)

    def __getattr__(self, name: str) -> Prior | None:
        if name.startswith("_"):
            raise BadNameError(name)
        if name in PARAMETERS:
            return self._priors.get(name)
        raise BadNameError(f"no parameter {name!r}; the parameters are {sorted(PARAMETERS)}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Priors) and self._priors == other._priors

    def __hash__(self) -> int:
        return hash(tuple(self._priors.items()))

    def __repr__(self) -> str:
        return "Priors(" + ", ".join(f"{k}={v!r}" for k, v in self._priors.items()) + ")"

    def replace(self, **changes: Prior | None) -> Priors:
        """A copy with some priors replaced (``None`` removes a parameter)."""
        return Priors({**self._priors, **changes})

    def to_dict(self) -> dict:
        """Plain-dict record (JSON-able), inverse of :meth:`from_dict`."""
        return {k: v.to_dict() for k, v in self._priors.items()}

    @classmethod
    def from_dict(cls, d: Mapping) -> Priors:
        return cls({k: (None if v is None else prior_from_dict(v)) for k, v in d.items()})


def prior_names(model: str = "tension", indenter=None, noise: str = "gaussian", *, baseline: bool = True,
                tilt: bool = True) -> list[str]:
    """The parameters of a fit, in the table's order: the force model's for ``indenter``
    (default ``Cone(18)``), the noise model's, and the baseline's offset and (with the offset) tilt."""
    from .indenters import Cone
    from .models import FORCE_MODELS
    from .noise import noise_model

    if model not in FORCE_MODELS:
        raise BadValueError(f"model={model!r}: expected one of {sorted(FORCE_MODELS)}")
    indenter = Cone(18.0) if indenter is None else indenter
    names = {*FORCE_MODELS[model].parameters_for(indenter), *noise_model(noise).parameters}
    if baseline:
        names.add("baseline")
        if tilt:
            names.add("tilt")
    return [n for n in PARAMETERS if n in names]


def default_priors(depth_span: float, *, radius: float | None, radius_sd: float | None = None,
                   half_angle_deg: float = 18.0, half_angle_sd_deg: float | None = None,
                   baseline: bool = True, tilt: bool = True, student_t: bool = False, ar1: bool = False,
                   hertz: bool = False, gp: str | None = None, depth_step: float | None = None,
                   indenter=None, noise: str | None = None, model: str | None = None) -> Priors:
    """The documented default priors (:mod:`bayes_ves.parameters`) of a fit.

    The parameters are those of the force model for the indenter and of the noise model
    (:func:`prior_names`); :meth:`bayes_ves.config.ModelSpec.priors_for` does the same for a
    curve.  ``student_t``, ``ar1``, ``gp`` and ``hertz`` are the keyword switches of earlier
    versions for ``noise`` and ``model``.

    Parameters
    ----------
    depth_span : float
        Range of the curve's depth axis [m]; sets the contact offset's range.
    radius : float or None
        Measured vesicle radius [m], or None when not measured.
    radius_sd : float, optional
        Uncertainty of the measured radius [m].
    half_angle_deg, half_angle_sd_deg : float
        Cone half-angle and its uncertainty [deg] (default: the indenter's angle).
    baseline : bool
        Include a baseline offset.
    tilt : bool
        Include a baseline tilt (a slope along the depth axis [N/m]: drift, virtual deflection), with
        the offset; on by default.
    student_t, ar1 : bool
        Student-t noise (free nu); AR(1) noise (free rho).
    hertz : bool
        The Hertz/Sneddon comparison model: Young's modulus E instead of T0 and K_A.
    gp : {None, "gp", "gp_ripple"}
        Gaussian-process noise.
    depth_step : float, optional
        Median spacing of the sorted depths [m]; needed with Gaussian-process noise.
    indenter : Indenter, optional
        Default ``Cone(half_angle_deg)``.
    noise, model : str, optional
        A key of :data:`bayes_ves.noise.NOISE_MODELS` / :data:`bayes_ves.models.FORCE_MODELS`.
    """
    from .indenters import Cone

    if not (math.isfinite(depth_span) and depth_span > 0):
        raise BadValueError(f"depth_span={depth_span!r} must be a positive length in metres")
    if gp not in (None, "gp", "gp_ripple"):
        raise BadValueError(f"gp={gp!r}: expected None, 'gp' or 'gp_ripple'")
    noise = noise or gp or ("student" if student_t else "ar1" if ar1 else "gaussian")
    model = model or ("hertz" if hertz else "tension")
    indenter = Cone(half_angle_deg) if indenter is None else indenter
    names = prior_names(model, indenter, noise, baseline=baseline, tilt=tilt)
    angle = getattr(indenter, "half_angle_deg", half_angle_deg)
    ctx = PriorContext(depth_span=depth_span, depth_step=depth_step, radius=radius, radius_sd=radius_sd,
                       half_angle_deg=angle, half_angle_sd_deg=half_angle_sd_deg)
    return Priors({n: PARAMETERS[n].default(ctx) for n in names})
