"""Say what the data identify: no-signal curves are refused, parameters on prior bounds flagged."""

import warnings

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.distributions import LogUniform, Uniform
from bayes_ves.errors import ConvergenceWarning, IdentifiabilityWarning, NoSignalError
from bayes_ves.identify import identifiability
from bayes_ves.likelihood import Param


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
    assert all(f["status"] == "ok" for f in r.diagnostics["identifiability"].values())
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
