"""Instrument files through afmformats: JPK, Asylum (.ibw), NT-MDT text, AFM Workshop
CSV, afmformats' .tab and .h5.

:func:`load_afm` reads a file (a single curve or a force map), selects the
approach (or retract) segment and runs :func:`bayes_ves.preprocess.preprocess`.
afmformats' own exceptions derive from ``BaseException`` (an ``except
Exception`` does not catch them); they are caught here by name and re-raised
as ``ValueError`` saying what to do.
"""

from __future__ import annotations

import contextlib
import logging
import re
from pathlib import Path

import numpy as np

from .data import ForceCurve
from .errors import BadValueError, DataFormatError
from .preprocess import Preprocessing, preprocess

__all__ = ["AFM_SUFFIXES", "RawCurve", "is_afm_text", "load_afm", "read_raw"]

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
    """afmformats logs a full traceback for every loader failure; we raise our own error."""
    logger = logging.getLogger("afmformats")
    old = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(old)


def is_afm_text(path: Path) -> bool:
    """Does a .csv/.txt file look like an AFM export rather than a two-column table?

    AFM Workshop CSVs start with "Force-Distance Curve"; NT-MDT Nova exports are
    tab-separated numbers with decimal commas.
    """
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
            have = sorted({"approach" if s == 0 else "retract" for s in np.unique(self.segment)})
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
        Preprocessing options (see :mod:`bayes_ves.preprocess`).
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
        step = (f"read {raw.source} with afmformats ({raw.metadata.get('format', 'unknown format')}); "
                f"{segment} segment, {h.size} points; k = {k} N/m, sensitivity = "
                f"{raw.metadata.get('sensitivity')} m/V; height channel '{raw.metadata['height channel']}'")
        curves.append(preprocess(h, f, spring_constant=k, settings=settings, source=raw.source, steps=(step,),
                                 position=raw.position, extra={"afm_metadata": raw.metadata}, **metadata))
    return curves[0] if len(raws) == 1 else curves
