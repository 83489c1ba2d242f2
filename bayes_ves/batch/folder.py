"""The folder protocol of batches and of ``bayes-ves fit``: how results are named, written, listed in
the manifest and found up to date on a rerun - one module, shared by :func:`bayes_ves.batch.run.fit_many`
and the command line.

One folder protocol, whatever the executor: each result is written atomically
(temporary file, then rename) as ``<name>.nc``, and ``manifest.csv`` gets a row
per curve.

Result names (:func:`assign_names`) depend on the input alone, never on the order
of the arguments or on which other inputs are in the run:

* an input recorded in the folder (a manifest row, or a result file's stored input
  path) keeps the name it was given, on every rerun;
* a new input gets its file's stem (``c.csv`` -> ``c``; curve 3 of a force map
  ``map_idx003``) when no other input - of this run or recorded in the folder - has
  that stem;
* otherwise its stem with one or two parent folders (``a/c.csv``, ``b/c.csv`` ->
  ``a__c``, ``b__c``), the fewest that tell all of them apart and are free;
* when parent folders cannot tell them apart (``c.csv`` and ``c.txt`` in one
  folder), the stem and a short hash of the input's identity (``c__1f3a9b2c``).

An input's identity is its resolved path (with ``#k`` for curve k of a force map),
or an in-memory curve's content hash.  A result file made from another input is
never overwritten.  Files of the output folder that are this protocol's own
outputs (``manifest.csv``, result files and their summaries and plots) are not
taken as inputs (a ``data/*`` pattern with ``--out data`` names them).

``manifest.csv`` lists name, input (as given and as the identity ``input_id``),
status, timing, diagnostics and the error of failures; it is merged, never
truncated (rows of curves not in this run stay), under a lock
(``.manifest.lock``, ``fcntl.flock``) so that two batches writing into one folder
keep both their rows.  A failing curve never stops the batch.  On a rerun, a
curve whose result exists and was made from the same input content (SHA-256)
with the same fit settings and base seed is skipped (its row keeps the result's
numbers); changed input or settings are refitted.  Each curve's seed is derived
from the base seed and the curve's content, so a curve gets the same numbers
alone or in a batch, on any executor and worker count.

Faults: the output folder is checked to be writable before any fit;
temporary files of killed runs (``.<name>.*.tmp``) are removed when a batch
starts and no other batch is running in the folder; if a worker process dies
(killed, out of memory), the curves still queued are retried in a new pool and
the curve that was running is retried once, then recorded as failed.  An
interrupt (``KeyboardInterrupt``; the command line turns SIGTERM into one too)
ends every worker of the default pool, records in the manifest every result
that was written, and raises :class:`Interrupted`; workers also end by
themselves when the process that started them is gone.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bayes_ves._version import __version__
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError, OutputError
from bayes_ves.fileio import atomic_write
from bayes_ves.inference.config import ModelSpec, SamplerSettings, canonical_hash
from bayes_ves.models import FORCE_MODELS

__all__ = [
    "AMPLITUDES",
    "FAILED_WRITES",
    "MANIFEST_COLUMNS",
    "Task",
    "amplitudes_present",
    "assign_names",
    "check_output_folder",
    "clean_stale_temporaries",
    "folder_lock",
    "input_parents",
    "is_our_temporary",
    "manifest_numbers",
    "map_name",
    "read_manifest",
    "stored_input",
    "task_seed",
    "write_failure_reason",
    "write_result",
]


#: Amplitude parameters of every force model: their means and sds go into the manifest.
AMPLITUDES = tuple(dict.fromkeys(a for m in FORCE_MODELS.values() for a in m.amplitudes))


MANIFEST_COLUMNS = ["name", "input", "input_id", "index", "status", "seconds", "output", "converged", "method",
                    "n_steps", "r_hat_max", "ess_bulk_min", *(f"{a}_{s}" for a in AMPLITUDES for s in ("mean", "sd")),
                    "flags", "position_x", "position_y", "input_hash", "config_hash", "error"]


#: Exceptions of result writes that failed midway.  They are kept alive on purpose: after a failed
#: write, h5netcdf's File object is left open on a broken HDF5 file, and its finaliser (close ->
#: flush) crashes the process with a segmentation fault in HDF5.  Holding the exception keeps that
#: object from being finalised; the CLI then ends with os._exit (a pool worker always does).
#: The real fix belongs in FitResult.to_netcdf: serialise to memory, then write the bytes.
FAILED_WRITES: list[BaseException] = []


_TMP_PATTERN = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")      # atomic_write: mkstemp(prefix=".<name>.", ".tmp")


_MARKER = ".{}.running"


#: What the command line writes beside ``<name>.nc``: never taken as an input.
_COMPANIONS = ("_summary.txt", "_fit.png", "_corner.png", "_trace.png")


#: Parent folders a result name may carry before a hash is used instead.
_MAX_PARENTS = 2


@dataclass(frozen=True)
class Task:
    """One curve to fit: a file (with an index into a force map) or an in-memory curve.

    ``load_kwargs`` are the loading options of this file (None: the run's) and ``config_hash``
    the hash of its fit settings, loading options and base seed (set by :func:`~bayes_ves.batch.run.fit_many`).
    """

    name: str
    input: str
    index: int | None
    input_hash: str
    curve: ForceCurve | None = None
    error: str = ""
    load_kwargs: dict | None = None
    config_hash: str = ""


def _hash_curve(c: ForceCurve) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(c.depth).tobytes())
    h.update(np.ascontiguousarray(c.force).tobytes())
    h.update(json.dumps([c.radius, c.radius_sd, repr(c.indenter), c.source], default=str).encode())
    return h.hexdigest()


def _hash_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _config_hash(fit_kwargs: dict, load_kwargs: dict, seed: int = 0) -> str:
    """Hash of the settings: the fit's :class:`~bayes_ves.inference.config.ModelSpec` and
    :class:`~bayes_ves.inference.config.SamplerSettings` built from the keywords (so equal settings hash
    equally however they were spelled, e.g. radius "11.4um" and 11.4e-6, or a default given
    explicitly), the loading options, through their canonical data, and the base seed."""
    spec_keys = {f.name for f in dataclasses.fields(ModelSpec)}
    run_keys = {f.name for f in dataclasses.fields(SamplerSettings)}
    unknown = sorted(set(fit_kwargs) - spec_keys - run_keys - {"progress"})
    if unknown:
        raise BadValueError(f"fit_many: unknown fit keyword(s) {unknown}; the keywords of bayes_ves.fit are "
                            f"{sorted(spec_keys | run_keys)}")
    spec = ModelSpec(**{k: v for k, v in fit_kwargs.items() if k in spec_keys})
    settings = SamplerSettings(**{k: v for k, v in fit_kwargs.items() if k in run_keys})
    return canonical_hash({"model": spec, "sampler": settings, "load": load_kwargs, "version": __version__,
                           "seed": int(seed)})


def _safe(text: str) -> str:
    """A file-name-safe form of ``text``: never empty, never hidden (no leading dot)."""
    return re.sub(r"[^\w.+-]", "_", text).lstrip(".") or "_"


def map_name(stem: str, index: int) -> str:
    """The result name of curve ``index`` of a force map (``map_idx003``)."""
    return f"{stem}_idx{index:03d}"


def stored_input(result_path: Path) -> dict:
    """The input identity stored in a result file: {'input_path', 'input_hash', ...} (empty if none/unreadable)."""
    try:
        # h5netcdf directly: xarray caches open files by name and could hand back a stale
        # handle of a file that has since been replaced
        import h5netcdf

        with h5netcdf.File(result_path, "r") as fh:
            keys = ("input_path", "input_hash", "batch_input_hash", "batch_config_hash")
            return {k: str(fh.attrs[k]) for k in keys if k in fh.attrs}
    except Exception:  # a damaged or foreign file: no identity
        return {}


def input_parents(path: str | Path) -> tuple[str, ...]:
    """The parent folders of a file, outermost first, as used in result names (never the root)."""
    return tuple(_safe(x) for x in Path(path).resolve().parts[1:-1])


def _input_id(task: Task) -> str:
    """What identifies a task's input across runs: its resolved path (and map index), or a curve's content."""
    if task.curve is not None:
        return f"curve:{task.input_hash}"
    base = str(Path(task.input).resolve())
    m = re.search(r":(\d+)$", task.input_hash)
    return f"{base}#{int(m.group(1))}" if m else base


def _identity_base(identity: str) -> str | None:
    """The plain result name (stem, map index) of an input identity; None for an in-memory curve."""
    if identity.startswith("curve:"):
        return None
    m = re.fullmatch(r"(.*)#(\d+)", identity)
    path, index = (m.group(1), int(m.group(2))) if m else (identity, None)
    stem = _safe(Path(path).stem)
    return stem if index is None else map_name(stem, index)


def _short_hash(identity: str, n: int = 8) -> str:
    return hashlib.sha256(identity.encode()).hexdigest()[:n]


def _records(out_dir: Path) -> tuple[dict[str, str], dict[str, str]]:
    """(identity -> name, name -> identity) of the inputs recorded in ``out_dir``.

    From the manifest's ``input_id`` column, then (older manifests, a lost manifest) from the
    input path stored in each result file not named there.
    """
    by_id: dict[str, str] = {}
    by_name: dict[str, str] = {}
    try:
        rows = read_manifest(out_dir / "manifest.csv")
    except (OSError, csv.Error, UnicodeDecodeError):    # damaged: the result files still tell
        rows = []
    for r in rows:
        name, ident = (r.get("name") or "").strip(), (r.get("input_id") or "").strip()
        if name and ident:
            by_name.setdefault(name, ident)
            by_id.setdefault(ident, name)
    for p in sorted(out_dir.glob("*.nc")):
        if p.stem in by_name:
            continue
        ident = stored_input(p).get("input_path")
        if ident:
            by_name.setdefault(p.stem, ident)
            by_id.setdefault(ident, p.stem)
    return by_id, by_name


def _qualified(base: str, idents: dict[int, str], parents: dict[int, tuple[str, ...]], used: set[str]) -> dict:
    """Names for inputs sharing ``base``: base with the fewest parent folders that tell them apart and are
    free, else base and a short hash of the identity."""
    if all(parents[i] for i in idents):
        for k in range(1, _MAX_PARENTS + 1):
            cand = {i: "__".join((*parents[i][-k:], base)) for i in idents}
            if len(set(cand.values())) == len(cand) and not set(cand.values()) & used:
                return cand
    out = {}
    for i, ident in idents.items():
        n = 8
        while f"{base}__{_short_hash(ident, n)}" in used and n < 64:
            n += 4
        out[i] = f"{base}__{_short_hash(ident, n)}"
    return out


def assign_names(tasks: list[Task], out_dir: str | Path) -> tuple[list[Task], list[str]]:
    """Give each task its result name in ``out_dir`` by the folder's naming rule (see the module docstring).

    Parameters
    ----------
    tasks : list of Task
        Their ``name`` is the plain name (the file's stem, ``_idxNNN`` for a force map's curve).
    out_dir : str or Path
        The output folder: its manifest and result files record the names given before.

    Returns
    -------
    (tasks, notes) : (list of Task, list of str)
        The tasks with their final names, in the same order, and notes for the user (an input
        written under a longer name because another input's result holds the plain one).
    """
    out_dir = Path(out_dir)
    by_id, by_name = _records(out_dir)
    recorded_bases: dict[str, set[str]] = {}
    for ident in by_id:
        b = _identity_base(ident)
        if b is not None:
            recorded_bases.setdefault(b, set()).add(ident)
    idents = [_input_id(t) for t in tasks]
    chosen: dict[int, str] = {}
    pending: dict[str, dict[int, str]] = {}
    for i, (t, ident) in enumerate(zip(tasks, idents, strict=True)):
        if ident in by_id:
            chosen[i] = by_id[ident]
        else:
            pending.setdefault(t.name, {})[i] = ident
    used = set(by_name) | set(chosen.values())
    notes = []
    for base in sorted(pending):
        group = pending[base]
        clash = len(group) > 1 or base in used or bool(recorded_bases.get(base, set()) - set(group.values()))
        if not clash:
            names = {i: base for i in group}
        else:
            parents = {i: () if tasks[i].curve is not None else input_parents(tasks[i].input) for i in group}
            names = _qualified(base, group, parents, used)
        for i, name in names.items():
            chosen[i] = name
            used.add(name)
            if name != base and base in by_name and (out_dir / f"{base}.nc").exists():
                notes.append(f"{tasks[i].input}: {out_dir / (base + '.nc')} holds the fit of another input; writing "
                             f"this one as {name}.nc")
    return [dataclasses.replace(t, name=chosen[i]) for i, t in enumerate(tasks)], notes


def task_seed(task: Task, base_seed: int) -> int:
    """The sampler seed of a task: from the base seed and the curve's content (not its order or executor)."""
    return (int(task.input_hash[:12], 16) ^ int(base_seed)) % (2**31 - 1)


def check_output_folder(folder: str | Path) -> Path:
    """Create ``folder`` if needed and prove it writable (write and delete a probe file) before any fit.

    Raises
    ------
    OutputError
        Naming the folder, the reason and the fix.
    """
    folder = Path(folder)
    fix = "choose a writable folder with --out (out_dir=...) or fix its permissions"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"output folder {folder} exists as a file, not a folder: {fix}") from None
    except OSError as exc:
        raise OutputError(f"cannot create the output folder {folder}: {exc.strerror or exc}; {fix}") from None
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} is not a folder: {fix}")
    probe = folder / f".bayes-ves-probe.{os.getpid()}.tmp"
    try:
        probe.write_bytes(b"probe")
        probe.unlink()
    except OSError as exc:
        with contextlib.suppress(OSError):
            probe.unlink()
        raise OutputError(f"cannot write into the output folder {folder}: {exc.strerror or exc}; {fix}") from None
    return folder


