"""Instrument files through afmformats: JPK, Asylum (.ibw), NT-MDT text, AFM Workshop
CSV, afmformats' .tab and .h5; and JPK text exports (JPK Data Processing's 'Export data
to text', which afmformats does not read) through :func:`read_jpk_text`.

:func:`load_afm` reads a file (a single curve or a force map), selects the
approach (or retract) segment and runs :func:`bayes_ves.curves.preprocess.preprocess`.
afmformats' own exceptions derive from ``BaseException`` (an ``except
Exception`` does not catch them); they are caught here by name and re-raised
as :class:`~bayes_ves.errors.DataFormatError` saying what to do.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from bayes_ves.curves.curve import UNITS, ForceCurve
from bayes_ves.curves.preprocess import Preprocessing, preprocess
from bayes_ves.curves.text import _detect_encoding, _instrument_text
from bayes_ves.errors import BadValueError, DataFormatError

__all__ = ["AFM_SUFFIXES", "RawCurve", "is_afm_text", "is_jpk_text", "load_afm", "read_jpk_text", "read_raw"]

AFM_SUFFIXES = {".jpk-force", ".jpk-force-map", ".jpk-qi-data", ".jpk-qi-series", ".ibw", ".tab", ".h5",
                ".csv", ".txt", ".zip"}


def _afmformats():
    try:
        import afmformats
    except ImportError:
        raise BadValueError("reading instrument files needs afmformats: pip install 'bayes_ves[afm]'") from None
    return afmformats


@contextlib.contextmanager
def _quiet():
    """afmformats logs a full traceback for every loader failure, and igor2 (its Igor reader) the raw bytes of
    a truncated wave (kilobytes of binary on the terminal); we raise our own error."""
    loggers = [logging.getLogger(name) for name in _READER_LOGGERS]
    old = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, old, strict=True):
            lg.setLevel(level)


#: The loggers of afmformats and the readers it uses, silenced while a file is read.
_READER_LOGGERS = ("afmformats", "igor2")


def is_afm_text(path: Path) -> bool:
    """Does a .csv/.txt file look like an AFM export rather than a two-column table?

    AFM Workshop CSVs start with "Force-Distance Curve"; JPK text exports have '#' header lines
    (``# TEXT EXPORT``, ``# columns: ... vDeflection ...``); NT-MDT Nova exports are
    tab-separated numbers with decimal commas.
    """
    if _instrument_text(Path(path)) is not None:
        return True
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = [fh.readline() for _ in range(5)]
    except OSError:
        return False
    if head[0].strip().lower().startswith("force-distance curve"):
        return True
    rows = [ln for ln in head if ln.strip()]
    return bool(rows) and all("\t" in ln and re.search(r"\d,\d", ln) for ln in rows)


class RawCurve:
    """One raw curve from an instrument file: piezo height and force per segment, metadata."""

    def __init__(self, height: np.ndarray, force: np.ndarray, segment: np.ndarray, metadata: dict, source: str):
        self.height, self.force, self.segment = height, force, segment
        self.metadata, self.source = metadata, source

    def select(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        code = {"approach": 0, "retract": 1}.get(which)
        if code is None:
            raise BadValueError(f"segment={which!r}: expected 'approach' or 'retract'")
        sel = self.segment == code
        if not np.any(sel):
            have = sorted({("approach", "retract")[s] if s in (0, 1) else "other" for s in np.unique(self.segment)})
            raise BadValueError(f"{self.source} has no {which} segment (it has: {', '.join(have) or 'none'})")
        return self.height[sel], self.force[sel]

    @property
    def position(self) -> tuple[float, float] | None:
        x, y = self.metadata.get("position x"), self.metadata.get("position y")
        return None if x is None or y is None else (float(x), float(y))


def _raw_curves(path: Path, data) -> list[RawCurve]:
    """RawCurves of afmformats' data; the channels are read here (afmformats reads them lazily)."""
    out = []
    for k, fd in enumerate(data):
        cols = fd.columns
        if "force" not in cols or ("height (measured)" not in cols and "height (piezo)" not in cols):
            raise DataFormatError(f"{path.name} curve {k} has no force/height channels (columns: {cols})")
        hname = "height (measured)" if "height (measured)" in cols else "height (piezo)"
        seg = np.asarray(fd["segment"]) if "segment" in cols else np.zeros(len(fd["force"]), dtype=int)
        meta = {key: val for key, val in fd.metadata.items() if isinstance(val, (int, float, str))}
        meta["height channel"] = hname
        src = f"{path}" if len(data) == 1 else f"{path}#{k}"
        out.append(RawCurve(np.asarray(fd[hname], dtype=float), np.asarray(fd["force"], dtype=float),
                            seg.astype(int), meta, src))
    return out


#: JPK channel names for the height, in order of preference: measured (sensor) heights, the same
#: smoothed, the tip position (already height - deflection), the piezo height.
_JPK_HEIGHTS = (("measuredHeight", "strainGaugeHeight", "capacitiveSensorHeight"),
                ("smoothedMeasuredHeight", "smoothedStrainGaugeHeight", "smoothedCapacitiveSensorHeight"),
                ("verticalTipPosition", "tipSampleSeparation"),
                ("height", "headHeight", "head-height"))
_JPK_TIP = {"verticalTipPosition", "tipSampleSeparation"}
_JPK_SEGMENTS = {"extend": 0, "approach": 0, "retract": 1}


def is_jpk_text(path: str | Path) -> bool:
    """Is the file a JPK text export (JPK Data Processing, 'Export data to text')?"""
    found = _instrument_text(Path(path))
    return found is not None and "JPK" in found


def _jpk_blocks(path: Path) -> list[dict]:
    """The segments of a JPK text export: each {"header": {key: value}, "rows": [...], "line": first data line}.

    A segment is a '#' header (``# key: value`` lines) followed by whitespace-separated numbers; segments
    are separated by blank lines or by the next '#' header.  A header inherits the keys of the one before
    (JPK writes the general keys once, or again before every segment).
    """
    encoding, _ = _detect_encoding(path)
    blocks, header, rows, first = [], {}, [], 0
    width = None
    try:
        with open(path, encoding=encoding, newline=None) as fh:
            for no, ln in enumerate(fh, start=1):
                text = ln.strip()
                if rows and (not text or text.startswith("#")):
                    blocks.append({"header": header, "rows": rows, "line": first})
                    header, rows = dict(header), []
                if not text:
                    continue
                if text.startswith("#"):
                    m = re.match(r"#\s*([^:]+?)\s*:\s?(.*)$", text)
                    if m:
                        header[m.group(1)] = m.group(2).strip()
                    continue
                if not rows:
                    cols = header.get("columns", "").split()
                    if not cols:
                        raise DataFormatError(f"{path}: line {no} holds numbers before any '# columns:' line; a JPK "
                                              "text export names its channels in a '# columns: ...' header line "
                                              "before each segment: export the curve again from JPK Data "
                                              "Processing (or the .jpk-force file itself, which bayes_ves reads)")
                    width, first = len(cols), no
                cells = text.split()
                if len(cells) != width:
                    raise DataFormatError(f"{path}: line {no} holds {len(cells)} values but the '# columns:' line "
                                          f"before it names {width} channels ({header['columns']}): is the file "
                                          "cut or edited? Export it again")
                rows.append((no, cells))
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{path} is not {encoding} text ({exc.reason}): export it again") from None
    if rows:
        blocks.append({"header": header, "rows": rows, "line": first})
    if not blocks:
        raise DataFormatError(f"{path} is a JPK text export without data lines (only '#' header lines)")
    return blocks


def _jpk_number(header: dict, key: str) -> float | None:
    """A positive number from a JPK header key (e.g. springConstant), or None if absent."""
    text = header.get(key)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) and value > 0 else None


