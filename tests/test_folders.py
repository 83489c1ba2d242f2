"""Issue 20: one folder protocol for every ``fit --out``, and names that depend on the input alone.

With or without --jobs, one file or many: the same manifest.csv, the same resume.  A result's
name is stable when other inputs come and go, unique where two inputs share a stem, never a
temporary-looking name; ``inspect`` writes into --out, ``simulate`` does not overwrite by default.
"""

import os
import time

import numpy as np
import pytest

from bayes_ves.batch.folder import assign_names, clean_stale_temporaries, is_our_temporary, read_manifest, stored_input
from bayes_ves.batch.run import INLINE, fit_many
from bayes_ves.cli import main
from bayes_ves.curves.text import save_text

from support import FAST_CLI, run_cli, small_curve


def _rows(out):
    return {r["name"]: r for r in read_manifest(out / "manifest.csv")}


def _mtimes(out):
    return {p.name: p.stat().st_mtime_ns for p in out.glob("*.nc")}


@pytest.fixture
def two(tmp_path):
    return [save_text(small_curve(k), tmp_path / f"c{k}.csv") for k in range(2)]


@pytest.fixture
def same_stem(tmp_path):
    paths = []
    for k, folder in enumerate(("a", "b")):
        (tmp_path / folder).mkdir()
        paths.append(save_text(small_curve(k), tmp_path / folder / "c.csv"))
    return paths


@pytest.mark.parametrize("first, second", [([], []), ([], ["--jobs", "1"]), (["--jobs", "1"], [])],
                         ids=["single-single", "single-batch", "batch-single"])
def test_every_fit_writes_the_manifest_and_resumes_the_same_way(capsys, tmp_path, two, first, second):
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "fit", *two, "--out", out, *first, *FAST_CLI)
    assert code == 0, err
    rows = _rows(out)                                  # before: a multi-file fit without --jobs wrote none
    assert sorted(rows) == ["c0", "c1"] and all(r["status"] == "done" for r in rows.values())
    assert rows["c0"]["input_id"] == str(two[0].resolve()) and float(rows["c0"]["K_A_mean"]) > 0
    before = _mtimes(out)
    code, _, err = run_cli(capsys, "fit", *two, "--out", out, *second, *FAST_CLI)
    assert code == 0, err
    assert all(r["status"] == "done (up to date)" for r in _rows(out).values())
    assert _mtimes(out) == before                      # nothing refitted, in either mode
    code, _, _ = run_cli(capsys, "fit", two[0], "--out", out, "--no-resume", *second, *FAST_CLI)
    assert code == 0 and _mtimes(out)["c0.nc"] != before["c0.nc"] and _mtimes(out)["c1.nc"] == before["c1.nc"]


