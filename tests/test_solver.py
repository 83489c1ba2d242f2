"""Physics tests of the exact solver: identities, limits, references, independent ODE."""

import math

import numpy as np
import pytest
import shooting

# white-box on purpose: the shape family's own quadrature (its panel counts) and its tip-side force, which no
# public function exposes
import bayes_ves.physics._family as family
from bayes_ves import Cone, FlatPlate, Sphere, depth_at_force, force_curve, solve_shape
from bayes_ves.physics.solver import domain, max_depth, universal_curves

UM = 1e-6

# docs/theory.rst (reference values): independent ODE shooting at rtol 1e-12 (theta = 18°, R_v = 11.4 µm,
# T0 = 0.76 mN/m, K_A = 0.026 N/m)
REFERENCE = [  # depth [µm], force [N], area strain
    (0.05, 1.41504477e-11, 2.7232e-07),
    (0.5, 1.84164410e-10, 3.4866e-05),
    (2.0, 9.36712239e-10, 6.8064e-04),
    (6.0, 4.47389443e-09, 7.6355e-03),
    (10.0, 1.29504511e-08, 2.4471e-02),
]


def test_reference_table():
    depth = np.array([r[0] for r in REFERENCE]) * UM
    shape = solve_shape(depth, radius=11.4 * UM, indenter=Cone(18))
    force = shape.force(0.76e-3, 0.026)
    np.testing.assert_allclose(force, [r[1] for r in REFERENCE], rtol=1e-8)
    # area strain to the digits shown (5 significant figures)
    np.testing.assert_allclose(shape.area_strain, [r[2] for r in REFERENCE], rtol=5e-5)
    np.testing.assert_allclose(
        force_curve(depth, T0=0.76e-3, K_A=0.026, radius=11.4 * UM, indenter=Cone(18)), force, rtol=0)


def test_sphere_reference():
    # docs/theory.rst (reference values): R_v = 10 µm, R_p = 2.5 µm, delta = 2 µm
    shape = solve_shape(2 * UM, radius=10 * UM, indenter=Sphere(2.5 * UM))
    assert float(shape.area_strain) == pytest.approx(1.6933229e-3, rel=3e-8)
    assert float(shape.force_factor) == pytest.approx(0.23698752, rel=2e-8)
    # closed-form contact radius R_1 = R_i sqrt(a / (a + 1/R_p))
    a = float(shape.pressure_ratio) / 2
    assert float(shape.R_1) == pytest.approx(float(shape.R_i) * math.sqrt(a / (a + 1 / (2.5 * UM))), rel=1e-14)


def test_paper_fig2e_at_100nN():
    # docs/theory.rst (reference values): theta = 18°, R_v = 10 µm, T0 = 0.1 mN/m, K_A = 0.1 N/m, 100 nN
    d = depth_at_force(100e-9, T0=1e-4, K_A=0.1, radius=10 * UM, indenter=Cone(18))
    shape = solve_shape(d, radius=10 * UM, indenter=Cone(18))
    assert float(d) / (10 * UM) == pytest.approx(1.331, abs=5e-4)
    assert float(shape.area_strain) == pytest.approx(0.0656, abs=5e-5)
    assert float(shape.force(1e-4, 0.1)) == pytest.approx(100e-9, rel=1e-13)


@pytest.mark.parametrize("theta", [5.0, 18.0, 35.0, 60.0, 89.0])
def test_virtual_work(theta):
    """f = T dA/ddelta at constant volume, i.e. g = 4 pi d eps / dx."""
    ind = Cone(theta)
    lam = np.logspace(-2.5, math.log10(0.95 * domain(ind).lam_max), 25)
    h = 1e-3
    # fourth-order central differences in log(lam)
    pts = [universal_curves(lam * math.exp(k * h), indenter=ind) for k in (-2, -1, 1, 2)]

    def deriv(attr):
        a = [getattr(p, attr) for p in pts]
        return (a[0] - 8 * a[1] + 8 * a[2] - a[3]) / (12 * h)

    mid = universal_curves(lam, indenter=ind)
    ratio = 4 * math.pi * deriv("area_strain") / deriv("x") / mid.g
    # tolerance: difference error h^4 ~ 1e-12 plus round-off of eps (1e-13 relative) / h
    np.testing.assert_allclose(ratio, 1.0, rtol=2e-8)


