"""Load force curves from any supported file: text/CSV or instrument files.

One entry point over :mod:`bayes_ves.data` (text) and :mod:`bayes_ves.afm`
(instrument files through afmformats).
"""

from __future__ import annotations

from pathlib import Path

from . import afm
from .data import TEXT_SUFFIXES, load_text

__all__ = ["is_text_file", "load_curve"]


def is_text_file(path: str | Path) -> bool:
    """True for a two-column text/CSV file (not an instrument's text export)."""
    path = Path(path)
    return path.suffix.lower() in TEXT_SUFFIXES and not afm.is_afm_text(path)


def load_curve(path: str | Path, **kwargs):
    """Load force curve(s) from a file.

    Two-column text/CSV (see :func:`load_text`), or any format afmformats reads
    (JPK ``.jpk-force``/``.jpk-force-map``/``.jpk-qi-data``, Asylum ``.ibw``,
    NT-MDT text, AFM Workshop CSV, ``.tab``, ``.h5``), preprocessed by
    :func:`bayes_ves.afm.load_afm` (keywords: spring_constant, sensitivity,
    segment, index, settings).

    Returns
    -------
    ForceCurve, or a list of ForceCurve for a force map.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path} does not exist")
    suffix = path.suffix.lower()
    if suffix in TEXT_SUFFIXES and not afm.is_afm_text(path):
        return load_text(path, **kwargs)
    if suffix not in afm.AFM_SUFFIXES and suffix not in TEXT_SUFFIXES:
        raise ValueError(f"{path}: unsupported file type {suffix!r}; expected text/CSV or one of "
                         f"{sorted(afm.AFM_SUFFIXES)}")
    return afm.load_afm(path, **kwargs)
