"""Plots take and return figures and draw what they say."""

import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from bayes_ves import (
    Cone,
    fit,
    plots,
    solve_shape,
)
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.inference.sampling import ConvergenceWarning


@pytest.fixture(scope="module")
def result():
    curve = simulate_curve(T0=5e-4, K_A=0.05, radius=10e-6, n_points=300, rng=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return fit(curve, seed=1, max_steps=1500)


def test_plot_fit(result):
    fig = plots.plot_fit(result)
    main, resid = fig.axes[:2]
    assert main.get_ylabel() == "force [nN]" and "residual" in resid.get_ylabel()
    # data points as plotted match the curve in nN
    _, ys = main.lines[0].get_data()
    np.testing.assert_allclose(ys, result.curve.force * 1e9)
    assert len(main.child_axes) == 1          # the outline inset
    plt.close(fig)


def test_plot_corner_and_trace(result):
    fig = plots.plot_corner(result, truths=result.settings["truth"])
    names = list(result.summary.index)   # T0, K_A, d0, sigma, tilt, gp_sigma, gp_length, baseline (the default GP)
    n = len(names)
    assert n == 8 and len(fig.axes) == n * n
    assert "mN/m" in fig.axes[n * (n - 1)].get_xlabel()
    assert "pN/µm" in fig.axes[n * (n - 1) + names.index("tilt")].get_xlabel()     # the tilt, in its display unit
    assert "µm" in fig.axes[n * (n - 1) + names.index("gp_length")].get_xlabel()
    # a positive parameter spread over decades is shown in log10 (the process' amplitude on this clean curve)
    amp = result.samples("gp_sigma").ravel()
    assert plots._spans_decades(amp) and not plots._spans_decades(result.samples("sigma").ravel())
    assert fig.axes[n * (n - 1) + names.index("gp_sigma")].get_xlabel().startswith("log$_{10}$")
    assert not fig.axes[n * (n - 1) + names.index("sigma")].get_xlabel().startswith("log")
    assert plots._spans_decades(np.geomspace(1.0, 100.0, 50)) and not plots._spans_decades(np.linspace(1, 20, 50))
    assert not plots._spans_decades(np.linspace(-1.0, 100.0, 50))          # not positive: never in log10
    plt.close(fig)
    fig, = [plots.plot_trace(result)]
    assert len(fig.axes) == n            # one trace per parameter
    if result.diagnostics["method"]["method"] != "emcee":
        assert "deterministic path" in fig.axes[-1].get_xlabel()
    plt.close(fig)


def test_plot_outline_takes_ax():
    fig, ax = plt.subplots()
    s = solve_shape(3e-6, radius=10e-6, indenter=Cone(18))
    assert plots.plot_outline(s, ax=ax) is ax
    r, z = ax.lines[0].get_data()
    assert np.min(z) == 0.0 and np.max(np.abs(r)) == pytest.approx(float(s.R_0) * 1e6, rel=1e-3)
    plt.close(fig)


def test_plot_corner_keeps_corners_contour_message_off_the_terminal(result, caplog, monkeypatch):
    """corner logs 'Too few points to create valid contours' to the root logger for a pair piled into a few cells
    (a parameter at its prior's bound): it reached the terminal of CLI fits.  Dropped while the plot is drawn,
    and only that message: other records pass, and the root logger's filters are as before afterwards."""
    import logging

    import corner

    real = corner.corner

    def noisy(*a, **kw):
        logging.warning("Too few points to create valid contours")
        logging.warning("another message")
        return real(*a, **kw)

    monkeypatch.setattr(corner, "corner", noisy)
    before = list(logging.getLogger().filters)
    with caplog.at_level(logging.WARNING):
        fig = plots.plot_corner(result)
    assert "another message" in caplog.text and "Too few points" not in caplog.text
    assert logging.getLogger().filters == before
    plt.close(fig)


@pytest.mark.parametrize(("call", "match"), [
    (lambda r: plots.plot_fit(r, band=90), r"band=90: expected the central probability .* between 0 and 1"),
    (lambda r: plots.plot_fit(r, n_draws=0), r"n_draws=0: expected a whole number >= 1"),
    (lambda r: plots.plot_fit(r, n_draws=50.5), r"n_draws=50.5: expected a whole number"),
    (lambda r: plots.plot_fit(r, fig=plt.subplots()[1]), r"fig=Axes: expected a matplotlib Figure"),
    (lambda r: plots.plot_corner(r, names=["K_a"]), r"names: 'K_a' is not a parameter of this result - did you "
                                                    r"mean 'K_A'\?"),
    (lambda r: plots.plot_corner(r, truths={"KA": 0.05}), r"truths key 'KA' is not a parameter .* 'K_A'"),
    (lambda r: plots.plot_map([r]), r"plot_map takes the rows of a batch's manifest"),
], ids=["band-percent", "no-draws", "fractional-draws", "axes-as-fig", "name-typo", "truth-typo", "map-of-results"])
def test_plot_arguments_a_tired_user_gets_wrong(result, call, match):
    """Each was a raw numpy/matplotlib/corner error or, for truths, silently ignored (trial 2)."""
    from bayes_ves.errors import BadValueError

    with pytest.raises(BadValueError, match=match):
        call(result)
    plt.close("all")


def test_plot_corner_takes_one_name_and_a_simulated_truth(result):
    """names='T0' drew a corner of 'T' and '0' (KeyError); a simulated curve's truth keeps its extra keys."""
    fig = plots.plot_corner(result, names="T0", truths={"T0": 5e-4, "ar1_rho": 0.0, "waves_rms": 1e-11})
    assert len(fig.axes) == 1
    plt.close(fig)