def _jpk_segment(path: Path, block: dict, height_name: str, k: float | None, s: float | None,
                 k_file: float | None, s_file: float | None) -> tuple[np.ndarray, np.ndarray, str]:
    """(height [m], force [N], how the force was obtained) of one segment."""
    head = block["header"]
    cols = head["columns"].split()
    units = head.get("units", "").split()
    if units and len(units) != len(cols):
        raise DataFormatError(f"{path}: the '# units:' line names {len(units)} units for {len(cols)} channels "
                              f"(line {block['line']}): export the file again")
    if not units:                   # older exports: the calibration slot says the unit
        slots = head.get("calibrationSlots", "").split()
        by_slot = {"force": "N", "distance": "m", "volts": "V", "nominal": "m", "calibrated": "m", "absolute": "m"}
        if len(slots) != len(cols) or any(slots[cols.index(c)] not in by_slot for c in (height_name, "vDeflection")):
            raise DataFormatError(f"{path}: the segment at line {block['line']} has no '# units:' (nor "
                                  "'# calibrationSlots:') line, so it is not known whether vDeflection is in N, m or "
                                  "V: export it again from JPK Data Processing (it writes the units)")
        units = [by_slot.get(sl, "?") for sl in slots]
    try:
        values = np.array([[float(c) for c in cells] for _, cells in block["rows"]], dtype=float)
    except ValueError:
        no, cells = next((no, c) for no, c in block["rows"] if not all(_is_float(x) for x in c))
        raise DataFormatError(f"{path}: line {no} is not all numbers: {' '.join(cells)[:80]!r}") from None
    out = []
    for name in (height_name, "vDeflection"):
        j = cols.index(name)
        col = values[:, j]
        bad = ~np.isfinite(col)
        if bad.any():
            no = block["rows"][int(np.argmax(bad))][0]
            raise DataFormatError(f"{path}: channel {name} has {int(bad.sum())} non-finite value(s), the first on "
                                  f"line {no}: repair or export again")
        out.append((col, units[j]))
    (h, h_unit), (d, d_unit) = out
    if h_unit.lower() not in ("m", "mm", "um", "µm", "nm"):
        raise DataFormatError(f"{path}: channel {height_name} is in {h_unit!r}, not a length: export the heights in m "
                              "(calibration slot 'nominal' or 'calibrated', not 'volts')")
    h = h * UNITS[h_unit.lower()]
    unit = d_unit.lower()
    if unit in ("n", "nn", "pn"):
        f, how = d * UNITS[unit], f"vDeflection in {d_unit}"
        for name, new, old in (("spring constant", k, k_file), ("sensitivity", s, s_file)):
            if new is not None and new != old:
                if old is None:
                    raise BadValueError(f"{path}: the deflection is already a force (in N) and the file does not give "
                                        f"the {name} it was calibrated with, so it cannot be recalibrated to "
                                        f"{new:g}: drop the {name} option (CLI --{name.replace(' ', '-')})")
                f = f * (new / old)
                how += f", rescaled by the {name} {new:g}/{old:g}"
    elif unit in ("m", "nm", "um", "µm"):
        if k is None:
            raise DataFormatError(f"{path}: the deflection is in {d_unit} and the file gives no spring constant: pass "
                                  "spring_constant=<N/m> to load_curve (CLI: --spring-constant 0.03)")
        f, how = d * UNITS[unit] * k, f"vDeflection in {d_unit} x k"
        if s is not None and s != s_file:
            if s_file is None:
                raise BadValueError(f"{path}: the deflection is in {d_unit} and the file does not give the sensitivity "
                                    f"it was calibrated with, so it cannot be recalibrated to {s:g} m/V: drop "
                                    "sensitivity (CLI --sensitivity)")
            f, how = f * (s / s_file), how + f", rescaled by the sensitivity {s:g}/{s_file:g}"
    elif unit == "v":
        missing = [w for w, v in (("spring_constant=<N/m> (CLI: --spring-constant 0.03)", k),
                                  ("sensitivity=<m/V> (CLI: --sensitivity 60nm)", s)) if v is None]
        if missing:
            raise DataFormatError(f"{path}: the deflection is in volts and the file lacks what converts it to a "
                                  f"force: pass load_curve(path, {', '.join(missing)})")
        f, how = d * s * k, "vDeflection in V x sensitivity x k"
    else:
        raise DataFormatError(f"{path}: the deflection channel vDeflection is in {d_unit!r}; expected N, m or V: "
                              "export it calibrated as force")
    return h, f, how


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_jpk_text(path: str | Path, *, spring_constant: float | None = None,
                  sensitivity: float | None = None) -> list[RawCurve]:
    """Read a JPK text export (JPK Data Processing, 'Export data to text') into raw curves.

    The file holds '#' header lines (``# springConstant: ...``, ``# sensitivity: ...``, ``# segment:
    extend``, ``# columns: height vDeflection ...``, ``# units: m N ...``), then whitespace-separated
    numbers, one block per segment.  Segments ``extend`` are the approach, ``retract`` the retract
    (without ``# segment:`` keys: the first block is the approach, the second the retract; said in the
    steps); other segments (pause, modulation) are kept aside.  Several curves (a force map's) are told
    apart by their ``# index:`` key.  The height channel is the first present of the measured heights,
    their smoothed versions, the tip position (``verticalTipPosition``, already corrected for the
    deflection) and the piezo ``height``.  The force is ``vDeflection``: in N as is, in m times the
    spring constant, in V times the sensitivity and the spring constant.

    Parameters
    ----------
    path : str or Path
    spring_constant : float, optional
        [N/m]; replaces the file's ``springConstant`` (a deflection in N is rescaled).
    sensitivity : float, optional
        [m/V]; replaces the file's ``sensitivity`` (a deflection in N or m is rescaled).

    Returns
    -------
    list of RawCurve

    Raises
    ------
    DataFormatError
        A file that is not a complete JPK text export, or lacks what converts its deflection to a force.
    BadValueError
        A calibration that cannot replace the file's.
    """
    path = Path(path)
    blocks = _jpk_blocks(path)
    curves: list[list[dict]] = []
    for block in blocks:
        index = block["header"].get("index")
        if curves and curves[-1][0]["header"].get("index") == index:
            curves[-1].append(block)
        else:
            curves.append([block])
    out = []
    for n, segs in enumerate(curves):
        names = [b["header"].get("segment", "").strip().lower() for b in segs]
        notes = []
        if not any(names):
            codes = [0, 1][: len(segs)] + [2] * max(0, len(segs) - 2)
            notes.append("the file names no segments ('# segment:' keys): the first block is taken as the approach"
                         + (", the second as the retract" if len(segs) > 1 else ""))
        else:
            codes = [_JPK_SEGMENTS.get(nm, 2) for nm in names]
        for code, label in ((0, "extend"), (1, "retract")):
            where = [i for i, c in enumerate(codes) if c == code]
            for i in where[1:]:
                codes[i] = 2
            if len(where) > 1:
                notes.append(f"{len(where)} {label} segments: the first (segmentIndex "
                             f"{segs[where[0]]['header'].get('segmentIndex', where[0])}) is used")
        others = sorted({nm or "unnamed" for nm, c in zip(names, codes, strict=True) if c == 2})
        if others:
            notes.append(f"segments not used: {', '.join(others)}")
        main = segs[codes.index(0)] if 0 in codes else segs[0]
        cols = main["header"]["columns"].split()
        if "vDeflection" not in cols:
            raise DataFormatError(f"{path}: the JPK export has no vDeflection channel (channels: {' '.join(cols)}): "
                                  "export it again with the vertical deflection")
        height = next((c for group in _JPK_HEIGHTS for c in group if c in cols), None)
        if height is None:
            raise DataFormatError(f"{path}: the JPK export has no height channel (channels: {' '.join(cols)}; "
                                  f"expected one of {', '.join(c for g in _JPK_HEIGHTS for c in g)}): export it again "
                                  "with the measured height")
        k_file = _jpk_number(main["header"], "springConstant")
        s_file = _jpk_number(main["header"], "sensitivity")
        k = spring_constant if spring_constant is not None else k_file
        s = sensitivity if sensitivity is not None else s_file
        hs, fs, seg, hows = [], [], [], {}
        for block, code in zip(segs, codes, strict=True):
            have = block["header"]["columns"].split()
            if height not in have or "vDeflection" not in have:
                if code == 2:
                    continue
                raise DataFormatError(f"{path}: segment '{block['header'].get('segment', '?')}' (line "
                                      f"{block['line']}) lacks the channel {height} or vDeflection")
            h, f, how = _jpk_segment(path, block, height, k, s, k_file, s_file)
            hs.append(h)
            fs.append(f)
            seg.append(np.full(h.size, code, dtype=int))
            hows.setdefault(code, how)
        fancy = re.findall(r'"([^"]*)"', main["header"].get("fancyNames", ""))
        label = fancy[cols.index(height)] if len(fancy) == len(cols) else height
        meta = {"format": "JPK text export", "reader": "bayes_ves' JPK text reader",
                "height channel": f"{label} ({height})", "spring constant": k, "sensitivity": s,
                "tip position": height in _JPK_TIP}
        for code, name in ((0, "approach"), (1, "retract")):
            if code in codes:
                seg_name = names[codes.index(code)] or "unnamed"
                meta[f"notes {name}"] = "; ".join([f"{name} = the '{seg_name}' segment (line "
                                                   f"{segs[codes.index(code)]['line']}); force from {hows.get(code)}",
                                                   *notes])
        for axis in ("x", "y"):                    # '----' for a single curve
            value = main["header"].get(f"{axis}Position", "")
            if _is_float(value) and math.isfinite(float(value)):
                meta[f"position {axis}"] = float(value)
        src = f"{path}" if len(curves) == 1 else f"{path}#{n}"
        out.append(RawCurve(np.concatenate(hs), np.concatenate(fs), np.concatenate(seg), meta, src))
    return out


