"""Issue 14, faults: batches never lose or mix results.  Real subprocesses running the CLI.

SIGKILL and rerun, a killed worker, two batches at once, a corrupt member in a JPK zip,
a merged manifest, a write that fails midway (file-size limit).
"""

import dataclasses
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from bayes_ves.batch.folder import is_our_temporary, read_manifest
from bayes_ves.batch.run import fit_many
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import save_text

from support import AFM_DATA, FAST_CLI, needs_afm_data


def _files(folder, n, rng0=0):
    folder.mkdir(parents=True, exist_ok=True)
    return [save_text(simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=rng0 + k),
                      folder / f"c{rng0 + k}.csv") for k in range(n)]


def _cli(*args, **kw):
    """Start ``python -m bayes_ves.cli ARGS`` (a new session, so the whole batch can be killed at once)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("BAYES_VES_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "bayes_ves.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True, **kw)


def _run(*args, timeout=240):
    p = _cli(*args)
    out, err = p.communicate(timeout=timeout)
    assert "Traceback" not in out + err, err
    return p.returncode, out, err


def _wait_for(cond, timeout=120.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _tmp_files(folder):
    return sorted(p.name for p in Path(folder).glob(".*.tmp"))


def corrupt_jpk(src: Path, dst: Path, member: str = "segments/0/channels/vDeflection.dat") -> Path:
    """Copy a JPK zip and flip 16 bytes in the middle of one member's deflate data."""
    shutil.copy(src, dst)
    with zipfile.ZipFile(dst) as z:
        info = z.getinfo(member)
    raw = bytearray(dst.read_bytes())
    n, m = struct.unpack("<HH", raw[info.header_offset + 26: info.header_offset + 30])
    mid = info.header_offset + 30 + n + m + info.compress_size // 2
    raw[mid: mid + 16] = bytes(b ^ 0xFF for b in raw[mid: mid + 16])
    dst.write_bytes(raw)
    return dst


@needs_afm_data
@pytest.mark.parametrize("mode", [["--jobs", "1"], []], ids=["batch", "single"])
def test_corrupt_member_in_a_jpk_zip_is_a_recorded_failure(tmp_path, mode):
    pytest.importorskip("afmformats")
    good = AFM_DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    bad = corrupt_jpk(good, tmp_path / "broken.jpk-force")
    out = tmp_path / "out"
    code, stdout, stderr = _run("fit", bad, good, "--radius", "10um", "--points", "300", "--out", out, *mode, *FAST_CLI)
    assert code == 1
    assert (out / f"{good.stem}.nc").exists()                  # the good curve went on and was fitted
    if mode:
        rows = {r["name"]: r for r in read_manifest(out / "manifest.csv")}
        assert rows["broken"]["status"] == "failed" and rows[good.stem]["status"] == "done"
        assert "broken.jpk-force could not be read: it looks corrupt" in rows["broken"]["error"]
        assert "1 of 2 curves done, 1 failed" in stdout
    else:
        assert "error: broken.jpk-force could not be read: it looks corrupt" in stderr


@needs_afm_data
@pytest.mark.parametrize("command", ["inspect", "fit"])
def test_truncated_igor_file_is_one_error_line(tmp_path, command):
    # igor2, afmformats' Igor reader, logs the raw bytes of a truncated wave (9 kB of binary): silenced
    pytest.importorskip("afmformats")
    bad = tmp_path / "trunc.ibw"
    bad.write_bytes((AFM_DATA / "fmt-igor-fd_U3_3_p10004.ibw").read_bytes()[:3000])
    extra = ["--radius", "10um", "--out", tmp_path / "out", *FAST_CLI] if command == "fit" else []
    code, _, stderr = _run(command, bad, *extra)
    assert code == 2
    (line,) = stderr.strip().splitlines()
    assert line.startswith("error: trunc.ibw could not be read: it looks corrupt (") and len(line) < 300


