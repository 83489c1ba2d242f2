"""Batch fitting: many curves and force maps, in parallel, resumable, nothing lost.

:func:`fit_many` fits each curve in its own task on a ``concurrent.futures``
executor - by default a local process pool; ``executor="inline"`` fits one
curve after another in this process (what ``bayes-ves fit`` does without
``--jobs``); a Dask cluster works through ``distributed.Client(...).get_executor()``
(install ``bayes_ves[dask]``)::

    from distributed import Client, LocalCluster
    with Client(LocalCluster(n_workers=4)) as client:
        fit_many(paths, out_dir="results", executor=client.get_executor())

The folder it writes into follows :mod:`bayes_ves.batch.folder`, the one folder protocol (names,
manifest, resume, atomic writes) that the command line shares.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import io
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
from pathlib import Path

import numpy as np

from bayes_ves.batch.folder import (
    _MARKER,
    Task,
    _config_hash,
    _describe,
    _hash_curve,
    _hash_file,
    _input_id,
    _merge_manifest,
    _own_output,
    _records,
    _safe,
    _up_to_date,
    _up_to_date_row,
    amplitudes_present,
    assign_names,
    check_output_folder,
    folder_lock,
    manifest_numbers,
    map_name,
    read_manifest,
    task_seed,
    write_result,
)
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError
from bayes_ves.priors.parameters import RADIUS_PRIOR_TEXT, display

__all__ = ['INLINE', 'Interrupted', 'curve_index', 'file_tasks', 'fit_many', 'summary_table']


#: ``fit_many(executor=INLINE)``: fit in this process, one curve after another.
INLINE = "inline"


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


def file_tasks(path: Path, name: str, load_kwargs: dict) -> list[Task]:
    """The tasks of one input file, before :func:`~bayes_ves.batch.folder.assign_names` qualifies their names.

    Parameters
    ----------
    path : Path
        A curve file or a force map.
    name : str
        The plain name (the file's stem); a force map's curves get ``<name>_<k>`` (:func:`map_name`).
    load_kwargs : dict
        Keywords of :func:`bayes_ves.load_curve` for this file.

    Returns
    -------
    list of Task
        One, or one per curve of a force map; an unreadable file gives one task that fails with the reason.
    """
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
    repeats: dict = {}                        # key -> [how it is named, times given]

    def again(key, label):
        repeats.setdefault(key, [label, 1])[1] += 1

    for item in items:
        if isinstance(item, ForceCurve):
            digest = _hash_curve(item)
            if f"curve:{digest}" in seen:
                again(f"curve:{digest}", item.source or "an in-memory curve")
                continue
            seen.add(f"curve:{digest}")
            stem = _safe(Path(item.source).stem) if item.source else "curve"
            tasks.append(Task(stem, item.source or "<memory>", None, digest, item, load_kwargs={}))
            continue
        key = Path(item).resolve()
        if key in seen:
            again(key, str(item))
            continue
        seen.add(key)
        if _own_output(key, out_dir, set(recorded) | {_safe(key.stem)}):
            notes.append(f"{item} is an output of bayes-ves in the output folder, not a curve: skipped")
            continue
        tasks.extend(file_tasks(Path(item), _safe(Path(item).stem), dict(loader(Path(item)))))
    for label, times in repeats.values():
        notes.append(f"{label} is given {'twice' if times == 2 else f'{times} times'}; fitted once")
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
        row.update(manifest_numbers(result))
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
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
        raise BadValueError(f"seed={seed!r}: expected the base seed, a non-negative integer (as fit takes)")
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
                    notes.append(f"refitting {out_dir / (t.name + '.nc')} (an earlier fit of the same input): "
                                 "replaced when the new fit succeeds, kept if it fails")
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
            kept = previous.get(t.name)
            if (row["status"] == "failed" and kept is not None and str(kept.get("status", "")).startswith("done")
                    and (out_dir / f"{t.name}.nc").exists()):
                # a failed refit leaves the earlier result (writes are atomic), and its row stays with it
                row = {**row, "error": f"{row['error']}; the earlier result {t.name}.nc is kept"}
                _merge_manifest(manifest, [kept], order)
            else:
                _merge_manifest(manifest, [row], order)
            rows[t.name] = row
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



def _cut(name: str, width: int) -> str:
    """``name`` in at most ``width`` characters: its start and its end (a force map's curves differ in their end,
    ``..._map2x2#3``), an ellipsis between."""
    if len(name) <= width:
        return name
    tail = max(6, width // 3)
    return name[:width - tail - 1] + "…" + name[-tail:]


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
        lines.append(f"{_cut(str(r['name']), 28):28s} {str(r['status'])[:18]:18s} "
                     + " ".join(f"{v:>18s}" for v in vals)
                     + f" {num(r, 'r_hat_max', 1.0, '.3f'):>6s} {num(r, 'seconds', 1.0, '.1f'):>6s}"
                     + (f"  {r['flags']}" if r.get("flags") else ""))
        if str(r.get("status", "")).startswith("failed"):
            lines.append(f"    error: {r.get('error', '')}")
    done = sum(str(r.get("status", "")).startswith("done") for r in rows)
    lines.append(f"{done} of {len(rows)} curves done, {len(rows) - done} failed")
    return "\n".join(lines)
