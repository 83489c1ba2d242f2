"""Issue 20: SIGTERM and SIGINT end a batch cleanly.  Real subprocesses running the CLI.

A signal to a running ``bayes-ves fit`` (to the parent only, as ``kill PID`` does, or to the
whole process group, as Ctrl-C at a terminal does) must end every worker process, leave a
manifest that records every result written, exit with the conventional status (130 for
SIGINT, 143 for SIGTERM) and a one-line message saying how many finished and how to resume;
a rerun resumes them.  Workers also end by themselves when their parent is killed outright.
"""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bayes_ves.batch.folder import read_manifest
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import save_text

pytestmark = pytest.mark.skipif(not hasattr(os, "killpg") or not Path("/proc/self/stat").exists(),
                                reason="needs POSIX signals and /proc (Linux)")
FIT = ["--max-steps", "300", "--no-plots", "--noise", "gaussian"]      # white: the mechanics, quickly


def _files(folder, n):
    folder.mkdir(parents=True, exist_ok=True)
    return [save_text(simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=k),
                      folder / f"c{k}.csv") for k in range(n)]


def _cli(*args):
    """``python -m bayes_ves.cli ARGS`` in a new session (so that a test can signal its whole group)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("BAYES_VES_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "bayes_ves.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def _wait_for(cond, timeout=180.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a live process from /proc; None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return fields[0], int(fields[1])


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (psutil if installed, else /proc)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return {p.pid for p in psutil.Process(pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            return set()
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        for stat in Path("/proc").glob("[0-9]*/stat"):
            s = _stat(int(stat.parent.name))
            if s and s[1] == parent and int(stat.parent.name) not in found:
                found.add(int(stat.parent.name))
                todo.append(int(stat.parent.name))
    return found


def _alive(pids) -> set[int]:
    """Those of ``pids`` still running (a zombie, ended but not yet reaped, counts as gone)."""
    return {p for p in pids if (s := _stat(p)) is not None and s[0] not in ("Z", "X")}


def _results(out: Path) -> set[str]:
    return {p.stem for p in out.glob("*.nc")}


CASES = [("batch", signal.SIGTERM, "parent"), ("batch", signal.SIGINT, "parent"), ("batch", signal.SIGINT, "group"),
         ("single", signal.SIGTERM, "parent")]


@pytest.mark.parametrize(("mode", "sig", "target"), CASES, ids=[f"{m}-{s.name}-{t}" for m, s, t in CASES])
def test_a_signal_ends_every_worker_and_the_manifest_records_what_finished(tmp_path, mode, sig, target):
    paths = _files(tmp_path / "in", 5)
    out = tmp_path / "out"
    jobs = ["--jobs", "2"] if mode == "batch" else []
    p = _cli("fit", *paths, *jobs, "--out", out, *FIT)
    try:
        _wait_for(lambda: _results(out), what="the first result")
        workers = _descendants(p.pid)
        if mode == "batch":
            assert len(workers) >= 1, "no worker process found"
        os.killpg(p.pid, sig) if target == "group" else os.kill(p.pid, sig)
        _, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert p.returncode == 128 + sig, (p.returncode, stderr[-800:])
    _wait_for(lambda: not _alive(workers), timeout=15, what=f"the workers {sorted(_alive(workers))} to end")
    written = _results(out)
    time.sleep(2.0)
    assert _results(out) == written, "a result was written after the command ended"
    # one line: how many finished, where they are recorded, how to resume
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    rows = {r["name"]: r for r in read_manifest(out / "manifest.csv")}
    done = {n for n, r in rows.items() if r["status"].startswith("done")}
    assert done == written and 1 <= len(done) < 5, (done, written)
    assert f"error: interrupted ({sig.name}): {len(done)} of 5 curves done, recorded in {out / 'manifest.csv'}" \
        in lines[0] and "rerun the same command to resume" in lines[0]
    for n in done:
        assert float(rows[n]["K_A_mean"]) > 0, rows[n]
    assert not list(out.glob(".*.running"))
    # the same command resumes: the finished curves are skipped, the others fitted
    again = subprocess.run([sys.executable, "-m", "bayes_ves.cli", "fit", *map(str, paths), *jobs, "--out",
                            str(out), *FIT], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-800:]
    rows = {r["name"]: r for r in read_manifest(out / "manifest.csv")}
    assert sorted(rows) == [f"c{k}" for k in range(5)]
    assert {n for n, r in rows.items() if r["status"] == "done (up to date)"} == done
    assert all(r["status"] == "done" for n, r in rows.items() if n not in done)


def test_workers_end_when_the_parent_is_killed(tmp_path):
    # SIGKILL cannot be caught: the workers notice that their parent is gone and stop (before: they
    # went on fitting the curves queued to them and writing results nobody recorded)
    paths = _files(tmp_path / "in", 6)
    out = tmp_path / "out"
    p = _cli("fit", *paths, "--jobs", "2", "--out", out, *FIT)
    try:
        _wait_for(lambda: _results(out), what="the first result")
        workers = _descendants(p.pid)
        assert workers, "no worker process found"
        os.kill(p.pid, signal.SIGKILL)
        p.communicate(timeout=60)
        _wait_for(lambda: not _alive(workers), timeout=15, what=f"the workers {sorted(_alive(workers))} to end")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    written = _results(out)
    time.sleep(2.0)
    assert _results(out) == written and len(written) < 6
