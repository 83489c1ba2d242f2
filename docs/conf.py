"""Sphinx configuration of the bayes_ves documentation.

These pieces are generated here at build time, from the code, so that they cannot
drift from it (written to docs/gen/, which is not committed):

* gen/parameters.inc, gen/parameter_advice.inc - the parameter table, from
  bayes_ves.priors.parameters.PARAMETERS;
* gen/cli.inc - the command-line reference, from bayes_ves.cli.build_parser();
* gen/reference.inc - the verified reference forces (tests/test_solver.py), recomputed;
* gen/models.inc - the registries of force and noise models;
* gen/api/*.rst - one page per public module, from its ``__all__`` (autodoc + numpydoc,
  with autosummary tables); each object is documented once, where it is defined; and
  gen/api/toplevel.inc, gen/api/modules.inc, included by api.rst.

Included pieces end in ``.inc`` so that Sphinx does not read them as pages of their own.

The gallery (docs/auto_examples/) is made by sphinx-gallery from examples/, running
every example. Build: ``make docs`` (sphinx-build -W --keep-going -b html docs
docs/_build/html).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import math
import os
import sys
import textwrap
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GEN = DOCS / "gen"
sys.path.insert(0, str(DOCS / "_ext"))

import bayes_ves  # noqa: E402  (the installed package: make docs installs it editable)

project = "bayes_ves"
author = "bayes_ves developers"
copyright = "bayes_ves developers"
release = bayes_ves.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]
default_role = "literal"

# -- autodoc / autosummary / numpydoc -------------------------------------------------
autosummary_generate = False           # the module pages are written below, not by autosummary
autodoc_member_order = "bysource"
autodoc_typehints = "none"             # types are in the numpydoc sections
autodoc_preserve_defaults = True
numpydoc_show_class_members = False    # members are documented by autodoc (:members:)
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False

# -- HTML -----------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"bayes_ves {release}"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc", "sourcelink"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version", "theme-version"],
}
html_sidebars = {"**": ["sidebar-nav-bs"]}
html_last_updated_fmt = None

# -- sphinx-gallery -------------------------------------------------------------------
#: The shared instrument files some examples read (never copied into the repository).
AFM_DATA = Path(os.environ.get("BAYES_VES_AFM_DATA", ROOT.parent / "shared" / "data" / "afm"))
#: Examples that need them: without the folder they are shown, not run.
NEEDS_AFM_DATA = ("force_map",)
if AFM_DATA.is_dir():
    _run_pattern = r"/[^_/][^/]*\.py$"                    # every example; helper modules would start with "_"
else:
    _run_pattern = r"/(?!(?:" + "|".join(NEEDS_AFM_DATA) + r")\.py$)[^_/][^/]*\.py$"
    print(f"docs: {AFM_DATA} is absent: the examples {', '.join(NEEDS_AFM_DATA)} are shown but not run")

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": _run_pattern,
    "ignore_pattern": r"/_[^/]*\.py$",
    "within_subsection_order": "gallery_args.ExampleOrder",
    "reset_argv": "gallery_args.reset_argv",
    "remove_config_comments": True,
    "download_all_examples": True,
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
    "abort_on_example_error": False,     # a failing example fails the build once the others have run
    "show_memory": False,
    "capture_repr": ("_repr_html_", "__repr__"),
    "min_reported_time": 5,
}


# =====================================================================================
# gen/parameters.inc: the parameter table
# =====================================================================================
def _num(v: float) -> str:
    return f"{v:.3g}"


def _prior_text(prior, unit: str) -> str:
    """A prior in words, SI units: ``LogUniform(1e-06, 0.1) N/m``."""
    from bayes_ves.priors.distributions import Fixed, LogUniform, Normal, Uniform

    u = "" if unit in ("", "1") else f" {unit}"
    if isinstance(prior, Fixed):
        return f"Fixed({_num(prior.value)}){u}: not sampled"
    if isinstance(prior, LogUniform | Uniform):
        return f"{type(prior).__name__}({_num(prior.lo)}, {_num(prior.hi)}){u}"
    if isinstance(prior, Normal):
        cut = "" if math.isinf(prior.lo) and math.isinf(prior.hi) else \
            f" truncated to [{_num(prior.lo)}, {_num(prior.hi)}]"
        return f"Normal({_num(prior.mu)}, {_num(prior.sd)}){cut}{u}"
    return repr(prior)


def _prior_contexts():
    """Curves the default priors are shown for: (what the curve is, PriorContext)."""
    from bayes_ves.priors.parameters import PriorContext

    span, n = 6.5e-6, 2000
    base = {"depth_span": span, "depth_step": span / (n - 1)}
    return [
        ("a 6.5 µm curve of 2000 points, radius not measured, 18° cone", PriorContext(**base)),
        ("a 2 µm curve of 500 points", PriorContext(depth_span=2e-6, depth_step=2e-6 / 499)),
        ("radius measured, 11.4 µm", PriorContext(**base, radius=11.4e-6)),
        ("radius measured, 11.4 ± 0.5 µm", PriorContext(**base, radius=11.4e-6, radius_sd=0.5e-6)),
        ("half-angle 18 ± 2°", PriorContext(**base, half_angle_sd_deg=2.0)),
    ]


def _rst_table(header: list[str], rows: list[list[str]], widths: str | None = None) -> str:
    out = [".. list-table::", "   :header-rows: 1", "   :class: bv-table"]
    if widths:
        out.append(f"   :widths: {widths}")
    out.append("")
    for row in [header, *rows]:
        first = True
        for cell in row:
            lines = str(cell).split("\n")
            out.append(("   * - " if first else "     - ") + lines[0])
            out.extend("       " + ln for ln in lines[1:])
            first = False
    return "\n".join(out) + "\n"


def write_parameters(path: Path) -> None:
    """The table of bayes_ves.priors.parameters.PARAMETERS (name, unit, log10, default prior) and the
    advice each identifiability warning gives."""
    from bayes_ves.priors.parameters import PARAMETERS

    contexts = _prior_contexts()
    rows, advice = [], []
    for name, p in PARAMETERS.items():
        seen = {}
        for label, ctx in contexts:
            seen.setdefault(_prior_text(p.default(ctx), p.unit), label)
        if len(seen) == 1:
            prior_cell = next(iter(seen))
        else:
            prior_cell = "depends on the curve:\n\n" + "\n".join(f"* {label}: {text}" for text, label in seen.items())
        unit = "1 (dimensionless)" if p.unit == "1" else p.unit
        shown = p.display_unit or "(as is)"
        rows.append([f"``{name}``", p.description, unit, shown,
                     f"``{p.sample_name}``" if p.log10 else "linear", prior_cell])
        advice.append([f"``{name}``", "yes" if p.warn_undetermined else "no (recorded only)", p.advice])
    text = [
        ".. This file is generated by docs/conf.py from bayes_ves.priors.parameters.PARAMETERS; do not edit.",
        "",
        ".. _parameter-table:",
        "",
        _rst_table(["parameter", "meaning", "SI unit", "printed in", "sampled as", "default prior"], rows,
                   "10 18 10 8 12 42"),
        "",
        "The default priors that depend on the curve are shown for these example curves: "
        + "; ".join(label for label, _ in contexts) + ".",
        "",
    ]
    _write(path, "\n".join(text))
    adv = [
        ".. This file is generated by docs/conf.py from bayes_ves.priors.parameters.PARAMETERS; do not edit.",
        "",
        _rst_table(["parameter", "warned", "what the warning advises (Parameter.advice)"], advice, "12 14 74"),
    ]
    _write(path.parent / "parameter_advice.inc", "\n".join(adv))


# =====================================================================================
# gen/cli.inc: the command-line reference
# =====================================================================================
def write_cli(path: Path) -> None:
    """Every sub-command's ``--help``, from bayes_ves.cli.build_parser()."""
    import argparse

    from bayes_ves.cli import build_parser

    # argparse wraps to the terminal's width (and Python >= 3.14 may colour the help)
    old = {k: os.environ.get(k) for k in ("COLUMNS", "NO_COLOR")}
    os.environ.update(COLUMNS="100", NO_COLOR="1")
    try:
        parser = build_parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        helps = {a.dest: a.help for a in sub._choices_actions}
        parts = [
            ".. This file is generated by docs/conf.py from bayes_ves.cli.build_parser(); do not edit.",
            "",
            "``bayes-ves``",
            "-------------",
            "",
            ".. code-block:: text",
            "",
            textwrap.indent(parser.format_help().rstrip(), "   "),
            "",
        ]
        for name, p in sub.choices.items():
            title = f"``bayes-ves {name}``"
            what = helps.get(name, "")
            parts += [f".. _cli-{name}:", "", title, "-" * len(title), "", what[:1].upper() + what[1:] + ".", "",
                      ".. code-block:: text", "", textwrap.indent(p.format_help().rstrip(), "   "), ""]
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    _write(path, "\n".join(parts) + "\n")