def test_manifest_is_merged_and_up_to_date_rows_keep_their_numbers(tmp_path):
    paths = _files(tmp_path / "in", 3)
    out = tmp_path / "out"
    fit_many(paths, out_dir=out, jobs=1, max_steps=300)
    fit_many(paths[:1], out_dir=out, jobs=1, max_steps=300, resume=False)            # a rerun on a subset
    rows = read_manifest(out / "manifest.csv")
    assert [r["name"] for r in rows] == ["c0", "c1", "c2"] and all(r["status"] == "done" for r in rows)
    (out / "manifest.csv").unlink()                # as an older version would have left it: rows lost
    again = fit_many(paths, out_dir=out, jobs=1, max_steps=300)
    assert [r["status"] for r in again] == ["done (up to date)"] * 3
    for r in read_manifest(out / "manifest.csv"):
        assert float(r["T0_mean"]) > 0 and float(r["K_A_sd"]) > 0, r


def test_two_batches_into_one_folder_keep_both(tmp_path):
    a, b = _files(tmp_path / "a", 2), _files(tmp_path / "b", 2, rng0=2)
    out = tmp_path / "out"
    procs = [_cli("fit", *files, "--radius", "10um", "--jobs", "1", "--out", out, *FAST_CLI) for files in (a, b)]
    for p in procs:
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    rows = read_manifest(out / "manifest.csv")
    assert sorted(r["name"] for r in rows) == ["c0", "c1", "c2", "c3"]
    assert all(r["status"] == "done" for r in rows)
    assert not _tmp_files(out)


def _ours(folder):
    """The temporaries of our protocol in ``folder`` (atomic writes' files, run markers)."""
    return sorted(p.name for p in Path(folder).iterdir() if is_our_temporary(p.name))


def test_sigkill_midway_then_rerun_completes(tmp_path):
    paths = _files(tmp_path / "in", 4)
    out = tmp_path / "out"
    out.mkdir()
    past = time.time() - 60

    def stale(name):                              # what a run killed while writing leaves
        f = out / name
        f.write_bytes(b"half a file")
        os.utime(f, (past, past))

    stale(".c3.nc.k1ll3d0x.tmp")
    mine = out / ".notes.tmp"                     # not our pattern: kept
    mine.write_text("user file")
    p = _cli("fit", *paths, "--jobs", "1", "--out", out, "--max-steps", "2000", "--no-plots")
    try:
        _wait_for(lambda: any(out.glob("c*.nc")), what="the first result")
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        _, err_first = p.communicate()
    assert p.returncode == -signal.SIGKILL
    assert "removed 1 temporary file(s) left by an interrupted run" in err_first
    done_before = {q.stem for q in out.glob("c*.nc")}
    assert 1 <= len(done_before) < 4
    # what the kill left depends on where it struck (a run marker, a half-written file, or nothing between two
    # curves): one more half-written file, aged, makes the rerun's count known
    left = _ours(out)
    stale(".c2.nc.s3c0ndk1.tmp")
    code, _, err = _run("fit", *paths, "--jobs", "1", "--out", out, "--max-steps", "2000", "--no-plots")
    assert code == 0, err
    rows = {r["name"]: r for r in read_manifest(out / "manifest.csv")}
    assert sorted(rows) == ["c0", "c1", "c2", "c3"]
    assert all(rows[n]["status"] == "done (up to date)" for n in done_before)
    assert all(r["status"].startswith("done") for r in rows.values())
    assert _tmp_files(out) == [".notes.tmp"] and mine.read_text() == "user file"
    assert not list(out.glob(".*.running"))
    assert f"removed {len(left) + 1} temporary file(s) left by an interrupted run" in err, (left, err)


def _workers(pid: int) -> list[int]:
    """Process-pool workers of ``pid``: descendants running the same command line."""
    def cmdline(q):
        try:
            return Path(f"/proc/{q}/cmdline").read_bytes()
        except OSError:
            return b""

    def children(q):
        kids = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if int(fields[1]) == q:
                kids.append(int(stat.parent.name))
        return kids

    todo, found, me = [pid], [], cmdline(pid)
    while todo:
        for kid in children(todo.pop()):
            todo.append(kid)
            if cmdline(kid) == me:
                found.append(kid)
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the worker process")
def test_killed_worker_queued_curves_are_retried(tmp_path):
    paths = _files(tmp_path / "in", 3)
    out = tmp_path / "out"
    p = _cli("fit", *paths, "--jobs", "1", "--out", out, *FAST_CLI)
    try:
        _wait_for(lambda: any(out.glob(".*.running")), what="a worker to start a fit")
        workers = _workers(p.pid)
        assert workers, "no worker process found"
        os.kill(workers[0], signal.SIGKILL)
        _, err = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, err
    assert "a worker process died; retrying" in err
    rows = read_manifest(out / "manifest.csv")
    assert sorted(r["name"] for r in rows) == ["c0", "c1", "c2"] and all(r["status"] == "done" for r in rows)


