"""Load force curves from any supported file: text/CSV or instrument files.

One entry point over :mod:`bayes_ves.curves` (text) and :mod:`bayes_ves.curves.afm`
(instrument files through afmformats).
"""

from __future__ import annotations

from pathlib import Path

from bayes_ves.curves import afm
from bayes_ves.curves.text import TEXT_SUFFIXES, load_text
from bayes_ves.errors import BadValueError, DataFormatError

__all__ = ["check_input", "is_curve_suffix", "is_text_file", "load_curve"]


def is_text_file(path: str | Path) -> bool:
    """True for a text/CSV table of depth and force (not an instrument's text export, e.g. JPK's)."""
    path = Path(path)
    return path.suffix.lower() in TEXT_SUFFIXES and not afm.is_afm_text(path)


def is_curve_suffix(path: str | Path) -> bool:
    """Does ``path``'s suffix name a curve format that :func:`load_curve` reads (text or instrument)?"""
    suffix = Path(path).suffix.lower()
    return suffix in afm.AFM_SUFFIXES or suffix in TEXT_SUFFIXES


def check_input(path: str | Path) -> Path:
    """``path`` as a Path if it names a file of a kind :func:`load_curve` reads.

    Raises
    ------
    DataFormatError
        It does not exist, is a folder, or its suffix is none of the text or instrument formats (naming them).
    """
    path = Path(path)
    if not path.exists():
        raise DataFormatError(f"{path} does not exist")
    if path.is_dir():
        raise DataFormatError(f"{path} is a folder, not a file: give the curve files in it (e.g. {path}/*.csv)")
    suffix = path.suffix.lower()
    if not is_curve_suffix(path):
        raise DataFormatError(f"{path}: unsupported file type {suffix!r}; expected text/CSV or one of "
                              f"{sorted(afm.AFM_SUFFIXES)}" + (" (a .nc file is a fit result: bayes-ves compare, "
                                                               "pool or report read it)" if suffix == ".nc" else ""))
    return path


def load_curve(path: str | Path, **kwargs):
    """Load force curve(s) from a file.

    Text/CSV tables of depth and force (see :func:`load_text`), JPK text exports
    (``.txt`` from JPK Data Processing's 'Export data to text', read by
    :func:`bayes_ves.curves.afm.read_jpk_text`), or any format afmformats reads (JPK
    ``.jpk-force``/``.jpk-force-map``/``.jpk-qi-data``, Asylum ``.ibw``, NT-MDT
    text, AFM Workshop CSV, ``.tab``, ``.h5``); instrument files are
    preprocessed by :func:`bayes_ves.curves.afm.load_afm` (keywords: spring_constant,
    sensitivity, segment, index, settings).

    Returns
    -------
    ForceCurve, or a list of ForceCurve for a force map.
    """
    path = check_input(path)
    suffix = path.suffix.lower()
    if suffix in TEXT_SUFFIXES and not afm.is_afm_text(path):
        return load_text(path, **kwargs)
    units = {k: kwargs.pop(k) for k in ("depth_unit", "force_unit") if kwargs.get(k) is not None}
    try:
        curves = afm.load_afm(path, **kwargs)
    except DataFormatError as exc:
        table = _as_table(path, kwargs) if suffix in TEXT_SUFFIXES else None
        if table is None:
            raise
        try:
            return load_text(path, **table, **units)
        except ValueError:
            raise exc from None
    if units:
        raise BadValueError(f"{path} is an instrument export (read by afmformats), which carries its own units: "
                            f"drop {', '.join('--' + k.replace('_', '-') for k in units)}")
    return curves


def _as_table(path: Path, kwargs: dict) -> dict | None:
    """load_text keywords for a text file that looked like an AFM export but no afmformats reader took.

    Only when no instrument-only option was given (a tab-separated two-column table with
    decimal commas looks like an NT-MDT export); None otherwise.
    """
    settings = kwargs.get("settings")
    instrument = any(kwargs.get(k) is not None for k in ("spring_constant", "sensitivity", "index"))
    if instrument or kwargs.get("segment", "approach") != "approach" or (settings and not settings.tip_correction):
        return None
    table = {k: v for k, v in kwargs.items() if k not in ("spring_constant", "sensitivity", "index", "segment",
                                                          "settings")}
    if settings is not None:
        table.update({k: v for k, v in (("max_force", settings.max_force), ("max_depth", settings.max_depth),
                                        ("n_points", settings.n_points)) if v is not None})
    return table
