"""HTML displays of results: the notebook views of :class:`~bayes_ves.FitResult` and
:class:`~bayes_ves.population.pooling.PoolResult` (``_repr_html_``, a short ``__repr__``), and the pieces the study
report (:mod:`bayes_ves.report`) assembles from them.

* **flags by severity** (:func:`curve_flags`): what a reader must know about a fit before trusting its
  numbers, worst first - ``fail`` (no result), ``bad`` (not converged; T0/K_A on a prior bound or not
  identified: the interval is the prior's), ``warn`` (conditional on an undetermined parameter,
  another parameter flagged, structured residuals), ``note`` (other warnings), ``ok``;
* **tables** in display units (mN/m, N/m, nm, pN: :data:`bayes_ves.PARAMETERS`), 90 % intervals;
* **figures** as inline PNGs (``data:`` URIs): a document that needs no other file and no network.

Everything here reads stored results only (nothing is refitted) and draws with matplotlib's Agg
backend, at a small resolution, closing or reusing its figures.
"""

from __future__ import annotations

import base64
import html
import io
import math
import re
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

__all__ = [
    "CSS",
    "SEVERITIES",
    "Flag",
    "amplitudes_of",
    "curve_flags",
    "esc",
    "figure_png",
    "fit_figure",
    "fit_html",
    "fit_repr",
    "fit_summary_table",
    "flag_chips",
    "img_tag",
    "interval_text",
    "name_html",
    "pool_figure",
    "pool_html",
    "pool_repr",
    "pool_tables",
    "warnings_html",
    "worst",
]

#: Severities of a flag, mildest first.
SEVERITIES = ("ok", "note", "warn", "bad", "fail")

#: Severity -> what it means, for legends.
SEVERITY_TEXT = {
    "ok": "converged, every parameter determined, no warning",
    "note": "a warning worth reading; the numbers stand",
    "warn": "read before use: conditional on an undetermined parameter, a nuisance parameter flagged, or "
            "structured residuals",
    "bad": "not a measurement: not converged, or T0/K_A on a prior bound or not identified (the interval is "
           "the prior's)",
    "fail": "no result: the fit failed or its file is missing",
}

#: Styles shared by the notebook views and the report (class names prefixed ``bv-``).
CSS = """
.bv-table{border-collapse:collapse;font-size:13px;margin:4px 0 8px 0}
.bv-table th,.bv-table td{padding:3px 8px;border-bottom:1px solid #e2e2e2;text-align:right;white-space:nowrap}
.bv-table th{background:#f4f5f7;font-weight:600;border-bottom:1px solid #c8c8c8}
.bv-table td.l,.bv-table th.l{text-align:left}
.bv-table tr.bv-flagged td{background:#fff8ec}
.bv-flag{display:inline-block;padding:1px 7px;margin:1px 2px;border-radius:9px;font-size:12px;
  border:1px solid;white-space:nowrap;line-height:1.5}
.bv-ok{background:#e4f4e7;color:#1d5e25;border-color:#9fd3a8}
.bv-note{background:#e8eef8;color:#2b4a7c;border-color:#b3c6e6}
.bv-warn{background:#fff3cd;color:#6f5000;border-color:#f0d27a}
.bv-bad{background:#fde4d9;color:#9a2b00;border-color:#f2a98a}
.bv-fail{background:#f7d2d2;color:#7d0000;border-color:#e08c8c;font-weight:600}
.bv-warnings{margin:4px 0;padding-left:20px;font-size:13px}
.bv-warnings li{margin:2px 0}
.bv-muted{color:#666;font-size:12px}
.bv-strong{font-weight:700;color:#0b3d91}
"""

_DIGITS = 4


class Flag(NamedTuple):
    """One flag of a fit: ``severity`` (one of :data:`SEVERITIES`), a short ``label`` and the ``detail``
    in words (the warning it stands for)."""

    severity: str
    label: str
    detail: str = ""


def esc(text) -> str:
    """``text`` escaped for HTML (quotes too: safe inside attributes)."""
    return html.escape(str(text), quote=True)


