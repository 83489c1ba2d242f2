"""Instrument files (via afmformats) and preprocessing of raw channels.

Real files: ../shared/data/afm (MIT, from the afmformats test suite; cells and gels, not
vesicles: the tests judge reading and the pipeline, not the tension model's numbers).
"""

import warnings

import numpy as np
import pytest

from bayes_ves import Cone, ForceCurve, fit, force_curve, load_curve
from bayes_ves.cli import main
from bayes_ves.curves.afm import is_afm_text, read_raw
from bayes_ves.curves.loading import is_text_file
from bayes_ves.curves.preprocess import Preprocessing, preprocess, robust_noise
from bayes_ves.curves.text import load_text
from bayes_ves.errors import DataFormatError
from bayes_ves.inference.sampling import ConvergenceWarning

from support import AFM_DATA, needs_afm_data

pytest.importorskip("afmformats", reason="afmformats (extra 'afm') is not installed")


READABLE = {  # file -> (curves, keyword arguments needed)
    "fmt-jpk-fd_spot3-0192.jpk-force": (1, {}),
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map": (4, {}),
    "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force": (1, {}),
    "fmt-igor-fd_U3_3_p10004.ibw": (1, {}),
    "fmt-tab-fd_version_0.13.3.tab": (1, {}),
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": (1, {"spring_constant": 0.1}),
    # its deflection channel is in nA: the sensitivity is in m/A here
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt":
        (1, {"spring_constant": 0.1, "sensitivity": 50.0}),
}


@needs_afm_data
@pytest.mark.parametrize("name", sorted(READABLE))
def test_real_files_load(name):
    n, kw = READABLE[name]
    out = load_curve(AFM_DATA / name, **kw)
    curves = out if isinstance(out, list) else [out]
    assert len(curves) == n
    for c in curves:
        assert isinstance(c, ForceCurve) and c.n_points >= 20
        assert c.depth.max() > 0 > c.depth.min()           # baseline before, indentation after the contact
        assert 1e-11 < c.force.max() < 1e-5                   # newtons: pN to µN
        assert abs(np.median(c.force[c.depth < 0])) < 5 * robust_noise(c.force[c.depth < 0]) + 1e-12
        assert any("tip position" in s for s in c.steps) and any("contact" in s for s in c.steps)
    if n > 1:
        assert len({c.position for c in curves}) == n        # force map: each curve has its position


@needs_afm_data
def test_files_without_calibration_say_how_to_pass_it():
    with pytest.raises(ValueError, match=r"lacks spring constant: pass load_curve\(path, spring_constant="):
        load_curve(AFM_DATA / "fmt-jpk-fd_single-modified_2023.jpk-force")
    # with the spring constant supplied it reads, but its approach never touches the sample
    with pytest.raises(ValueError, match="no contact found"):
        load_curve(AFM_DATA / "fmt-jpk-fd_single-modified_2023.jpk-force", spring_constant=0.05)
    with pytest.raises(ValueError, match=r"--spring-constant.*--sensitivity"):
        load_curve(AFM_DATA / "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force")
    with pytest.raises(ValueError, match="sensitivity"):
        load_curve(AFM_DATA / "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt")
    with pytest.raises(ValueError, match=r"spring constant is unknown.*--spring-constant"):
        load_curve(AFM_DATA / "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv")


REFUSED = {  # file -> what the message must say (each also read in test_files_without_calibration_say_how_to_pass_it)
    "fmt-jpk-fd_single-modified_2023.jpk-force": r"lacks spring constant: pass load_curve\(path, spring_constant=",
    "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": r"--spring-constant.*--sensitivity",
}


@needs_afm_data
def test_every_real_file_is_read_or_refused_with_its_reason():
    files = sorted(p.name for p in AFM_DATA.iterdir() if not p.name.startswith(("README", "LICENSE")))
    assert files == sorted(READABLE | REFUSED), "a file in the shared folder that no test reads"
    for name, match in REFUSED.items():
        with pytest.raises(DataFormatError, match=match):
            load_curve(AFM_DATA / name)


TEXT_EXPORTS = {  # the real text exports: each refused by the table reader, naming its format and load_curve
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": "is an AFM Workshop force-curve export",
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": "looks like an NT-MDT Nova export",
    "fmt-tab-fd_version_0.13.3.tab": "is afmformats' own tab-separated export",
}


@needs_afm_data
@pytest.mark.parametrize("name", sorted(TEXT_EXPORTS))
def test_real_text_exports_are_refused_by_the_table_reader_with_the_reason(name):
    # before: "line 2 is not two numbers", "depths reach 8000 m" and numpy's own ValueError (.tab)
    assert not is_text_file(AFM_DATA / name)
    with pytest.raises(DataFormatError) as exc:
        load_text(AFM_DATA / name)
    msg = str(exc.value)
    assert name in msg and TEXT_EXPORTS[name] in msg and "bayes_ves.load_curve(path" in msg and "bayes-ves fit" in msg
    _, kw = READABLE[name]
    assert isinstance(load_curve(AFM_DATA / name, **kw), ForceCurve)       # the loader that reads it


@needs_afm_data
def test_text_detection_and_segments():
    assert is_afm_text(AFM_DATA / "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv")
    assert is_afm_text(AFM_DATA / "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt")
    raw = read_raw(AFM_DATA / "fmt-igor-fd_U3_3_p10004.ibw")[0]
    with pytest.raises(ValueError, match="no retract segment"):
        raw.select("retract")
    c = load_curve(AFM_DATA / "fmt-igor-fd_U3_3_p10004.ibw")
    assert any("turns around" in s for s in c.steps)        # approach and retract in one segment
    retract = load_curve(AFM_DATA / "fmt-jpk-fd_spot3-0192.jpk-force", segment="retract")
    assert retract.n_points > 20


