"""The vectorised R-hat and ESS (bayes_ves.inference.rank_stats) are arviz-stats' numbers."""

import warnings

import numpy as np
import pytest
from arviz_stats.base import array_stats

from bayes_ves.inference.rank_stats import ess_bulk, ess_tail, rank_diagnostics, rhat


def _ar1(rng, shape, rho):
    x = rng.standard_normal(shape)
    for i in range(1, shape[-1]):
        x[..., i] = rho * x[..., i - 1] + np.sqrt(1 - rho * rho) * x[..., i]
    return x


def _cases():
    rng = np.random.default_rng(0)
    yield "iid", rng.standard_normal((5, 4, 250))
    yield "correlated", _ar1(rng, (4, 32, 60), 0.8)
    yield "strongly correlated, odd draws", _ar1(rng, (3, 6, 301), 0.98)
    shifted = rng.standard_normal((3, 4, 200))
    shifted[:, 0] += 3.0                                 # one chain elsewhere: R-hat far above 1
    yield "unmixed", shifted
    yield "ties", np.round(rng.standard_normal((3, 4, 100)), 1)
    skew = rng.lognormal(0.0, 2.0, (2, 8, 125))
    skew[1] = 7.0                                         # a constant parameter
    yield "skewed and constant", skew
    yield "one chain", rng.standard_normal((2, 1, 400))
    nan = rng.standard_normal((2, 4, 50))
    nan[0, 1, 3] = np.nan
    yield "a NaN", nan
    yield "three draws", rng.standard_normal((2, 4, 3))
    stuck = np.zeros((1, 4, 100))
    stuck[0, :2] = 1.0                                    # chains stuck apart: the folded R-hat is NaN
    yield "stuck apart", stuck
    halves = np.zeros((1, 2, 8))
    halves[0, :, :4] = 1.0
    yield "stuck halves", halves
    yield "signs", np.sign(rng.standard_normal((40, 3, 17)))


@pytest.mark.parametrize(("label", "a"), list(_cases()), ids=[c[0] for c in _cases()])
def test_rank_stats_are_arviz(label, a):
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore")
        want = (array_stats.ess(a, method="bulk"), array_stats.ess(a, method="tail", prob=0.94),
                array_stats.rhat(a))
        got = (ess_bulk(a), ess_tail(a, 0.94), rhat(a))
        fused = rank_diagnostics(a, 0.94)                 # the fit's one pass: the same numbers
    for g, f, w in zip(got, fused, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=0, equal_nan=True)
        np.testing.assert_allclose(f, w, rtol=1e-9, atol=0, equal_nan=True)
    if label in ("unmixed", "stuck apart", "stuck halves"):
        assert np.all(got[2] > 1.1)                       # a NaN would pass the convergence check silently
    if label == "iid":
        assert np.all(got[2] < 1.02) and np.all(got[0] > 500)