def name_html(name: str) -> str:
    """A parameter's name for HTML: T<sub>0</sub>, K<sub>A</sub>, d<sub>0</sub>, σ; others as they are."""
    special = {"T0": "T<sub>0</sub>", "K_A": "K<sub>A</sub>", "d0": "d<sub>0</sub>", "sigma": "σ", "E": "E"}
    return special.get(name, esc(name))


def _display(name: str) -> tuple[str, float]:
    """(display unit, scale from SI) of a parameter; unknown names are shown as they are."""
    from bayes_ves.priors.parameters import PARAMETERS

    p = PARAMETERS.get(name)
    return (p.display_unit, p.display_scale) if p is not None else ("", 1.0)


def _num(value, digits: int = _DIGITS) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def _whole(value) -> str:
    """A count (an effective sample size) as a whole number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return f"{v:.0f}" if math.isfinite(v) else "–"


def centre(row) -> float:
    """A summary row's point value: its median (inside its 90 % interval however long a tail is), the mean for a
    result written before the summary had a median."""
    med = row.get("median") if hasattr(row, "get") else None
    try:
        return float(med) if med is not None and math.isfinite(float(med)) else float(row["mean"])
    except (TypeError, ValueError):
        return float(row["mean"])


def interval_text(mean, q05, q95, scale: float = 1.0, digits: int = 3) -> str:
    """``centre [q05, q95]`` scaled to display units, e.g. ``0.601 [0.566, 0.637]`` (callers give the median:
    :func:`centre`)."""
    try:
        m, lo, hi = (float(x) * scale for x in (mean, q05, q95))
    except (TypeError, ValueError):
        return "–"
    return f"{_num(m, digits)} [{_num(lo, digits)}, {_num(hi, digits)}]"


def amplitudes_of(names: Iterable[str]) -> list[str]:
    """The force models' amplitudes (T0, K_A; or E) among ``names``, in the registry's order."""
    from bayes_ves.models import FORCE_MODELS

    names = set(names)
    return [a for a in dict.fromkeys(a for m in FORCE_MODELS.values() for a in m.amplitudes) if a in names]


# -- flags -----------------------------------------------------------------------------------------
_CONVERGENCE = re.compile(r"^(not converged|r_hat of |effective sample size of )")
#: The per-parameter lines of a convergence failure (shown folded: the first line says it).
CONVERGENCE_DETAIL = re.compile(r"^(r_hat of |effective sample size of )")
_STRUCTURED = re.compile(r"\b(residuals|innovations) are structured\b")
#: The warning that a pre-stress lies above the lysis tension (bayes_ves.inference.posterior.LYSIS_TENSION): no
#: vesicle's measurement.
_LYSIS_TENSION = re.compile(r"^T0's 90 % interval .* lies above the tension at which lipid bilayers lyse")


def curve_flags(result=None, *, status: str = "done", error: str = "") -> list[Flag]:
    """The flags of one curve, worst first.

    Parameters
    ----------
    result : FitResult, optional
        The stored result (None: there is none).
    status : str
        The manifest's status ("done", "done (up to date)", "failed: ...").
    error : str
        The manifest's error of a failed fit.

    Returns
    -------
    list of Flag
        At least one: ``Flag("ok", "ok")`` when nothing is wrong.
    """
    if str(status).startswith("failed"):
        return [Flag("fail", "fit failed", error or str(status))]
    if result is None:
        return [Flag("fail", "result file missing", "the manifest lists the curve as fitted but its result file "
                                                    "is not in the folder: refit it (the same command resumes)")]
    d = result.diagnostics
    flags: list[Flag] = []
    covered: set[str] = set()
    if not d.get("converged", True):
        why = d.get("failed") or next((w for w in result.warnings if w.startswith("not converged")), "")
        flags.append(Flag("bad", "not converged", str(why)))
        covered |= {w for w in result.warnings if _CONVERGENCE.match(w)}
    amplitudes = set(amplitudes_of(result.summary.index))
    ident = d.get("identifiability", {})
    for name, flag in result.flags.items():
        kind, _, on = flag.partition(":")
        message = ident.get(name, {}).get("message", "")
        covered.add(message)
        if kind == "conditional":
            flags.append(Flag("warn", f"{name} conditional on {on.replace('+', ', ')}", message))
        else:
            words = "on prior bound" if kind == "on_bound" else "not identified"
            flags.append(Flag("bad" if name in amplitudes else "warn", f"{name} {words}", message))
    lysis = [w for w in result.warnings if _LYSIS_TENSION.match(w)]
    if lysis:
        flags.append(Flag("bad", "T0 above lysis tension", lysis[0]))
        covered |= set(lysis)
    checks = d.get("checks") or {}
    if checks.get("structured"):
        said = [w for w in result.warnings if _STRUCTURED.search(w)]
        flags.append(Flag("warn", "structured residuals", said[0] if said else "the residuals are structured"))
        covered |= set(said)
    rest = [w for w in result.warnings if w not in covered]
    if rest:
        flags.append(Flag("note", f"{len(rest)} warning{'s' if len(rest) > 1 else ''}", " | ".join(rest)))
    if not flags:
        return [Flag("ok", "ok", SEVERITY_TEXT["ok"])]
    return sorted(flags, key=lambda f: -SEVERITIES.index(f.severity))


def warnings_html(warnings: list[str]) -> str:
    """The warnings as a list, the per-parameter convergence lines folded under one line."""
    main = [w for w in warnings if not CONVERGENCE_DETAIL.match(w)]
    detail = [w for w in warnings if CONVERGENCE_DETAIL.match(w)]
    items = "".join(f"<li>{esc(w)}</li>" for w in main)
    if detail:
        items += (f"<li><details><summary>{len(detail)} per-parameter convergence diagnostic"
                  f"{'s' if len(detail) > 1 else ''}</summary>" + "<br>".join(esc(w) for w in detail)
                  + "</details></li>")
    return f'<ul class="bv-warnings">{items}</ul>'


def worst(flags: Iterable[Flag]) -> str:
    """The worst severity among ``flags`` ("ok" for none)."""
    return max((f.severity for f in flags), key=SEVERITIES.index, default="ok")


def flag_chips(flags: Iterable[Flag]) -> str:
    """The flags as coloured chips (``<span class="bv-flag bv-bad" title="...">``)."""
    return "".join(f'<span class="bv-flag bv-{f.severity}" data-severity="{f.severity}" title="{esc(f.detail)}">'
                   f"{esc(f.label)}</span>" for f in flags)


# -- figures ---------------------------------------------------------------------------------------
def figure_png(fig, dpi: float = 72, colors: int = 64) -> bytes:
    """A matplotlib figure as PNG bytes: drawn with Agg, reduced to a palette of ``colors`` colours (a
    plot has few; the file is a third of a full-colour PNG's size and its encoding quicker)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas
    if not isinstance(canvas, FigureCanvasAgg):
        if type(canvas).__name__ != "FigureCanvasBase":        # a pyplot figure of another backend: as it is
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi)
            return buf.getvalue()
        canvas = FigureCanvasAgg(fig)                             # a Figure made outside pyplot
    from PIL import Image

    fig.set_dpi(dpi)
    canvas.draw()
    image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    buf = io.BytesIO()
    image.convert("RGB").quantize(colors=colors, method=Image.Quantize.FASTOCTREE).save(buf, format="PNG")
    return buf.getvalue()


