"""The fast forward model against the exact solver, off the table's nodes."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from bayes_ves import Cone, FlatPlate, Sphere, compiled, force_curve, solve_shape
from bayes_ves.physics.forward import ForwardModel

UM = 1e-6
RTOL = 1e-7


def _worst(approx, exact, x):
    err = np.abs(approx / exact - 1.0)
    k = int(np.argmax(err))
    return float(err[k]), float(np.ravel(x)[k])


@pytest.fixture(params=[True, False], ids=["numba", "numpy"])
def kernel_path(request):
    if request.param and not compiled.INSTALLED:
        pytest.skip("numba is not installed: the fused kernels are not available")
    if request.param:
        yield request.param
        return
    with compiled.disabled():
        yield request.param


@pytest.mark.parametrize("ind", [Cone(5), Cone(18), Cone(40), Cone(70), FlatPlate(), Sphere(3 * UM)], ids=repr)
def test_accuracy_against_exact_solver(ind, kernel_path):
    rng = np.random.default_rng(11)
    Rv = 9.3 * UM
    fm = ForwardModel(ind)
    xmax = fm.max_depth(Rv) / Rv
    x = np.sort(np.concatenate([np.exp(rng.uniform(math.log(1e-12), math.log(xmax), 1500)),
                                rng.uniform(0.5, 1.0, 300) * xmax, [xmax]]))
    exact = solve_shape(x * Rv, radius=Rv, indenter=ind)
    for T0, K_A in ((1e-4, 0.5), (1e-3, 0.02), (3e-4, 0.1)):
        f = fm.force(x * Rv, T0, K_A, Rv)
        err, where = _worst(f, exact.force(T0, K_A), x)
        assert err <= RTOL, f"worst relative error {err:.3g} at x = {where:.6g}"
    G, H = fm.basis(x * Rv, Rv)
    err, where = _worst(G, Rv * exact.force_factor, x)
    assert err <= RTOL, f"G: worst relative error {err:.3g} at x = {where:.6g}"
    # the exact solver's strain keeps 1e-9 relative digits only where eps >= 1e-8
    ok = exact.area_strain >= 1e-8
    err, where = _worst(H[ok], Rv * exact.force_factor[ok] * exact.area_strain[ok], x[ok])
    assert err <= RTOL, f"H: worst relative error {err:.3g} at x = {where:.6g}"


def test_small_strain_matches_virtual_work_integral():
    """At tiny depths H = g eps: compare eps with (1/4pi) int_0^x g dx by adaptive quadrature."""
    ind, Rv = Cone(18), 10 * UM
    fm = ForwardModel(ind)

    def g_of_u(u):
        return float(solve_shape(math.exp(u) * Rv, radius=Rv, indenter=ind).force_factor) * math.exp(u)

    for x in (1e-11, 1e-9, 1e-7, 1e-5):
        val, _ = quad(g_of_u, math.log(x) - 40, math.log(x), epsabs=0, epsrel=1e-12, limit=200)
        G, H = fm.basis(np.array([x * Rv]), Rv)
        assert float(H[0] / G[0]) == pytest.approx(val / (4 * math.pi), rel=RTOL)


def test_half_angle_variant(kernel_path):
    rng = np.random.default_rng(5)
    fm = ForwardModel(Cone(18), half_angle_range_deg=(10, 40))
    Rv = 12 * UM
    worst = (0.0, None)
    for theta in rng.uniform(10, 40, 6):
        xmax = fm.max_depth(Rv, theta) / Rv
        x = np.sort(np.concatenate([np.exp(rng.uniform(math.log(1e-10), math.log(xmax), 300)), [xmax]]))
        exact = force_curve(x * Rv, T0=2e-4, K_A=0.08, radius=Rv, indenter=Cone(theta))
        f = fm.force(x * Rv, 2e-4, 0.08, Rv, half_angle_deg=theta)
        err, where = _worst(f, exact, x)
        if err > worst[0]:
            worst = (err, (float(theta), where))
    assert worst[0] <= RTOL, f"worst relative error {worst[0]:.3g} at (theta, x) = {worst[1]}"
    # per-parameter-set angles broadcast like the other parameters
    th = np.array([12.0, 18.0, 33.3])
    d = np.linspace(0, 5 * UM, 50)
    many = fm.force(d, 2e-4, 0.08, Rv, half_angle_deg=th)
    for row, t in zip(many, th, strict=True):
        np.testing.assert_allclose(row, fm.force(d, 2e-4, 0.08, Rv, half_angle_deg=t), rtol=1e-14)


def test_broadcasting_shift_and_zero_before_contact(kernel_path):
    fm = ForwardModel(Cone(18))
    d = np.linspace(-1 * UM, 5 * UM, 301)
    T0 = np.array([1e-4, 5e-4, 1e-3])
    K_A = np.array([0.02, 0.1, 0.3])
    R = np.array([8 * UM, 11 * UM, 20 * UM])
    d0 = np.array([-0.2 * UM, 0.0, 0.3 * UM])
    f = fm.force(d, T0, K_A, R, shift=d0)
    assert f.shape == (3, 301)
    for w in range(3):
        ref = fm.force(d - d0[w], T0[w], K_A[w], R[w])
        assert ref.shape == (301,)
        np.testing.assert_allclose(f[w], ref, rtol=1e-13, atol=0)
        assert np.all(f[w][d - d0[w] <= 0] == 0.0)
        assert np.all(f[w][d - d0[w] > 0] > 0.0)
    # a (W, N) depth array gives the same
    np.testing.assert_allclose(fm.force(d[None, :] - d0[:, None], T0, K_A, R), f, rtol=1e-13)
    G, H = fm.basis(d, R, shift=d0)
    np.testing.assert_allclose(T0[:, None] * G + K_A[:, None] * H, f, rtol=1e-13)


def test_kernel_paths_agree():
    if not compiled.INSTALLED:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(2)
    d = np.linspace(-0.5 * UM, 6 * UM, 500)
    args = (10 ** rng.uniform(-4, -3, 8), 10 ** rng.uniform(-2, 0, 8), 11.4 * UM)
    kw = {"shift": rng.normal(0, 1e-7, 8)}
    for fm, extra in ((ForwardModel(Cone(18)), {}),
                      (ForwardModel(Cone(18), half_angle_range_deg=(10, 40)),
                       {"half_angle_deg": rng.uniform(10, 40, 8)})):
        fast = fm.force(d, *args, **kw, **extra)
        fast_basis = fm.basis(d, args[2], **kw, **extra)
        with compiled.disabled():
            slow = fm.force(d, *args, **kw, **extra)
            slow_basis = fm.basis(d, args[2], **kw, **extra)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=0)
        for a, b in zip(fast_basis, slow_basis, strict=True):      # G and H (one fused pass with numba)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


def test_domain_raise_and_mask(kernel_path):
    fm = ForwardModel(Cone(18))
    Rv = 10 * UM
    dmax = fm.max_depth(Rv)
    assert dmax == pytest.approx(2 * Rv, rel=1e-9)
    d = np.linspace(0, 1.5 * dmax, 20)
    with pytest.raises(ValueError, match="largest allowed depth is 2e-05 m"):
        fm.force(d, 1e-4, 0.1, Rv)
    f, inside = fm.force(np.linspace(0, dmax, 20), np.array([1e-4, 1e-4]), 0.1, Rv,
                         shift=np.array([0.0, -0.1 * dmax]), out_of_domain="mask")
    assert inside.tolist() == [True, False]
    assert np.all(f[1] == 0) and np.all(f[0][1:] > 0)
    f, inside = fm.force(np.linspace(0, dmax, 20), 1e-4, 0.1, Rv, out_of_domain="mask")
    assert inside.shape == () and bool(inside)
    # the angle table applies the strain bound to the interpolated strain
    fa = ForwardModel(Cone(18), half_angle_range_deg=(10, 40))
    d30 = fa.max_depth(Rv, 30.0)
    assert d30 < 2 * Rv
    _, ok = fa.force(np.array([0.999 * d30, 1.001 * d30]), 1e-4, 0.1, Rv, half_angle_deg=np.array([30.0, 30.0]),
                     shift=np.array([0.0, 0.0]), out_of_domain="mask")
    assert ok.tolist() == [False, False]  # both rows contain the deeper point
    _, ok = fa.force(np.array([0.999 * d30]), 1e-4, 0.1, Rv, half_angle_deg=30.0, out_of_domain="mask")
    assert bool(ok)
    with pytest.raises(ValueError, match="half-angle 30"):
        fa.force(np.array([1.001 * d30]), 1e-4, 0.1, Rv, half_angle_deg=30.0)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda fm: fm.force([1e-6, np.nan], 1e-4, 0.1, 1e-5), "non-finite"),
        (lambda fm: fm.force([1e-6], -1e-4, 0.1, 1e-5), ">= 0"),
        (lambda fm: fm.force([1e-6], 1e-4, 0.1, 0.0), "> 0"),
        (lambda fm: fm.force([1e-6], 1e-4, 0.1, 11.4), "micrometres"),
        (lambda fm: fm.force([1e-6], 1e-4, 0.1, 1e-5, half_angle_deg=20), "half_angle_range_deg"),
        (lambda fm: fm.force([1e-6], 1e-4, 0.1, 1e-5, out_of_domain="clip"), "out_of_domain"),
        (lambda fm: fm.force(np.ones((2, 3)) * 1e-6, np.ones(3) * 1e-4, 0.1, 1e-5), "rows"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call(ForwardModel(Cone(18)))


def test_bad_construction():
    with pytest.raises(ValueError, match="Indenter"):
        ForwardModel("cone")
    with pytest.raises(ValueError, match="2 <= low < high <= 43"):
        ForwardModel(Cone(18), half_angle_range_deg=(10, 60))
    with pytest.raises(ValueError, match="outside"):
        ForwardModel(Cone(50), half_angle_range_deg=(10, 40))
    fa = ForwardModel(Cone(18), half_angle_range_deg=(10, 40))
    with pytest.raises(ValueError, match=r"range is \[10.0, 40.0\]"):
        fa.force([1e-6], 1e-4, 0.1, 1e-5, half_angle_deg=45.0)
    fs = ForwardModel(Sphere(2 * UM))
    with pytest.raises(ValueError, match="one vesicle radius"):
        fs.force([1e-6], 1e-4, 0.1, np.array([8e-6, 9e-6]))


@pytest.mark.parametrize("ind, angle_free", [(Cone(17.5), False), (Cone(17.5), True), (Sphere(2.5e-6), False),
                                             (FlatPlate(), False)], ids=["cone", "cone-angle", "sphere", "plate"])
def test_area_strain_is_the_solvers_at_the_depth(ind, angle_free):
    """The force model's area strain (the basis's H / G, what the lysis-strain warning reads) is the exact
    solver's strain of the shape at that depth; outside the domain it is None, as the shape is."""
    from bayes_ves.models.tension import TensionModel

    m = TensionModel(ind, angle_free=angle_free)
    v = {"radius": 11.4e-6, "half_angle_deg": 25.0}
    for depth in (1e-9, 1e-7, 1e-6, 5e-6):
        shape = solve_shape(depth, radius=v["radius"], indenter=Cone(25.0) if angle_free else ind)
        assert m.area_strain(depth, v) == pytest.approx(float(shape.area_strain), rel=1e-7)
    assert m.area_strain(0.0, v) == 0.0
    assert m.area_strain(20 * v["radius"], v) is None
    assert m.deepest_shape(20 * v["radius"], v) is None