@contextlib.contextmanager
def _flock(path: Path, mode: int):
    import fcntl

    fh = open(path, "a+")
    try:
        fcntl.flock(fh, mode)
        yield fh
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


@contextlib.contextmanager
def folder_lock(out_dir: str | Path, *, clean: bool = True):
    """Mark a run in ``out_dir`` (a shared lock on ``.bayes-ves-run.lock``) for the duration of the block.

    If no other run holds the lock, stale temporary files of killed runs are
    removed first (:func:`clean_stale_temporaries`).  Yields the list of removed files.
    """
    import fcntl

    out_dir = Path(out_dir)
    fh = open(out_dir / ".bayes-ves-run.lock", "a+")
    removed: list[Path] = []
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if clean:
                removed = clean_stale_temporaries(out_dir, before=time.time())
            fcntl.flock(fh, fcntl.LOCK_SH)
        except BlockingIOError:              # another run is active: its temporaries are live
            fcntl.flock(fh, fcntl.LOCK_SH)
        yield removed
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


def is_our_temporary(name: str) -> bool:
    """Whether a file name in an output folder is one of our temporaries: an atomic write's
    ``.<name>.<random>.tmp`` or a run marker ``.<name>.running`` (a user's own hidden files are not)."""
    return name.startswith(".") and bool(_TMP_PATTERN.match(name) or name.endswith(".running"))


