"""bayes_ves: Bayesian inference of membrane mechanics from AFM indentation of vesicles.

The tension-based membrane model (Schäfer, Vache, Kliesch & Janshoff, Soft
Matter 2015) gives the force of a conical (or spherical, or flat) indenter
pressed into a giant vesicle as a function of the pre-stress T0 [N/m] and the
area compressibility modulus K_A [N/m].  All interfaces use SI units.
"""

from ._version import __version__
from .data import ForceCurve
from .forward import ForwardModel
from .indenters import Cone, FlatPlate, Indenter, Sphere
from .loading import load_curve
from .results import FitResult, load_result
from .sampling import fit
from .simulate import simulate_curve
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
    "FitResult",
    "FlatPlate",
    "ForceCurve",
    "ForwardModel",
    "Indenter",
    "Shape",
    "Sphere",
    "__version__",
    "depth_at_force",
    "domain",
    "fit",
    "force_curve",
    "load_curve",
    "load_result",
    "max_depth",
    "simulate_curve",
    "solve_shape",
    "universal_curves",
]
