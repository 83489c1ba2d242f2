"""The package's floor plan: its layers, bottom to top, and what each may import.

One source for the architecture: ``docs/development.rst`` draws its layout table from :data:`LAYERS`,
the API reference groups its pages by them (``docs/conf.py``), and ``tests/test_layout.py`` checks every
import of every module against the rules - a new module must be placed here, and an import that runs
up the floors fails that test.

A layer holds subpackages (every module under them) and top-level modules.  It may import itself and
the layers it names; the standard library and third-party packages are not ruled here.  Imports inside
functions count too, except the presentation hooks of :data:`LAZY_HOOKS`: the notebook views
(``_repr_html_``) of a result, which draw with :mod:`bayes_ves.plots` when a notebook asks, not at import.
"""

from __future__ import annotations

from dataclasses import dataclass

from bayes_ves.errors import BadValueError

__all__ = ["LAYERS", "LAZY_HOOKS", "Layer", "layer_of"]


@dataclass(frozen=True)
class Layer:
    """One floor of the package.

    Attributes
    ----------
    name : str
    role : str
        One line: what lives here.
    members : tuple of str
        Subpackages and top-level modules (names under ``bayes_ves``).
    may_import : tuple of str
        The names of the layers below it that it may import.
    """

    name: str
    role: str
    members: tuple[str, ...]
    may_import: tuple[str, ...]


#: The layers, bottom to top.
LAYERS: tuple[Layer, ...] = (
    Layer("foundation", "errors and warnings, atomic writes, the compiled-kernel switch, input validation, the version",
          ("errors", "fileio", "compiled", "_validation", "_version", "_layout"), ()),
    Layer("physics", "the exact membrane solver, indenters, the interpolated forward model and its kernels",
          ("physics",), ("foundation",)),
    Layer("curves", "the force-curve container, text and instrument files, preprocessing, simulation",
          ("curves",), ("foundation", "physics")),
    Layer("priors", "every parameter declared once; prior distributions; a fit's set of priors",
          ("priors",), ("foundation",)),
    Layer("noise", "noise models, each with its own algebra (the GP in one place)",
          ("noise",), ("foundation", "physics", "priors")),
    Layer("models", "force models, and the log-posterior joining a force model, a noise model and priors",
          ("models",), ("foundation", "physics", "curves", "priors", "noise")),
    Layer("results", "the fit result and its file, replays, checksums, comparison, what the data determine",
          ("results",), ("foundation", "physics", "curves", "priors", "noise", "models")),
    Layer("inference", "configuration, the exact integrations, the start, the deterministic path, emcee, fit",
          ("inference",), ("foundation", "physics", "curves", "priors", "noise", "models", "results")),
    Layer("population", "pooling vesicles into groups and comparing the groups",
          ("population",), ("foundation", "priors", "models", "results", "inference")),
    Layer("batch", "many curves into one folder: names, manifest, resume, workers",
          ("batch",), ("foundation", "physics", "curves", "priors", "models", "results", "inference")),
    Layer("presentation", "plots, notebook views and the study report",
          ("plots", "_display", "report"),
          ("foundation", "physics", "curves", "priors", "models", "results", "population", "batch")),
    Layer("interface", "the command line and the public API (bayes_ves.<name>)",
          ("cli", "__init__"), ("foundation", "physics", "curves", "priors", "noise", "models", "results",
                                "inference", "population", "batch", "presentation")),
)

#: Imports inside functions that run up the floors on purpose: (importing module, imported module).
LAZY_HOOKS: frozenset[tuple[str, str]] = frozenset({
    ("bayes_ves.results.result", "bayes_ves._display"),
    ("bayes_ves.population.pooling", "bayes_ves._display"),
})


def layer_of(module: str) -> Layer:
    """The layer of ``module`` (a dotted name under ``bayes_ves``; ``bayes_ves`` itself is the interface)."""
    parts = module.split(".")
    if parts[0] != "bayes_ves":
        raise BadValueError(f"{module!r} is not a module of bayes_ves")
    head = parts[1] if len(parts) > 1 else "__init__"
    for layer in LAYERS:
        if head in layer.members:
            return layer
    raise BadValueError(f"{module!r} is in no layer of bayes_ves._layout.LAYERS: place it there")