def clean_stale_temporaries(out_dir: str | Path, *, before: float) -> list[Path]:
    """Remove our temporary files (``.<name>.<random>.tmp``, run markers) older than ``before`` (epoch s).

    Call it only while no other run writes into ``out_dir`` (see :func:`folder_lock`).
    """
    removed = []
    for p in Path(out_dir).iterdir():
        try:
            if is_our_temporary(p.name) and p.is_file() and p.stat().st_mtime < before:
                p.unlink()
                removed.append(p)
        except OSError:
            continue
    return removed


def _own_output(path: Path, out_dir: Path, names: set[str]) -> bool:
    """True for a file of ``out_dir`` that this protocol wrote (manifest, results, their summaries and plots,
    the study report)."""
    if path.parent != out_dir.resolve():
        return False
    n = path.name
    return (n in ("manifest.csv", "report.html") or (path.suffix == ".nc" and path.stem in names)
            or any(n == f"{name}{c}" for name in names for c in _COMPANIONS)
            or bool(re.fullmatch(r"map_\w+\.png", n)))


def write_result(result, path: Path) -> Path:
    """``result.to_netcdf(path)``; a write that fails midway raises OutputError (no partial file is left).

    Raises
    ------
    OutputError
        Naming the file, the reason (e.g. no space left, file too large) and the fix.
    """
    try:
        return result.to_netcdf(path)
    except OutputError:
        raise
    except (OSError, RuntimeError) as exc:   # h5py raises RuntimeError for some failed HDF5 writes
        FAILED_WRITES.append(exc)
        raise OutputError(f"writing {path} failed: {write_failure_reason(exc)}; no partial file is left: free "
                          "space, or choose another --out") from None


