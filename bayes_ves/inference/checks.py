"""Model checks attached to every fit: is the noise model adequate?

* coverage: the fraction of data points inside the 90 % one-step-ahead predictive band at the
  posterior medians of the noise parameters - the fraction of standardized prediction errors
  (the whitened residuals over :meth:`~bayes_ves.noise.base.NoiseModel.innovation_sd`: r / sigma for
  white noise, the AR(1) innovations over sigma sqrt(1 - rho²), the Gaussian process's standardized
  innovations) within the
  central 90 % of N(0, 1); near 0.9 when the model and noise model are adequate.  For a
  correlated-noise fit the marginal band says little (the fitted process absorbs the waves, so
  the data sit well inside it).  A noise model without a normal one-step predictive (Student-t)
  takes the 90 % band of the posterior-predictive replicates instead;
* lag-one autocorrelation of the residuals from the MAP model
  (for AR(1) fits: of the innovations r_i - rho r_{i-1}; for Gaussian-process fits:
  of the standardized innovations (L D^1/2)^-1 r in depth order);
* a Wald-Wolfowitz runs test on the residual signs (too few runs: structure);
* the baseline before contact (:func:`baseline_checks`), which is what tells a drift and an
  adhesion dip from the indentation: a linear trend of the pre-contact residuals (a drift the
  fit did not absorb, with ``tilt=False``), and a dip of the force just before the contact
  (adhesion, jump-to-contact) deeper than three times the baseline's own scatter, each judged
  against the pre-contact noise with its autocorrelation time (slow waves count as neither).

A warning names the better noise model when the residuals are structured, and names a drift or
an adhesion dip with what to do.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy import special

from bayes_ves._validation import robust_noise
from bayes_ves.errors import BadValueError

__all__ = ["ADHESION_Z", "DRIFT_T", "TILT_GAIN", "baseline_checks", "in_band", "lag1", "model_checks",
           "runs_test", "tilt_gain"]

#: Absolute t-value of the pre-contact residuals' linear trend above which a drift is reported.
DRIFT_T = 5.0
#: z of the dip of the pre-contact residuals next to the contact below which (negated) an adhesion dip
#: is reported (many window widths are tried: a strict threshold).
ADHESION_Z = 6.0


def lag1(r: np.ndarray) -> float:
    """Lag-one autocorrelation of a 1-d array."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    den = float(np.dot(r, r))
    return float(np.dot(r[1:], r[:-1]) / den) if den > 0 else 0.0


def runs_test(r: np.ndarray) -> tuple[float, float]:
    """Wald-Wolfowitz runs test on the signs of r (about the median): z and two-sided p."""
    s = np.asarray(r) > np.median(r)
    n1, n2 = int(s.sum()), int((~s).sum())
    n = n1 + n2
    if n1 == 0 or n2 == 0:
        return 0.0, 1.0
    runs = 1 + int(np.count_nonzero(s[1:] != s[:-1]))
    mu = 2.0 * n1 * n2 / n + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n**2 * (n - 1.0))
    z = (runs - mu) / math.sqrt(var) if var > 0 else 0.0
    return float(z), float(special.erfc(abs(z) / math.sqrt(2.0)))


