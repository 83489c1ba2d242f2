"""Batch fitting: many curves and force maps, in parallel, resumable, nothing lost.

:func:`fit_many` fits each curve in its own task on a ``concurrent.futures``
executor - by default a local process pool; ``executor="inline"`` fits one
curve after another in this process (what ``bayes-ves fit`` does without
``--jobs``); a Dask cluster works through ``distributed.Client(...).get_executor()``
(install ``bayes_ves[dask]``)::

    from distributed import Client, LocalCluster
    with Client(LocalCluster(n_workers=4)) as client:
        fit_many(paths, out_dir="results", executor=client.get_executor())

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

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bayes_ves._version import __version__
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError, OutputError
from bayes_ves.fileio import atomic_write
from bayes_ves.inference.config import ModelSpec, SamplerSettings, canonical_hash
from bayes_ves.models import FORCE_MODELS
from bayes_ves.priors.parameters import RADIUS_PRIOR_TEXT, display

__all__ = [
    "FAILED_WRITES",
    "INLINE",
    "MANIFEST_COLUMNS",
    "Interrupted",
    "Task",
    "amplitudes_present",
    "assign_names",
    "check_output_folder",
    "clean_stale_temporaries",
    "curve_index",
    "fit_many",
    "folder_lock",
    "input_parents",
    "map_name",
    "plot_map",
    "read_manifest",
    "stored_input",
    "summary_table",
    "task_seed",
    "write_result",
]

#: ``fit_many(executor=INLINE)``: fit in this process, one curve after another.
INLINE = "inline"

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


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT (Ctrl-C) or SIGTERM.

    A :class:`KeyboardInterrupt` (never caught by ``except Exception``).  Raised by
    :func:`fit_many` after it ended its workers and recorded every finished result in
    the manifest; the command line also raises it from its SIGTERM/SIGINT handler.

    Attributes
    ----------
    signum : int
        The signal (``signal.SIGINT`` for a plain KeyboardInterrupt).
    done, total : int
        Curves of the run that are done (fitted or up to date), and all of the run's curves.
    manifest : Path or None
        The manifest that records them.
    exit_status : int
        The conventional exit status, 128 + ``signum`` (130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, signum: int = signal.SIGINT, *, done: int = 0, total: int = 0,
                 manifest: Path | None = None):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum, self.done, self.total, self.manifest = int(signum), done, total, manifest

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


@dataclass(frozen=True)
class Task:
    """One curve to fit: a file (with an index into a force map) or an in-memory curve.

    ``load_kwargs`` are the loading options of this file (None: the run's) and ``config_hash``
    the hash of its fit settings, loading options and base seed (set by :func:`fit_many`).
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


def clean_stale_temporaries(out_dir: str | Path, *, before: float) -> list[Path]:
    """Remove our temporary files (``.<name>.<random>.tmp``, run markers) older than ``before`` (epoch s).

    Call it only while no other run writes into ``out_dir`` (see :func:`folder_lock`).
    """
    removed = []
    for p in Path(out_dir).iterdir():
        name = p.name
        ours = (_TMP_PATTERN.match(name) or name.endswith(".running")) and name.startswith(".")
        try:
            if ours and p.is_file() and p.stat().st_mtime < before:
                p.unlink()
                removed.append(p)
        except OSError:
            continue
    return removed




def _file_tasks(path: Path, name: str, load_kwargs: dict) -> list[Task]:
    """The tasks of one input file: one, or one per curve of a force map (unreadable -> one failing task)."""
    from bayes_ves.curves.loading import load_curve

    try:
        loaded = load_curve(path, **load_kwargs)      # first: its messages say what is wrong (a folder, ...)
        digest = _hash_file(path)
    except Exception as exc:  # any reading failure is this file's failure, recorded, never the batch's
        return [Task(name, str(path), None, "unreadable", error=_describe(exc), load_kwargs=load_kwargs)]
    if isinstance(loaded, list):
        return [Task(map_name(name, k), str(path), k, f"{digest}:{k}", load_kwargs=load_kwargs)
                for k in range(len(loaded))]
    index = curve_index(loaded)
    if index is not None:
        return [Task(map_name(name, index), str(path), None, f"{digest}:{index}", load_kwargs=load_kwargs)]
    return [Task(name, str(path), None, digest, load_kwargs=load_kwargs)]


def curve_index(curve: ForceCurve) -> int | None:
    """The force-map index of a curve (its source ends in ``#k``), None for a single-curve file."""
    m = re.search(r"#(\d+)$", curve.source or "")
    return int(m.group(1)) if m else None


def _describe(exc: BaseException) -> str:
    """An error's message for a manifest row or the terminal (the type only when it is not ours)."""
    from bayes_ves.errors import BayesVesError

    if isinstance(exc, BayesVesError | ValueError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _own_output(path: Path, out_dir: Path, names: set[str]) -> bool:
    """True for a file of ``out_dir`` that this protocol wrote (manifest, results, their summaries and plots,
    the study report)."""
    if path.parent != out_dir.resolve():
        return False
    n = path.name
    return (n in ("manifest.csv", "report.html") or (path.suffix == ".nc" and path.stem in names)
            or any(n == f"{name}{c}" for name in names for c in _COMPANIONS)
            or bool(re.fullmatch(r"map_\w+\.png", n)))


def _tasks(items, load_kwargs, out_dir: Path) -> tuple[list[Task], list[str]]:
    """The tasks of the inputs (plain names: see :func:`assign_names`) and notes about skipped inputs."""
    if isinstance(items, str | Path | ForceCurve):
        one = "curve" if isinstance(items, ForceCurve) else "path"
        raise BadValueError(f"fit_many takes a list of curves or paths, got one {type(items).__name__} "
                            f"({str(items)[:60]!r}): fit_many([{one}], out_dir=...)")
    items = list(items)
    loader = load_kwargs if callable(load_kwargs) else (lambda _path, kw=dict(load_kwargs or {}): kw)
    _, recorded = _records(out_dir)
    tasks, seen, notes = [], set(), []
    for item in items:
        if isinstance(item, ForceCurve):
            digest = _hash_curve(item)
            if f"curve:{digest}" in seen:
                notes.append(f"{item.source or 'an in-memory curve'} is given twice; fitted once")
                continue
            seen.add(f"curve:{digest}")
            stem = _safe(Path(item.source).stem) if item.source else "curve"
            tasks.append(Task(stem, item.source or "<memory>", None, digest, item, load_kwargs={}))
            continue
        key = Path(item).resolve()
        if key in seen:
            notes.append(f"{item} is given twice; fitted once")
            continue
        seen.add(key)
        if _own_output(key, out_dir, set(recorded) | {_safe(key.stem)}):
            notes.append(f"{item} is an output of bayes-ves in the output folder, not a curve: skipped")
            continue
        tasks.extend(_file_tasks(Path(item), _safe(Path(item).stem), dict(loader(Path(item)))))
    return tasks, notes


def _worker_init() -> None:
    """Pool worker start: the parent handles Ctrl-C (it ends the workers); end when the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)      # not a handler inherited from the parent
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)                                    # the parent died (even by SIGKILL): stop fitting

    threading.Thread(target=watch, name="bayes-ves-parent-watch", daemon=True).start()


def _run_task(task: Task, out_dir: str, fit_kwargs: dict, base_seed: int, before_fit: Callable | None = None,
              after_fit: Callable | None = None) -> dict:
    """Fit one curve and write its result; never raises an Exception (runs in a worker process).

    ``before_fit(task, curve)`` and ``after_fit(task, result, path)`` are called around the fit
    (``after_fit`` may return more files it wrote).
    """
    import warnings

    from bayes_ves.curves.loading import load_curve
    from bayes_ves.inference.sampling import fit

    t0 = time.perf_counter()
    row = {"name": task.name, "input": task.input, "input_id": _input_id(task),
           "index": "" if task.index is None else task.index, "input_hash": task.input_hash,
           "config_hash": task.config_hash, "status": "failed", "error": ""}
    marker = Path(out_dir) / _MARKER.format(task.name)
    try:
        marker.touch()
    except OSError:
        pass
    try:
        if task.error:
            row["unreadable"] = True
            raise BadValueError(task.error)
        curve = task.curve
        if curve is None:
            curve = load_curve(task.input, **(task.load_kwargs or {}))
            if isinstance(curve, list):
                curve = curve[task.index]
        radius = fit_kwargs.get("radius", "from curve")
        if isinstance(radius, str) and radius == "from curve" and curve.radius is None:
            raise BadValueError(f"{curve.source or task.name} holds no vesicle radius: give the measured radius, "
                                f"e.g. --radius 11.4um, or --radius unknown to sample it ({RADIUS_PRIOR_TEXT})")
        if before_fit is not None:
            before_fit(task, curve)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fit(curve, seed=task_seed(task, base_seed), **fit_kwargs)
        result.datatree.attrs["batch_input_hash"] = task.input_hash
        result.datatree.attrs["batch_config_hash"] = task.config_hash
        result.datatree.attrs["batch_base_seed"] = int(base_seed)
        result.datatree.attrs["input_hash"] = task.input_hash
        result.datatree.attrs["input_path"] = _input_id(task)
        out = write_result(result, Path(out_dir) / f"{task.name}.nc")
        if after_fit is not None:
            after_fit(task, result, out)
        row.update(_result_numbers(result))
        row.update({"status": "done", "output": str(out), "error": "; ".join(result.warnings)})
        if curve.position is not None:
            row["position_x"], row["position_y"] = curve.position
    except Exception as exc:  # a failing curve must not stop the batch
        row["error"] = _describe(exc)
        row["traceback"] = traceback.format_exc(limit=3)
    finally:
        with contextlib.suppress(OSError):
            marker.unlink()
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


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
        reason = getattr(exc, "strerror", None) or " ".join(str(exc).split())[:160]
        if "errno = 27" in str(exc) or getattr(exc, "errno", None) == 27:
            reason = "file too large (a file-size limit)"
        elif "errno = 28" in str(exc) or getattr(exc, "errno", None) == 28:
            reason = "no space left on the device"
        raise OutputError(f"writing {path} failed: {reason}; no partial file is left: free space, or choose another "
                          "--out") from None


def _result_numbers(result) -> dict:
    """Manifest numbers of a result: convergence, the force model's amplitudes (T0, K_A; or E), and the
    parameters the data do not determine (``flags``: name=on_bound/not_identified)."""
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


def _up_to_date(task: Task, out_dir: Path, config_hash: str) -> bool:
    out = out_dir / f"{task.name}.nc"
    if not out.exists() or task.error:
        return False
    attrs = stored_input(out)
    return attrs.get("batch_input_hash") == task.input_hash and attrs.get("batch_config_hash") == config_hash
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

            row.update(_result_numbers(load_result(out)))
        except Exception as exc:  # a damaged result: refit it
            print(f"note: {out} cannot be read ({_describe(exc)}); refitting it", file=sys.stderr)
            return None
    return row


def _progress_bar(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled or total == 0:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        print("note: no progress bar: tqdm is not installed (pip install tqdm)", file=sys.stderr)
        return None
    return tqdm(total=total, desc="fits", unit="curve")


def _run_pool(todo: list[Task], submit_args: tuple, executor, jobs, on_row, out_dir: Path) -> None:
    """Run ``todo``; with our own process pool, a dead worker's curves are retried in a new pool.

    The curve that was running in the dead worker (its ``.<name>.running`` marker is left) is
    retried once, then recorded as failed; the curves still queued are retried without counting.
    If no curve was marked as running (the worker died before starting one), the curves are
    retried one at a time, so that the one that kills its worker is found.
    """
    own = executor is None
    attempts: dict[str, int] = {}
    pending, isolate = list(todo), False
    while pending:
        now, later = (pending[:1], pending[1:]) if isolate else (pending, [])
        broken = _run_round(now, submit_args, executor, jobs, on_row)
        if not broken:
            pending = later
            continue
        if not own:                 # someone else's executor: it cannot be renewed here
            for t in broken:
                on_row(t, _failed_row(t, "the executor's worker died (BrokenProcessPool)"))
            pending = later
            continue
        markers = [t for t in broken if (out_dir / _MARKER.format(t.name)).exists()]
        if not markers and not isolate:
            isolate = True          # cannot tell which curve killed the worker: one at a time
            pending = broken + later
            print(f"note: a worker process died; retrying {len(pending)} curve(s) one at a time", file=sys.stderr)
            continue
        for t in markers or broken:
            attempts[t.name] = attempts.get(t.name, 0) + 1
            with contextlib.suppress(OSError):
                (out_dir / _MARKER.format(t.name)).unlink()
        retry = []
        for t in broken:
            if attempts.get(t.name, 0) >= 2:
                on_row(t, _failed_row(t, "the worker process fitting this curve died twice (killed, or out of "
                                         "memory?); try it alone, with --points to bin it"))
            else:
                retry.append(t)
        pending = retry + later
        print(f"note: a worker process died; retrying {len(retry)} curve(s) in a new pool", file=sys.stderr)


def _failed_row(t: Task, error: str) -> dict:
    return {"name": t.name, "input": t.input, "input_id": _input_id(t), "index": "" if t.index is None else t.index,
            "input_hash": t.input_hash, "config_hash": t.config_hash, "status": "failed", "error": error}


def _workers_for(jobs: int | None, n: int) -> int:
    """Processes a pool of ``jobs`` (None: the CPU count) needs for ``n`` curves: never more than the curves."""
    return max(1, min(jobs or os.cpu_count() or 1, n))


def _end_workers(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a process pool now: terminate its workers (SIGTERM, then SIGKILL) and wait until they are gone."""
    procs = list(dict(getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    end = time.monotonic() + 5.0
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.1, end - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(2.0)
    with contextlib.suppress(Exception):
        pool.shutdown(wait=False, cancel_futures=True)


def _run_round(tasks: list[Task], submit_args: tuple, executor, jobs, on_row) -> list[Task]:
    """Run ``tasks`` on ``executor`` (None: a new process pool; INLINE: here, in turn); report rows; return
    those of a broken pool.  On an interrupt the queued tasks are cancelled and our own pool's workers ended."""
    if executor == INLINE:
        for t in tasks:
            on_row(t, _run_task(t, *submit_args))
        return []
    own = executor is None
    pool = executor or cf.ProcessPoolExecutor(max_workers=_workers_for(jobs, len(tasks)), initializer=_worker_init)
    broken: list[Task] = []
    futures: dict = {}
    try:
        for t in tasks:
            futures[pool.submit(_run_task, t, *submit_args)] = t
        for fut in cf.as_completed(futures):
            t = futures[fut]
            try:
                row = fut.result()
            except BrokenProcessPool:
                broken.append(t)
                continue
            except Exception as exc:  # the worker itself failed: record and go on
                row = _failed_row(t, f"worker failed: {_describe(exc)}")
            on_row(t, row)
    except BaseException:
        for fut in futures:
            fut.cancel()
        if own:
            _end_workers(pool)
        raise
    if own:
        pool.shutdown(wait=True, cancel_futures=True)
    return broken


def fit_many(curves_or_paths, *, out_dir, executor: cf.Executor | str | None = None, jobs: int | None = None,
             resume: bool = True, seed: int = 0, progress: bool | None = None,
             load_kwargs: dict | Callable[[Path], dict] | None = None, before_fit: Callable | None = None,
             after_fit: Callable | None = None, on_row: Callable | None = None, on_plan: Callable | None = None,
             fit_progress: bool = False, **fit_kwargs) -> list[dict]:
    """Fit many curves; write one netCDF result each and a manifest.

    Parameters
    ----------
    curves_or_paths : iterable of ForceCurve or path
        Files may be force maps: every curve in them is fitted.  A file given twice is fitted once;
        the output folder's own outputs (manifest, results, summaries, plots) are skipped.
    out_dir : str or Path
        Folder for ``<name>.nc`` and ``manifest.csv``; checked to be writable before any fit.
        Names follow :func:`assign_names`.
    executor : concurrent.futures.Executor or "inline", optional
        Where to run the fits (e.g. a Dask client's ``get_executor()``; :data:`INLINE`: in this
        process, one after another); default: a ``ProcessPoolExecutor`` with ``jobs`` workers.
    jobs : int, optional
        Workers of the default pool (default: the number of CPUs); never more than the curves to fit.
    resume : bool
        Skip curves whose result exists with the same input hash, settings and base seed.
    seed : int
        Base seed; each curve's seed also depends on its content (:func:`task_seed`).
    progress : bool, optional
        Progress bar (tqdm; none, with a note, if it is not installed); default: when stderr is a terminal.
    load_kwargs : dict or callable, optional
        Passed to :func:`bayes_ves.load_curve` (spring_constant, settings, ...); a callable gets
        each file's path and returns its keywords.
    before_fit, after_fit : callable, optional
        ``before_fit(task, curve)`` before each fit and ``after_fit(task, result, path)`` after its
        result is written, in the process that fits (picklable for a process pool).
    on_row : callable, optional
        ``on_row(task, row)`` in this process for each curve's manifest row, as it is recorded (also
        for the curves skipped as up to date).
    fit_progress : bool
        Each fit's own progress bar (:func:`bayes_ves.fit`'s ``progress``; for inline runs).
    on_plan : callable, optional
        ``on_plan(plan)`` once the curves are known, before any fit, with a dict: ``tasks`` (all),
        ``todo`` (to fit), ``up_to_date`` (count), ``workers`` (processes used; 1 for inline),
        ``notes`` (for the user; printed to stderr when there is no ``on_plan``).
    **fit_kwargs
        Passed to :func:`bayes_ves.fit` (radius, indenter, noise, ...).

    Returns
    -------
    list of dict
        This run's manifest rows, in input order (``manifest.csv`` also keeps earlier runs' other rows).
        A row of an input that could not be read has ``row["unreadable"]`` True.

    Raises
    ------
    OutputError
        ``out_dir`` cannot be created or written.
    BadValueError
        ``jobs`` < 1, ``seed`` among the fit keywords, or no curves.
    Interrupted
        On a KeyboardInterrupt (or the command line's SIGTERM): the workers of the default pool
        were ended and every result written is recorded in the manifest; a rerun resumes.
    """
    if jobs is not None and (not isinstance(jobs, int | np.integer) or jobs < 1):
        raise BadValueError(f"jobs={jobs!r} (CLI --jobs) must be a whole number >= 1 (processes to fit on)")
    if "seed" in fit_kwargs:
        raise BadValueError("pass the base seed as fit_many(seed=...); each curve's seed derives from it")
    if isinstance(executor, str) and executor != INLINE:
        raise BadValueError(f"executor={executor!r}: expected a concurrent.futures.Executor, None (a process "
                            f"pool) or {INLINE!r}")
    out_dir = check_output_folder(out_dir)
    seed = 0 if seed is None else int(seed)
    if fit_progress:
        fit_kwargs = {**fit_kwargs, "progress": True}
    with folder_lock(out_dir) as removed:
        if removed:
            print(f"note: removed {len(removed)} temporary file(s) left by an interrupted run in {out_dir}",
                  file=sys.stderr)
        tasks, notes = _tasks(curves_or_paths, load_kwargs, out_dir)
        if not tasks:
            raise BadValueError("fit_many got no curves" + (f" ({'; '.join(notes)})" if notes else ""))
        configs: dict[str, str] = {}
        for k, t in enumerate(tasks):
            key = repr(t.load_kwargs)
            if key not in configs:
                configs[key] = _config_hash(fit_kwargs, t.load_kwargs or {}, seed)
            tasks[k] = dataclasses.replace(t, config_hash=configs[key])
        tasks, more = assign_names(tasks, out_dir)
        notes += more
        manifest = out_dir / "manifest.csv"
        previous = {r["name"]: r for r in read_manifest(manifest)}
        rows: dict[str, dict] = {}
        todo = []
        for t in tasks:
            row = _up_to_date_row(t, out_dir, previous.get(t.name)) if resume and _up_to_date(t, out_dir) else None
            if row is None:
                todo.append(t)
                if (out_dir / f"{t.name}.nc").exists() and not t.error:
                    notes.append(f"replacing {out_dir / (t.name + '.nc')} (an earlier fit of the same input)")
            else:
                rows[t.name] = row
        order = [t.name for t in tasks]
        workers = 1 if executor == INLINE else _workers_for(jobs, len(todo)) if executor is None else jobs
        if on_plan is not None:
            on_plan({"tasks": tasks, "todo": todo, "up_to_date": len(rows), "workers": workers, "notes": notes})
        else:
            for n in notes:
                print(f"note: {n}", file=sys.stderr)
        _merge_manifest(manifest, list(rows.values()), order)
        if on_row is not None:
            for t in tasks:
                if t.name in rows:
                    on_row(t, rows[t.name])
        bar = _progress_bar(len(todo), progress)

        def record(t, row):
            rows[t.name] = row
            _merge_manifest(manifest, [row], order)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{t.name}: {row['status']}")
            if on_row is not None:
                on_row(t, row)

        try:
            if todo:
                _run_pool(todo, (str(out_dir), fit_kwargs, seed, before_fit, after_fit), executor, jobs, record,
                          out_dir)
        except KeyboardInterrupt as exc:
            _record_finished(todo, rows, out_dir, manifest, order)
            done = sum(str(rows[t.name]["status"]).startswith("done") for t in tasks if t.name in rows)
            raise Interrupted(getattr(exc, "signum", signal.SIGINT), done=done, total=len(tasks),
                              manifest=manifest) from None
        finally:
            if bar is not None:
                bar.close()
    return [rows[t.name] for t in tasks if t.name in rows]


def _record_finished(todo: list[Task], rows: dict, out_dir: Path, manifest: Path, order: list[str]) -> None:
    """After an interrupt: record the results written whose rows never came back (a worker ended first),
    and again the rows that came back (the interrupt may have stopped their merge)."""
    found = []
    for t in todo:
        with contextlib.suppress(OSError):
            (out_dir / _MARKER.format(t.name)).unlink()
        if t.name in rows or not _up_to_date(t, out_dir):
            continue
        with contextlib.redirect_stderr(io.StringIO()):
            row = _up_to_date_row(t, out_dir, None, status="done")
        if row is not None:
            rows[t.name] = row
            found.append(row)
    _merge_manifest(manifest, list(rows.values()), order)


def amplitudes_present(rows: list[dict]) -> list[str]:
    """The force-model amplitudes (T0, K_A; or E) the manifest rows carry numbers for."""
    return [a for a in AMPLITUDES if any(str(r.get(f"{a}_mean", "")).strip() not in ("", "nan") for r in rows)]


def summary_table(rows: list[dict]) -> str:
    """A printable table of a batch's manifest rows (the amplitudes in display units)."""
    amps = amplitudes_present(rows) or ["T0", "K_A"]      # no fit done yet: the tension model's
    cols = {a: f"{a} [{display(a)[0]}]" for a in amps}
    head = f"{'curve':28s} {'status':18s} " + " ".join(f"{c:>18s}" for c in cols.values()) + \
        f" {'r_hat':>6s} {'s':>6s}  flags"
    lines = [head, "-" * len(head)]

    def num(r, key, scale=1.0, fmt=".3g"):
        v = r.get(key, "")
        try:
            return format(float(v) * scale, fmt) if v not in ("", None) and not math.isnan(float(v)) else "-"
        except (TypeError, ValueError):
            return "-"

    for r in rows:
        vals = []
        for a in amps:
            scale = display(a)[1]
            vals.append(f"{num(r, f'{a}_mean', scale)} ± {num(r, f'{a}_sd', scale, '.2g')}")
        lines.append(f"{str(r['name'])[:28]:28s} {str(r['status'])[:18]:18s} " + " ".join(f"{v:>18s}" for v in vals)
                     + f" {num(r, 'r_hat_max', 1.0, '.3f'):>6s} {num(r, 'seconds', 1.0, '.1f'):>6s}"
                     + (f"  {r['flags']}" if r.get("flags") else ""))
        if str(r.get("status", "")).startswith("failed"):
            lines.append(f"    error: {r.get('error', '')}")
    done = sum(str(r.get("status", "")).startswith("done") for r in rows)
    lines.append(f"{done} of {len(rows)} curves done, {len(rows) - done} failed")
    return "\n".join(lines)


def plot_map(rows: list[dict], *, parameter: str = "K_A", ax=None):
    """A force map's fitted parameter (an amplitude: T0, K_A or E) at each curve's position (squares), in µm.

    Returns
    -------
    ax : matplotlib Axes
    """
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 4.2))
    pts = [(float(r["position_x"]), float(r["position_y"]), float(r[f"{parameter}_mean"])) for r in rows
           if str(r.get("status", "")).startswith("done") and r.get("position_x") not in ("", None)
           and str(r.get(f"{parameter}_mean", "")).strip() not in ("", "nan")]
    if not pts:
        raise BadValueError(f"no fitted curves with positions and a value of {parameter}: not a force map, or "
                            f"{parameter} is not a parameter of these fits")
    x, y, v = (np.array(c) for c in zip(*pts, strict=True))
    _, scale, label = display(parameter)
    sc = ax.scatter(x * 1e6, y * 1e6, c=v * scale, marker="s", s=400, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label=label)
    ax.set(xlabel="x [µm]", ylabel="y [µm]", aspect="equal")
    return ax