def write_failure_reason(exc: BaseException) -> str:
    """Why a write failed, in words: no space left, a file-size limit, else the error's own message (h5py's
    RuntimeErrors carry the errno in their text)."""
    if "errno = 27" in str(exc) or getattr(exc, "errno", None) == 27:
        return "file too large (a file-size limit)"
    if "errno = 28" in str(exc) or getattr(exc, "errno", None) == 28:
        return "no space left on the device"
    return getattr(exc, "strerror", None) or " ".join(str(exc).split())[:160]


def manifest_numbers(result) -> dict:
    """The numbers of a result that go into its manifest row.

    Parameters
    ----------
    result : FitResult

    Returns
    -------
    dict
        ``converged``, ``method``, ``n_steps``, ``r_hat_max``, ``ess_bulk_min``; ``<amplitude>_mean`` and
        ``_sd`` for the force model's amplitudes (T0, K_A [N/m]; or E [Pa]); ``flags``: the parameters the data
        do not determine, ``name=status`` separated by spaces (on_bound, not_identified, conditional:radius).
    """
    s, d = result.summary, result.diagnostics
    row = {"converged": d["converged"], "method": (d.get("method") or {}).get("method", "emcee"),
           "n_steps": d["n_steps"], "r_hat_max": float(s["r_hat"].max()),
           "ess_bulk_min": float(s["ess_bulk"].min()),
           "flags": " ".join(f"{k}={v}" for k, v in result.flags.items())}
    for name in AMPLITUDES:
        if name in s.index:
            row[f"{name}_mean"], row[f"{name}_sd"] = s.loc[name, "mean"], s.loc[name, "sd"]
    return row


