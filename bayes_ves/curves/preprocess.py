"""From raw AFM channels to a ForceCurve: every step explicit and recorded.

Raw data: the piezo height ``height`` [m] (decreasing as the tip approaches
the sample) and the cantilever force ``force`` [N] of the approach segment, in
acquisition order.  The steps, each optional and each written into the curve's
``steps``:

0. orientation: reverse the order if the height increases; if the segment turns
   around (approach and retract recorded as one), keep the part up to the
   lowest height;
1. tip position = height - force / k (the cantilever's deflection; for a
   0.03 N/m cantilever at 20 nN that is 0.7 µm);
2. baseline: fit offset and tilt (force linear in tip position) on the part
   before contact, by least squares with 3-sigma clipping, and subtract;
3. sign: if the force at the deepest point is negative, the deflection sign
   was flipped: flip it (``flip_sign=None`` decides automatically);
4. first contact estimate: scanning back from the deepest point, the last
   point whose corrected force is below ``contact_sigma`` times the baseline
   noise; steps 2-4 are iterated so the baseline uses only pre-contact data;
5. depth = tip position at the contact estimate - tip position (positive
   into the vesicle);
6. crop to a maximum force or depth;
7. downsample by binning to a target number of points (by default, curves longer
   than ``bayes_ves.curves.curve.MAX_POINTS`` are binned to that many, with a warning); the baseline noise
   before and after binning is recorded, and the fit estimates the noise of
   the binned data itself (binning does not fake precision).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayes_ves._validation import robust_noise
from bayes_ves.curves.binning import reduce_points
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError

__all__ = ["Preprocessing", "preprocess", "robust_noise"]


@dataclass(frozen=True)
class Preprocessing:
    """Settings of :func:`preprocess` (all optional steps on by default).

    Attributes
    ----------
    tip_correction : bool
        Subtract the cantilever deflection force/k from the height.
    baseline : bool
        Fit and subtract offset and tilt before contact.
    baseline_fraction : float
        Fraction of the approach used for the first baseline estimate.
    flip_sign : bool or None
        Flip the force sign; None: when the deepest point's force is negative.
    contact_sigma : float
        Contact = last point (from the deep end) below this many baseline sds.
    max_force, max_depth : float, optional
        Crop [N], [m].
    n_points : int, optional
        Bin down to this many points (:func:`bayes_ves.curves.binning.reduce_points`, as for text files).
    """

    tip_correction: bool = True
    baseline: bool = True
    baseline_fraction: float = 0.25
    flip_sign: bool | None = None
    contact_sigma: float = 3.0
    max_force: float | None = None
    max_depth: float | None = None
    n_points: int | None = None


def _line_fit(x, y, n_iter=5):
    """Offset and slope of y(x), least squares with 3-sigma clipping."""
    keep = np.ones(x.size, dtype=bool)
    coef = np.array([float(np.mean(y)), 0.0])
    for _ in range(n_iter):
        if keep.sum() < 3:
            break
        A = np.column_stack([np.ones(keep.sum()), x[keep] - x[keep].mean()])
        c, *_ = np.linalg.lstsq(A, y[keep], rcond=None)
        coef = np.array([c[0] - c[1] * x[keep].mean(), c[1]])
        r = y - (coef[0] + coef[1] * x)
        s = 1.4826 * np.median(np.abs(r[keep]))
        new = np.abs(r) <= 3 * s if s > 0 else keep
        if np.array_equal(new, keep):
            break
        keep = new
    return coef


def preprocess(height, force, *, spring_constant: float | None, settings: Preprocessing | None = None,
               source: str = "", steps: tuple[str, ...] = (), **metadata) -> ForceCurve:
    """Turn an approach segment (piezo height, force) into a ForceCurve.

    Parameters
    ----------
    height : array_like, shape (N,)
        Piezo height [m], in acquisition order (decreasing towards the sample).
    force : array_like, shape (N,)
        Force [N].
    spring_constant : float or None
        Cantilever spring constant [N/m]; needed for the tip correction.
    settings : Preprocessing, optional
    source : str
    steps : tuple of str
        Steps already applied (e.g. by the loader).
    **metadata
        Passed to :class:`ForceCurve` (radius, position, ...).

    Raises
    ------
    ValueError
        Too few points, no contact found, or the tip correction without a
        spring constant.
    """
    s = settings or Preprocessing()
    h = np.asarray(height, dtype=float)
    f = np.asarray(force, dtype=float)
    where = f" ({source})" if source else ""
    if h.shape != f.shape or h.ndim != 1:
        raise BadValueError(f"height and force must be 1-d arrays of equal length{where}")
    if h.size < 20:
        raise BadValueError(f"the approach segment has {h.size} points{where}; at least 20 are needed")
    for name, a in (("height", h), ("force", f)):
        if not np.all(np.isfinite(a)):
            raise BadValueError(f"the {name} channel has non-finite values{where}")
    log = list(steps)
    # make the approach run towards the sample (height decreasing), and end it at the
    # deepest point: some files label approach and retract as one segment
    i_min = int(np.argmin(h))
    if i_min < 0.01 * h.size and h[0] < h[-1]:
        h, f = h[::-1], f[::-1]
        log.append("reversed the point order so that the tip approaches the sample")
    elif i_min < 0.99 * (h.size - 1):
        log.append(f"the segment turns around at point {i_min} of {h.size} (lowest height): "
                   "kept the approach before it")
        h, f = h[: i_min + 1], f[: i_min + 1]
        if h.size < 20:
            raise BadValueError(f"the approach before the turnaround has {h.size} points{where}")
    if s.tip_correction:
        if spring_constant is None:
            raise BadValueError(
                f"the spring constant is unknown{where}: pass spring_constant=<N/m> to load_curve "
                "(CLI: --spring-constant 0.03) or turn off the tip correction (CLI: --no-tip-correction)")
        tip = h - f / spring_constant
        log.append(f"tip position = height - force/k, k = {spring_constant:.5g} N/m "
                   f"(largest deflection {np.max(np.abs(f)) / spring_constant * 1e6:.3g} µm)")
    else:
        tip = h.copy()
        log.append("tip position = height (no deflection correction)")

    n = h.size
    base = np.arange(max(10, int(s.baseline_fraction * n)))
    fc = f.copy()
    flipped = False
    if s.flip_sign is True:
        f = -f
        flipped = True
    i_c = None
    for _ in range(3):
        if s.baseline:
            a, b = _line_fit(tip[base], f[base])
            fc = f - (a + b * tip)
        else:
            a = b = 0.0
            fc = f.copy()
        sign_bad = np.median(fc[-max(3, n // 50):]) < 0
        if s.flip_sign is None and sign_bad and not flipped:
            f = -f
            flipped = True
            continue
        noise = robust_noise(fc[base])
        above = fc > s.contact_sigma * max(noise, 1e-300)
        if not above[-1]:
            raise BadValueError(f"no contact found{where}: the force at the deepest point is within "
                                f"{s.contact_sigma:g} sd of the baseline noise ({noise:.3g} N)")
        below = np.nonzero(~above)[0]
        i_c = int(below[-1]) + 1 if below.size else 0
        new_base = np.arange(max(10, int(0.9 * i_c)))
        if i_c < 20:
            raise BadValueError(f"no baseline before contact{where}: contact is found at point {i_c} "
                                "of the approach; the curve must start off the vesicle")
        if np.array_equal(new_base, base):
            break
        base = new_base
    if flipped:
        log.append("flipped the force sign" + (" (flip_sign=True)" if s.flip_sign else
                                               " (the deepest point had negative force)"))
    if s.baseline:
        log.append(f"baseline: offset {a:.4g} N and tilt {b:.4g} N/m fitted on the first {base.size} points "
                   f"(before contact) and subtracted; baseline noise {robust_noise(fc[base]):.3g} N")
    depth = tip[i_c] - tip
    log.append(f"first contact estimate at point {i_c} of {n} (last point below {s.contact_sigma:g} sd "
               "of the baseline noise); depth = tip position there - tip position")
    curve = ForceCurve(depth=depth, force=fc, spring_constant=spring_constant, source=source, steps=tuple(log),
                       **metadata)
    if s.max_force is not None or s.max_depth is not None:
        curve = curve.crop(max_force=s.max_force, max_depth=s.max_depth)
    curve = reduce_points(curve, s.n_points)
    return curve
