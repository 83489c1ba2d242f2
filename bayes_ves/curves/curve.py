"""The force-curve container: a :class:`ForceCurve` holds the tip displacement relative to a first
contact estimate (``depth`` [m], positive into the vesicle; negative before contact) and the force on the
cantilever (``force`` [N]), with what is known about the measurement, and records every step applied to it.

Readers: plain text in :mod:`bayes_ves.curves.text`, instrument files in :mod:`bayes_ves.curves.afm`;
:func:`bayes_ves.curves.loading.load_curve` dispatches on the file type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from bayes_ves.curves.units import parse_length, parse_quantity
from bayes_ves.errors import BadValueError
from bayes_ves.physics.indenters import Indenter

__all__ = ['MAX_POINTS', 'MIN_POINTS', 'UNITS', 'ForceCurve', 'depth_order', 'repeated_points', 'unit_guess']


_META_PREFIX = "# bayes_ves:"


#: Fewest points a curve may have.
MIN_POINTS = 20


#: Unit names understood in headers, flags and ``11.4um``-style strings, to SI.
UNITS = {
    "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "micron": 1e-6, "nm": 1e-9, "pm": 1e-12,
    "n": 1.0, "mn": 1e-3, "un": 1e-6, "µn": 1e-6, "μn": 1e-6, "nn": 1e-9, "pn": 1e-12,
}


def repeated_points(depth: np.ndarray, force: np.ndarray) -> int:
    """How many points (depth, force) repeat another point exactly when that is too many to be chance - more
    than 5 and more than 1 % of them (a curve joined to a copy of itself; each copy would count as a measurement
    and narrow the intervals) - else 0."""
    n = np.size(depth)
    # one complex number a point: its two floats exactly, and a 1-d unique (np.unique over rows sorted them as
    # structured records, 0.8 ms a fit)
    pairs = np.asarray(depth, dtype=float).ravel() + 1j * np.asarray(force, dtype=float).ravel()
    repeated = n - np.unique(pairs).size
    return repeated if repeated > max(5, 0.01 * n) else 0


def depth_order(depth: np.ndarray) -> float:
    """The rank correlation (Spearman's) of the depths with their stored position: 1 for an approach curve stored
    by increasing depth, -1 by decreasing depth, about 0 for points stored in no order."""
    d = np.asarray(depth, dtype=float).ravel()
    if d.size < 3:
        return 1.0
    rank = np.empty(d.size)
    rank[np.argsort(d, kind="stable")] = np.arange(d.size)
    pos = np.arange(d.size) - 0.5 * (d.size - 1)
    rank -= 0.5 * (d.size - 1)
    return float(pos @ rank / math.sqrt((pos @ pos) * (rank @ rank)))


def unit_guess(label: str, top: float) -> tuple[str, str]:
    """The unit (its name and symbol) that puts the largest value ``top`` of a depth or force given without one
    into a vesicle indentation's range: depths up to tens of µm (60 or less: µm, else nm), forces of 0.05-200 nN
    (200 or less: nN, else pN)."""
    if label == "depth":
        return ("micrometres", "um") if top <= 60 else ("nanometres", "nm")
    return ("nanonewtons", "nN") if top <= 200 else ("piconewtons", "pN")


@dataclass(frozen=True)
class ForceCurve:
    """One approach curve: depth and force in SI units, plus metadata.

    Parameters
    ----------
    depth : array_like, shape (N,)
        Tip displacement relative to a first contact estimate [m], positive
        into the vesicle (the fit adds a contact offset ``d0``).
    force : array_like, shape (N,)
        Force [N], positive when the tip presses on the vesicle.
    radius : float, optional
        Vesicle radius [m] if measured (e.g. optically).
    radius_sd : float, optional
        Its standard uncertainty [m].
    indenter : Indenter, optional
        The tip, if known.
    spring_constant : float, optional
        Cantilever spring constant [N/m].
    source : str
        Where the curve came from (file name, "simulated", ...).
    steps : tuple of str
        Preprocessing steps applied, in order.
    truth : dict, optional
        True parameters of a simulated curve (SI units).
    position : tuple of float, optional
        Position (x, y) [m] of the curve in a force map.

    Raises
    ------
    ValueError
        For non-finite values, mismatched lengths, fewer than ``MIN_POINTS``
        points, values that look like µm or nm (or nN, pN) passed as SI, or no
        point past the contact estimate.
    """

    depth: np.ndarray
    force: np.ndarray
    radius: float | None = None
    radius_sd: float | None = None
    indenter: Indenter | None = None
    spring_constant: float | None = None
    source: str = ""
    steps: tuple[str, ...] = ()
    truth: dict | None = None
    position: tuple[float, float] | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        depth = np.array(self.depth, dtype=float)
        force = np.array(self.force, dtype=float)
        where = f" ({self.source})" if self.source else ""
        if depth.ndim != 1 or force.ndim != 1 or depth.shape != force.shape:
            raise BadValueError(f"depth and force must be 1-d arrays of equal length, got shapes "
                                f"{depth.shape} and {force.shape}{where}")
        for name, arr in (("depth", depth), ("force", force)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                raise BadValueError(f"{name} has {int(bad.sum())} non-finite values (first at index "
                                    f"{int(np.argmax(bad))}){where}; remove or repair them")
        if depth.size < MIN_POINTS:
            raise BadValueError(f"a force curve needs at least {MIN_POINTS} points, got {depth.size}{where}")
        span = float(np.max(np.abs(depth)))
        if span > 1e-3:
            guess = unit_guess("depth", span)[0]
            raise BadValueError(
                f"depths reach {span:.4g} m{where}: indentations of giant vesicles are micrometres; "
                f"these look like {guess} passed as metres (pass depth in m, e.g. 6e-6 for 6 µm)")
        fmax = float(np.max(np.abs(force)))
        if fmax > 1e-3:
            guess = unit_guess("force", fmax)[0]
            raise BadValueError(
                f"forces reach {fmax:.4g} N{where}: vesicle indentation forces are nN; these look like "
                f"{guess} passed as newtons (pass force in N, e.g. 2e-8 for 20 nN)")
        if np.count_nonzero(depth > 0) < 5:
            raise BadValueError(f"fewer than 5 points lie past the contact estimate (depth > 0){where}: "
                                "is the sign of the depth axis right (positive into the vesicle)?")
        for name in ("radius", "radius_sd"):              # '11.4um' as fit(radius=...) takes it
            if isinstance(getattr(self, name), str):
                object.__setattr__(self, name, parse_length(getattr(self, name), name=name))
        for name in ("radius", "radius_sd", "spring_constant"):
            v = getattr(self, name)
            try:
                v = None if v is None else float(v)
            except (TypeError, ValueError):
                raise BadValueError(f"{name}={v!r} must be a number in SI units"
                                    + (" or a length with its unit, e.g. '11.4um'" if name != "spring_constant"
                                       else " (N/m)")) from None
            if v is not None and (not math.isfinite(float(v)) or float(v) <= 0):
                raise BadValueError(f"{name}={v!r} must be a finite number > 0 (SI units)")
        if self.radius is not None and float(self.radius) > 1e-3:
            raise BadValueError(f"radius={self.radius!r} m is larger than 1 mm: did you pass micrometres?")
        depth.setflags(write=False)
        force.setflags(write=False)
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "steps", tuple(self.steps))

    @property
    def n_points(self) -> int:
        return int(self.depth.size)

    def __repr__(self) -> str:
        """One line: the source, the points, the depth and force ranges and the radius (not the arrays)."""
        radius = "radius not measured" if self.radius is None else f"radius {self.radius * 1e6:.4g} µm" + (
            f" ± {self.radius_sd * 1e6:.3g}" if self.radius_sd else "")
        return (f"ForceCurve({self.source or 'in memory'!r}: {self.n_points} points, depth "
                f"{self.depth.min() * 1e6:.4g} to {self.depth.max() * 1e6:.4g} µm, force up to "
                f"{self.force.max() * 1e9:.4g} nN; {radius})")

    def with_step(self, step: str, **changes) -> ForceCurve:
        """A copy with ``changes`` applied and ``step`` appended to the record."""
        return replace(self, steps=(*self.steps, step), **changes)

    def crop(self, *, max_force: float | None = None, max_depth: float | None = None) -> ForceCurve:
        """Keep points up to the first that exceeds ``max_force`` [N] or ``max_depth`` [m] (numbers in SI units,
        or strings with a unit: ``"2nN"``, ``"3um"``); a plain number far above what it can mean (``max_force=2``:
        2 N) is refused as a unit left out."""
        max_force, max_depth = crop_limits(max_force, max_depth)
        keep = np.ones(self.n_points, dtype=bool)
        notes = []
        if max_force is not None:
            keep &= self.force <= max_force
            notes.append(f"force <= {max_force:.4g} N")
        if max_depth is not None:
            keep &= self.depth <= max_depth
            notes.append(f"depth <= {max_depth:.4g} m")
        stop = self.n_points if keep.all() else int(np.argmin(keep))
        return self.with_step(f"crop to {', '.join(notes)} ({stop} of {self.n_points} points)",
                              depth=self.depth[:stop], force=self.force[:stop])


def _crop_limit(value, kind: str, name: str, hi: float, what: str, example: str) -> float | None:
    """A crop limit in SI units from a number or a string with a unit; refused when not a positive number, or
    above ``hi`` (``what`` says why: most often a unit left out)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, str | int | float | np.integer | np.floating):
        raise BadValueError(f"{name}={value!r}: expected a number in SI units or a string with a unit, e.g. {example}")
    x = parse_quantity(value, kind, name=name)
    if not (math.isfinite(x) and x > 0):
        raise BadValueError(f"{name}={value!r}: expected a positive {kind}, e.g. {example}")
    unit = {"force": "N", "length": "m"}[kind]
    if x > hi:
        raise BadValueError(f"{name}={value!r} is {x:.3g} {unit}, above {what}: a plain number is in {unit} - give "
                            f"e.g. {example}")
    return x


def crop_limits(max_force, max_depth) -> tuple[float | None, float | None]:
    """``max_force`` [N] and ``max_depth`` [m] of a crop (numbers in SI units or strings with a unit), checked
    (:func:`_crop_limit`); None stays None."""
    return (_crop_limit(max_force, "force", "max_force", 1e-6, "1 µN, more than an AFM force", "2e-9 or '2nN'"),
            _crop_limit(max_depth, "length", "max_depth", 1e-3, "1 mm, more than an indentation", "3e-6 or '3um'"))


#: Default cap on the points of a text/CSV curve: longer curves are binned down to this many
#: (recorded in ``steps``, with a warning) so that a fit's memory stays bounded; pass
#: ``n_points`` (CLI ``--points``) to choose another number.
MAX_POINTS = 20000
