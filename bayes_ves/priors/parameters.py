"""The parameter table: every parameter a fit can have, declared once.

Each :class:`Parameter` carries its name, SI unit, display unit and scale,
LaTeX label, whether it is sampled in ``log10``, its default prior (a constant,
or a rule of the curve: its depth span and point spacing, the measured radius
and half-angle) and the finite-difference step the Laplace start uses.  Priors,
results, summaries, plots, the command line and pooling read this table; no
other module spells a parameter's unit or bounds.

Force models (:mod:`bayes_ves.models`) and noise models (:mod:`bayes_ves.noise`)
name the parameters they use; a new model adds its parameters here.

============= ============================== =========================================
parameter     default prior                  why
============= ============================== =========================================
T0            LogUniform(1e-6, 1e-1) N/m     pre-stress of bilayers, 1 µN/m .. 0.1 N/m
K_A           LogUniform(1e-3, 10) N/m       fluid bilayers ~0.1, actin shells ~0.5
E             LogUniform(1, 1e7) Pa          Young's modulus of the Hertz comparison model
d0            Uniform(-U, U) m               U = max(0.5 µm, 10 % of the depth span)
sigma         LogUniform(1e-14, 1e-7) N      noise from 0.01 pN to 100 nN
baseline      Normal(0, 1e-9) N              residual offset after baseline subtraction
tilt          Normal(0, 1e-3) N/m            baseline slope along the depth (drift, virtual deflection)
radius        Fixed / Normal / LogUniform    measured, measured with sd, or 2-50 µm
half_angle    Fixed(theta)                   or Normal(theta, sd) within [10°, 40°]
nu            LogUniform(1, 100)             Student-t degrees of freedom (noise="student")
rho           Uniform(-0.5, 0.995)           AR(1) lag-one correlation (noise="ar1")
gp_sigma      LogUniform(1e-14, 1e-7) N      Matérn-3/2 amplitude (noise="gp", "gp_ripple")
gp_length     LogUniform(2 h, S) m           its length: from 2 point spacings h to the span S
ripple_sigma  LogUniform(1e-14, 1e-7) N      SHO ripple amplitude (noise="gp_ripple")
ripple_period LogUniform(4 h, S) m           its undamped period: 4 h to S
ripple_q      LogUniform(1, 100)             its quality factor: damped .. nearly periodic
============= ============================== =========================================
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from bayes_ves.errors import BadValueError
from bayes_ves.priors.distributions import Fixed, LogUniform, Normal, Prior, Uniform

__all__ = [
    "HALF_ANGLE_RANGE_DEG",
    "HALF_ANGLE_RANGE_TEXT",
    "PARAMETERS",
    "RADIUS_PRIOR_TEXT",
    "RADIUS_RANGE_M",
    "TILT_PRIOR_SD",
    "Parameter",
    "PriorContext",
    "display",
    "unit",
]

#: Prior sd of the baseline tilt [N/m] (1 nN/µm: drifts and virtual deflections of AFM curves are
#: 10-1000 pN/µm; the pre-contact baseline, not this prior, determines it).
TILT_PRIOR_SD = 1e-3
#: Range of a sampled cone half-angle [deg] (the angle table of the forward model spans it).
HALF_ANGLE_RANGE_DEG = (10.0, 40.0)
#: Range of the default prior of an unmeasured vesicle radius [m].
RADIUS_RANGE_M = (2e-6, 50e-6)
#: The unmeasured radius's prior in words (messages and help texts).
RADIUS_PRIOR_TEXT = f"log-uniform {RADIUS_RANGE_M[0] * 1e6:g}-{RADIUS_RANGE_M[1] * 1e6:g} µm"
#: The sampled half-angle's range in words.
HALF_ANGLE_RANGE_TEXT = f"{HALF_ANGLE_RANGE_DEG[0]:g}-{HALF_ANGLE_RANGE_DEG[1]:g}°"


@dataclass(frozen=True)
class PriorContext:
    """What a default prior may depend on.

    Attributes
    ----------
    depth_span : float
        Range of the curve's depth axis [m].
    depth_step : float or None
        Median spacing of the sorted depths [m].
    radius, radius_sd : float or None
        Measured vesicle radius and its uncertainty [m]; radius None: not measured.
    half_angle_deg, half_angle_sd_deg : float or None
        Cone half-angle and its uncertainty [deg].
    """

    depth_span: float
    depth_step: float | None = None
    radius: float | None = None
    radius_sd: float | None = None
    half_angle_deg: float | None = 18.0
    half_angle_sd_deg: float | None = None


def _d0(ctx: PriorContext) -> Prior:
    u = max(0.5e-6, 0.1 * ctx.depth_span)
    return Uniform(-u, u)


def _radius(ctx: PriorContext) -> Prior:
    if ctx.radius is None:
        return LogUniform(*RADIUS_RANGE_M)
    if ctx.radius_sd is None:
        return Fixed(ctx.radius)
    return Normal(ctx.radius, ctx.radius_sd, lo=0.2 * ctx.radius, hi=5.0 * ctx.radius)


def _half_angle(ctx: PriorContext) -> Prior:
    if ctx.half_angle_sd_deg is None:
        return Fixed(ctx.half_angle_deg)
    return Normal(ctx.half_angle_deg, ctx.half_angle_sd_deg, lo=HALF_ANGLE_RANGE_DEG[0], hi=HALF_ANGLE_RANGE_DEG[1])


def _step(ctx: PriorContext) -> float:
    h, span = ctx.depth_step, ctx.depth_span
    if h is None or not (math.isfinite(h) and 0 < h < span / 8):
        raise BadValueError(f"depth_step={h!r} must be a point spacing in metres, "
                            f"0 < depth_step < depth_span / 8 = {span / 8:.3g}: the Gaussian-process noise "
                            "(the default) scales its length prior by it - give the median spacing of the sorted "
                            "depths, or take a curve's priors from ModelSpec(...).priors_for(curve), which computes "
                            "it (or noise='gaussian' for white noise)")
    return h


def _const(prior: Prior) -> Callable[[PriorContext], Prior]:
    return lambda ctx: prior


@dataclass(frozen=True)
class Parameter:
    """One parameter of the model.

    Attributes
    ----------
    name : str
        Key in results, priors and summaries.
    unit : str
        SI unit ("1": dimensionless).
    display_unit, display_scale : str, float
        Unit of printed tables and plots, and the factor from SI to it.
    label : str
        Matplotlib (LaTeX) label.
    log10 : bool
        Sampled in log10 (positive scale parameters).
    default : callable
        ``default(ctx: PriorContext) -> Prior``: the documented default prior.
    fd_step : float
        Finite-difference step in the sampling variable, times ``fd_scale``.
    fd_scale : {"absolute", "value", "value_or_1", "sigma"}
        The step is absolute; relative to the value; relative to ``max(|value|, 1)``;
        relative to the noise sd.
    description : str
    advice : str
        What would help when the data do not determine it (see :mod:`bayes_ves.results.identify`).
    warn_undetermined : bool
        Warn when the data do not determine it (physics and the noise sd); False for noise-shape
        parameters, where a posterior on a bound only says a simpler noise model suffices
        (recorded, not warned).
    """

    name: str
    unit: str
    display_unit: str
    display_scale: float
    label: str
    log10: bool
    default: Callable[[PriorContext], Prior]
    fd_step: float = 1e-3
    fd_scale: str = "absolute"
    description: str = ""
    advice: str = "The data do not determine it: fix it, or narrow its prior from other measurements."
    warn_undetermined: bool = True

    def step(self, x: float, sigma: float) -> float:
        """Finite-difference step at sampling value ``x`` (noise sd ``sigma`` [N])."""
        scale = {"absolute": 1.0, "value": abs(x), "value_or_1": max(abs(x), 1.0), "sigma": sigma}[self.fd_scale]
        return self.fd_step * scale

    @property
    def sample_name(self) -> str:
        """Name of the sampling variable (``log10_<name>`` for log10 parameters)."""
        return f"log10_{self.name}" if self.log10 else self.name

    def display_label(self) -> str:
        """Label with the display unit, e.g. ``$T_0$ [mN/m]``."""
        return f"{self.label} [{self.display_unit}]" if self.display_unit else self.label


_AMPLITUDE = LogUniform(1e-14, 1e-7)

PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    Parameter("T0", "N/m", "mN/m", 1e3, "$T_0$", True, _const(LogUniform(1e-6, 1e-1)),
              description="membrane pre-stress",
              advice=("Report an upper limit only; a longer pre-contact baseline and the first 100 nm of indentation "
                      "pin T0 down.")),
    Parameter("K_A", "N/m", "N/m", 1.0, "$K_A$", True, _const(LogUniform(1e-3, 10.0)),
              description="area compressibility modulus",
              advice=("Indent deeper (K_A shows in the stretching regime) or crop less of the curve; where the "
                      "radius was not measured (radius=None, CLI --radius unknown), measure it.")),
    Parameter("E", "Pa", "kPa", 1e-3, "$E$", True, _const(LogUniform(1.0, 1e7)),
              description="Young's modulus (Hertz/Sneddon comparison model)"),
    Parameter("d0", "m", "nm", 1e9, "$d_0$", False, _d0, fd_step=1e-10,
              description="contact offset: the true contact on the depth axis",
              advice=("The data do not pin the contact down: record a longer baseline before contact and check the "
                      "contact estimate (a curve that starts in contact, a drifting baseline); a contact beyond the "
                      "prior's range about that estimate piles on its bound (library: priors=).")),
    Parameter("sigma", "N", "pN", 1e12, r"$\sigma$", True, _const(_AMPLITUDE), description="white-noise sd",
              advice=("The noise model does not describe the residuals: try noise='gp' or 'ar1' (CLI --noise gp), or "
                      "crop the curve.")),
    Parameter("baseline", "N", "pN", 1e12, "$b$", False, _const(Normal(0.0, 1e-9)), fd_step=1e-3,
              fd_scale="sigma", description="baseline force offset"),
    Parameter("tilt", "N/m", "pN/µm", 1e6, "$b'$", False, _const(Normal(0.0, TILT_PRIOR_SD)), fd_step=1e3,
              fd_scale="sigma", description="baseline tilt: the baseline's slope along the depth axis"),
    Parameter("radius", "m", "µm", 1e6, "$R_v$", False, _radius, fd_step=1e-4, fd_scale="value",
              description="vesicle radius",
              advice=("Measure the vesicle radius (radius=, CLI --radius 11.4um), or give its uncertainty (radius_sd=,"
                      " CLI --radius-sd).")),
    Parameter("half_angle_deg", "deg", "deg", 1.0, r"$\theta$", False, _half_angle, fd_scale="value_or_1",
              description="cone half-angle"),
    Parameter("nu", "1", "", 1.0, r"$\nu$", True, _const(LogUniform(1.0, 100.0)),
              description="Student-t degrees of freedom", warn_undetermined=False),
    Parameter("rho", "1", "", 1.0, r"$\rho$", False, _const(Uniform(-0.5, 0.995)),
              fd_scale="value_or_1", description="AR(1) lag-one correlation along the curve",
              advice="The noise is more correlated than AR(1) describes: refit with noise='gp' (CLI --noise gp)."),
    Parameter("gp_sigma", "N", "pN", 1e12, r"$\sigma_{GP}$", True, _const(_AMPLITUDE),
              description="Matérn-3/2 amplitude", warn_undetermined=False),
    Parameter("gp_length", "m", "µm", 1e6, r"$\ell_{GP}$", True,
              lambda ctx: LogUniform(2 * _step(ctx), ctx.depth_span), description="Matérn-3/2 length",
              advice=("Waves as long as the curve cannot be told from the force: a longer baseline helps, or narrow "
                      "the gp_length prior (priors=)."), warn_undetermined=False),
    Parameter("ripple_sigma", "N", "pN", 1e12, r"$\sigma_{rip}$", True, _const(_AMPLITUDE),
              description="SHO ripple amplitude", warn_undetermined=False),
    Parameter("ripple_period", "m", "µm", 1e6, r"$P_{rip}$", True,
              lambda ctx: LogUniform(4 * _step(ctx), ctx.depth_span), description="SHO ripple undamped period",
              warn_undetermined=False),
    Parameter("ripple_q", "1", "", 1.0, r"$Q_{rip}$", True, _const(LogUniform(1.0, 100.0)),
              description="SHO ripple quality factor", warn_undetermined=False),
)}


def unit(name: str) -> str:
    """SI unit of a parameter (``""`` for names not in the table)."""
    p = PARAMETERS.get(name)
    return p.unit if p is not None else ""


def display(name: str) -> tuple[str, float, str]:
    """(display unit, scale from SI, label with unit) of a parameter; unknown names are shown as they are."""
    p = PARAMETERS.get(name)
    if p is None:
        return "", 1.0, name
    return p.display_unit, p.display_scale, p.display_label()
