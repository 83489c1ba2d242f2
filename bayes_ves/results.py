"""The result of a fit: arviz data, summary, diagnostics, and netCDF round trip.

The arviz ``DataTree`` (arviz >= 1.3; not the 0.x InferenceData) has groups
``posterior`` (physical units: T0, K_A [N/m], d0 [m], sigma [N], ...),
``sample_stats`` (lp), ``log_likelihood`` (pointwise, float32),
``posterior_predictive`` (thinned, float32), ``observed_data`` (force) and
``constant_data`` (depth).  Its root attributes hold, as JSON, the priors the
fit used (the interim prior that pooling needs), the settings, the
diagnostics and the summary table.  Walkers are the chains: R-hat across emcee
walkers is a heuristic (they are not independent), which is why the
autocorrelation time is recorded too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .data import ForceCurve
from .fileio import atomic_write
from .indenters import Indenter, indenter_from_dict, indenter_to_dict
from .priors import Priors

__all__ = [
    "DISPLAY",
    "UNITS",
    "FitResult",
    "atomic_write",
    "indenter_from_dict",
    "indenter_to_dict",
    "load_result",
    "posterior_median",
    "predict",
]

#: SI unit of each parameter.
UNITS = {"T0": "N/m", "K_A": "N/m", "E": "Pa", "d0": "m", "sigma": "N", "baseline": "N", "radius": "m",
         "half_angle_deg": "deg", "nu": "1", "rho": "1", "gp_sigma": "N", "gp_length": "m", "ripple_sigma": "N",
         "ripple_period": "m", "ripple_q": "1"}
#: Display unit and scale for printed tables and plots.
DISPLAY = {"T0": ("mN/m", 1e3), "K_A": ("N/m", 1.0), "d0": ("nm", 1e9), "sigma": ("pN", 1e12),
           "baseline": ("pN", 1e12), "radius": ("µm", 1e6), "half_angle_deg": ("deg", 1.0), "nu": ("", 1.0),
           "E": ("kPa", 1e-3), "rho": ("", 1.0), "gp_sigma": ("pN", 1e12), "gp_length": ("µm", 1e6),
           "ripple_sigma": ("pN", 1e12), "ripple_period": ("µm", 1e6), "ripple_q": ("", 1.0)}


def _summary_json(summary: pd.DataFrame) -> str:
    """The summary table as JSON with full float precision (pandas' to_json rounds to decimals)."""
    return json.dumps(summary.to_dict(orient="split"))


@dataclass
class FitResult:
    """Posterior of one force curve.

    Attributes
    ----------
    datatree : xarray.DataTree
        arviz data (see the module docstring).
    summary : pandas.DataFrame
        One row per parameter, SI units: mean, sd, q05, q95 (90 % equal-tailed
        interval), map, ess_bulk, ess_tail, r_hat, unit.
    diagnostics : dict
        Autocorrelation times, steps, burn-in, thinning, acceptance, timing.
    warnings : list of str
        Convergence and physics warnings.
    """

    datatree: object
    summary: pd.DataFrame
    diagnostics: dict
    warnings: list

    # -- accessors -------------------------------------------------------------
    @property
    def attrs(self) -> dict:
        return self.datatree.attrs

    @property
    def priors(self) -> Priors:
        return Priors.from_dict(json.loads(self.attrs["priors"]))

    @property
    def settings(self) -> dict:
        return json.loads(self.attrs["settings"])

    @property
    def indenter(self) -> Indenter:
        return indenter_from_dict(self.settings["indenter"])

    @property
    def parameters(self) -> list[str]:
        return list(self.summary.index)

    def samples(self, name: str) -> np.ndarray:
        """All stored posterior draws of ``name`` (physical units), flattened (chain, draw)."""
        post = self.datatree["posterior"]
        if name not in post.data_vars:
            raise ValueError(f"no parameter {name!r} in this result; it has {list(post.data_vars)}")
        return np.asarray(post[name].values, dtype=float).reshape(-1)

    def draws(self) -> dict[str, np.ndarray]:
        """Posterior draws of every parameter, as arrays of shape (chain, draw)."""
        post = self.datatree["posterior"]
        return {k: np.asarray(post[k].values, dtype=float) for k in post.data_vars}

    @property
    def curve(self) -> ForceCurve:
        """The fitted force curve (as stored with the result)."""
        s = self.settings
        return ForceCurve(depth=np.asarray(self.datatree["constant_data"]["depth"].values),
                          force=np.asarray(self.datatree["observed_data"]["force"].values),
                          radius=s.get("curve_radius"), radius_sd=s.get("curve_radius_sd"),
                          indenter=self.indenter, source=s.get("source", ""),
                          steps=tuple(s.get("steps", ())), truth=s.get("truth"))

    def format_summary(self) -> str:
        """The summary table in display units (mN/m, N/m, nm, pN, µm)."""
        rows = []
        head = f"{'parameter':16s} {'unit':5s} {'mean':>10s} {'sd':>10s} {'5%':>10s} {'95%':>10s} " \
               f"{'MAP':>10s} {'ess_bulk':>9s} {'ess_tail':>9s} {'r_hat':>6s}"
        rows.append(head)
        rows.append("-" * len(head))
        for name, r in self.summary.iterrows():
            unit, scale = DISPLAY.get(name, ("", 1.0))
            vals = [r["mean"], r["sd"], r["q05"], r["q95"], r["map"]]
            rows.append(f"{name:16s} {unit:5s} " + " ".join(f"{v * scale:10.4g}" for v in vals)
                        + f" {r['ess_bulk']:9.0f} {r['ess_tail']:9.0f} {r['r_hat']:6.3f}")
        d = self.diagnostics
        rows.append(f"steps {d['n_steps']} x {d['n_walkers']} walkers, burn-in {d['burn']}, thin {d['thin']}; "
                    f"max autocorrelation time {max(d['tau'].values()):.1f} steps "
                    f"(N/tau = {d['n_steps'] / max(d['tau'].values()):.0f}); "
                    f"acceptance {d['acceptance']:.2f}; {d['wall_time_s']:.1f} s")
        rows.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(rows)

    def __repr__(self) -> str:
        return f"FitResult(parameters={self.parameters}, source={self.settings.get('source', '')!r})"

    # -- io --------------------------------------------------------------------
    def to_netcdf(self, path: str | Path) -> Path:
        """Write the result to ``path`` (netCDF via h5netcdf), atomically."""
        self.datatree.attrs["summary"] = _summary_json(self.summary)
        self.datatree.attrs["diagnostics"] = json.dumps(self.diagnostics)
        self.datatree.attrs["warnings"] = json.dumps(self.warnings)
        return atomic_write(path, lambda tmp: self.datatree.to_netcdf(tmp, engine="h5netcdf"))


def load_result(path: str | Path) -> FitResult:
    """Read a result written by :meth:`FitResult.to_netcdf`."""
    import xarray as xr

    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path} does not exist")
    try:
        dt = xr.open_datatree(path, engine="h5netcdf")
    except Exception as exc:  # h5py / xarray raise a variety of errors for foreign files
        raise ValueError(f"{path} is not a bayes_ves result file: {exc}") from None
    dt.load()
    dt.close()               # release the file (and xarray's cache entry for its name)
    for key in ("summary", "diagnostics", "settings", "priors"):
        if key not in dt.attrs:
            raise ValueError(f"{path} is not a bayes_ves fit result (no {key!r} attribute)")
    summary = pd.DataFrame(**json.loads(dt.attrs["summary"]))
    return FitResult(datatree=dt, summary=summary, diagnostics=json.loads(dt.attrs["diagnostics"]),
                     warnings=json.loads(dt.attrs["warnings"]))