def test_virtual_work_sphere():
    ind, kappa = Sphere(2.5 * UM), 0.25
    lam = np.logspace(-2, math.log10(0.9 * domain(ind, radius=10 * UM).lam_max), 12)
    h = 1e-3
    pts = [universal_curves(lam * math.exp(k * h), indenter=ind, size_ratio=kappa) for k in (-2, -1, 1, 2)]

    def deriv(attr):
        a = [getattr(p, attr) for p in pts]
        return (a[0] - 8 * a[1] + 8 * a[2] - a[3]) / (12 * h)

    mid = universal_curves(lam, indenter=ind, size_ratio=kappa)
    np.testing.assert_allclose(4 * math.pi * deriv("area_strain") / deriv("x") / mid.g, 1.0, rtol=2e-8)


@pytest.mark.parametrize("ind", [Cone(18), Cone(70), FlatPlate(), Sphere(3 * UM)], ids=repr)
def test_force_balances_and_volume(ind):
    """Tip and substrate carry the same force; the closed outline encloses V_v."""
    Rv = 10 * UM
    depth = np.linspace(0.05, 0.95, 7) * max_depth(radius=Rv, indenter=ind)
    shape = solve_shape(depth, radius=Rv, indenter=ind)
    lam = shape.lam
    fam = family.evaluate(lam, ind, None if ind.length_scale is None else ind.length_scale / Rv)
    np.testing.assert_allclose(fam.g_tip, fam.g, rtol=1e-13)
    for i in range(depth.size):
        r, z = shape.contour(4000, index=i)
        # volume of the closed outline by the trapezoid rule on int pi r^2 dz
        vol = -np.sum(0.5 * math.pi * (r[1:] ** 2 + r[:-1] ** 2) * np.diff(z))
        assert vol == pytest.approx(4 * math.pi * Rv**3 / 3, rel=2e-5)
        assert z[-1] == pytest.approx(float(shape.tip_height[i]), rel=1e-12)
        assert np.all(z >= 0)


def test_flat_plate_is_symmetric():
    Rv = 10 * UM
    for frac in (0.01, 0.3, 0.9):
        d = frac * max_depth(radius=Rv, indenter=FlatPlate())
        s = solve_shape(d, radius=Rv, indenter=FlatPlate())
        assert float(s.R_1) == pytest.approx(float(s.R_i), rel=1e-15)
        assert float(s.contact_height) == pytest.approx(float(s.tip_height), rel=1e-13)
        r, z = s.contour(2000)
        # the equator (largest r) lies half-way up
        assert z[np.argmax(r)] == pytest.approx(0.5 * float(s.tip_height), rel=2e-3)
        assert np.max(r) == pytest.approx(float(s.R_0), rel=1e-5)
    # and a 90° cone is the same object
    a = force_curve(3 * UM, T0=1e-4, K_A=0.1, radius=Rv, indenter=Cone(90))
    b = force_curve(3 * UM, T0=1e-4, K_A=0.1, radius=Rv, indenter=FlatPlate())
    assert a == pytest.approx(b, rel=1e-14)


def test_large_sphere_tends_to_flat_plate():
    Rv, d = 10 * UM, 3 * UM
    plate = solve_shape(d, radius=Rv, indenter=FlatPlate())
    diffs = []
    for Rp in (10 * Rv, 100 * Rv, 1000 * Rv):
        s = solve_shape(d, radius=Rv, indenter=Sphere(Rp))
        diffs.append(abs(float(s.force(1e-4, 0.1) / plate.force(1e-4, 0.1)) - 1))
        assert float(s.R_1 / s.R_i) < 1.0
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[2] < 1e-3
    # R_1 / R_i = (1 + 1/(a R_p))^(-1/2) -> 1: 100x the vesicle gives 1 - 0.5/(a R_p)
    s = solve_shape(d, radius=Rv, indenter=Sphere(1000 * Rv))
    assert float(s.R_1 / s.R_i) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("ind", [Cone(5), Cone(18), Cone(45), Cone(80), FlatPlate(), Sphere(2.5 * UM)], ids=repr)
