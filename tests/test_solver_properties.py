"""Property tests of the exact solver over theta in [5°, 89°] and R_v in [1, 50] µm."""

import math

import numpy as np
import pytest
import shooting
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayes_ves import Cone, force_curve, solve_shape
from bayes_ves.physics.solver import domain, universal_curves

UM = 1e-6
theta_st = st.floats(5.0, 89.0)
radius_st = st.floats(1.0, 50.0).map(lambda r: r * UM)
frac_st = st.floats(1e-4, 0.999)
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(theta=theta_st, radius=radius_st, frac=frac_st)
def test_geometry_is_consistent(theta, radius, frac):
    ind = Cone(theta)
    d = frac * domain(ind).x_max * radius
    s = solve_shape(d, radius=radius, indenter=ind)
    assert 0 < float(s.R_1) < float(s.R_i) < float(s.R_0)
    assert float(s.area_strain) > 0
    assert float(s.tip_height) == pytest.approx(2 * radius - d, rel=1e-12)
    # the equatorial radius follows from the first integral: R_0 = [1 + sqrt(1 + 4 (a R_i)^2)] / (2a)
    a = float(s.pressure_ratio) / 2
    lam = a * float(s.R_i)
    assert float(s.R_0) == pytest.approx((1 + math.sqrt(1 + 4 * lam**2)) / (2 * a), rel=1e-13)
    # the contact with the cone: R_1 = [-cos θ + sqrt(cos²θ + 4 λ²)] / (2a)
    c = math.cos(math.radians(theta))
    assert float(s.R_1) == pytest.approx((-c + math.sqrt(c * c + 4 * lam**2)) / (2 * a), rel=1e-9)


@SETTINGS
@given(theta=theta_st, r1=radius_st, r2=radius_st, frac=frac_st)
def test_scaling_with_radius(theta, r1, r2, frac):
    ind = Cone(theta)
    x = frac * domain(ind).x_max
    f1 = force_curve(x * r1, T0=2e-4, K_A=0.05, radius=r1, indenter=ind)
    f2 = force_curve(x * r2, T0=2e-4, K_A=0.05, radius=r2, indenter=ind)
    assert float(f1) / r1 == pytest.approx(float(f2) / r2, rel=1e-12)


@settings(max_examples=12, deadline=None)
@given(theta=theta_st, radius=radius_st, frac=st.floats(0.01, 0.99))
def test_matches_independent_shooting(theta, radius, frac):
    ind = Cone(theta)
    x = frac * domain(ind).x_max
    s = solve_shape(x * radius, radius=radius, indenter=ind)
    ref = shooting.solve(x, theta, guess=shooting.random_guess_from(s, radius))
    assert float(s.force_factor) == pytest.approx(ref["g"], rel=1e-8)
    assert float(s.area_strain) == pytest.approx(ref["eps"], rel=1e-8, abs=2e-14)


@SETTINGS
@given(theta=theta_st)
def test_virtual_work_random_angle(theta):
    ind = Cone(theta)
    lam = np.geomspace(3e-3, 0.9 * domain(ind).lam_max, 6)
    h = 1e-3
    pts = [universal_curves(lam * math.exp(k * h), indenter=ind) for k in (-2, -1, 1, 2)]

    def d(attr):
        a = [getattr(p, attr) for p in pts]
        return (a[0] - 8 * a[1] + 8 * a[2] - a[3]) / (12 * h)

    mid = universal_curves(lam, indenter=ind)
    np.testing.assert_allclose(4 * math.pi * d("area_strain") / d("x"), mid.g, rtol=2e-8)
