"""Input checks shared by the public functions: clear ValueErrors, never a silent fix."""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.errors import BadValueError

__all__ = ["as_finite_array", "check_depths", "check_nonneg_scalar", "check_radius", "robust_noise"]


def as_finite_array(name: str, value, *, unit: str = "") -> np.ndarray:
    """Return ``value`` as a float array, raising if any element is not finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BadValueError(f"{name}={value!r} is not numeric; expected numbers{unit and ' in ' + unit}") from None
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[0]
        idx = np.argwhere(~np.isfinite(arr))[0]
        raise BadValueError(
            f"{name} contains a non-finite value ({bad!r} at index {tuple(int(i) for i in idx)}); "
            f"expected finite numbers{unit and ' in ' + unit}"
        )
    return arr


def check_depths(depth, *, name: str = "depth") -> np.ndarray:
    """Depths [m]: finite and >= 0."""
    arr = as_finite_array(name, depth, unit="m")
    if np.any(arr < 0):
        bad = float(arr[arr < 0].ravel()[0])
        raise BadValueError(f"{name} contains {bad!r} m; indentation depths must be >= 0 m")
    return arr


def check_radius(radius, *, name: str = "radius") -> float:
    """A vesicle radius [m]: a finite scalar in (0, 1 mm]."""
    try:
        value = float(radius)
    except (TypeError, ValueError):
        raise BadValueError(f"{name}={radius!r} is not a scalar number; expected a radius in metres") from None
    if not math.isfinite(value) or value <= 0.0:
        raise BadValueError(f"{name}={radius!r} must be a finite radius > 0 in metres (e.g. 11.4e-6)")
    if value > 1e-3:
        raise BadValueError(
            f"{name}={radius!r} m is larger than 1 mm: giant vesicles are 1-100 µm; "
            f"did you pass micrometres? {radius!r} µm is {value * 1e-6!r} m"
        )
    return value


def check_nonneg_scalar(name: str, value, unit: str, typical: str) -> float:
    """A finite scalar >= 0 (a tension, a modulus)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BadValueError(f"{name}={value!r} is not a scalar number; expected {unit}") from None
    if not math.isfinite(v) or v < 0.0:
        raise BadValueError(f"{name}={value!r} must be finite and >= 0 {unit} (typical: {typical})")
    return v


def robust_noise(y: np.ndarray) -> float:
    """Noise sd from the median absolute deviation of first differences (robust to trends)."""
    d = np.diff(np.asarray(y, dtype=float))
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))
