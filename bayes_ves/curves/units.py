"""Quantities with units from the command line and from file headers: ``11.4um``, ``20 pN``, ``0.76mN/m``
or a plain number (already SI)."""

from __future__ import annotations

import re

from bayes_ves.errors import BadValueError

__all__ = ['parse_length', 'parse_quantity']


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
        raise BadValueError(f"{name}={text!r} is not a {kind}; write e.g. {example}")
    value, unit = float(m.group(1)), m.group(2).lower()
    if unit in ("", si.lower()):
        return value
    if unit not in units:
        raise BadValueError(f"{name}={text!r}: unknown {kind} unit {m.group(2)!r}; use one of {sorted(units)}")
    return value * units[unit]


def parse_length(text: str | float, *, name: str = "length") -> float:
    """A length in metres from ``11.4um``, ``250 nm``, ``1.1e-5`` (metres) and the like."""
    return parse_quantity(text, "length", name=name)