# =====================================================================================
# gen/api/*.rst: the API reference
# =====================================================================================
#: The documented modules, grouped by the package's own floor plan (bayes_ves._layout.LAYERS, one source):
#: every public module (no leading underscore) of each layer, in the package's order; each page
#: documents the module's __all__.
def _layer_modules(layer) -> list[str]:
    import pkgutil

    mods = []
    for member in layer.members:
        if member.startswith("_"):
            continue
        mod = importlib.import_module(f"bayes_ves.{member}")
        if not hasattr(mod, "__path__"):
            mods.append(mod.__name__)
            continue
        if getattr(mod, "__all__", None):
            mods.append(mod.__name__)           # a package with names of its own (models, noise)
        mods += [m.name for m in pkgutil.iter_modules(mod.__path__, prefix=f"{mod.__name__}.")
                 if not m.name.rsplit(".", 1)[1].startswith("_")]
    return mods


from bayes_ves._layout import LAYERS  # noqa: E402

API_GROUPS = [(f"{layer.name.capitalize()}: {layer.role}", _layer_modules(layer)) for layer in LAYERS
              if layer.name not in ("foundation",)] + [("Foundation: errors and warnings; the compiled kernels",
                                                        ["bayes_ves.errors", "bayes_ves.compiled"])]
API_GROUPS = [(title, mods) for title, mods in API_GROUPS if mods]

