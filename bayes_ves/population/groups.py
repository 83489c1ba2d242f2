"""Which group each vesicle belongs to: read a groups CSV and match its rows to fit results.

A groups file is a CSV with a header naming the columns ``file`` and ``group`` (any case;
comma-, semicolon- or tab-separated; other columns are ignored) and one row per vesicle::

    file,group
    ha_001.nc,bare
    ha_002,bare
    ha_003.jpk-force,actin

A row names its result by the result file's name (``ha_001.nc``), its stem (``ha_001``) or
the name of the input file the result was fitted from (``ha_003.jpk-force``: the ``source``
recorded in the result's settings).  A row with a folder part (``day2/ha_003.nc``, ``C:\\runs\\ha_003.nc``)
first names the result at that path (its trailing folders, or the whole path), which tells apart
results of one name in different folders; failing that, its last part is looked up as a name.
A name is looked up in that order (file name, then stem, then input name): a name that
fits more than one result at the first of these that fits any is refused as ambiguous,
with the candidates.  Every result needs a row and every row a result.

:func:`read_groups` reads the file, :func:`match_groups` gives each result its group
(both used by ``bayes-ves pool``); :func:`short_list` cuts long lists of names in
messages to a few and a count.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from bayes_ves.errors import BadValueError

__all__ = ["match_groups", "read_groups", "result_names", "short_list"]

#: How many names a message lists before it says "and N more".
SHORT_LIST_LIMIT = 3


def short_list(items: Iterable, limit: int = SHORT_LIST_LIMIT, sep: str = ", ") -> str:
    """The first ``limit`` items joined by ``sep``, then "and N more" for the rest.

    Parameters
    ----------
    items : iterable
        Names (anything with a ``str``).
    limit : int
        How many to show; all of them when there is at most one more.
    sep : str
        Separator between items.

    Returns
    -------
    str
        E.g. ``"ha_001.nc, ha_002.nc, ha_003.nc and 103 more"``.
    """
    items = [str(x) for x in items]
    if len(items) <= limit + 1:
        return sep.join(items)
    return f"{sep.join(items[:limit])} and {len(items) - limit} more"


def _base(name: str) -> str:
    """The last part of a path written with / or \\ (a groups file may come from Windows)."""
    return re.split(r"[\\/]", name.strip())[-1]


def _delimiter(header: str) -> str:
    counts = {d: header.count(d) for d in (",", ";", "\t")}
    best = max(counts, key=counts.get)
    return best if counts[best] else ","


def read_groups(path: str | Path, *, cli: bool = False) -> dict[str, str]:
    """Name -> group from a groups CSV (columns ``file`` and ``group``).

    Parameters
    ----------
    path : str or Path
        The CSV file (see the module docstring for its format).
    cli : bool
        Word the messages for the command line (``--groups FILE``).

    Returns
    -------
    dict
        The name of each row (a folder part kept, written with /) -> its group, in the file's order.

    Raises
    ------
    BadValueError
        The file cannot be read, lacks the ``file`` or ``group`` column, has an empty cell, or
        lists a name in two groups.
    """
    path = Path(path)
    where = f"--groups {path}" if cli else f"groups file {path}"
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise BadValueError(f"cannot read {where}: {exc}") from None
    # UTF-8 (with or without Excel's BOM), or UTF-16 with its BOM ("Unicode text" from Excel and Windows tools)
    encoding = "utf-16" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise BadValueError(f"cannot read {where}: it is neither UTF-8 nor UTF-16 text ({exc.reason} at byte "
                            f"{exc.start}): save it as CSV UTF-8") from None
    numbered = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]     # blank lines and # comments skipped
    lines = [ln for _, ln in numbered]
    example = "e.g. 'file,group' then 'v0.nc,bare'"
    if not lines:
        raise BadValueError(f"{where} is empty: it must be a CSV with columns 'file' and 'group' (one row per result "
                            f"file), {example}")
    rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=_delimiter(lines[0])))
    header = [c.strip().lower() for c in rows[0]]
    if "file" not in header or "group" not in header:
        have = ", ".join(repr(c.strip()) for c in rows[0])
        looks_like_data = any(c.strip().lower().endswith(".nc") for c in rows[0])
        hint = (f"its first line ({lines[0].strip()!r}) looks like a row: add the header line 'file,group' above it"
                if looks_like_data else f"it has the column(s) {have}: rename them to file and group")
        raise BadValueError(f"{where} must be a CSV with columns 'file' and 'group' (one row per result file), "
                            f"{example}; {hint}")
    i_file, i_group = header.index("file"), header.index("group")
    if not rows[1:]:
        raise BadValueError(f"{where} has the header but no rows: add one row per result file, {example}")
    mapping: dict[str, str] = {}
    line_of: dict[str, int] = {}
    if len(rows) != len(numbered):               # a quoted cell spanning lines: count rows, not lines
        numbered = list(enumerate(lines, start=1))
    for (k, _), row in zip(numbered[1:], rows[1:], strict=True):
        cells = [c.strip() for c in row] + [""] * (len(header) - len(row))
        if not any(cells):                        # a row of separators only (Excel's ';;' below the table)
            continue
        name, group = cells[i_file].replace("\\", "/"), cells[i_group]
        if not name or not group:
            raise BadValueError(f"{where}, line {k}: empty file or group ({cells[i_file]!r}, {group!r}): give both, "
                                f"{example}")
        if name in mapping and mapping[name] != group:
            raise BadValueError(f"{where}: {name} is listed in two groups, {mapping[name]!r} and {group!r} (lines "
                                f"{line_of[name]} and {k}): keep one row per file")
        mapping.setdefault(name, group)
        line_of.setdefault(name, k)
    return mapping


def _stored_source(path: Path) -> str:
    """The input (``settings["source"]``) recorded in a result file; "" if none or unreadable."""
    try:
        import h5netcdf

        with h5netcdf.File(path, "r") as fh:
            return str(json.loads(fh.attrs["settings"]).get("source") or "")
    except Exception:  # a missing, damaged or foreign file: no input name (loading it says why)
        return ""


def result_names(result) -> dict[str, str]:
    """The names a groups file may use for one result.

    Parameters
    ----------
    result : str, Path, FitResult, or (path, FitResult)
        A result file (its input name is read from the file's records), a result (its input name, and its
        file's names where it was read from or written to a file: ``FitResult.path``), or both.

    Returns
    -------
    dict
        ``{"file": "ha_001.nc", "stem": "ha_001", "input": "ha_001.jpk-force"}``, with only the
        kinds that exist (a result without a file has only ``"input"``; a result whose input
        was not a file, e.g. a simulated curve, still has a ``source`` such as "simulated").
    """
    path, fit = (result if isinstance(result, tuple) else
                 (result, None) if isinstance(result, str | Path) else (getattr(result, "path", None), result))
    out = {}
    if path is not None:
        path = Path(path)
        out["file"], out["stem"] = path.name, path.stem
        out["path"] = path.resolve().as_posix()
    source = fit.settings.get("source", "") if fit is not None else _stored_source(path)
    if source:
        out["input"] = _base(str(source))
    return out


def _label(result) -> str:
    path = result[0] if isinstance(result, tuple) else result if isinstance(result, str | Path) else None
    return str(path) if path is not None else repr(result)


def match_groups(results: Sequence, mapping: Mapping[str, str], *, where: str = "the groups table",
                 cli: bool = False) -> list[str]:
    """The group of each result, from a name -> group mapping (:func:`read_groups`).

    Parameters
    ----------
    results : sequence of str, Path, FitResult or (path, FitResult)
        The results, as for :func:`result_names`.
    mapping : mapping of str to str
        Name (file name, stem or input name; see the module docstring) -> group.
    where : str
        What the mapping came from, for messages (e.g. the groups file's path).
    cli : bool
        Word the messages for the command line.

    Returns
    -------
    list of str
        The group of each result, in the order of ``results``.

    Raises
    ------
    BadValueError
        A name fits more than one result (ambiguous), a result has no row, a row fits no
        result, or two rows give one result different groups.
    """
    names = [result_names(r) for r in results]
    labels = [_label(r) for r in results]
    shown = [n.get("file") or n.get("input") or lab for n, lab in zip(names, labels, strict=True)]
    given = "given on the command line" if cli else "among the results"
    groups_of: list[dict[str, str]] = [{} for _ in results]       # row name -> group, per result
    unmatched = []
    for row, group in mapping.items():
        hits = []
        if "/" in row:                           # a path: the results at it (its trailing folders or all of it)
            kind = "path"
            want = [p for p in row.split("/") if p not in ("", ".")]
            absolute = Path(row).is_absolute()
            hits = [j for j, n in enumerate(names) if "path" in n and (
                n["path"] == Path(row).resolve().as_posix() if absolute else
                n["path"].split("/")[-len(want):] == want)]
        if not hits:
            for kind in ("file", "stem", "input"):
                hits = [j for j, n in enumerate(names) if n.get(kind) == _base(row)]
                if hits:
                    break
        if not hits:
            unmatched.append(row)
        elif len(hits) > 1:
            raise BadValueError(f"{where}: {row!r} is ambiguous: it is the {kind} name of {len(hits)} results "
                                f"({short_list(labels[j] for j in hits)}): name each result by its file name, or "
                                "with its folder where two results share a name (day1/ha_001.nc; one row per "
                                "result)")
        else:
            groups_of[hits[0]][row] = group
    for j, rows in enumerate(groups_of):
        if len(set(rows.values())) > 1:
            listing = ", ".join(f"{r!r} -> {g!r}" for r, g in rows.items())
            raise BadValueError(f"{where} puts {shown[j]} in two groups ({listing}): keep one row per result")
    missing = [j for j, rows in enumerate(groups_of) if not rows]
    if missing:
        eg = names[missing[0]]
        forms = " or ".join(f"{kind} name {eg[kind]}" for kind in ("file", "stem", "input") if kind in eg)
        hint = ""
        if len(missing) == len(results) and mapping:
            hint = (f"; none of its {len(mapping)} rows names a result (it names e.g. "
                    f"{short_list(repr(r) for r in mapping)})")
        what = "has" if len(missing) == 1 else "each has"
        raise BadValueError(f"{short_list(shown[j] for j in missing)} {what} no row in {where} (columns file,group)"
                            f"{hint}: add a row per result, naming it by its {forms}")
    if unmatched:
        pron = "it" if len(unmatched) == 1 else "them"
        fix = f"give {pron} too" if cli else f"add {pron} to the results"
        raise BadValueError(f"{where} lists {short_list(unmatched)}, not {given}: {fix}, or delete the row(s)")
    return [next(iter(rows.values())) for rows in groups_of]
