"""What the data identify: posteriors piled on a prior bound, or spanning the prior; and measured values
the data contradict.

For every sampled parameter with a bounded prior, in its sampling variable
(log10 for scale parameters):

* **on a bound** when at least 5 % of the posterior lies within 2 % of the prior
  range from one end (a posterior uniform over its prior puts 2 % there): the
  data push the parameter against the prior; its interval is set by the prior,
  not the data;
* **not identified** when the 90 % interval covers at least half of the prior
  range: the data say little about it.

Each flag comes with what would help, from the parameter table
(:data:`bayes_ves.priors.parameters.PARAMETERS`).

Flags follow dependence: T0 and K_A (a force model's amplitudes) are read off the curve given
the contact offset and the geometry (radius, half-angle).  Where one of those is on a bound or
not identified, the amplitudes' intervals are conditional on a value the data do not fix: they
are flagged **conditional** too, naming the parameter (``depends=`` of :func:`identifiability`),
and carry its reason - never printed as clean measurements.

A parameter given as a measurement with its uncertainty (a normal prior: the radius with ``radius_sd``,
the half-angle with ``half_angle_sd_deg``) whose posterior median lies more than :data:`CONFLICT_SD`
prior sd from the measured value is a **conflict** (:func:`prior_conflicts`): the posterior is then a
compromise between a curve and a measurement that disagree, and neither should be trusted as it stands.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.priors.distributions import Normal
from bayes_ves.priors.parameters import PARAMETERS

__all__ = ["CONFLICT_SD", "EDGE_FRACTION", "EDGE_MASS", "SPAN_FRACTION", "flag_text", "identifiability",
           "prior_conflicts"]

#: Width of the zone at each end of the prior range, as a fraction of the range.
EDGE_FRACTION = 0.02
#: Posterior mass in that zone above which the parameter is "on the bound".
EDGE_MASS = 0.05
#: Fraction of the prior range a 90 % interval must cover to be "not identified".
SPAN_FRACTION = 0.5
#: Distance of a posterior median from the mean of its normal prior (a measured value with its
#: uncertainty), in prior sd, beyond which the data contradict the measurement (a 3-sd discrepancy has
#: prior probability 0.3 %).
CONFLICT_SD = 3.0

#: What to check when the data contradict a measured value (CLI words).
_CONFLICT_ADVICE = {
    "radius": "check the measured radius and its unit (CLI --radius, --radius-sd) and the indenter's geometry "
              "(--half-angle, --sphere); fit with --radius unknown to see what the curve alone says",
    "half_angle_deg": "check the tip's nominal half-angle (CLI --half-angle, --half-angle-sd) and the vesicle's "
                      "radius; a worn or tilted tip changes the effective half-angle",
}


def _range(prior, log10: bool) -> tuple[float, float] | None:
    lo, hi = float(prior.lo), float(prior.hi)
    if log10:
        if not (lo > 0 and math.isfinite(hi)):
            return None
        lo, hi = math.log10(lo), math.log10(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        return None
    return lo, hi


def flag_text(name: str, entry: dict) -> str:
    """The short flag of one :func:`identifiability` entry: ``on_bound``, ``not_identified`` or
    ``conditional:radius`` (``+``-joined when several); ``ok`` when determined."""
    if entry["status"] == "conditional":
        return "conditional:" + "+".join(entry.get("depends_on", ()))
    return entry["status"]


def identifiability(draws: dict[str, np.ndarray], params, *,
                    depends: dict[str, tuple[str, ...]] | None = None) -> dict[str, dict]:
    """Flags of the sampled parameters.

    Parameters
    ----------
    draws : dict
        Posterior draws by parameter name (physical units, any shape).
    params : iterable of bayes_ves.models.likelihood.Param
        The sampled parameters with their priors.
    depends : dict, optional
        name -> the parameters it is conditional on (the force model's amplitudes on the contact
        offset and the geometry).  A determined parameter one of whose parameters is flagged (and
        warned about) becomes ``"conditional"``, with ``depends_on`` naming them; a flagged one keeps
        its own status and gains ``depends_on``.

    Returns
    -------
    dict
        name -> {"status": "ok" | "on_bound" | "not_identified" | "conditional", "bound":
        "lower"/"upper"/None, "edge_mass", "interval_fraction", "warn", "message", and with
        ``depends`` "depends_on" (list)} for every parameter with a bounded prior; ``warn`` is
        False for noise-shape parameters (``Parameter.warn_undetermined``), where a posterior on a
        bound says only that a simpler noise model suffices.
    """
    out = _own_flags(draws, params)
    for name, parents in (depends or {}).items():
        if name not in out:
            continue
        bad = [p for p in parents if p in out and out[p]["status"] != "ok" and out[p]["warn"]]
        if not bad:
            continue
        entry = out[name]
        why = "; ".join(f"{p} {out[p]['status'].replace('_', ' ')}" for p in bad)
        spec = PARAMETERS[name]
        entry["depends_on"] = bad
        if entry["status"] == "ok":
            entry["status"], entry["warn"] = "conditional", True
            entry["message"] = (f"{name} is conditional on {' and '.join(bad)}, which the data do not determine "
                                f"({why}): its interval holds only if {' and '.join(bad)} were known - it is not a "
                                f"measurement of the {spec.description}. {PARAMETERS[bad[0]].advice}")
        else:
            entry["message"] += f" It is also conditional on {' and '.join(bad)} ({why})."
    return out


def _own_flags(draws: dict[str, np.ndarray], params) -> dict[str, dict]:
    """:func:`identifiability` of each parameter on its own."""
    out = {}
    for p in params:
        rng = _range(p.prior, p.log10)
        if rng is None or p.name not in draws:
            continue
        z = np.asarray(draws[p.name], dtype=float).reshape(-1)
        z = np.log10(z) if p.log10 else z
        lo, hi = rng
        width = hi - lo
        low_mass = float(np.mean(z <= lo + EDGE_FRACTION * width))
        high_mass = float(np.mean(z >= hi - EDGE_FRACTION * width))
        q05, q95 = np.quantile(z, [0.05, 0.95])
        frac = float((q95 - q05) / width)
        spec = PARAMETERS[p.name]
        unit_text = "" if spec.unit in ("", "1") else f" {spec.unit}"        # a dimensionless one: no unit "1"
        bound, status, msg = None, "ok", ""
        if max(low_mass, high_mass) >= EDGE_MASS:
            bound = "lower" if low_mass >= high_mass else "upper"
            value = p.prior.lo if bound == "lower" else p.prior.hi
            mass = max(low_mass, high_mass)
            status = "on_bound"
            msg = (f"{p.name} piles on the {bound} bound of its prior ({value:.3g}{unit_text}; {mass:.0%} of the "
                   f"posterior within {EDGE_FRACTION:.0%} of the prior range from it): its interval is set by the "
                   f"prior, not the data. {spec.advice}")
        elif frac >= SPAN_FRACTION:
            status = "not_identified"
            msg = (f"{p.name} is not identified: its 90 % interval spans {frac:.0%} of the prior range "
                   f"[{p.prior.lo:.3g}, {p.prior.hi:.3g}]{unit_text}. {spec.advice}")
        out[p.name] = {"status": status, "bound": bound, "edge_mass": max(low_mass, high_mass),
                       "interval_fraction": frac, "warn": bool(spec.warn_undetermined and status != "ok"),
                       "message": msg}
    return out


def prior_conflicts(draws: dict[str, np.ndarray], params, *, limit: float = CONFLICT_SD) -> list[str]:
    """Warnings for the parameters whose posterior contradicts the measured value their normal prior encodes.

    Parameters
    ----------
    draws : dict
        Posterior draws by parameter name (physical units, any shape).
    params : iterable of bayes_ves.models.likelihood.Param
        The sampled parameters with their priors; those with a :class:`~bayes_ves.priors.distributions.Normal`
        prior are checked.
    limit : float
        The distance of the posterior median from the prior's mean, in prior sd, beyond which a
        parameter is reported (default :data:`CONFLICT_SD`).

    Returns
    -------
    list of str
        One message per conflicting parameter (empty when none).
    """
    out = []
    for p in params:
        if not isinstance(p.prior, Normal) or p.name not in draws:
            continue
        med = float(np.median(np.asarray(draws[p.name], dtype=float)))
        if not math.isfinite(med):
            continue
        dist = (med - p.prior.mu) / p.prior.sd
        if abs(dist) <= limit:
            continue
        spec = PARAMETERS[p.name]
        k, u = spec.display_scale, spec.display_unit
        advice = _CONFLICT_ADVICE.get(p.name, "check the value and its uncertainty")
        out.append(f"the data contradict the measured {p.name}: its posterior median {med * k:.3g} {u} lies "
                   f"{abs(dist):.1f} prior sd {'below' if dist < 0 else 'above'} the measured "
                   f"{p.prior.mu * k:.3g} ± {p.prior.sd * k:.2g} {u} (more than {limit:g} sd), so the fit is a "
                   f"compromise between a curve and a measurement that disagree - {advice}")
    return out
