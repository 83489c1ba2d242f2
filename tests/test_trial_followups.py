"""Issue 20, the second hostile trial's findings: each case that failed or was weak, as a test."""

import dataclasses
import warnings

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.curves.demo import demo_curve
from bayes_ves.errors import BadValueError, BayesVesError
from bayes_ves.inference.default_priors import default_priors
from bayes_ves.population.groups import match_groups, read_groups


def _tiny():
    return bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=1)


def test_the_curves_own_radius_disagreeing_with_priors_is_refused():
    """load_curve(..., radius=20e-6) then fit(curve, priors=<radius 11.4 µm>): not silently 11.4 µm."""
    c20 = dataclasses.replace(demo_curve(), radius=20e-6)
    pri = default_priors(float(np.ptp(c20.depth)), radius=11.4e-6, noise="gaussian")
    with pytest.raises(BadValueError, match=r"the curve's radius 2e-05 m .* and priors= disagree"):
        bv.fit(c20, priors=pri, max_steps=200, noise="gaussian")
    # the radius meant, given explicitly and agreeing with priors=, is accepted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = bv.fit(c20, radius=11.4e-6, priors=pri, max_steps=300, seed=1, noise="gaussian")
    assert r.priors.radius.value == pytest.approx(11.4e-6)


@pytest.mark.parametrize("kw", [{"tilt": "no"}, {"baseline": "yes"}, {"tilt": 0}])
def test_switches_must_be_booleans(kw):
    with pytest.raises(BadValueError, match="expected True or False"):
        bv.fit(_tiny(), max_steps=200, **kw)