def in_band(rep: np.ndarray, y: np.ndarray, band: float = 0.9) -> np.ndarray:
    """Whether each point of ``y`` (N,) lies in the central ``band`` of its replicates ``rep`` (S, N):
    ``quantile(lo) <= y <= quantile(hi)`` with numpy's linear quantiles, exactly.

    Counts decide every point whose rank among its replicates lies away from the two order statistics each
    quantile interpolates between; only the rest (and a point tied with a replicate) go to ``np.quantile``:
    the comparisons cost a tenth of the partition of every column.  Float64 (float32 data gives the answer for
    its float64 copy)."""
    rep, y = np.asarray(rep, dtype=float), np.asarray(y, dtype=float)
    S = rep.shape[0]
    below = np.count_nonzero(rep < y, axis=0)
    ties = np.count_nonzero(rep <= y, axis=0) != below
    j_lo, j_hi = (math.floor((0.5 + sign * band / 2) * (S - 1)) for sign in (-1, 1))
    # y >= q_lo, q_lo in [x_(j), x_(j+1)]: sure where more than j + 1 replicates lie below y, sure not where at
    # most j do (y <= x_(j) <= q_lo, unless tied); y <= q_hi likewise with j_hi
    out = (below >= j_lo + 2) & (below <= j_hi)
    unsure = ties | (below == j_lo) | (below == j_lo + 1) | (below == j_hi + 1)
    unsure |= ~np.isfinite(y) | ~np.all(np.isfinite(rep), axis=0)       # NaN and inf as np.quantile has them
    if unsure.any():
        lo, hi = np.quantile(rep[:, unsure], [0.5 - band / 2, 0.5 + band / 2], axis=0)
        out[unsure] = (y[unsure] >= lo) & (y[unsure] <= hi)
    return out


def model_checks(y: np.ndarray, model: np.ndarray, noise, v: dict, *, band: float = 0.9,
                 replicates: Callable[[], np.ndarray] | None = None) -> dict:
    """Checks of a fit's residuals from one model curve (see the module docstring).

    Parameters
    ----------
    y : ndarray, shape (N,)
        The data [N].
    model : ndarray, shape (N,)
        The model curve the residuals are taken from (the MAP's) [N].
    noise : NoiseModel
        The fit's noise model (bound to the curve): it whitens and standardizes the residuals
        (:meth:`~bayes_ves.noise.base.NoiseModel.whiten`, ``innovation_sd``) and names the better model.
    v : dict
        Posterior medians of the parameters, arrays of shape (1,).
    band : float
        Central probability of the predictive band.
    replicates : callable, optional
        Returns the posterior-predictive replicates (..., N) [N]: called only for a noise model whose
        ``innovation_sd`` is None (Student-t).

    Returns
    -------
    dict with coverage, coverage_kind, lag1, runs_z, runs_p, structured, warnings (list of str)
    """
    y = np.asarray(y, dtype=float)
    r = np.asarray(noise.whiten(y - np.asarray(model, dtype=float), v), dtype=float)
    sd = noise.innovation_sd(v)
    if sd is not None:
        coverage = float(np.mean(np.abs(r) <= sd * special.ndtri(0.5 + band / 2)))
        kind = "one-step-ahead predictive"
    elif replicates is None:
        raise BadValueError(f"noise={noise.name!r} has no normal one-step predictive: model_checks needs the "
                            "posterior-predictive replicates (replicates=)")
    else:
        coverage = float(np.mean(in_band(np.reshape(replicates(), (-1, y.size)), y, band)))
        kind = "posterior-predictive"
    a1 = lag1(r)
    z, p = runs_test(r)
    warns = []
    structured = p < 1e-3 and a1 > 0.2
    if structured:
        what = "innovations" if noise.whitens else "residuals"
        if noise.better is not None:
            advice = (f"either the noise is correlated - refit with {noise.better}, whose intervals are "
                      "honest - or the force model misfits the curve (compare models with bayes-ves compare)")
        else:
            advice = ("the richest noise model leaves structure: the force model probably misfits the curve "
                      "(compare models with bayes-ves compare; crop the curve)")
        warns.append(f"the {what} are structured (lag-1 autocorrelation {a1:.2f}, runs test z = {z:.1f}, "
                     f"p = {p:.2g}): {advice}")
    if not 0.8 <= coverage <= 0.97:
        warns.append(f"{coverage:.0%} of the data lie in the {band:.0%} {kind} band "
                     f"(expected about {band:.0%})")
    return {"coverage": coverage, "coverage_kind": kind, "lag1": a1, "runs_z": z, "runs_p": p,
            "structured": bool(structured), "warnings": warns}