def _close_archives() -> None:
    """Close the zip archives afmformats' JPK reader keeps open: a file object shared with forked
    batch workers corrupts their reads (BadZipFile: overlapped entries)."""
    try:
        from afmformats.formats.fmt_jpk.jpk_reader import ArchiveCache
    except ImportError:                    # another afmformats layout: nothing cached that we know of
        return
    while ArchiveCache.open_archives:
        _, arc = ArchiveCache.open_archives.popitem()
        try:
            arc.close()
        except OSError:                    # closing is best effort
            pass


def read_raw(path: str | Path, *, spring_constant: float | None = None,
             sensitivity: float | None = None) -> list[RawCurve]:
    """Read every force-distance curve of an instrument file (no preprocessing)."""
    af = _afmformats()
    path = Path(path)
    for name, value, cli in (("spring_constant", spring_constant, "--spring-constant 0.03"),
                             ("sensitivity", sensitivity, "--sensitivity 60nm")):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise BadValueError(f"{name}={value!r} must be a number > 0 (CLI {cli}); it replaces the "
                                "file's calibration")
    if not path.exists():
        raise DataFormatError(f"{path} does not exist")
    if path.stat().st_size == 0:
        raise DataFormatError(f"{path} is empty")
    if is_jpk_text(path):
        return read_jpk_text(path, spring_constant=spring_constant, sensitivity=sensitivity)
    override = {}
    if spring_constant is not None:
        override["spring constant"] = float(spring_constant)
    if sensitivity is not None:
        override["sensitivity"] = float(sensitivity)
    try:
        with _quiet():
            try:
                data = af.load_data(path, meta_override=override, modality="force-distance")
                # inside the try: the channels are read lazily, and a corrupt zip member
                # (zipfile.BadZipFile, zlib.error) surfaces only here
                out = _raw_curves(path, data)
            finally:
                _close_archives()
    except af.errors.MissingMetaDataError as exc:
        keys = exc.meta_keys if isinstance(exc.meta_keys, (list, tuple)) else ["spring constant", "sensitivity"]
        keys = [k for k in keys if not (k == "spring constant" and spring_constant is not None)
                and not (k == "sensitivity" and sensitivity is not None)] or list(keys)
        hint = []
        if "spring constant" in keys:
            hint.append("spring_constant=<N/m> (CLI: --spring-constant 0.03)")
        if "sensitivity" in keys:
            hint.append("sensitivity=<m/V> (CLI: --sensitivity 60nm)")
        raise DataFormatError(f"{path.name} lacks {' and '.join(keys)}: pass load_curve(path, "
                         f"{', '.join(hint)})") from None
    except af.errors.FileFormatNotSupportedError:
        if path.suffix in af.supported_extensions:
            raise DataFormatError(f"{path.name} could not be read: no afmformats reader recognises its content "
                             f"(corrupt, or not the format its suffix {path.suffix!r} says)") from None
        raise DataFormatError(f"{path.name}: not a format afmformats reads; supported suffixes: "
                         f"{', '.join(sorted(af.supported_extensions))}") from None
    except af.errors.AFMFileFormatError as exc:       # broken or invalid files (BaseException subclasses)
        raise DataFormatError(f"{path.name} could not be read ({type(exc).__name__}: {exc})") from None
    except (KeyboardInterrupt, SystemExit, DataFormatError):
        raise
    except NotImplementedError as exc:               # afmformats cannot override this format's calibration
        given = [f for f, v in (("--spring-constant", spring_constant), ("--sensitivity", sensitivity))
                 if v is not None]
        raise BadValueError(f"{path.name}: afmformats cannot replace the calibration of this format ({exc}); "
                            f"drop {' / '.join(given) or 'the override'} (the file's own calibration is used)") \
            from None
    except BaseException as exc:                     # zip, h5py, parsing errors of corrupt files
        kind = type(exc).__name__ if type(exc).__name__ != "error" else f"{type(exc).__module__}.error"
        raise DataFormatError(f"{path.name} could not be read: it looks corrupt ({kind}: {exc}); check the file "
                              "(e.g. copy it again from the instrument)") from None
    if not out:
        raise DataFormatError(f"{path.name} holds no force-distance curves")
    return out


