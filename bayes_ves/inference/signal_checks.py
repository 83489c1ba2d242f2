"""Is there an indentation in the data?  Checks made before any sampling.

A fit of a curve with no signal would return T0 and K_A piled on their prior
floors with tight-looking intervals; these checks refuse such curves with a
:class:`~bayes_ves.errors.NoSignalError` naming the problem and the fix:

* **force scale**: the largest force change along the curve must lie between
  1 pN and 10 µN (a vesicle indented by AFM; forces in nN labelled as N are
  1e9 too large, in N labelled nN 1e9 too small);
* **no indentation**: the best model with contact (the d0 scan with
  non-negative amplitudes of the start) must beat the baseline-only model by
  ``MIN_DELTA_CHI2`` in units of the white-noise variance (estimated from
  successive differences, which slow waves barely inflate);
* **wrong sign**: if the curve is explained far better with the force's sign
  flipped (the force falls as the tip goes in), say so;
* **reversed depth axis**: if it is explained far better with the depth axis
  reversed (the force rises towards negative depths), say so;
* **baseline not subtracted**: the offset of the best contact fit lies more than
  ``MAX_BASELINE_Z`` sd of the baseline's normal prior from its mean (the prior is for
  the residual offset after subtraction).
"""

from __future__ import annotations

import numpy as np

from bayes_ves._validation import robust_noise
from bayes_ves.errors import BadValueError, NoSignalError
from bayes_ves.inference.linear import ContactBasis, baseline_columns, baseline_fit, contact_basis, scan_contact
from bayes_ves.priors.distributions import Normal

__all__ = ["MAX_BASELINE_Z", "MAX_FORCE_N", "MIN_DELTA_CHI2", "MIN_FORCE_N", "check_force_range", "check_signal"]

#: Smallest and largest plausible force change along a vesicle indentation curve [N].
MIN_FORCE_N, MAX_FORCE_N = 1e-12, 1e-5
#: Required improvement of chi-square (in white-noise variances) of the contact model over the baseline alone.
MIN_DELTA_CHI2 = 30.0
#: Largest distance of the curve's baseline offset from the mean of its normal prior, in prior sds (10 nN for
#: the default 1 nN: offsets of 20 nN, 100 nN and 1 µN moved K_A by 0.09, 0.2 and 2 sd).
MAX_BASELINE_Z = 10.0


def _best_sse(force_model, priors, force: np.ndarray, depth: np.ndarray, basis: ContactBasis | None = None) -> float:
    """Smallest residual sum of squares of the force model (non-negative amplitudes), scanning the
    contact offset over its prior range at the geometry's prior medians; without ``basis`` on a coarse one of
    its own (:func:`~bayes_ves.inference.linear.contact_basis`, ``coarse=True``: the minimum, from a third of the
    offsets)."""
    basis = contact_basis(force_model, priors, depth, force, coarse=True) if basis is None else basis
    return float(np.min(scan_contact(force_model, priors, depth, force, basis=basis).sse))


def _check_baseline_level(lpost, scan, where: str) -> None:
    """Raise BadValueError if the curve's baseline (the offset of the best contact-scan fit) lies more than
    :data:`MAX_BASELINE_Z` sd of the baseline's normal prior from its mean: the prior describes what is left
    after the baseline was subtracted, and an offset of thousands of prior sd pulls the fit (a 1 µN offset
    moved K_A by 2 sd; 3 µN sent T0 and K_A to their prior bounds)."""
    prior = lpost.priors.get("baseline")
    if prior is None or prior.fixed or not isinstance(prior, Normal):
        return
    resid = scan.residual(lpost.curve.force)
    level = baseline_fit(resid, lpost.priors, lpost.curve.depth).get("baseline", 0.0)
    z = abs(level - prior.mu) / prior.sd
    if z > MAX_BASELINE_Z:
        raise BadValueError(
            f"{where}: the force's baseline lies at {level:.3g} N, {z:.0f} sd of the baseline prior "
            f"(normal, mean {prior.mu:g} N, sd {prior.sd:g} N) from its mean: the prior is for what is left after "
            "the baseline is subtracted, and this offset would pull the fit. Subtract the pre-contact force level "
            "from the force first (instrument files: the preprocessing does it; a text file: subtract the median "
            "force before contact), or give a baseline prior that holds it (fit(curve, priors=bayes_ves.default_priors("
            "...).replace(baseline=Normal(mean, sd))))")


