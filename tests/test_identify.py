"""Say what the data identify: no-signal curves are refused, parameters on prior bounds flagged."""

import warnings

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.errors import ConvergenceWarning, IdentifiabilityWarning, NoSignalError, PriorConflictWarning
from bayes_ves.models.likelihood import Param
from bayes_ves.priors.distributions import LogUniform, Normal, Uniform
from bayes_ves.results.identify import CONFLICT_SD, identifiability, prior_conflicts


@pytest.fixture(scope="module")
def curve():
    return bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=300, max_depth_m=3e-6, rng=1)


@pytest.mark.parametrize(("case", "match"), [
    ("noise", "no indentation in the data"),
    ("negated", "wrong sign - flip it"),
    ("reversed", "depth axis has the wrong sign"),
    ("n_as_nn", "units off by 1e9"),
])
def test_no_signal_is_an_error_not_a_result(curve, case, match):
    y = {"noise": np.random.default_rng(0).normal(0, 20e-12, curve.n_points), "negated": -curve.force,
         "reversed": curve.force, "n_as_nn": curve.force * 1e-9}[case]
    d = -curve.depth if case == "reversed" else curve.depth
    bad = bv.ForceCurve(depth=d, force=y, radius=10e-6, source=f"{case}.csv")
    with pytest.raises(NoSignalError, match=match) as info:
        bv.fit(bad, seed=1, max_steps=200)
    assert f"{case}.csv" in str(info.value) and isinstance(info.value, ValueError)


def test_a_clean_converged_fit_carries_no_warning(curve):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = bv.fit(curve, seed=4)
    assert r.warnings == [] and r.flags == {} and r.diagnostics["converged"]
    ident = r.diagnostics["identifiability"]
    assert all(ident[k]["status"] == "ok" for k in ("T0", "K_A", "d0", "sigma"))
    # the default Gaussian process on white noise: its amplitude down at its prior's floor and its length free -
    # recorded, and said in the summary's notes, but not warned of (nuisance parameters of a model that nests white
    # noise).  Whether the amplitude's mass within 2 % of the floor reaches EDGE_MASS (5 %) is a matter of the
    # draws: 0.042 on one machine, above 0.05 on another
    assert np.quantile(r.samples("gp_sigma"), 0.05) < 10 * r.priors["gp_sigma"].lo
    assert ident["gp_sigma"]["edge_mass"] > 0.01 and not any(f["warn"] for f in ident.values())
    assert r.diagnostics["signal"]["delta_chi2"] > 1000


def test_flags_on_bound_and_not_identified():
    rng = np.random.default_rng(0)
    params = [Param("radius", LogUniform(2e-6, 50e-6), False), Param("K_A", LogUniform(1e-3, 10.0), True),
              Param("d0", Uniform(-1e-6, 1e-6), False)]
    draws = {"radius": 2e-6 + np.abs(rng.normal(0, 0.3e-6, 4000)),           # piled on the floor
             "K_A": 10 ** rng.uniform(-3, 1, 4000),                           # the whole prior
             "d0": rng.normal(0, 1e-8, 4000)}                                 # well determined
    f = identifiability(draws, params)
    assert f["radius"]["status"] == "on_bound" and f["radius"]["bound"] == "lower"
    assert "Measure the vesicle radius" in f["radius"]["message"]
    assert f["K_A"]["status"] == "not_identified" and f["K_A"]["interval_fraction"] > 0.8
    assert f["d0"]["status"] == "ok"


def test_a_measurement_the_data_contradict_is_said():
    """A normal prior is a measurement: a posterior median more than CONFLICT_SD prior sd from it is reported,
    with the numbers and what to check; within it, or under a prior that is not a measurement, nothing."""
    rng = np.random.default_rng(3)
    measured = [Param("radius", Normal(10e-6, 1e-6, lo=2e-6, hi=50e-6), False),
                Param("half_angle_deg", Normal(18.0, 2.0, lo=10.0, hi=40.0), False)]
    far = {"radius": rng.normal(4.3e-6, 0.5e-6, 4000), "half_angle_deg": rng.normal(22.0, 1.5, 4000)}
    out = prior_conflicts(far, measured)
    assert len(out) == 1, out                                    # the half-angle is 2 sd off: no conflict
    assert "radius" in out[0] and "5.7 prior sd below the measured 10 ± 1 µm" in out[0], out[0]
    assert "--radius unknown" in out[0]
    high = prior_conflicts({"half_angle_deg": rng.normal(18.0 + 1.01 * CONFLICT_SD * 2.0, 0.5, 4000)}, measured)
    assert len(high) == 1 and "above the measured 18 ± 2 deg" in high[0] and "--half-angle" in high[0]
    assert prior_conflicts({"radius": rng.normal(4.3e-6, 0.5e-6, 4000)},
                           [Param("radius", LogUniform(2e-6, 50e-6), False)]) == []


