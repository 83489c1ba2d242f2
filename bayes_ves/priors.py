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
            raise ValueError(f"unknown parameter(s) {unknown} in Priors; the parameters are {sorted(PARAMETERS)}")
        out = {}
        for name in PARAMETERS:                     # the table's order
            p = items.get(name)
            if p is None:
                continue
            if not isinstance(p, Prior):
                raise ValueError(f"the prior of {name} must be a bayes_ves.priors.Prior (Uniform, LogUniform, "
                                 f"Normal, Fixed), got {p!r}")
            out[name] = p
        object.__setattr__(self, "_priors", out)

    def __setattr__(self, name, value):
        raise AttributeError("Priors is immutable: use priors.replace(name=prior)")

    def __getitem__(self, name: str) -> Prior:
        return self._priors[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._priors)

    def __len__(self) -> int:
        return len(self._priors)

    def __getattr__(self, name: str) -> Prior | None:
        if name.startswith("_"):
            raise AttributeError(name)
        if name in PARAMETERS:
            return self._priors.get(name)
        raise AttributeError(f"no parameter {name!r}; the parameters are {sorted(PARAMETERS)}")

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


def default_priors(depth_span: float, *, radius: float | None, radius_sd: float | None = None,
                   half_angle_deg: float = 18.0, half_angle_sd_deg: float | None = None,
                   baseline: bool = True, student_t: bool = False, ar1: bool = False,
                   hertz: bool = False, gp: str | None = None, depth_step: float | None = None) -> Priors:
    """The documented default priors (:mod:`bayes_ves.parameters`) for a cone fit.

    :meth:`bayes_ves.config.ModelSpec.priors` assembles them for any force and noise
    model; this is the same table read with keyword switches.

    Parameters
    ----------
    depth_span : float
        Range of the curve's depth axis [m]; sets the contact offset's range.
    radius : float or None
        Measured vesicle radius [m], or None when not measured.
    radius_sd : float, optional
        Uncertainty of the measured radius [m].
    half_angle_deg, half_angle_sd_deg : float
        Cone half-angle and its uncertainty [deg].
    baseline, student_t, ar1 : bool
        Include a baseline offset; Student-t noise with free nu; AR(1) noise with
        free lag-one correlation rho.
    hertz : bool
        The Hertz/Sneddon comparison model: Young's modulus E instead of T0 and K_A.
    gp : {None, "gp", "gp_ripple"}
        Gaussian-process noise: a Matérn-3/2 term (gp_sigma, gp_length), and with
        "gp_ripple" an SHO term (ripple_sigma, ripple_period, ripple_q).
    depth_step : float, optional
        Median spacing of the sorted depths [m]; needed with ``gp``.
    """
    if not (math.isfinite(depth_span) and depth_span > 0):
        raise ValueError(f"depth_span={depth_span!r} must be a positive length in metres")
    if gp not in (None, "gp", "gp_ripple"):
        raise ValueError(f"gp={gp!r}: expected None, 'gp' or 'gp_ripple'")
    names = ["E"] if hertz else ["T0", "K_A"]
    names += ["d0", "sigma", "radius", "half_angle_deg"] + (["baseline"] if baseline else [])
    names += (["nu"] if student_t else []) + (["rho"] if ar1 else [])
    if gp is not None:
        names += ["gp_sigma", "gp_length"] + (["ripple_sigma", "ripple_period", "ripple_q"] if gp == "gp_ripple"
                                              else [])
    ctx = PriorContext(depth_span=depth_span, depth_step=depth_step, radius=radius, radius_sd=radius_sd,
                       half_angle_deg=half_angle_deg, half_angle_sd_deg=half_angle_sd_deg)
    return Priors({n: PARAMETERS[n].default(ctx) for n in names})
