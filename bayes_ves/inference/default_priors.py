"""The default priors of a fit: the parameters a force model (for an indenter) and a noise model declare,
each with its documented default prior (:mod:`bayes_ves.priors.parameters`).

They live above the model registries (:mod:`bayes_ves.models`, :mod:`bayes_ves.noise`), which they read;
:mod:`bayes_ves.priors` below them holds the distributions and the parameter table alone.
"""

from __future__ import annotations

import math

from bayes_ves.errors import BadValueError
from bayes_ves.models import FORCE_MODELS
from bayes_ves.noise import DEFAULT_NOISE, noise_model
from bayes_ves.physics.indenters import Cone
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.parameters import PARAMETERS, PriorContext

__all__ = ["default_priors", "prior_names"]


def prior_names(model: str = "tension", indenter=None, noise: str = DEFAULT_NOISE, *, baseline: bool = True,
                tilt: bool = True) -> list[str]:
    """The parameters of a fit, in the table's order: the force model's for ``indenter``
    (default ``Cone(18)``), the noise model's, and the baseline's offset and (with the offset) tilt."""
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
    """The documented default priors (:mod:`bayes_ves.priors.parameters`) of a fit.

    The parameters are those of the force model for the indenter and of the noise model
    (:func:`prior_names`); :meth:`bayes_ves.inference.config.ModelSpec.priors_for` does the same for a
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
    if not (math.isfinite(depth_span) and depth_span > 0):
        raise BadValueError(f"depth_span={depth_span!r} must be a positive length in metres")
    if gp not in (None, "gp", "gp_ripple"):
        raise BadValueError(f"gp={gp!r}: expected None, 'gp' or 'gp_ripple'")
    noise = noise or gp or ("student" if student_t else "ar1" if ar1 else DEFAULT_NOISE)
    model = model or ("hertz" if hertz else "tension")
    indenter = Cone(half_angle_deg) if indenter is None else indenter
    names = prior_names(model, indenter, noise, baseline=baseline, tilt=tilt)
    angle = getattr(indenter, "half_angle_deg", half_angle_deg)
    ctx = PriorContext(depth_span=depth_span, depth_step=depth_step, radius=radius, radius_sd=radius_sd,
                       half_angle_deg=angle, half_angle_sd_deg=half_angle_sd_deg)
    return Priors({n: PARAMETERS[n].default(ctx) for n in names})
