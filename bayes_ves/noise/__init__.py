"""Noise models, one module each, registered by name.

===========  ==========================================================  ============================
name         model                                                       parameters
===========  ==========================================================  ============================
gaussian     white Gaussian noise (clean data)                           sigma
student      Student-t noise (outliers)                                  sigma, nu
ar1          AR(1) along the curve (slow waves), exact O(N)              sigma, rho
gp           white + Matérn-3/2 GP along the depth (default)             sigma, gp_sigma, gp_length
gp_ripple    white + Matérn-3/2 + SHO ripple (celerite2)                 ... ripple_sigma/_period/_q
===========  ==========================================================  ============================

A new model is one module with a :class:`~bayes_ves.noise.base.NoiseModel`
subclass, its parameters in :data:`bayes_ves.priors.parameters.PARAMETERS`, and one
line in :data:`NOISE_MODELS`; the contract tests pick it up from there.
"""

from __future__ import annotations

from bayes_ves.errors import BadValueError
from bayes_ves.noise.ar1 import AR1Noise
from bayes_ves.noise.base import NoiseModel
from bayes_ves.noise.gaussian import GaussianNoise
from bayes_ves.noise.gaussian_process import GPNoiseModel, GPRippleNoiseModel
from bayes_ves.noise.student import StudentNoise

__all__ = ["DEFAULT_NOISE", "NOISE_MODELS", "AR1Noise", "GPNoiseModel", "GPRippleNoiseModel", "GaussianNoise",
           "NoiseModel", "StudentNoise", "noise_model"]

#: Every noise model, by name.
NOISE_MODELS: dict[str, type[NoiseModel]] = {m.name: m for m in (GaussianNoise, StudentNoise, AR1Noise, GPNoiseModel,
                                                                   GPRippleNoiseModel)}

#: The noise model a fit uses unless told otherwise: white noise plus a Matérn-3/2 Gaussian process along the
#: depth.  It is the one calibrated on curves with the pathologies of real ones (smooth waves of ~0.5 % of the
#: peak force over microns, drift; ``benchmarks/bench_real_like.py``), where white noise's intervals miss the
#: truth by tens of sd; it nests white noise as its amplitude goes to zero.  ``noise="gaussian"`` is for clean
#: data (and is faster: about 0.1 s a clean 2000-point curve against a few seconds).
DEFAULT_NOISE = "gp"


def noise_model(name: str) -> type[NoiseModel]:
    """The noise-model class registered as ``name`` (ValueError naming the choices otherwise)."""
    if isinstance(name, type) and issubclass(name, NoiseModel):
        return name
    if name not in NOISE_MODELS:
        raise BadValueError(f"noise={name!r}: expected one of {list(NOISE_MODELS)}")
    return NOISE_MODELS[name]
