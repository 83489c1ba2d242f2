"""bayes_ves: Bayesian inference of membrane mechanics from AFM indentation of vesicles.

The tension-based membrane model (Schäfer, Vache, Kliesch & Janshoff, Soft
Matter 2015) gives the force of a conical (or spherical, or flat) indenter
pressed into a giant vesicle as a function of the pre-stress T0 [N/m] and the
area compressibility modulus K_A [N/m].  All interfaces use SI units.
"""

from .forward import ForwardModel
from .indenters import Cone, FlatPlate, Indenter, Sphere
from .solver import (
    MAX_AREA_STRAIN,
    Shape,
    depth_at_force,
    domain,
    force_curve,
    max_depth,
    solve_shape,
    universal_curves,
)

__all__ = [
    "MAX_AREA_STRAIN",
    "Cone",
    "FlatPlate",
    "ForwardModel",
    "Indenter",
    "Shape",
    "Sphere",
    "depth_at_force",
    "domain",
    "force_curve",
    "max_depth",
    "solve_shape",
    "universal_curves",
]

__version__ = "0.1.0"
