"""Batch fitting: many curves and force maps, in parallel, resumable, nothing lost.

:func:`fit_many` fits each curve in its own task on a ``concurrent.futures``
executor - by default a local process pool; a Dask cluster works through
``distributed.Client(...).get_executor()`` (install ``bayes_ves[dask]``)::

    from distributed import Client, LocalCluster
    with Client(LocalCluster(n_workers=4)) as client:
        fit_many(paths, out_dir="results", executor=client.get_executor())

Each result is written atomically (temporary file, then rename) as
``<name>.nc``; ``manifest.csv`` (rewritten atomically after every task) lists
input, status, timing, diagnostics and the error of failures.  A failing curve
never stops the batch.  On a rerun, a curve whose result exists and was made
from the same input content (SHA-256) with the same fit settings is skipped;
changed input or settings are refitted.  Seeds are derived from the base seed
and the curve's content, so results do not depend on order or worker count.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import io
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._version import __version__
from .data import ForceCurve
from .fileio import atomic_write
from .models import FORCE_MODELS

__all__ = ["MANIFEST_COLUMNS", "Task", "fit_many", "plot_map", "read_manifest", "summary_table"]

#: Amplitude parameters of every force model: their means and sds go into the manifest.
AMPLITUDES = tuple(dict.fromkeys(a for m in FORCE_MODELS.values() for a in m.amplitudes))
MANIFEST_COLUMNS = ["name", "input", "index", "status", "seconds", "output", "converged", "n_steps", "r_hat_max",
                    "ess_bulk_min", *(f"{a}_{s}" for a in AMPLITUDES for s in ("mean", "sd")), "position_x",
                    "position_y", "input_hash", "config_hash", "error"]


@dataclass(frozen=True)
class Task:
    """One curve to fit: a file (with an index into a force map) or an in-memory curve."""

    name: str
    input: str
    index: int | None
    input_hash: str
    curve: ForceCurve | None = None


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
    blob = json.dumps({"fit": fit_kwargs, "load": load_kwargs, "version": __version__}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


def _tasks(items, load_kwargs) -> list[Task]:
    from .loading import load_curve

    tasks, used = [], set()

    def unique(name):
        base, k = name, 1
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        return name

    for item in items:
        if isinstance(item, ForceCurve):
            stem = Path(item.source).stem if item.source else "curve"
            tasks.append(Task(unique(stem), item.source or "<memory>", None, _hash_curve(item), item))
            continue
        path = Path(item)
        try:
            digest = _hash_file(path)
            loaded = load_curve(path, **load_kwargs)
        except (OSError, ValueError) as exc:
            tasks.append(Task(unique(path.stem), str(path), None, f"unreadable:{exc}"))
            continue
        if isinstance(loaded, list):
            for k in range(len(loaded)):
                tasks.append(Task(unique(f"{path.stem}_{k:03d}"), str(path), k, f"{digest}:{k}"))
        else:
            tasks.append(Task(unique(path.stem), str(path), None, digest))
    return tasks


def _run_task(task: Task, out_dir: str, fit_kwargs: dict, load_kwargs: dict, config_hash: str,
              base_seed: int) -> dict:
    """Fit one curve and write its result; never raises (runs in a worker process)."""
    import warnings

    from .loading import load_curve
    from .sampling import fit

    t0 = time.perf_counter()
    row = {"name": task.name, "input": task.input, "index": "" if task.index is None else task.index,
           "input_hash": task.input_hash, "config_hash": config_hash, "status": "failed", "error": ""}
    try:
        if task.input_hash.startswith("unreadable:"):
            raise ValueError(task.input_hash[len("unreadable:"):])
        curve = task.curve
        if curve is None:
            curve = load_curve(task.input, **load_kwargs)
            if isinstance(curve, list):
                curve = curve[task.index]
        seed = (int(task.input_hash[:12], 16) ^ base_seed) % (2**31 - 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fit(curve, seed=seed, **fit_kwargs)
        result.datatree.attrs["batch_input_hash"] = task.input_hash
        result.datatree.attrs["batch_config_hash"] = config_hash
        out = Path(out_dir) / f"{task.name}.nc"
        result.to_netcdf(out)
        s, d = result.summary, result.diagnostics
        row.update({
            "status": "done", "output": str(out), "converged": d["converged"], "n_steps": d["n_steps"],
            "r_hat_max": float(s["r_hat"].max()), "ess_bulk_min": float(s["ess_bulk"].min()),
            "error": "; ".join(result.warnings),
        })
        for name in AMPLITUDES:            # the force model's amplitudes (T0, K_A; or E)
            if name in s.index:
                row[f"{name}_mean"], row[f"{name}_sd"] = s.loc[name, "mean"], s.loc[name, "sd"]
        if curve.position is not None:
            row["position_x"], row["position_y"] = curve.position
    except Exception as exc:  # a failing curve must not stop the batch
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=3)
    row["seconds"] = round(time.perf_counter() - t0, 3)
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


def _up_to_date(task: Task, out_dir: Path, config_hash: str) -> bool:
    out = out_dir / f"{task.name}.nc"
    if not out.exists() or task.input_hash.startswith("unreadable:"):
        return False
    try:
        # h5netcdf directly: xarray caches open files by name and could hand back a stale
        # handle of a file that has since been replaced
        import h5netcdf

        with h5netcdf.File(out, "r") as fh:
            attrs = {k: fh.attrs[k] for k in ("batch_input_hash", "batch_config_hash") if k in fh.attrs}
    except Exception:  # a damaged result is refitted
        return False
    return attrs.get("batch_input_hash") == task.input_hash and attrs.get("batch_config_hash") == config_hash


def fit_many(curves_or_paths, *, out_dir, executor: cf.Executor | None = None, jobs: int | None = None,
             resume: bool = True, seed: int = 0, progress: bool | None = None, load_kwargs: dict | None = None,
             **fit_kwargs) -> list[dict]:
    """Fit many curves; write one netCDF result each and a manifest.

    Parameters
    ----------
    curves_or_paths : iterable of ForceCurve or path
        Files may be force maps: every curve in them is fitted.
    out_dir : str or Path
        Folder for ``<name>.nc`` and ``manifest.csv``.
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
        Progress bar (tqdm); default: when stderr is a terminal.
    load_kwargs : dict, optional
        Passed to :func:`bayes_ves.load_curve` (spring_constant, settings, ...).
    **fit_kwargs
        Passed to :func:`bayes_ves.fit` (radius, indenter, noise, ...).

    Returns
    -------
    list of dict
        The manifest rows, in input order.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    load_kwargs = dict(load_kwargs or {})
    if "seed" in fit_kwargs:
        raise ValueError("pass the base seed as fit_many(seed=...); each curve's seed derives from it")
    config = _config_hash(fit_kwargs, load_kwargs)
    tasks = _tasks(list(curves_or_paths), load_kwargs)
    if not tasks:
        raise ValueError("fit_many got no curves")
    previous = {r["name"]: r for r in read_manifest(out_dir / "manifest.csv")}
    rows: dict[str, dict] = {}
    todo = []
    for t in tasks:
        if resume and _up_to_date(t, out_dir, config):
            fallback = {"name": t.name, "input": t.input, "output": str(out_dir / f"{t.name}.nc")}
            row = dict(previous.get(t.name, fallback))
            row["status"] = "done (up to date)"
            rows[t.name] = row
        else:
            todo.append(t)
    manifest = out_dir / "manifest.csv"

    def flush():
        _write_manifest(manifest, [rows[t.name] for t in tasks if t.name in rows])

    flush()
    if progress is None:
        progress = sys.stderr.isatty()
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="fits", unit="curve")
    own = executor is None
    if own and todo:
        executor = cf.ProcessPoolExecutor(max_workers=jobs or os.cpu_count() or 1)
    try:
        futures = {executor.submit(_run_task, t, str(out_dir), fit_kwargs, load_kwargs, config, seed): t
                   for t in todo}
        for fut in cf.as_completed(futures):
            t = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # the worker itself died (e.g. killed): record and go on
                row = {"name": t.name, "input": t.input, "status": "failed", "error": f"worker failed: {exc}"}
            rows[t.name] = row
            flush()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{t.name}: {row['status']}")
    finally:
        if bar is not None:
            bar.close()
        if own and todo:
            executor.shutdown(wait=True)
    return [rows[t.name] for t in tasks]


