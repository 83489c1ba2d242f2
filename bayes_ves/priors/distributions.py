"""Prior distributions of one scalar parameter, in its physical (SI) variable.

Each knows its log-density (``-inf`` outside the support), how to draw from
itself, and how to describe itself as a plain dict (recorded in every result:
hierarchical pooling needs the interim prior each vesicle was fitted under).
:meth:`Prior.logpdf_log10` gives the density of ``log10`` of the variable,
Jacobian included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from bayes_ves.errors import BadValueError

__all__ = ["Fixed", "LogUniform", "Normal", "Prior", "Uniform", "prior_from_dict"]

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
        raise BadValueError(f"{name}={v!r} must be finite")
    return v


@dataclass(frozen=True)
class Uniform(Prior):
    """Uniform on [lo, hi]."""

    lo: float
    hi: float

    def __post_init__(self):
        lo, hi = _finite("lo", self.lo), _finite("hi", self.hi)
        if not lo < hi:
            raise BadValueError(f"Uniform needs lo < hi, got lo={lo!r}, hi={hi!r}")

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
            raise BadValueError(f"LogUniform needs 0 < lo < hi, got lo={lo!r}, hi={hi!r}")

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
            raise BadValueError(f"Normal needs sd > 0, got sd={sd!r}")
        if not self.lo < self.hi:
            raise BadValueError(f"Normal needs lo < hi, got lo={self.lo!r}, hi={self.hi!r}")
        mass = special.ndtr((self.hi - mu) / sd) - special.ndtr((self.lo - mu) / sd)
        if not mass > 0:
            raise BadValueError(f"Normal({mu}, {sd}) has no mass in [{self.lo}, {self.hi}]")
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
        raise BadValueError(f"unknown prior kind {kind!r}; expected one of {sorted(kinds)}")
    return kinds[kind](**d)
