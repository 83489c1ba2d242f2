"""Plots.  Each function takes an optional matplotlib ``ax`` (or ``fig``) and returns it.

matplotlib is imported inside the functions so that importing bayes_ves
stays cheap and works without a display.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.priors.parameters import PARAMETERS, display
from bayes_ves.results.states import PosteriorPath

__all__ = ["plot_corner", "plot_fit", "plot_forest", "plot_group_difference", "plot_map", "plot_outline", "plot_trace"]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def plot_outline(shape, *, ax=None, index=None, mirror: bool = True, indenter: bool = True,
                 unit: float = 1e-6, **line_kw):
    """Draw the vesicle outline of a :class:`~bayes_ves.physics.solver.Shape`.

    Parameters
    ----------
    shape : Shape
        From :func:`bayes_ves.solve_shape`.
    ax : matplotlib Axes, optional
    index : int, optional
        Which depth, when ``shape`` holds several.
    mirror : bool
        Draw both halves (r < 0 mirrored).
    indenter : bool
        Draw the indenter's profile above the contact.
    unit : float
        Length unit of the axes [m] (default µm).
    **line_kw
        Passed to ``ax.plot`` for the outline.

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = _axes(ax)
    r, z = shape.contour(600, index=index)
    r, z = r / unit, z / unit
    if mirror:
        r = np.concatenate([-r[::-1], r])
        z = np.concatenate([z[::-1], z])
    line_kw.setdefault("lw", 1.5)
    ax.plot(r, z, **line_kw)
    if indenter:
        sel = () if index is None else index
        h = float(shape.tip_height[sel])
        R0 = float(shape.R_0[sel])
        rmax = min(R0 * 0.6, shape.indenter.max_profile_radius())
        rr = np.linspace(-rmax, rmax, 401)
        zz = shape.indenter.profile_height(np.abs(rr))
        keep = zz <= 0.4 * R0                     # draw only the tip's end
        ax.plot(rr[keep] / unit, (h + zz[keep]) / unit, color="0.4", lw=1.0, ls="--")
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("r [µm]" if unit == 1e-6 else "r")
    ax.set_ylabel("z [µm]" if unit == 1e-6 else "z")
    return ax


def _figure(fig, **kw):
    if fig is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(**kw)
    elif not hasattr(fig, "add_gridspec"):
        raise BadValueError(f"fig={type(fig).__name__}: expected a matplotlib Figure (an Axes' is ax.figure), or "
                            "None for a new one")
    return fig


#: Keys of a simulated curve's ``truth`` that are not posterior parameters (bayes_ves.curves.simulate).
_TRUTH_KEYS = ("ar1_rho", "waves_rms", "drift", "peak_force")


def _band(band) -> float:
    if isinstance(band, bool) or not isinstance(band, int | float | np.integer | np.floating) or not 0 < band < 1:
        raise BadValueError(f"band={band!r}: expected the central probability of the bands, between 0 and 1 "
                            "(0.9 for 90 %)")
    return float(band)


