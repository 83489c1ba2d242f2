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

Files stay small: ``log_likelihood`` and ``posterior_predictive`` (draws x
points each) are not written; they are recomputed on first use from the
stored posterior and data - the forward model is cheap, and the predictive's
noise draws come from a recorded seed, so they are the same as at fit time.
A file carries a checksum of its arrays and records
(:mod:`bayes_ves.results.integrity`), verified by :func:`load_result`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_ves.curves.curve import ForceCurve
from bayes_ves.errors import BadValueError, ResultFileError
from bayes_ves.fileio import atomic_write
from bayes_ves.physics.indenters import Indenter, indenter_from_dict
from bayes_ves.priors.collection import Priors
from bayes_ves.priors.parameters import display
from bayes_ves.results.identify import flag_text
from bayes_ves.results.integrity import CHECKSUM_ATTR, datatree_checksum, verify
from bayes_ves.results.replay import force_model_of, log_likelihood, posterior_predictive
from bayes_ves.results.states import Amplitudes, PosteriorPath

__all__ = ["DERIVED_GROUPS", "FitResult", "force_model_of", "load_result", "method_lines", "posterior_median",
           "predict", "summary_json"]

def summary_json(summary: pd.DataFrame) -> str:
    """The summary table as JSON with full float precision (pandas' to_json rounds to decimals)."""
    return json.dumps(summary.to_dict(orient="split"))


_FLAG_WORDS = {"on_bound": "ON PRIOR BOUND", "not_identified": "NOT IDENTIFIED", "conditional": "CONDITIONAL ON"}


def _flag_words(flag: str) -> str:
    """The summary table's words for a flag (``conditional:radius`` -> ``CONDITIONAL ON radius``)."""
    status, _, on = flag.partition(":")
    return f"{_FLAG_WORDS[status]} {on.replace('+', ', ')}" if on else _FLAG_WORDS[status]

#: Groups recomputed on demand rather than written to the file.
DERIVED_GROUPS = ("log_likelihood", "posterior_predictive")


