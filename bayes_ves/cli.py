"""The ``bayes-ves`` command: a thin layer over the library.

Sub-commands: ``fit`` (one or more curves, text/CSV or instrument files),
``inspect`` (an instrument file's metadata and preprocessing), ``compare``
(rank fits of one curve by PSIS-LOO), ``pool``
(hierarchical pooling of results by group), ``simulate`` (a
synthetic curve), ``demo`` (fit the bundled example and write a report).  Quantities accept
units: ``--radius 11.4um``, ``--noise 20pN``, ``--T0 0.76mN/m``; plain numbers
are SI.  Every command says which values it used.

Exit status: 0 success; 1 a curve could not be read or fitted (the others
were); 2 bad arguments or input (a missing file, no input that could be read),
or an output folder that cannot be written (nothing was fitted); 130
interrupted (Ctrl-C, SIGINT), 143 terminated (SIGTERM): every worker process is
ended, the results written so far are complete and recorded in the manifest,
and the same command resumes.  Errors are one line, ``error: ...``; an
unexpected failure says ``internal error`` (set ``BAYES_VES_DEBUG=1`` for the
traceback).

``fit`` with ``--out`` follows one folder protocol, with or without ``--jobs``
(see :mod:`bayes_ves.batch.run`): ``<name>.nc`` per curve and ``manifest.csv``,
merged over runs; a rerun skips curves whose result is up to date (same input
content, settings and ``--seed``).  A result's name depends on its input alone:
a name once recorded in the folder is kept; a new input gets its file's stem
when no other input (of this run or recorded in the folder) has that stem, else
the stem with one or two parent folders (``a__c``), else with a short hash of
its path (``c__1f3a9b2c``).  Each curve's seed derives from ``--seed`` and the
curve's content, so a curve gets the same numbers alone or in a batch.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import warnings
from pathlib import Path

from bayes_ves._version import __version__
from bayes_ves.curves.binning import binning_steps
from bayes_ves.curves.curve import MAX_POINTS, MIN_POINTS
from bayes_ves.errors import BadValueError, BayesVesError, OutputError
from bayes_ves.inference.config import METHODS
from bayes_ves.models import DEFAULT_MODEL, FORCE_MODELS
from bayes_ves.noise import DEFAULT_NOISE, NOISE_MODELS
from bayes_ves.population.pooling import SAMPLERS
from bayes_ves.priors.parameters import HALF_ANGLE_RANGE_TEXT, RADIUS_PRIOR_TEXT

__all__ = ["build_parser", "main"]


def _typed(kind):
    """An argparse type that parses a quantity with units and keeps our error message."""

    def parse(text):
        from bayes_ves.curves.units import parse_quantity

        try:
            return parse_quantity(text, kind)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = kind
    return parse


_length, _force, _tension = _typed("length"), _typed("force"), _typed("tension")


def _positive(parse, what: str, example: str):
    """An argparse type: ``parse``'d value that must be > 0 (and finite)."""

    def check(text):
        value = parse(text)
        if not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {what} > 0, e.g. {example}")
        return value

    check.__name__ = getattr(parse, "__name__", "value")
    return check


def _at_most(parse, hi: float, unit: str, what: str, example: str):
    """An argparse type: ``parse``'d value that must be <= ``hi`` [``unit``]: a plain number is in SI units, so
    one far above what the option can mean is most often a unit left out (``--max-force 2``: 2 N)."""

    def check(text):
        value = parse(text)
        if value > hi:
            raise argparse.ArgumentTypeError(f"{text!r} is {value:.3g} {unit}, more than {what}: give the unit, "
                                             f"e.g. {example} (a plain number is in {unit})")
        return value

    check.__name__ = getattr(parse, "__name__", "value")
    return check


def _number(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _whole(minimum: int, why: str, example: int):
    """An argparse type: a whole number >= ``minimum``; ``why`` says what the number is."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number; expected {why}, e.g. "
                                             f"{example}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is too small: expected {why} >= {minimum}, e.g. {example}")
        return value

    parse.__name__ = "integer"
    return parse


def _half_angle(text):
    from bayes_ves.physics.indenters import MIN_HALF_ANGLE_DEG

    value = _number(text)
    if 0 < value < MIN_HALF_ANGLE_DEG:
        raise argparse.ArgumentTypeError(f"{text!r}: below {MIN_HALF_ANGLE_DEG:g}°, sharper than any AFM tip - is it "
                                         f"in radians ({value:g} rad is {math.degrees(value):.3g}°)? a cone "
                                         "half-angle is in degrees (e.g. 18)")
    if not 0 < value < 90:
        raise argparse.ArgumentTypeError(f"{text!r}: a cone half-angle is in degrees, between 0 and 90 (e.g. 18)")
    return value


#: The exit statuses, as the help's epilog says them.
EXIT_STATUS_TEXT = ("exit status: 0 success; 1 a curve could not be read or fitted (the others were); 2 bad "
                    "arguments or input (a missing file, no input that could be read) or an output folder that "
                    "cannot be written (nothing was fitted); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM): "
                    "results written so far are recorded in manifest.csv and the same command resumes")

#: Smallest --max-steps: the convergence check needs a few hundred steps to say anything.
MIN_STEPS = 100


_FROM_FILE = type("FromFile", (), {"__repr__": lambda self: "<from the file>"})()


def _radius(text):
    if text.strip().lower() in ("unknown", "none", "unmeasured"):
        return None
    value = _positive(_length, "a radius", "11.4um")(text)
    if value > 1e-3:
        raise argparse.ArgumentTypeError(f"{text!r} is {value:.3g} m, more than a millimetre: not a vesicle radius; "
                                         "give the unit, e.g. --radius 11.4um (a plain number is in metres), or "
                                         "--radius unknown to sample it")
    return value


#: The fit command's folder protocol and naming rule, as its help's epilog says them.
FIT_FOLDER_TEXT = ("results: every fit (one file or many, with or without --jobs) writes <name>.nc per curve and "
                   "merges a row per curve into --out/manifest.csv (rows of other inputs are kept); a rerun skips "
                   "curves whose result is up to date (same input content, settings and --seed; --no-resume refits "
                   "them).  Names depend on the input alone: a name once recorded in the folder is kept; a new "
                   "input gets its file's stem (curve k of a force map: stem_idx00k) when no other input of the run "
                   "or recorded in the folder has that stem, else the stem with one or two parent folders "
                   "(a/c.csv, b/c.csv -> a__c, b__c), else with a short hash of its path (c__1f3a9b2c).  Files of "
                   "--out that are its own outputs are not taken as inputs.")


def _column_pair(text):
    """--columns: two different column indices, counting from 0 ("0,2")."""
    parts = text.replace(";", ",").split(",")
    try:
        pair = tuple(int(p) for p in parts)
    except ValueError:
        pair = ()
    if len(pair) != 2 or pair[0] == pair[1] or min(pair) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two different column numbers, depth then force, "
                                         "counting from 0, e.g. --columns 0,2")
    return pair


def _spring_constant(text):
    """--spring-constant: N/m (plain numbers), mN/m, or the AFM's pN/nm and nN/nm."""
    import re

    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([pn])N\s*/\s*nm\s*", text, re.IGNORECASE)
    if m:
        value = float(m.group(1)) * (1e-3 if m.group(2).lower() == "p" else 1.0)
    else:
        try:
            value = _tension(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a spring constant; expected e.g. 30mN/m, 30pN/nm or "
                                             "0.03 (a plain number is in N/m)") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a spring constant > 0, e.g. 30mN/m or 0.03 (N/m)")
    return value


_spring_constant.__name__ = "spring constant"


def _sensitivity(text):
    """--sensitivity: a length per volt, 60nm or 60nm/V (a plain number is in m/V)."""
    import re

    bare = re.sub(r"\s*/\s*V\s*$", "", text, flags=re.IGNORECASE)
    try:
        value = _length(bare)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a deflection sensitivity; expected a length per volt, "
                                         "e.g. 60nm or 60nm/V (a plain number is in m/V)") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a sensitivity > 0, e.g. 60nm (60 nm per volt)")
    if value >= 1e-3 and not re.search(r"[a-zA-Zµμ]", bare):
        raise argparse.ArgumentTypeError(f"{text!r}: a plain number is in m/V, so this is {value:g} m/V; write the "
                                         "unit, e.g. 60nm (60 nm per volt)")
    return value


