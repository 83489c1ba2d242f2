"""The bundled example curve used by ``bayes-ves demo``.

It resembles Schäfer et al. (Soft Matter 2015), Fig. 4: a bare GUV of radius
11.4 µm indented by an 18° cone, T0 = 0.76 mN/m, K_A = 0.026 N/m, 2000 points
to 6 µm with 20 pN white noise and the true contact 120 nm past the first
contact estimate.  It was made by :func:`make_demo_curve` (seed 4487, the
paper's page), and a test checks that the bundled file still matches it.
"""

from __future__ import annotations

from importlib import resources

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import load_text
from bayes_ves.physics.indenters import Cone

__all__ = ["DEMO_FILE", "DEMO_PARAMETERS", "demo_curve", "demo_text", "make_demo_curve"]

DEMO_FILE = "fig4_example.csv"
DEMO_PARAMETERS = {"T0": 0.76e-3, "K_A": 0.026, "radius": 11.4e-6, "half_angle_deg": 18.0, "n_points": 2000,
                   "max_depth_m": 6e-6, "pre_contact_m": 0.5e-6, "noise_sd": 20e-12, "d0": 120e-9,
                   "seed": 4487}


def make_demo_curve() -> ForceCurve:
    """Regenerate the example curve from :data:`DEMO_PARAMETERS`."""
    p = dict(DEMO_PARAMETERS)
    return simulate_curve(T0=p["T0"], K_A=p["K_A"], radius=p["radius"], indenter=Cone(p["half_angle_deg"]),
                          n_points=p["n_points"], max_depth_m=p["max_depth_m"], pre_contact_m=p["pre_contact_m"],
                          noise_sd=p["noise_sd"], d0=p["d0"], rng=p["seed"])


def demo_curve() -> ForceCurve:
    """The bundled example curve (read from the package data)."""
    with resources.as_file(resources.files("bayes_ves") / "data" / DEMO_FILE) as path:
        return load_text(path)


def demo_text() -> str:
    p = DEMO_PARAMETERS
    return (f"bayes-ves demo: a simulated bare GUV like Schäfer et al. 2015, Fig. 4 - R_v = "
            f"{p['radius'] * 1e6:g} µm, 18° cone, T0 = {p['T0'] * 1e3:g} mN/m, K_A = {p['K_A']:g} N/m, "
            f"{p['n_points']} points to {p['max_depth_m'] * 1e6:g} µm, {p['noise_sd'] * 1e12:g} pN noise, "
            f"true contact {p['d0'] * 1e9:g} nm past the estimate")