#: Public functions a module defines but does not (yet) list in its __all__.
EXTRA_PUBLIC: dict[str, list[str]] = {}

_API_MODULES = [m for _, mods in API_GROUPS for m in mods]


def _assigned(modname: str) -> set[str]:
    """Names a module assigns at its top level (where its data are defined)."""
    mod = importlib.import_module(modname)
    tree = ast.parse(Path(inspect.getsourcefile(mod)).read_text(encoding="utf-8"))
    names = set()
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, ast.AnnAssign) else []
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    names.add(n.id)
    return names


def _public(modname: str) -> list[str]:
    mod = importlib.import_module(modname)
    names = list(getattr(mod, "__all__", []))
    return names + [n for n in EXTRA_PUBLIC.get(modname, []) if n not in names]


def _home(modname: str, name: str, assigned: dict[str, set[str]]) -> str:
    """The documented module where ``name`` (public in ``modname``) is defined: its page documents it."""
    obj = getattr(importlib.import_module(modname), name)
    if inspect.isclass(obj) or inspect.isfunction(obj):
        home = obj.__module__
        return home if home in _API_MODULES else modname
    if name in assigned[modname]:
        return modname
    for other in _API_MODULES:
        if name in assigned[other] and getattr(importlib.import_module(other), name, None) is obj:
            return other
    return modname


def _kind(obj) -> str:
    if inspect.isclass(obj):
        if issubclass(obj, Warning):
            return "warning"
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isfunction(obj):
        return "function"
    return "data"


def _summary_line(modname: str, name: str) -> str:
    """First line of the docstring (or first sentence of the ``#:`` comment of a datum)."""
    obj = getattr(importlib.import_module(modname), name)
    if _kind(obj) == "data":
        from sphinx.pycode import ModuleAnalyzer

        docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
        text = " ".join(ln.strip() for ln in docs.get(("", name), []))
        return text.split(". ")[0].rstrip(".") + "." if text else ""
    doc = inspect.getdoc(obj) or ""
    return doc.strip().split("\n")[0]


def _directive(name: str, obj) -> list[str]:
    kind = _kind(obj)
    if kind == "function":
        return [f".. autofunction:: {name}", ""]
    if kind in ("exception", "warning"):
        return [f".. autoexception:: {name}", "   :show-inheritance:", ""]
    if kind == "class":
        bases = [] if obj.__bases__ == (object,) else ["   :show-inheritance:"]
        return [f".. autoclass:: {name}", "   :members:", *bases, ""]
    simple = isinstance(obj, int | float | str | bool) or (isinstance(obj, tuple) and len(repr(obj)) < 80)
    return [f".. autodata:: {name}"] + ([] if simple else ["   :no-value:"]) + [""]