def img_tag(png: bytes, alt: str, *, cls: str = "", width: int | None = None) -> str:
    """An ``<img>`` holding ``png`` inline (a ``data:image/png;base64`` URI)."""
    data = base64.b64encode(png).decode("ascii")
    return (f'<img src="data:image/png;base64,{data}" alt="{esc(alt)}"' + (f' class="{cls}"' if cls else "")
            + (f' width="{width}"' if width else "") + ">")


def _new_figure(figsize):
    """A figure outside pyplot (drawn with Agg when saved): no GUI window, nothing to close."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def fit_figure(result, *, fig=None, dpi: float = 72, n_draws: int = 100) -> bytes:
    """The data-and-fit plot with its residuals (:func:`bayes_ves.plots.plot_fit`, without the outline
    inset) of a stored result, as PNG bytes.

    Parameters
    ----------
    result : FitResult
    fig : matplotlib Figure, optional
        Drawn into and cleared afterwards (reuse one figure for many results); default a new one.
    dpi : float
        Resolution [dots per inch] of the 7 x 5.4 inch figure.
    n_draws : int
        Posterior draws for the model band.

    Returns
    -------
    bytes
        PNG.
    """
    import warnings

    from bayes_ves import plots
    from bayes_ves.results.result import FitResult

    # drawn from a copy without the recomputed groups (pointwise log-likelihood, predictive): they are
    # attached to the copy and freed with it, so that a report of many results stays small in memory
    copy = FitResult(result.stored_tree(), result.summary, result.diagnostics, result.warnings)
    own = fig is None
    fig = _new_figure((7.0, 5.4)) if own else fig
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plots.plot_fit(copy, fig=fig, n_draws=n_draws, inset=False)
            source = Path(str(result.settings.get("source", "")).split("#")[0]).name
            if source:
                fig.suptitle(source, fontsize=8, color="0.35", x=0.01, ha="left", y=0.995)
            fig.subplots_adjust(left=0.11, right=0.98, top=0.92, bottom=0.1)
            return figure_png(fig, dpi)
    finally:
        fig.clf()


def pool_figure(pooled, kind: str, parameter: str, *, fig=None, dpi: float = 72) -> bytes:
    """A pooled result's forest plot (``kind="forest"``) or group difference (``"difference"``) of
    ``parameter`` ("T0" or "K_A"), as PNG bytes (:func:`bayes_ves.plots.plot_forest`,
    :func:`bayes_ves.plots.plot_group_difference`)."""
    import warnings

    from bayes_ves import plots

    n = len(pooled.vesicles) + 1.5 * len(pooled.groups)
    size = (7.0, 0.3 * n + 1.6) if kind == "forest" else (6.5, 3.6)
    own = fig is None
    fig = _new_figure(size) if own else fig
    fig.set_size_inches(*size)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ax = fig.add_subplot()
            if kind == "forest":
                plots.plot_forest(pooled, parameter=parameter, ax=ax)
            else:
                plots.plot_group_difference(pooled, parameter=parameter, ax=ax)
            fig.tight_layout()
            return figure_png(fig, dpi)
    finally:
        fig.clf()


# -- one fit ---------------------------------------------------------------------------------------
def fit_summary_table(result) -> str:
    """The summary table in display units: mean, sd, 90 % interval, MAP, ESS, R-hat and the flag of
    every parameter (flagged rows shaded)."""
    flags = result.flags
    rows = []
    for name, r in result.summary.iterrows():
        unit, scale = _display(name)
        flag = flags.get(name, "")
        if flag:
            kind, _, on = flag.partition(":")
            text = {"on_bound": "on prior bound", "not_identified": "not identified"}.get(
                kind, f"conditional on {on.replace('+', ', ')}")
            sev = "warn" if kind == "conditional" or name not in amplitudes_of([name]) else "bad"
            chip = f'<span class="bv-flag bv-{sev}">{esc(text)}</span>'
        else:
            chip = ""
        rows.append(f'<tr{" class=bv-flagged" if flag else ""}><td class="l">{name_html(name)}</td>'
                    f'<td class="l">{esc(unit)}</td>'
                    + "".join(f"<td>{_num(v * scale)}</td>" for v in (r["mean"], r["sd"], centre(r), r["q05"],
                                                                        r["q95"], r["map"]))
                    + f"<td>{_whole(r['ess_bulk'])}</td><td>{_num(r['r_hat'], 4)}</td>"
                    f'<td class="l">{chip}</td></tr>')
    head = ("<tr><th class=l>parameter</th><th class=l>unit</th><th>mean</th><th>sd</th><th>median</th><th>5 %</th>"
            "<th>95 %</th><th>MAP</th><th>ESS bulk</th><th>R-hat</th><th class=l>flag</th></tr>")
    return f'<table class="bv-table bv-summary"><thead>{head}</thead><tbody>{"".join(rows)}</tbody></table>'


def _method_lines(result) -> list[str]:
    """The summary's lines on how the posterior was computed (none where the diagnostics lack them)."""
    try:
        from bayes_ves.results.result import method_lines

        return method_lines(result.diagnostics)
    except (ImportError, KeyError, TypeError, ValueError, ZeroDivisionError):
        return []