_sensitivity.__name__ = "sensitivity"


def _add_model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("vesicle and tip")
    g.add_argument("--radius", type=_radius, default=_FROM_FILE,
                   help=f"vesicle radius, e.g. 11.4um; 'unknown' samples it ({RADIUS_PRIOR_TEXT}); "
                        "default: from the file's metadata")
    g.add_argument("--radius-sd", type=_positive(_length, "an uncertainty", "0.5um"), default=None,
                   help="uncertainty of the radius, e.g. 0.5um (needs a measured --radius)")
    g.add_argument("--half-angle", type=_half_angle, default=None, help="cone half-angle in degrees (default 18)")
    g.add_argument("--half-angle-sd", type=_positive(_number, "an uncertainty in degrees", "3"), default=None,
                   help=f"uncertainty of the half-angle [deg]: sample it (prior truncated to {HALF_ANGLE_RANGE_TEXT})")
    g.add_argument("--sphere", type=_at_most(_positive(_length, "a probe radius", "2.5um"), 1e-3, "m",
                                             "a millimetre: not a colloidal probe", "--sphere 2.5um"), default=None,
                   help="spherical probe of this radius instead of a cone")
    g.add_argument("--plate", action="store_true", help="flat plate (parallel-plate compression)")


def _add_data_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("data (text/CSV)")
    g.add_argument("--depth-unit", default=None, help="unit of the depth column if the header has none (um, nm, m)")
    g.add_argument("--force-unit", default=None, help="unit of the force column if the header has none (nN, pN, N)")
    g.add_argument("--columns", type=_column_pair, default=None, metavar="DEPTH,FORCE",
                   help="the depth and force columns, counting from 0, e.g. 0,2 (default: by the header's names, "
                        "else the first two)")
    g = p.add_argument_group("instrument files (via afmformats)")
    g.add_argument("--spring-constant", type=_spring_constant, default=None,
                   help="cantilever spring constant, e.g. 30mN/m, 30pN/nm or 0.03 (plain numbers: N/m), overriding "
                        "or supplying the file's")
    g.add_argument("--sensitivity", type=_sensitivity, default=None,
                   help="deflection sensitivity, a length per volt: 60nm or 60nm/V (plain numbers: m/V), "
                        "overriding or supplying the file's")
    g.add_argument("--segment", choices=("approach", "retract"), default="approach", help="segment to use")
    g.add_argument("--index", type=_whole(0, "a curve index of the force map, counting from 0", 0), default=None,
                   help="only this curve of a force map (0, 1, ...)")
    g.add_argument("--max-force", type=_at_most(_positive(_force, "a force", "20nN"), 1e-6, "N", "an AFM force "
                                                "(1 µN)", "--max-force 20nN"), default=None,
                   help="crop at this force, e.g. 20nN (text/CSV and instrument files)")
    g.add_argument("--points", type=_whole(MIN_POINTS, "a number of points", 2000), default=None,
                   help=f"bin down to about this many points (text/CSV files longer than {MAX_POINTS} points "
                        "are binned to that many unless this is given)")
    g.add_argument("--no-tip-correction", action="store_true", help="do not subtract the deflection force/k")


def _load_kwargs(path: Path, args) -> dict:
    """load_curve keywords from the command line's data options, for this kind of file."""
    from bayes_ves.curves.loading import is_text_file
    from bayes_ves.curves.preprocess import Preprocessing
    from bayes_ves.curves.text import TEXT_SUFFIXES

    instrument_only = [flag for flag, given in (("--spring-constant", args.spring_constant is not None),
                                                ("--sensitivity", args.sensitivity is not None),
                                                ("--segment", args.segment != "approach"),
                                                ("--index", args.index is not None),
                                                ("--no-tip-correction", args.no_tip_correction)) if given]
    text_only = [flag for flag, given in (("--depth-unit", args.depth_unit is not None),
                                          ("--force-unit", args.force_unit is not None),
                                          ("--columns", getattr(args, "columns", None) is not None)) if given]
    if is_text_file(path):
        if instrument_only:
            raise BadValueError(f"{', '.join(instrument_only)} apply to instrument files (afmformats), not to the "
                                f"text/CSV file {path}: drop them (a text file already holds depth and force)")
        return {k: v for k, v in (("depth_unit", args.depth_unit), ("force_unit", args.force_unit),
                                  ("columns", getattr(args, "columns", None)), ("max_force", args.max_force),
                                  ("n_points", args.points)) if v is not None}
    if text_only and path.suffix.lower() not in TEXT_SUFFIXES:
        raise BadValueError(f"{', '.join(text_only)} apply to text/CSV files, not to the instrument file {path} "
                            "(it carries its own units): drop them")
    settings = Preprocessing(tip_correction=not args.no_tip_correction, max_force=args.max_force,
                             n_points=args.points)
    units = {k: v for k, v in (("depth_unit", args.depth_unit), ("force_unit", args.force_unit)) if v is not None}
    return {"spring_constant": args.spring_constant, "sensitivity": args.sensitivity, "segment": args.segment,
            "index": args.index, "settings": settings, **units}