def test_a_real_curve_that_contradicts_its_measured_radius_warns(tmp_path):
    """The shipped JPK curve with a radius "measured" as 10 ± 1 µm: the curve puts it near 4 µm (5-6 sd off).
    The fit says so - a PriorConflictWarning, kept in the result and in its file - instead of printing the
    compromise as a clean measurement."""
    pytest.importorskip("afmformats")
    from pathlib import Path

    from bayes_ves.results.result import load_result

    c = bv.load_curve(Path(bv.__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = bv.fit(c, radius=10e-6, radius_sd=1e-6, half_angle_sd_deg=2.0, noise="ar1", seed=2)
    said = [str(w.message) for w in caught if issubclass(w.category, PriorConflictWarning)]
    assert len(said) == 1 and "contradict the measured radius" in said[0], said
    assert float(r.summary.loc["radius", "q95"]) < 7e-6
    assert said[0] in r.warnings
    assert said[0] in load_result(r.to_netcdf(tmp_path / "r.nc")).warnings


def test_unmeasured_radius_on_a_shallow_curve_is_flagged(curve):
    shallow = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=200, max_depth_m=0.8e-6, rng=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = bv.fit(shallow, radius=None, seed=1, max_steps=3000)
    flagged = r.flags
    assert flagged, r.format_summary()
    assert any(issubclass(w.category, IdentifiabilityWarning) for w in caught)
    assert any(word in r.format_summary() for word in ("ON PRIOR BOUND", "NOT IDENTIFIED"))
    assert not any(issubclass(w.category, ConvergenceWarning) and "identif" in str(w.message) for w in caught)


def _members(rng, issues_of=()):
    from bayes_ves.population.pooling import VesiclePosterior

    out = []
    for k in range(6):
        mu = np.array([-3.3, -1.0 if k < 3 else -0.5]) + rng.normal(0, 0.05, 2)
        draws = mu + 0.05 * rng.standard_normal((400, 2))
        out.append(VesiclePosterior(f"v{k}", draws, (LogUniform(1e-6, 0.1), LogUniform(1e-3, 10.0)),
                                    issues=("fit not converged",) if k in issues_of else ()))
    return out


def test_pool_names_unreliable_vesicles_and_can_leave_them_out():
    from bayes_ves.population.pooling import PoolingWarning

    rng = np.random.default_rng(0)
    members = _members(rng, issues_of=(1,))
    groups = ["bare"] * 3 + ["actin"] * 3
    with pytest.warns(PoolingWarning, match=r"1 of 6 vesicles have unreliable fits and are pooled anyway: v1"):
        kept = bv.pool(members, groups, seed=0, steps=500)
    assert kept.table.loc["bare", "n_vesicles"] == 3
    with pytest.warns(PoolingWarning, match=r"left out 1 vesicles with unreliable fits: v1 \(fit not converged\)"):
        left = bv.pool(members, groups, seed=0, steps=500, exclude_unreliable=True)
    assert left.table.loc["bare", "n_vesicles"] == 2 and "v1" not in left.vesicles.index
    with pytest.raises(ValueError, match="fewer than 2"):
        bv.pool(_members(rng, issues_of=(0, 1)), groups, seed=0, exclude_unreliable=True)


def test_from_result_records_why_a_fit_is_unreliable(curve):
    from bayes_ves.population.pooling import VesiclePosterior

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = bv.fit(curve, seed=1, max_steps=200, method="emcee")
    v = VesiclePosterior.from_result(r, name="short")
    assert "fit not converged" in v.issues
