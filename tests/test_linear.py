"""The closed-form least squares of the start and the signal checks (bayes_ves.inference.linear) against a
general bounded least-squares solver."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import bayes_ves as bv
from bayes_ves.inference.linear import nnls2, nnls2_moments, nnls2_solve


def _reference_sse(g, h, y, X):
    """min ||y - X beta - a g - c h||^2 over a, c >= 0, beta free, by scipy's bounded least squares."""
    A = np.column_stack([g, h] + ([] if X is None else [X]))
    m = 0 if X is None else X.shape[1]
    res = lsq_linear(A, y, bounds=(np.r_[0.0, 0.0, np.full(m, -np.inf)], np.full(2 + m, np.inf)),
                     method="bvls", tol=1e-14)
    return float(np.sum((y - A @ res.x) ** 2))


@pytest.mark.parametrize("baseline", ["none", "offset", "offset and tilt"])
def test_nnls2_is_the_bounded_least_squares(baseline):
    rng = np.random.default_rng(4)
    N, K = 60, 12
    x = np.linspace(0.0, 1.0, N)
    X = {"none": None, "offset": np.ones((N, 1)), "offset and tilt": np.column_stack([np.ones(N), x])}[baseline]
    G = rng.standard_normal((K, N)) + x
    H = rng.standard_normal((K, N)) + x**2
    # data whose best fit has both amplitudes positive, one negative (held at 0), or both negative
    for y in (1.5 * G[0] + 0.7 * H[0] + 0.1 * rng.standard_normal(N), 1.5 * G[1] - 2.0 * H[1],
              -G[2] - H[2] + 0.3):
        A, C, sse = nnls2(G, H, y, X)
        assert np.all(A >= 0) and np.all(C >= 0)
        ref = np.array([_reference_sse(G[k], H[k], y, X) for k in range(K)])
        np.testing.assert_allclose(sse, ref, rtol=1e-9, atol=1e-12 * float(y @ y))
        # the residual of the returned amplitudes is the returned sse (beta refitted)
        for k in range(K):
            r = y - A[k] * G[k] - C[k] * H[k]
            if X is not None:
                r = r - X @ np.linalg.lstsq(X, r, rcond=None)[0]
            assert float(r @ r) == pytest.approx(sse[k], rel=1e-9, abs=1e-12 * float(y @ y))


def test_moments_serve_every_data_vector_exactly():
    """One nnls2_moments for many y (a curve and its negation): the same numbers as nnls2 each time."""
    rng = np.random.default_rng(5)
    G, H = rng.random((30, 80)), rng.random((30, 80)) ** 2
    X = np.column_stack([np.ones(80), np.linspace(0, 1, 80)])
    m = nnls2_moments(G, H, X)
    for y in (rng.standard_normal(80), -rng.standard_normal(80), G[3] + H[5]):
        for got, want in zip(nnls2_solve(m, G, H, y), nnls2(G, H, y, X), strict=True):
            np.testing.assert_array_equal(got, want)
    for got, want in zip(nnls2_solve(nnls2_moments(G, H, True), G, H, G[0]), nnls2(G, H, G[0], np.ones((80, 1))),
                         strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("tilt", [True, False])
def test_the_scan_on_moments_is_the_scan_on_columns(tilt):
    """The contact scan of the data (and of its negation, the sign check) on the compiled moments of
    (y, G, H, 1, depth) gives the columns' numbers to rounding; other data, and a run without numba, take the
    columns; the best offset's columns are that row of the full basis exactly."""
    from bayes_ves import compiled
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.linear import contact_basis, scan_contact
    from bayes_ves.inference.sampling import posterior_for

    from support import small_curve

    if not compiled.INSTALLED:
        pytest.skip("numba is not installed: the scan has only its columns path")
    curve = small_curve(7, n_points=600, noise_sd=5e-12)
    lp = posterior_for(curve, ModelSpec(radius=10e-6, noise="gaussian"))
    pri = lp.priors if tilt else lp.priors.replace(tilt=None)
    fm, d, y = lp.force_model, curve.depth, curve.force
    fast = contact_basis(fm, pri, d, y)
    assert fast.M is not None
    with compiled.disabled():
        slow = contact_basis(fm, pri, d, y)
    assert slow.M is None
    for data in (y, -y, 0.5 * y):
        a = scan_contact(fm, pri, d, data, basis=fast)
        with compiled.disabled():
            b = scan_contact(fm, pri, d, data, basis=slow)
        assert a.best == b.best
        np.testing.assert_allclose(a.sse, b.sse, rtol=1e-8)
        np.testing.assert_allclose(a.a[a.best], b.a[b.best], rtol=1e-8)
        np.testing.assert_allclose(a.c[a.best], b.c[b.best], rtol=1e-8, atol=1e-12 * abs(b.a[b.best]))
    assert fast._columns is not None                   # 0.5 y is not the basis's data: the columns were built
    g, h = contact_basis(fm, pri, d, y).columns(a.best)
    np.testing.assert_array_equal(g, fast.G[a.best])
    np.testing.assert_array_equal(h, fast.H[a.best])


@pytest.mark.parametrize("signal", [True, False])
@pytest.mark.parametrize("tilt", [True, False])
def test_the_scan_on_moments_keeps_its_digits_under_a_large_offset(signal, tilt):
    """A baseline 10 µN above zero under 5 pN of noise, with a baseline prior that holds it (what the baseline
    check's message advises): the signal check on the moments gives the columns' numbers (before centring,
    the sums of squares lost their digits: a pure-noise curve showed an indentation, 94 chi-square)."""
    import dataclasses

    from bayes_ves import compiled
    from bayes_ves.curves.simulate import simulate_curve
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.sampling import posterior_for
    from bayes_ves.inference.signal_checks import check_signal
    from bayes_ves.priors.distributions import Normal

    if not compiled.INSTALLED:
        pytest.skip("numba is not installed: the scan has only its columns path")
    n, off = 8000, 1e-5
    rng = np.random.default_rng(11)
    c = simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=n, max_depth_m=2e-6, rng=1, noise_sd=5e-12)
    force = off + 5e-12 * rng.standard_normal(n) + (c.force - np.median(c.force[c.depth < 0]) if signal else 0.0)
    c = dataclasses.replace(c, force=force)
    spec = ModelSpec(radius=10e-6, noise="gaussian", tilt=tilt)
    lp = posterior_for(c, spec)
    lp = posterior_for(c, dataclasses.replace(spec, priors=lp.priors.replace(baseline=Normal(off, off / 10))))

    def run():
        try:
            return check_signal(lp)["delta_chi2"]
        except bv.NoSignalError:
            return None

    fast = run()
    with compiled.disabled():
        slow = run()
    if signal:
        assert fast is not None and slow is not None
        assert fast == pytest.approx(slow, rel=1e-6)
    else:
        assert fast is None and slow is None


