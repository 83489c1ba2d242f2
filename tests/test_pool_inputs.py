"""What pool is given: vesicles fitted under priors of their own, copies of one fit, groups files
naming results by file, stem or input, flags of a new kind; long name lists cut (issue 20)."""

import shutil
import warnings

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.cli import main
from bayes_ves.curves.text import save_text
from bayes_ves.errors import BadValueError, BayesVesWarning
from bayes_ves.population.groups import match_groups, read_groups, result_names, short_list
from bayes_ves.population.pooling import PoolingWarning, VesiclePosterior, issue_text, pool
from bayes_ves.priors.collection import LogUniform, Normal, Uniform
from bayes_ves.results.result import FitResult

WIDE = (LogUniform(1e-9, 1.0), LogUniform(1e-5, 1e3))
MU, TAU, ERR = np.array([-3.2, -2.1]), np.array([0.1, 0.15]), 0.03


def _others(rng, n=7, k=500, prefix="v"):
    """Vesicles of one population (log10 T0, log10 K_A) under a wide interim prior."""
    out = []
    for j in range(1, n + 1):
        obs = MU + TAU * rng.standard_normal(2) + ERR * rng.standard_normal(2)
        out.append(VesiclePosterior(f"{prefix}{j}", obs + ERR * rng.standard_normal((k, 2)), WIDE))
    return out


