"""Prior distributions of the fit parameters, in their physical (SI) variables.

Each prior knows its log-density (``-inf`` outside the support), how to draw
from itself, and how to describe itself as a plain dict (recorded in every
result: hierarchical pooling needs the interim prior each vesicle was fitted
under).  The sampler works in ``log10`` of the positive scale parameters
(T0, K_A, sigma); :meth:`Prior.logpdf_log10` gives the density there,
Jacobian included.

Defaults (:func:`default_priors`):

========== ============================== =========================================
parameter  default prior                  why
========== ============================== =========================================
T0         LogUniform(1e-6, 1e-1) N/m     pre-stress of bilayers, 1 µN/m .. 0.1 N/m
K_A        LogUniform(1e-3, 10) N/m       fluid bilayers ~0.1, actin shells ~0.5
d0         Uniform(-U, U) m               U = max(0.5 µm, 10 % of the depth span)
sigma      LogUniform(1e-14, 1e-7) N      noise from 0.01 pN to 100 nN
baseline   Normal(0, 1e-9) N              residual offset after baseline subtraction
radius     Fixed / Normal / LogUniform    measured, measured with sd, or 2-50 µm
half_angle Fixed(theta)                   or Normal(theta, sd) within [10°, 40°]
nu         LogUniform(1, 100)             Student-t degrees of freedom (noise="student")
rho        Uniform(-0.5, 0.995)           AR(1) lag-one correlation (noise="ar1")
E          LogUniform(1, 1e7) Pa          Young's modulus of the Hertz comparison model
gp_sigma   LogUniform(1e-14, 1e-7) N      Matérn-3/2 amplitude (noise="gp", "gp_ripple")
gp_length  LogUniform(2 h, S) m           its length: from 2 point spacings h to the span S
ripple_sigma  LogUniform(1e-14, 1e-7) N   SHO ripple amplitude (noise="gp_ripple")
ripple_period LogUniform(4 h, S) m        its undamped period: 4 h to S
ripple_q   LogUniform(1, 100)             its quality factor: damped .. nearly periodic
========== ============================== =========================================

The Gaussian-process bounds follow the curve: h is the median spacing of the
sorted depths and S the depth span (both enter through :func:`default_priors`).
Correlations longer than the curve cannot be told apart from the force model and
the baseline on one curve; the upper bound S keeps the process to "noise".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import special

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

LN10 = math.log(10.0)


class Prior:
    """Base class: a distribution of one scalar physical parameter."""

    lo: float = -math.inf
    hi: float = math.inf

    def logpdf(self, v: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def logpdf_log10(self, z: np.ndarray) -> np.ndarray:
        """Log-density of z = log10(v): logpdf(10**z) + log(10**z ln 10)."""
        z = np.asarray(z, dtype=float)
        return self.logpdf(10.0**z) + z * LN10 + math.log(LN10)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        raise NotImplementedError

    def median(self) -> float:
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError

    @property
    def fixed(self) -> bool:
        return False


def _finite(name, v):
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name}={v!r} must be finite")
    return v


@dataclass(frozen=True)
class Uniform(Prior):
    """Uniform on [lo, hi]."""

    lo: float
    hi: float

    def __post_init__(self):
        lo, hi = _finite("lo", self.lo), _finite("hi", self.hi)
        if not lo < hi:
            raise ValueError(f"Uniform needs lo < hi, got lo={lo!r}, hi={hi!r}")

    def logpdf(self, v):
        v = np.asarray(v, dtype=float)
        inside = (v >= self.lo) & (v <= self.hi)
        return np.where(inside, -math.log(self.hi - self.lo), -np.inf)

    def sample(self, rng, size):
        return rng.uniform(self.lo, self.hi, size)

    def median(self):
        return 0.5 * (self.lo + self.hi)

    def to_dict(self):
        return {"kind": "Uniform", "lo": self.lo, "hi": self.hi}


@dataclass(frozen=True)
class LogUniform(Prior):
    """Log-uniform (density ∝ 1/v) on [lo, hi], lo > 0."""

    lo: float
    hi: float

    def __post_init__(self):
        lo, hi = _finite("lo", self.lo), _finite("hi", self.hi)
        if not 0 < lo < hi:
            raise ValueError(f"LogUniform needs 0 < lo < hi, got lo={lo!r}, hi={hi!r}")

    def logpdf(self, v):
        v = np.asarray(v, dtype=float)
        inside = (v >= self.lo) & (v <= self.hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(inside, -np.log(np.where(inside, v, 1.0)) - math.log(math.log(self.hi / self.lo)),
                            -np.inf)

    def logpdf_log10(self, z):
        z = np.asarray(z, dtype=float)
        inside = (z >= math.log10(self.lo)) & (z <= math.log10(self.hi))
        return np.where(inside, -math.log(math.log10(self.hi / self.lo)), -np.inf)

    def sample(self, rng, size):
        return 10.0 ** rng.uniform(math.log10(self.lo), math.log10(self.hi), size)

    def median(self):
        return math.sqrt(self.lo * self.hi)

    def to_dict(self):
        return {"kind": "LogUniform", "lo": self.lo, "hi": self.hi}


@dataclass(frozen=True)
class Normal(Prior):
    """Normal(mu, sd), optionally truncated to [lo, hi] (renormalised)."""

    mu: float
    sd: float
    lo: float = -math.inf
    hi: float = math.inf
    _lognorm: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self):
        mu, sd = _finite("mu", self.mu), _finite("sd", self.sd)
        if sd <= 0:
            raise ValueError(f"Normal needs sd > 0, got sd={sd!r}")
        if not self.lo < self.hi:
            raise ValueError(f"Normal needs lo < hi, got lo={self.lo!r}, hi={self.hi!r}")
        mass = special.ndtr((self.hi - mu) / sd) - special.ndtr((self.lo - mu) / sd)
        if not mass > 0:
            raise ValueError(f"Normal({mu}, {sd}) has no mass in [{self.lo}, {self.hi}]")
        object.__setattr__(self, "_lognorm", -math.log(sd) - 0.5 * math.log(2 * math.pi) - math.log(mass))

    def logpdf(self, v):
        v = np.asarray(v, dtype=float)
        inside = (v >= self.lo) & (v <= self.hi)
        return np.where(inside, self._lognorm - 0.5 * ((v - self.mu) / self.sd) ** 2, -np.inf)

    def sample(self, rng, size):
        out = rng.normal(self.mu, self.sd, size)
        bad = (out < self.lo) | (out > self.hi)
        while np.any(bad):
            out[bad] = rng.normal(self.mu, self.sd, int(bad.sum()))
            bad = (out < self.lo) | (out > self.hi)
        return out

    def median(self):
        return float(np.clip(self.mu, self.lo, self.hi))

    def to_dict(self):
        return {"kind": "Normal", "mu": self.mu, "sd": self.sd, "lo": self.lo, "hi": self.hi}


@dataclass(frozen=True)
class Fixed(Prior):
    """A parameter held at ``value`` (not sampled)."""

    value: float

    def __post_init__(self):
        _finite("value", self.value)

    def logpdf(self, v):
        return np.where(np.asarray(v) == self.value, 0.0, -np.inf)

    def sample(self, rng, size):
        return np.full(size, float(self.value))

    def median(self):
        return float(self.value)

    def to_dict(self):
        return {"kind": "Fixed", "value": self.value}

    @property
    def fixed(self):
        return True


def prior_from_dict(d: dict) -> Prior:
    """Inverse of ``Prior.to_dict``."""
    kinds = {"Uniform": Uniform, "LogUniform": LogUniform, "Normal": Normal, "Fixed": Fixed}
    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in kinds:
        raise ValueError(f"unknown prior kind {kind!r}; expected one of {sorted(kinds)}")
    return kinds[kind](**d)


#: Default prior of the vesicle radius when it was not measured [m].
RADIUS_UNMEASURED = LogUniform(2e-6, 50e-6)


@dataclass(frozen=True)
class Priors:
    """All priors of one fit.  ``None`` for baseline/nu means the parameter is absent."""

    T0: Prior | None
    K_A: Prior | None
    d0: Prior
    sigma: Prior
    radius: Prior
    half_angle_deg: Prior | None
    baseline: Prior | None = None
    nu: Prior | None = None
    rho: Prior | None = None
    E: Prior | None = None
    gp_sigma: Prior | None = None
    gp_length: Prior | None = None
    ripple_sigma: Prior | None = None
    ripple_period: Prior | None = None
    ripple_q: Prior | None = None

    def to_dict(self) -> dict:
        return {k: (None if v is None else v.to_dict()) for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: dict) -> Priors:
        return cls(**{k: (None if v is None else prior_from_dict(v)) for k, v in d.items()})


def default_priors(depth_span: float, *, radius: float | None, radius_sd: float | None = None,
                   half_angle_deg: float = 18.0, half_angle_sd_deg: float | None = None,
                   baseline: bool = True, student_t: bool = False, ar1: bool = False,
                   hertz: bool = False, gp: str | None = None, depth_step: float | None = None) -> Priors:
    """The documented default priors (see the module docstring).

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
        free lag-one correlation rho ~ Uniform(-0.5, 0.995).
    hertz : bool
        The Hertz/Sneddon comparison model: Young's modulus E ~ LogUniform(1, 1e7) Pa
        instead of T0 and K_A.
    gp : {None, "gp", "gp_ripple"}
        Gaussian-process noise: a Matérn-3/2 term (gp_sigma, gp_length), and with
        "gp_ripple" an SHO term (ripple_sigma, ripple_period, ripple_q).
    depth_step : float, optional
        Median spacing of the sorted depths [m]; needed with ``gp`` (it bounds the
        length and period priors from below).
    """
    if not (math.isfinite(depth_span) and depth_span > 0):
        raise ValueError(f"depth_span={depth_span!r} must be a positive length in metres")
    U = max(0.5e-6, 0.1 * depth_span)
    gp_kw = {}
    if gp is not None:
        if gp not in ("gp", "gp_ripple"):
            raise ValueError(f"gp={gp!r}: expected None, 'gp' or 'gp_ripple'")
        if depth_step is None or not (math.isfinite(depth_step) and 0 < depth_step < depth_span / 8):
            raise ValueError(f"depth_step={depth_step!r} must be a point spacing in metres, "
                             f"0 < depth_step < depth_span / 8 = {depth_span / 8:.3g}")
        gp_kw = {"gp_sigma": LogUniform(1e-14, 1e-7), "gp_length": LogUniform(2 * depth_step, depth_span)}
        if gp == "gp_ripple":
            gp_kw |= {"ripple_sigma": LogUniform(1e-14, 1e-7),
                      "ripple_period": LogUniform(4 * depth_step, depth_span),
                      "ripple_q": LogUniform(1.0, 100.0)}
    if radius is None:
        rad = RADIUS_UNMEASURED
    elif radius_sd is None:
        rad = Fixed(radius)
    else:
        rad = Normal(radius, radius_sd, lo=0.2 * radius, hi=5.0 * radius)
    if half_angle_sd_deg is None:
        ang = Fixed(half_angle_deg)
    else:
        ang = Normal(half_angle_deg, half_angle_sd_deg, lo=10.0, hi=40.0)
    return Priors(
        T0=None if hertz else LogUniform(1e-6, 1e-1), K_A=None if hertz else LogUniform(1e-3, 10.0),
        d0=Uniform(-U, U), sigma=LogUniform(1e-14, 1e-7), radius=rad, half_angle_deg=ang,
        baseline=Normal(0.0, 1e-9) if baseline else None,
        nu=LogUniform(1.0, 100.0) if student_t else None,
        rho=Uniform(-0.5, 0.995) if ar1 else None,
        E=LogUniform(1.0, 1e7) if hertz else None, **gp_kw,
    )