def test_broken_files(tmp_path):
    bad = tmp_path / "broken.jpk-force"
    bad.write_bytes(b"PK\x03\x04 this is not a zip archive at all" * 10)
    with pytest.raises(ValueError, match="could not be read"):
        load_curve(bad)
    empty = tmp_path / "empty.jpk-force"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_curve(empty)
    with pytest.raises(ValueError, match="unsupported file type"):
        load_curve(tmp_path.joinpath("x.docx").write_bytes(b"x") and tmp_path / "x.docx")


def _raw(seed, *, tilt=2e-4, offset=-3e-10, k=0.03, noise=20e-12, contact=10e-6, n=3000):
    """Raw channels from the model: tip from 14.5 µm down to 4 µm, the vesicle top at `contact`."""
    rng = np.random.default_rng(seed)
    tip = np.linspace(14.5e-6, 4e-6, n)
    true = force_curve(np.clip(contact - tip, 0, None), T0=0.76e-3, K_A=0.026, radius=11.4e-6, indenter=Cone(18))
    measured = true + offset + tilt * tip + rng.normal(0, noise, n)
    return tip + measured / k, measured, tip, true


def test_preprocessing_recovers_contact_and_removes_tilt():
    for seed in range(5):
        height, force, tip, _ = _raw(seed)
        c = preprocess(height, force, spring_constant=0.03)
        # depth = tip(contact estimate) - tip: the true contact (tip = 10 µm) sits at depth d0
        d0 = float(np.interp(10e-6, tip[::-1], c.depth[::-1]))
        # the estimate is late by at most the depth where the force reaches 5 noise sds (~0.3 µm)
        assert -0.35e-6 < d0 <= 0.02e-6, d0
        base = c.depth < d0 - 0.2e-6
        slope = np.polyfit(c.depth[base], c.force[base], 1)[0]
        assert abs(slope) < 2e-5                                # the 2e-4 N/m tilt is gone
        assert abs(np.mean(c.force[base])) < 3e-12              # and the offset
        assert robust_noise(c.force[base]) == pytest.approx(20e-12, rel=0.1)


def test_preprocessing_steps_are_explicit():
    height, force, *_ = _raw(1)
    c = preprocess(height[::-1], -force[::-1], spring_constant=0.03,
                   settings=Preprocessing(max_force=2e-9, n_points=500))
    text = " | ".join(c.steps)
    for word in ("reversed", "flipped the force sign", "tip position", "baseline", "contact", "crop", "binned"):
        assert word in text, word
    assert c.n_points <= 600 and c.force.max() <= 2.1e-9
    with pytest.raises(ValueError, match="spring constant is unknown"):
        preprocess(height, force, spring_constant=None)
    c2 = preprocess(height, force, spring_constant=None, settings=Preprocessing(tip_correction=False))
    assert "no deflection correction" in " ".join(c2.steps)
    with pytest.raises(ValueError, match="no contact found"):
        preprocess(height, np.random.default_rng(0).normal(0, 1e-11, height.size), spring_constant=0.03)


def test_instrument_and_text_curves_are_binned_by_one_rule(tmp_path):
    """--points bins to exactly that many points for instrument data as for text files (one function,
    bayes_ves.curves.binning.reduce_points): every point enters a bin (none dropped: the instrument path's old
    equal-count bins dropped the remainder), the mean force is kept, and a choice leaving fewer than 5
    points past the contact is refused naming a choice that works."""
    from bayes_ves.curves.binning import binning_steps
    from bayes_ves.curves.text import load_text, save_text

    height, force, *_ = _raw(3, n=3001)
    full = preprocess(height, force, spring_constant=0.03)
    c = preprocess(height, force, spring_constant=0.03, settings=Preprocessing(n_points=700))
    assert c.n_points == 700
    assert np.mean(c.force) == pytest.approx(np.mean(full.force), rel=2e-3)
    assert binning_steps(c, chosen_only=True) and "3001 -> 700 points" in binning_steps(c)[0]
    text = load_text(save_text(full, tmp_path / "c.csv"), n_points=700)
    np.testing.assert_allclose(text.force, c.force, rtol=1e-9, atol=1e-21)
    with pytest.raises(ValueError, match="raise --points to at least"):
        preprocess(height, force, spring_constant=0.03, settings=Preprocessing(n_points=20, max_depth=0.3e-6))


def test_raw_to_posterior_end_to_end():
    height, force, *_ = _raw(7, n=2500)
    curve = preprocess(height, force, spring_constant=0.03, radius=11.4e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = fit(curve, seed=5)
    for par, truth in (("T0", 0.76e-3), ("K_A", 0.026)):
        row = r.summary.loc[par]
        assert row["q05"] - 2 * row["sd"] <= truth <= row["q95"] + 2 * row["sd"], (par, row.to_dict())


@needs_afm_data
def test_cli_fits_a_real_jpk_file(tmp_path, capsys):
    f = AFM_DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    assert main(["fit", str(f), "--radius", "10um", "--points", "600", "--seed", "1", "--max-steps", "3000",
                 "--out", str(tmp_path), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "K_A" in out and ("emcee: steps" in out or "deterministic posterior" in out)
    assert (tmp_path / f"{f.stem}.nc").exists()
    assert main(["inspect", str(f), "--out", str(tmp_path / "i.png")]) == 0
    out = capsys.readouterr().out
    assert "spring constant: 0.0434" in out and "first contact estimate" in out
    assert (tmp_path / "i.png").stat().st_size > 10_000
