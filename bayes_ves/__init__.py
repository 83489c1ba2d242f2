"""bayes_ves: Bayesian inference of membrane mechanics from AFM indentation of vesicles.

The tension-based membrane model (Schäfer, Vache, Kliesch & Janshoff, Soft
Matter 2015) gives the force of a conical (or spherical, or flat) indenter
pressed into a giant vesicle as a function of the pre-stress T0 [N/m] and the
area compressibility modulus K_A [N/m].  All interfaces use SI units.

The public API: the physics (:func:`force_curve`, :func:`solve_shape`, the
indenters), curves in (:func:`load_curve`, :func:`simulate_curve`), one fit
(:func:`fit`; :class:`ModelSpec` and :class:`SamplerSettings` for the
configuration as data), many fits (:func:`fit_many`), model comparison
(:func:`compare`), hierarchical pooling (:func:`pool`), the study report of a fit folder
(:func:`report`), the priors
(:class:`Priors`, :func:`default_priors` and the distributions) and the
registries of force and noise models.
"""

from bayes_ves._version import __version__
from bayes_ves.batch.run import fit_many
from bayes_ves.curves.curve import ForceCurve
from bayes_ves.curves.loading import load_curve
from bayes_ves.curves.preprocess import Preprocessing
from bayes_ves.curves.simulate import simulate_curve, simulate_real_like
from bayes_ves.errors import (
    BadValueError,
    BayesVesError,
    BayesVesWarning,
    ConvergenceWarning,
    DataFormatError,
    IdentifiabilityWarning,
    NoSignalError,
    OutputError,
    PriorConflictWarning,
    ResultFileError,
)
from bayes_ves.inference.config import ModelSpec, SamplerSettings
from bayes_ves.inference.default_priors import default_priors
from bayes_ves.inference.sampling import fit, fit_spec
from bayes_ves.models import FORCE_MODELS
from bayes_ves.noise import NOISE_MODELS
from bayes_ves.physics.forward import ForwardModel
from bayes_ves.physics.indenters import Cone, FlatPlate, Indenter, Sphere
from bayes_ves.physics.solver import (
    MAX_AREA_STRAIN,
    Shape,
    depth_at_force,
    domain,
    force_curve,
    max_depth,
    solve_shape,
    universal_curves,
)
from bayes_ves.population.groups import match_groups, read_groups
from bayes_ves.population.pooling import load_pool, pool
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.distributions import Fixed, LogUniform, Normal, Prior, Uniform
from bayes_ves.priors.parameters import PARAMETERS
from bayes_ves.report import report
from bayes_ves.results.compare import compare
from bayes_ves.results.result import FitResult, load_result

__all__ = [
    "FORCE_MODELS",
    "MAX_AREA_STRAIN",
    "NOISE_MODELS",
    "PARAMETERS",
    "BadValueError",
    "BayesVesError",
    "BayesVesWarning",
    "Cone",
    "ConvergenceWarning",
    "DataFormatError",
    "FitResult",
    "Fixed",
    "FlatPlate",
    "ForceCurve",
    "ForwardModel",
    "IdentifiabilityWarning",
    "Indenter",
    "LogUniform",
    "ModelSpec",
    "NoSignalError",
    "Normal",
    "OutputError",
    "Preprocessing",
    "Prior",
    "PriorConflictWarning",
    "Priors",
    "ResultFileError",
    "SamplerSettings",
    "Shape",
    "Sphere",
    "Uniform",
    "__version__",
    "compare",
    "default_priors",
    "depth_at_force",
    "domain",
    "fit",
    "fit_many",
    "fit_spec",
    "force_curve",
    "load_curve",
    "load_pool",
    "load_result",
    "match_groups",
    "max_depth",
    "pool",
    "read_groups",
    "report",
    "simulate_curve",
    "simulate_real_like",
    "solve_shape",
    "universal_curves",
]
