"""log_sum_exp against scipy's logsumexp, and its edge cases."""

import numpy as np
import pytest
from scipy.special import logsumexp

from bayes_ves.inference.logsum import log_sum_exp


@pytest.mark.parametrize("axis", [None, 0, 1, -1])
@pytest.mark.parametrize("keepdims", [False, True])
def test_agrees_with_scipy(axis, keepdims):
    rng = np.random.default_rng(3)
    a = rng.normal(0, 300, (7, 11))                   # spreads of hundreds of nats: overflow without the shift
    a[2, :] = -np.inf                                 # a slice with nothing in it
    a[4, 3] = -np.inf
    b = rng.uniform(0, 2, a.shape)
    for weights in (None, b):
        got = log_sum_exp(a, axis=axis, b=weights, keepdims=keepdims)
        want = logsumexp(a, axis=axis, b=weights, keepdims=keepdims)
        assert np.shape(got) == np.shape(want)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)


def test_edge_cases():
    assert log_sum_exp(np.array([-np.inf, -np.inf])) == -np.inf
    assert log_sum_exp(np.array([])) == -np.inf
    assert log_sum_exp(np.array([1.0, np.inf])) == np.inf
    assert np.isnan(log_sum_exp(np.array([1.0, np.nan])))
    assert isinstance(log_sum_exp([0.0, 0.0]), float)
    assert log_sum_exp([0.0, 0.0]) == pytest.approx(np.log(2.0), rel=1e-15)
    assert log_sum_exp([1000.0, 1000.0]) == pytest.approx(1000.0 + np.log(2.0), rel=1e-15)
    np.testing.assert_array_equal(log_sum_exp(np.full((2, 3), -np.inf), axis=1), [-np.inf, -np.inf])