def _describe_fit(result) -> str:
    s = result.settings
    model, noise = s.get("model", "tension"), s.get("noise", "gaussian")
    ind = s.get("indenter") or {}
    kind = ind.get("kind", "")
    if kind == "Cone":
        tip = f"cone {ind.get('half_angle_deg', 18):g}°"
    elif kind == "Sphere":
        tip = f"sphere R = {float(ind.get('radius', 0)) * 1e6:.3g}\u00a0µm"
    else:
        tip = kind.lower() or "indenter ?"
    radius = s.get("fixed", {}).get("radius")
    rad = (f"R<sub>v</sub> = {float(radius) * 1e6:.4g}\u00a0µm" if radius is not None
           else "R<sub>v</sub> sampled" if "radius" in result.summary.index else "")
    return ", ".join(x for x in (f"{esc(model)} model", f"{esc(noise)} noise", tip, rad) if x)


def fit_html(result, *, figure: bool = True) -> str:
    """A FitResult as HTML (its ``_repr_html_``): flags, the summary table with units and flags, how
    the posterior was computed, the warnings in words, and a small data-and-fit figure."""
    source = str(result.settings.get("source", "")) or "in-memory curve"
    flags = curve_flags(result)
    parts = [f"<style>{CSS}</style>", '<div class="bv-result">',
             f'<div><b>FitResult</b> of <code>{esc(source)}</code> '
             f'<span class="bv-muted">({_describe_fit(result)})</span></div>',
             f"<div>{flag_chips(flags)}</div>", fit_summary_table(result)]
    parts += [f'<div class="bv-muted">{esc(line)}</div>' for line in _method_lines(result)]
    if result.warnings:
        parts.append(warnings_html(result.warnings))
    if figure:
        try:
            parts.append(img_tag(fit_figure(result, dpi=72), "data, fit and residuals", width=460))
        except Exception as exc:  # a display never raises: say why the figure is missing
            parts.append(f'<div class="bv-muted">(no figure: {esc(type(exc).__name__)}: {esc(exc)})</div>')
    parts.append("</div>")
    return "".join(parts)


