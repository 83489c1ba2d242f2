"""Synthetic force curves from the exact solver, with known truth.

Noise: white Gaussian (``noise_sd``), optionally plus, as real curves show,

* AR(1) correlated noise along the curve (``ar1_rho``);
* slow waves: a stationary Gaussian process in depth with a squared-exponential
  covariance (``waves_sd``, ``waves_length``), drawn by random Fourier features
  (``_N_FEATURES`` cosines; not the Matérn-3/2 process bayes_ves fits, on purpose);
* an interference ripple ``ripple_amplitude * sin(2 pi d / ripple_period + phase)``
  with a random phase.
"""

from __future__ import annotations

import numpy as np

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError
from bayes_ves.physics.indenters import Cone, Indenter
from bayes_ves.physics.solver import force_curve, max_depth

__all__ = ["simulate_curve", "simulate_real_like"]

_N_FEATURES = 400


def simulate_curve(*, T0: float, K_A: float, radius: float, indenter: Indenter | None = None,
                   n_points: int = 2000, max_depth_m: float = 6e-6, pre_contact_m: float = 0.5e-6,
                   noise_sd: float = 20e-12, d0: float = 0.0, baseline: float = 0.0,
                   ar1_rho: float = 0.0, waves_sd: float = 0.0, waves_length: float = 0.5e-6,
                   ripple_amplitude: float = 0.0, ripple_period: float = 2e-6,
                   rng: np.random.Generator | int | None = None, radius_sd: float | None = None) -> ForceCurve:
    """Simulate an approach curve.

    The depth axis runs from ``-pre_contact_m`` to ``max_depth_m`` (tip
    displacement relative to a first contact estimate); the true contact lies
    at ``d0`` (the contact offset), so the indentation is ``depth - d0``.

    Parameters
    ----------
    T0, K_A : float
        Pre-stress and area compressibility modulus [N/m].
    radius : float
        Vesicle radius [m].
    indenter : Indenter, optional
        Default ``Cone(18)``.
    n_points : int
        Number of points.
    max_depth_m, pre_contact_m : float
        Extent of the depth axis beyond and before the contact estimate [m].
    noise_sd : float
        Standard deviation of the noise [N].
    d0 : float
        Contact offset: the true contact position on the depth axis [m].
    baseline : float
        Constant force offset [N].
    ar1_rho : float
        Lag-one correlation of the noise along the curve, in [0, 1); the
        marginal standard deviation stays ``noise_sd``.
    waves_sd, waves_length : float
        Marginal sd [N] and length scale [m] of the slow waves (squared-exponential
        covariance ``waves_sd² exp(-τ²/(2 waves_length²))``).
    ripple_amplitude, ripple_period : float
        Amplitude [N] and period [m] of the sinusoidal ripple along the depth.
    rng : numpy.random.Generator or int, optional
        Source of randomness (an int seeds a new Generator).
    radius_sd : float, optional
        Recorded as the radius measurement's uncertainty.

    Returns
    -------
    ForceCurve
        With ``truth`` holding the parameters.
    """
    indenter = Cone(18.0) if indenter is None else indenter
    rng = np.random.default_rng(rng)
    numbers = {"max_depth_m": (max_depth_m, "m"), "pre_contact_m": (pre_contact_m, "m"), "noise_sd": (noise_sd, "N"),
               "d0": (d0, "m"), "baseline": (baseline, "N"), "ar1_rho": (ar1_rho, ""), "waves_sd": (waves_sd, "N"),
               "waves_length": (waves_length, "m"), "ripple_amplitude": (ripple_amplitude, "N"),
               "ripple_period": (ripple_period, "m")}
    for name, (val, unit) in numbers.items():
        if isinstance(val, bool) or not isinstance(val, int | float | np.integer | np.floating) \
                or not np.isfinite(val):
            raise BadValueError(f"{name}={val!r} must be a finite number{f' [{unit}]' if unit else ''}")
    if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
        raise BadValueError(f"n_points={n_points!r} must be a whole number of points (e.g. 2000)")
    if n_points < 20:
        raise BadValueError(f"n_points={n_points} is too few; a curve needs at least 20 points")
    if not 0.0 <= ar1_rho < 1.0:
        raise BadValueError(f"ar1_rho={ar1_rho!r} must lie in [0, 1)")
    for name, val in (("noise_sd", noise_sd), ("waves_sd", waves_sd), ("ripple_amplitude", ripple_amplitude)):
        if not (np.isfinite(val) and val >= 0):
            raise BadValueError(f"{name}={val!r} must be >= 0 N")
    for name, val in (("waves_length", waves_length), ("ripple_period", ripple_period)):
        if not (np.isfinite(val) and val > 0):
            raise BadValueError(f"{name}={val!r} must be > 0 m")
    depth = np.linspace(-pre_contact_m, max_depth_m, n_points)
    indent = np.clip(depth - d0, 0.0, None)
    dmax = max_depth(radius=radius, indenter=indenter)
    if indent.max() > dmax:
        raise BadValueError(f"max_depth_m - d0 = {indent.max():.4g} m is beyond the model's "
                            f"domain for this vesicle ({dmax:.4g} m)")
    clean = force_curve(indent, T0=T0, K_A=K_A, radius=radius, indenter=indenter) + baseline
    e = rng.normal(0.0, noise_sd, n_points)
    if ar1_rho > 0:
        scale = np.sqrt(1.0 - ar1_rho**2)
        noise = np.empty(n_points)
        noise[0] = e[0]
        for i in range(1, n_points):
            noise[i] = ar1_rho * noise[i - 1] + scale * e[i]
        e = noise
    if waves_sd > 0:
        # random Fourier features: frequencies from the spectral density of the SE kernel
        w = rng.normal(0.0, 1.0 / waves_length, _N_FEATURES)
        phase = rng.uniform(0.0, 2 * np.pi, _N_FEATURES)
        e = e + waves_sd * np.sqrt(2.0 / _N_FEATURES) * np.cos(np.outer(depth, w) + phase).sum(axis=1)
    if ripple_amplitude > 0:
        e = e + ripple_amplitude * np.sin(2 * np.pi * depth / ripple_period + rng.uniform(0.0, 2 * np.pi))
    truth = {"T0": T0, "K_A": K_A, "radius": radius, "d0": d0, "sigma": noise_sd,
             "baseline": baseline, "ar1_rho": ar1_rho}
    if waves_sd > 0:
        truth |= {"waves_sd": waves_sd, "waves_length": waves_length}
    if ripple_amplitude > 0:
        truth |= {"ripple_amplitude": ripple_amplitude, "ripple_period": ripple_period}
    return ForceCurve(depth=depth, force=clean + e, radius=radius, radius_sd=radius_sd, indenter=indenter,
                      source="simulated", steps=("simulated with bayes_ves.simulate_curve",), truth=truth)


