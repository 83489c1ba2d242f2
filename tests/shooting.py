"""An independent solver for the tests: shooting with scipy's solve_ivp.

It shares no code with bayes_ves.  It integrates Young-Laplace in arc length,

    dr/ds = cos psi,  dz/ds = sin psi,  dpsi/ds = dP/T - sin(psi)/r,

from the edge of the substrate contact (r = R_i, z = 0, psi = 0) until the
contour is tangent to the indenter, with area and volume as extra states, and
finds (dP/T, R_i) such that the volume is the sphere's and the apex sits at
2 R_v - delta.  Lengths are in units of R_v.
"""

from __future__ import annotations

import math

from scipy.integrate import solve_ivp
from scipy.optimize import root

RTOL = 1e-12


def shoot(p: float, Ri: float, half_angle_deg: float | None = None, probe: float | None = None):
    """Integrate one contour; p = dP/T, lengths in units of R_v.

    Returns a dict with the contact radius R1, the apex height h, area A and
    volume V of the closed vesicle.
    """
    theta = None if half_angle_deg is None else math.radians(half_angle_deg)

    def rhs(s, y):
        r, _z, psi, _A, _V = y
        return [math.cos(psi), math.sin(psi), p - math.sin(psi) / r,
                2 * math.pi * r, math.pi * r * r * math.sin(psi)]

    if theta is not None:
        def event(s, y):
            return y[2] - (1.5 * math.pi - theta)
    else:
        def event(s, y):
            return y[2] - math.pi - math.asin(min(y[0] / probe, 1.0))
    event.terminal = True
    event.direction = 1
    sol = solve_ivp(rhs, (0.0, 50.0), [Ri, 0.0, 0.0, 0.0, 0.0], method="DOP853",
                    rtol=RTOL, atol=1e-14, events=event)
    if not sol.t_events[0].size:
        raise RuntimeError("contour never met the indenter")
    r1, zc, _psi, A, V = sol.y_events[0][0]
    if theta is not None:
        cap_h = r1 / math.tan(theta)
        cap_A = math.pi * r1**2 / math.sin(theta)
        cap_V = math.pi * r1**3 / (3 * math.tan(theta))
        f_tip_over_T = math.pi * r1**2 * p + 2 * math.pi * r1 * math.cos(theta)
    else:
        phi = math.asin(r1 / probe)
        cap_h = probe * (1 - math.cos(phi))
        cap_A = 2 * math.pi * probe * cap_h
        cap_V = math.pi * cap_h**2 * (3 * probe - cap_h) / 3
        f_tip_over_T = math.pi * r1**2 * p + 2 * math.pi * r1 * math.sin(phi)
    return {
        "R1": r1, "h": zc - cap_h, "A": math.pi * Ri**2 + A + cap_A, "V": V - cap_V,
        "f_sub_over_T": math.pi * Ri**2 * p, "f_tip_over_T": f_tip_over_T,
    }


def solve(x: float, half_angle_deg: float | None = None, probe: float | None = None,
          guess: tuple[float, float] | None = None):
    """Shape at depth x = delta/R_v: returns eps, g = f/(T R_v), R_i, R_1 (units R_v), forces."""
    if guess is None:
        # the small-deformation guess: contact radius ~ sqrt(x)/2
        guess = (2.0, 0.5 * math.sqrt(x))

    def eqs(q):
        out = shoot(q[0], q[1], half_angle_deg, probe)
        return [out["V"] / (4 * math.pi / 3) - 1.0, out["h"] - (2.0 - x)]

    sol = root(eqs, guess, method="hybr", tol=1e-14)
    p, Ri = sol.x
    out = shoot(p, Ri, half_angle_deg, probe)
    resid = eqs(sol.x)
    if max(abs(v) for v in resid) > 1e-11:
        raise RuntimeError(f"shooting did not converge: {resid}")
    return {
        "eps": out["A"] / (4 * math.pi) - 1.0,
        "g": out["f_sub_over_T"],
        "g_tip": out["f_tip_over_T"],
        "R_i": Ri, "R_1": out["R1"], "p": p,
    }


def random_guess_from(shape, radius):
    """A starting point for :func:`solve` from a bayes_ves shape, perturbed by 1 %."""
    return (float(shape.pressure_ratio) * radius * 1.01, float(shape.R_i) / radius * 0.99)


__all__ = ["random_guess_from", "shoot", "solve"]