_FSIZE = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a write past the limit raises OSError (EFBIG) instead
# 30 kB: the result (~75 kB) fails midway.  Results are serialised in memory first, so HDF5 never
# writes the file itself: the failure is a plain OSError from Python's write.
resource.setrlimit(resource.RLIMIT_FSIZE, (30_000, resource.RLIM_INFINITY))
from bayes_ves.cli import main
sys.exit(main())                                  # the real command line: argv from sys.argv
"""


def _fsize_run(tmp_path):
    csv = _files(tmp_path / "in", 1)[0]
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-c", _FSIZE, "fit", str(csv), "--out", str(out), *FAST_CLI],
                       capture_output=True, text=True, timeout=240)
    return p, out


def test_a_failed_write_leaves_no_partial_file(tmp_path):
    p, out = _fsize_run(tmp_path)
    assert p.returncode != 0
    assert not list(out.glob("*.nc")) and not _tmp_files(out)


def test_a_failed_write_is_a_clear_error(tmp_path):
    # when HDF5 wrote the file itself this ended in a segmentation fault (its File object finalised
    # after the failed write); the result is now serialised in memory and written by Python
    p, out = _fsize_run(tmp_path)
    assert p.returncode == 1, (p.returncode, p.stderr[-500:])
    assert f"writing {out / 'c0.nc'} failed: file too large (a file-size limit)" in p.stderr
    assert "no partial file is left" in p.stderr and "Traceback" not in p.stderr


def test_same_names_in_batch_do_not_depend_on_order(tmp_path):
    for k, folder in enumerate(("x", "y")):
        (tmp_path / folder).mkdir()
        save_text(simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=k),
                  tmp_path / folder / "c.csv")
    files = [tmp_path / "x" / "c.csv", tmp_path / "y" / "c.csv"]
    first = fit_many(files, out_dir=tmp_path / "o1", jobs=1, max_steps=300)
    second = fit_many(files[::-1], out_dir=tmp_path / "o2", jobs=1, max_steps=300)
    assert sorted(r["name"] for r in first) == sorted(r["name"] for r in second) == ["x__c", "y__c"]
    by_name = {r["name"]: r for r in second}
    for r in first:
        assert r["input"] == by_name[r["name"]]["input"]
        assert np.isclose(float(r["K_A_mean"]), float(by_name[r["name"]]["K_A_mean"]))


def _die_in_a_worker(parent: int, state: dict):
    """Unpickling target of _KillerCurve: SIGKILLs any process but the one that pickled it."""
    if os.getpid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)
    return _KillerCurve(**state)


class _KillerCurve(ForceCurve):
    """A curve whose worker process dies as it receives it (as one killed by the OOM killer would)."""

    def __reduce__(self):
        return _die_in_a_worker, (os.getpid(), {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})


def test_a_curve_that_kills_its_worker_fails_after_one_retry_and_the_others_finish(tmp_path, capfd):
    curves = [simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=k) for k in range(3)]
    curves = [dataclasses.replace(c, source=f"good{k}") for k, c in enumerate(curves)]
    killer = _KillerCurve(**{f.name: getattr(curves[1], f.name) for f in dataclasses.fields(curves[1])})
    killer = dataclasses.replace(killer, source="killer")
    rows = fit_many([curves[0], killer, curves[2]], out_dir=tmp_path / "o", jobs=1, max_steps=300)
    status = {r["name"]: r["status"] for r in rows}
    assert status == {"good0": "done", "killer": "failed", "good2": "done"}
    assert "died twice" in next(r["error"] for r in rows if r["name"] == "killer")
    assert "retrying" in capfd.readouterr().err
    assert sorted(r["name"] for r in read_manifest(tmp_path / "o" / "manifest.csv")) == ["good0", "good2", "killer"]