def test_a_basis_keeps_its_own_copy_of_the_data():
    """Data changed in place after the basis was made are fitted as they are now, not as they were."""
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.linear import contact_basis, scan_contact
    from bayes_ves.inference.sampling import posterior_for

    from support import small_curve

    curve = small_curve(2, n_points=400)
    lp = posterior_for(curve, ModelSpec(radius=10e-6, noise="gaussian"))
    fm, pri, d = lp.force_model, lp.priors, curve.depth
    y = np.array(curve.force)
    basis = contact_basis(fm, pri, d, y)
    y *= 2.0
    got = scan_contact(fm, pri, d, y, basis=basis)
    want = scan_contact(fm, pri, d, y, basis=contact_basis(fm, pri, d, y))
    assert got.best == want.best
    np.testing.assert_allclose(got.a[got.best], want.a[want.best], rtol=1e-8)


def test_the_coarse_to_fine_minimum_is_the_full_scans():
    """A coarse basis (every fourth offset, then around its scans' lowest local minima) and the signal check's
    _best_sse (one such scan on a basis of its own) find the full contact scan's minimum, where it lies and its
    amplitudes - of a curve, of its negation and of its reversed depth axis (the signal check's case), with and
    without the tilt, one coarse basis serving several scans as in a fit - and are never below it; the rows never
    computed are inf."""
    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.linear import COARSE_STRIDE, contact_basis, d0_grid, scan_contact
    from bayes_ves.inference.sampling import posterior_for
    from bayes_ves.inference.signal_checks import _best_sse

    from support import small_curve

    curves = [small_curve(k, n_points=600, noise_sd=s) for k, s in ((7, 5e-12), (8, 50e-12), (9, 200e-12))]
    curves.append(bv.simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=800, max_depth_m=6e-6,
                                    noise_sd=20e-12, d0=-400e-9, rng=3))
    checked = 0
    for curve in curves:
        lp = posterior_for(curve, ModelSpec(radius=11.4e-6, noise="gaussian"))
        assert d0_grid(lp.priors.d0).size > 4 * COARSE_STRIDE
        for d, signs in ((curve.depth, (1, -1)), (-curve.depth, (1,))):      # the scans the signal check runs
            y = curve.force
            coarse = contact_basis(lp.force_model, lp.priors, d, y, coarse=True)     # one basis, many scans
            full_basis = contact_basis(lp.force_model, lp.priors, d, y)
            for pri in (lp.priors, lp.priors.replace(tilt=None)):
                for data in (sign * y for sign in signs):
                    full = scan_contact(lp.force_model, pri, d, data, basis=full_basis)
                    got = scan_contact(lp.force_model, pri, d, data, basis=coarse)
                    assert got.best == full.best
                    assert float(np.min(got.sse)) == pytest.approx(float(np.min(full.sse)), rel=1e-12, abs=1e-30)
                    np.testing.assert_allclose([got.a[got.best], got.c[got.best]], [full.a[full.best],
                                               full.c[full.best]], rtol=1e-9, atol=1e-15)
                    assert np.all(got.sse[~coarse.done] == np.inf)
                    one = _best_sse(lp.force_model, pri, data, d)
                    assert one == pytest.approx(float(np.min(full.sse)), rel=1e-12, abs=1e-30)
                    assert one >= float(np.min(full.sse)) * (1 - 1e-12)
                    checked += 1
            assert 0.25 < coarse.done.mean() < 0.6
    assert checked == 24
