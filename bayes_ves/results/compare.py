"""Model comparison by PSIS-LOO (arviz): tension model vs Hertz/Sneddon, noise models.

Every fit stores its pointwise log-likelihood; :func:`compare` ranks fits of
the *same curve* by their expected log predictive density.  For AR(1) noise the
stored terms are the conditional ``log p(r_i | r_{i-1})`` (the likelihood does
not factor into independent points): leaving out point i then keeps its
neighbour, so the comparison is a one-step-ahead predictive check rather than
an exact leave-one-out - say so when you report it.  Gaussian-process fits store
``log p(r_i | r at smaller depths)`` likewise.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_ves.errors import BadValueError
from bayes_ves.models import DEFAULT_MODEL
from bayes_ves.noise import noise_model

__all__ = ["MIN_LOO_DRAWS", "compare"]

#: Fewest stored posterior draws of a fit that compare() takes (PSIS fits its tail to the largest ~20 %
#: of the importance ratios: fewer draws fail inside arviz or give no reliable k-hat).
MIN_LOO_DRAWS = 100


def _label(result) -> str:
    s = result.settings
    return f"{s.get('model', DEFAULT_MODEL)}/{s['noise']}"


def _source(result) -> str:
    """The input a result was fitted to, for messages."""
    return repr(result.settings.get("source") or result.datatree.attrs.get("input_path") or "an unnamed curve")


def compare(results, names: list[str] | None = None) -> pd.DataFrame:
    """Rank fits of one curve by PSIS-LOO.

    Parameters
    ----------
    results : list of FitResult, or dict name -> FitResult
    names : list of str, optional
        Labels (default: "model/noise", e.g. "tension/gaussian").

    Returns
    -------
    pandas.DataFrame
        arviz's comparison table (rank, elpd, p, elpd_diff, weight, se, dse, ...)
        with a column ``note``: what each noise model's pointwise terms are, when they are
        conditional rather than independent (``NoiseModel.pointwise_note``).
    """
    import arviz_stats as azs

    from bayes_ves.results.result import FitResult, load_result

    if isinstance(results, dict):
        names, results = list(results), list(results.values())
    if isinstance(results, FitResult) or not isinstance(results, list | tuple):
        raise BadValueError(f"compare takes a list (or dict) of at least two FitResults, got {type(results).__name__}"
                            ": compare([result_a, result_b])")
    # result files given by path are loaded (and checked)
    results = [load_result(r) if isinstance(r, str | Path) else r for r in results]
    bad = [type(r).__name__ for r in results if not isinstance(r, FitResult)]
    if bad:
        raise BadValueError(f"compare takes FitResults or result file paths; got {', '.join(sorted(set(bad)))}")
    if len(results) < 2:
        raise BadValueError("compare needs at least two fits")
    if names is not None and (isinstance(names, str) or len(names) != len(results)):
        raise BadValueError(f"names={names!r}: expected one label per fit ({len(results)}), e.g. "
                            f"names={[f'fit{k}' for k in range(len(results))]!r}")
    names = list(names) if names else [_label(r) for r in results]
    if len(set(names)) != len(names):
        names = [f"{n}#{k}" for k, n in enumerate(names)]
    for name, r in zip(names, results, strict=True):
        n = r.samples(r.parameters[0]).size
        if n < MIN_LOO_DRAWS:
            raise BadValueError(f"compare: {name} holds {n} posterior draws; PSIS-LOO needs at least {MIN_LOO_DRAWS} "
                                "(its Pareto tail is fitted to the largest 20 %): refit with more stored draws "
                                "(max_draws=1000, the default)")
    y0 = np.asarray(results[0].datatree["observed_data"]["force"].values)
    for name, r in zip(names[1:], results[1:], strict=True):
        y = np.asarray(r.datatree["observed_data"]["force"].values)
        if y.shape != y0.shape or not np.array_equal(y, y0):
            how = f"{y0.size} against {y.size} points" if y.shape != y0.shape else "the same points, other forces"
            raise BadValueError(f"compare weighs fits of the same curve: {names[0]} and {name} hold different data "
                                f"({how}; from {_source(results[0])} and {_source(r)}): compare fits of one curve "
                                "(e.g. one noise model against another)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = azs.compare(dict(zip(names, (r.datatree for r in results), strict=True)), round_to="none")
    notes = {n: noise_model(r.settings["noise"]).pointwise_note for n, r in zip(names, results, strict=True)}
    table["note"] = [notes[i] for i in table.index]
    return table
