"""Text curves as AFM software writes them (issue 20): columns found by their header names among
others, lines without data at the end, and JPK text exports (tests/data/jpk-force-save-text-export.txt:
a synthetic curve written in the layout of JPK Data Processing's 'Export data to text')."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from bayes_ves.cli import main
from bayes_ves.curves.loading import is_text_file, load_curve
from bayes_ves.curves.text import load_text
from bayes_ves.errors import BadValueError, BayesVesWarning, DataFormatError

JPK_TEXT = Path(__file__).parent / "data" / "jpk-force-save-text-export.txt"

D_UM = np.linspace(-1.0, 3.0, 60)                                      # depth [µm]
F_NN = np.clip(D_UM, 0, None) ** 1.5 * 0.8 + 0.01 * np.sin(7 * D_UM)   # force [nN]
T_S = np.arange(60) * 0.005


def _write(path, header, rows, sep=","):
    path.write_text(header + "\n" + "\n".join(sep.join(f"{v:.10g}" for v in r) for r in rows) + "\n")
    return path


# -- 1. columns found by their header names ---------------------------------------------------------------------

BY_NAME = [  # header, separator, rows, (depth column, force column) counting from 1, depth and force scale to SI
    ("time (s),height (um),depth (um),force (nN)", ",", np.column_stack([T_S, 10 - D_UM, D_UM, F_NN]), (3, 4),
     1e-6, 1e-9),
    ("Time [s]\tIndentation [um]\tForce [nN]", "\t", np.column_stack([T_S, D_UM, F_NN]), (2, 3), 1e-6, 1e-9),
    ("Force (N);Depth (m)", ";", np.column_stack([F_NN * 1e-9, D_UM * 1e-6]), (2, 1), 1, 1),
    ("Series Time (s),Vertical Deflection (N),Indentation (nm),Height (measured) (um)", ",",
     np.column_stack([T_S, F_NN * 1e-9, D_UM * 1e3, 10 - D_UM]), (3, 2), 1e-9, 1),
    ("depth_um force_pN time_s", " ", np.column_stack([D_UM, F_NN * 1e3, T_S]), (1, 2), 1e-6, 1e-12),
]


@pytest.mark.parametrize(("header", "sep", "rows", "where", "sd", "sf"), BY_NAME, ids=[b[0] for b in BY_NAME])
def test_depth_and_force_are_found_by_their_names(tmp_path, header, sep, rows, where, sd, sf):
    # before: the first two columns were taken: a time column was refused, force-then-depth was
    # refused as swapped, and a third column was dropped without a word
    p = _write(tmp_path / "c.txt", header, rows, sep)
    c = load_text(p)
    names = header.split(sep)
    np.testing.assert_allclose(c.depth, rows[:, where[0] - 1] * sd, rtol=1e-9)
    np.testing.assert_allclose(c.force, rows[:, where[1] - 1] * sf, rtol=1e-9)
    assert f"depth from column {where[0]} {names[where[0] - 1]!r}" in c.steps[0]
    assert f"force from column {where[1]} {names[where[1] - 1]!r}" in c.steps[0]
    assert "found by the header" in c.steps[0]


def test_a_tip_position_column_becomes_a_depth_from_a_contact_estimate(tmp_path):
    # JPK processed export: tip-sample separation decreases into the sample; before it was read as a depth
    sep_um = 2.0 - np.linspace(0, 5, 200)                       # contact at separation 0 (point 80)
    f_nn = np.clip(-sep_um, 0, None) ** 1.5 + 0.002 * np.random.default_rng(1).standard_normal(200) + 0.05
    rows = np.column_stack([sep_um, f_nn, sep_um + f_nn / 30, np.arange(200) * 1e-3])
    p = _write(tmp_path / "jpk_processed.csv",
               "Tip-Sample Separation (um),Vertical Deflection (nN),Height (measured) (um),Segment Time (s)", rows)
    c = load_text(p)
    assert "'Tip-Sample Separation (um)' is a tip position" in c.steps[0]
    assert any("first contact estimate" in s for s in c.steps) and any("baseline" in s for s in c.steps)
    shift = c.depth + sep_um[: c.n_points] * 1e-6                 # depth = separation at contact - separation
    np.testing.assert_allclose(shift, shift[0], atol=1e-12)
    assert abs(shift[0]) < 0.3e-6                                 # the contact estimate is near separation 0
    assert abs(np.median(c.force[c.depth < -0.5e-6])) < 1e-11     # the 0.05 nN offset is subtracted


def test_a_choice_among_candidates_is_said_and_a_tie_refused(tmp_path):
    rows = np.column_stack([D_UM, -D_UM, F_NN])
    p = _write(tmp_path / "two.csv", "Separation (um),Indentation (um),Force (nN)", rows)
    with pytest.warns(BayesVesWarning, match=r"column 1 'Separation \(um\)' could also be the depth"):
        c = load_text(p)
    np.testing.assert_allclose(c.depth, -D_UM * 1e-6, rtol=1e-9)
    assert "could also be the depth" in c.steps[0] and "columns=(i, j)" in c.steps[0]
    p = _write(tmp_path / "tie.csv", "depth (um),Force (nN),force (pN)", np.column_stack([D_UM, F_NN, F_NN * 1e3]))
    with pytest.raises(DataFormatError, match=r"columns 2 'Force \(nN\)' and 3 'force \(pN\)' both name the force"):
        load_text(p)
    c = load_text(p, columns=(0, 2))
    np.testing.assert_allclose(c.force, F_NN * 1e-9, rtol=1e-9)
    assert "(given: columns=(0, 2))" in c.steps[0]
    with pytest.raises(BadValueError, match=r"columns=\(0, 3\)"):
        load_text(p, columns=(0, 3))


def test_a_height_or_a_deflection_in_metres_is_refused_with_the_reason(tmp_path):
    # before: the height was read as the depth and the deflection refused as "columns swapped"
    rows = np.column_stack([10 - D_UM, F_NN * 1e-9 / 0.03, T_S])
    p = _write(tmp_path / "raw.csv", "Height (um),Vertical Deflection (m),Time (s)", rows)
    with pytest.raises(DataFormatError) as exc:
        load_text(p)
    msg = str(exc.value)
    assert "raw.csv" in msg and "no column of the header" in msg
    assert "column 1 'Height (um)' is a height" in msg and "load_curve" in msg
    assert "column 2 'Vertical Deflection (m)' is the cantilever deflection in m, not a force" in msg
    assert "columns=(depth index, force index)" in msg


def test_headerless_extra_columns_are_said(tmp_path):
    p = tmp_path / "plain.csv"
    p.write_text("\n".join(f"{a},{b},{t}" for a, b, t in zip(D_UM, F_NN, T_S, strict=True)) + "\n")
    with pytest.warns(BayesVesWarning, match="depth and force taken from columns 1 and 2 of 3"):
        c = load_text(p, depth_unit="um", force_unit="nN")
    np.testing.assert_allclose(c.depth, D_UM * 1e-6, rtol=1e-9)


def test_text_in_another_column_is_not_in_the_way(tmp_path):
    # before: numpy's ValueError escaped (could not convert 'approach')
    p = tmp_path / "seg.csv"
    p.write_text("depth [um],force [nN],segment\n"
                 + "\n".join(f"{a},{b},approach" for a, b in zip(D_UM, F_NN, strict=True)) + "\n")
    c = load_text(p)
    np.testing.assert_allclose(c.force, F_NN * 1e-9, rtol=1e-9)


# -- 2. lines without data, line ends, BOM, trailing delimiters -------------------------------------------------

def _rows(sep=",", end=""):
    return "\n".join(f"{a:.8g}{sep}{b:.8g}{end}" for a, b in zip(D_UM, F_NN, strict=True))


ENDINGS = [  # what, file text; those marked * raised before (numpy's ValueError, not even a DataFormatError)
    ("blank line", "depth [um],force [nN]\n" + _rows() + "\n\n"),
    ("* line of spaces", "depth [um],force [nN]\n" + _rows() + "\n   \n"),
    ("* spaces and tabs, then blank lines", "depth [um],force [nN]\n" + _rows() + "\n \t \n\n\n"),
    ("* CRLF, trailing delimiters and a line of spaces",
     ("depth [um],force [nN],\n" + _rows(end=",") + "\n \n").replace("\n", "\r\n")),
    ("* BOM, tabs with a tab at each line end, a line of a tab",
     "\ufeffdepth (um)\tforce (nN)\t\n" + _rows("\t", "\t") + "\n\t\n"),
    ("* spreadsheet's empty rows at the end", "depth [um];force [nN]\n" + _rows(";") + "\n;\n;;\n"),
    ("whitespace-separated, a line of spaces", "depth_um force_nN\n" + _rows(" ") + "\n    \n"),
]


@pytest.mark.parametrize(("what", "text"), ENDINGS, ids=[e[0] for e in ENDINGS])
def test_lines_without_data_are_read_not_refused(tmp_path, what, text):
    p = tmp_path / "c.csv"
    p.write_bytes(text.encode("utf-8"))
    c = load_text(p)
    assert c.n_points == D_UM.size
    np.testing.assert_allclose(c.depth, D_UM * 1e-6, rtol=1e-7)
    np.testing.assert_allclose(c.force, F_NN * 1e-9, rtol=1e-7)


def test_a_line_without_data_between_rows_is_skipped_but_a_short_row_is_not(tmp_path):
    lines = _rows().splitlines()
    p = tmp_path / "c.csv"
    p.write_text("depth [um],force [nN]\n" + "\n".join([*lines[:30], "  ", *lines[30:]]) + "\n")
    assert load_text(p).n_points == D_UM.size
    p.write_text("depth [um],force [nN]\n" + "\n".join([*lines[:30], "1.5,", *lines[30:]]) + "\n")
    with pytest.raises(DataFormatError, match="line 32"):
        load_text(p)


# -- 3. JPK text exports --------------------------------------------------------------------------------------

def _jpk_blocks(text):
    """{segment name: array of the numbers} of a JPK text export, parsed independently of bayes_ves."""
    out, name, rows = {}, None, []
    for ln in [*text.splitlines(), ""]:
        if ln.startswith("# segment:"):
            name = ln.split(":", 1)[1].strip()
        elif ln.strip() and not ln.startswith("#"):
            rows.append([float(v) for v in ln.split()])
        elif rows:
            out[name], rows = np.array(rows), []
    return out


def _k(text):
    return float(re.search(r"# springConstant: (\S+)", text).group(1))


def _rewrite_deflection(text, unit, factor, drop=()):
    """The export with vDeflection in ``unit`` (values times ``factor``) and the header keys ``drop`` removed."""
    out = []
    for ln in text.splitlines():
        if ln.startswith("# units:"):
            ln = "# units: m " + unit + " m m s s"
        elif any(ln.startswith(f"# {key}:") for key in drop):
            continue
        elif ln.strip() and not ln.startswith("#"):
            cells = ln.split()
            cells[1] = repr(float(cells[1]) * factor)
            ln = " ".join(cells)
        out.append(ln)
    return "\n".join(out) + "\n"


def test_a_jpk_text_export_is_read_as_one(tmp_path):
    # before: read as a plain table, columns 1 and 2 (the piezo height as the depth, no segments)
    text = JPK_TEXT.read_text()
    assert not is_text_file(JPK_TEXT)
    c = load_curve(JPK_TEXT, radius=11.4e-6)
    step = c.steps[0]
    assert "JPK text reader" in step and "approach segment, 120 points" in step
    assert "approach = the 'extend' segment" in step and "segments not used: pause" in step
    assert "height channel 'Height (measured) (strainGaugeHeight)'" in step and "vDeflection in N" in step
    assert c.spring_constant == pytest.approx(_k(text)) and c.radius == 11.4e-6
    ext = _jpk_blocks(text)["extend"]
    tip = ext[:, 3] - ext[:, 1] / _k(text)                 # measured height - deflection
    shift = c.depth + tip                                    # depth = tip at the contact estimate - tip
    np.testing.assert_allclose(shift, shift[0], atol=1e-12)
    assert 10.6e-6 < shift[0] < 11.2e-6                      # the synthetic vesicle's top is at tip = 11 µm
    assert 1.2e-9 < c.force.max() < 1.6e-9 and "tip position = height - force/k" in c.steps[1]
    retract = load_curve(JPK_TEXT, segment="retract")
    assert "retract = the 'retract' segment" in retract.steps[0] and retract.n_points == 120


def test_jpk_text_calibration_from_the_header_or_the_options(tmp_path):
    text = JPK_TEXT.read_text()
    k = _k(text)
    sens = float(re.search(r"# sensitivity: (\S+)", text).group(1))
    ref = load_curve(JPK_TEXT)
    stiffer = load_curve(JPK_TEXT, spring_constant=2 * k)
    assert "rescaled by the spring constant" in stiffer.steps[0]
    np.testing.assert_allclose(stiffer.force.max(), 2 * ref.force.max(), rtol=0.05)
    metres = tmp_path / "defl_m.txt"
    metres.write_text(_rewrite_deflection(text, "m", 1 / k))
    c = load_curve(metres)
    assert "vDeflection in m x k" in c.steps[0]
    np.testing.assert_allclose(c.force, ref.force, rtol=1e-6, atol=1e-16)
    volts = tmp_path / "defl_V.txt"
    volts.write_text(_rewrite_deflection(text, "V", 1 / (k * sens), drop=("sensitivity",)))
    with pytest.raises(DataFormatError, match=r"in volts.*sensitivity=<m/V> \(CLI: --sensitivity 60nm\)"):
        load_curve(volts)
    np.testing.assert_allclose(load_curve(volts, sensitivity=sens).force, ref.force, rtol=1e-6, atol=1e-16)
    no_k = tmp_path / "no_k.txt"
    no_k.write_text(_rewrite_deflection(text, "m", 1 / k, drop=("springConstant",)))
    with pytest.raises(DataFormatError, match=r"no spring constant: pass spring_constant=<N/m>.*--spring-constant"):
        load_curve(no_k)


def test_jpk_text_units_from_the_calibration_slots_or_refused(tmp_path):
    lines = JPK_TEXT.read_text().splitlines()
    slots = tmp_path / "slots.txt"                  # older exports: '# calibrationSlots:' only
    slots.write_text("\n".join(ln for ln in lines if not ln.startswith("# units:")) + "\n")
    np.testing.assert_array_equal(load_curve(slots).force, load_curve(JPK_TEXT).force)
    bare = tmp_path / "bare.txt"
    bare.write_text("\n".join(ln for ln in lines if not ln.startswith(("# units:", "# calibrationSlots:"))) + "\n")
    with pytest.raises(DataFormatError, match=r"no '# units:' .*not known whether vDeflection is in N, m or V"):
        load_curve(bare)


def test_jpk_text_without_segment_names_says_which_block_is_the_approach(tmp_path):
    p = tmp_path / "unnamed.txt"
    p.write_text("\n".join(ln for ln in JPK_TEXT.read_text().splitlines() if not ln.startswith("# segment:")))
    c = load_curve(p)
    assert "the first block is taken as the approach, the second as the retract" in c.steps[0]


def test_jpk_text_is_refused_by_the_table_reader_and_read_by_the_cli(tmp_path, capsys):
    with pytest.raises(DataFormatError, match=r"is a JPK text export.*load_curve"):
        load_text(JPK_TEXT)
    own = tmp_path / "own.txt"                     # a table's own '# columns:' comment is not JPK's
    own.write_text("# columns: depth force\n# units: um nN\n" + _rows(" ") + "\n")
    assert is_text_file(own) and load_text(own, depth_unit="um", force_unit="nN").n_points == D_UM.size
    out = tmp_path / "i.png"
    assert main(["inspect", str(JPK_TEXT), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "format: JPK text export" in printed and "first contact estimate" in printed and out.exists()


def test_a_cut_jpk_text_export_is_refused_with_the_line(tmp_path):
    lines = JPK_TEXT.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#")) + 10
    lines[k] = " ".join(lines[k].split()[:3])
    p = tmp_path / "cut.txt"
    p.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DataFormatError, match=rf"line {k + 1} holds 3 values but the '# columns:' line"):
            load_curve(p)