def _pool(members, labels=None, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        return pool(members, labels or ["g"] * len(members), **kw)


# -- 1. per-vesicle priors of any support -----------------------------------------------------------------------

def test_a_vesicle_fitted_under_a_narrow_prior_pools_and_recovers():
    """One vesicle's K_A prior is 0.01-0.1 N/m (log10 -2..-1), the others' wide; the population mean
    (-2.1) lies outside the narrow prior.  The group means range over all the vesicles' supports (not
    their intersection, which left the start outside and the mean cut at -2), and since the vesicle's
    draws sit well inside its narrow prior, the answer is the one it would have under a wide prior."""
    rng = np.random.default_rng(1)
    others = _others(rng)
    draws = np.column_stack([MU[0] + ERR * rng.standard_normal(500), -1.85 + ERR * rng.standard_normal(500)])
    narrow = VesiclePosterior("v0", draws, (WIDE[0], LogUniform(0.01, 0.1)))
    r = _pool([narrow, *others], seed=3, steps=1000)
    row = r.table.loc["g"]
    assert row["mu_log10_K_A_q05"] <= MU[1] <= row["mu_log10_K_A_q95"]
    assert row["mu_log10_K_A_q05"] < -2.0                        # not cut at the narrow prior's bound
    wide = _pool([VesiclePosterior("v0", draws, WIDE), *others], seed=3, steps=1000)
    a, b = r.datatree["posterior"], wide.datatree["posterior"]
    for name in a.data_vars:                                      # a log-uniform p0 is a constant: same chain
        np.testing.assert_allclose(np.asarray(a[name]), np.asarray(b[name]), atol=1e-9, err_msg=name)


@pytest.mark.parametrize("prior", [Normal(0.01, 0.004), Uniform(0.0, 0.05)], ids=["normal", "uniform-from-0"])
def test_priors_open_in_log10_pool_and_are_divided_out(prior):
    """A normal prior in N/m (no lower bound) or a uniform one from 0 has no finite log10 support
    (math.log10 raised 'math domain error'); the draws made under it, reweighted by it, give what
    draws of the same likelihood under a wide prior give."""
    rng = np.random.default_rng(1)
    others = _others(rng)
    t0 = MU[0] + ERR * rng.standard_normal(500)
    flat = VesiclePosterior("v0", np.column_stack([t0, -1.85 + 0.1 * rng.standard_normal(500)]), WIDE)
    z = np.linspace(-1.85 - 0.8, -1.85 + 0.8, 20001)               # likelihood N(-1.85, 0.1) x prior, by inverse cdf
    lp = -0.5 * ((z + 1.85) / 0.1) ** 2 + prior.logpdf_log10(z)
    cdf = np.cumsum(np.exp(lp - lp.max()))
    under = VesiclePosterior("v0", np.column_stack([t0, np.interp(rng.uniform(size=500), cdf / cdf[-1], z)]),
                             (WIDE[0], prior))
    assert not np.all(np.isfinite(under.support()))
    a = _pool([under, *others], seed=3, steps=1000)
    b = _pool([flat, *others], seed=3, steps=1000)
    for col in ("mu_log10_K_A", "mu_log10_K_A_q05", "mu_log10_K_A_q95"):
        assert a.table.loc["g", col] == pytest.approx(b.table.loc["g", col], abs=0.03), col
    assert np.log10(a.vesicles.loc["v0", "K_A_pooled"]) == pytest.approx(
        np.log10(b.vesicles.loc["v0", "K_A_pooled"]), abs=0.04)


def test_pooling_warning_is_a_bayes_ves_warning():
    assert issubclass(PoolingWarning, BayesVesWarning)


# -- 2. the same fit under several names -----------------------------------------------------------------------

def test_copies_of_one_fit_are_pooled_once_with_a_warning_naming_both():
    rng = np.random.default_rng(2)
    members = _others(rng, n=4)
    copies = [VesiclePosterior(name, members[1].samples.copy(), WIDE) for name in ("v2 copy", "v2 (2)")]
    with pytest.warns(PoolingWarning, match=r"v2 copy \(a copy of v2\), v2 \(2\) \(a copy of v2\)"):
        r = pool([*members, *copies], ["g"] * 6, seed=1, steps=500)
    assert r.table.loc["g", "n_vesicles"] == 4 and list(r.vesicles.index) == ["v1", "v2", "v3", "v4"]
    assert any("copies of another fit" in w for w in r.warnings)
    with pytest.raises(BadValueError, match=r"v2 copy .*identical draws.*duplicates='keep-one'"):
        pool([*members, copies[0]], ["g"] * 5, duplicates="refuse")
    with pytest.raises(BadValueError, match=r"v2 and v2 copy are the same fit \(identical draws\) but in "
                                            "different groups, 'g' and 'h'"):
        pool([*members, *_others(rng, n=2, prefix="w"), copies[0]], ["g"] * 4 + ["h"] * 3)
    kept = _pool([*members, copies[0]], ["g"] * 5, duplicates="pool", seed=1, steps=300)   # the machinery's tests
    assert kept.table.loc["g", "n_vesicles"] == 5 and not any("cop" in w for w in kept.warnings)


def test_two_fits_of_one_curve_are_refused():
    rng = np.random.default_rng(3)
    members = _others(rng, n=3)
    a = VesiclePosterior("ha_001.nc", members[0].samples, WIDE, input_id="curve-digest")
    b = VesiclePosterior("ha_001_student.nc", members[0].samples + 0.01, WIDE, input_id="curve-digest")
    with pytest.raises(BadValueError, match=r"ha_001\.nc and ha_001_student\.nc are two different fits of the "
                                            "same curve"):
        pool([a, b, *members[1:]], ["g"] * 4)
    with pytest.raises(BadValueError, match="duplicates="):
        pool(members, ["g"] * 3, duplicates="drop")


# -- 4. long lists cut ------------------------------------------------------------------------------------------

def test_short_list():
    names = [f"ha_{k:03d}.nc" for k in range(1, 107)]
    assert short_list(names) == "ha_001.nc, ha_002.nc, ha_003.nc and 103 more"
    assert short_list(names[:4]) == "ha_001.nc, ha_002.nc, ha_003.nc, ha_004.nc"     # "and 1 more" is no shorter
    assert short_list(["a", "b"], sep="; ") == "a; b" and short_list([]) == ""


def test_pooling_messages_cut_long_lists():
    rng = np.random.default_rng(4)
    members = [VesiclePosterior(m.name, m.samples, WIDE, issues=("fit not converged",)) for m in _others(rng, n=10)]
    with pytest.warns(PoolingWarning, match=r"10 of 10 vesicles .* v1 \(fit not converged\); v2 \(fit not "
                                            r"converged\); v3 \(fit not converged\) and 7 more; refit") as caught:
        pool(members, ["g"] * 10, seed=0, steps=300)
    assert not any("v10" in str(w.message) for w in caught)


# -- 5. flags of a new kind: conditional on an undetermined parameter -------------------------------------------

@pytest.mark.parametrize(("flag", "words"), [
    ("conditional:radius", "T0 conditional on radius (not determined)"),
    ("conditional:radius+d0", "T0 conditional on radius and d0 (not determined)"),
    ("on_bound", "T0 on bound"), ("not_identified", "T0 not identified")])
def test_issue_text(flag, words):
    assert issue_text("T0", flag) == words


def test_a_conditional_flag_leaves_a_vesicle_out(fits, monkeypatch):
    target = bv.load_result(fits[1])
    flags = FitResult.flags
    monkeypatch.setattr(FitResult, "flags", property(lambda self: {"T0": "conditional:radius"} if self is target
                                                     else flags.fget(self)))
    v = VesiclePosterior.from_result(target, name="ha_001.nc")
    assert "T0 conditional on radius (not determined)" in v.issues
    rng = np.random.default_rng(5)
    members = [v, *_others(rng, n=3)]
    with pytest.warns(PoolingWarning, match=r"left out 1 vesicles with unreliable fits: ha_001.nc \(.*T0 "
                                            r"conditional on radius \(not determined\)\)"):
        r = pool(members, ["g"] * 4, seed=0, steps=300, exclude_unreliable=True)
    assert "ha_001.nc" not in r.vesicles.index


# -- 3. groups files: names by file, stem or input; ambiguity ---------------------------------------------------

class _Fit:
    """A stand-in for a FitResult: only its settings (the recorded input)."""

    def __init__(self, source):
        self.settings = {"source": source}


def _results(sources, folder="res"):
    return [(f"{folder}/{s.split('/')[-1].rsplit('.', 1)[0]}.nc", _Fit(s)) for s in sources]


def test_read_groups_formats(tmp_path):
    g = tmp_path / "g.csv"
    g.write_text("File; Group ;note\ndata\\ha_001.jpk-force;bare;x\n# a comment\n\nha_002;actin;\n", encoding="utf-8")
    # a folder part is kept (written with /): it tells apart results of one name in different folders
    assert read_groups(g) == {"data/ha_001.jpk-force": "bare", "ha_002": "actin"}
    g.write_text("filename,condition\nha_001.nc,bare\n")
    with pytest.raises(BadValueError, match=r"it has the column.s. 'filename', 'condition': rename them"):
        read_groups(g)
    g.write_text("ha_001.nc,bare\nha_002.nc,bare\n")
    with pytest.raises(BadValueError, match="looks like a row: add the header line 'file,group'"):
        read_groups(g)
    g.write_text("file,group\nha_001,bare\nha_001,actin\n")
    with pytest.raises(BadValueError, match=r"ha_001 is listed in two groups, 'bare' and 'actin' \(lines 2 and 3\)"):
        read_groups(g)


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le-bom", "utf-8-sig"])
def test_read_groups_reads_excels_unicode_text_and_its_separator_rows(tmp_path, encoding):
    """A UTF-16 groups file ('utf-8' codec can't decode byte 0xff) and Excel's ';;' rows below the table
    ('line 8: empty file or group') were refused (trial 2)."""
    text = "file;group\r\nv1.nc;bare\r\nv2.nc;actin\r\n;\r\n;;\r\n"
    g = tmp_path / "g.csv"
    data = ("\ufeff" + text).encode("utf-16-le") if encoding == "utf-16-le-bom" else text.encode(encoding)
    g.write_bytes(data)
    assert read_groups(g) == {"v1.nc": "bare", "v2.nc": "actin"}
    g.write_bytes(b"file,group\nv1.nc,b\xe4re\n")          # Latin-1
    with pytest.raises(BadValueError, match=r"neither UTF-8 nor UTF-16 text .* save it as CSV UTF-8"):
        read_groups(g)


def test_match_groups_by_file_stem_or_input_name():
    res = _results(["data/ha_001.jpk-force", "data/ha_002.jpk-force", "data/ha_003.jpk-force"])
    names = result_names(res[0])
    assert names.pop("path").endswith("/res/ha_001.nc")
    assert names == {"file": "ha_001.nc", "stem": "ha_001", "input": "ha_001.jpk-force"}
    mapping = {"ha_001.nc": "bare", "ha_002": "bare", "ha_003.jpk-force": "actin"}
    assert match_groups(res, mapping) == ["bare", "bare", "actin"]
    # a file name wins over another result's input name; two rows of one result must agree
    assert match_groups([("r/a.nc", _Fit("b.nc")), ("r/b.nc", _Fit("b.csv"))], {"a": "x", "b.nc": "y"}) == ["x", "y"]
    with pytest.raises(BadValueError, match=r"puts ha_001.nc in two groups \('ha_001' -> 'a', 'ha_001.nc' -> 'b'\)"):
        match_groups(res[:1], {"ha_001": "a", "ha_001.nc": "b"})


def test_match_groups_refuses_ambiguous_names_naming_the_candidates():
    res = [("res/map_idx000.nc", _Fit("maps/map.jpk-force-map")), ("res/map_idx001.nc", _Fit("map.jpk-force-map"))]
    with pytest.raises(BadValueError, match=r"'map.jpk-force-map' is ambiguous: it is the input name of 2 results "
                                            r"\(res/map_idx000.nc, res/map_idx001.nc\)"):
        match_groups(res, {"map.jpk-force-map": "bare"})
    twice = [("a/v0.nc", _Fit("a.csv")), ("b/v0.nc", _Fit("b.csv"))]
    with pytest.raises(BadValueError, match=r"'v0.nc' is ambiguous: it is the file name of 2 results \(a/v0.nc, "
                                            r"b/v0.nc\)"):
        match_groups(twice, {"v0.nc": "g"})
    assert match_groups(twice, {"a.csv": "g", "b.csv": "h"}) == ["g", "h"]   # told apart by their inputs


def test_match_groups_messages_are_short_and_say_how_to_name():
    res = _results([f"data/ha_{k:03d}.jpk-force" for k in range(1, 107)])
    with pytest.raises(BadValueError) as info:
        match_groups(res, {f"HA-{k:03d}": "g" for k in range(1, 107)}, where="groups.csv")
    msg = str(info.value)
    assert "ha_001.nc, ha_002.nc, ha_003.nc and 103 more each has no row in groups.csv" in msg
    assert "none of its 106 rows names a result" in msg and "'HA-001', 'HA-002', 'HA-003' and 103 more" in msg
    assert "file name ha_001.nc or stem name ha_001 or input name ha_001.jpk-force" in msg
    assert "ha_050" not in msg and len(msg) < 500
    with pytest.raises(BadValueError, match=r"lists v7, v8, v9 and 2 more, not among the results"):
        match_groups(res[:1], {"ha_001": "g", **{f"v{k}": "g" for k in range(7, 12)}})


# -- the command line on tiny fits ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    """Four fits of curves read from text files (ha_000 under a K_A prior of 0.01-0.1 N/m, K_A 0.02;
    the others under the defaults, K_A 5-7 mN/m, so the population mean lies outside the narrow prior)."""
    d = tmp_path_factory.mktemp("pool_inputs")
    (d / "curves").mkdir()
    (d / "res").mkdir()
    rng = np.random.default_rng(0)
    paths = []
    for k, ka in enumerate([0.02, 0.005, 0.006, 0.007]):
        curve = bv.simulate_curve(T0=6e-4, K_A=ka, radius=10e-6, n_points=250, max_depth_m=5e-6, noise_sd=10e-12,
                                  rng=rng)
        curve = bv.load_curve(save_text(curve, d / "curves" / f"ha_{k:03d}.csv"), radius=10e-6)
        priors = bv.ModelSpec().priors_for(curve)
        if k == 0:
            priors = priors.replace(K_A=LogUniform(0.01, 0.1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths.append(bv.fit(curve, priors=priors, seed=k, max_steps=1500).to_netcdf(d / "res" / f"ha_{k:03d}.nc"))
    return paths


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_pools_a_narrow_prior_fit_copies_and_names_without_nc(fits, tmp_path, capsys):
    """The hostile trial in one run: one fit under an informative K_A prior (walkers could not be
    placed), one result copied under two more names (pooled three times), rows naming results by
    stem and input name (refused for every file)."""
    res = tmp_path / "res"
    res.mkdir()
    for p in fits:
        shutil.copy(p, res / p.name)
    shutil.copy(fits[1], res / "ha_001_copy.nc")
    shutil.copy(fits[1], res / "ha_001 (2).nc")
    g = tmp_path / "groups.csv"
    g.write_text("file,group\nha_000,g\nha_001.nc,g\nha_001_copy,g\nha_001 (2).nc,g\nha_002,g\ncurves/ha_003.csv,g\n")
    files = sorted(res.glob("*.nc"))
    code, out, err = _cli(capsys, "pool", *files, "--groups", g, "--out", tmp_path / "p")
    assert code == 0, err
    assert "internal error" not in err and "could not place" not in err
    assert "ha_001.nc (a copy of ha_001 (2).nc), ha_001_copy.nc (a copy of ha_001 (2).nc)" in out
    rows = [ln for ln in (tmp_path / "p" / "pooled_summary.txt").read_text().splitlines()
            if ln.startswith("  ha_") and " -> " in ln]
    assert len(rows) == 4 and rows[0].split()[0] == "ha_000.nc"      # the narrow-prior fit among them


def test_cli_copies_in_two_groups_and_wrong_columns_are_refused(fits, tmp_path, capsys):
    shutil.copy(fits[1], tmp_path / "again.nc")
    g = tmp_path / "groups.csv"
    g.write_text("name,kind\nha_000,a\n")
    code, _, err = _cli(capsys, "pool", *fits, "--groups", g, "--out", tmp_path / "p")
    assert code == 2 and "it has the column(s) 'name', 'kind': rename them to file and group" in err
    g.write_text("file,group\nha_000,a\nha_001,a\nha_002,b\nha_003,b\nagain,b\n")
    code, _, err = _cli(capsys, "pool", *fits, tmp_path / "missing.nc", "--groups", g, "--out", tmp_path / "p")
    assert code == 2 and "missing.nc: no such result file" in err
    assert not (tmp_path / "p").exists()
    code, _, err = _cli(capsys, "pool", *fits, tmp_path / "again.nc", "--groups", g, "--out", tmp_path / "p")
    assert code == 2 and "ha_001.nc and again.nc are the same fit (identical draws) but in different groups" in err


def test_joint_method_from_vesicle_posteriors_of_fits(fits):
    """The CLI pools VesiclePosteriors named after their files; the joint method needs their fits
    (it crashed with AttributeError: 'VesiclePosterior' object has no attribute 'curve')."""
    members = [VesiclePosterior.from_result(bv.load_result(p), name=p.name) for p in fits]
    r = _pool(members, ["a", "a", "b", "b"], method="joint", seed=0, steps=100)
    assert list(r.vesicles.index) == [p.name for p in fits]
    bare = [VesiclePosterior(m.name, m.samples, m.interim) for m in members]
    with pytest.raises(BadValueError, match=r"method='joint' rebuilds .* bare draws"):
        pool(bare, ["a", "a", "b", "b"], method="joint")


# -- 5. labels a tired user gives (trial 2) -------------------------------------------------------------------

@pytest.mark.parametrize("missing", [float("nan"), None, "", "  "], ids=["nan", "None", "empty", "blank"])
def test_a_missing_group_label_is_refused_naming_the_vesicle(missing):
    """A vesicle without a group (NaN from a spreadsheet, None) was pooled as a group called 'nan'."""
    rng = np.random.default_rng(2)
    members = _others(rng, n=6)
    labels = ["a", "a", missing, "b", "b", "b"]
    with pytest.raises(BadValueError, match=r"the group of 'v3' \(result 2\) is missing"):
        pool(members, labels)


def test_groups_differing_only_in_case_are_pooled_apart_with_a_warning():
    rng = np.random.default_rng(3)
    members = _others(rng, n=8)
    with pytest.warns(PoolingWarning, match=r"groups 'bare' and 'Bare' differ only in case"):
        r = pool(members, ["bare", "bare", "Bare", "Bare", "actin", "actin", "actin", "actin"], seed=1)
    assert any("differ only in case" in w for w in r.warnings)
    with pytest.raises(BadValueError, match=r"single vesicle.*differ only in case"):
        pool(members[:5], ["bare", "bare", "Bare", "actin", "actin"])


def test_pool_takes_result_files_and_any_iterable(fits):
    """Result files (Path or str) are read; a generator is taken as a list (both raised a raw Python error)."""
    paths = list(fits)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        a = pool((p for p in paths), ["x", "x", "y", "y"], seed=2)
        b = pool([str(p) for p in paths], ["x", "x", "y", "y"], seed=2)
    np.testing.assert_allclose(a.table.to_numpy(dtype=float), b.table.to_numpy(dtype=float))


def test_pool_looks_a_groups_file_up_by_result_names_for_results_in_memory(fits, tmp_path):
    """pool(results, read_groups('groups.csv')) with the groups file naming the .nc files failed for results
    fitted in memory: 'no group given for ha_000.csv' (trial 2).  A loaded result knows its file too."""
    loaded = [bv.load_result(p) for p in fits]
    assert loaded[0].path == fits[0]
    in_memory = [bv.load_result(p) for p in fits]
    for r in in_memory:
        r.path = None                                  # as fitted: the input name (ha_000.csv) only
    table = tmp_path / "groups.csv"
    table.write_text("file,group\nha_000.nc,x\nha_001,x\nha_002.nc,y\nha_003.nc,y\n")
    groups = read_groups(table)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        a, b = pool(loaded, groups, seed=2), pool(in_memory, groups, seed=2)
    assert list(a.table.index) == list(b.table.index) == ["x", "y"]


def test_a_pooled_result_reads_back_with_load_pool(fits, tmp_path):
    """There was no public reader of pooled.nc, and load_result said "no 'summary' attribute" (trial 2)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PoolingWarning)
        r = pool(fits, ["x", "x", "y", "y"], seed=2)
    path = r.to_netcdf(tmp_path / "out" / "pooled.nc")
    for where in (path, path.parent):
        back = bv.load_pool(where)
        np.testing.assert_allclose(back.table.to_numpy(dtype=float), r.table.to_numpy(dtype=float))
        assert back.groups == r.groups
    with pytest.raises(bv.ResultFileError, match=r"is a pooled result .* read it with bayes_ves\.load_pool"):
        bv.load_result(path)
    with pytest.raises(bv.ResultFileError, match=r"is a fit result, not a pooled one: read it with "
                                                 r"bayes_ves\.load_result"):
        bv.load_pool(fits[0])
    with pytest.raises(bv.ResultFileError, match=r"folder without a pooled\.nc"):
        bv.load_pool(tmp_path)