class FitResult:
    """Posterior of one force curve.

    Attributes
    ----------
    datatree : xarray.DataTree
        arviz data (see the module docstring).
    summary : pandas.DataFrame
        One row per parameter, SI units: mean, sd, median, q05, q95 (90 % equal-tailed
        interval), map, ess_bulk, ess_tail, r_hat, unit.
    diagnostics : dict
        Autocorrelation times, steps, burn-in, thinning, acceptance, timing.
    warnings : list of str
        Convergence and physics warnings.
    """

    def __init__(self, datatree, summary: pd.DataFrame, diagnostics: dict, warnings: list, *,
                 pending: dict | None = None, attrs: dict | None = None) -> None:
        #: the DataTree, or a callable building it on first use (a fit's: its arviz conversion, a tenth of a
        #: white-noise fit, is paid by the uses that read it - files, plots, LOO - not by every fit); ``attrs``
        #: are then its root attributes until it is built (the records ``settings`` and ``priors`` read)
        self._source = datatree
        self._early_attrs = attrs
        #: The file the result was read from or last written to (None: in memory only).
        self.path: Path | None = None
        self.summary = summary
        self.diagnostics = diagnostics
        self.warnings = warnings
        #: stored groups computed on first use of :attr:`datatree` or of a file write, by name: a callable
        #: returning the group's DataTree (the ``sample_stats`` of the deterministic path's grid and importance
        #: samplers, the full posterior's density at the draws: a fifth of a white-noise fit that most uses never
        #: read)
        self._pending = dict(pending or {})

    @property
    def _tree(self):
        if callable(self._source):
            tree = self._source()
            tree.attrs.update(self._early_attrs or {})
            self._source, self._early_attrs = tree, None
        return self._source

    def __getstate__(self) -> dict:
        self._complete()                   # a pickled result (a batch worker's) carries every stored group
        return self.__dict__

    def _complete(self):
        for group in list(self._pending):
            self._tree[group] = self._pending[group]()
            del self._pending[group]              # only once computed: an interrupted first use leaves it pending
        return self._tree

    @property
    def datatree(self):
        """The arviz DataTree, with the derived groups (computed on first use: ``log_likelihood`` always,
        ``posterior_predictive`` after loading) and the stored groups a fit defers (``sample_stats`` of the
        deterministic path's grid and importance samplers)."""
        self._complete()
        for group in DERIVED_GROUPS:
            if group not in self._tree.children:
                self._attach(group)
        return self._tree

    def _attach(self, group: str) -> None:
        if group == "log_likelihood":
            self._tree["log_likelihood"] = log_likelihood(self)
        else:
            self._tree["posterior_predictive"] = posterior_predictive(self)

    # -- accessors -------------------------------------------------------------
    @property
    def attrs(self) -> dict:
        """The DataTree's root attributes (the records as JSON: ``priors``, ``settings``, ...)."""
        return self._early_attrs if callable(self._source) and self._early_attrs is not None else self._tree.attrs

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
        post = self._tree["posterior"]
        if name not in post.data_vars:
            raise BadValueError(f"no parameter {name!r} in this result; it has {list(post.data_vars)}")
        return np.asarray(post[name].values, dtype=float).reshape(-1)

    def draws(self) -> dict[str, np.ndarray]:
        """Posterior draws of every parameter, as arrays of shape (chain, draw)."""
        post = self._tree["posterior"]
        return {k: np.asarray(post[k].values, dtype=float) for k in post.data_vars}

    @property
    def curve(self) -> ForceCurve:
        """The fitted force curve (as stored with the result)."""
        s = self.settings
        return ForceCurve(depth=np.asarray(self._tree["constant_data"]["depth"].values),
                          force=np.asarray(self._tree["observed_data"]["force"].values),
                          radius=s.get("curve_radius"), radius_sd=s.get("curve_radius_sd"),
                          indenter=self.indenter, source=s.get("source", ""),
                          steps=tuple(s.get("steps", ())), truth=s.get("truth"))

    def format_summary(self) -> str:
        """The summary table in display units (mN/m, N/m, nm, pN, µm)."""
        from bayes_ves._display import centre

        rows = []
        head = f"{'parameter':16s} {'unit':5s} {'mean':>10s} {'sd':>10s} {'median':>10s} {'5%':>10s} {'95%':>10s} " \
               f"{'MAP':>10s} {'ess_bulk':>9s} {'ess_tail':>9s} {'r_hat':>6s}"
        rows.append(head)
        rows.append("-" * len(head))
        flags = self.flags
        for name, r in self.summary.iterrows():
            unit, scale, _ = display(name)
            vals = [r["mean"], r["sd"], centre(r), r["q05"], r["q95"], r["map"]]
            rows.append(f"{name:16s} {unit:5s} " + " ".join(f"{v * scale:10.4g}" for v in vals)
                        + f" {r['ess_bulk']:9.0f} {r['ess_tail']:9.0f} {r['r_hat']:6.3f}"
                        + (f"  {_flag_words(flags[name])}" if name in flags else ""))
        d = self.diagnostics
        rows.extend(method_lines(d))
        lin = d.get("linear", {})
        if (Amplitudes.of(lin.get("method")) is Amplitudes.INTEGRATED
                and not PosteriorPath.of(d.get("method", {}).get("method")).deterministic):
            rows.append(f"{', '.join(lin['integrated_out'])} integrated out exactly and drawn afterwards "
                        f"(importance Pareto k {lin['pareto_k']:.2f}, ESS {lin['importance_ess']:.0f})")
        rows.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(rows)

    @property
    def flags(self) -> dict[str, str]:
        """Parameters the data do not determine: name -> "on_bound", "not_identified" or
        "conditional:<names>" (T0/K_A conditional on a contact offset or geometry the data do not
        determine, e.g. "conditional:radius"; :mod:`bayes_ves.results.identify`; noise-shape parameters only in
        ``diagnostics["identifiability"]``); empty when every parameter is determined."""
        ident = self.diagnostics.get("identifiability", {})
        return {k: flag_text(k, v) for k, v in ident.items() if v.get("warn", v["status"] != "ok")}

    def __repr__(self) -> str:
        """One line: the source, T0 and K_A (or E) with 90 % intervals, convergence and flags."""
        from bayes_ves._display import fit_repr

        return fit_repr(self)

    def _repr_html_(self) -> str:
        """The notebook view: flags, the summary table with units, warnings and a small fit figure."""
        from bayes_ves._display import fit_html

        return fit_html(self)

    # -- io --------------------------------------------------------------------
    def stored_tree(self):
        """The DataTree as written to a file: without the derived groups, with a checksum."""
        tree = self._complete()
        tree.attrs["summary"] = summary_json(self.summary)
        tree.attrs["diagnostics"] = json.dumps(self.diagnostics)
        tree.attrs["warnings"] = json.dumps(self.warnings)
        import xarray as xr

        core = xr.DataTree.from_dict({f"/{name}": child.to_dataset() for name, child in tree.children.items()
                                      if name not in DERIVED_GROUPS})
        core.attrs = {k: v for k, v in tree.attrs.items() if k != CHECKSUM_ATTR}
        core.attrs[CHECKSUM_ATTR] = datatree_checksum(core)
        return core

    def to_netcdf(self, path: str | Path) -> Path:
        """Write the result to ``path`` (netCDF via h5netcdf), atomically, with a checksum.

        The result is serialised in memory, written to a temporary file beside ``path`` and renamed
        onto it: a write that fails or is killed midway leaves the previous file (or none) in place,
        never part of one (a killed run may leave a hidden ``.<name>.*.tmp`` file, which batch runs
        remove).

        Parameters
        ----------
        path : str or Path
            The file to write, e.g. ``results/curve.nc`` (a name ending in another suffix is refused:
            :func:`load_result` reads .nc files); missing folders are created.  An existing
            folder is refused rather than given a file name bayes_ves would have to guess.

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        OutputError
            ``path`` is a folder, or the file cannot be written (no permission, a file in the way of
            a folder, no space left, a file-size limit), naming the file and the fix.
        """
        import errno

        from bayes_ves.errors import OutputError

        if not isinstance(path, str | Path):
            raise BadValueError(f"to_netcdf(path={path!r}): expected a file name (str or Path), e.g. 'curve.nc'")
        path = Path(path)
        if path.suffix.lower() != ".nc" and not path.is_dir():
            raise BadValueError(f"to_netcdf({str(path)!r}): a result file ends in .nc (load_result and the command "
                                f"line read .nc files): give e.g. {str(path.with_suffix('.nc'))!r}")
        if path.is_dir():
            stem = Path(str(self.settings.get("source") or "result").split("#")[0]).stem or "result"
            raise OutputError(f"{path} is a folder, not a file: to_netcdf needs the file to write, e.g. "
                              f"result.to_netcdf('{path / (stem + '.nc')}')")
        # serialised in memory first: HDF5 never holds the target file, so a write that fails midway
        # (disk full, a file-size limit) is a plain OSError from Python and leaves no partial file
        data = _netcdf_bytes(self.stored_tree())
        try:
            written = atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
            self.path = Path(written)
            return written
        except OutputError:
            raise
        except OSError as exc:
            code = exc.errno
            if isinstance(exc, FileExistsError | NotADirectoryError):
                reason = f"a file is in the way of its folder ({exc.filename})"
                fix = "move that file or choose another path"
            elif code in (errno.EACCES, errno.EPERM, errno.EROFS):
                reason, fix = (f"{exc.strerror or 'permission denied'} in {path.parent}",
                               "choose a folder you can write to")
            elif code == errno.EFBIG:
                reason, fix = "file too large (a file-size limit)", "raise the limit or choose another folder"
            elif code == errno.ENOSPC:
                reason, fix = "no space left on the device", "free space or choose another folder"
            else:
                reason, fix = exc.strerror or " ".join(str(exc).split())[:160], "check the path and choose another"
            raise OutputError(f"writing {path} failed: {reason}; no partial file is left: {fix} (CLI: another --out)") \
                from None