def test_force_monotonic_and_limits(ind):
    Rv = 10 * UM
    depth = np.linspace(0, max_depth(radius=Rv, indenter=ind), 600)
    s = solve_shape(depth, radius=Rv, indenter=ind)
    f = s.force(2e-4, 0.05)
    assert f[0] == 0.0 and s.area_strain[0] == 0.0
    assert np.all(np.diff(f) > 0)
    assert np.all(np.diff(s.area_strain) > 0)
    assert np.all(np.diff(s.R_i) > 0)
    # delta -> 0: a sphere
    tiny = solve_shape(1e-6 * Rv, radius=Rv, indenter=ind)
    assert float(tiny.R_0) == pytest.approx(Rv, rel=1e-5)
    assert float(tiny.area_strain) < 1e-12
    assert float(tiny.pressure_ratio) == pytest.approx(2 / Rv, rel=1e-5)
    if isinstance(ind, Cone) and ind.half_angle_deg < 90:
        assert np.all(s.R_1[1:] < s.R_i[1:])


def test_cone_scaling():
    """f(delta; R_v) = R_v F(delta / R_v) for a cone."""
    x = np.array([1e-6, 1e-3, 0.1, 0.7, 1.5])
    base = force_curve(x * 10 * UM, T0=3e-4, K_A=0.04, radius=10 * UM, indenter=Cone(18))
    for Rv in (1 * UM, 3.7 * UM, 50 * UM):
        f = force_curve(x * Rv, T0=3e-4, K_A=0.04, radius=Rv, indenter=Cone(18))
        np.testing.assert_allclose(f / Rv, base / (10 * UM), rtol=1e-13)


@pytest.mark.parametrize("theta", [5.0, 18.0, 45.0, 75.0, 89.0])
def test_against_independent_shooting(theta):
    ind = Cone(theta)
    Rv = 7.3 * UM
    xmax = domain(ind).x_max
    for frac in (0.01, 0.2, 0.6, 0.97):
        shape = solve_shape(frac * xmax * Rv, radius=Rv, indenter=ind)
        ref = shooting.solve(frac * xmax, theta, guess=shooting.random_guess_from(shape, Rv))
        assert float(shape.force_factor) == pytest.approx(ref["g"], rel=1e-8)
        assert ref["g_tip"] == pytest.approx(ref["g"], rel=1e-9)
        # the ODE's own floor for A/(4 pi) - 1 is about 1e-14 absolute
        assert float(shape.area_strain) == pytest.approx(ref["eps"], rel=1e-8, abs=2e-14)
        assert float(shape.R_i) / Rv == pytest.approx(ref["R_i"], rel=1e-8)
        assert float(shape.R_1) / Rv == pytest.approx(ref["R_1"], rel=1e-8)
        assert float(shape.pressure_ratio) * Rv == pytest.approx(ref["p"], rel=1e-8)


def test_sphere_against_shooting():
    Rv, Rp = 10 * UM, 4 * UM
    for frac in (0.05, 0.5, 0.9):
        d = frac * max_depth(radius=Rv, indenter=Sphere(Rp))
        shape = solve_shape(d, radius=Rv, indenter=Sphere(Rp))
        ref = shooting.solve(d / Rv, probe=Rp / Rv, guess=shooting.random_guess_from(shape, Rv))
        assert float(shape.force_factor) == pytest.approx(ref["g"], rel=1e-8)
        assert float(shape.area_strain) == pytest.approx(ref["eps"], rel=1e-8, abs=2e-14)


@pytest.mark.parametrize("ind", [Cone(5), Cone(18), Cone(60), FlatPlate()], ids=repr)
def test_quadrature_converged(ind, monkeypatch):
    """A 5x finer quadrature changes nothing beyond round-off, from x = 1e-6 to the domain's end."""
    Rv = 10 * UM
    x = np.concatenate([np.logspace(-6, -1, 30), np.linspace(0.1, 1, 30) * domain(ind).x_max])
    coarse = solve_shape(x * Rv, radius=Rv, indenter=ind)
    lam = coarse.lam
    a = family.evaluate(lam, ind)
    monkeypatch.setattr(family, "_PANEL_W", 0.5)
    monkeypatch.setattr(family, "_N_PANEL", 40)
    monkeypatch.setattr(family, "_N_PLAIN", 80)
    b = family.evaluate(lam, ind)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12)
    np.testing.assert_allclose(a.g, b.g, rtol=1e-12)
    big = b.eps >= 1e-8
    np.testing.assert_allclose(a.eps[big], b.eps[big], rtol=1e-10)
    np.testing.assert_allclose(a.eps[~big], b.eps[~big], rtol=0, atol=1e-18)
    # and the depth found is the depth asked for
    np.testing.assert_allclose(a.x, x, rtol=1e-13)


