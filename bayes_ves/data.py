"""Force curves: the container, its validation, and the plain-text loader.

A :class:`ForceCurve` holds the tip displacement relative to a first contact
estimate (``depth`` [m], positive into the vesicle; negative before contact)
and the force on the cantilever (``force`` [N]), with what is known about the
measurement.  Loaders for instrument files (via afmformats) live in
:mod:`bayes_ves.afm`; :func:`bayes_ves.loading.load_curve` dispatches on the file type.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .fileio import atomic_write
from .indenters import Indenter, indenter_from_dict, indenter_to_dict

__all__ = [
    "MIN_POINTS",
    "TEXT_SUFFIXES",
    "UNITS",
    "ForceCurve",
    "load_text",
    "parse_length",
    "parse_quantity",
    "save_text",
]

_META_PREFIX = "# bayes_ves:"

#: Fewest points a curve may have.
MIN_POINTS = 20

#: Unit names understood in headers, flags and ``11.4um``-style strings, to SI.
UNITS = {
    "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "micron": 1e-6, "nm": 1e-9, "pm": 1e-12,
    "n": 1.0, "mn": 1e-3, "un": 1e-6, "µn": 1e-6, "μn": 1e-6, "nn": 1e-9, "pn": 1e-12,
}
_LENGTH_UNITS = {"m", "mm", "um", "µm", "μm", "micron", "nm", "pm"}
_FORCE_UNITS = {"n", "mn", "un", "µn", "μn", "nn", "pn"}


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
            raise ValueError(f"depth and force must be 1-d arrays of equal length, got shapes "
                             f"{depth.shape} and {force.shape}{where}")
        for name, arr in (("depth", depth), ("force", force)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                raise ValueError(f"{name} has {int(bad.sum())} non-finite values (first at index "
                                 f"{int(np.argmax(bad))}){where}; remove or repair them")
        if depth.size < MIN_POINTS:
            raise ValueError(f"a force curve needs at least {MIN_POINTS} points, got {depth.size}{where}")
        span = float(np.max(np.abs(depth)))
        if span > 1e-3:
            guess = "micrometres" if span < 1e3 else "nanometres"
            raise ValueError(
                f"depths reach {span:.4g} m{where}: indentations of giant vesicles are micrometres; "
                f"these look like {guess} passed as metres (pass depth in m, e.g. 6e-6 for 6 µm)")
        fmax = float(np.max(np.abs(force)))
        if fmax > 1e-3:
            guess = "nanonewtons" if fmax < 1e6 else "piconewtons"
            raise ValueError(
                f"forces reach {fmax:.4g} N{where}: vesicle indentation forces are nN; these look like "
                f"{guess} passed as newtons (pass force in N, e.g. 2e-8 for 20 nN)")
        if np.count_nonzero(depth > 0) < 5:
            raise ValueError(f"fewer than 5 points lie past the contact estimate (depth > 0){where}: "
                             "is the sign of the depth axis right (positive into the vesicle)?")
        for name in ("radius", "radius_sd", "spring_constant"):
            v = getattr(self, name)
            if v is not None and (not math.isfinite(float(v)) or float(v) <= 0):
                raise ValueError(f"{name}={v!r} must be a finite number > 0 (SI units)")
        if self.radius is not None and float(self.radius) > 1e-3:
            raise ValueError(f"radius={self.radius!r} m is larger than 1 mm: did you pass micrometres?")
        depth.setflags(write=False)
        force.setflags(write=False)
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "steps", tuple(self.steps))

    @property
    def n_points(self) -> int:
        return int(self.depth.size)

    def with_step(self, step: str, **changes) -> ForceCurve:
        """A copy with ``changes`` applied and ``step`` appended to the record."""
        return replace(self, steps=(*self.steps, step), **changes)

    def crop(self, *, max_force: float | None = None, max_depth: float | None = None) -> ForceCurve:
        """Keep points up to the first that exceeds ``max_force`` [N] or ``max_depth`` [m]."""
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


_KINDS = {
    "length": ({"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "nm": 1e-9, "pm": 1e-12},
               "m", "11.4um, 250nm or 1.14e-5 (metres)"),
    "force": ({"n": 1.0, "mn": 1e-3, "un": 1e-6, "µn": 1e-6, "nn": 1e-9, "pn": 1e-12},
              "N", "20pN, 1.5nN or 2e-11 (newtons)"),
    "tension": ({"n/m": 1.0, "mn/m": 1e-3, "un/m": 1e-6, "µn/m": 1e-6}, "N/m", "0.76mN/m or 7.6e-4 (N/m)"),
}


def parse_quantity(text: str | float, kind: str, *, name: str | None = None) -> float:
    """An SI value from ``11.4um``, ``20 pN``, ``0.76mN/m`` or a plain number (already SI).

    Parameters
    ----------
    text : str or float
    kind : {"length", "force", "tension"}
    name : str, optional
        Used in error messages.
    """
    units, si, example = _KINDS[kind]
    name = name or kind
    if isinstance(text, (int, float)):
        return float(text)
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Zµμ/]*)\s*", str(text))
    if not m:
        raise ValueError(f"{name}={text!r} is not a {kind}; write e.g. {example}")
    value, unit = float(m.group(1)), m.group(2).lower()
    if unit in ("", si.lower()):
        return value
    if unit not in units:
        raise ValueError(f"{name}={text!r}: unknown {kind} unit {m.group(2)!r}; use one of {sorted(units)}")
    return value * units[unit]


def parse_length(text: str | float, *, name: str = "length") -> float:
    """A length in metres from ``11.4um``, ``250 nm``, ``1.1e-5`` (metres) and the like."""
    return parse_quantity(text, "length", name=name)


def _header_unit(name: str, allowed: set[str]) -> float | None:
    """Unit scale from a column name like 'depth [um]', 'force (nN)', 'depth_nm'."""
    m = re.search(r"[\[(]\s*([a-zA-Zµμ]+)\s*[\])]", name) or re.search(r"[_ ]([a-zA-Zµμ]+)\s*$", name)
    if not m:
        return None
    unit = m.group(1).lower()
    return UNITS[unit] if unit in allowed else None


def load_text(path: str | Path, *, depth_unit: str | None = None, force_unit: str | None = None,
              columns: tuple[int, int] = (0, 1), **metadata) -> ForceCurve:
    """Read a two-column text or CSV file of depth and force.

    Convention: delimiter comma, tab, semicolon or whitespace; lines starting
    with ``#`` are comments; an optional header row names the columns with
    their units, e.g. ``depth [um], force [nN]`` or ``depth_m force_N``.
    Units come from the header or from ``depth_unit`` / ``force_unit`` (which
    win); with neither, SI (m, N) is assumed and recorded.

    Parameters
    ----------
    path : str or Path
    depth_unit, force_unit : str, optional
        e.g. "um", "nm", "m"; "nN", "pN", "N".
    columns : (int, int)
        Column indices of depth and force.
    **metadata
        Passed to :class:`ForceCurve` (radius, radius_sd, indenter, ...).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    meta = {}
    for ln in text.splitlines():
        if ln.startswith(_META_PREFIX):
            try:
                meta = json.loads(ln[len(_META_PREFIX):])
            except json.JSONDecodeError:
                raise ValueError(f"{path}: unreadable metadata line {ln[:80]!r}") from None
    for key in ("radius", "radius_sd", "truth", "spring_constant"):
        if key in meta and key not in metadata:
            metadata[key] = meta[key]
    if "indenter" in meta and "indenter" not in metadata:

        metadata["indenter"] = indenter_from_dict(meta["indenter"])
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path} holds no data lines")
    sample = "\n".join(lines[:5])
    try:
        delim = csv.Sniffer().sniff(sample, delimiters=",;\t").delimiter
    except csv.Error:
        delim = None

    def split(line):
        return [c.strip() for c in (line.split(delim) if delim else line.split())]

    header = None
    first = split(lines[0])
    try:
        [float(c) for c in first]
    except ValueError:
        header, lines = first, lines[1:]
    rows = []
    for k, ln in enumerate(lines):
        cells = split(ln)
        try:
            rows.append([float(cells[columns[0]]), float(cells[columns[1]])])
        except (ValueError, IndexError):
            raise ValueError(f"{path}: line {k + 1 + (header is not None)} is not two numbers: {ln!r}") from None
    data = np.array(rows)
    if data.size == 0:
        raise ValueError(f"{path} holds a header but no data")
    scales, notes = [], []
    for label, flag, allowed, si in (("depth", depth_unit, _LENGTH_UNITS, "m"),
                                     ("force", force_unit, _FORCE_UNITS, "N")):
        if flag is not None:
            unit = flag.lower()
            if unit not in allowed:
                raise ValueError(f"{label}_unit={flag!r} is not a {'length' if si == 'm' else 'force'} unit")
            scales.append(UNITS[unit])
            notes.append(f"{label} in {flag} (given)")
            continue
        col = header[columns[0 if label == "depth" else 1]] if header else None
        s = _header_unit(col, allowed) if col else None
        if s is None:
            scales.append(1.0)
            notes.append(f"{label} in {si} (assumed: no unit in the header)")
        else:
            scales.append(s)
            notes.append(f"{label} unit from header {col!r}")
    metadata.setdefault("source", str(path))
    steps = (f"read {path.name}: " + "; ".join(notes),)
    return ForceCurve(depth=data[:, 0] * scales[0], force=data[:, 1] * scales[1],
                      steps=steps + tuple(metadata.pop("steps", ())), **metadata)


def save_text(curve: ForceCurve, path: str | Path) -> Path:
    """Write a curve as CSV (``depth [m],force [N]``) with its metadata in a comment line.

    :func:`load_text` reads it back, metadata included.  Written atomically.
    """

    meta = {k: getattr(curve, k) for k in ("radius", "radius_sd", "spring_constant", "truth")
            if getattr(curve, k) is not None}
    if curve.indenter is not None:
        meta["indenter"] = indenter_to_dict(curve.indenter)
    lines = [f"{_META_PREFIX} {json.dumps(meta)}"]
    lines += [f"# {step}" for step in curve.steps]
    lines.append("depth [m],force [N]")
    lines += [f"{d!r},{f!r}" for d, f in zip(curve.depth.tolist(), curve.force.tolist(), strict=True)]

    def write(tmp):
        Path(tmp).write_text("\n".join(lines) + "\n", encoding="utf-8")

    return atomic_write(path, write)


TEXT_SUFFIXES = frozenset({".txt", ".csv", ".tsv", ".dat"})
