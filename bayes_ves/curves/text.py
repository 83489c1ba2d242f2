"""Plain-text force curves: reading (``load_text``: columns by name and unit, encodings, decimal
commas, instrument text exports) and writing (``save_text``, with the curve's metadata in a header).
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from bayes_ves.curves.binning import _warn, reduce_points
from bayes_ves.curves.curve import (
    _META_PREFIX,
    MIN_POINTS,
    UNITS,
    ForceCurve,
    crop_limits,
    repeated_points,
    unit_guess,
)
from bayes_ves.errors import BadValueError
from bayes_ves.fileio import atomic_write
from bayes_ves.physics.indenters import indenter_from_dict, indenter_to_dict

__all__ = ['TEXT_SUFFIXES', 'load_text', 'save_text']


_LENGTH_UNITS = {"m", "mm", "um", "µm", "μm", "micron", "nm", "pm"}


_FORCE_UNITS = {"n", "mn", "un", "µn", "μn", "nn", "pn"}


_TIME_UNITS = {"s", "ms", "us", "µs", "μs", "ns", "min", "h"}


_TIME_NAMES = {"time", "t", "zeit", "timestamp", "seconds", "sec"}


#: Units recognised in a header but not a length or force (a column in them is refused).
_OTHER_UNITS = _TIME_UNITS | {"v", "mv", "a", "na", "ua", "µa", "hz", "khz", "inch", "in", "ft", "mil", "lbf", "lb",
                              "kgf", "dyn", "ozf"}


_LENGTH_NAMES = "m, mm, um (µm), nm, pm"


_FORCE_NAMES = "N, mN, uN (µN), nN, pN"


_DECIMAL_COMMA = re.compile(r"^[-+]?\d*,\d+(?:[eE][-+]?\d+)?$")


_NUMBER = re.compile(r"^[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|^[-+]?(?:nan|inf|infinity)$", re.IGNORECASE)


def _detect_encoding(path: Path) -> tuple[str, str | None]:
    """The text encoding of a file from its first bytes: (codec, note or None).

    UTF-8 (with or without BOM) and UTF-16 (with BOM, or ASCII text with every other
    byte zero) are read; other bytes that are not UTF-8 are read as Latin-1 (noted);
    binary content is refused.
    """
    from bayes_ves.errors import DataFormatError

    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
    except IsADirectoryError:
        raise DataFormatError(f"{path} is a folder, not a file: give the curve files in it "
                              f"(e.g. {path}/*.csv)") from None
    except OSError as exc:
        raise DataFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not head:
        raise DataFormatError(f"{path} is empty (0 bytes): expected two columns, depth and force")
    if head.startswith(b"\xef\xbb\xbf"):
        return "utf-8-sig", None
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return "utf-16", "read as UTF-16 (byte-order mark)"
    if b"\x00" in head:
        even, odd = head[0::2], head[1::2]
        if odd.count(0) > 0.9 * len(odd) and 0 not in even[:-1]:
            return "utf-16-le", "read as UTF-16 little-endian (no byte-order mark)"
        if even.count(0) > 0.9 * len(even) and 0 not in odd[:-1]:
            return "utf-16-be", "read as UTF-16 big-endian (no byte-order mark)"
        raise DataFormatError(f"{path} is a binary file, not text: expected a text/CSV file with two columns, "
                              "depth and force (instrument files keep their own suffix, e.g. .jpk-force)")
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:          # not just a character cut at the end of the sample
            return "latin-1", "read as Latin-1 (the file is not UTF-8)"
    return "utf-8", None


def _blank(line: str) -> bool:
    """A line holding no data: empty, whitespace, or only delimiters (a spreadsheet's empty row ``,,``).

    Such lines are skipped wherever they are (typically a trailing blank line, a line of spaces or
    tabs, or ``;;`` rows at the end of a spreadsheet export): they hold no values to lose.
    """
    return not line.strip(" \t\r\n\f\v,;\ufeff")


def _scan(path: Path, encoding: str, want: int = 6) -> tuple[dict, list[tuple[int, str]]]:
    """One pass over the file: the metadata line and the first ``want`` data lines (with line numbers)."""
    from bayes_ves.errors import DataFormatError

    meta, sample = {}, []
    try:
        with open(path, encoding=encoding, newline=None) as fh:
            for no, ln in enumerate(fh, start=1):
                if ln.startswith(_META_PREFIX):
                    try:
                        meta = json.loads(ln[len(_META_PREFIX):])
                    except json.JSONDecodeError:
                        raise DataFormatError(f"{path}: unreadable metadata line {no}: {ln[:80]!r}") from None
                elif len(sample) < want and not _blank(ln) and not ln.lstrip().startswith("#"):
                    sample.append((no, ln.rstrip("\r\n")))
                elif len(sample) >= want and not ln.startswith("#"):
                    break                       # metadata is written at the top
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{path} is not {encoding} text ({exc.reason} at byte {exc.start}): save it as "
                              "UTF-8") from None
    if not sample:
        raise DataFormatError(f"{path} holds no data lines (only comments or blank lines): expected two "
                              "columns, depth and force")
    return meta, sample


def _sniff(lines: list[str]) -> str | None:
    """The column delimiter: ';', tab or ',' if every sample line has it equally often; else whitespace.

    Lines of whitespace-separated numbers with decimal commas (``1,5 2,3``) are whitespace-separated.
    """
    body = lines[1:] or lines
    if all(len(ln.split()) >= 2 and all(_DECIMAL_COMMA.match(c) or _NUMBER.match(c) for c in ln.split())
           for ln in body) and any("," in ln for ln in body):
        return None
    for d in (";", "\t", ","):
        counts = {_split_csv(ln, d, count_only=True) for ln in lines}
        if len(counts) == 1 and counts.pop() >= 1:
            return d
    return None


def _split_csv(line: str, delim: str | None, count_only: bool = False):
    if delim is None:
        cells = line.split()
    else:
        cells = next(csv.reader([line], delimiter=delim, skipinitialspace=True), [])
        if len(cells) > 1 and not cells[-1].strip():
            cells = cells[:-1]              # a delimiter at the end of the line
    return len(cells) - 1 if count_only else [c.strip() for c in cells]


def _is_number(cell: str, decimal_comma: bool) -> bool:
    return bool(_NUMBER.match(cell.replace(",", ".") if decimal_comma else cell))


def _header_parts(cell: str) -> tuple[str, str | None, bool]:
    """(name, unit or None, unit was bracketed) of a column name like 'depth [um]', 'force (nN)', 'depth_nm'."""
    groups = list(re.finditer(r"[\[(]\s*([^\])]*?)\s*[\])]", cell))
    if groups:      # 'Height (measured) [um]': the last bracket if it is a unit, else the first
        m = groups[-1] if groups[-1].group(1).lower() in UNITS.keys() | _OTHER_UNITS else groups[0]
        return cell[: m.start()].strip().lower(), m.group(1), True
    m = re.search(r"[_ ]([a-zA-Zµμ]+)\s*$", cell)
    if m and m.group(1).lower() in UNITS.keys() | _OTHER_UNITS:
        return cell[: m.start()].strip().lower(), m.group(1), False
    return cell.strip().lower(), None, False


#: Column names (normalised: lower case, words split at camelCase, '_', '-', punctuation) that a header
#: may use, in order of preference within each role.  "depth": positive into the sample, used as is;
#: "position": the tip position (e.g. JPK's 'Tip-Sample Separation', 'Vertical Tip Position'),
#: decreasing into the sample, turned into a depth by :func:`bayes_ves.curves.preprocess.preprocess`.
_ROLE_NAMES = {
    "depth": ("depth", "indentation", "indentation depth", "indent", "ind"),
    "position": ("tip sample separation", "separation", "sep", "vertical tip position", "tip position"),
    "force": ("force", "f", "vertical force"),
    "deflection": ("vertical deflection", "v deflection", "vdeflection", "deflection", "defl"),
}


_HEIGHT_WORDS = {"height", "z", "zsnsr", "piezo", "lvdt"}


def _role(cell: str) -> tuple[str | None, int, str | None]:
    """(role, preference rank, unit) of a header cell; role None for names not known."""
    raw = cell.strip().lstrip("\ufeff")
    _, unit, _ = _header_parts(raw)
    groups = list(re.finditer(r"\s*[\[(]\s*([^\])]*?)\s*[\])]\s*", raw))
    if groups and unit is not None and groups[-1].group(1) == unit:
        raw = raw[: groups[-1].start()]
    elif unit is not None and not groups:
        raw = re.sub(r"[_ ][a-zA-Zµμ]+\s*$", "", raw)
    name = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", raw)
    name = " ".join(re.sub(r"[\W_]+", " ", name.lower()).split())
    for role, names in _ROLE_NAMES.items():
        if name in names:
            return role, names.index(name), unit
    words = set(name.split())
    if name in _TIME_NAMES or words & {"time", "timestamp"} or (unit or "").lower() in _TIME_UNITS:
        return "time", 0, unit
    if words & _HEIGHT_WORDS or name.replace(" ", "") in {"zsensor", "zsense", "zextension"}:
        return "height", 0, unit
    return None, 0, unit


def _choose_columns(path: Path, header: list[str] | None, width: int,
                    columns: tuple[int, int] | None) -> tuple[tuple[int, int], str, str | None, bool]:
    """Which columns hold the depth (or tip position) and the force.

    Returns ((depth column, force column), kind "depth" or "position", a note saying the choice
    (None when a two-column file holds them in order), whether the header named them).
    """
    from bayes_ves.errors import DataFormatError

    roles = [_role(c) for c in header] if header is not None else None
    named = (lambda k: f" {header[k]!r}") if header is not None else (lambda k: "")
    if columns is not None:
        cols = tuple(columns) if isinstance(columns, tuple | list) else ()
        if (len(cols) != 2 or not all(isinstance(c, int | np.integer) and 0 <= c < width for c in cols)
                or cols[0] == cols[1]):
            raise BadValueError(f"columns={columns!r}: expected two different column indices (depth, force), "
                                f"counting from 0, below {width} (the columns of {path.name})")
        cols = (int(cols[0]), int(cols[1]))
        kind = "position" if roles is not None and roles[cols[0]][0] == "position" else "depth"
        return cols, kind, (f"depth from column {cols[0] + 1}{named(cols[0])}, force from column {cols[1] + 1}"
                            f"{named(cols[1])} (given: columns={cols})"), False
    if header is None:
        note = None
        if width > 2:
            note = (f"no header names the columns: depth and force taken from columns 1 and 2 of {width} (name them "
                    "in a header line, e.g. 'depth [um],force [nN]', or pass load_text(path, columns=(i, j)))")
            _warn(f"{path.name}: {note}")
        return (0, 1), "depth", note, False
    fix = ("name the columns in the header (e.g. 'depth [um]' and 'force [nN]'), or pass "
           "load_text(path, columns=(depth index, force index)), counting from 0")

    def pick(label: str, levels: tuple[str, ...]) -> tuple[int | None, list[int]]:
        cands = sorted((levels.index(r), rank, k) for k, (r, rank, unit) in enumerate(roles) if r in levels
                       and (r != "deflection" or (unit or "").lower() in _FORCE_UNITS))
        if not cands:
            return None, []
        if len(cands) > 1 and cands[0][:2] == cands[1][:2]:
            both = " and ".join(f"{k + 1} {header[k]!r}" for _, _, k in cands[:2])
            raise DataFormatError(f"{path}: columns {both} both name the {label}; bayes_ves will not guess which "
                                  f"one to use: delete or rename the other column, or pass load_text(path, "
                                  f"columns=(depth index, force index)), counting from 0")
        return cands[0][2], [k for _, _, k in cands[1:]]

    i_depth, alt_depth = pick("depth", ("depth", "position"))
    i_force, alt_force = pick("force", ("force", "deflection"))
    if i_depth is None or i_force is None:
        have = i_force if i_depth is None else i_depth
        resolved = False
        if width == 2:
            other = None if have is None else 1 - have
            want = _LENGTH_UNITS if i_depth is None else _FORCE_UNITS
            if other is not None and roles[other][0] is None and (roles[other][2] or "").lower() in want:
                i_depth, i_force = (other, have) if i_depth is None else (have, other)     # named by its unit
                resolved = True
            elif not any(r in ("height", "deflection") for r, _, _ in roles):
                return (0, 1), "depth", None, False       # two columns, in order: checked by _column_scale
        if not resolved:
            hints = []
            for k, (r, _, unit) in enumerate(roles):
                if r == "height":
                    hints.append(f"column {k + 1} {header[k]!r} is a height (piezo or sensor), not the depth: "
                                 "the depth needs the deflection correction and a contact point - export the "
                                 "indentation or the tip-sample separation, or load the instrument's own file "
                                 "with bayes_ves.load_curve (CLI: bayes-ves fit FILE)")
                elif r == "deflection" and i_force is None:
                    hints.append(f"column {k + 1} {header[k]!r} is the cantilever deflection in "
                                 f"{unit or 'unknown units'}, not a force: export it in N (calibrated as force), "
                                 "or multiply by the spring constant and name the column 'force [N]'")
            missing = " and ".join(x for x, i in (("depth", i_depth), ("force", i_force)) if i is None)
            raise DataFormatError(
                f"{path}: no column of the header {header} is named as the {missing}; expected names such as "
                "'depth', 'indentation' (positive into the sample), 'separation', 'tip position' (the tip "
                "position) and 'force', 'vertical deflection [N]', each with its unit, e.g. 'depth [um]', "
                f"'force [nN]'" + "".join(f"; {h}" for h in hints) + f". Fix: {fix}")
    if width == 2 and (i_depth, i_force) == (0, 1) and roles[0][0] == "depth":
        return (0, 1), "depth", None, True
    unused = [f"{header[k]!r}" for k in range(width) if k not in (i_depth, i_force)]
    note = (f"depth from column {i_depth + 1} {header[i_depth]!r}, force from column {i_force + 1} "
            f"{header[i_force]!r} (found by the header" + (f"; not used: {', '.join(unused)}" if unused else "") + ")")
    passed = [(label, alts) for label, alts in (("depth", alt_depth), ("force", alt_force)) if alts]
    if passed:
        said = "; ".join(f"{', '.join(f'column {k + 1} {header[k]!r}' for k in alts)} could also be the {label}"
                         for label, alts in passed)
        note += (f"; {said}: the first of each in the order {', '.join(_ROLE_NAMES['depth'] + _ROLE_NAMES['position'])}"
                 f" / {', '.join(_ROLE_NAMES['force'] + _ROLE_NAMES['deflection'])} is used; pass load_text(path, "
                 "columns=(i, j)) to choose another")
        _warn(f"{path.name}: {note}")
    return (i_depth, i_force), roles[i_depth][0] if roles[i_depth][0] == "position" else "depth", note, True


def _column_scale(path: Path, label: str, position: int, cell: str | None, flag: str | None,
                  by_header: bool = False) -> tuple[float, str]:
    """SI scale of the depth or force column from its header cell and the unit flag; (scale, note).

    ``by_header``: the column was chosen by its name (else by its position: depth first, then force).
    """
    from bayes_ves.errors import DataFormatError

    kind, allowed, names, si = (("length", _LENGTH_UNITS, _LENGTH_NAMES, "m") if label == "depth"
                                else ("force", _FORCE_UNITS, _FORCE_NAMES, "N"))
    if by_header:
        expect = f"column {position + 1} was chosen as the {label} by its name, so it must be a {kind} (in {names})"
    else:
        expect = (f"column {position + 1} must be the {label} (a {kind}, in {names}); the file needs depth first, "
                  "then force")
    flag_scale = None
    if flag is not None:
        if flag.lower() not in allowed:
            raise BadValueError(f"{label}_unit={flag!r} (CLI --{label}-unit) is not a {kind} unit; use one of "
                                f"{names}")
        flag_scale = UNITS[flag.lower()]
    if cell is None:
        if flag_scale is not None:
            return flag_scale, f"{label} in {flag} (given)"
        return 1.0, f"{label} in {si} (assumed: no unit in the header)"
    name, unit, _ = _header_parts(cell)
    low = unit.lower() if unit else None
    if name in _TIME_NAMES or low in _TIME_UNITS:
        raise DataFormatError(f"{path}: column {position + 1} {cell!r} is a time, not a {label}: {expect}. "
                              f"Convert time to {label} first (bayes_ves cannot)")
    if low is not None and low not in allowed:
        other = "length" if low in _LENGTH_UNITS else "force" if low in _FORCE_UNITS else None
        if other is not None:
            raise DataFormatError(f"{path}: column {position + 1} {cell!r} has the {other} unit {unit!r}, but "
                                  f"{expect}; are the columns swapped? Reorder them")
        known = "; ".join((f"lengths {_LENGTH_NAMES}", f"forces {_FORCE_NAMES}"))
        raise DataFormatError(f"{path}: unknown unit {unit!r} in the header {cell!r} (column {position + 1}); "
                              f"known units: {known}. Convert the column to one of them and name it in the "
                              f"header, e.g. '{label} [{'um' if label == 'depth' else 'nN'}]'")
    if low is None and flag_scale is None and name in ("force", "f") and label == "depth":
        raise DataFormatError(f"{path}: column 1 is named {cell!r}, but {expect}; are the columns swapped?")
    if low is None:
        if flag_scale is not None:
            return flag_scale, f"{label} in {flag} (given)"
        return 1.0, f"{label} in {si} (assumed: no unit in the header {cell!r})"
    scale = UNITS[low]
    if flag_scale is not None and flag_scale != scale:
        raise DataFormatError(f"{path}: {label}_unit={flag!r} (CLI --{label}-unit {flag}) contradicts the unit "
                              f"{unit!r} in the header {cell!r}: drop --{label}-unit (the header's unit is then "
                              "used) or correct the header")
    agree = f", as given by --{label}-unit" if flag_scale is not None else ""
    return scale, f"{label} unit from header {cell!r}{agree}"


def _bad_line(path: Path, encoding: str, delim: str | None, columns, decimal_comma: bool,
              start: int, width: int) -> tuple[int, str, str]:
    """The first data line from line ``start`` on that does not hold ``width`` cells, numbers in ``columns``.

    Returns (line number, line, what is wrong); (-1, "", "") if there is none.
    """
    with open(path, encoding=encoding) as fh:
        for no, ln in enumerate(fh, start=1):
            if no < start or _blank(ln) or ln.lstrip().startswith("#"):
                continue
            line = ln.rstrip("\r\n")
            cells = _split_csv(line, delim)
            if len(cells) != width:
                return no, line, f"has {len(cells)} column(s), the lines before {width}"
            if not all(_is_number(cells[c], decimal_comma) for c in columns):
                return no, line, "is not two numbers (depth, force)"
    return -1, "", ""


def _data_line(path: Path, encoding: str, start: int, row: int) -> int:
    """The file line number of data row ``row`` (0-based) counted from line ``start``."""
    k = -1
    with open(path, encoding=encoding) as fh:
        for no, ln in enumerate(fh, start=1):
            if no >= start and not _blank(ln) and not ln.lstrip().startswith("#"):
                k += 1
                if k == row:
                    return no
    return -1


def _lines(path: Path, encoding: str):
    """The file's lines, a line without data (:func:`_blank`) given as an empty one (which numpy skips)."""
    with open(path, encoding=encoding, newline=None) as fh:
        for ln in fh:
            yield "\n" if _blank(ln) else ln


def _read_numbers(path: Path, encoding: str, delim: str | None, columns, decimal_comma: bool,
                  start: int, width: int, trailing: bool) -> np.ndarray:
    """The two wanted columns of every data line from line ``start`` on, as an (N, 2) float array.

    Every line must hold ``width`` cells (``trailing``: plus an empty one after a final delimiter):
    a line with more or fewer is refused, never read in part.  Lines without data (empty, whitespace,
    only delimiters) are skipped.  Other columns may hold text (e.g. a segment name): only the wanted
    columns must be numbers.
    """
    from bayes_ves.errors import DataFormatError

    kw = {"delimiter": delim, "comments": "#", "usecols": tuple(range(width)) if trailing else None, "ndmin": 2,
          "skiprows": start - 1, "dtype": float}
    if delim is not None:
        kw["quotechar"] = '"'
    if decimal_comma:
        kw["converters"] = lambda s: float(s.replace(",", "."))
    try:
        try:
            return np.loadtxt(_lines(path, encoding), **kw)[:, list(columns)]
        except (ValueError, IndexError) as exc:
            no, ln, what = _bad_line(path, encoding, delim, columns, decimal_comma, start, width)
            if no >= 0:
                hint = ("; it has decimal commas: use decimal points, or ';' between the columns"
                        if re.search(r"\d,\d", ln) and not decimal_comma and "numbers" in what else "")
                raise DataFormatError(f"{path}: line {no} {what}: {ln[:80]!r}{hint}") from None
            # every line has ``width`` cells and numbers where wanted: another column holds text
            kw["usecols"] = tuple(columns)
            try:
                return np.loadtxt(_lines(path, encoding), **kw)
            except (ValueError, IndexError):
                raise DataFormatError(f"{path}: cannot read columns {columns[0] + 1} and {columns[1] + 1} as "
                                      f"numbers ({' '.join(str(exc).split())[:120]})") from None
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{path} is not {encoding} text ({exc.reason}): save it as UTF-8") from None


def _check_scale(path: Path, data: np.ndarray, notes: list[str], flags: tuple) -> None:
    """Refuse values that cannot be a vesicle indentation in the units used, with advice for this file."""
    from bayes_ves.errors import DataFormatError

    checks = (("depth", float(np.max(np.abs(data[:, 0]))), 1e-3, 1e-8, "m", "depth [um]", "um", flags[0]),
              ("force", float(np.max(np.abs(data[:, 1]))), 1e-3, 1e-14, "N", "force [nN]", "nN", flags[1]))
    for (label, top, hi, lo, si, example, unit, flag), note in zip(checks, notes, strict=True):
        if not math.isfinite(top) or lo <= top <= hi:
            continue
        if top > hi:
            guess, unit = unit_guess(label, top)
            example = f"{label} [{unit}]"
            as_si = "metres" if si == "m" else "newtons"
            what = f"{label}s reach {top:.4g} {si}: these look like {guess} passed as {as_si}"
        else:
            what = f"{label}s reach only {top:.3g} {si}, too small for a vesicle indentation"
        if "header" in note and "assumed" not in note:
            fix = f"the header's unit ({note.split('header ')[1]}) looks wrong: correct it, e.g. {example!r}"
        elif "given" in note:
            fix = f"--{label}-unit {flag} looks wrong for these numbers: check it"
        else:
            fix = (f"the header gives no unit, so {si} was assumed: name the unit in the header, e.g. {example!r}, "
                   f"or pass {label}_unit={unit!r} (CLI --{label}-unit {unit})")
        raise DataFormatError(f"{path}: {what}; {fix}")


def _deduplicate(path: Path, data: np.ndarray) -> tuple[np.ndarray, str | None]:
    """Remove a whole-file repetition and consecutive identical rows (recorded and warned)."""
    from bayes_ves.errors import DataFormatError

    n = data.shape[0]
    note = []
    for k in range(2, 11):
        if n % k == 0 and n // k >= 2 and np.array_equal(data, np.tile(data[: n // k], (k, 1))):
            note.append(f"the rows repeat {k} times (a file concatenated {k} times?): kept one copy, "
                        f"{n // k} of {n} rows")
            data = data[: n // k]
            break
    same = np.all(data[1:] == data[:-1], axis=1)
    if same.any():
        note.append(f"removed {int(same.sum())} rows identical to the row before (duplicated depth and force)")
        data = data[np.r_[True, ~same]]
    if data.shape[0] > 10:
        dup = repeated_points(data[:, 0], data[:, 1])
        if dup:
            raise DataFormatError(f"{path}: {dup} rows repeat earlier (depth, force) pairs exactly: is it "
                                  "several files concatenated? Counting them twice would fake precision; "
                                  "remove the repeated rows")
    if not note:
        return data, None
    text = f"{path.name}: " + "; ".join(note) + " - duplicated rows would count twice and shrink the posterior"
    _warn(text)
    return data, text


def _finish(curve: ForceCurve, *, max_force, max_depth, n_points) -> ForceCurve:
    """Crop, then bin to ``n_points`` (or to MAX_POINTS above it), each recorded in ``steps``."""
    max_force, max_depth = crop_limits(max_force, max_depth)
    if max_force is not None or max_depth is not None:
        keep = np.ones(curve.n_points, dtype=bool)
        if max_force is not None:
            keep &= curve.force <= max_force
        if max_depth is not None:
            keep &= curve.depth <= max_depth
        stop = curve.n_points if keep.all() else int(np.argmin(keep))
        if stop < MIN_POINTS or np.count_nonzero(curve.depth[:stop] > 0) < 5:
            what = (f"max_force={max_force:.4g} N (CLI --max-force)" if max_force is not None
                    else f"max_depth={max_depth:.4g} m")
            raise BadValueError(f"{what} keeps only {stop} of {curve.n_points} points of {curve.source} "
                                f"(at least {MIN_POINTS}, 5 of them past the contact, are needed; its force "
                                f"peaks at {curve.force.max():.3g} N): raise it")
        curve = curve.crop(max_force=max_force, max_depth=max_depth)
    return reduce_points(curve, n_points)


def _instrument_text(path: Path) -> str | None:
    """What instrument export a text file is, from its first lines; None for anything else.

    Recognised: JPK text exports (JPK Data Processing's 'Export data to text': ``# TEXT EXPORT``, or
    '#' header lines ``columns: ... vDeflection ...`` and ``units:``/``fancyNames:``), AFM Workshop CSV
    ('Force-Distance Curve' first) and afmformats' own .tab ('# afmformats' first).
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(32768)
    except OSError:
        return None
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        text = head.decode("utf-16", errors="replace")
    else:
        text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    lines = text.splitlines()[:300]
    first = next((ln.strip() for ln in lines if ln.strip()), "")
    if first.lower().startswith("force-distance curve"):
        return "an AFM Workshop force-curve export"
    if first.lower().startswith("# afmformats") or any(ln.startswith("# BEGIN METADATA") for ln in lines[:10]):
        return "afmformats' own tab-separated export"
    jpk_columns = any(re.match(r"#\s*columns\s*:.*\bvDeflection\b", ln) for ln in lines)
    if any(ln.strip().upper() == "# TEXT EXPORT" for ln in lines[:5]) or (
            jpk_columns and any(re.match(r"#\s*(units|fancyNames)\s*:", ln) for ln in lines)):
        return "a JPK text export (JPK Data Processing 'Export data to text')"
    return None


def _from_position(path: Path, data: np.ndarray, cell: str, steps: tuple, metadata: dict, *, max_force,
                   max_depth, n_points) -> ForceCurve:
    """A curve from a tip-position column (decreasing into the sample) and the force, by the instrument
    pipeline (:func:`bayes_ves.curves.preprocess.preprocess`) without the deflection correction."""
    from bayes_ves.curves.preprocess import Preprocessing, preprocess
    from bayes_ves.errors import DataFormatError

    k = metadata.pop("spring_constant", None)
    source = metadata.pop("source")
    first = (steps[0] + f"; {cell!r} is a tip position (it decreases into the sample), not a depth: the depth "
             "from a first contact estimate and the force baseline follow as for instrument files")
    # n_points = all points: preprocess does not bin; _finish crops and bins as for any text file
    settings = Preprocessing(tip_correction=False, n_points=max(data.shape[0], MIN_POINTS))
    try:
        curve = preprocess(data[:, 0], data[:, 1], spring_constant=k, settings=settings, source=source,
                           steps=(first, *steps[1:], *metadata.pop("steps", ())), **metadata)
    except DataFormatError:
        raise
    except ValueError as exc:
        raise DataFormatError(f"{path}: {exc}") from None
    return _finish(curve, max_force=max_force, max_depth=max_depth, n_points=n_points)


def load_text(path: str | Path, *, depth_unit: str | None = None, force_unit: str | None = None,
              columns: tuple[int, int] | None = None, max_force: float | None = None, max_depth: float | None = None,
              n_points: int | None = None, **metadata) -> ForceCurve:
    """Read a text or CSV table of depth and force.

    Convention: delimiter comma, tab, semicolon or whitespace; lines starting
    with ``#`` are comments; an optional header row names the columns with
    their units, e.g. ``depth [um], force [nN]`` or ``depth_m force_N``.

    Columns: with a header, the depth and the force are found by their names
    wherever they are, among other columns (time, height, ...): the depth as
    ``depth`` or ``indentation`` (positive into the sample, used as is) or, if
    there is none, a tip position ``separation`` / ``tip-sample separation`` /
    ``tip position`` / ``vertical tip position`` (decreasing into the sample;
    turned into a depth from a first contact estimate, with the force baseline
    subtracted, by :func:`bayes_ves.curves.preprocess.preprocess` without the
    deflection correction); the force as ``force`` or, if there is none,
    ``vertical deflection`` in a force unit.  Names are matched in any case
    and spelling (``Vertical Deflection``, ``vDeflection``, ``tip_position``).
    The choice is recorded in ``steps``; when another column could also serve,
    it is said in a warning too, and two columns of the same name are refused.
    A height (piezo or sensor) or a deflection in m or V is not a depth or a
    force and is refused when nothing else is.  A two-column file whose header
    names neither is read as depth, then force; without a header the first
    two columns are used (with a warning when there are more).  ``columns``
    chooses explicitly.

    Units come from the header or from ``depth_unit`` / ``force_unit``; a flag
    that contradicts the header is an error; with neither, SI (m, N) is
    assumed and recorded.  Unknown header units, a time column, or a force
    unit on the depth column are refused.  Semicolon- or tab-separated files
    with decimal commas (``1,5;2,3``) are read; UTF-8 (with or without BOM)
    and UTF-16 files, Windows line ends, a delimiter at the end of each line
    and lines without data (blank, whitespace, only delimiters, e.g. at the
    end of the file) are read.  Exact duplicate rows (a file concatenated
    twice, repeated lines) are removed with a warning and a note in ``steps``.
    The curve is then cropped (``max_force``, ``max_depth``) and binned
    (``n_points``; by default curves longer than :data:`MAX_POINTS` are binned
    to it, with a warning), each step recorded.

    Instrument exports (JPK text exports, AFM Workshop CSV, afmformats' .tab,
    NT-MDT Nova text of more than two columns) are refused with a pointer to
    :func:`bayes_ves.curves.loading.load_curve`, which reads them.

    Parameters
    ----------
    path : str or Path
    depth_unit, force_unit : str, optional
        e.g. "um", "nm", "m"; "nN", "pN", "N".
    columns : (int, int), optional
        Column indices (from 0) of the depth (or tip position) and the force; by default
        found by the header's names (see above).
    max_force, max_depth : float, optional
        Crop at the first point above this force [N] or depth [m].
    n_points : int, optional
        Bin down to this many points (at least ``MIN_POINTS``).
    **metadata
        Passed to :class:`ForceCurve` (radius, radius_sd, indenter, ...).

    Raises
    ------
    DataFormatError
        The file is not such a table, or its units are unknown, contradictory or implausible.
    BadValueError
        A bad ``depth_unit``, ``force_unit``, ``n_points`` or crop value.
    """
    from bayes_ves.errors import DataFormatError

    path = Path(path)
    encoding, enc_note = _detect_encoding(path)
    instrument = _instrument_text(path)
    if instrument is not None:
        raise DataFormatError(f"{path} is {instrument}, not a table of depth and force: load it with "
                              f"bayes_ves.load_curve(path) (CLI: bayes-ves fit {path.name}), which reads the "
                              "instrument's channels, selects the approach segment and corrects the deflection "
                              "(with spring_constant=/sensitivity=, CLI --spring-constant/--sensitivity, if the file "
                              "lacks them)")
    meta, sample = _scan(path, encoding)
    for key in ("radius", "radius_sd", "truth", "spring_constant"):
        if key in meta and key not in metadata:
            metadata[key] = meta[key]
    if "indenter" in meta and "indenter" not in metadata:
        metadata["indenter"] = indenter_from_dict(meta["indenter"])
    delim = _sniff([ln for _, ln in sample])
    rows = [_split_csv(ln, delim) for _, ln in sample]
    header = None
    if not all(_is_number(c, True) for c in rows[0]):
        header, rows, start = rows[0], rows[1:], sample[0][0] + 1
        if delim is None:                    # 'depth [um] force [nN]': a unit belongs to its name
            header = re.findall(r"[^\s\[(]+(?:\s*[\[(][^\])]*[\])])?|[\[(][^\])]*[\])]", sample[0][1])
        if not rows:
            raise DataFormatError(f"{path} holds a header but no data")
    else:
        start = sample[0][0]
    comma_cells = [c for r in rows for c in r if _DECIMAL_COMMA.match(c)]
    decimal_comma = False
    if comma_cells:
        if delim in (";", "\t", None):            # unambiguous: the comma is not the delimiter
            decimal_comma = True
        else:
            raise DataFormatError(f"{path}: cells like {comma_cells[0]!r} use decimal commas inside "
                                  f"comma-separated columns, which is ambiguous: export with decimal points, "
                                  "or with ';' between the columns")
    width = 2
    if header is not None and len(header) < width:
        raise DataFormatError(f"{path}: the header {header!r} names {len(header)} column(s); expected depth and "
                              "force")
    if header is not None and rows and len(rows[0]) > len(header) and delim == ",":
        raise DataFormatError(f"{path}: data rows have {len(rows[0])} cells but the header names {len(header)} "
                              "columns: decimal commas in a comma-separated file? Export with decimal points")
    if rows and len(rows[0]) < width:
        no, line = sample[1 if header else 0]
        hint = (": decimal commas in a comma-separated file? Export with decimal points, or ';' between the "
                "columns" if re.search(r"\d,\d", line) else "")
        raise DataFormatError(f"{path}: line {no} has {len(rows[0])} column(s); expected two, depth and "
                              f"force{hint}")
    n_cells = len(rows[0])
    if header is not None and len(header) != n_cells:
        if delim is None or len(header) > n_cells:
            raise DataFormatError(f"{path}: the header line splits into {len(header)} names {header} but the data "
                                  f"rows hold {n_cells} numbers: separate the header's names by tabs or commas, "
                                  "like the numbers (or write each name as one word, e.g. depth_um force_nN)")
        header = header + [""] * (n_cells - len(header))          # names belong to the first columns
    if header is None and decimal_comma and n_cells > 2 and all("\t" in ln for _, ln in sample):
        raise DataFormatError(f"{path} looks like an NT-MDT Nova export (tab-separated numbers with decimal commas, "
                              f"{n_cells} columns, no header): load it with bayes_ves.load_curve(path, "
                              "spring_constant=..., sensitivity=...) (CLI: bayes-ves fit FILE --spring-constant 0.03 "
                              "--sensitivity 60nm); if it is a table of depth and force, add a header line naming "
                              "the columns, e.g. 'depth [um]<TAB>force [nN]'")
    columns, kind, choice, by_header = _choose_columns(path, header, n_cells, columns)
    notes = []
    scales = []
    for label, flag, pos in (("depth", depth_unit, columns[0]), ("force", force_unit, columns[1])):
        s, note = _column_scale(path, label, pos, header[pos] if header else None, flag, by_header)
        scales.append(s)
        notes.append(note)
    trailing = delim is not None and all(ln.rstrip(" \r\n").endswith(delim)
                                         for _, ln in sample[1 if header else 0:])
    data = _read_numbers(path, encoding, delim, tuple(columns), decimal_comma, start, n_cells, trailing)
    if data.shape[0] == 0:
        raise DataFormatError(f"{path} holds a header but no data")
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise DataFormatError(f"{path}: {int(bad.sum())} value(s) are NaN or infinite (first on line "
                              f"{_data_line(path, encoding, start, row)}, {('depth', 'force')[col]}): remove or "
                              "repair those rows")
    data = data * np.array(scales)
    _check_scale(path, data, notes, (depth_unit, force_unit))
    data, dup_note = _deduplicate(path, data)
    extra = [n for n in (enc_note, "decimal commas read as decimal points" if decimal_comma else None) if n]
    metadata.setdefault("source", str(path))
    steps = (f"read {path.name}: " + "; ".join(([choice] if choice else []) + notes + extra),) + \
        ((dup_note,) if dup_note else ())
    if kind == "position":
        return _from_position(path, data, header[columns[0]], steps, metadata, max_force=max_force,
                              max_depth=max_depth, n_points=n_points)
    try:
        curve = ForceCurve(depth=data[:, 0], force=data[:, 1], steps=steps + tuple(metadata.pop("steps", ())),
                           **metadata)
    except DataFormatError:
        raise
    except ValueError as exc:
        raise DataFormatError(str(exc)) from None
    return _finish(curve, max_force=max_force, max_depth=max_depth, n_points=n_points)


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