def _netcdf_bytes(tree) -> bytes:
    """A DataTree as netCDF (h5netcdf) bytes, written in memory.

    Inside a Dask distributed worker xarray would take a cluster-wide lock named after the
    in-memory buffer (which the scheduler cannot know); the write is local, so dask's
    synchronous scheduler is asked for during it.
    """
    import sys

    if "distributed" in sys.modules:
        import dask

        with dask.config.set(scheduler="synchronous"):
            return bytes(tree.to_netcdf(engine="h5netcdf"))
    return bytes(tree.to_netcdf(engine="h5netcdf"))


def load_result(path: str | Path) -> FitResult:
    """Read a result written by :meth:`FitResult.to_netcdf`."""
    import xarray as xr

    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path} does not exist")
    if path.is_dir():
        raise ResultFileError(f"{path} is a folder, not a result file: give the result files in it "
                              f"(e.g. {path}/*.nc)")
    if path.suffix.lower() != ".nc":
        from bayes_ves.curves.loading import is_curve_suffix

        if is_curve_suffix(path):
            raise ResultFileError(f"{path} is a curve, not a fit result (.nc): fit it first (bayes_ves.fit, CLI "
                                  "bayes-ves fit), then give its .nc")
    try:
        dt = xr.open_datatree(path, engine="h5netcdf")
        dt.load()
    except Exception as exc:  # h5py / xarray raise a variety of errors for foreign or damaged files
        raise ResultFileError(f"{path} is not a readable bayes_ves result file (damaged or foreign: "
                              f"{type(exc).__name__}: {exc})") from None
    finally:
        if "dt" in locals():
            dt.close()           # release the file (and xarray's cache entry for its name)
    if "summary" not in dt.attrs and "table" in dt.attrs and "comparison" in dt.attrs:
        raise ResultFileError(f"{path} is a pooled result (bayes_ves.pool, bayes-ves pool), not a fit result: read "
                              "it with bayes_ves.load_pool")
    for key in ("summary", "diagnostics", "settings", "priors"):
        if key not in dt.attrs:
            raise ResultFileError(f"{path} is not a bayes_ves fit result (no {key!r} attribute)")
    verify(dt, path)
    summary = pd.DataFrame(**json.loads(dt.attrs["summary"]))
    result = FitResult(datatree=dt, summary=summary, diagnostics=json.loads(dt.attrs["diagnostics"]),
                       warnings=json.loads(dt.attrs["warnings"]))
    result.path = path
    return result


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
    f, inside = force_model_of(result).force(depth, v, v["d0"])
    if not np.all(inside):
        raise BadValueError(f"{int(np.sum(~inside))} of {inside.size} posterior draws put depth {np.max(depth):.4g} m "
                            "beyond the model's domain; predict at smaller depths")
    f = f + v["baseline"][:, None]
    if "tilt" in v:
        f += v["tilt"][:, None] * depth[None, :]
    return f