def _inflation(r: np.ndarray) -> float:
    """sqrt(tau) of r, tau its integrated autocorrelation time (Sokal's window: the smallest M with
    M >= 5 tau(M), at most n/4): how much correlated noise - slow waves included, which a lag-one
    correlation understates when white noise sits on top - inflates the error of a mean or a slope."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    n = r.size
    if n < 8 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf = acf / acf[0]
    taus = 2.0 * np.cumsum(acf) - 1.0
    m = np.arange(n)
    ok = np.flatnonzero(m >= 5.0 * taus)
    tau = float(taus[ok[0]]) if ok.size and ok[0] <= n // 4 else float(np.max(taus[:n // 4 + 1]))
    return math.sqrt(max(tau, 1.0))


def tilt_gain(lpost, basis=None) -> float:
    """How much a baseline tilt would improve the least-squares fit of ``lpost``'s curve (a fit without
    one): the drop of chi-square, in white-noise variances (successive differences), of the best
    contact-offset scan with a tilt over the one without.  An unmodelled drift can hide from the
    residuals before contact by moving the fitted contact into the indentation; it cannot hide from
    this.  ``basis``: a :func:`~bayes_ves.inference.linear.contact_basis` of these priors, taken where it holds
    this curve's depths and force (the fit's own, which its signal checks scanned), else built."""
    from bayes_ves.inference.linear import contact_basis, scan_contact
    from bayes_ves.priors.distributions import Normal
    from bayes_ves.priors.parameters import TILT_PRIOR_SD

    pri = lpost.priors
    if pri.get("baseline") is None or pri.get("tilt") is not None:
        return 0.0
    d, y = lpost.curve.depth, lpost.curve.force
    sd = robust_noise(y[np.argsort(d, kind="stable")])
    if not sd > 0:
        return 0.0
    fm = lpost.force_model
    if basis is None or not (np.array_equal(basis.depth, d) and basis.force is not None
                             and np.array_equal(basis.force, y)):
        basis = contact_basis(fm, pri, d, y, coarse=True)  # one set of moments for both scans' minima
    without = float(np.min(scan_contact(fm, pri, d, y, basis=basis).sse))
    with_tilt = float(np.min(scan_contact(fm, pri.replace(tilt=Normal(0.0, TILT_PRIOR_SD)), d, y, basis=basis).sse))
    return max(0.0, (without - with_tilt) / sd**2)


#: Chi-square drop (in white-noise variances) a baseline tilt must bring to a fit without one for a drift
#: to be reported.
TILT_GAIN = 25.0


def baseline_checks(depth: np.ndarray, y: np.ndarray, mean: np.ndarray, d0: float, *,
                    tilt_fitted: bool, tilt_gain: float = 0.0) -> dict:
    """The baseline before contact: a drift or an adhesion dip the fit leaves in the residuals.

    Parameters
    ----------
    depth, y : ndarray, shape (N,)
        The curve's depth axis [m] and force [N].
    mean : ndarray, shape (N,)
        The model force the residuals are taken from (the MAP's), baseline included [N].
    d0 : float
        That model's contact offset [m]: points at smaller depth are before contact.
    tilt_fitted : bool
        The fit had a baseline tilt: a trend left before contact is then waves or a curved
        baseline, recorded but not warned about (the noise model's to take up).
    tilt_gain : float
        :func:`tilt_gain` of a fit without a tilt: a drift is also reported when a tilt would
        lower chi-square by more than :data:`TILT_GAIN` white-noise variances.

    Returns
    -------
    dict
        ``n_pre`` (points before contact), ``drift`` {slope [N/m], t}, ``adhesion`` {dip [N] (the
        window's mean below the rest of the baseline), width [m], z}, ``warnings`` (list of str).
        Empty checks (None) with fewer than 20 pre-contact points.
    """
    depth, y, mean = (np.asarray(a, dtype=float) for a in (depth, y, mean))
    pre = np.flatnonzero(depth < d0)
    out = {"n_pre": int(pre.size), "drift": None, "adhesion": None, "warnings": []}
    if pre.size < 20:
        return out
    # the drift is judged before the earlier of the fitted contact and the contact estimate (depth 0):
    # an unmodelled drift can move the fitted contact into the indentation, where the model bends to it
    early = np.flatnonzero(depth < min(d0, 0.0))
    drift_pts = early if early.size >= 20 else pre
    pre = pre[np.argsort(depth[pre], kind="stable")]
    drift_pts = drift_pts[np.argsort(depth[drift_pts], kind="stable")]
    d, r = depth[drift_pts], (y - mean)[drift_pts]
    # drift: the linear trend of the pre-contact residuals, its error inflated by their correlation
    dc = d - d.mean()
    sxx = float(dc @ dc)
    slope = float(dc @ (r - r.mean()) / sxx) if sxx > 0 else 0.0
    line = r - r.mean() - slope * dc
    se = math.sqrt(max(float(line @ line) / max(r.size - 2, 1), 1e-300) / sxx) * _inflation(line) if sxx > 0 \
        else math.inf
    t = slope / se if se > 0 else 0.0
    out["drift"] = {"slope": slope, "t": float(t)}
    span = float(d[-1] - d[0])
    shift = abs(slope) * span
    sd_w = robust_noise(r)
    # with the tilt fitted a trend left before contact is waves or a curved baseline, which the noise
    # model (not a warning) must take up: recorded only
    out["drift"]["tilt_gain"] = float(tilt_gain)
    if not tilt_fitted and ((abs(t) > DRIFT_T and shift > sd_w) or tilt_gain > TILT_GAIN):
        out["warnings"].append(
            f"the baseline drifts: {slope * 1e6:.3g} pN/µm in the residuals before contact ({shift * 1e12:.3g} pN "
            f"over {span * 1e6:.2g} µm; t = {t:.1f}), and a baseline tilt would improve the fit by chi-square "
            f"{tilt_gain:.0f}: a drift biases T0 and K_A - refit with the baseline tilt (tilt=True, the default: "
            "drop --no-tilt)")
    # adhesion: the residuals just before the fitted contact against the rest of the baseline
    d, r = depth[pre], (y - mean)[pre]
    n = r.size
    best = None
    for j in sorted({int(x) for x in np.geomspace(3, max(3, n // 3), 12)}):
        win, rest = r[n - j:], r[:n - j]
        if rest.size < 10:
            continue
        s_rest = float(np.std(rest)) * _inflation(rest)
        s_rest = max(s_rest, sd_w, 1e-300)
        z = (float(win.mean()) - float(rest.mean())) / (s_rest * math.sqrt(1.0 / j + 1.0 / rest.size))
        if best is None or z < best["z"]:
            best = {"dip": float(rest.mean() - win.mean()), "width": float(d[-1] - d[n - j]), "z": float(z),
                    "from": float(d[n - j]), "to": float(d[-1]), "scatter": max(float(np.std(rest)), sd_w)}
    if best is not None:
        out["adhesion"] = {k: best[k] for k in ("dip", "width", "z")}
        # significant, and deeper than the baseline's own scatter (waves included) three times over
        if best["z"] < -ADHESION_Z and best["dip"] > 3.0 * best["scatter"]:
            out["warnings"].append(
                f"an adhesion dip before contact: the force falls {best['dip'] * 1e12:.3g} pN below the baseline "
                f"over the last {best['width'] * 1e9:.0f} nm before the contact (z = {best['z']:.1f}); the model has "
                f"no adhesion term and the dip biases the contact, K_A and the noise - remove those points (depths "
                f"{best['from'] * 1e6:.3g} to {best['to'] * 1e6:.3g} µm) before fitting")
    return out