def fit_repr(result) -> str:
    """A short one-line repr: source, the amplitudes with their 90 % intervals, convergence, flags."""
    s = result.summary
    source = Path(str(result.settings.get("source", "")).split("#")[0]).name or "in-memory curve"
    parts = []
    for name in amplitudes_of(s.index):
        unit, scale = _display(name)
        r = s.loc[name]
        parts.append(f"{name}={interval_text(centre(r), r['q05'], r['q95'], scale)} {unit}")
    conv = "converged" if result.diagnostics.get("converged", True) else "NOT converged"
    flags = ", ".join(f"{k} {v}" for k, v in result.flags.items())
    return (f"FitResult({source!r}: " + ", ".join(parts) + f"; {conv}" + (f"; flags: {flags}" if flags else "")
            + (f"; {len(result.warnings)} warning(s)" if result.warnings else "") + ")")


# -- pooled results --------------------------------------------------------------------------------
def _p_class(p: float) -> str:
    """Strong evidence of a difference (P(Δ > 0) outside 0.05-0.95) is shown bold."""
    return "bv-strong" if not (0.05 < p < 0.95) else ""


def pool_tables(pooled) -> tuple[str, str]:
    """(group table, comparison table) of a pooled result in HTML: per group the number of vesicles, the
    population medians of T0 [mN/m] and K_A [N/m] with 90 % intervals, their spreads [dex] and a new
    vesicle's predictive interval; per contrast the difference of log10 group means with its interval,
    the ratio of the group medians and P(Δ > 0)."""
    heads = ["group", "vesicles"]
    units = {}
    for par in ("T0", "K_A"):
        unit, scale = _display(par)
        units[par] = scale
        heads += [f"{name_html(par)} median [{esc(unit)}] (90 %)", f"{name_html(par)} spread [dex]",
                  f"new vesicle {name_html(par)} [{esc(unit)}]"]
    rows = []
    for g, r in pooled.table.iterrows():
        cells = [f'<td class="l"><b>{esc(g)}</b></td>', f"<td>{int(r.get('n_vesicles', 0))}</td>"]
        pr = pooled.predictive.loc[g] if g in pooled.predictive.index else None
        for par in ("T0", "K_A"):
            sc = units[par]
            cells.append(f"<td>{interval_text(r[f'{par}_median'], r[f'{par}_q05'], r[f'{par}_q95'], sc)}</td>")
            cells.append(f"<td>{interval_text(r[f'tau_{par}_dex'], r[f'tau_{par}_q05'], r[f'tau_{par}_q95'], 1, 2)}"
                         "</td>")
            cells.append("<td>" + (interval_text(pr[f"{par}_median"], pr[f"{par}_q05"], pr[f"{par}_q95"], sc)
                                   if pr is not None else "–") + "</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    head = "".join(f"<th{' class=l' if k == 0 else ''}>{h}</th>" for k, h in enumerate(heads))
    groups = f'<table class="bv-table bv-groups"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
    comp = pooled.comparison
    if len(comp) == 0:
        return groups, '<p class="bv-muted">one group: no difference to compare</p>'
    rows = []
    for _, r in comp.iterrows():
        p = float(r["p_positive"])
        rows.append(f'<tr><td class="l">{name_html(r["parameter"])}</td><td class="l">{esc(r["contrast"])}</td>'
                    f"<td>{float(r['diff_log10']):+.3f} [{float(r['q05']):+.3f}, {float(r['q95']):+.3f}]</td>"
                    f"<td>{interval_text(r['ratio'], r['ratio_q05'], r['ratio_q95'])}</td>"
                    f'<td class="bv-p"><span class="{_p_class(p)}">{p:.3f}</span></td></tr>')
    head = ("<tr><th class=l>parameter</th><th class=l>contrast</th><th>Δ log<sub>10</sub> [dex] (90 %)</th>"
            "<th>ratio of medians (90 %)</th><th>P(Δ &gt; 0)</th></tr>")
    comparison = (f'<table class="bv-table bv-comparison"><thead>{head}</thead><tbody>{"".join(rows)}</tbody>'
                  "</table>")
    return groups, comparison


def pool_html(pooled, *, figure: bool = True) -> str:
    """A PoolResult as HTML (its ``_repr_html_``): the group table, the group differences with
    P(Δ > 0), how the hyperposterior was sampled, the warnings, and the K_A forest plot."""
    groups, comparison = pool_tables(pooled)
    method = ""
    settings = getattr(pooled, "datatree", None)
    if settings is not None:
        import json

        try:
            method = json.loads(pooled.datatree.attrs.get("settings", "{}")).get("method", "")
        except (TypeError, ValueError, AttributeError):
            method = ""
    parts = [f"<style>{CSS}</style>", '<div class="bv-result">',
             f"<div><b>PoolResult</b>: {len(pooled.vesicles)} vesicles in {len(pooled.groups)} groups"
             + (f' <span class="bv-muted">({esc(method)})</span>' if method else "") + "</div>",
             groups, comparison]
    if pooled.diagnostics:
        parts.append(f'<div class="bv-muted">{esc(pooled.sampler_text())}</div>')
    if pooled.warnings:
        parts.append('<ul class="bv-warnings">' + "".join(f"<li>{esc(w)}</li>" for w in pooled.warnings) + "</ul>")
    if figure:
        try:
            parts.append(img_tag(pool_figure(pooled, "forest", "K_A", dpi=72), "forest plot of K_A", width=460))
        except Exception as exc:  # a display never raises: say why the figure is missing
            parts.append(f'<div class="bv-muted">(no figure: {esc(type(exc).__name__)}: {esc(exc)})</div>')
    parts.append("</div>")
    return "".join(parts)


def pool_repr(pooled) -> str:
    """A short one-line repr: groups and their sizes, and each K_A/T0 difference with P(Δ > 0)."""
    counts = ", ".join(f"{g}: {int(r.get('n_vesicles', 0))}" for g, r in pooled.table.iterrows())
    diffs = "; ".join(f"{r['parameter']} {r['contrast']} {float(r['diff_log10']):+.2f} dex, "
                      f"P(>0) = {float(r['p_positive']):.3f}" for _, r in pooled.comparison.iterrows())
    return (f"PoolResult({len(pooled.vesicles)} vesicles; {counts}" + (f"; {diffs}" if diffs else "")
            + (f"; {len(pooled.warnings)} warning(s)" if pooled.warnings else "") + ")")
