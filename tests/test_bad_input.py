"""Issue 14, bad input: each catalogue row gets the right behaviour or a clear error in CLI words.

Every case asserts the exit status and the message (what was wrong, the value, the fix);
none may show a traceback.  Curves are tiny and fits short, so the file runs in well
under a minute.
"""

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.cli import main
from bayes_ves.curves.curve import MAX_POINTS
from bayes_ves.curves.text import load_text, save_text
from bayes_ves.errors import BadValueError, DataFormatError, OutputError

from support import AFM_DATA, FAST_CLI, run_cli, small_curve


def _table(path, header, rows, sep=",", encoding="utf-8"):
    lines = ([header] if header else []) + [f"{a:.8g}{sep}{b:.8g}" for a, b in rows]
    path.write_text("\n".join(lines) + "\n", encoding=encoding)
    return path


@pytest.fixture(scope="module")
def um_nn():
    """The tiny curve as (depth µm, force nN) rows."""
    c = small_curve()
    return np.column_stack([c.depth * 1e6, c.force * 1e9])


@pytest.fixture
def sim(tmp_path):
    return save_text(small_curve(), tmp_path / "sim.csv")


# -- 2. command-line arguments: refused by argparse (exit 2) before any work, naming flag and fix ---------------

ARG_CASES = [
    (["--points", "0"], "--points", ">= 20"),
    (["--points", "-5"], "--points", ">= 20"),
    (["--points", "many"], "--points", "not a whole number"),
    (["--spring-constant", "0"], "--spring-constant", "> 0"),
    (["--spring-constant", "-0.1"], "--spring-constant", "> 0"),
    (["--sensitivity", "0"], "--sensitivity", "> 0"),
    (["--jobs", "-1"], "--jobs", ">= 1"),
    (["--jobs", "0"], "--jobs", ">= 1"),
    (["--max-steps", "0"], "--max-steps", ">= 100"),
    (["--max-steps", "1"], "--max-steps", ">= 100"),
    (["--walkers", "2"], "--walkers", ">= 4"),
    (["--radius", "0um"], "--radius", "> 0"),
    (["--radius", "10"], "--radius", "give the unit, e.g. --radius 11.4um"),
    (["--radius", "2mm"], "--radius", "more than a millimetre"),
    (["--sphere", "5"], "--sphere", "give the unit, e.g. --sphere 2.5um"),
    (["--radius-sd", "0"], "--radius-sd", "> 0"),
    (["--half-angle", "95"], "--half-angle", "between 0 and 90"),
    (["--max-force", "0"], "--max-force", "> 0"),
    (["--max-force", "2"], "--max-force", "give the unit, e.g. --max-force 20nN"),
    (["--index", "-1"], "--index", ">= 0"),
]


@pytest.mark.parametrize(("extra", "flag", "expected"), ARG_CASES, ids=[" ".join(c[0]) for c in ARG_CASES])
def test_bad_arguments(capsys, tmp_path, sim, extra, flag, expected):
    code, _, err = run_cli(capsys, "fit", sim, "--out", tmp_path / "o", *extra)
    assert code == 2
    assert f"argument {flag}" in err and expected in err and extra[1] in err
    assert not (tmp_path / "o").exists()             # refused before any work


