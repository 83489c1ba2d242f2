"""Batch fitting: processes, Dask, resume, failures, force-map output."""

import concurrent.futures as cf
import os

import numpy as np
import pytest

from bayes_ves.batch.folder import read_manifest
from bayes_ves.batch.run import fit_many
from bayes_ves.cli import main
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import save_text
from bayes_ves.results.result import load_result

FIT = {"max_steps": 1200}


def _files(tmp_path, n=4):
    paths = []
    for k in range(n):
        c = simulate_curve(T0=5e-4, K_A=0.03 + 0.02 * k, radius=10e-6, n_points=200, max_depth_m=4e-6, rng=k)
        paths.append(save_text(c, tmp_path / f"c{k}.csv"))
    return paths


def test_process_pool_batch(tmp_path):
    paths = _files(tmp_path)
    rows = fit_many(paths, out_dir=tmp_path / "out", jobs=2, **FIT)
    assert [r["status"] for r in rows] == ["done"] * 4
    manifest = read_manifest(tmp_path / "out" / "manifest.csv")
    assert manifest[0]["name"] == "c0"
    # which path computed each posterior (the default Gaussian-process noise, radius from the file: the nested
    # Laplace sampler where it passes its checks, else emcee)
    assert all(row["method"] in ("nested-laplace", "emcee") for row in manifest)
    assert any(row["method"] != "emcee" for row in manifest)
    assert load_result(tmp_path / "out" / "c0.nc").settings["noise"] == "gp"      # the default noise model
    ka = [load_result(tmp_path / "out" / f"c{k}.nc").summary.loc["K_A", "mean"] for k in range(4)]
    assert np.all(np.diff(ka) > 0)                    # the four curves' stiffness ordering comes back


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask[distributed] (extra 'dask') is not installed")
    paths = _files(tmp_path, n=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
            distributed.Client(lc) as client:
        rows = fit_many(paths, out_dir=tmp_path / "dask", executor=client.get_executor(), **FIT)
    assert [r["status"] for r in rows] == ["done"] * 2
    # the same curves through a process pool give identical results: seeds come from the content
    again = fit_many(paths, out_dir=tmp_path / "pool", jobs=2, **FIT)
    for a, b in zip(rows, again, strict=True):
        # not bit for bit: Dask's workers run BLAS on one thread (OMP_NUM_THREADS=1), a pool's on all CPUs
        np.testing.assert_allclose(load_result(a["output"]).samples("T0"), load_result(b["output"]).samples("T0"),
                                   rtol=1e-12)


class _DiesAfter(cf.ThreadPoolExecutor):
    """An executor that runs two tasks, then dies as a killed run would."""

    def __init__(self):
        super().__init__(max_workers=1)
        self.n = 0

    def submit(self, fn, *args, **kwargs):
        self.n += 1
        if self.n > 2:
            fut = cf.Future()
            fut.set_exception(KeyboardInterrupt("killed"))
            return fut
        return super().submit(fn, *args, **kwargs)


def test_interrupted_run_resumes_without_refitting(tmp_path):
    paths = _files(tmp_path)
    ex = _DiesAfter()
    with pytest.raises(KeyboardInterrupt):
        fit_many(paths, out_dir=tmp_path / "a", executor=ex, **FIT)
    ex.shutdown(wait=True)          # the task that was running finishes; the queued one was cancelled
    done = {p.stem for p in (tmp_path / "a").glob("*.nc")}
    assert len(done) == 1
    mtimes = {n: os.stat(tmp_path / "a" / f"{n}.nc").st_mtime_ns for n in done}
    assert not list((tmp_path / "a").glob(".*.tmp"))
    rows = fit_many(paths, out_dir=tmp_path / "a", jobs=2, **FIT)
    status = {r["name"]: r["status"] for r in rows}
    assert all(status[n] == "done (up to date)" for n in done)
    assert sum(s == "done" for s in status.values()) == 3
    assert all(os.stat(tmp_path / "a" / f"{n}.nc").st_mtime_ns == mtimes[n] for n in done)
    # identical to an uninterrupted run
    fresh = fit_many(paths, out_dir=tmp_path / "b", jobs=2, **FIT)
    for r in fresh:                 # a thread of this process and pool workers: equal to rounding
        np.testing.assert_allclose(load_result(r["output"]).samples("K_A"),
                                   load_result(tmp_path / "a" / f"{r['name']}.nc").samples("K_A"), rtol=1e-12)
    # changed settings or input are refitted
    rows = fit_many(paths, out_dir=tmp_path / "a", jobs=2, max_steps=1300)
    assert all(r["status"] == "done" for r in rows)
    c = simulate_curve(T0=5e-4, K_A=0.2, radius=10e-6, n_points=200, max_depth_m=4e-6, rng=9)
    save_text(c, paths[0])
    rows = fit_many(paths, out_dir=tmp_path / "a", jobs=2, max_steps=1300)
    assert [r["status"] for r in rows] == ["done"] + ["done (up to date)"] * 3


def test_corrupt_input_is_recorded_and_others_finish(tmp_path, capsys):
    paths = _files(tmp_path, n=2)
    bad = tmp_path / "broken.csv"
    bad.write_text("depth [um],force [nN]\n1,2\nnot,numbers\n")
    rows = fit_many([paths[0], bad, paths[1]], out_dir=tmp_path / "out", jobs=2, **FIT)
    assert [r["status"] for r in rows] == ["done", "failed", "done"]
    assert "line 3" in rows[1]["error"]
    # the CLI's batch mode prints the table and exits 1 when something failed
    assert main(["fit", str(paths[0]), str(bad), "--jobs", "2", "--max-steps", "1200", "--out",
                 str(tmp_path / "cli"), "--no-plots"]) == 1
    out = capsys.readouterr().out
    assert "1 of 2 curves done, 1 failed" in out and "error:" in out


def test_long_curve_names_keep_their_ends_in_the_summary_table():
    """The four curves of a force map read 'fmt-jpk-fd_map2x2_extracted_' alike: cut at 28 characters (trial 2)."""
    from bayes_ves.batch.run import _cut

    names = [f"fmt-jpk-fd_map2x2_extracted.jpk-force-map#{k}" for k in range(4)]
    cut = [_cut(n, 28) for n in names]
    assert len(set(cut)) == 4 and all(len(c) == 28 and c.endswith(f"#{k}") for k, c in enumerate(cut))
    assert _cut("short.csv", 28) == "short.csv"