def check_force_range(curve) -> float:
    """Raise NoSignalError if the force change along ``curve`` lies outside [MIN_FORCE_N, MAX_FORCE_N]
    (forces in the wrong unit); else return it [N].  The first check of :func:`check_signal`, on the
    data alone."""
    span = float(np.ptp(curve.force))
    where = f"{curve.source or 'the curve'}"
    if not span >= MIN_FORCE_N:
        raise NoSignalError(f"{where}: the force changes by only {span:.3g} N along the curve, less than "
                            f"{MIN_FORCE_N:g} N: no vesicle indentation is that small - were forces in N read as nN "
                            "(units off by 1e9)? Check the force unit (CLI: --force-unit, or the header's unit)")
    if span > MAX_FORCE_N:
        raise NoSignalError(f"{where}: the force changes by {span:.3g} N along the curve, more than "
                            f"{MAX_FORCE_N:g} N: far beyond an AFM indentation of a vesicle - were forces in nN "
                            "read as N (units off by 1e9 or 1e3)? Check the force unit (CLI: --force-unit)")
    return span


def check_signal(lpost, *, min_delta_chi2: float = MIN_DELTA_CHI2, basis: ContactBasis | None = None) -> dict:
    """Raise NoSignalError if the curve of ``lpost`` shows no indentation; else return the numbers.

    The indentation is judged against the baseline-only model of the fit (offset and tilt); the
    wrong sign and the reversed depth axis are judged without a tilt (a steep tilt could make up
    for a reversed curve's ramp), as the flipped or reversed curve fitting far better than the
    curve as given.

    ``basis``: the contact scan's columns of the curve (:func:`~bayes_ves.inference.linear.contact_basis`
    with ``lpost``'s force model and priors), when the caller has them already.

    Returns
    -------
    dict
        force_range [N], noise_sd [N] (from successive differences), delta_chi2 of the contact
        model over the baseline-only model.
    """
    curve = lpost.curve
    fm = lpost.force_model
    y, d = curve.force, curve.depth
    order = np.argsort(d, kind="stable")
    span = check_force_range(curve)
    where = f"{curve.source or 'the curve'}"
    sd = robust_noise(y[order])
    sd = sd if sd > 0 else span * 1e-6
    X = baseline_columns(lpost.priors, d)                 # the baseline-only model: offset (and tilt)
    sse0 = float(np.sum((y - (0.0 if X is None else X @ np.linalg.lstsq(X, y, rcond=None)[0])) ** 2))
    # one basis: the tilt and the sign change keep it
    basis = contact_basis(fm, lpost.priors, d, y, coarse=True) if basis is None else basis
    scan = scan_contact(fm, lpost.priors, d, y, basis=basis)
    sse1 = float(np.min(scan.sse))
    delta = (sse0 - sse1) / sd**2
    out = {"force_range": span, "noise_sd": sd, "delta_chi2": delta}
    flat = lpost.priors.replace(tilt=None) if lpost.priors.get("tilt") is not None else lpost.priors
    as_given = sse1 if flat is lpost.priors else _best_sse(fm, flat, y, d, basis)
    flipped = (as_given - _best_sse(fm, flat, -y, d, basis)) / sd**2
    try:
        reversed_ = (as_given - _best_sse(fm, flat, y, -d)) / sd**2
    except BadValueError:            # the reversed axis reaches beyond the domain: not the explanation
        reversed_ = -np.inf
    if max(flipped, reversed_) >= min_delta_chi2 and reversed_ >= flipped:
        raise NoSignalError(f"{where}: the force rises towards negative depths (a model with contact fits only "
                            f"with the depth axis reversed: chi-square better by {reversed_:.0f}): the depth axis "
                            "has the wrong sign - depth must grow as the tip goes into the vesicle")
    if flipped >= min_delta_chi2:
        raise NoSignalError(f"{where}: the force falls as the tip goes in (a model with contact fits the curve "
                            f"only with its sign flipped: chi-square better by {flipped:.0f}): the force has the "
                            "wrong sign - flip it (instrument files: Preprocessing(flip_sign=True); text files: "
                            "negate the force column)")
    if delta >= min_delta_chi2:
        _check_baseline_level(lpost, scan, where)
        return out
    raise NoSignalError(f"{where}: no indentation in the data: a model with contact fits no better than the "
                        f"baseline (chi-square better by {delta:.1f} < {min_delta_chi2:g} white-noise variances; "
                        f"force range {span:.3g} N, noise {sd:.3g} N); check that the curve contains the contact "
                        "and the approach into the vesicle (crop, segment, contact estimate)")