def _count(n, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise BadValueError(f"{name}={n!r}: expected a whole number >= 1 (e.g. 300)")
    return int(n)


def _closest(name, available) -> str | None:
    """The name among ``available`` that ``name`` most likely misspells (difflib's), or None."""
    import difflib

    close = difflib.get_close_matches(str(name), list(available), n=1)
    return close[0] if close else None


def _names(names, available, what: str) -> list[str]:
    """``names`` (a list, or one name) checked against ``available``."""
    names = [names] if isinstance(names, str) else list(names)
    for n in names:
        if n not in available:
            close = _closest(n, available)
            raise BadValueError(f"{what} {n!r} is not a parameter of this result"
                                + (f" - did you mean {close!r}?" if close else "")
                                + f"; it has {', '.join(available)}")
    return names


def plot_fit(result, *, fig=None, band: float = 0.9, n_draws: int = 300, inset: bool = True):
    """Data with the posterior-predictive median and band, residuals below (the paper's Fig. 4).

    Two bands: the model's uncertainty (dark) and the posterior predictive
    including noise (light), both ``band`` central intervals.  The inset shows
    the vesicle outline at the deepest point for the posterior medians.  For
    Gaussian-process noise the residual panel also shows the inferred correlated
    noise (the process' conditional mean at the posterior medians).

    Parameters
    ----------
    result : FitResult
    fig : matplotlib Figure, optional
    band : float
        Central probability of the bands.
    n_draws : int
        Posterior draws used for the model band.
    inset : bool
        Draw the outline inset.

    Returns
    -------
    fig : matplotlib Figure
    """
    from bayes_ves.results.replay import force_model_of, posterior_of
    from bayes_ves.results.result import posterior_median, predict

    band, n_draws = _band(band), _count(n_draws, "n_draws")
    fig = _figure(fig, figsize=(7.5, 6.0))
    gs = fig.add_gridspec(2, 1, height_ratios=(3, 1), hspace=0.05)
    ax = fig.add_subplot(gs[0])
    axr = fig.add_subplot(gs[1], sharex=ax)
    curve = result.curve
    d_um = curve.depth * 1e6
    f_nn = curve.force * 1e9
    mean = predict(result, n_draws=n_draws)
    lo_q, hi_q = 0.5 - band / 2, 0.5 + band / 2
    med = np.median(mean, axis=0)
    mlo, mhi = np.quantile(mean, [lo_q, hi_q], axis=0)
    pp = result.datatree["posterior_predictive"]["force"].values.reshape(-1, curve.n_points)
    plo, phi = np.quantile(pp, [lo_q, hi_q], axis=0)
    ax.plot(d_um, f_nn, ".", ms=2, color="0.55", label="data", zorder=1)
    ax.fill_between(d_um, plo * 1e9, phi * 1e9, color="C0", alpha=0.18, lw=0,
                    label=f"{band:.0%} posterior predictive", zorder=2)
    ax.fill_between(d_um, mlo * 1e9, mhi * 1e9, color="C0", alpha=0.5, lw=0, label=f"{band:.0%} model", zorder=3)
    ax.plot(d_um, med * 1e9, color="C0", lw=1.4, label="posterior median", zorder=4)
    ax.set_ylabel("force [nN]")
    ax.legend(loc="lower right", fontsize=8, frameon=False)
    ax.set_title(_title(result.summary), fontsize=10)
    ax.tick_params(labelbottom=False)
    resid = curve.force - med
    axr.plot(d_um, resid * 1e12, ".", ms=2, color="0.55")
    axr.fill_between(d_um, (plo - med) * 1e12, (phi - med) * 1e12, color="C0", alpha=0.18, lw=0)
    axr.axhline(0, color="C0", lw=1)
    noise = posterior_of(result).noise_model
    if hasattr(noise, "conditional_mean"):
        v = {k: np.array([x]) for k, x in posterior_median(result).items()}
        waves = noise.conditional_mean(resid, v)
        o = np.argsort(curve.depth, kind="stable")
        axr.plot(d_um[o], waves[o] * 1e12, color="C3", lw=1.0, label="correlated noise (GP mean)")
        axr.legend(loc="lower right", fontsize=7, frameon=False)
    axr.set_xlabel("tip displacement from the contact estimate [µm]")
    axr.set_ylabel("residual [pN]")
    if inset:
        v = posterior_median(result)
        deepest = float(np.max(curve.depth) - v["d0"])
        if deepest > 0:
            shape = force_model_of(result).deepest_shape(deepest, v)
            if shape is not None:
                ins = ax.inset_axes([0.1, 0.42, 0.3, 0.5])     # upper left, clear of the y labels: above a convex curve
                plot_outline(shape, ax=ins, color="C3", lw=1.2)
                ins.set_xlabel("")
                ins.set_ylabel("")
                ins.tick_params(labelsize=6)
                ins.set_title(f"δ = {deepest * 1e6:.2f} µm, ε = {float(shape.area_strain):.2%}", fontsize=7)
    return fig


def _display(name):
    _, scale, label = display(name)
    return label, scale


def _title(summary) -> str:
    """Mean ± sd of the force model's amplitudes in display units."""
    from bayes_ves.models import FORCE_MODELS

    parts = []
    for name in dict.fromkeys(a for m in FORCE_MODELS.values() for a in m.amplitudes):
        if name in summary.index:
            p = PARAMETERS[name]
            r = summary.loc[name]
            parts.append(f"{p.label} = {r['mean'] * p.display_scale:.3g} ± {r['sd'] * p.display_scale:.2g} "
                         f"{p.display_unit}")
    return ",  ".join(parts)


def plot_corner(result, *, truths: dict | None = None, fig=None, names=None):
    """Corner plot of the posterior in display units (mN/m, N/m, nm, pN).

    Parameters
    ----------
    result : FitResult
    truths : dict, optional
        True values in SI units (e.g. a simulated curve's ``truth``).
    fig : matplotlib Figure, optional
    names : list of str, optional
        Parameters to show (default: all sampled).

    Returns
    -------
    fig : matplotlib Figure
    """
    import corner

    draws = result.draws()
    names = list(draws) if names is None else _names(names, draws, "names:")
    if truths:
        # a simulated curve's truth holds more than the posterior (ar1_rho, waves_rms, ...): only a key that is no
        # name of either and looks like one of the result's parameters is a typo
        for k in truths:
            close = _closest(k, draws)
            if k not in draws and k not in PARAMETERS and k not in _TRUTH_KEYS and close:
                raise BadValueError(f"truths key {k!r} is not a parameter of this result - did you mean {close!r}?")
    cols, labels, tv = [], [], []
    for n in names:
        label, scale = _display(n)
        x = draws[n].reshape(-1) * scale
        t = None if not truths or n not in truths or truths[n] is None else truths[n] * scale
        if _spans_decades(x):
            # a positive parameter spread over decades (the Gaussian process's amplitude near zero, its length
            # free on a clean curve): in log10, where its histogram and contours show something
            x, label = np.log10(x), f"log$_{{10}}$ {label}"
            t = None if t is None or t <= 0 else math.log10(t)
        cols.append(x)
        labels.append(label)
        tv.append(t)
    data = np.column_stack(cols)
    # corner logs "Too few points to create valid contours" to the root logger for a pair whose draws pile into
    # a few histogram cells (a parameter near its prior's bound): it draws the points instead, and the
    # message reached the terminal of every fit on the command line
    quiet = _DropMessage("Too few points to create valid contours")
    logging.getLogger().addFilter(quiet)
    try:
        # one parameter: corner draws its truth on an array of axes it did not make (a TypeError); drawn here
        one = data.shape[1] == 1
        fig = corner.corner(data, labels=labels, truths=tv if any(t is not None for t in tv) and not one else None,
                            quantiles=[0.05, 0.5, 0.95], show_titles=True, title_fmt=".3g",
                            title_kwargs={"fontsize": 9}, label_kwargs={"fontsize": 9}, fig=fig)
        if one and tv[0] is not None:
            fig.axes[0].axvline(tv[0], color="#4682b4")
    finally:
        logging.getLogger().removeFilter(quiet)
    return fig


class _DropMessage(logging.Filter):
    """Drops the log records whose message starts with ``text``."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.text = text

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.text)


#: A positive parameter whose draws' 95 % / 5 % quantiles differ by more than this factor is shown in log10 on
#: the corner plot.
LOG_AXIS_RATIO = 30.0


def _spans_decades(x: np.ndarray) -> bool:
    if x.size == 0 or not np.all(x > 0):
        return False
    lo, hi = np.quantile(x, [0.05, 0.95])
    return bool(hi > LOG_AXIS_RATIO * lo)


def plot_trace(result, *, fig=None):
    """Traces of the stored (thinned) draws of every walker, per parameter.

    Returns
    -------
    fig : matplotlib Figure
    """
    draws = result.draws()
    fig = _figure(fig, figsize=(7.5, 1.5 * len(draws) + 0.5))
    axes = fig.subplots(len(draws), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (name, a) in zip(axes, draws.items(), strict=True):
        label, scale = _display(name)
        ax.plot(a.T * scale, lw=0.4, alpha=0.5)
        ax.set_ylabel(label, fontsize=8)
    d = result.diagnostics
    if PosteriorPath.of(d.get("method", {}).get("method", "emcee")).deterministic:
        axes[-1].set_xlabel("stored draw (independent draws of the deterministic path, in 4 blocks)")
    else:
        axes[-1].set_xlabel(f"stored draw (every {max(1, (d['n_steps'] - d['burn']) // a.shape[1])} steps "
                            f"after a burn-in of {d['burn']})")
    return fig


def plot_forest(pooled, *, parameter: str = "K_A", ax=None):
    """Per-vesicle estimates, own (open) and shrunken (filled), with the group posteriors.

    Parameters
    ----------
    pooled : PoolResult
    parameter : {"K_A", "T0"}
    ax : matplotlib Axes, optional

    Returns
    -------
    ax : matplotlib Axes
    """
    if parameter not in ("K_A", "T0"):
        raise BadValueError(f"parameter={parameter!r}: expected 'K_A' or 'T0'")
    ax = _axes(ax)
    v = pooled.vesicles
    unit, scale, _ = display(parameter)
    y = 0
    ticks, labels = [], []
    for gi, g in enumerate(pooled.groups):
        color = f"C{gi}"
        rows = v[v["group"] == g]
        for name, r in rows.iterrows():
            ax.errorbar(r[f"{parameter}_own"] * scale, y + 0.15,
                        xerr=[[(r[f"{parameter}_own"] - r[f"{parameter}_own_q05"]) * scale],
                              [(r[f"{parameter}_own_q95"] - r[f"{parameter}_own"]) * scale]],
                        fmt="o", mfc="white", color=color, ms=4, lw=0.8)
            ax.errorbar(r[f"{parameter}_pooled"] * scale, y - 0.15,
                        xerr=[[(r[f"{parameter}_pooled"] - r[f"{parameter}_pooled_q05"]) * scale],
                              [(r[f"{parameter}_pooled_q95"] - r[f"{parameter}_pooled"]) * scale]],
                        fmt="o", color=color, ms=4, lw=1.2)
            ticks.append(y)
            labels.append(str(name)[-18:])
            y += 1
        t = pooled.table.loc[g]
        med = t[f"{parameter}_median"]
        ax.errorbar(med * scale, y, xerr=[[(med - t[f"{parameter}_q05"]) * scale],
                                          [(t[f"{parameter}_q95"] - med) * scale]], fmt="D", color=color, ms=7, lw=2)
        ticks.append(y)
        labels.append(f"{g}: population median")
        y += 1.5
    ax.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())     # crowded minor labels on a narrow log range
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel(f"{PARAMETERS[parameter].label} [{unit}]  (open: own fit, filled: shrunken; bars: 90 %)")
    return ax


def plot_group_difference(pooled, *, parameter: str = "K_A", ax=None):
    """Posterior density of the difference of group means (log10), with P(> 0).

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = _axes(ax)
    post = pooled.datatree["posterior"]
    names = [n for n in post.data_vars if n.startswith(f"diff_log10_{parameter}__")]
    if not names:
        raise BadValueError("the pooled result has a single group: there is no difference to plot")
    for k, n in enumerate(names):
        d = np.asarray(post[n].values).reshape(-1)
        label = n.split("__", 1)[1].replace("_minus_", " - ")
        ax.hist(d, bins=60, density=True, histtype="stepfilled", alpha=0.4, color=f"C{k + 1}",
                label=f"{label}: P(> 0) = {np.mean(d > 0):.3f}")
        lo, hi = np.quantile(d, [0.05, 0.95])
        ax.axvspan(lo, hi, color=f"C{k + 1}", alpha=0.08)
    ax.axvline(0, color="0.3", lw=1)
    ax.set_xlabel(f"difference of group means of log10 {PARAMETERS[parameter].label} [dex] (shaded: 90 %)")
    ax.set_ylabel("posterior density")
    ax.legend(fontsize=8)
    return ax


def plot_map(rows: list[dict], *, parameter: str = "K_A", ax=None):
    """A force map's fitted parameter (an amplitude: T0, K_A or E) at each curve's position (squares), in µm.

    Returns
    -------
    ax : matplotlib Axes
    """
    rows = list(rows)
    if not all(isinstance(r, dict) for r in rows):
        raise BadValueError("plot_map takes the rows of a batch's manifest (dicts: bayes_ves.batch.read_manifest or "
                            f"fit_many's), got {', '.join(sorted({type(r).__name__ for r in rows}))}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 4.2))
    pts = [(float(r["position_x"]), float(r["position_y"]), float(r[f"{parameter}_mean"])) for r in rows
           if str(r.get("status", "")).startswith("done") and r.get("position_x") not in ("", None)
           and str(r.get(f"{parameter}_mean", "")).strip() not in ("", "nan")]
    if not pts:
        raise BadValueError(f"no fitted curves with positions and a value of {parameter}: not a force map, or "
                            f"{parameter} is not a parameter of these fits")
    x, y, v = (np.array(c) for c in zip(*pts, strict=True))
    _, scale, label = display(parameter)
    sc = ax.scatter(x * 1e6, y * 1e6, c=v * scale, marker="s", s=400, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label=label)
    ax.set(xlabel="x [µm]", ylabel="y [µm]", aspect="equal")
    return ax
