"""Every exception the package raises on purpose derives from BayesVesError (errors.py's promise).

The check reads the package's source: a ``raise`` of a built-in exception class (ValueError,
RuntimeError, FloatingPointError, OSError, ...) is a bug in the error hierarchy.  Abstract
methods (NotImplementedError) are for developers, not users, and are exempt.
"""

import ast
import builtins
from pathlib import Path

import pytest

import bayes_ves
from bayes_ves import errors

PACKAGE = Path(bayes_ves.__file__).parent
BUILTIN_EXCEPTIONS = {name for name, obj in vars(builtins).items()
                      if isinstance(obj, type) and issubclass(obj, BaseException)}
EXEMPT = {"NotImplementedError"}


def _raised_names(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name):
                yield node.lineno, exc.id


def test_no_builtin_exception_is_raised_on_purpose():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for line, name in _raised_names(ast.parse(path.read_text(encoding="utf-8"))):
            if name in BUILTIN_EXCEPTIONS and name not in EXEMPT:
                bad.append(f"{path.relative_to(PACKAGE)}:{line}: raise {name}")
    assert not bad, "raise a bayes_ves.errors class instead:\n" + "\n".join(bad)


def test_the_scan_finds_a_builtin_raise():
    # the scan itself can fail: a plain ValueError is seen
    tree = ast.parse("def f():\n    raise ValueError('x')\n")
    assert [n for _, n in _raised_names(tree)] == ["ValueError"]


@pytest.mark.parametrize("name", errors.__all__)
def test_every_error_class_is_a_bayes_ves_error_or_warning(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.BayesVesError | errors.BayesVesWarning)


def test_errors_are_still_the_builtin_kinds_callers_catch():
    assert issubclass(errors.BadValueError, ValueError)
    assert issubclass(errors.NumericalError, FloatingPointError)
    assert issubclass(errors.ComputationError, RuntimeError)
    assert issubclass(errors.OutputError, OSError)
    assert issubclass(errors.BadNameError, AttributeError)


def test_a_bad_value_raises_a_bayes_ves_error():
    with pytest.raises(errors.BayesVesError, match="half_angle_deg"):
        bayes_ves.Cone(half_angle_deg=95.0)
    with pytest.raises(errors.BayesVesError, match="no parameter"):
        bayes_ves.default_priors(depth_span=2e-6, radius=10e-6, noise="gaussian").not_a_parameter  # noqa: B018