def _load(path: Path, args):
    """load_curve with the command line's data options."""
    from bayes_ves.curves.loading import load_curve

    return load_curve(path, **_load_kwargs(path, args))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bayes-ves",
        description="Bayesian inference of membrane pre-stress T0 and area compressibility "
        "modulus K_A from AFM indentation of giant vesicles (tension-based membrane model).",
        epilog=EXIT_STATUS_TEXT,
    )
    p.add_argument("--version", action="version", version=f"bayes-ves {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    f = sub.add_parser("fit", help="fit force curves (text/CSV or instrument files)",
                       description="Fit one or more force curves; writes <name>.nc (and without --jobs a summary "
                                   "and plots) per curve, and manifest.csv, into --out.",
                       epilog=FIT_FOLDER_TEXT)
    f.add_argument("files", nargs="+", type=Path, help="curve files")
    _add_model_options(f)
    _add_data_options(f)
    g = f.add_argument_group("inference")
    g.add_argument("--noise", choices=tuple(NOISE_MODELS), default=DEFAULT_NOISE,
                   help="noise model (default %(default)s): " + "; ".join(f"{k}: {m.description}" + (
                       f" (needs pip install 'bayes_ves[{m.extra}]')" if m.extra else "")
                       for k, m in NOISE_MODELS.items()))
    g.add_argument("--model", choices=tuple(FORCE_MODELS), default=DEFAULT_MODEL,
                   help="force model: " + "; ".join(f"{k}: {m.description}" for k, m in FORCE_MODELS.items()))
    g.add_argument("--no-baseline", action="store_true", help="do not fit a baseline offset (nor its tilt)")
    g.add_argument("--no-tilt", action="store_true",
                   help="do not fit a baseline tilt (a slope along the depth: drift, virtual deflection; fitted "
                        "by default, integrated out exactly) - for curves whose baseline was levelled")
    g.add_argument("--seed", type=int, default=None,
                   help="base random seed (default 0); each curve's seed derives from it and the curve's content "
                        "(recorded in the result), so a curve gets the same numbers alone or in a batch")
    g.add_argument("--walkers", type=_whole(4, "a number of walkers (at least twice the fitted parameters)", 32),
                   default=None, help="emcee walkers (default 32; when the amplitudes are integrated out, as for "
                   "Gaussian noise models, 12 or 2 x the sampled parameters + 4, whichever is larger)")
    g.add_argument("--max-steps", type=_whole(MIN_STEPS, "a step cap", 20000), default=None,
                   help=f"step cap (default 20000; 60000 for Gaussian-process noise; at least {MIN_STEPS})")
    g.add_argument("--method", choices=METHODS, default="auto",
                   help="how the posterior is explored: auto (default) - the deterministic path (noise scale "
                        "integrated out, a grid or importance sampling, each with its error estimate) where it "
                        "applies and its checks pass, emcee otherwise, said in the summary; quadrature - the "
                        "deterministic path or an error; emcee - always MCMC")
    g.add_argument("--progress", action="store_true",
                   help="show a progress bar: of the curves with --jobs, else of emcee's steps (the deterministic "
                        "path, which most fits take, runs without one)")
    f.add_argument("--out", type=Path, default=Path("bayes-ves-out"),
                   help="output folder (default bayes-ves-out): <name>.nc per curve and manifest.csv")
    f.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    f.add_argument("--jobs", type=_whole(1, "a number of processes", 2), default=None,
                   help="fit in parallel on this many processes (never more than the curves to fit); without "
                        "it the curves are fitted in turn, with a summary and plots each")
    f.add_argument("--no-resume", action="store_true",
                   help="refit curves whose result in --out is up to date (default: skip them)")
    f.add_argument("--report", action="store_true",
                   help="at the end, write --out/report.html: the study report of the folder (as bayes-ves report "
                        "does), with this command line")
    f.set_defaults(func=_cmd_fit)

    s = sub.add_parser("simulate", help="write a synthetic force curve (CSV)",
                       description="Simulate a force curve with the exact solver and Gaussian noise.")
    s.add_argument("out", type=Path, help="CSV file to write")
    s.add_argument("--force", action="store_true", help="overwrite the file if it exists")
    s.add_argument("--T0", type=_at_most(_tension, 0.1, "N/m", "the fit's prior of T0 allows (0.1 N/m)",
                                         "--T0 0.76mN/m"), required=True, help="pre-stress, e.g. 0.76mN/m")
    s.add_argument("--K-A", dest="K_A", type=_at_most(_tension, 10.0, "N/m", "the fit's prior of K_A allows (10 N/m)",
                                                      "--K-A 26mN/m"), required=True,
                   help="area compressibility modulus, e.g. 0.026 (N/m) or 26mN/m")
    s.add_argument("--radius", type=_at_most(_positive(_length, "a radius", "11.4um"), 1e-3, "m",
                                             "a millimetre: not a vesicle radius", "--radius 11.4um"), required=True,
                   help="vesicle radius, e.g. 11.4um")
    s.add_argument("--radius-sd", type=_positive(_length, "an uncertainty", "0.5um"), default=None,
                   help="recorded radius uncertainty")
    s.add_argument("--half-angle", type=_half_angle, default=18.0, help="cone half-angle [deg] (default 18)")
    s.add_argument("--noise", type=_at_most(_force, 1e-6, "N", "an AFM force (1 µN)", "--noise 20pN"),
                   default=20e-12, help="noise sd (default 20pN)")
    s.add_argument("--ar1", type=float, default=0.0, help="lag-one correlation of the noise (default 0)")
    s.add_argument("--waves", type=_at_most(_force, 1e-6, "N", "an AFM force (1 µN)", "--waves 30pN"), default=0.0,
                   help="sd of slow waves along the depth, squared-exponential (default 0)")
    s.add_argument("--waves-length", type=_length, default=0.5e-6, help="their length scale (default 0.5um)")
    s.add_argument("--ripple", type=_at_most(_force, 1e-6, "N", "an AFM force (1 µN)", "--ripple 10pN"), default=0.0,
                   help="amplitude of a sinusoidal ripple (default 0)")
    s.add_argument("--ripple-period", type=_length, default=2e-6, help="its period (default 2um)")
    s.add_argument("--d0", "--contact-offset", dest="d0", type=_length, default=0.0,
                   help="contact offset d0: the true contact on the depth axis (default 0)")
    s.add_argument("--points", type=_whole(MIN_POINTS, "a number of points", 2000), default=2000,
                   help="number of points (default 2000)")
    s.add_argument("--max-depth", type=_length, default=6e-6, help="end of the depth axis (default 6um)")
    s.add_argument("--pre-contact", type=_length, default=0.5e-6, help="baseline before contact (default 0.5um)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.set_defaults(func=_cmd_simulate)

    i = sub.add_parser("inspect", help="print a file's metadata and plot raw and preprocessed curves",
                       description="Show what an instrument file holds and what preprocessing makes of it.")
    i.add_argument("file", type=Path)
    _add_data_options(i)
    i.add_argument("--out", type=Path, default=Path("."),
                   help="folder for <file stem>_inspect.png (default: the current folder); a name ending in .png "
                        "is the PNG itself")
    i.set_defaults(func=_cmd_inspect)

    q = sub.add_parser("pool", help="pool fitted vesicles into groups and compare the groups",
                       description="Hierarchical pooling of fit results (netCDF) by group.")
    q.add_argument("results", nargs="+", type=Path, help="result files written by 'bayes-ves fit'")
    q.add_argument("--groups", type=Path, required=True,
                   help="CSV with columns file,group: a row names a result by its file name (ha_001.nc), its stem "
                        "(ha_001) or its input's name (ha_001.jpk-force)")
    q.add_argument("--method", choices=("two-stage", "joint"), default="two-stage")
    q.add_argument("--correlated", action="store_true", help="sample a T0-K_A correlation per group")
    q.add_argument("--sampler", choices=SAMPLERS, default="auto",
                   help="two-stage hyperposterior: auto (default: the importance sampler where its Pareto k-hat and "
                        "ESS pass, emcee otherwise, said in the summary) or emcee (always)")
    q.add_argument("--reference", default=None, help="group the others are compared with")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--exclude-unreliable", action="store_true",
                   help="leave out vesicles whose fit did not converge or whose T0/K_A is not identified, on a "
                        "prior bound, or conditional on a radius the data do not determine (default: pool them "
                        "with a warning naming them)")
    q.add_argument("--out", type=Path, default=Path("bayes-ves-pool"), help="output folder")
    q.set_defaults(func=_cmd_pool)

    c = sub.add_parser("compare", help="rank fits of one curve by PSIS-LOO (models, noise models)",
                       description="Compare fit results of the same curve (e.g. tension vs Hertz, white vs "
                                   "AR(1) noise) by their expected log predictive density.")
    c.add_argument("results", nargs="+", type=Path, help="result files of the same curve")
    c.set_defaults(func=_cmd_compare)

    r = sub.add_parser("report", help="write an HTML report of a fit folder (study table, groups, every curve)",
                       description="Write one self-contained HTML page of a fit folder (figures, styles and "
                                   "script inside it; no network: it can be mailed): the study table (T0, K_A "
                                   "with 90 % intervals, convergence, flags by severity; sortable and "
                                   "filterable), the groups of a pooled result (group table, forest plots, "
                                   "differences with P(> 0), the vesicles left out and why), and per curve the "
                                   "fit and residuals, its warnings and links to its files. Drawn from the "
                                   "stored results: nothing is refitted.")
    r.add_argument("folder", type=Path, help="the folder bayes-ves fit --out wrote (it holds manifest.csv)")
    r.add_argument("--pooled", type=Path, action="append", default=None,
                   help="a pooled result: the pooled.nc of bayes-ves pool, or its folder; may be given more than "
                        "once (default: FOLDER/pooled.nc and FOLDER/*/pooled.nc where they exist)")
    r.add_argument("--groups", type=Path, default=None,
                   help="groups CSV (file,group; as for pool) for the table's group column (default: "
                        "FOLDER/groups.csv if it exists, else the pooled result's groups)")
    r.add_argument("--out", type=Path, default=None, help="the HTML file to write (default FOLDER/report.html)")
    r.add_argument("--no-figures", action="store_true", help="tables and text only, without the figures (faster)")
    r.set_defaults(func=_cmd_report)

    d = sub.add_parser("demo", help="fit the bundled example curve and write its summary, result file and plots",
                       description="Fit a curve resembling Schäfer et al. 2015, Fig. 4 (bare GUV, "
                                   "R_v = 11.4 µm) and write summary, netCDF and plots.")
    d.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder (default demo-output)")
    d.add_argument("--seed", type=int, default=1, help="sampler seed (default 1)")
    d.add_argument("--progress", action="store_true",
                   help="show a progress bar of emcee's steps, should the fit fall back to emcee")
    d.set_defaults(func=_cmd_demo)
    return p