#: Re-exported names -> where they are documented (``bayes_ves.fit`` -> ``bayes_ves.inference.sampling.fit``), so
#: that references to either resolve (see :func:`_resolve_alias`).
ALIASES: dict[str, str] = {}


def write_api(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    assigned = {m: _assigned(m) for m in _API_MODULES}
    # the top-level package: a table of bayes_ves.__all__, each entry linked to where it is documented
    rows = []
    with_top = {**assigned, "bayes_ves": _assigned("bayes_ves")}
    for name in bayes_ves.__all__:
        if name == "__version__":
            continue
        home = _home("bayes_ves", name, with_top)
        ALIASES[f"bayes_ves.{name}"] = f"{home}.{name}"
        obj = getattr(bayes_ves, name)
        rows.append([f":py:obj:`bayes_ves.{name} <{home}.{name}>`", _kind(obj), _summary_line(home, name)])
    top = [
        ".. This file is generated by docs/conf.py from bayes_ves.__all__; do not edit.",
        "",
        _rst_table(["name", "kind", "summary"], rows, "30 10 60"),
    ]
    _write(folder / "toplevel.inc", "\n".join(top))
    for modname in _API_MODULES:
        mod = importlib.import_module(modname)
        own, elsewhere = [], []
        for name in _public(modname):
            home = _home(modname, name, assigned)
            (own if home == modname else elsewhere).append((name, home))
            if home != modname:
                ALIASES[f"{modname}.{name}"] = f"{home}.{name}"
        title = f"``{modname}``"
        lines = [
            f".. This file is generated by docs/conf.py from {modname}.__all__; do not edit.",
            "",
            title,
            "=" * len(title),
            "",
            f".. automodule:: {modname}",
            "",
        ]
        if own:
            lines += [".. rubric:: Summary", "", f".. currentmodule:: {modname}", "", ".. autosummary::", ""]
            lines += [f"   {name}" for name, _ in own] + [""]
        if elsewhere:
            lines += ["Also importable from here (documented where they are defined): "
                      + ", ".join(f":py:obj:`{name} <{home}.{name}>`" for name, home in elsewhere) + ".", ""]
        if own:
            lines += [".. rubric:: Reference", ""]
            for name, _ in own:
                lines += _directive(name, getattr(mod, name))
        _write(folder / f"{modname}.rst", "\n".join(lines))
    index = [
        ".. This file is generated by docs/conf.py; do not edit.",
        "",
    ]
    for group, mods in API_GROUPS:
        index += [group, "^" * len(group), "", ".. toctree::", "   :maxdepth: 1", ""]
        index += [f"   /gen/api/{m}" for m in mods] + [""]
    _write(folder / "modules.inc", "\n".join(index))


def write_layout(path: Path) -> None:
    """The floor plan of docs/development.rst, from bayes_ves._layout (the rules tests/test_layout.py checks)."""
    rows = []
    for layer in reversed(LAYERS):
        members = ", ".join(f"``{m}/``" if (ROOT / "bayes_ves" / m).is_dir() else f"``{m}``" for m in layer.members)
        may = ", ".join(layer.may_import) or "nothing of bayes_ves"
        rows.append((layer.name, layer.role, members, may))
    head = ("layer", "what lives there", "modules", "may import")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    rule = "  ".join("=" * w for w in widths)
    out = [".. This file is generated by docs/conf.py from bayes_ves._layout; do not edit.", "", rule,
           "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)), rule]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    out += [rule, ""]
    _write(path, "\n".join(out))


# =====================================================================================
# gen/reference.inc: the verified reference values, recomputed by the code
# =====================================================================================
def write_reference(path: Path) -> None:
    """The reference table that tests/test_solver.py checks (from an independent ODE shooting), next to
    what the installed code computes now."""
    from bayes_ves import Cone, solve_shape

    tree = ast.parse((ROOT / "tests" / "test_solver.py").read_text(encoding="utf-8"))
    table = next(ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "REFERENCE" for t in node.targets))
    depth = [row[0] * 1e-6 for row in table]
    shape = solve_shape(depth, radius=11.4e-6, indenter=Cone(18))
    force = shape.force(0.76e-3, 0.026)
    rows = []
    for (d_um, f_ref, eps_ref), f, eps in zip(table, force, shape.area_strain, strict=True):
        rows.append([f"{d_um:g}", f"{f_ref:.8e}", f"{float(f):.8e}", f"{abs(float(f) / f_ref - 1):.1e}",
                     f"{eps_ref:.4e}", f"{float(eps):.4e}"])
    text = [
        ".. This file is generated by docs/conf.py from tests/test_solver.py (REFERENCE) and the solver; do not edit.",
        "",
        _rst_table(["δ [µm]", "f [N], shooting", "f [N], bayes_ves", "relative difference", "ε, shooting",
                    "ε, bayes_ves"], rows, "10 20 20 14 18 18"),
    ]
    _write(path, "\n".join(text))


# =====================================================================================
# gen/models.inc: the registries of force and noise models
# =====================================================================================
def write_models(path: Path) -> None:
    """Tables of bayes_ves.models.FORCE_MODELS and bayes_ves.noise.NOISE_MODELS."""
    from bayes_ves.models import FORCE_MODELS
    from bayes_ves.noise import NOISE_MODELS

    force = [[f"``{name}``", m.description, ", ".join(f"``{a}``" for a in m.amplitudes), m.describes()]
             for name, m in FORCE_MODELS.items()]
    noise = [[f"``{name}``", m.description, ", ".join(f"``{p}``" for p in m.parameters),
              "yes" if m.gaussian else "no", f"{m.default_max_steps}",
              f"``bayes_ves[{m.extra}]``" if m.extra else "-",
              m.better or "- (the richest)"] for name, m in NOISE_MODELS.items()]
    text = [
        ".. This file is generated by docs/conf.py from FORCE_MODELS and NOISE_MODELS; do not edit.",
        "",
        ".. _force-models:",
        "",
        "Force models (``model=``, CLI ``--model``; :data:`bayes_ves.models.FORCE_MODELS`):",
        "",
        _rst_table(["name", "model", "amplitudes (the force is linear in them)", "indenters"], force, "12 38 20 30"),
        "",
        ".. _noise-models:",
        "",
        "Noise models (``noise=``, CLI ``--noise``; :data:`bayes_ves.noise.NOISE_MODELS`):",
        "",
        _rst_table(["name", "model", "parameters", "Gaussian: amplitudes integrated out", "default step cap",
                    "needs", "the checks recommend next"], noise, "10 26 20 10 9 11 14"),
    ]
    _write(path, "\n".join(text))


_WRITTEN: set[Path] = set()


def _write(path: Path, text: str) -> None:
    """Write ``text`` unless the file already holds it (unchanged files keep their time: Sphinx
    then does not reread them)."""
    _WRITTEN.add(path)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def _generate() -> None:
    GEN.mkdir(exist_ok=True)
    write_parameters(GEN / "parameters.inc")
    write_cli(GEN / "cli.inc")
    write_reference(GEN / "reference.inc")
    write_models(GEN / "models.inc")
    write_api(GEN / "api")
    write_layout(GEN / "layout.inc")
    for stale in GEN.rglob("*"):              # pages of modules no longer documented
        if stale.is_file() and stale not in _WRITTEN:
            stale.unlink()


_generate()


# =====================================================================================
# Docstring repairs
# =====================================================================================
# Three kinds of reST slips in bayes_ves docstrings.  They are recognised here (only where docutils
# would otherwise report an error) and reported as a warning that names the docstring, which with -W
# fails the build: the docstring itself must be fixed (see docs/development.rst).
#
# 1. an indented formula block with deeper continuation lines ("Unexpected indentation"):
#    rendered as a literal block;
# 2. a simple table whose text runs across a column gap ("Malformed table"): rendered as a
#    literal block;
# 3. ``|name|`` in prose (an undefined substitution): the bars are escaped.
import re  # noqa: E402

from sphinx.util import logging as _sphinx_logging  # noqa: E402

_log = _sphinx_logging.getLogger("bayes_ves.docs")
_SUBST = re.compile(r"(?<![\\`|\w])\|([A-Za-z_][\w.]*)\|(?![`|\w])")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _literal_blocks(lines: list[str]) -> set[int]:
    """Indices of lines inside literal blocks (after a paragraph ending with ``::``)."""
    inside, out, base = False, set(), 0
    for i, ln in enumerate(lines):
        if inside:
            if ln.strip() and _indent(ln) <= base:
                inside = False
            else:
                out.add(i)
                continue
        if ln.rstrip().endswith("::"):
            inside, base = True, _indent(ln)
    return out


def _repair_blocks(lines: list[str]) -> list[str] | None:
    """Repair 1: a block quote with an unexpected deeper indentation becomes a literal block."""
    literal = _literal_blocks(lines)
    out, i, changed = [], 0, False
    while i < len(lines):
        ln = lines[i]
        prev = next((lines[j] for j in range(i - 1, -1, -1) if lines[j].strip()), None)
        starts_block = (i > 0 and not lines[i - 1].strip() and ln.strip() and prev is not None
                        and i not in literal and _indent(ln) > _indent(prev)
                        and not re.match(r"\s*([*+-]|\d+\.|#\.|\.\. |:)", prev))
        if not starts_block:
            out.append(ln)
            i += 1
            continue
        j = i
        while j < len(lines) and (not lines[j].strip() or _indent(lines[j]) >= _indent(ln)):
            j += 1
        while j > i and not lines[j - 1].strip():
            j -= 1
        block = lines[i:j]
        deeper = any(block[k].strip() and block[k - 1].strip() and _indent(block[k]) > _indent(block[k - 1])
                     for k in range(1, len(block)))
        if deeper:
            out += [" " * _indent(prev) + "::", ""]
            changed = True
        out += block
        i = j
    return out if changed else None


def _repair_tables(lines: list[str]) -> list[str] | None:
    """Repair 2: a malformed simple table becomes a literal block."""
    border = re.compile(r"^\s*=+( +=+)+\s*$")
    rows = [i for i, ln in enumerate(lines) if border.match(ln)]
    if len(rows) < 2:
        return None
    first, last = rows[0], rows[-1]
    b = lines[first]
    gaps = [k for k in range(len(b.rstrip())) if b[k] == " " and k > _indent(b)]
    last_col = b.rstrip().rfind(" ") + 1
    bad = any(k < last_col and k < len(lines[r]) and lines[r][k] != " "
              for r in range(first, last) if lines[r].strip() and r not in rows for k in gaps)
    if not bad:
        return None
    ind = _indent(b)
    return [*lines[:first], " " * ind + "::", "", *("    " + ln for ln in lines[first:last + 1]),
            *lines[last + 1:]]


def _repair_substitutions(lines: list[str]) -> list[str] | None:
    """Repair 3: ``|name|`` outside literals is escaped."""
    literal = _literal_blocks(lines)
    changed = False
    out = []
    for i, ln in enumerate(lines):
        if i not in literal and "``" not in ln and _SUBST.search(ln):
            ln = _SUBST.sub(r"\\|\1\\|", ln)
            changed = True
        out.append(ln)
    return out if changed else None


def _repair_docstring(app, what, name, obj, options, lines) -> None:
    for repair, what_for in ((_repair_tables, "a malformed simple table shown as a literal block"),
                             (_repair_blocks, "an indented block with deeper lines shown as a literal block"),
                             (_repair_substitutions, "|name| escaped (not a substitution)")):
        fixed = repair(lines)
        if fixed is not None:
            # a warning: with -W the build fails until the docstring itself is fixed
            _log.warning(f"docstring of {name}: {what_for} (fix the docstring)")
            lines[:] = fixed


def _resolve_alias(app, env, node, contnode):
    """A Python reference to a re-exported name (``bayes_ves.fit``, ``bayes_ves.FitResult.priors``, or
    ``fit`` inside the bayes_ves module) resolves to where the object is documented."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"]
    here = node.get("py:module")
    for full in (target, f"{here}.{target}" if here else None):
        if not full:
            continue
        parts = full.split(".")
        for k in range(len(parts), 1, -1):
            real = ALIASES.get(".".join(parts[:k]))
            if real is not None:
                new = ".".join([real, *parts[k:]])
                return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder, node["reftype"], new,
                                                         node, contnode)
    # a bare name the current module imports (``ForceCurve`` in bayes_ves.curves.preprocess): where it is defined
    head, _, rest = target.partition(".")
    if here and here in sys.modules:
        obj = getattr(sys.modules[here], head, None)
        home = getattr(obj, "__module__", None) if inspect.isclass(obj) or inspect.isfunction(obj) else None
        if home and home != here and home in _API_MODULES:
            new = f"{home}.{head}" + (f".{rest}" if rest else "")
            return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder, node["reftype"], new,
                                                     node, contnode)
    return None


def setup(app):
    app.connect("autodoc-process-docstring", _repair_docstring, priority=900)
    app.connect("missing-reference", _resolve_alias)