def posterior_median(result: FitResult) -> dict[str, float]:
    """Posterior medians of the sampled parameters and the fixed values."""
    out = {k: float(np.median(a)) for k, a in result.draws().items()}
    for k, v in result.settings["fixed"].items():
        out.setdefault(k, float(v))
    out.setdefault("baseline", 0.0)
    return out


def method_lines(d: dict) -> list[str]:
    """The summary's lines on how the posterior was explored: the deterministic path with its error
    estimate, or the emcee run (and why emcee ran when the deterministic path was asked for)."""
    m = d.get("method") or {}
    path = PosteriorPath.of(m.get("method"))
    if path.deterministic:
        where = ", ".join(m.get("parameters", []))
        if path is PosteriorPath.GRID:
            g = m["grid"][-1]
            how = (f"deterministic posterior: grid over {where} ({g['cells']} cells of {g['step']:g} sd; halving the "
                   f"step moved the quantiles by {m['quantile_error_sd']:.3f} sd)")
        elif path is PosteriorPath.CONTACT_GRID:
            g = m["contact_grid"][-1]
            how = (f"deterministic posterior: grid over {where} (d0 on {g['d0_nodes']} nodes at and between the sample "
                   f"depths, {g['cells']} cells in all; halving both steps moved the quantiles by "
                   f"{m['quantile_error_sd']:.3f} sd)")
        elif path is PosteriorPath.NESTED_LAPLACE:
            nest = m.get("nested", {})
            logit = (m.get("coordinates") or {}).get("logit") or []
            how = (f"deterministic posterior: nested Laplace over {where} ({nest.get('parameter', '?')} on "
                   f"{nest.get('nodes', '?')} nodes; {m['n_proposals']} proposals"
                   + (f"; {', '.join(logit)} in the logit of its prior box" if logit else "") + ")")
        elif path is PosteriorPath.PROFILE_IMPORTANCE:
            prof = m.get("profile", {})
            drawn = m.get("n_proposals", sum(r["draws"] for r in prof.get("rounds", [])))
            how = (f"deterministic posterior: importance sampling over {where} (d0 from its profile on "
                   f"{prof.get('nodes', '?')} nodes; {drawn} proposals)")
        else:
            refits = int(m.get("importance_refits", 0))
            how = (f"deterministic posterior: importance sampling over {where} ({m['n_proposals']} proposals"
                   + (f"; the Laplace mixture refitted to the weights {refits} time{'s' * (refits > 1)}" if refits
                      else "") + ")")
        # the Monte Carlo error of the printed quantiles (the draws'; files before it: the weighted draws')
        drawn, mcse = m.get("draws_mcse_sd"), m.get("quantile_mcse_sd")
        err = (f"; Monte Carlo error of the draws' quantiles up to about {drawn['worst']:.2f} sd "
               f"({drawn['parameter']}'s {drawn['quantile']:.0%})" if drawn else
               f"; quantiles' Monte Carlo error <= {mcse['worst']:.2f} sd" if mcse else "")
        out = [f"{how}; {', '.join(m['integrated_out'])} integrated out exactly; Pareto k {m['pareto_k']:.2f}, "
               f"importance ESS {m['importance_ess']:.0f}{err}; {m['evaluations']} evaluations; "
               f"{d['wall_time_s']:.2f} s"]
        if m.get("tried"):                            # the paths that declined before this one, and why
            out.append(f"before it: {'; '.join(m['tried'])}")
        return out
    taus = [t for t in d["tau"].values() if t is not None]
    tau_text = (f"max autocorrelation time {max(taus):.1f} steps (N/tau = {d['n_steps'] / max(taus):.0f})"
                if taus else "autocorrelation time not estimated (chain too short)")
    out = [f"emcee: steps {d['n_steps']} x {d['n_walkers']} walkers, burn-in {d['burn']}, thin {d['thin']}; "
           f"{tau_text}; acceptance {d['acceptance']:.2f}; {d['wall_time_s']:.1f} s"]
    if m.get("fallback"):
        out.append(f"emcee ran because the deterministic path did not apply: {m['fallback']}")
    return out
