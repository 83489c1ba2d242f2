"""The package's exceptions and warnings: the type says what went wrong.

Every exception bayes_ves raises on purpose derives from :class:`BayesVesError`;
those about a bad value are also :class:`ValueError` (and so caught by code that
expects one), those about files and folders also :class:`OSError`, a non-finite number where none may be also
:class:`FloatingPointError`, a procedure that did not succeed also :class:`RuntimeError`.  The message
names the value, what was expected and the fix.  Warnings derive from
:class:`BayesVesWarning`.
"""

from __future__ import annotations

__all__ = [
    "BadNameError",
    "BadValueError",
    "BayesVesError",
    "BayesVesWarning",
    "ComputationError",
    "ConvergenceWarning",
    "DataFormatError",
    "IdentifiabilityWarning",
    "NoSignalError",
    "NumericalError",
    "OutputError",
    "PriorConflictWarning",
    "ResultFileError",
]


class BayesVesError(Exception):
    """Base class of every error bayes_ves raises on purpose."""


class BadValueError(BayesVesError, ValueError):
    """An argument or option has a value outside what it accepts."""


class BadNameError(BayesVesError, AttributeError):
    """A name that is not one of the package's (a parameter, an attribute), or an attempt to change an
    immutable object."""


class DataFormatError(BayesVesError, ValueError):
    """An input file cannot be read as the kind of file it claims to be (or its units are unknown)."""


class NoSignalError(BayesVesError, ValueError):
    """The data hold no indentation the model could be fitted to (pure noise, wrong sign or scale)."""


class ResultFileError(BayesVesError, ValueError):
    """A result file is missing, foreign, or damaged (its checksum does not match)."""


class OutputError(BayesVesError, OSError):
    """An output folder or file cannot be written."""


class NumericalError(BayesVesError, FloatingPointError):
    """A NaN or another non-finite number where none may be (raised, never swallowed): a bug to report,
    or draws outside the support they were stored for."""


class ComputationError(BayesVesError, RuntimeError):
    """A numerical procedure did not succeed: a solver did not converge, walkers could not be placed."""


class BayesVesWarning(UserWarning):
    """Base class of the package's warnings."""


class ConvergenceWarning(BayesVesWarning):
    """The chain did not meet the convergence criteria, or diagnostics look poor."""


class IdentifiabilityWarning(BayesVesWarning):
    """A parameter is not determined by the data: piled on a prior bound, or spanning its prior."""


class PriorConflictWarning(BayesVesWarning):
    """The data contradict a measured value given with its uncertainty (the radius with ``radius_sd``, the
    half-angle with ``half_angle_sd_deg``): the posterior lies far outside the measurement."""