def _indenter(args):
    from bayes_ves.physics.indenters import Cone, FlatPlate, Sphere

    chosen = [args.sphere is not None, args.plate, args.half_angle is not None]
    if sum(chosen) > 1:
        raise BadValueError("choose one of --half-angle, --sphere and --plate")
    if args.sphere is not None:
        return Sphere(args.sphere), f"sphere of radius {args.sphere * 1e6:.4g} µm"
    if args.plate:
        return FlatPlate(), "flat plate"
    if args.half_angle is not None:
        return Cone(args.half_angle), f"cone, half-angle {args.half_angle:g}° (--half-angle)"
    return None, None


def _write_report(result, out: Path, stem: str, plots: bool, netcdf: bool = True) -> list[Path]:
    """Write the result (``netcdf``), its summary and its plots; returns the paths written.

    Raises
    ------
    OutputError
        A companion (the summary or a plot) could not be written, naming it and the reason; what was
        written before it (the result first) stays.
    """
    from bayes_ves.batch.folder import write_result

    written = [write_result(result, out / f"{stem}.nc")] if netcdf else []
    summary = out / f"{stem}_summary.txt"
    text = result.format_summary() + "\n"
    written.append(_write_companion(summary, lambda tmp: Path(tmp).write_text(text, encoding="utf-8")))
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from bayes_ves import plots as pl

        truth = result.settings.get("truth")
        for name, draw in (("fit", lambda: pl.plot_fit(result)),
                           ("corner", lambda: pl.plot_corner(result, truths=truth)),
                           ("trace", lambda: pl.plot_trace(result))):
            fig = draw()
            try:
                written.append(_write_companion(out / f"{stem}_{name}.png",
                                                lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png")))
            finally:
                plt.close(fig)
    return written


def _write_companion(path: Path, write) -> Path:
    """``atomic_write(path, write)``; an OSError (no space left, a read-only folder) as an OutputError naming
    ``path`` (not the temporary file) and the reason."""
    from bayes_ves.batch.folder import write_failure_reason
    from bayes_ves.fileio import atomic_write

    try:
        return atomic_write(path, write)
    except OSError as exc:
        raise OutputError(f"writing {path} failed: {write_failure_reason(exc)}; no partial file is left") from None


def _progress_ok(wanted: bool) -> bool:
    """A progress bar needs tqdm: without it, run without a bar and say so."""
    if not wanted:
        return False
    try:
        import tqdm  # noqa: F401
    except ImportError:
        print("note: no progress bar: tqdm is not installed (pip install tqdm)", file=sys.stderr)
        return False
    return True


def _check_radius(curve, radius) -> None:
    """Refuse, in CLI words, a curve whose file holds no radius when --radius was not given."""
    from bayes_ves.inference.sampling import FROM_CURVE

    if radius is FROM_CURVE and curve.radius is None:
        raise BadValueError(f"{curve.source or 'the curve'} holds no vesicle radius: give the measured radius, "
                            f"e.g. --radius 11.4um, or --radius unknown to sample it ({RADIUS_PRIOR_TEXT})")


def _walkers_advice(exc: ValueError, walkers: int) -> ValueError:
    """fit's message about too few walkers, in CLI words."""
    import re

    m = re.search(r"at least 2 x (\d+) parameters", str(exc))
    if not m:
        return exc
    need = 2 * int(m.group(1))
    return BadValueError(f"--walkers {walkers} is too few: this model samples {m.group(1)} parameters and needs at "
                         f"least {need} walkers; use e.g. --walkers {max(need, 32)}")


def _print_curve(curve, radius, radius_sd, indenter, *, from_file: bool) -> None:
    """What a fit uses, printed before it: points, the radius and where it came from, binning notes,
    the indenter.  ``radius`` [m] or None (not measured); ``from_file``: the curve's own radius."""
    if radius is None:
        rtxt = f"not measured: sampled under a {RADIUS_PRIOR_TEXT} prior"
    elif from_file:
        rtxt = f"{curve.radius * 1e6:.4g} µm (from the file's metadata)"
    else:
        rtxt = f"{radius * 1e6:.4g} µm (--radius)"
    sd = radius_sd if radius_sd is not None else (curve.radius_sd if from_file else None)
    print(f"{curve.source}: {curve.n_points} points; radius {rtxt}" + (f" ± {sd * 1e6:.3g} µm" if sd else ""))
    for step in binning_steps(curve, chosen_only=True):
        print(f"  note: {step}")
    ind = indenter or curve.indenter
    print(f"  indenter: {ind!r}" if ind else "  indenter: Cone(half_angle_deg=18.0) (default: none given)")


def _fit_one(curve, args, indenter, out: Path, stem: str, input_id: str | None = None) -> int:
    from bayes_ves.inference.sampling import FROM_CURVE, fit

    radius = FROM_CURVE if args.radius is _FROM_FILE else args.radius
    _check_radius(curve, radius)
    _print_curve(curve, radius, args.radius_sd, indenter, from_file=radius is FROM_CURVE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # the warnings are printed with the summary
        try:
            result = fit(curve, radius=radius, radius_sd=args.radius_sd, indenter=indenter,
                         half_angle_sd_deg=args.half_angle_sd, noise=args.noise, baseline=not args.no_baseline,
                         tilt=not args.no_tilt, seed=args.seed, nwalkers=args.walkers, max_steps=args.max_steps,
                         progress=_progress_ok(args.progress), model=getattr(args, "model", DEFAULT_MODEL),
                         method=getattr(args, "method", "auto"))
        except ValueError as exc:
            raise _walkers_advice(exc, args.walkers) from None
    print(result.format_summary())
    if input_id is not None:
        result.datatree.attrs["input_path"] = input_id
    for path in _write_report(result, out, stem, not args.no_plots):
        print(f"  wrote {path}")
    return 0


def _check_fit_args(args) -> None:
    """Refuse contradictory options and missing files before any work."""
    if args.radius is None and args.radius_sd is not None:
        raise BadValueError(f"--radius-sd {args.radius_sd * 1e6:.3g}um needs a measured radius: with --radius "
                            f"unknown the radius is sampled ({RADIUS_PRIOR_TEXT}) and has no sd; give --radius "
                            "11.4um --radius-sd 0.5um, or drop --radius-sd")
    if isinstance(args.radius, float) and args.radius_sd is not None and args.radius_sd > args.radius:
        raise BadValueError(f"--radius-sd {args.radius_sd:.3g} m is larger than --radius {args.radius * 1e6:.3g}um: "
                            "give both with their unit, e.g. --radius 11.4um --radius-sd 0.5um (a plain number is "
                            "in metres), or --radius unknown if the radius was not measured")
    missing = list(dict.fromkeys(str(p) for p in args.files if not p.exists()))
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise BadValueError(f"{shown}: no such file{'s' if len(missing) > 1 else ''}; check the path (a pattern "
                            "such as data/*.csv that matched nothing is passed on as it is); nothing was fitted")


def _fit_kwargs(args, indenter) -> dict:
    """bayes_ves.fit keywords from the command line (the seed is fit_many's base seed)."""
    from bayes_ves.inference.sampling import FROM_CURVE

    return {"radius": FROM_CURVE if args.radius is _FROM_FILE else args.radius, "radius_sd": args.radius_sd,
            "indenter": indenter, "half_angle_sd_deg": args.half_angle_sd, "noise": args.noise,
            "baseline": not args.no_baseline, "tilt": not args.no_tilt, "nwalkers": args.walkers,
            "max_steps": args.max_steps, "model": args.model, "method": args.method}


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 'es' if word.endswith('s') else 's'}"


class _FitReport:
    """What ``fit`` prints: the plan, each curve (single mode: the curve, its summary, the files written),
    and errors in command-line words.  Without --jobs the curves are fitted here, in turn; with --jobs in
    worker processes, and a table sums them up."""

    def __init__(self, args, indenter):
        self.args, self.indenter, self.inline = args, indenter, args.jobs is None
        self.companions_failed = 0          # curves whose result was written but not its summary or a plot

    def plan(self, plan: dict) -> None:
        args = self.args
        for note in plan["notes"]:
            print(f"note: {note}", file=sys.stdout if self.inline else sys.stderr)
        todo, up = len(plan["todo"]), plan["up_to_date"]
        if self.inline:
            if todo and up:
                print(f"fit: {_plural(todo, 'curve')} to fit, {up} up to date (skipped) -> {args.out}")
            return
        if not todo:
            print(f"batch: all {_plural(up, 'curve')} up to date in {args.out}; nothing to fit (--no-resume "
                  "refits them)")
            return
        asked = "" if plan["workers"] == args.jobs else f" (--jobs {args.jobs} asked)"
        print(f"batch: {_plural(todo, 'curve')} on {_plural(plan['workers'], 'process')}{asked}"
              + (f", {up} up to date (skipped)" if up else "") + f" -> {args.out}")

    def before(self, task, curve) -> None:
        args = self.args
        _print_curve(curve, args.radius, args.radius_sd, self.indenter, from_file=args.radius is _FROM_FILE)

    def after(self, task, result, path: Path) -> None:
        print(result.format_summary())
        print(f"  wrote {path}")
        try:
            for p in _write_report(result, path.parent, task.name, not self.args.no_plots, netcdf=False):
                print(f"  wrote {p}")
        except OutputError as exc:
            # the result is written and recorded: the curve is done; what is missing is said, and the status is 1
            self.companions_failed += 1
            print(f"error: {exc}; the result {path} is written and recorded: free space, then fit that file again "
                  "with --no-resume to write its summary and plots", file=sys.stderr)

    def row(self, task, row: dict) -> None:
        if not self.inline:
            return
        status = str(row["status"])
        if status == "done (up to date)":
            print(f"{task.input}: up to date: {self.args.out / (task.name + '.nc')} is an earlier fit of the same "
                  "input with the same settings; skipped (--no-resume refits it, replacing the file)")
        elif status.startswith("failed"):
            msg = _cli_words(str(row.get("error", "")), self.args)
            path = Path(task.input)
            where = "" if str(path) in msg or path.name in msg else f"{path}: "
            print(f"error: {where}{msg}", file=sys.stderr)


def _cmd_fit(args) -> int:
    from bayes_ves.batch.folder import check_output_folder
    from bayes_ves.batch.run import INLINE, fit_many, summary_table
    from bayes_ves.plots import plot_map

    _check_fit_args(args)
    indenter, label = _indenter(args)
    load = {p.resolve(): _load_kwargs(p, args) for p in args.files}    # options for the other kind: refused now
    if label:
        print(f"indenter: {label}")
    check_output_folder(args.out)              # before any fit: an unwritable folder loses no work
    report = _FitReport(args, indenter)
    fit_kwargs = _fit_kwargs(args, indenter)
    rows = fit_many(args.files, out_dir=args.out, executor=INLINE if report.inline else None, jobs=args.jobs,
                    resume=not args.no_resume, seed=0 if args.seed is None else args.seed,
                    load_kwargs=lambda p: load[Path(p).resolve()],
                    progress=False if report.inline else (True if _progress_ok(args.progress) else None),
                    before_fit=report.before if report.inline else None,
                    after_fit=report.after if report.inline else None, on_row=report.row, on_plan=report.plan,
                    fit_progress=report.inline and _progress_ok(args.progress), **fit_kwargs)
    if not report.inline or len(rows) > 1:
        print(summary_table([{**r, "error": _cli_words(str(r.get("error", "")), args)} for r in rows]))
    print(f"  wrote {args.out / 'manifest.csv'}")
    if not args.no_plots and sum(r.get("position_x") not in ("", None) for r in rows) >= 2:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from bayes_ves.batch.folder import amplitudes_present
        from bayes_ves.fileio import atomic_write

        for par in amplitudes_present(rows):
            ax = plot_map(rows, parameter=par)
            path = args.out / f"map_{par}.png"
            atomic_write(path, lambda tmp, fig=ax.figure: fig.savefig(tmp, dpi=110, format="png"))
            plt.close(ax.figure)
            print(f"  wrote {path}")
    if all(str(r["status"]).startswith("done") for r in rows):
        status = 1 if report.companions_failed else 0
    else:
        status = 2 if all(r.get("unreadable") for r in rows) else 1      # 2: no input could be read, nothing fitted
    return _report_after_fit(args, status) if args.report else status


def _fit_command(args) -> str:
    """The fit command line of parsed ``args``: the files and every option that differs from its default
    (quantities as plain SI numbers, which the options read as such)."""
    import shlex

    fit = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices["fit"]
    words = ["bayes-ves", "fit", *map(str, args.files)]
    for action in fit._actions:
        if not action.option_strings or action.dest == "help":
            continue
        value = getattr(args, action.dest, action.default)
        if value is action.default or value == action.default:
            continue
        flag = max(action.option_strings, key=len)
        if isinstance(action, argparse._StoreTrueAction):
            words.append(flag)
        elif value is None:                          # --radius unknown
            words += [flag, "unknown"]
        else:
            words += [flag, f"{value:.12g}" if isinstance(value, float) else str(value)]
    return shlex.join(words)


def _report_after_fit(args, status: int) -> int:
    """fit --report: the study report of --out, with this command line.  A report that cannot be
    written is an error line; the fit's status stays (at least 1 then)."""
    import time

    from bayes_ves.report import report

    t0 = time.perf_counter()
    try:
        path = report(args.out, command=_fit_command(args))
    except BayesVesError as exc:
        print(f"error: the report was not written: {_cli_words(str(exc), args)}", file=sys.stderr)
        return max(status, 1)
    print(f"  wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return status


def _cmd_report(args) -> int:
    import time

    from bayes_ves.report import report

    t0 = time.perf_counter()
    path = report(args.folder, pooled=args.pooled, groups=args.groups, out=args.out, figures=not args.no_figures)
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _cli_words(message: str, args=None) -> str:
    """A library message in command-line words: the options to give, not the keywords of load_curve or fit."""
    import re

    spring = "--spring-constant (the cantilever's, e.g. 30mN/m or 0.03 in N/m)"
    sens = "--sensitivity (the deflection sensitivity, e.g. 60nm for 60 nm/V)"
    m = re.fullmatch(r"(?s)(.+?) lacks (.+?): pass load_curve\(path, .*\)", message)
    if m:
        need = [o for key, o in (("spring constant", spring), ("sensitivity", sens)) if key in m.group(2)]
        return f"{m.group(1)} lacks {m.group(2)}: give {' and '.join(need) or spring + ' and ' + sens}"
    m = re.fullmatch(r"(?s)the spring constant is unknown(.*?): pass spring_constant=.*--no-tip-correction\)", message)
    if m:
        return (f"the spring constant is unknown{m.group(1)}: give {spring}, or --no-tip-correction to use the "
                "height without the deflection correction")
    # other messages with the library's hint "spring_constant=<N/m> (CLI: --spring-constant 0.03)"
    hinted = re.sub(r"(spring_constant|sensitivity)=<[^>]+>(?: to load_curve)? \(CLI: --[\w-]+ [^)]*\)",
                    lambda h: spring if h.group(1) == "spring_constant" else sens, message)
    if hinted != message:
        hinted = re.sub(r"pass load_curve\(path, (.*)\)", lambda h: "give " + h.group(1).replace("), --", ") and --"),
                        hinted)
        return hinted.replace("pass --", "give --")
    message = re.sub(r"pass load_text\(path, columns=\((?:i, j|depth index, force index)\)\)(?:, counting from 0)?",
                     "give --columns DEPTH,FORCE (counting from 0, e.g. --columns 0,2)", message)
    message = re.sub(r"columns=\((\d+), (\d+)\)", r"--columns \1,\2", message)
    m = re.search(r"at least 2 x (\d+) parameters", message)
    if m and args is not None and getattr(args, "walkers", None) is not None:
        need = 2 * int(m.group(1))
        return (f"--walkers {args.walkers} is too few: this model samples {m.group(1)} parameters and needs at "
                f"least {need} walkers; use e.g. --walkers {max(need, 32)}")
    return message


def _cmd_inspect(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bayes_ves.curves.afm import read_raw
    from bayes_ves.curves.loading import check_input, is_text_file
    from bayes_ves.fileio import atomic_write

    path = check_input(args.file)
    raws = None
    if not is_text_file(path):
        raws = read_raw(path, spring_constant=args.spring_constant, sensitivity=args.sensitivity)
        print(f"{path}: {len(raws)} curve(s)")
        for key, val in sorted(raws[0].metadata.items()):
            print(f"  {key}: {val}")
    curves = _load(path, args)
    curves = curves if isinstance(curves, list) else [curves]
    show = curves[: 4]
    fig, axes = plt.subplots(len(show), 2 if raws else 1, figsize=(10 if raws else 5.5, 3.2 * len(show)),
                             squeeze=False)
    for k, c in enumerate(show):
        print(f"curve {k}: {c.n_points} points, depth {c.depth.min() * 1e6:.3g} to {c.depth.max() * 1e6:.3g} µm, "
              f"force up to {c.force.max() * 1e9:.3g} nN" + (f", position {c.position}" if c.position else ""))
        for step in c.steps:
            print(f"    - {step}")
        ax = axes[k, -1]
        ax.plot(c.depth * 1e6, c.force * 1e9, ".", ms=1.5)
        ax.axvline(0, color="C3", lw=0.8, label="first contact estimate")
        ax.set(xlabel="depth from the contact estimate [µm]", ylabel="force [nN]", title="preprocessed")
        ax.legend(fontsize=7)
        if raws:
            idx = k if args.index is None else args.index
            r = raws[idx]
            for seg, name in ((0, "approach"), (1, "retract")):
                sel = r.segment == seg
                if sel.any():
                    axes[k, 0].plot(r.height[sel] * 1e6, r.force[sel] * 1e9, lw=0.8, label=name)
            axes[k, 0].set(xlabel=f"{r.metadata['height channel']} [µm]", ylabel="force [nN]", title="raw")
            axes[k, 0].legend(fontsize=7)
    if len(curves) > len(show):
        print(f"(plotted the first {len(show)} of {len(curves)} curves)")
    fig.tight_layout()
    out = args.out
    if out.suffix.lower() != ".png":                 # a folder (default: the current one), never beside the data
        from bayes_ves.batch.folder import check_output_folder

        check_output_folder(out)
        out = out / f"{path.stem}{'' if args.index is None else f'_idx{args.index:03d}'}_inspect.png"
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    print(f"wrote {out}")
    return 0


def _read_groups(path: Path) -> dict[str, str]:
    """Name -> group from a groups CSV (:func:`bayes_ves.population.groups.read_groups`, worded for ``--groups``)."""
    from bayes_ves.population.groups import read_groups

    return read_groups(path, cli=True)


def _match_groups(results: list[Path], mapping: dict[str, str], groups: Path) -> list[str]:
    """The group of each result file (:func:`bayes_ves.population.groups.match_groups`); every file needs a
    row and every row a file."""
    from bayes_ves.population.groups import match_groups

    return match_groups(results, mapping, where=str(groups), cli=True)


def _cmd_pool(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bayes_ves import plots as pl
    from bayes_ves.batch.folder import check_output_folder
    from bayes_ves.errors import ResultFileError
    from bayes_ves.fileio import atomic_write
    from bayes_ves.population.groups import short_list
    from bayes_ves.population.pooling import VesiclePosterior, pool
    from bayes_ves.results.result import load_result

    mapping = _read_groups(args.groups)
    resolved = [p.resolve() for p in args.results]
    twice = [str(p) for p, r in zip(args.results, resolved, strict=True) if resolved.count(r) > 1]
    if twice:
        raise BadValueError(f"the same result file is given twice: {short_list(dict.fromkeys(twice))}; give each "
                            "once")
    absent = [str(p) for p in args.results if not p.is_file()]
    if absent:
        raise ResultFileError(f"{short_list(absent)}: no such result file{'s' if len(absent) > 1 else ''}: check the "
                              "path(s) (a pattern such as batch/*.nc that matched nothing is passed on as it is)")
    labels = _match_groups(args.results, mapping, args.groups)
    check_output_folder(args.out)
    results = [VesiclePosterior.from_result(load_result(path), name=path.name) for path in args.results]
    print(f"pooling {len(results)} vesicles: " + ", ".join(f"{g} {labels.count(g)}" for g in dict.fromkeys(labels))
          + f" ({args.method}{', correlated' if args.correlated else ''})")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pooled = pool(results, labels, method=args.method, correlated=args.correlated, seed=args.seed,
                      reference=args.reference, exclude_unreliable=args.exclude_unreliable, sampler=args.sampler)
    print(pooled.format())
    out = args.out
    written = [pooled.to_netcdf(out / "pooled.nc")]
    table = out / "pooled_summary.txt"
    written.append(atomic_write(table, lambda tmp: Path(tmp).write_text(pooled.format() + "\n")))
    for par in ("K_A", "T0"):
        fig, ax = plt.subplots(figsize=(7, 0.35 * len(results) + 2.5))
        pl.plot_forest(pooled, parameter=par, ax=ax)
        fig.tight_layout()
        path = out / f"forest_{par}.png"
        atomic_write(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png"))
        plt.close(fig)
        written.append(path)
    for par in ("K_A", "T0") if len(pooled.groups) > 1 else ():
        fig, ax = plt.subplots(figsize=(6.5, 4))
        pl.plot_group_difference(pooled, parameter=par, ax=ax)
        fig.tight_layout()
        path = out / f"difference_{par}.png"
        atomic_write(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png"))
        plt.close(fig)
        written.append(path)
    for p in written:
        print(f"  wrote {p}")
    return 0


def _cmd_compare(args) -> int:
    from bayes_ves.results.compare import compare
    from bayes_ves.results.result import load_result

    results = [load_result(p) for p in args.results]
    names = [f"{p.stem} ({r.settings.get('model', 'tension')}/{r.settings['noise']})"
             for p, r in zip(args.results, results, strict=True)]
    table = compare(results, names)
    cols = [c for c in ("rank", "elpd", "p", "elpd_diff", "dse", "weight", "note") if c in table.columns]
    import pandas as pd

    with pd.option_context("display.width", 160, "display.max_columns", 12):
        print(table[cols].to_string(float_format=lambda v: f"{v:.4g}"))
    best = table.index[0]
    print(f"preferred: {best}")
    from bayes_ves.noise import noise_model

    for note in dict.fromkeys(noise_model(r.settings["noise"]).compare_note for r in results):
        if note:
            print(f"note: {note}")
    return 0


def _cmd_simulate(args) -> int:
    from bayes_ves.curves.simulate import simulate_curve
    from bayes_ves.curves.text import save_text
    from bayes_ves.physics.indenters import Cone
    from bayes_ves.physics.solver import max_depth

    if args.out.is_dir():
        raise OutputError(f"{args.out} is a folder: give the name of the CSV file to write, e.g. "
                          f"{args.out / 'curve.csv'}")
    if args.out.exists() and not args.force:
        raise OutputError(f"{args.out} exists: give --force to overwrite it, or another file name")
    if args.radius_sd is not None and args.radius_sd > args.radius:
        raise BadValueError(f"--radius-sd {args.radius_sd:.3g} m is larger than --radius {args.radius * 1e6:.3g}um: "
                            "give both with their unit, e.g. --radius 11.4um --radius-sd 0.5um (a plain number is "
                            "in metres)")
    deepest = max_depth(radius=args.radius, indenter=Cone(args.half_angle))
    if args.max_depth - args.d0 > deepest:
        raise BadValueError(f"--max-depth {args.max_depth * 1e6:.3g}um (less --d0 {args.d0 * 1e6:.3g}um) reaches "
                            f"beyond the model's domain for a vesicle of --radius {args.radius * 1e6:.3g}um "
                            f"({deepest * 1e6:.3g}um deep): give a smaller --max-depth or a larger --radius")
    curve = simulate_curve(T0=args.T0, K_A=args.K_A, radius=args.radius, indenter=Cone(args.half_angle),
                           n_points=args.points, max_depth_m=args.max_depth, pre_contact_m=args.pre_contact,
                           noise_sd=args.noise, d0=args.d0, ar1_rho=args.ar1,
                           waves_sd=args.waves, waves_length=args.waves_length, ripple_amplitude=args.ripple,
                           ripple_period=args.ripple_period, rng=args.seed, radius_sd=args.radius_sd)
    save_text(curve, args.out)
    print(f"simulated T0 = {args.T0 * 1e3:.4g} mN/m, K_A = {args.K_A:.4g} N/m, R_v = {args.radius * 1e6:.4g} µm, "
          f"half-angle {args.half_angle:g}°, noise {args.noise * 1e12:.3g} pN (AR(1) rho {args.ar1:g}), "
          f"contact at {args.d0 * 1e9:.4g} nm, {args.points} points to {args.max_depth * 1e6:.4g} µm, "
          f"seed {args.seed}")
    if args.waves > 0 or args.ripple > 0:
        print(f"  plus slow waves of sd {args.waves * 1e12:.3g} pN (length {args.waves_length * 1e6:.3g} µm) and a "
              f"ripple of amplitude {args.ripple * 1e12:.3g} pN (period {args.ripple_period * 1e6:.3g} µm)")
    print(f"wrote {args.out}")
    return 0


def _cmd_demo(args) -> int:
    from bayes_ves.batch.folder import check_output_folder
    from bayes_ves.curves.demo import demo_curve, demo_text

    check_output_folder(args.out)              # before the fit: a folder that cannot be written loses no work
    curve = demo_curve()
    print(demo_text())
    ns = argparse.Namespace(radius=_FROM_FILE, radius_sd=None, half_angle_sd=None, noise=DEFAULT_NOISE,
                            no_baseline=False, no_tilt=False, seed=args.seed, walkers=None, max_steps=20000,
                            progress=args.progress, no_plots=False, method="auto")
    _fit_one(curve, ns, None, args.out, "demo")
    truth = curve.truth
    from bayes_ves.results.result import load_result

    r = load_result(args.out / "demo.nc")
    for name in ("T0", "K_A"):
        row = r.summary.loc[name]
        inside = row["q05"] <= truth[name] <= row["q95"]
        print(f"  {name}: truth {truth[name]:.4g} N/m, posterior mean {row['mean']:.4g}, 90 % interval "
              f"[{row['q05']:.4g}, {row['q95']:.4g}] -> {'inside' if inside else 'OUTSIDE'}")
    return 0


def _exit_if_a_write_failed(status: int, argv) -> None:
    """End the command-line process now if a result write failed midway (see batch.folder.FAILED_WRITES).

    Only for the real command line (``argv`` None): the broken HDF5 file object would crash the
    interpreter when finalised at exit.
    """
    folder = sys.modules.get("bayes_ves.batch.folder")
    if argv is None and folder is not None and folder.FAILED_WRITES:
        sys.stdout.flush()
        sys.stderr.flush()
        import os

        os._exit(status)


def _safe_streams() -> None:
    """Where stdout/stderr cannot encode the units' characters (µ, °, ±: an ASCII locale such as LANG=C
    with UTF-8 mode off), write them escaped (``\\xb5``) instead of failing."""
    for stream in (sys.stdout, sys.stderr):
        try:
            "µ°±".encode(getattr(stream, "encoding", None) or "ascii")
        except (UnicodeEncodeError, LookupError):
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stream.reconfigure(errors="backslashreplace")


class _ClosedPipeGuard:
    """stdout that stops printing, and nothing else, when its reader goes away (``| head``, quitting ``| less``):
    the first write or flush that meets a closed pipe points the stream at os.devnull and every later one
    goes there, so the fits go on and are recorded; the exit status is what the fits make it."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.closed_pipe = False

    def _gone(self) -> None:
        import os

        self.closed_pipe = True
        with contextlib.suppress(AttributeError, ValueError, OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())      # the interpreter's own flush at exit meets no pipe
            os.close(devnull)

    def write(self, text):
        if self.closed_pipe:
            return len(text)
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._gone()
            return len(text)

    def flush(self):
        if self.closed_pipe:
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._gone()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _raise_interrupted(signum, frame):
    """SIGTERM and SIGINT handler: an Interrupted (a KeyboardInterrupt) in the main thread, so that a batch
    ends its workers and records what finished."""
    from bayes_ves.batch.run import Interrupted

    raise Interrupted(signum)


def _catch_signals() -> dict:
    """Turn SIGTERM and SIGINT into :class:`bayes_ves.batch.run.Interrupted` (main thread only); returns the old
    handlers."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError, OSError):
            old[sig] = signal.signal(sig, _raise_interrupted)
    return old


def _restore_signals(old: dict) -> None:
    while old:
        sig, handler = old.popitem()
        with contextlib.suppress(ValueError, OSError, TypeError):
            signal.signal(sig, handler)


def _interrupted_text(exc: BaseException, args=None) -> str:
    """The one line for an interrupted command: the signal, what is done and recorded, how to resume."""
    signum = int(getattr(exc, "signum", signal.SIGINT))
    name = signal.Signals(signum).name
    total = getattr(exc, "total", 0)
    if not total:
        return f"error: interrupted ({name}; results written so far are complete; rerun to resume a batch)"
    done = exc.done
    again = ("rerun the command without --no-resume to resume (with it every curve is fitted again)"
             if getattr(args, "no_resume", False) else "rerun the same command to resume")
    return (f"error: interrupted ({name}): {done} of {_plural(total, 'curve')} done, recorded in {exc.manifest}; "
            f"results written so far are complete; {again}" + (" (the curves done are skipped)" if done else ""))


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module docstring)."""
    _safe_streams()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    import os

    old = warnings.showwarning
    warnings.showwarning = _show_warning
    handlers = _catch_signals()
    stdout, sys.stdout = sys.stdout, _ClosedPipeGuard(sys.stdout)
    try:
        status = args.func(args)
        _exit_if_a_write_failed(status, argv)
        return status
    except KeyboardInterrupt as exc:
        _restore_signals(handlers)
        print(_interrupted_text(exc, args), file=sys.stderr)
        return 128 + int(getattr(exc, "signum", signal.SIGINT))
    except (BayesVesError, ValueError) as exc:
        print(f"error: {_cli_words(str(exc), args)}", file=sys.stderr)
        return 2
    except OSError as exc:                 # a file or folder named on the command line
        where = f": {exc.filename}" if exc.filename else ""
        fix = ("a file of that name is in the way of a folder" if isinstance(exc, FileExistsError | NotADirectoryError)
               else "check the path and its permissions")
        print(f"error: {exc.strerror or exc}{where} ({fix})", file=sys.stderr)
        return 2
    except Exception as exc:
        msg = " ".join(str(exc).split())
        print(f"error: internal error ({type(exc).__name__}: {msg[:300]}); please report it"
              + ("" if os.environ.get("BAYES_VES_DEBUG") == "1" else " (BAYES_VES_DEBUG=1 shows the traceback)"),
              file=sys.stderr)
        if os.environ.get("BAYES_VES_DEBUG") == "1":
            import traceback

            traceback.print_exc()
        return 1
    finally:
        warnings.showwarning = old
        _restore_signals(handlers)
        sys.stdout = stdout


if __name__ == "__main__":
    sys.exit(main())