def test_walkers_too_few_for_the_model(capsys, tmp_path, sim):
    code, _, err = run_cli(capsys, "fit", sim, "--walkers", "6", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 1
    assert "--walkers 6 is too few" in err and "at least 12 walkers" in err


def test_radius_sd_without_a_measured_radius(capsys, tmp_path, sim):
    code, _, err = run_cli(capsys, "fit", sim, "--radius", "unknown", "--radius-sd", "1um", "--out", tmp_path / "o")
    assert code == 2
    assert "--radius-sd 1um needs a measured radius" in err and "--radius 11.4um --radius-sd" in err


def test_radius_sd_larger_than_the_radius(capsys, tmp_path, sim):
    # a plain --radius-sd 0.5 is 0.5 m: refused in CLI words before any work, not a silently flat prior
    code, _, err = run_cli(capsys, "fit", sim, "--radius", "10um", "--radius-sd", "0.5", "--out", tmp_path / "o")
    assert code == 2
    assert "--radius-sd 0.5 m is larger than --radius 10um" in err and "--radius-sd 0.5um" in err
    assert not (tmp_path / "o").exists()


def test_radius_sd_larger_than_the_radius_in_the_library(tmp_path):
    c = small_curve()
    with pytest.raises(BadValueError, match=r"radius_sd=0\.5 m is larger than the radius 1e-05 m"):
        bv.fit(c, radius=10e-6, radius_sd=0.5)
    c = dataclasses.replace(c, radius=10e-6, radius_sd=20e-6)   # the curve's own metadata: the same rule
    with pytest.raises(BadValueError, match="radius_sd=2e-05 m is larger than the radius"):
        bv.fit(c)


def test_missing_radius_in_cli_words(capsys, tmp_path, um_nn):
    f = _table(tmp_path / "norad.csv", "depth [um],force [nN]", um_nn)
    code, _, err = run_cli(capsys, "fit", f, "--out", tmp_path / "o", *FAST_CLI)
    assert code == 1
    assert "--radius 11.4um" in err and "--radius unknown" in err and "radius=None" not in err


def test_missing_radius_in_batch_mode(capsys, tmp_path, um_nn):
    f = _table(tmp_path / "norad.csv", "depth [um],force [nN]", um_nn)
    code, out, _ = run_cli(capsys, "fit", f, "--jobs", "1", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 1
    assert "--radius 11.4um" in out and "--radius unknown" in out and "radius=None" not in out


@pytest.mark.parametrize(("extra", "expected"), [
    (["--depth-unit", "nm"], "--depth-unit apply to text/CSV files"),
    (["--columns", "0,1"], "--columns apply to text/CSV files"),
    (["--spring-constant", "0.03"], "--spring-constant apply to instrument files"),
])
def test_options_for_the_other_kind_of_file_are_refused(capsys, tmp_path, sim, extra, expected):
    from importlib import resources

    pytest.importorskip("afmformats")
    shipped = Path(str(resources.files("bayes_ves") / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"))
    target = sim if "--spring-constant" in extra else shipped          # the JPK file the package ships
    code, _, err = run_cli(capsys, "fit", target, "--radius", "10um", "--out", tmp_path / "o", *extra, *FAST_CLI)
    assert code == 2 and expected in err


# -- 3. text/CSV input -------------------------------------------------------------------------------------------

REFUSED = [
    ("time [s],force [nN]", "column 1 'time [s]' is a time", "depth (a length, in m, mm, um"),
    ("t [s],force [nN]", "column 1 't [s]' is a time", "depth first, then force"),
    ("time,force", "column 1 'time' is a time", "depth first, then force"),
    ("depth [ms],force [nN]", "is a time", "a length"),
    ("depth [inch],force [nN]", "unknown unit 'inch'", "known units: lengths m, mm, um"),
    ("depth [um],force [lbf]", "unknown unit 'lbf'", "forces N, mN, uN"),
    ("depth [V],force [nN]", "unknown unit 'V'", "known units"),
]


@pytest.mark.parametrize(("header", "what", "expected"), REFUSED, ids=[r[0] for r in REFUSED])
def test_header_units_refused(capsys, tmp_path, um_nn, header, what, expected):
    f = _table(tmp_path / "c.csv", header, um_nn)
    with pytest.raises(DataFormatError, match=r"column|unit") as exc:
        load_text(f)
    assert what in str(exc.value) and expected in str(exc.value)
    code, _, err = run_cli(capsys, "fit", f, "--radius", "10um", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 2 and what in err


def test_unit_flag_against_the_header(tmp_path, um_nn):
    f = _table(tmp_path / "c.csv", "depth [um],force [nN]", um_nn)
    with pytest.raises(DataFormatError) as exc:
        load_text(f, depth_unit="nm")
    msg = str(exc.value)
    assert "depth_unit='nm' (CLI --depth-unit nm) contradicts the unit 'um'" in msg and "drop --depth-unit" in msg
    with pytest.raises(DataFormatError, match=r"force_unit='pN'.*'nN'"):
        load_text(f, force_unit="pN")
    same = load_text(f, depth_unit="um", force_unit="nN")           # agreeing flags are fine
    np.testing.assert_allclose(same.depth, um_nn[:, 0] * 1e-6)
    assert "as given by --depth-unit" in same.steps[0]


@pytest.mark.parametrize(("header", "flags", "expected"), [
    ("depth [m],force [nN]", {}, "the header's unit ('depth [m]') looks wrong"),
    ("depth [um],force [N]", {}, "the header's unit ('force [N]') looks wrong"),
    ("depth,force", {}, "micrometres passed as metres; the header gives no unit"),
    (None, {"depth_unit": "m", "force_unit": "nN"}, "--depth-unit m looks wrong"),
    ("depth [nm],force [nN]", {}, "too small for a vesicle indentation"),
])
def test_unit_mismatch_advice_fits_the_file(tmp_path, um_nn, header, flags, expected):
    f = _table(tmp_path / "c.csv", header, um_nn * [1, 1] if "nm" not in (header or "") else um_nn * [1e-6, 1])
    with pytest.raises(DataFormatError) as exc:
        load_text(f, **flags)
    assert expected in str(exc.value)


@pytest.mark.parametrize(("scale", "expected"), [
    ([1, 1], "micrometres passed as metres; the header gives no unit, so m was assumed: name the unit in the header, "
             "e.g. 'depth [um]', or pass depth_unit='um' (CLI --depth-unit um)"),
    ([1e3, 1], "nanometres passed as metres; the header gives no unit, so m was assumed: name the unit in the header, "
               "e.g. 'depth [nm]', or pass depth_unit='nm' (CLI --depth-unit nm)"),
])
def test_unit_advice_follows_the_guess(tmp_path, um_nn, scale, expected):
    # the unit the advice names is the one guessed (was: "look like nanometres ... --depth-unit um")
    f = _table(tmp_path / "c.csv", None, um_nn * scale)
    with pytest.raises(DataFormatError) as exc:
        load_text(f)
    assert expected in str(exc.value)
    with pytest.raises(DataFormatError, match=r"piconewtons passed as newtons.*--force-unit pN\)"):
        load_text(_table(tmp_path / "p.csv", None, um_nn * [1, 1e3]), depth_unit="um")


def test_columns_from_the_command_line(capsys, tmp_path, um_nn):
    # a headerless file of three columns: --columns picks depth and force (the library's columns=)
    rows = np.column_stack([um_nn[:, 0], np.full(len(um_nn), 7.0), um_nn[:, 1]])
    f = tmp_path / "three.csv"
    f.write_text("\n".join(",".join(f"{v:.8g}" for v in r) for r in rows) + "\n")
    units = ["--depth-unit", "um", "--force-unit", "nN"]
    code, _, _ = run_cli(capsys, "fit", f, "--columns", "0,2", *units, "--radius", "10um", "--out", tmp_path / "o",
                           *FAST_CLI)
    assert code == 0
    c = load_text(f, columns=(0, 2), depth_unit="um", force_unit="nN")
    assert bv.load_result(tmp_path / "o" / "three.nc").summary.loc["T0", "mean"] > 0
    np.testing.assert_allclose(c.force, um_nn[:, 1] * 1e-9)
    code, _, err = run_cli(capsys, "fit", f, "--columns", "0,9", *units, "--radius", "10um", "--out", tmp_path / "o2")
    assert code != 0 and "--columns 0,9: expected two different column indices" in err and "columns=(" not in err
    code, _, err = run_cli(capsys, "fit", f, "--columns", "1,1", "--radius", "10um")
    assert code == 2 and "argument --columns" in err
    # two columns that both name the force: the advice is the option, not load_text
    two = tmp_path / "two.csv"
    two.write_text("depth [um],force [nN],force [nN]\n" + "\n".join(f"{a:.8g},{b:.8g},{b:.8g}" for a, b in um_nn))
    code, _, err = run_cli(capsys, "fit", two, "--radius", "10um", "--out", tmp_path / "o3", *FAST_CLI)
    assert code != 0 and "give --columns DEPTH,FORCE" in err and "load_text" not in err


def test_compare_names_what_it_was_given(capsys, tmp_path):
    a = save_text(small_curve(1), tmp_path / "a.csv")
    b = save_text(small_curve(2, n_points=120), tmp_path / "b.csv")
    assert run_cli(capsys, "fit", a, b, "--out", tmp_path / "o", *FAST_CLI)[0] == 0
    code, _, err = run_cli(capsys, "compare", tmp_path / "o" / "a.nc", tmp_path / "o" / "b.nc")
    assert code == 2 and "hold different data (150 against 120 points" in err and "a.csv" in err and "b.csv" in err
    code, _, err = run_cli(capsys, "compare", tmp_path / "o", tmp_path / "o" / "a.nc")
    assert code == 2 and "is a folder, not a result file" in err and "Errno" not in err
    code, _, err = run_cli(capsys, "compare", a, tmp_path / "o" / "a.nc")
    assert code == 2 and "a.csv is a curve, not a fit result (.nc): fit it first" in err and "signature" not in err


def test_decimal_commas(tmp_path, um_nn):
    lines = ["depth [um];force [nN]"] + [f"{a:.8f};{b:.8f}".replace(".", ",") for a, b in um_nn]
    (tmp_path / "semi.csv").write_text("\n".join(lines) + "\n")
    c = load_text(tmp_path / "semi.csv")
    np.testing.assert_allclose(c.depth, um_nn[:, 0] * 1e-6, atol=1e-14)
    assert "decimal commas read as decimal points" in c.steps[0]
    quoted = ["depth [um],force [nN]"] + [f'"{a:.8f}","{b:.8f}"'.replace(".", ",") for a, b in um_nn]
    (tmp_path / "quoted.csv").write_text("\n".join(quoted) + "\n")
    with pytest.raises(DataFormatError, match="decimal commas"):
        load_text(tmp_path / "quoted.csv")
    bare = ["depth [um],force [nN]"] + [f"{a:.8f},{b:.8f}".replace(".", ",") for a, b in um_nn]
    (tmp_path / "bare.csv").write_text("\n".join(bare) + "\n")
    with pytest.raises(DataFormatError, match="decimal commas"):
        load_text(tmp_path / "bare.csv")


@pytest.mark.parametrize("encoding", ["utf-16", "utf-8-sig", "utf-16-le"])
def test_encodings_are_read(tmp_path, um_nn, encoding):
    f = _table(tmp_path / "c.csv", "depth [µm],force [nN]", um_nn, encoding=encoding)
    c = load_text(f)
    np.testing.assert_allclose(c.force, um_nn[:, 1] * 1e-9, rtol=1e-7)


@pytest.mark.parametrize(("kind", "expected"), [("twice", "the rows repeat 2 times"),
                                                ("doubled", "rows identical to the row before")])
def test_duplicated_rows_are_removed_with_a_warning(tmp_path, um_nn, kind, expected):
    rows = np.vstack([um_nn, um_nn]) if kind == "twice" else np.repeat(um_nn, 2, axis=0)
    f = _table(tmp_path / "c.csv", "depth [um],force [nN]", rows)
    with pytest.warns(UserWarning, match=expected):
        c = load_text(f)
    assert c.n_points == len(um_nn) and any(expected in s for s in c.steps)


def test_points_and_max_force_apply_to_text_files(capsys, tmp_path, sim):
    c = load_text(sim, n_points=50, max_force=0.5e-9)
    assert c.n_points == 50 and c.force.max() < 0.5e-9
    assert any("crop to force <= 5e-10 N" in s for s in c.steps) and any("binned" in s for s in c.steps)
    code, out, _ = run_cli(capsys, "fit", sim, "--points", "60", "--max-force", "0.6nN", "--out", tmp_path / "o",
                           *FAST_CLI)
    assert code == 0 and "sim.csv: 60 points" in out
    code, _, err = run_cli(capsys, "fit", sim, "--max-force", "1pN", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 2 and "--max-force" in err and "raise it" in err


@pytest.mark.parametrize(("kw", "match"), [({"max_force": 2}, r"max_force=2 is 2 N, above 1 µN.*'2nN'"),
                                         ({"max_depth": 3}, r"max_depth=3 is 3 m, above 1 mm.*'3um'"),
                                         ({"max_force": -1e-9}, "expected a positive force"),
                                         ({"max_force": [1e-9]}, "expected a number in SI units")])
def test_crop_limits_a_library_user_gets_wrong_are_refused(sim, kw, match):
    """The library took max_force=2 (meaning nN) as 2 N and cropped nothing, quietly (the CLI refused it)."""
    with pytest.raises(BadValueError, match=match):
        load_text(sim, **kw)


def test_crop_limits_take_strings_with_units(sim):
    """max_force='0.5nN' raised a numpy UFuncTypeError; radius='11.4um' worked."""
    a, b = load_text(sim, max_force="0.5nN", max_depth="3um"), load_text(sim, max_force=0.5e-9, max_depth=3e-6)
    np.testing.assert_array_equal(a.force, b.force)
    assert a.n_points < load_text(sim).n_points


def test_long_text_curves_are_binned_to_the_cap(tmp_path):
    n = MAX_POINTS + 5000
    d = np.linspace(-0.5e-6, 2e-6, n)
    f = np.clip(d, 0, None) * 1e-3 + np.random.default_rng(0).normal(0, 2e-11, n)
    p = tmp_path / "long.csv"
    with open(p, "w") as fh:
        fh.write("depth [m],force [N]\n")
        np.savetxt(fh, np.column_stack([d, f]), delimiter=",", fmt="%.10g")
    with pytest.warns(UserWarning, match=f"binned to {MAX_POINTS}"):
        c = load_text(p)
    assert c.n_points == MAX_POINTS and "default cap" in c.steps[-1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_text(p, n_points=MAX_POINTS + 1000).n_points == MAX_POINTS + 1000   # chosen: no warning


HOSTILE = [
    ("empty", lambda p: p.write_text(""), "is empty (0 bytes)"),
    ("comments only", lambda p: p.write_text("# nothing\n\n"), "holds no data lines"),
    ("binary", lambda p: p.write_bytes(bytes(range(256)) * 8), "is a binary file, not text"),
    ("one column", lambda p: p.write_text("\n".join(str(v) for v in range(40))), "expected two, depth and force"),
    ("three points", lambda p: p.write_text("depth [um],force [nN]\n-1,0\n1,1\n2,2\n"), "at least 20 points, got 3"),
    ("NaN", lambda p: p.write_text("depth [um],force [nN]\n" + "\n".join(
        f"{d},{'nan' if k == 7 else d}" for k, d in enumerate(np.linspace(-1, 2, 40)))), "on line 9"),
    ("inf", lambda p: p.write_text("depth [um],force [nN]\n" + "\n".join(
        f"{d},{'inf' if k == 3 else d}" for k, d in enumerate(np.linspace(-1, 2, 40)))), "NaN or infinite"),
    ("text cell", lambda p: p.write_text("depth [um],force [nN]\n1,2\nthree,4\n"), "line 3 is not two numbers"),
    ("header only", lambda p: p.write_text("depth [um],force [nN]\n"), "holds a header but no data"),
]


@pytest.mark.parametrize(("what", "make", "expected"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_text_files(capsys, tmp_path, what, make, expected):
    p = tmp_path / "c.csv"
    make(p)
    with pytest.raises(DataFormatError) as exc:
        load_text(p)
    assert expected in str(exc.value)
    code, _, err = run_cli(capsys, "fit", p, "--radius", "10um", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 2 and expected in err


@pytest.mark.parametrize("kind", ["folder", "result", "markdown"])
def test_inspect_names_what_it_cannot_read(capsys, tmp_path, kind):
    # the same words as fit, not "it looks corrupt"
    path = {"folder": tmp_path / "adir", "result": tmp_path / "v1.nc", "markdown": tmp_path / "README.md"}[kind]
    path.mkdir() if kind == "folder" else path.write_text("# x\n")
    code, _, err = run_cli(capsys, "inspect", path)
    assert code == 2 and "corrupt" not in err
    assert {"folder": "is a folder, not a file", "result": "a .nc file is a fit result",
            "markdown": "unsupported file type '.md'"}[kind] in err


def test_a_folder_instead_of_a_file(capsys, tmp_path):
    (tmp_path / "dir.csv").mkdir()
    code, _, err = run_cli(capsys, "fit", tmp_path / "dir.csv", "--radius", "10um", "--out", tmp_path / "o")
    assert code == 2 and "is a folder, not a file" in err


def test_library_bad_values():
    with pytest.raises(BadValueError, match="n_points=5"):
        from bayes_ves.curves.binning import bin_points

        bin_points(small_curve(), 5)


def test_curve_radius_with_a_unit_and_a_short_repr(tmp_path):
    path = save_text(small_curve(), tmp_path / "c.csv")
    c = bv.load_curve(path, radius="11.4um", radius_sd="0.5 um")          # as fit(radius="11.4um") takes it
    assert c.radius == pytest.approx(11.4e-6) and c.radius_sd == pytest.approx(0.5e-6)
    text = repr(c)
    assert "\n" not in text and len(text) < 200 and "150 points" in text and "radius 11.4 µm ± 0.5" in text
    with pytest.raises(DataFormatError, match=r"radius=\[1\] must be a number in SI units or a length"):
        bv.load_curve(path, radius=[1])
    with pytest.raises(BadValueError, match="spring_constant='soft' must be a number in SI units"):
        dataclasses.replace(c, spring_constant="soft")


SIMULATE = ["--T0", "0.76mN/m", "--K-A", "0.026", "--radius", "11.4um", "--points", "100"]


@pytest.mark.parametrize(("extra", "code", "expected"), [
    (["--T0", "0.76"], 2, "argument --T0: '0.76' is 0.76 N/m, more than the fit's prior of T0 allows"),
    (["--K-A", "26"], 2, "give the unit, e.g. --K-A 26mN/m"),
    (["--radius", "11.4"], 2, "argument --radius: '11.4' is 11.4 m, more than a millimetre"),
    (["--noise", "20"], 2, "argument --noise: '20' is 20 N, more than an AFM force"),
    (["--waves", "3"], 2, "argument --waves"),
    (["--ripple", "3"], 2, "argument --ripple"),
    (["--radius-sd", "0.5"], 2, "--radius-sd 0.5 m is larger than --radius 11.4um"),
    (["--max-depth", "60um"], 2, "--max-depth 60um (less --d0 0um) reaches beyond the model's domain"),
    (["--half-angle", "0.31"], 2, "argument --half-angle: '0.31': below 2°, sharper than any AFM tip - is it in "
                                  "radians (0.31 rad is 17.8°)?"),
])
def test_simulate_arguments_in_cli_words(capsys, tmp_path, extra, code, expected):
    # a plain number is SI: a unit left out is refused naming the option, not written into a curve file
    out = tmp_path / "x.csv"
    got, _, err = run_cli(capsys, "simulate", out, *SIMULATE, *extra)
    assert got == code and expected in err and "max_depth_m" not in err and "Traceback" not in err
    assert not out.exists()


def test_demo_into_a_file_is_refused_before_the_fit(capsys, tmp_path):
    blocker = tmp_path / "afile.txt"
    blocker.write_text("x")
    code, out, err = run_cli(capsys, "demo", "--out", blocker)
    assert code == 2 and "exists as a file, not a folder" in err and "--out" in err and out == ""


def test_simulate_into_a_folder(capsys, tmp_path):
    (tmp_path / "adir").mkdir()
    code, _, err = run_cli(capsys, "simulate", tmp_path / "adir", "--force", *SIMULATE)
    assert code == 2 and "adir is a folder: give the name of the CSV file to write" in err and ".tmp" not in err


@pytest.mark.parametrize(("kw", "expected"), [
    ({"ar1_rho": None}, "ar1_rho=None must be a finite number"),
    ({"noise_sd": "20pN"}, r"noise_sd='20pN' must be a finite number \[N\]"),
    ({"d0": float("nan")}, r"d0=nan must be a finite number \[m\]"),
    ({"n_points": 200.5}, "n_points=200.5 must be a whole number"),
    ({"ar1_rho": 1.0}, r"ar1_rho=1.0 must lie in \[0, 1\)"),
])
def test_simulate_bad_values(kw, expected):
    # no comparison of None or a string with a number reaches the user as a TypeError
    with pytest.raises(BadValueError, match=expected):
        bv.simulate_curve(T0=5e-4, K_A=0.05, radius=10e-6, **kw)


# -- 1. no traceback reaches a CLI user -----------------------------------------------------------------------

def test_internal_errors_are_one_line(monkeypatch, capsys, tmp_path, sim):
    # a fault injected into the command's body (a private name on purpose: a bug there is what the top-level
    # handler is for; every public function a command calls has its own error path)
    import bayes_ves.cli as cli

    def boom(args):
        raise RuntimeError("something\nbroke")

    monkeypatch.setattr(cli, "_cmd_fit", boom)
    monkeypatch.delenv("BAYES_VES_DEBUG", raising=False)
    code, _, err = run_cli(capsys, "fit", sim)
    assert code == 1
    assert err.strip().splitlines() == [err.strip()]          # one line
    assert "error: internal error (RuntimeError: something broke); please report it" in err
    assert "BAYES_VES_DEBUG=1" in err
    monkeypatch.setenv("BAYES_VES_DEBUG", "1")
    assert main(["fit", str(sim)]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_interrupt_exits_130(monkeypatch, capsys, sim):
    import bayes_ves.cli as cli

    def stop(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_fit", stop)
    code, _, err = run_cli(capsys, "fit", sim)
    assert code == 130 and "error: interrupted" in err


class _ReaderGone:
    """A stdout whose reader left after the first line (``bayes-ves fit ... | head -1``)."""

    def __init__(self):
        self.lines = 0

    def write(self, text):
        self.lines += text.count("\n")
        if self.lines > 1:
            raise BrokenPipeError(32, "Broken pipe")
        return len(text)

    def flush(self):
        if self.lines > 1:
            raise BrokenPipeError(32, "Broken pipe")


@pytest.mark.parametrize("jobs", [[], ["--jobs", "1"]], ids=["inline", "batch"])
def test_a_closed_pipe_stops_the_printing_not_the_fits(monkeypatch, capsys, tmp_path, jobs):
    files = [save_text(small_curve(s), tmp_path / f"c{s}.csv") for s in (1, 2)]
    monkeypatch.setattr("sys.stdout", _ReaderGone())
    code = main(["fit", *map(str, files), "--out", str(tmp_path / "o"), *FAST_CLI, *jobs])
    err = capsys.readouterr().err
    assert code == 0 and "Broken pipe" not in err and "error" not in err
    rows = (tmp_path / "o" / "manifest.csv").read_text().splitlines()[1:]
    assert len(rows) == 2 and all(",done," in r for r in rows)
    assert all((tmp_path / "o" / f"c{s}.nc").stat().st_size > 0 for s in (1, 2))


@pytest.mark.parametrize("no_resume", [False, True])
def test_interrupted_batch_says_how_to_resume(monkeypatch, capsys, sim, no_resume):
    import signal

    import bayes_ves.cli as cli
    from bayes_ves.batch.run import Interrupted

    def stop(args):
        raise Interrupted(signal.SIGINT, done=1, total=2, manifest=Path("o/manifest.csv"))

    monkeypatch.setattr(cli, "_cmd_fit", stop)
    code, _, err = run_cli(capsys, "fit", sim, *(["--no-resume"] if no_resume else []))
    assert code == 130 and "1 of 2 curves done" in err
    assert ("rerun the command without --no-resume to resume" in err) == no_resume
    assert ("rerun the same command to resume" in err) == (not no_resume)


def test_unwritable_output_folder_is_refused_before_any_fit(capsys, tmp_path, sim):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    code, out, err = run_cli(capsys, "fit", sim, "--out", blocker / "sub", *FAST_CLI)
    assert code == 2
    assert f"cannot create the output folder {blocker / 'sub'}" in err and "--out" in err
    assert "points; radius" not in out                          # nothing was fitted
    code, _, err = run_cli(capsys, "fit", sim, "--jobs", "1", "--out", blocker / "sub", *FAST_CLI)
    assert code == 2 and "cannot create the output folder" in err
    with pytest.raises(OutputError, match="exists as a file"):
        from bayes_ves.batch.folder import check_output_folder

        check_output_folder(blocker)


@pytest.mark.skipif(hasattr(__import__("os"), "geteuid") and __import__("os").geteuid() == 0,
                    reason="running as root: chmod does not stop root from writing")
def test_read_only_output_folder(capsys, tmp_path, sim):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, _, err = run_cli(capsys, "fit", sim, "--out", ro, *FAST_CLI)
    finally:
        ro.chmod(0o755)
    assert code == 2 and f"cannot write into the output folder {ro}" in err


# -- 4. result names: unique, order independent, never another input's file ----------------------------------

@pytest.fixture
def same_stem(tmp_path):
    paths = []
    for k, folder in enumerate(("a", "b")):
        (tmp_path / folder).mkdir()
        paths.append(save_text(small_curve(rng=k), tmp_path / folder / "c.csv"))
    return paths


@pytest.mark.parametrize("order", [0, 1])
@pytest.mark.parametrize("mode", [[], ["--jobs", "1"]], ids=["single", "batch"])
def test_same_stem_in_two_folders(capsys, tmp_path, same_stem, order, mode):
    files = same_stem if order == 0 else same_stem[::-1]
    out = tmp_path / "o"
    code, _, _ = run_cli(capsys, "fit", *files, "--out", out, *mode, *FAST_CLI)
    assert code == 0
    from bayes_ves.batch.folder import stored_input

    for name, src in (("a__c", same_stem[0]), ("b__c", same_stem[1])):
        assert stored_input(out / f"{name}.nc")["input_path"] == str(src.resolve())
    assert not (out / "c.nc").exists()


def test_single_mode_never_overwrites_another_inputs_result(capsys, tmp_path, same_stem):
    out = tmp_path / "o"
    assert run_cli(capsys, "fit", same_stem[0], "--out", out, *FAST_CLI)[0] == 0
    before = (out / "c.nc").stat().st_mtime_ns
    code, out_text, _ = run_cli(capsys, "fit", same_stem[1], "--out", out, *FAST_CLI)
    assert code == 0 and "holds the fit of another input; writing this one as b__c.nc" in out_text
    assert (out / "c.nc").stat().st_mtime_ns == before and (out / "b__c.nc").exists()
    code, out_text, _ = run_cli(capsys, "fit", same_stem[0], "--out", out, *FAST_CLI)
    assert code == 0 and "replacing" in out_text and "an earlier fit of the same input" in out_text


def test_a_disk_full_while_plotting_keeps_the_result_done(monkeypatch, capsys, tmp_path, sim):
    # the result is written first; a plot that cannot be written is an error line naming it, not a failed curve
    import errno

    from matplotlib.figure import Figure

    from bayes_ves.batch.folder import read_manifest

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "fit", sim, "--out", out, "--max-steps", "300", "--noise", "gaussian")
    assert code == 1
    assert f"writing {out / 'sim_fit.png'} failed: no space left on the device" in err
    assert "the result" in err and "is written and recorded" in err and "OSError" not in err
    (row,) = read_manifest(out / "manifest.csv")
    assert row["status"] == "done" and (out / "sim.nc").exists() and (out / "sim_summary.txt").exists()


@pytest.mark.parametrize("jobs", [[], ["--jobs", "1"]], ids=["inline", "batch"])
def test_a_failed_refit_keeps_the_earlier_result_and_its_row(capsys, tmp_path, sim, jobs):
    from bayes_ves.batch.folder import read_manifest

    out = tmp_path / "o"
    assert run_cli(capsys, "fit", sim, "--out", out, *FAST_CLI, *jobs)[0] == 0
    before = (out / "sim.nc").read_bytes()
    # refused when read (a unit that contradicts the header), and when fitted (a path that does not apply)
    code, text, err = run_cli(capsys, "fit", sim, "--out", out, "--depth-unit", "nm", *FAST_CLI, *jobs)
    assert code != 0 and "the earlier result sim.nc is kept" in text + err
    code, text, err = run_cli(capsys, "fit", sim, "--out", out, *FAST_CLI, "--noise", "gp_ripple", "--method",
                              "quadrature", *jobs)
    assert code != 0 and "does not apply" in text + err and "the earlier result sim.nc is kept" in text + err
    assert "replaced when the new fit succeeds, kept if it fails" in text + err
    (row,) = read_manifest(out / "manifest.csv")
    assert row["status"].startswith("done") and (out / "sim.nc").read_bytes() == before
    assert run_cli(capsys, "fit", sim, "--out", out, *FAST_CLI, *jobs)[0] == 0     # and it is up to date
    assert "up to date" in "".join(capsys.readouterr()) or read_manifest(out / "manifest.csv")[0]["status"] \
        .startswith("done")


def test_file_given_twice_is_fitted_once(capsys, tmp_path, sim):
    code, out, _ = run_cli(capsys, "fit", sim, sim, "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0 and "given twice; fitted once" in out and out.count("sim.csv: 150 points") == 1
    # three times, one of them by another spelling of the path: one note that says so
    code, out, _ = run_cli(capsys, "fit", sim, sim, sim.parent / "." / sim.name, "--out", tmp_path / "o2", *FAST_CLI)
    assert code == 0 and out.count("fitted once") == 1 and "given 3 times; fitted once" in out


@pytest.mark.skipif(not AFM_DATA.is_dir(), reason=f"real AFM files not found at {AFM_DATA}")
def test_force_map_index_in_the_name(capsys, tmp_path):
    pytest.importorskip("afmformats")
    f = AFM_DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
    out = tmp_path / "o"
    for k in (0, 1):
        code, _, err = run_cli(capsys, "fit", f, "--index", k, "--radius", "10um", "--points", "1000", "--out", out,
                            *FAST_CLI)
        assert code == 0, err
    assert (out / f"{f.stem}_idx000.nc").exists() and (out / f"{f.stem}_idx001.nc").exists()
    assert not (out / f"{f.stem}.nc").exists()


# -- 5. groups.csv for bayes-ves pool ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def results(tmp_path_factory):
    from bayes_ves import fit

    d = tmp_path_factory.mktemp("nc")
    paths = []
    for k in range(3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths.append(fit(small_curve(rng=k), seed=k, max_steps=300).to_netcdf(d / f"v{k}.nc"))
    return paths


GROUPS = [
    ("a file in two groups", "v0.nc,bare\nv1.nc,bare\nv2.nc,actin\nv0.nc,actin\n", None,
     "v0.nc is listed in two groups, 'bare' and 'actin'"),
    ("a file given twice", "v0.nc,bare\nv1.nc,bare\nv2.nc,actin\n", [0, 1, 2, 0], "given twice"),
    ("groups name a file not given", "v0.nc,bare\nv1.nc,bare\nv2.nc,actin\nv9.nc,actin\n", None,
     "lists v9.nc, not given on the command line"),
    ("a file without a group", "v0.nc,bare\nv1.nc,bare\n", None, "v2.nc has no row in"),
    ("no file,group columns", "name,kind\nv0.nc,bare\n", None, "must be a CSV with columns 'file' and 'group'"),
]


@pytest.mark.parametrize(("what", "rows", "pick", "expected"), GROUPS, ids=[g[0] for g in GROUPS])
def test_groups_file(capsys, tmp_path, results, what, rows, pick, expected):
    g = tmp_path / "groups.csv"
    g.write_text(rows if rows.startswith("name") else "file,group\n" + rows)
    files = [results[k] for k in (pick or range(3))]
    code, _, err = run_cli(capsys, "pool", *files, "--groups", g, "--out", tmp_path / "p")
    assert code == 2 and expected in err
    assert not (tmp_path / "p").exists()


# -- 6. own hostile inputs: read right, or refused with the line ------------------------------------------------

def _rows_text(rows, fmt="{a},{b}", comma=False):
    lines = [fmt.format(a=f"{a:.8f}", b=f"{b:.8f}") for a, b in rows]
    return "\n".join(ln.replace(".", ",") for ln in lines) if comma else "\n".join(lines)


READ_RIGHT = [
    ("CRLF line ends", lambda r: ("depth [um],force [nN]\n" + _rows_text(r) + "\n").replace("\n", "\r\n"), "utf-8"),
    ("Latin-1 µ in the header", lambda r: "depth [µm],force [nN]\n" + _rows_text(r) + "\n", "latin-1"),
    ("whitespace and decimal commas", lambda r: "depth [um] force [nN]\n" + _rows_text(r, "{a} {b}", True), "utf-8"),
    ("tab and decimal commas", lambda r: "depth [um]\tforce [nN]\n" + _rows_text(r, "{a}\t{b}", True), "utf-8"),
    ("a delimiter at each line end", lambda r: "depth [um],force [nN],\n" + _rows_text(r, "{a},{b},"), "utf-8"),
    ("a third column", lambda r: "depth [um],force [nN],note\n" + _rows_text(r, "{a},{b},7"), "utf-8"),
    # columns are found by their header's names (issue 20): force first is read as force first
    ("force first, by its header", lambda r: "force [nN],depth [um]\n" + _rows_text(r, "{b},{a}"), "utf-8"),
]


@pytest.mark.parametrize(("what", "make", "encoding"), READ_RIGHT, ids=[c[0] for c in READ_RIGHT])
def test_read_right(tmp_path, um_nn, what, make, encoding):
    p = tmp_path / "c.csv"
    p.write_bytes(make(um_nn).encode(encoding))
    c = load_text(p)
    np.testing.assert_allclose(c.depth, um_nn[:, 0] * 1e-6, atol=1e-13)
    np.testing.assert_allclose(c.force, um_nn[:, 1] * 1e-9, atol=1e-16)


@pytest.mark.parametrize(("stray", "expected"), [("1,2,3", "line 62 has 3 column(s), the lines before 2"),
                                                 ("1", "line 62 has 1 column(s), the lines before 2")])
def test_a_stray_row_is_refused_not_read_in_part(tmp_path, um_nn, stray, expected):
    lines = _rows_text(um_nn).splitlines()
    p = tmp_path / "c.csv"
    p.write_text("depth [um],force [nN]\n" + "\n".join([*lines[:60], stray, *lines[60:]]) + "\n")
    with pytest.raises(DataFormatError) as exc:
        load_text(p)
    assert expected in str(exc.value)


def test_a_table_that_looks_like_an_instrument_export_is_read_as_a_table(capsys, tmp_path, um_nn):
    pytest.importorskip("afmformats")
    p = tmp_path / "excel.txt"              # tab-separated decimal commas, no header: looks like NT-MDT text
    p.write_text(_rows_text(um_nn, "{a}\t{b}", True) + "\n")
    from bayes_ves.curves.loading import load_curve

    c = load_curve(p, depth_unit="um", force_unit="nN")
    np.testing.assert_allclose(c.depth, um_nn[:, 0] * 1e-6, atol=1e-13)
    code, out, err = run_cli(capsys, "fit", p, "--radius", "10um", "--depth-unit", "um", "--force-unit", "nN",
                          "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0, err
    assert "excel.txt: 150 points" in out


def test_other_commands_writing_under_a_file(capsys, tmp_path, sim):
    code, _, err = run_cli(capsys, "simulate", sim / "x.csv", "--T0", "0.5mN/m", "--K-A", "0.1", "--radius", "10um")
    assert code == 2 and f"error: File exists: {sim}" in err and "in the way of a folder" in err
    code, _, err = run_cli(capsys, "inspect", sim, "--out", sim / "x.png")
    assert code == 2 and "in the way of a folder" in err


def test_batch_file_given_twice_is_fitted_once(capsys, tmp_path, sim):
    code, out, err = run_cli(capsys, "fit", sim, sim, "--jobs", "1", "--out", tmp_path / "o", *FAST_CLI)
    assert code == 0 and "is given twice; fitted once" in err and "1 of 1 curves done" in out