def simulate_real_like(rng: np.random.Generator | int | None = None, *, n_points: int = 5000,
                       wave_fraction: float = 0.005, wave_length_range_m: tuple[float, float] = (1e-6, 3e-6),
                       drift_fraction: float = 0.003, noise_sd: float = 4e-12, radius_error: float = 0.10,
                       indenter: Indenter | None = None) -> ForceCurve:
    """A curve with the pathologies of real GUV curves (for benchmarks and tests).

    Dense sampling (``n_points``), a few smooth waves of ``wave_fraction`` of the peak force
    (rms) with wavelengths in ``wave_length_range_m`` (sums of sinusoids, not a Gaussian
    process), a linear drift of the force of ``drift_fraction`` of the peak over the curve,
    white noise of ``noise_sd`` [N], and a radius "measured" with a relative error of
    ``radius_error`` (recorded as ``radius_sd``).  The vesicle is drawn at random: T0
    log-uniform in [5e-5, 5e-4] N/m, K_A log-uniform in [0.03, 0.3] N/m, radius uniform in
    [6, 15] µm, indentation up to 30-45 % of the radius, contact offset within ±0.2 µm.

    Returns
    -------
    ForceCurve
        ``truth`` holds the true parameters (``radius`` the true radius; the curve's
        ``radius`` is the measured one).
    """
    rng = np.random.default_rng(rng)
    indenter = Cone(18.0) if indenter is None else indenter
    T0 = float(10 ** rng.uniform(np.log10(5e-5), np.log10(5e-4)))
    K_A = float(10 ** rng.uniform(np.log10(0.03), np.log10(0.3)))
    radius = float(rng.uniform(6e-6, 15e-6))
    depth_max = float(rng.uniform(0.30, 0.45)) * radius
    d0 = float(rng.uniform(-0.2e-6, 0.2e-6))
    curve = simulate_curve(T0=T0, K_A=K_A, radius=radius, indenter=indenter, n_points=n_points,
                           max_depth_m=depth_max, pre_contact_m=1e-6, noise_sd=noise_sd, d0=d0, rng=rng)
    depth = curve.depth
    clean = force_curve(np.clip(depth - d0, 0.0, None), T0=T0, K_A=K_A, radius=radius, indenter=indenter)
    peak = float(np.max(clean))
    waves = np.zeros_like(depth)
    for _ in range(3):
        lam = rng.uniform(*wave_length_range_m)
        waves += np.sin(2 * np.pi * depth / lam + rng.uniform(0, 2 * np.pi))
    waves *= wave_fraction * peak / np.std(waves)
    span = depth[-1] - depth[0]
    drift = drift_fraction * peak * (depth - depth[0]) / span * rng.choice([-1.0, 1.0])
    measured = radius * (1.0 + radius_error * rng.standard_normal())
    truth = {**curve.truth, "waves_rms": wave_fraction * peak, "drift": drift_fraction * peak, "peak_force": peak}
    return ForceCurve(depth=depth, force=curve.force + waves + drift, radius=measured,
                      radius_sd=radius_error * measured, indenter=indenter, source="simulated (real-like)",
                      steps=("simulated with bayes_ves.curves.simulate.simulate_real_like",), truth=truth)