def read_manifest(path: str | Path) -> list[dict]:
    """Rows of a manifest.csv as dicts (empty list if there is none)."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _write_manifest(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=MANIFEST_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in MANIFEST_COLUMNS})
    text = buf.getvalue()
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def _merge_manifest(path: Path, rows: list[dict], order: list[str]) -> None:
    """Merge ``rows`` into the manifest on disk under the folder's lock.

    Rows of the same name are replaced, all others kept; this run's curves (``order``)
    come first, in input order, then the other rows as they were.
    """
    import fcntl

    with _flock(path.with_name(".manifest.lock"), fcntl.LOCK_EX):
        merged = {r["name"]: r for r in read_manifest(path)}
        for r in rows:
            merged[r["name"]] = r
        first = [merged[n] for n in order if n in merged]
        rest = [r for n, r in merged.items() if n not in set(order)]
        _write_manifest(path, first + rest)


def _up_to_date(task: Task, out_dir: Path) -> bool:
    out = out_dir / f"{task.name}.nc"
    if not out.exists() or task.error:
        return False
    attrs = stored_input(out)
    return (attrs.get("batch_input_hash") == task.input_hash and attrs.get("batch_config_hash") == task.config_hash
            and attrs.get("input_path", _input_id(task)) == _input_id(task))


def _up_to_date_row(task: Task, out_dir: Path, previous: dict | None, status: str = "done (up to date)") -> dict | None:
    """The manifest row of a curve whose result is up to date, with its numbers (from the result if need be).

    None if the numbers are needed and the result cannot be read (damaged): it is refitted.
    """
    out = out_dir / f"{task.name}.nc"
    same = bool(previous) and (previous.get("config_hash"), previous.get("input_hash")) == (task.config_hash,
                                                                                              task.input_hash)
    row = dict(previous) if same else {"output": str(out)}
    row.update({"name": task.name, "input": task.input, "input_id": _input_id(task),
                "index": "" if task.index is None else task.index, "input_hash": task.input_hash,
                "config_hash": task.config_hash, "status": status})
    if all(str(row.get(f"{a}_mean", "")).strip() in ("", "nan") for a in AMPLITUDES):
        try:
            from bayes_ves.results.result import load_result

            row.update(manifest_numbers(load_result(out)))
        except Exception as exc:  # a damaged result: refit it
            print(f"note: {out} cannot be read ({_describe(exc)}); refitting it", file=sys.stderr)
            return None
    return row


def amplitudes_present(rows: list[dict]) -> list[str]:
    """The force-model amplitudes (T0, K_A; or E) the manifest rows carry numbers for."""
    return [a for a in AMPLITUDES if any(str(r.get(f"{a}_mean", "")).strip() not in ("", "nan") for r in rows)]


def _describe(exc: BaseException) -> str:
    """An error's message for a manifest row or the terminal (the type only when it is not ours)."""
    from bayes_ves.errors import BayesVesError

    if isinstance(exc, BayesVesError | ValueError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