def _model_for(result: FitResult):
    from .forward import ForwardModel

    ind = result.indenter
    if "half_angle_deg" in result.settings["sampled"]:
        return ForwardModel(ind, half_angle_range_deg=(10.0, 40.0))
    return ForwardModel(ind)


def predict(result: FitResult, depth: np.ndarray | None = None, *, n_draws: int = 200,
            rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """Noise-free model force (n_draws, N) [N] for posterior draws, at ``depth`` [m].

    ``depth`` defaults to the fitted curve's depth axis.
    """
    fixed = result.settings["fixed"]
    draws = result.draws()
    n_total = next(iter(draws.values())).size
    rng = np.random.default_rng(rng)
    pick = rng.choice(n_total, size=min(n_draws, n_total), replace=False)
    v = {k: a.reshape(-1)[pick] for k, a in draws.items()}
    for k, val in fixed.items():
        v.setdefault(k, np.full(pick.size, val))
    v.setdefault("baseline", np.zeros(pick.size))
    depth = result.curve.depth if depth is None else np.asarray(depth, dtype=float)
    kw = {"half_angle_deg": v["half_angle_deg"]} if "half_angle_deg" in draws else {}
    f = _model_for(result).force(depth, v["T0"], v["K_A"], v["radius"], shift=v["d0"], **kw)
    return f + v["baseline"][:, None]


def posterior_median(result: FitResult) -> dict[str, float]:
    """Posterior medians of the sampled parameters and the fixed values."""
    out = {k: float(np.median(a)) for k, a in result.draws().items()}
    for k, v in result.settings["fixed"].items():
        out.setdefault(k, float(v))
    out.setdefault("baseline", 0.0)
    return out