def test_shallow_depths_keep_their_digits():
    """At x = 2.5e-5 (where 64 plain Gauss nodes lose digits) the strain is tiny but exact in sign."""
    Rv = 10 * UM
    s = solve_shape(np.logspace(-9, -4, 20) * Rv, radius=Rv, indenter=Cone(18))
    assert np.all(s.area_strain > 0)
    assert np.all(np.diff(s.area_strain) > 0)
    assert np.all(np.diff(s.force_factor) > 0)


def test_depth_at_force_roundtrip():
    Rv = 11.4 * UM
    d = np.linspace(0, 0.99 * max_depth(radius=Rv, indenter=Cone(18)), 50)
    f = force_curve(d, T0=7.6e-4, K_A=0.026, radius=Rv, indenter=Cone(18))
    back = depth_at_force(f, T0=7.6e-4, K_A=0.026, radius=Rv, indenter=Cone(18))
    np.testing.assert_allclose(back, d, rtol=1e-12, atol=1e-20)


def test_domain_is_enforced():
    Rv = 10 * UM
    dmax = max_depth(radius=Rv, indenter=Cone(18))
    assert dmax / Rv == pytest.approx(2.0, abs=1e-9)      # the apex reaches the substrate
    assert domain(Cone(18)).area_strain_max == pytest.approx(0.18, abs=0.005)
    with pytest.raises(ValueError, match=r"largest allowed depth is 2e-05 m \(20 µm\)"):
        solve_shape(2.0001 * Rv, radius=Rv, indenter=Cone(18))
    with pytest.raises(ValueError, match="metres"):
        solve_shape(3.0, radius=Rv, indenter=Cone(18))
    # a blunt cone ends at the strain bound instead
    d = domain(Cone(70))
    assert d.area_strain_max == pytest.approx(0.25, rel=1e-9) and "strain" in d.reason
    with pytest.raises(ValueError, match="MAX_AREA_STRAIN"):
        solve_shape(1.01 * d.x_max * Rv, radius=Rv, indenter=Cone(70))
    with pytest.raises(ValueError, match="largest force"):
        depth_at_force(1e-3, T0=1e-4, K_A=0.1, radius=Rv, indenter=Cone(18))
    with pytest.raises(ValueError, match=r"0\.99 of the probe radius"):
        solve_shape(0.999 * Rv * 2, radius=Rv, indenter=Sphere(2.5 * UM))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"depth": np.nan}, "non-finite"),
        ({"depth": [1e-6, np.inf]}, "non-finite"),
        ({"depth": -1e-7}, ">= 0"),
        ({"radius": 0.0}, "> 0"),
        ({"radius": -1e-6}, "> 0"),
        ({"radius": np.nan}, "> 0"),
        ({"radius": 11.4}, "micrometres"),
        ({"T0": -1e-4}, ">= 0"),
        ({"K_A": np.nan}, ">= 0"),
        ({"indenter": "cone"}, "not an Indenter"),
    ],
)
def test_bad_input(kwargs, match):
    args = {"depth": 1e-6, "T0": 1e-4, "K_A": 0.1, "radius": 10 * UM, "indenter": Cone(18)}
    args.update(kwargs)
    depth = args.pop("depth")
    with pytest.raises(ValueError, match=match):
        force_curve(depth, **args)


@pytest.mark.parametrize("angle", [0.0, -5.0, 90.5, 180.0, np.nan, "abc"])
def test_bad_cone(angle):
    with pytest.raises(ValueError, match=r"\(0, 90\]"):
        Cone(angle)


@pytest.mark.parametrize("angle", [0.31, 1.5])
def test_a_cone_angle_in_radians_is_refused_saying_so(angle):
    """Cone(0.31) (17.8° in radians) was taken as a 0.31° needle: T0 = 20 mN/m, with flags."""
    with pytest.raises(ValueError, match=rf"half_angle_deg={angle} is below 2°.*in radians\? {angle:g} rad is"):
        Cone(angle)
    assert Cone(5).half_angle_deg == 5.0


@pytest.mark.parametrize("radius", [0.0, -1e-6, np.inf, np.nan])
def test_bad_sphere(radius):
    with pytest.raises(ValueError, match="> 0"):
        Sphere(radius)
