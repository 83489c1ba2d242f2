"""Batch fitting: many curves and force maps, in parallel, resumable, nothing lost.

:func:`fit_many` fits each curve in its own task on a ``concurrent.futures``
executor - by default a local process pool; a Dask cluster works through
``distributed.Client(...).get_executor()`` (install ``bayes_ves[dask]``)::

    from distributed import Client, LocalCluster
    with Client(LocalCluster(n_workers=4)) as client:
        fit_many(paths, out_dir="results", executor=client.get_executor())

Each result is written atomically (temporary file, then rename) as
``<name>.nc``.  Names are unique and do not depend on the input order: a
file's stem, with as many parent folders as it takes to tell files of the
same stem apart (``a/c.csv``, ``b/c.csv`` -> ``a__c``, ``b__c``), and
``_idx003`` for curve 3 of a force map.  A result file made from a different
input (its stored input path) is never overwritten: the new result gets a
parent-qualified or hashed name.

``manifest.csv`` lists input, status, timing, diagnostics and the error of
failures; it is merged, never truncated (rows of curves not in this run
stay), under a lock (``.manifest.lock``, ``fcntl.flock``) so that two batches
writing into one folder keep both their rows.  A failing curve never stops the
batch.  On a rerun, a curve whose result exists and was made from the same
input content (SHA-256) with the same fit settings is skipped (its row keeps
the result's numbers); changed input or settings are refitted.  Seeds are
derived from the base seed and the curve's content, so results do not depend
on order or worker count.

Faults: the output folder is checked to be writable before any fit;
temporary files of killed runs (``.<name>.*.tmp``) are removed when a batch
starts and no other batch is running in the folder; if a worker process dies
(killed, out of memory), the curves still queued are retried in a new pool and
the curve that was running is retried once, then recorded as failed.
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
import sys
import time
import traceback
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._version import __version__
from .config import ModelSpec, SamplerSettings, canonical_hash
from .data import ForceCurve
from .errors import BadValueError, OutputError
from .fileio import atomic_write
from .models import FORCE_MODELS
from .parameters import RADIUS_PRIOR_TEXT, display

__all__ = [
    "FAILED_WRITES",
    "MANIFEST_COLUMNS",
    "Task",
    "amplitudes_present",
    "check_output_folder",
    "clean_stale_temporaries",
    "curve_index",
    "fit_many",
    "folder_lock",
    "free_name",
    "input_parents",
    "map_name",
    "plot_map",
    "read_manifest",
    "result_names",
    "stored_input",
    "summary_table",
    "write_result",
]

#: Amplitude parameters of every force model: their means and sds go into the manifest.
AMPLITUDES = tuple(dict.fromkeys(a for m in FORCE_MODELS.values() for a in m.amplitudes))
MANIFEST_COLUMNS = ["name", "input", "index", "status", "seconds", "output", "converged", "n_steps", "r_hat_max",
                    "ess_bulk_min", *(f"{a}_{s}" for a in AMPLITUDES for s in ("mean", "sd")), "flags", "position_x",
                    "position_y", "input_hash", "config_hash", "error"]

#: Exceptions of result writes that failed midway.  They are kept alive on purpose: after a failed
#: write, h5netcdf's File object is left open on a broken HDF5 file, and its finaliser (close ->
#: flush) crashes the process with a segmentation fault in HDF5.  Holding the exception keeps that
#: object from being finalised; the CLI then ends with os._exit (a pool worker always does).
#: The real fix belongs in FitResult.to_netcdf: serialise to memory, then write the bytes.
FAILED_WRITES: list[BaseException] = []

_TMP_PATTERN = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")      # atomic_write: mkstemp(prefix=".<name>.", ".tmp")
_MARKER = ".{}.running"


@dataclass(frozen=True)
class Task:
    """One curve to fit: a file (with an index into a force map) or an in-memory curve."""

    name: str
    input: str
    index: int | None
    input_hash: str
    curve: ForceCurve | None = None
    error: str = ""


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


def _config_hash(fit_kwargs: dict, load_kwargs: dict) -> str:
    """Hash of the settings: the fit's :class:`~bayes_ves.config.ModelSpec` and
    :class:`~bayes_ves.config.SamplerSettings` built from the keywords (so equal settings hash
    equally however they were spelled, e.g. radius "11.4um" and 11.4e-6, or a default given
    explicitly), and the loading options, through their canonical data."""
    spec_keys = {f.name for f in dataclasses.fields(ModelSpec)}
    run_keys = {f.name for f in dataclasses.fields(SamplerSettings)}
    unknown = sorted(set(fit_kwargs) - spec_keys - run_keys - {"progress"})
    if unknown:
        raise BadValueError(f"fit_many: unknown fit keyword(s) {unknown}; the keywords of bayes_ves.fit are "
                            f"{sorted(spec_keys | run_keys)}")
    spec = ModelSpec(**{k: v for k, v in fit_kwargs.items() if k in spec_keys})
    settings = SamplerSettings(**{k: v for k, v in fit_kwargs.items() if k in run_keys})
    return canonical_hash({"model": spec, "sampler": settings, "load": load_kwargs, "version": __version__})


def _safe(text: str) -> str:
    return re.sub(r"[^\w.+-]", "_", text) or "_"


def result_names(paths) -> dict[Path, str]:
    """A unique, input-order independent result name for each path.

    A file's stem; files sharing a stem get as many parent folders as it takes to
    tell them apart, joined by ``__`` (``a/c.csv`` and ``b/c.csv`` -> ``a__c``,
    ``b__c``); paths that still collide (``c.csv`` and ``c.txt``) get the suffix too.

    Parameters
    ----------
    paths : iterable of path
        Duplicates (the same resolved path) get one entry.

    Returns
    -------
    dict
        Resolved path -> name.
    """
    resolved = sorted({Path(p).resolve() for p in paths})
    names = {p: _safe(p.stem) for p in resolved}
    by_stem: dict[str, list[Path]] = {}
    for p in resolved:
        by_stem.setdefault(names[p], []).append(p)
    for group in by_stem.values():
        if len(group) < 2:
            continue
        depth = max(len(p.parts) for p in group)
        for k in range(1, depth + 1):
            cand = {p: "__".join(_safe(x) for x in (*p.parts[-1 - k:-1], p.stem)) for p in group}
            if len(set(cand.values())) == len(group):
                break
        if len(set(cand.values())) < len(group):
            cand = {p: f"{cand[p]}__{_safe(p.suffix.lstrip('.'))}" for p in group}
        names.update(cand)
    return names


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


def free_name(out_dir: Path, name: str, input_id: str, parents: tuple[str, ...] = ()) -> tuple[str, bool]:
    """A result name in ``out_dir`` not taken by a result of another input.

    Returns
    -------
    (name, replaces) : (str, bool)
        ``replaces`` is True when ``<name>.nc`` exists and holds an earlier fit of the same input.
    """
    candidates = [name] + ["__".join((*parents[len(parents) - k:], name)) for k in range(1, len(parents) + 1)]
    candidates.append(f"{name}__{hashlib.sha256(input_id.encode()).hexdigest()[:8]}")
    for cand in candidates:
        path = out_dir / f"{cand}.nc"
        if not path.exists():
            return cand, False
        stored = stored_input(path).get("input_path")
        if stored is None or stored == input_id:   # ours, or written before input paths were recorded
            return cand, True
    raise OutputError(f"{out_dir}: result names {candidates} are all taken by fits of other inputs; "
                      "choose another --out")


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
    from .loading import load_curve

    try:
        digest = _hash_file(path)
        loaded = load_curve(path, **load_kwargs)
    except Exception as exc:  # any reading failure is this file's failure, recorded, never the batch's
        return [Task(name, str(path), None, "unreadable", error=_describe(exc))]
    if isinstance(loaded, list):
        return [Task(map_name(name, k), str(path), k, f"{digest}:{k}") for k in range(len(loaded))]
    index = curve_index(loaded)
    if index is not None:
        return [Task(map_name(name, index), str(path), None, f"{digest}:{index}")]
    return [Task(name, str(path), None, digest)]


def curve_index(curve: ForceCurve) -> int | None:
    """The force-map index of a curve (its source ends in ``#k``), None for a single-curve file."""
    m = re.search(r"#(\d+)$", curve.source or "")
    return int(m.group(1)) if m else None


def input_parents(path: str | Path) -> tuple[str, ...]:
    """The parent folders of a file, outermost first, as used in result names (see :func:`free_name`)."""
    return tuple(_safe(x) for x in Path(path).resolve().parts[1:-1])


def _describe(exc: BaseException) -> str:
    """An error's message for a manifest row or the terminal (the type only when it is not ours)."""
    from .errors import BayesVesError

    if isinstance(exc, BayesVesError | ValueError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _tasks(items, load_kwargs) -> list[Task]:
    items = list(items)
    paths = [Path(i) for i in items if not isinstance(i, ForceCurve)]
    names = result_names(paths)
    tasks, seen = [], set()
    for item in items:
        if isinstance(item, ForceCurve):
            digest = _hash_curve(item)
            stem = _safe(Path(item.source).stem) if item.source else "curve"
            tasks.append(Task(stem, item.source or "<memory>", None, digest, item))
            continue
        key = Path(item).resolve()
        if key in seen:
            print(f"note: {item} is given twice; fitted once", file=sys.stderr)
            continue
        seen.add(key)
        tasks.extend(_file_tasks(Path(item), names[key], load_kwargs))
    counts: dict[str, int] = {}
    for t in tasks:
        counts[t.name] = counts.get(t.name, 0) + 1
    # in-memory curves of one name: told apart by their content, so the name does not depend on the order
    return [Task(f"{t.name}__{t.input_hash[:8]}", t.input, t.index, t.input_hash, t.curve) if counts[t.name] > 1
            else t for t in tasks]


def _input_id(task: Task) -> str:
    """What identifies a task's input across runs: its resolved path (and map index), or a curve's content."""
    if task.curve is not None:
        return f"curve:{task.input_hash}"
    base = str(Path(task.input).resolve())
    m = re.search(r":(\d+)$", task.input_hash)
    return f"{base}#{int(m.group(1))}" if m else base


def _run_task(task: Task, out_dir: str, fit_kwargs: dict, load_kwargs: dict, config_hash: str,
              base_seed: int) -> dict:
    """Fit one curve and write its result; never raises (runs in a worker process)."""
    import warnings

    from .loading import load_curve
    from .sampling import fit

    t0 = time.perf_counter()
    row = {"name": task.name, "input": task.input, "index": "" if task.index is None else task.index,
           "input_hash": task.input_hash, "config_hash": config_hash, "status": "failed", "error": ""}
    marker = Path(out_dir) / _MARKER.format(task.name)
    try:
        marker.touch()
    except OSError:
        pass
    try:
        if task.error:
            raise BadValueError(task.error)
        curve = task.curve
        if curve is None:
            curve = load_curve(task.input, **load_kwargs)
            if isinstance(curve, list):
                curve = curve[task.index]
        radius = fit_kwargs.get("radius", "from curve")
        if isinstance(radius, str) and radius == "from curve" and curve.radius is None:
            raise BadValueError(f"{curve.source or task.name} holds no vesicle radius: give the measured radius, "
                                f"e.g. --radius 11.4um, or --radius unknown to sample it ({RADIUS_PRIOR_TEXT})")
        seed = (int(task.input_hash[:12], 16) ^ base_seed) % (2**31 - 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fit(curve, seed=seed, **fit_kwargs)
        result.datatree.attrs["batch_input_hash"] = task.input_hash
        result.datatree.attrs["batch_config_hash"] = config_hash
        result.datatree.attrs["input_hash"] = task.input_hash
        result.datatree.attrs["input_path"] = _input_id(task)
        out = write_result(result, Path(out_dir) / f"{task.name}.nc")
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
    row = {"converged": d["converged"], "n_steps": d["n_steps"], "r_hat_max": float(s["r_hat"].max()),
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


def _up_to_date_row(task: Task, out_dir: Path, previous: dict | None) -> dict | None:
    """The manifest row of a curve skipped as up to date, with its numbers (from the result if need be).

    None if the numbers are needed and the result cannot be read (damaged): it is refitted.
    """
    out = out_dir / f"{task.name}.nc"
    row = dict(previous or {"name": task.name, "input": task.input, "output": str(out),
                            "index": "" if task.index is None else task.index, "input_hash": task.input_hash})
    row["status"] = "done (up to date)"
    if all(str(row.get(f"{a}_mean", "")).strip() in ("", "nan") for a in AMPLITUDES):
        try:
            from .results import load_result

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


def _claim_names(tasks: list[Task], out_dir: Path) -> tuple[list[Task], list[str]]:
    """Rename tasks whose ``<name>.nc`` holds a fit of another input; returns (tasks, notes)."""
    out, notes, taken = [], [], {t.name for t in tasks}
    for t in tasks:
        parents = () if t.curve is not None else input_parents(t.input)
        name, _ = free_name(out_dir, t.name, _input_id(t), parents)
        if name != t.name:
            if name in taken:
                name = f"{t.name}__{hashlib.sha256(_input_id(t).encode()).hexdigest()[:8]}"
            notes.append(f"{out_dir / (t.name + '.nc')} holds the fit of another input: {t.input} is written "
                         f"as {name}.nc")
            taken.add(name)
            t = Task(name, t.input, t.index, t.input_hash, t.curve, t.error)
        out.append(t)
    return out, notes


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
        broken = _run_round(now, submit_args, executor if not own else None, jobs, on_row)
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
    return {"name": t.name, "input": t.input, "index": "" if t.index is None else t.index,
            "input_hash": t.input_hash, "status": "failed", "error": error}


def _run_round(tasks: list[Task], submit_args: tuple, executor, jobs, on_row) -> list[Task]:
    """Submit ``tasks`` to ``executor`` (None: a new process pool); report rows; return those of a broken pool."""
    pool = executor or cf.ProcessPoolExecutor(max_workers=jobs or os.cpu_count() or 1)
    broken: list[Task] = []
    try:
        futures = {pool.submit(_run_task, t, *submit_args): t for t in tasks}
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
    finally:
        if executor is None:
            pool.shutdown(wait=True, cancel_futures=True)
    return broken


def fit_many(curves_or_paths, *, out_dir, executor: cf.Executor | None = None, jobs: int | None = None,
             resume: bool = True, seed: int = 0, progress: bool | None = None, load_kwargs: dict | None = None,
             **fit_kwargs) -> list[dict]:
    """Fit many curves; write one netCDF result each and a manifest.

    Parameters
    ----------
    curves_or_paths : iterable of ForceCurve or path
        Files may be force maps: every curve in them is fitted.  A file given twice is fitted once.
    out_dir : str or Path
        Folder for ``<name>.nc`` and ``manifest.csv``; checked to be writable before any fit.
    executor : concurrent.futures.Executor, optional
        Where to run the fits (e.g. a Dask client's ``get_executor()``);
        default: a ``ProcessPoolExecutor`` with ``jobs`` workers.
    jobs : int, optional
        Workers of the default pool (default: the number of CPUs).
    resume : bool
        Skip curves whose result exists with the same input hash and settings.
    seed : int
        Base seed; each curve's seed also depends on its content.
    progress : bool, optional
        Progress bar (tqdm; none, with a note, if it is not installed); default: when stderr is a terminal.
    load_kwargs : dict, optional
        Passed to :func:`bayes_ves.load_curve` (spring_constant, settings, ...).
    **fit_kwargs
        Passed to :func:`bayes_ves.fit` (radius, indenter, noise, ...).

    Returns
    -------
    list of dict
        This run's manifest rows, in input order (``manifest.csv`` also keeps earlier runs' other rows).

    Raises
    ------
    OutputError
        ``out_dir`` cannot be created or written.
    BadValueError
        ``jobs`` < 1, ``seed`` among the fit keywords, or no curves.
    """
    if jobs is not None and (not isinstance(jobs, int | np.integer) or jobs < 1):
        raise BadValueError(f"jobs={jobs!r} (CLI --jobs) must be a whole number >= 1 (processes to fit on)")
    if "seed" in fit_kwargs:
        raise BadValueError("pass the base seed as fit_many(seed=...); each curve's seed derives from it")
    out_dir = check_output_folder(out_dir)
    load_kwargs = dict(load_kwargs or {})
    config = _config_hash(fit_kwargs, load_kwargs)
    with folder_lock(out_dir) as removed:
        if removed:
            print(f"note: removed {len(removed)} temporary file(s) left by an interrupted run in {out_dir}",
                  file=sys.stderr)
        tasks = _tasks(curves_or_paths, load_kwargs)
        if not tasks:
            raise BadValueError("fit_many got no curves")
        tasks, notes = _claim_names(tasks, out_dir)
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        manifest = out_dir / "manifest.csv"
        previous = {r["name"]: r for r in read_manifest(manifest)}
        rows: dict[str, dict] = {}
        todo = []
        for t in tasks:
            row = _up_to_date_row(t, out_dir, previous.get(t.name)) if resume and _up_to_date(t, out_dir, config) \
                else None
            if row is None:
                todo.append(t)
            else:
                rows[t.name] = row
        order = [t.name for t in tasks]
        _merge_manifest(manifest, list(rows.values()), order)
        bar = _progress_bar(len(todo), progress)

        def on_row(t, row):
            rows[t.name] = row
            _merge_manifest(manifest, [row], order)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{t.name}: {row['status']}")

        try:
            if todo:
                _run_pool(todo, (str(out_dir), fit_kwargs, load_kwargs, config, seed), executor, jobs, on_row,
                          out_dir)
        finally:
            if bar is not None:
                bar.close()
    return [rows[t.name] for t in tasks if t.name in rows]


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