def summary_table(rows: list[dict]) -> str:
    """A printable table of a batch's manifest rows."""
    head = f"{'curve':28s} {'status':18s} {'T0 [mN/m]':>16s} {'K_A [N/m]':>18s} {'r_hat':>6s} {'s':>6s}"
    lines = [head, "-" * len(head)]

    def num(r, key, scale=1.0, fmt=".3g"):
        v = r.get(key, "")
        try:
            return format(float(v) * scale, fmt) if v not in ("", None) and not math.isnan(float(v)) else "-"
        except (TypeError, ValueError):
            return "-"

    for r in rows:
        t0 = f"{num(r, 'T0_mean', 1e3)} ± {num(r, 'T0_sd', 1e3, '.2g')}"
        ka = f"{num(r, 'K_A_mean')} ± {num(r, 'K_A_sd', 1.0, '.2g')}"
        lines.append(f"{str(r['name'])[:28]:28s} {str(r['status'])[:18]:18s} {t0:>16s} {ka:>18s} "
                     f"{num(r, 'r_hat_max', 1.0, '.3f'):>6s} {num(r, 'seconds', 1.0, '.1f'):>6s}")
        if str(r.get("status", "")).startswith("failed"):
            lines.append(f"    error: {r.get('error', '')}")
    done = sum(str(r.get("status", "")).startswith("done") for r in rows)
    lines.append(f"{done} of {len(rows)} curves done, {len(rows) - done} failed")
    return "\n".join(lines)



def plot_map(rows: list[dict], *, parameter: str = "K_A", ax=None):
    """A force map's fitted parameter at each curve's position (squares), in µm.

    Returns
    -------
    ax : matplotlib Axes
    """
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 4.2))
    pts = [(float(r["position_x"]), float(r["position_y"]), float(r[f"{parameter}_mean"])) for r in rows
           if str(r.get("status", "")).startswith("done") and r.get("position_x") not in ("", None)]
    if not pts:
        raise ValueError("no fitted curves with positions: not a force map")
    x, y, v = (np.array(c) for c in zip(*pts, strict=True))
    scale, unit = (1e3, "mN/m") if parameter == "T0" else (1.0, "N/m")
    sc = ax.scatter(x * 1e6, y * 1e6, c=v * scale, marker="s", s=400, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label=f"{'$T_0$' if parameter == 'T0' else '$K_A$'} [{unit}]")
    ax.set(xlabel="x [µm]", ylabel="y [µm]", aspect="equal")
    return ax