def test_user_errors_from_python_are_bayes_ves_errors(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = bv.fit(_tiny(), max_steps=300, seed=1)
    with pytest.raises(BayesVesError, match="at least two"):
        bv.compare(r)
    with pytest.raises(BayesVesError, match="at least two"):
        bv.compare([r])
    with pytest.raises(BayesVesError, match="FitResults or result file paths"):
        bv.compare([r, 3])
    # result files by path are loaded
    a, b = r.to_netcdf(tmp_path / "a.nc"), r.to_netcdf(tmp_path / "b.nc")
    assert len(bv.compare([str(a), b])) == 2
    with pytest.raises(BayesVesError, match=r"names=\['a'\]: expected one label per fit \(2\)"):
        bv.compare([a, b], names=["a"])                 # was a ValueError from zip()
    with pytest.raises(BayesVesError, match="list of curves or paths"):
        bv.fit_many("g1.csv", out_dir=tmp_path / "fm")
    with pytest.raises(BayesVesError, match="expected a file name"):
        r.to_netcdf(5)
    with pytest.raises(BayesVesError, match=r"a result file ends in \.nc .* give e\.g\. '.*x\.nc'"):
        r.to_netcdf(tmp_path / "x.h5")                  # written, then load_result said "x.h5 is a curve"
    assert not (tmp_path / "x.h5").exists()


def test_groups_rows_with_folders_tell_apart_results_of_one_name(tmp_path):
    """alone/g1.nc and r2/g1.nc: two results of one file name in different folders."""
    paths = []
    for folder in ("alone", "r2"):
        (tmp_path / folder).mkdir()
        p = tmp_path / folder / "g1.nc"
        p.write_bytes(b"")                        # the names alone matter here
        paths.append(p)
    csv = tmp_path / "groups.csv"
    csv.write_text("file,group\nalone/g1.nc,A\nr2\\g1.nc,B\n")
    mapping = read_groups(csv)
    assert mapping == {"alone/g1.nc": "A", "r2/g1.nc": "B"}
    assert match_groups(paths, mapping) == ["A", "B"]
    # absolute paths too
    assert match_groups(paths, {str(paths[0]): "A", str(paths[1]): "B"}) == ["A", "B"]
    # the bare name stays ambiguous, and the message says how to tell them apart
    with pytest.raises(BadValueError, match="with its folder"):
        match_groups(paths, {"g1.nc": "A"})
    # a folder part that names no result falls back to the name (a groups file written elsewhere)
    one = [paths[0]]
    assert match_groups(one, {"elsewhere/g1.nc": "A"}) == ["A"]


def test_a_baseline_far_outside_its_prior_is_refused_not_fitted():
    """The hostile trial of the ninth session: a force offset of 1 µN (1000 sd of the baseline prior, which is
    for what is left after the baseline is subtracted) moved K_A by 2 sd with no word, 3 µN sent T0 and K_A to
    their prior bounds with exit status 0.  Such a curve is refused, naming the offset and the fix; a small
    residual offset still fits, and a prior that holds the offset fits it."""
    import dataclasses

    from bayes_ves import fit, simulate_curve
    from bayes_ves.priors.distributions import Normal

    c = simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=600, rng=1)
    with pytest.raises(BadValueError, match=r"baseline lies at 1e-06 N, 1000 sd of the baseline prior") as exc:
        fit(dataclasses.replace(c, force=c.force + 1e-6), seed=0)             # the default noise model
    assert "Subtract the pre-contact force level" in str(exc.value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = fit(c, seed=0, noise="gaussian")
        near = fit(dataclasses.replace(c, force=c.force + 5e-9), seed=0, noise="gaussian")
        pri = bv.ModelSpec(radius=10e-6, noise="gaussian").priors_for(c).replace(baseline=Normal(1e-6, 1e-8))
        held = fit(dataclasses.replace(c, force=c.force + 1e-6), priors=pri, seed=0, noise="gaussian")
    sd = plain.summary.loc["K_A", "sd"]
    for r in (near, held):                      # the same posterior as without the offset
        assert abs(r.summary.loc["K_A", "mean"] - plain.summary.loc["K_A", "mean"]) < 0.05 * sd
    assert held.summary.loc["baseline", "mean"] == pytest.approx(1e-6, rel=1e-3)


def test_compare_refuses_fits_with_too_few_draws_in_its_own_words():
    """The hostile trial: fits with max_draws=10 made compare fail inside arviz ('n_draws_tail must be at least
    5', 'index 0 is out of bounds'); it now says how many draws LOO needs and how to get them."""
    from bayes_ves import compare, fit, simulate_curve
    from bayes_ves.results.compare import MIN_LOO_DRAWS

    c = simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=300, rng=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        few = fit(c, seed=0, max_draws=10)
        full = fit(c, seed=0)
    with pytest.raises(BadValueError, match=rf"holds {few.samples('T0').size} posterior draws; PSIS-LOO needs at "
                                            rf"least {MIN_LOO_DRAWS}"):
        compare({"few": few, "full": full})
    assert len(compare({"a": full, "b": fit(c, seed=1)})) == 2


def test_a_fallback_for_too_few_draws_does_not_blame_a_prior_bound():
    """min_ess above what a short chain gives: the integration falls back, and the warning says why (it said
    "their posterior presses on a prior bound" for every cause, trial 2)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = bv.fit(_tiny(), method="emcee", max_steps=200, min_ess=1e6, seed=2, noise="gaussian")
    text = " ".join(str(w.message) for w in caught)
    assert "too few effective draws (a chain cut short by max_steps" in text and "presses on a prior" not in text
    assert r.diagnostics["linear"]["method"] == "fell-back"


def test_settings_that_can_never_be_met_and_negative_batch_seeds_are_refused(tmp_path):
    """max_rhat=0.9 ran to max_steps and warned; fit_many(seed=-3) ran where fit(seed=-1) is refused (trial 2)."""
    with pytest.raises(BayesVesError, match=r"max_rhat=0\.9 can never be met"):
        bv.fit(_tiny(), max_rhat=0.9)
    with pytest.raises(BayesVesError, match=r"seed=-3: expected the base seed, a non-negative integer"):
        bv.fit_many([_tiny()], out_dir=tmp_path / "fm", seed=-3)


def test_depths_a_thousand_times_too_small_fit_without_nan_warnings_and_are_flagged():
    """A curve whose depths were divided by 1000 by mistake (a 6 nm indentation) leaked ~280 numpy RuntimeWarnings
    ('invalid value encountered in subtract': rows of the exact amplitude's integral with an undefined mean) and
    its T0 sat on the prior bound (trial 2): no NaN arises now, and the result says what it is."""
    c = bv.simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=300, noise_sd=20e-12, rng=2)
    small = bv.ForceCurve(c.depth * 1e-3, c.force, radius=11.4e-6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = bv.fit(small, seed=1, noise="gaussian")
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert r.flags.get("T0") == "on_bound" and any("lyse" in w for w in r.warnings)


def test_a_curve_joined_to_a_copy_of_itself_is_warned():
    """ForceCurve(np.r_[d, d], np.r_[f, f]) narrowed the intervals quietly (trial 2); the text loader removed such
    rows, the arrays' path did not."""
    c = bv.simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=300, noise_sd=20e-12, rng=2)
    o = np.argsort(np.r_[c.depth, c.depth], kind="stable")
    twice = bv.ForceCurve(np.r_[c.depth, c.depth][o], np.r_[c.force, c.force][o], radius=11.4e-6)
    with pytest.warns(bv.ConvergenceWarning, match="300 of 600 points repeat another point exactly"):
        bv.fit(twice, seed=1, noise="gaussian")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        bv.fit(c, seed=1, noise="gaussian")
    assert not any("repeat another point" in str(w.message) for w in caught)


def test_the_second_mode_warning_says_what_ran_and_names_the_radius_only_when_sampled():
    """With the radius measured it said "radius = 1.14e-05 m ... measure the radius (CLI --radius)", and on the
    grid path "the walkers explored one mode" (trial 2)."""
    import pandas as pd

    from bayes_ves.inference.posterior import _mode_warnings

    scan = {"best": {"d0": 1e-7, "radius": 11.4e-6, "log_post": 0.0},
            "other_modes": [{"d0": 5e-7, "radius": 11.4e-6, "log_post": -2.0}]}
    fixed = pd.DataFrame({"q05": [0.8e-7], "q95": [1.2e-7]}, index=["d0"])
    (w,) = _mode_warnings(fixed, scan, deterministic=True)
    assert "second mode at d0 = 5e-07 m (" in w and "radius" not in w and "walkers" not in w
    assert "weighed both basins" in w
    free = pd.DataFrame({"q05": [0.8e-7, 5e-6], "q95": [1.2e-7, 8e-6]}, index=["d0", "radius"])
    (w,) = _mode_warnings(free, scan)
    assert "radius = 1.14e-05 m" in w and "the walkers explored one mode" in w and "measure the radius" in w