def test_a_one_file_fit_writes_the_manifest(capsys, tmp_path, two):
    code, out_text, _ = run_cli(capsys, "fit", two[0], "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0 and f"wrote {tmp_path / 'o' / 'manifest.csv'}" in out_text
    assert list(_rows(tmp_path / "o")) == ["c0"]


@pytest.mark.parametrize("mode", [[], ["--jobs", "1"]], ids=["single", "batch"])
def test_names_stay_when_other_inputs_come_and_go(capsys, tmp_path, same_stem, mode):
    a, b = same_stem
    out = tmp_path / "o"
    assert run_cli(capsys, "fit", a, b, "--out", out, *mode, *FAST_CLI)[0] == 0
    assert stored_input(out / "a__c.nc")["input_path"] == str(a.resolve())
    assert stored_input(out / "b__c.nc")["input_path"] == str(b.resolve())
    before = _mtimes(out)
    # a rerun of a/c.csv alone resumes a__c (before: it wrote c.nc) and keeps b__c's row
    code, _, err = run_cli(capsys, "fit", a, "--out", out, *mode, *FAST_CLI)
    assert code == 0, err
    assert not (out / "c.nc").exists() and _mtimes(out) == before
    rows = _rows(out)
    assert sorted(rows) == ["a__c", "b__c"]
    assert rows["a__c"]["status"] == "done (up to date)" and rows["b__c"]["status"] == "done"
    # a new input of the same stem gets its own name; the others keep theirs
    (tmp_path / "d").mkdir()
    d = save_text(small_curve(7), tmp_path / "d" / "c.csv")
    assert run_cli(capsys, "fit", b, d, a, "--out", out, *mode, *FAST_CLI)[0] == 0
    assert sorted(_rows(out)) == ["a__c", "b__c", "d__c"] and not (out / "c.nc").exists()
    assert {k: v for k, v in _mtimes(out).items() if k != "d__c.nc"} == before


def test_a_name_given_alone_is_kept_when_a_same_stem_input_joins(tmp_path, same_stem):
    a, b = same_stem
    out = tmp_path / "o"
    fit_many([a], out_dir=out, executor=INLINE, max_steps=300)
    rows = fit_many([b, a], out_dir=out, executor=INLINE, max_steps=300)
    assert {r["name"]: r["status"] for r in rows} == {"c": "done (up to date)", "b__c": "done"}
    assert stored_input(out / "c.nc")["input_path"] == str(a.resolve())


def test_names_do_not_depend_on_the_argument_order(tmp_path, same_stem):
    from bayes_ves.batch.run import file_tasks

    tasks = [t for p in same_stem for t in file_tasks(p, "c", {})]
    one, _ = assign_names(tasks, tmp_path / "x")
    two, _ = assign_names(tasks[::-1], tmp_path / "x")
    assert sorted((t.input, t.name) for t in one) == sorted((t.input, t.name) for t in two)
    assert {t.name for t in one} == {"a__c", "b__c"}


def test_refitting_into_the_input_folder_keeps_plain_names(capsys, tmp_path):
    # the hostile trial: data/* with --out data took bare_1.nc as an input, and bare_1.csv and bare_1.nc
    # (one stem, one folder) were told apart by every parent up to the root: ___tmp__...__bare_1__csv.nc
    d = tmp_path / "data"
    d.mkdir()
    for k in (1, 2):
        save_text(small_curve(k), d / f"bare_{k}.csv")
    assert run_cli(capsys, "fit", *sorted(d.glob("*.csv")), "--out", d, *FAST_CLI)[0] == 0
    code, out, err = run_cli(capsys, "fit", *sorted(d.glob("bare_1*")), "--out", d, *FAST_CLI)
    assert code == 0, err
    assert "bare_1.nc is an output of bayes-ves in the output folder, not a curve: skipped" in out
    names = sorted(p.name for p in d.iterdir() if not p.name.startswith("."))
    assert names == ["bare_1.csv", "bare_1.nc", "bare_1_summary.txt", "bare_2.csv", "bare_2.nc",
                     "bare_2_summary.txt", "manifest.csv"], names
    assert _rows(d)["bare_1"]["status"] == "done (up to date)"


def test_one_stem_in_one_folder_gets_a_short_hash(tmp_path):
    save_text(small_curve(1), tmp_path / "c.csv")
    save_text(small_curve(2), tmp_path / "c.txt")
    from bayes_ves.batch.run import file_tasks

    tasks = [t for p in (tmp_path / "c.csv", tmp_path / "c.txt") for t in file_tasks(p, "c", {})]
    named, _ = assign_names(tasks, tmp_path / "o")
    names = [t.name for t in named]
    assert len(set(names)) == 2
    for n in names:
        assert n.startswith("c__") and len(n) == len("c__") + 8 and "tmp" not in n, n


def test_the_rule_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "manifest.csv" in text and "a name once recorded in the folder is kept" in text
    assert "a__c, b__c" in text and "short hash" in text


def test_inspect_writes_into_out_default_the_current_folder(capsys, tmp_path, monkeypatch):
    data, work = tmp_path / "data", tmp_path / "work"
    data.mkdir()
    work.mkdir()
    f = save_text(small_curve(), data / "c.csv")
    monkeypatch.chdir(work)
    code, out, err = run_cli(capsys, "inspect", f)
    assert code == 0, err
    assert (work / "c_inspect.png").stat().st_size > 1000      # before: beside the data
    assert not (data / "c_inspect.png").exists()
    code, out, _ = run_cli(capsys, "inspect", f, "--out", tmp_path / "figs")
    assert code == 0 and (tmp_path / "figs" / "c_inspect.png").exists()
    assert f"wrote {tmp_path / 'figs' / 'c_inspect.png'}" in out


def test_simulate_does_not_overwrite_without_force(capsys, tmp_path):
    csv = tmp_path / "s.csv"
    args = ["simulate", csv, "--T0", "0.5mN/m", "--K-A", "0.1", "--radius", "10um", "--points", "100"]
    assert run_cli(capsys, *args, "--seed", "1")[0] == 0
    first = csv.read_bytes()
    code, _, err = run_cli(capsys, *args, "--seed", "2")
    assert code == 2 and f"{csv} exists: give --force to overwrite it" in err
    assert csv.read_bytes() == first
    assert run_cli(capsys, *args, "--seed", "2", "--force")[0] == 0
    assert csv.read_bytes() != first


def test_an_interrupt_records_the_results_written(tmp_path, two, monkeypatch):
    """The library side of the signal handling: a KeyboardInterrupt after a result is written (before its
    row came back) leaves the row in the manifest and raises Interrupted with the counts."""
    from bayes_ves.batch.run import Interrupted

    def interrupt(task, result, path):
        raise KeyboardInterrupt                 # the result is written; the run is interrupted before its row

    with pytest.raises(Interrupted) as exc:
        fit_many(two, out_dir=tmp_path / "o", executor=INLINE, max_steps=300, after_fit=interrupt)
    assert (exc.value.done, exc.value.total, exc.value.exit_status) == (1, 2, 130)
    rows = _rows(tmp_path / "o")
    assert list(rows) == ["c0"] and rows["c0"]["status"] == "done" and float(rows["c0"]["T0_mean"]) > 0
    assert np.isfinite(float(rows["c0"]["K_A_sd"]))
    assert not list((tmp_path / "o").glob(".*.running"))
    assert os.path.exists(tmp_path / "o" / "c0.nc")


def test_only_our_temporaries_are_cleaned(tmp_path):
    """The stale-file sweep takes atomic writes' temporaries and run markers, never a user's own hidden
    files or results."""
    ours = [".c0.nc.ab3_k9Zq.tmp", ".c1.running"]
    theirs = [".notes.tmp", ".c0.nc.short.tmp", "c0.running", ".hidden", "c0.nc", "tmp.nc.ab3_k9Zq.tmp"]
    for name in ours + theirs:
        (tmp_path / name).write_text("x")
    assert [n for n in ours + theirs if is_our_temporary(n)] == ours
    removed = clean_stale_temporaries(tmp_path, before=time.time() + 60)
    assert sorted(p.name for p in removed) == sorted(ours)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(theirs)
    (tmp_path / ours[0]).write_text("fresh")            # younger than the cut-off: kept
    assert clean_stale_temporaries(tmp_path, before=time.time() - 60) == []