def load_afm(path: str | Path, *, spring_constant: float | None = None, sensitivity: float | None = None,
             segment: str = "approach", index: int | None = None, settings: Preprocessing | None = None,
             **metadata) -> ForceCurve | list[ForceCurve]:
    """Load and preprocess curves from an instrument file.

    Parameters
    ----------
    path : str or Path
    spring_constant : float, optional
        Cantilever spring constant [N/m], overriding (or supplying) the file's.
    sensitivity : float, optional
        Deflection sensitivity [m/V], overriding (or supplying) the file's.
    segment : {"approach", "retract"}
    index : int, optional
        Which curve of a force map (default: all, returned as a list).
    settings : Preprocessing, optional
        Preprocessing options (see :mod:`bayes_ves.curves.preprocess`).
    **metadata
        Passed to every :class:`ForceCurve` (e.g. radius, radius_sd, indenter).

    Returns
    -------
    ForceCurve, or a list of them (with ``position``) for a file holding several.
    """
    raws = read_raw(path, spring_constant=spring_constant, sensitivity=sensitivity)
    if index is not None:
        if not 0 <= index < len(raws):
            raise BadValueError(f"index={index} (CLI --index) but {Path(path).name} holds {len(raws)} "
                                f"curve(s): use 0 to {len(raws) - 1}")
        raws = [raws[index]]
    curves = []
    for raw in raws:
        h, f = raw.select(segment)
        k = raw.metadata.get("spring constant")
        reader = raw.metadata.get("reader", "afmformats")
        step = (f"read {raw.source} with {reader} ({raw.metadata.get('format', 'unknown format')}); "
                f"{segment} segment, {h.size} points; k = {k} N/m, sensitivity = "
                f"{raw.metadata.get('sensitivity')} m/V; height channel '{raw.metadata['height channel']}'")
        notes = raw.metadata.get(f"notes {segment}") or raw.metadata.get("notes")
        if notes:
            step += f"; {notes}"
        use = settings
        if raw.metadata.get("tip position"):      # the channel is already height - deflection
            use = replace(settings or Preprocessing(), tip_correction=False)
            step += ("; that channel is the tip position (the instrument software subtracted the deflection): "
                     "no further deflection correction")
        curves.append(preprocess(h, f, spring_constant=k, settings=use, source=raw.source, steps=(step,),
                                 position=raw.position, extra={"afm_metadata": raw.metadata}, **metadata))
    return curves[0] if len(raws) == 1 else curves
