"""The one rule for the number of points a fit gets: binning consecutive points (:func:`bin_points`), the
default cap and the user's ``--points`` (:func:`reduce_points`), and reading the binning steps back
(:func:`binning_steps`)."""

from __future__ import annotations

import numpy as np

from bayes_ves._validation import robust_noise
from bayes_ves.curves.curve import MAX_POINTS, MIN_POINTS, ForceCurve
from bayes_ves.errors import BadValueError

__all__ = ['bin_points', 'binning_steps', 'reduce_points']


def _warn(message: str) -> None:
    import warnings

    from bayes_ves.errors import BayesVesWarning

    warnings.warn(message, BayesVesWarning, stacklevel=3)


#: The words that start every binning step :func:`bin_points` records (read by :func:`binning_steps`).
_BINNED = "binned "


_CHOSEN = " (--points)"


def reduce_points(curve: ForceCurve, n_points: int | None) -> ForceCurve:
    """The one rule for the number of points a fit gets, for text and instrument files alike.

    Parameters
    ----------
    curve : ForceCurve
    n_points : int or None
        The user's choice (CLI ``--points``): the curve is binned to that many points when longer,
        keeping at least 5 past the contact (BadValueError naming the smallest choice that does
        otherwise).  None: curves longer than :data:`MAX_POINTS` are binned to it, with a warning.

    Returns
    -------
    ForceCurve
        Binned by :func:`bin_points` (recorded in ``steps``), or ``curve`` itself.
    """
    if n_points is None:
        if curve.n_points <= MAX_POINTS:
            return curve
        _warn(f"{curve.source or 'the curve'}: {curve.n_points} points binned to {MAX_POINTS} (the default cap "
              "bayes_ves.curves.curve.MAX_POINTS, to keep the fit's memory bounded); choose with --points N "
              "(Preprocessing(n_points=N), load_text(n_points=N))")
        return bin_points(curve, MAX_POINTS, why=" (default cap MAX_POINTS; --points N to choose)")
    _check_n_points(n_points)
    if curve.n_points <= n_points:
        return curve
    starts, counts = _bins(curve.n_points, n_points)
    past = int(np.count_nonzero(np.add.reduceat(curve.depth, starts) / counts > 0))
    if past < 5:
        before = int(np.count_nonzero(curve.depth > 0))
        need = int(np.ceil(5 * curve.n_points / max(1, before)))
        raise BadValueError(f"n_points={n_points} (CLI --points) bins {curve.n_points} points into {n_points} and "
                            f"leaves {past} past the contact{f' ({curve.source})' if curve.source else ''} (of "
                            f"{before} before binning); at least 5 are needed: raise --points to at least "
                            f"{max(need, MIN_POINTS)}")
    return bin_points(curve, n_points, why=_CHOSEN)


def binning_steps(curve: ForceCurve, *, chosen_only: bool = False) -> list[str]:
    """The binning steps recorded in ``curve.steps`` (with ``chosen_only``, only binning the user chose
    with ``--points``, not the default cap)."""
    return [s for s in curve.steps if s.startswith(_BINNED) and (not chosen_only or _CHOSEN in s)]


def _check_n_points(n_points) -> None:
    if not isinstance(n_points, int | np.integer) or isinstance(n_points, bool) or n_points < MIN_POINTS:
        raise BadValueError(f"n_points={n_points!r} (CLI --points) must be an integer >= {MIN_POINTS}")


def _bins(n: int, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The first index and the count of each of ``n_points`` consecutive bins of (nearly) equal count over
    ``n`` points (every point in one bin)."""
    starts = (np.arange(n_points) * n) // n_points
    return starts, np.diff(np.r_[starts, n])


def bin_points(curve: ForceCurve, n_points: int, *, why: str = "") -> ForceCurve:
    """Average consecutive points into ``n_points`` bins of (nearly) equal count, recorded in ``steps``.

    Parameters
    ----------
    curve : ForceCurve
    n_points : int
        Number of bins (at least ``MIN_POINTS``); a curve with no more points is returned as is.
    why : str
        Appended to the step's note.
    """
    _check_n_points(n_points)
    n = curve.n_points
    if n <= n_points:
        return curve
    starts, counts = _bins(n, n_points)
    d = np.add.reduceat(curve.depth, starts) / counts
    f = np.add.reduceat(curve.force, starts) / counts
    before, after = robust_noise(curve.force[curve.depth < 0]), robust_noise(f[d < 0])
    return curve.with_step(f"{_BINNED}{n} -> {n_points} points ({counts.min()}-{counts.max()} per bin){why}; "
                           f"baseline noise {before:.3g} N -> {after:.3g} N (the fit estimates the binned noise "
                           "itself)", depth=d, force=f)
