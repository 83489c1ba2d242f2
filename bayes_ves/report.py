"""The study report: one self-contained HTML page of a fit folder (``bayes-ves report OUT``).

:func:`report` reads what ``bayes-ves fit FILES --out OUT`` wrote - ``manifest.csv`` and the
``<name>.nc`` results - and, where there is one, a pooled result (``bayes-ves pool ... --out P``:
``P/pooled.nc``, found as ``OUT/pooled.nc`` or ``OUT/*/pooled.nc``, or given), and writes
``OUT/report.html``:

* a header: the folder, the date, the bayes_ves version (of the report and of the fits), the
  settings hash(es) of the fits, and how to reproduce them (the command lines);
* the **study table**: per curve its name, group, status, T0 and K_A (or E) with their 90 % intervals
  and units, convergence and the flags coloured by severity (fail, bad, warn, note, ok);
  sortable (click a column) and filterable by a small inline script, and complete without it;
* per **group** (a pooled result): the group table, the forest plots, the differences with
  P(Δ > 0), and the vesicles left out with the reason;
* per **curve**: the data-and-fit plot with its residuals (a thumbnail that opens larger), the flags
  and warnings in words, the summary table and links to the result files.

The page needs no other file and no network: styles, script and figures (PNG ``data:`` URIs) are
inside it, so it can be mailed; the links to result files work beside the folder.  The figures are
drawn from the stored results (nothing is refitted), at a small resolution, into one reused figure:
a report of 100 curves takes well under a minute.  The file is written atomically.

Python::

    import bayes_ves as bv
    bv.report("batch/")                          # -> Path("batch/report.html")
    bv.report("batch/", pooled="pooled/")        # with a pooled result kept elsewhere
"""

from __future__ import annotations

import datetime as _dt
import json
import re
import shlex
import time
from collections import Counter
from pathlib import Path
from urllib.parse import quote

from bayes_ves import _display as D
from bayes_ves.errors import BadValueError, OutputError, ResultFileError

__all__ = ["REPORT_FILE", "report"]

#: The report's file name in the fit folder.
REPORT_FILE = "report.html"
#: Resolution of the curve figures [dots per inch] (7 x 5.4 inch: 630 x 486 pixels).
CURVE_DPI = 90
#: Resolution of the pooled result's figures [dots per inch].
POOL_DPI = 90
#: The seed paper, for the footer (the model; CITATION.cff cites it and the package).
SEED_PAPER = ("E. Schäfer, M. Vache, T.-T. Kliesch and A. Janshoff, \"Mechanical response of adherent giant "
              "liposomes to indentation with a conical AFM-tip\", Soft Matter 11, 4487 (2015), "
              "doi:10.1039/C5SM00191A")
_META_COMMAND = "bayes-ves-fit-command"


# -- reading the folder ----------------------------------------------------------------------------
def _study_folder(folder) -> tuple[Path, Path]:
    """(folder, manifest) of a fit folder, or a clear error."""
    if not isinstance(folder, str | Path):
        raise BadValueError(f"report(folder={folder!r}): expected the folder a fit wrote (str or Path), e.g. "
                            "'batch/'")
    folder = Path(folder)
    if folder.is_file() and folder.name == "manifest.csv":
        folder = folder.parent
    if not folder.exists():
        raise ResultFileError(f"{folder}: no such folder; give the folder that 'bayes-ves fit FILES --out FOLDER' "
                              "wrote (it holds manifest.csv)")
    if not folder.is_dir():
        raise ResultFileError(f"{folder} is a file, not a fit folder: give the folder that holds it and "
                              "manifest.csv (e.g. the --out of bayes-ves fit)")
    manifest = folder / "manifest.csv"
    if not manifest.is_file():
        results = sorted(folder.glob("*.nc"))
        if results:
            raise ResultFileError(f"{folder} holds {len(results)} result file(s) ({results[0].name}, ...) but no "
                                  "manifest.csv: the report reads a folder that 'bayes-ves fit FILES --out FOLDER' "
                                  "(or fit_many) wrote - bayes-ves demo and FitResult.to_netcdf write no manifest; "
                                  "fit the curves with bayes-ves fit ... --out FOLDER")
        empty = not any(folder.iterdir())
        raise ResultFileError(f"{folder} {'is empty' if empty else 'holds no manifest.csv'}: it is not a fit folder "
                              f"(yet); 'bayes-ves fit FILES --out {folder}' writes the results and manifest.csv "
                              "into it - give the folder a fit wrote")
    return folder, manifest


def _rows(manifest: Path) -> list[dict]:
    from bayes_ves.batch.folder import read_manifest

    try:
        rows = read_manifest(manifest)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ResultFileError(f"{manifest} cannot be read ({type(exc).__name__}: {exc}): it is not a manifest "
                              "bayes-ves wrote; refit into a new folder") from None
    if not rows:
        raise ResultFileError(f"{manifest} lists no curves: nothing to report (a fit that found no input writes "
                              "none); fit some curves into the folder first")
    if "name" not in rows[0] or "status" not in rows[0]:
        raise ResultFileError(f"{manifest} has no 'name' and 'status' columns: it is not a manifest bayes-ves "
                              f"wrote (its columns: {', '.join(list(rows[0])[:6])})")
    return rows


class _Curve:
    """One row of the study: the manifest row, its result (or None) and what the report says about it."""

    def __init__(self, row: dict, folder: Path, anchor: str):
        self.row, self.name, self.anchor = row, str(row["name"]), anchor
        self.status = str(row.get("status", ""))
        self.error = str(row.get("error", "") or "")
        self.path = folder / f"{self.name}.nc"
        self.result = None
        self.group = ""
        self.png = None
        self.figure_error = ""
        if self.status.startswith("done") and self.path.is_file():
            from bayes_ves.results.result import load_result

            try:
                self.result = load_result(self.path)
            except ResultFileError as exc:
                self.status, self.error = "result unreadable", str(exc)
        if self.result is None and self.status == "result unreadable":
            self.flags = [D.Flag("fail", "result unreadable", self.error)]
        else:
            self.flags = D.curve_flags(self.result, status=self.status, error=self.error)
        self.severity = D.worst(self.flags)


def _anchor(name: str, used: set[str]) -> str:
    base = "c-" + (re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "curve")
    anchor, k = base, 1
    while anchor in used:
        k += 1
        anchor = f"{base}-{k}"
    used.add(anchor)
    return anchor


# -- pooled results --------------------------------------------------------------------------------
def _pooled_paths(folder: Path, pooled) -> list[Path]:
    if pooled is None:
        found = [folder / "pooled.nc"] if (folder / "pooled.nc").is_file() else []
        return found + sorted(p for p in folder.glob("*/pooled.nc") if p.is_file())
    items = [pooled] if isinstance(pooled, str | Path) else list(pooled)
    paths = []
    for item in items:
        if not isinstance(item, str | Path):
            raise BadValueError(f"pooled={item!r}: expected the pooled.nc of bayes-ves pool, or its folder")
        p = Path(item)
        p = p / "pooled.nc" if p.is_dir() else p
        if not p.is_file():
            raise ResultFileError(f"{item}: no pooled result there; give the pooled.nc that 'bayes-ves pool ... "
                                  "--out FOLDER' wrote, or that folder")
        paths.append(p)
    return paths


def _balanced(text: str, start: int) -> str:
    """The text inside the parenthesis opening at ``text[start]``."""
    depth = 0
    for k in range(start, len(text)):
        depth += {"(": 1, ")": -1}.get(text[k], 0)
        if depth == 0:
            return text[start + 1:k]
    return text[start + 1:]


def _left_out_reason(names: list[str], warnings: list[str]) -> str:
    """Why pool left a vesicle (known by any of ``names``) out, from its warnings."""
    for w in warnings:
        if not (w.startswith("left out") or "copies of another fit" in w):
            continue
        for n in names:
            k = w.find(f"{n} (")
            if k >= 0 and (k == 0 or not (w[k - 1].isalnum() or w[k - 1] in "_-.")):
                why = _balanced(w, k + len(n) + 1)
                return f"left out as unreliable: {why}" if w.startswith("left out") else f"pooled once: {why}"
    return ""


class _Pooled:
    """A pooled result and how it maps onto the study's curves."""

    def __init__(self, path: Path, curves: list[_Curve]):
        self.path, self.curves = path, curves
        from bayes_ves.population.pooling import load_pool

        self.result = load_pool(path)
        settings = json.loads(self.result.datatree.attrs.get("settings", "{}"))
        self.settings = settings
        members = [str(m) for m in settings.get("members", list(self.result.vesicles.index))]
        labels = [str(g) for g in settings.get("labels", [])]
        self.group_of = dict(zip(members, labels, strict=False))
        self.curve_of: dict[str, _Curve] = {}
        for m in members:
            c = _match(m, curves)
            if c is not None:
                self.curve_of[m] = c
        matched = {id(c) for c in self.curve_of.values()}
        # the vesicles by the study's names (the Python API names them "k:<source>"), for tables and plots
        names = {m: c.name for m, c in self.curve_of.items()}
        if len(set(names.values())) == len(names):
            self.result.vesicles.index = [names.get(str(m), str(m)) for m in self.result.vesicles.index]
        self.left_out = []
        for c in curves:
            if id(c) in matched:
                continue
            why = _left_out_reason(_names_of(c), self.result.warnings)
            if not why:
                why = ("its fit failed" if c.severity == "fail" else "not among the results given to bayes-ves pool")
            self.left_out.append((c, why))
        self.outside = [m for m in members if m not in self.curve_of]


def _names_of(c: _Curve) -> list[str]:
    """The names pool may know a curve by: its result file, its name, its input."""
    src = str(c.row.get("input", ""))
    return [f"{c.name}.nc", c.name, *(s for s in (src, str(c.row.get("input_id", ""))) if s)]


def _match(member: str, curves: list[_Curve]) -> _Curve | None:
    """The study curve a pooled member name stands for (CLI: the result's file name; Python: "k:<source>")."""
    stem = member[:-3] if member.endswith(".nc") else member
    for c in curves:
        if c.name == stem:
            return c
    m = re.fullmatch(r"\d+:(.+)", member)
    src = m.group(1) if m else member
    for c in curves:
        if src in (str(c.row.get("input", "")), str(c.row.get("input_id", ""))) or (
                c.result is not None and str(c.result.settings.get("source", "")) == src):
            return c
    return None


def _groups_from_csv(path, curves: list[_Curve]) -> None:
    """Each curve's group from the groups CSV at ``path``; a curve the file leaves out keeps the group of a
    pooled result, said in a warning (two sources of groups in one table)."""
    import warnings

    from bayes_ves.errors import BayesVesWarning
    from bayes_ves.population.groups import read_groups

    mapping = read_groups(path)
    kept = []
    for c in curves:
        for key in (f"{c.name}.nc", c.name, Path(str(c.row.get("input", ""))).name):
            if key in mapping:
                c.group = mapping[key]
                break
        else:
            if c.group:
                kept.append(f"{c.name} ({c.group})")
    if kept:
        warnings.warn(f"{path} names no group for {', '.join(kept[:5])}{' and more' if len(kept) > 5 else ''}: "
                      "the group shown is the pooled result's; add them to the file to group them yourself",
                      BayesVesWarning, stacklevel=3)


# -- the command lines -----------------------------------------------------------------------------
def _fit_options(result) -> tuple[list[str], list[str]]:
    """Fit options that rebuild a result's stored settings, and notes on what they cannot say."""
    s = result.settings
    spec = (s.get("model_spec") or {}).get("ModelSpec", {})
    samp = (s.get("sampler_settings") or {}).get("SamplerSettings", {})
    opts, notes = [], []
    if spec.get("model", "tension") != "tension":
        opts += ["--model", str(spec["model"])]
    if spec.get("noise") is not None:      # always said: the default noise model has changed before
        opts += ["--noise", str(spec["noise"])]
    radius = spec.get("radius", "from curve")
    if radius is None:
        opts += ["--radius", "unknown"]
    elif isinstance(radius, int | float):
        opts += ["--radius", f"{radius * 1e6:.6g}um"]
    if isinstance(spec.get("radius_sd"), int | float):
        opts += ["--radius-sd", f"{spec['radius_sd'] * 1e6:.6g}um"]
    ind = spec.get("indenter")
    if isinstance(ind, dict):
        kind = ind.get("kind")
        if kind == "Cone":
            opts += ["--half-angle", f"{ind.get('half_angle_deg'):g}"]
        elif kind == "Sphere" and "radius" in ind:
            opts += ["--sphere", f"{float(ind['radius']) * 1e6:.6g}um"]
        elif kind == "FlatPlate":
            opts += ["--plate"]
    if isinstance(spec.get("half_angle_sd_deg"), int | float):
        opts += ["--half-angle-sd", f"{spec['half_angle_sd_deg']:g}"]
    if spec.get("baseline") is False:
        opts += ["--no-baseline"]
    elif spec.get("tilt") is False:
        opts += ["--no-tilt"]
    if samp.get("nwalkers"):
        opts += ["--walkers", str(samp["nwalkers"])]
    if samp.get("max_steps"):
        opts += ["--max-steps", str(samp["max_steps"])]
    if samp.get("method", "auto") != "auto":
        opts += ["--method", str(samp["method"])]
    seed = result.attrs.get("batch_base_seed")
    if seed not in (None, "", "0", 0):
        opts += ["--seed", str(seed)]
    if spec.get("priors"):
        notes.append("priors were set in Python (fit(..., priors=...)); the command line cannot give them")
    return opts, notes


def _inputs(curves: list[_Curve]) -> list[str]:
    return list(dict.fromkeys(str(c.row.get("input", "")) for c in curves if c.row.get("input")))


def _reconstructed_fit(curves: list[_Curve], folder: Path) -> tuple[str, list[str]]:
    done = [c.result for c in curves if c.result is not None]
    opts, notes = _fit_options(done[0]) if done else ([], [])
    if done and any(_fit_options(r)[0] != opts for r in done[1:]):
        notes.append("the curves were fitted with different settings (several settings hashes): the options are "
                     "those of the first curve; each result's settings are in result.settings")
    notes.append("reconstructed from the settings stored in the results: data options (--points, --max-force, "
                 "--spring-constant, ...) are not options of the result - each curve's preprocessing steps are in "
                 "its summary; 'bayes-ves fit ... --report' records the exact command")
    cmd = shlex.join(["bayes-ves", "fit", *_inputs(curves), "--out", str(folder), *opts])
    return cmd, notes


def _recorded_command(out: Path, hashes: set[str]) -> str | None:
    """The fit command an earlier report of the same fits recorded (its meta tag), if the settings match."""
    try:
        text = out.read_text(encoding="utf-8")[:20000]
    except (OSError, UnicodeDecodeError):
        return None
    # only a command fit --report recorded: a reconstruction an earlier report wrote stays a reconstruction
    m = re.search(rf'<meta name="{_META_COMMAND}" content="([^"]*)" data-hashes="([^"]*)" data-kind="recorded">',
                  text)
    if not m or set(m.group(2).split()) != hashes:
        return None
    import html

    return html.unescape(m.group(1))


def _pool_command(p: _Pooled, folder: Path) -> str:
    s = p.settings
    opts = []
    if s.get("method", "two-stage") != "two-stage":
        opts += ["--method", str(s["method"])]
    if s.get("correlated"):
        opts += ["--correlated"]
    groups = s.get("groups") or []
    if groups:
        opts += ["--reference", str(groups[0])]
    if any(w.startswith("left out") for w in p.result.warnings):
        opts += ["--exclude-unreliable"]
    given = [*p.curve_of.values(), *(c for c, why in p.left_out if why.startswith(("left out", "pooled once")))]
    everything = [c for c in p.curves if c.result is not None]
    if {id(c) for c in given} == {id(c) for c in everything}:
        files = [f"{shlex.quote(str(folder))}/*.nc"]             # every result of the folder (the shell expands it)
    else:
        files = [shlex.quote(str(folder / f"{c.name}.nc")) for c in given]
    return " ".join(["bayes-ves pool", *files, shlex.join(["--groups", "GROUPS.csv", "--out", str(p.path.parent),
                                                            *opts])])


# -- HTML ------------------------------------------------------------------------------------------
_PAGE_CSS = """
*{box-sizing:border-box}
body{font-family:-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;margin:0;color:#1f2328;
  background:#fafbfc;font-size:14px;line-height:1.45}
header,main,footer{max-width:1360px;margin:0 auto;padding:0 20px}
header{padding-top:18px}
h1{font-size:22px;margin:0 0 4px 0}
h2{font-size:18px;margin:26px 0 8px 0;padding-bottom:4px;border-bottom:2px solid #d8dee4}
h3{font-size:15px;margin:0 0 6px 0;overflow-wrap:anywhere}
code,pre{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:12px}
pre{background:#f2f4f7;border:1px solid #d8dee4;padding:8px 10px;white-space:pre-wrap;word-break:break-all;
  max-height:220px;overflow:auto;margin:4px 0}
.meta{border-collapse:collapse;margin:6px 0}
.meta td{padding:2px 12px 2px 0;vertical-align:top}
.meta td:first-child{color:#57606a;white-space:nowrap}
.counts .bv-flag{font-size:13px}
nav{margin:10px 0 0 0}
nav a{margin-right:14px}
a{color:#0b57d0;text-decoration:none}
a:hover{text-decoration:underline}
.panel{background:#fff;border:1px solid #d8dee4;border-radius:6px;padding:10px 14px;margin:8px 0}
#study-controls{margin:6px 0}
#study-controls input{padding:4px 8px;width:260px;font-size:13px}
#study-controls select{padding:3px;font-size:13px}
#study-table td{vertical-align:top}
#study-table th.sortable{cursor:pointer;user-select:none}
#study-table th.sortable:after{content:" \\2195";color:#aaa;font-size:11px}
#study-table th[data-dir=asc]:after{content:" \\25B2";color:#333}
#study-table th[data-dir=desc]:after{content:" \\25BC";color:#333}
#study-table td.name{max-width:340px;white-space:normal;overflow-wrap:anywhere}
#study-table td.flags{white-space:normal;max-width:360px}
#study-table td.prior{color:#8c959f;font-style:italic}
.tablewrap{overflow-x:auto}
.legend .bv-flag{margin-right:4px}
.legend{font-size:12px;color:#57606a;margin:6px 0}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(430px,1fr));gap:12px;align-items:start}
.card{background:#fff;border:1px solid #d8dee4;border-left:5px solid #9fd3a8;border-radius:6px;padding:10px 12px;
  min-width:0}
.card.sev-note{border-left-color:#b3c6e6}.card.sev-warn{border-left-color:#f0d27a}
.card.sev-bad{border-left-color:#f2a98a}.card.sev-fail{border-left-color:#e08c8c}
.card dl{display:grid;grid-template-columns:max-content 1fr;gap:1px 10px;margin:6px 0;font-size:13px}
.card dt{color:#57606a}.card dd{margin:0;overflow-wrap:anywhere}
.card .error{color:#7d0000;background:#fbeaea;border:1px solid #f0c0c0;padding:6px 8px;border-radius:4px;
  font-size:13px}
figure.thumb{margin:4px 0}
figure.thumb img{width:100%;height:auto;border:1px solid #e2e2e2;cursor:zoom-in;background:#fff}
figure.thumb figcaption{font-size:11px;color:#57606a}
figure.thumb .close{display:none}
figure.thumb:target{position:fixed;inset:0;z-index:100;margin:0;background:rgba(15,18,22,.86);display:flex;
  flex-direction:column;align-items:center;justify-content:center}
figure.thumb:target img{width:auto;max-width:94vw;max-height:86vh;min-width:min(760px,94vw);cursor:zoom-out}
figure.thumb:target figcaption{color:#ddd;font-size:13px}
figure.thumb:target .close{display:block;color:#fff;font-size:15px;margin:8px}
.figs{display:flex;flex-wrap:wrap;gap:12px}
.figs figure.thumb{width:440px}
.files{font-size:12px;margin:4px 0 0 0}
details summary{cursor:pointer;color:#0b57d0;font-size:13px}
#script-errors{color:#7d0000;background:#fbeaea;border:1px solid #e08c8c;padding:8px;white-space:pre-wrap}
footer{color:#57606a;font-size:12px;padding:20px;border-top:1px solid #d8dee4;margin-top:30px}
@media print{figure.thumb:target{position:static;background:none}#study-controls{display:none}}
"""

_ONERROR = """window.onerror=function(m,s,l,c,e){var d=document.getElementById('script-errors');
if(d){d.hidden=false;d.textContent+='script error: '+m+' (line '+l+')\\n';}
document.body.setAttribute('data-script','error');};"""

_SCRIPT = r"""(function(){
var table=document.getElementById('study-table');
var tbody=table.tBodies[0];
var rows=Array.prototype.slice.call(tbody.rows);
function key(row,i){var c=row.cells[i];var v=c.getAttribute('data-v');
  if(v!==null&&v!==''&&!isNaN(+v))return +v;return c.textContent.trim().toLowerCase();}
var ths=table.tHead.rows[0].cells;
Array.prototype.forEach.call(ths,function(th,i){
  th.classList.add('sortable');th.tabIndex=0;th.title='sort by this column (click again to reverse)';
  function sort(){var dir=th.getAttribute('data-dir')==='asc'?-1:1;
    Array.prototype.forEach.call(ths,function(o){o.removeAttribute('data-dir');});
    th.setAttribute('data-dir',dir>0?'asc':'desc');
    rows.sort(function(a,b){var x=key(a,i),y=key(b,i);
      if(typeof x==='number'&&typeof y==='number')return (x-y)*dir;
      if(typeof x==='number')return -dir;if(typeof y==='number')return dir;
      return String(x).localeCompare(String(y))*dir;});
    rows.forEach(function(r){tbody.appendChild(r);});}
  th.addEventListener('click',sort);
  th.addEventListener('keydown',function(e){if(e.key==='Enter'||e.key===' '){e.preventDefault();sort();}});
});
var controls=document.getElementById('study-controls');controls.hidden=false;
var q=document.getElementById('filter-text'),sev=document.getElementById('filter-severity'),
    count=document.getElementById('filter-count');
var attention={warn:1,bad:1,fail:1};
function apply(){var t=q.value.trim().toLowerCase(),s=sev.value,n=0;
  rows.forEach(function(r){var v=r.getAttribute('data-severity');
    var ok=(!t||r.textContent.toLowerCase().indexOf(t)>=0)&&(s==='all'||(s==='attention'?attention[v]:v===s));
    r.hidden=!ok;if(ok)n++;
    var card=document.getElementById(r.getAttribute('data-card'));if(card)card.hidden=!ok;});
  count.textContent=n+' of '+rows.length+' curves shown';}
q.addEventListener('input',apply);sev.addEventListener('change',apply);apply();
function closeZoom(){var f=document.querySelector('figure.thumb:target');
  if(f){location.hash=f.getAttribute('data-back')||'';}}
document.addEventListener('keydown',function(e){if(e.key==='Escape')closeZoom();});
document.addEventListener('click',function(e){var a=e.target.closest&&e.target.closest('a.zoom');
  if(a&&a.parentNode.matches(':target')){e.preventDefault();closeZoom();}});
window.addEventListener('load',function(){var bad=0;
  for(var k=0;k<document.images.length;k++){var im=document.images[k];if(!im.complete||im.naturalWidth===0)bad++;}
  document.body.setAttribute('data-images',String(document.images.length));
  document.body.setAttribute('data-images-broken',String(bad));});
document.body.setAttribute('data-script','ok');
})();"""


def _figure_html(png: bytes, anchor: str, back: str, caption: str, alt: str) -> str:
    return (f'<figure class="thumb" id="{anchor}" data-back="{back}"><a class="zoom" href="#{anchor}" '
            f'title="click to enlarge">{D.img_tag(png, alt)}</a>'
            f'<figcaption>{caption}</figcaption><a class="close" href="#{back}">close ✕ (Esc)</a></figure>')


def _amp_cell(c: _Curve, name: str) -> str:
    if c.result is None or name not in c.result.summary.index:
        return '<td data-v="">–</td>'
    r = c.result.summary.loc[name]
    scale = D._display(name)[1]
    flagged = name in c.result.flags and not c.result.flags[name].startswith("conditional")
    cls = ' class="prior" title="set by the prior, not the data: not a measurement"' if flagged else ""
    text = D.interval_text(D.centre(r), r["q05"], r["q95"], scale)
    return f'<td data-v="{D.centre(r) * scale:.6g}"{cls}>{text}</td>'


def _convergence(c: _Curve) -> tuple[str, str, str]:
    """(sort value, text, R-hat text) of a curve's convergence."""
    if c.result is None:
        return "", "–", "–"
    d = c.result.diagnostics
    method = (d.get("method") or {}).get("method", "emcee")
    ok = d.get("converged", True)
    rhat = float(c.result.summary["r_hat"].max())
    return ("1" if ok else "0"), f"{'yes' if ok else '<b>no</b>'} · {D.esc(method)}", f"{rhat:.3f}"


def _study_table(curves: list[_Curve], amps: list[str], has_groups: bool) -> str:
    heads = ['<th class="l">curve</th>'] + (['<th class="l">group</th>'] if has_groups else [])
    heads += ['<th class="l">status</th>']
    for a in amps:
        unit, _ = D._display(a)
        heads.append(f"<th>{D.name_html(a)} [{D.esc(unit)}]<br><span class=bv-muted>median [5 %, 95 %]</span></th>")
    heads += ['<th class="l">converged · method</th>', "<th>R-hat max</th>", '<th class="l">flags</th>']
    body = []
    for c in curves:
        sv, conv, rhat = _convergence(c)
        status = D.esc(c.status if not c.status.startswith("failed") else "failed")
        cells = [f'<td class="l name"><a href="#{c.anchor}">{D.esc(c.name)}</a></td>']
        if has_groups:
            cells.append(f'<td class="l">{D.esc(c.group) or "–"}</td>')
        cells.append(f'<td class="l">{status}</td>')
        cells += [_amp_cell(c, a) for a in amps]
        cells += [f'<td class="l" data-v="{sv}">{conv}</td>', f'<td data-v="{rhat if rhat != "–" else ""}">{rhat}</td>',
                  f'<td class="l flags" data-v="{-D.SEVERITIES.index(c.severity)}">{D.flag_chips(c.flags)}</td>']
        body.append(f'<tr data-severity="{c.severity}" data-card="{c.anchor}" id="row-{c.anchor}">'
                    + "".join(cells) + "</tr>")
    return (f'<div class="tablewrap"><table class="bv-table" id="study-table"><thead><tr>{"".join(heads)}</tr>'
            f'</thead><tbody>{"".join(body)}</tbody></table></div>')


def _legend() -> str:
    return ('<div class="legend">flags: ' + " ".join(
        f'<span class="bv-flag bv-{s}">{s}</span> {D.esc(D.SEVERITY_TEXT[s])};' for s in reversed(D.SEVERITIES))
        + " hover a flag for its reason.</div>")


def _card(c: _Curve, folder: Path, out_dir: Path) -> str:
    parts = [f'<article class="card sev-{c.severity}" id="{c.anchor}" data-severity="{c.severity}">',
             f"<h3>{D.esc(c.name)}</h3><div>{D.flag_chips(c.flags)}</div>"]
    if c.png is not None:
        parts.append(_figure_html(c.png, f"fig-{c.anchor}", c.anchor,
                                  "data (grey), posterior median and 90 % bands (blue), residuals below - "
                                  "click to enlarge", f"data, fit and residuals of {c.name}"))
    elif c.figure_error:
        parts.append(f'<p class="bv-muted">no figure: {D.esc(c.figure_error)}</p>')
    items = [("input", D.esc(c.row.get("input", "")) or "–"), ("status", D.esc(c.status))]
    if c.result is not None:
        for a in D.amplitudes_of(c.result.summary.index):
            r = c.result.summary.loc[a]
            unit, scale = D._display(a)
            items.append((D.name_html(a), f"{D.interval_text(D.centre(r), r['q05'], r['q95'], scale)} {D.esc(unit)} "
                                          "<span class=bv-muted>(median [90 % interval])</span>"))
        _, conv, rhat = _convergence(c)
        items.append(("converged", f"{conv}, R-hat max {rhat}"))
        items.append(("model", D._describe_fit(c.result)))
    if c.row.get("config_hash"):
        items.append(("settings hash", f"<code>{D.esc(str(c.row['config_hash'])[:12])}</code>"))
    if c.row.get("seconds"):
        items.append(("fit time", f"{D._num(c.row['seconds'], 3)} s"))
    parts.append("<dl>" + "".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in items) + "</dl>")
    if c.severity == "fail":
        parts.append(f'<div class="error">{D.esc(c.error or c.flags[0].detail)}</div>')
    if c.result is not None:
        if c.result.warnings:
            parts.append(D.warnings_html(c.result.warnings))
        else:
            parts.append('<p class="bv-muted">no warnings</p>')
        steps = c.result.settings.get("steps") or []
        parts.append("<details><summary>summary table and preprocessing</summary><div class=tablewrap>"
                     + D.fit_summary_table(c.result) + "</div>"
                     + "".join(f'<div class="bv-muted">{D.esc(x)}</div>' for x in D._method_lines(c.result))
                     + ('<ul class="bv-warnings">' + "".join(f"<li>{D.esc(s)}</li>" for s in steps) + "</ul>"
                        if steps else "") + "</details>")
    files = []
    for suffix, label in ((".nc", "result"), ("_summary.txt", "summary"), ("_fit.png", "fit plot"),
                          ("_corner.png", "corner plot"), ("_trace.png", "trace plot")):
        p = folder / f"{c.name}{suffix}"
        if p.is_file():
            files.append(f'<a href="{_href(p, out_dir)}">{D.esc(label)}: {D.esc(p.name)}</a>')
    if files:
        parts.append('<p class="files">' + " · ".join(files) + "</p>")
    parts.append("</article>")
    return "".join(parts)


def _href(path: Path, out_dir: Path) -> str:
    import os

    try:
        rel = os.path.relpath(path.resolve(), out_dir.resolve())
    except ValueError:                      # another drive (Windows)
        rel = str(path.resolve())
    return quote(Path(rel).as_posix())


def _pool_section(k: int, p: _Pooled, figures: dict, out_dir: Path) -> str:
    pr = p.result
    groups, comparison = D.pool_tables(pr)
    title = f"Groups: {D.esc(p.path.parent.name)}/{D.esc(p.path.name)}"
    parts = [f'<section id="groups-{k}"><h2>{title}</h2><div class="panel">',
             f'<p>{len(pr.vesicles)} vesicles pooled in {len(pr.groups)} group(s) '
             f'({D.esc(p.settings.get("method", "two-stage"))}'
             f'{", correlated" if p.settings.get("correlated") else ""}); '
             f'file <a href="{_href(p.path, out_dir)}">{D.esc(p.path.name)}</a>. '
             "Population medians and spreads per group (log-normal model), a new vesicle's range, and each "
             "group's difference from the first.</p>",
             f'<div class="tablewrap">{groups}</div>', "<h3>Group differences</h3>",
             f'<div class="tablewrap">{comparison}</div>']
    if pr.diagnostics:
        parts.append(f'<p class="bv-muted">{D.esc(pr.sampler_text())}</p>')
    figs = figures.get(k, [])
    if figs:
        parts.append('<div class="figs">' + "".join(
            _figure_html(png, f"pool{k}-{i}", f"groups-{k}", D.esc(cap) + " - click to enlarge", cap)
            for i, (cap, png) in enumerate(figs)) + "</div>")
    parts.append("<h3>Vesicles left out</h3>")
    if p.left_out:
        parts.append('<table class="bv-table"><thead><tr><th class=l>curve</th><th class=l>group</th>'
                     "<th class=l>why</th></tr></thead><tbody>" + "".join(
                         f'<tr><td class="l"><a href="#{c.anchor}">{D.esc(c.name)}</a></td>'
                         f'<td class="l">{D.esc(c.group) or "–"}</td><td class="l">{D.esc(why)}</td></tr>'
                         for c, why in p.left_out) + "</tbody></table>")
    else:
        parts.append('<p class="bv-muted">none: every curve of the folder is in the pooled result</p>')
    if p.outside:
        parts.append(f'<p class="bv-muted">{len(p.outside)} pooled vesicle(s) are not curves of this folder: '
                     f'{D.esc(", ".join(p.outside[:8]))}{" ..." if len(p.outside) > 8 else ""}</p>')
    if pr.warnings:
        parts.append("<h3>Pooling warnings</h3><ul class=bv-warnings>"
                     + "".join(f"<li>{D.esc(w)}</li>" for w in pr.warnings) + "</ul>")
    ves = pr.vesicles
    if len(ves):
        rows = "".join(
            f'<tr><td class="l">{D.esc(n)}</td><td class="l">{D.esc(r["group"])}</td>'
            + "".join(f"<td>{D.interval_text(r[f'{a}_{w}'], r[f'{a}_{w}_q05'], r[f'{a}_{w}_q95'], D._display(a)[1])}"
                      "</td>" for a in ("T0", "K_A") for w in ("own", "pooled"))
            + f"<td>{D._whole(r['ess'])}</td></tr>" for n, r in ves.iterrows())
        head = ('<tr><th class=l>vesicle</th><th class=l>group</th>' + "".join(
            f"<th>{D.name_html(a)} {w} [{D.esc(D._display(a)[0])}]</th>" for a in ("T0", "K_A")
            for w in ("own", "shrunken")) + "<th>effective draws</th></tr>")
        parts.append("<details><summary>per vesicle: own and shrunken estimates (median [90 %])</summary>"
                     f'<div class="tablewrap"><table class="bv-table"><thead>{head}</thead><tbody>{rows}</tbody>'
                     "</table></div></details>")
    parts.append("</div></section>")
    return "".join(parts)


def _header(folder: Path, curves: list[_Curve], pooled: list[_Pooled], fit_cmd: str, fit_notes: list[str],
            recorded: bool, report_cmd: str) -> tuple[str, str]:
    from bayes_ves._version import __version__

    now = _dt.datetime.now().astimezone()
    counts = Counter(c.severity for c in curves)
    fitted = sum(c.result is not None for c in curves)
    hashes = Counter(str(c.row.get("config_hash", "")) for c in curves if c.row.get("config_hash"))
    hash_text = ", ".join(f"<code>{D.esc(h[:12])}</code>" + (f" ({n} curves)" if len(hashes) > 1 else "")
                          for h, n in hashes.most_common()) or "–"
    versions = Counter(str(c.result.settings.get("bayes_ves_version", "?")) for c in curves if c.result is not None)
    methods = Counter((c.result.diagnostics.get("method") or {}).get("method", "emcee") for c in curves
                      if c.result is not None)
    chips = " ".join(f'<span class="bv-flag bv-{s}">{counts[s]} {s}</span>' for s in reversed(D.SEVERITIES)
                     if counts[s])
    meta = [("folder", f"<code>{D.esc(folder.resolve())}</code>"),
            ("curves", f"{len(curves)} in the manifest, {fitted} with a result; <span class=counts>{chips}</span>"),
            ("generated", D.esc(now.strftime("%Y-%m-%d %H:%M:%S %Z").strip())),
            ("bayes_ves", f"{D.esc(__version__)} (this report); fitted with "
                          + (", ".join(f"{D.esc(v)} ({n})" for v, n in versions.items()) or "–")),
            ("settings hash", hash_text),
            ("posterior computed by", ", ".join(f"{D.esc(m)} ({n})" for m, n in methods.most_common()) or "–")]
    if pooled:
        meta.append(("pooled results", ", ".join(f'<a href="#groups-{k}">{D.esc(p.path)}</a>'
                                                 for k, p in enumerate(pooled))))
    how = "exact command (recorded by fit --report)" if recorded else "reconstructed"
    lines = [f"# the fit ({how})", fit_cmd]
    for k, p in enumerate(pooled):
        lines += [f"# pooled result {k + 1}: GROUPS.csv has columns file,group (the report's group column)",
                  _pool_command(p, folder)]
    lines += ["# this report", report_cmd]
    notes = "".join(f'<div class="bv-muted">note: {D.esc(n)}</div>' for n in fit_notes)
    html_meta = ('<table class="meta">' + "".join(f"<tr><td>{k}</td><td>{v}</td></tr>" for k, v in meta) + "</table>"
                 + "<details open><summary>how to reproduce</summary>"
                 + f"<pre>{D.esc(chr(10).join(lines))}</pre>{notes}</details>")
    nav = ('<nav><a href="#study">study table</a>' + "".join(f'<a href="#groups-{k}">groups'
                                                            + (f" {k + 1}" if len(pooled) > 1 else "") + "</a>"
                                                            for k in range(len(pooled)))
           + '<a href="#curves">curves</a></nav>')
    return html_meta, nav


def report(folder, *, pooled=None, groups=None, out=None, command: str | None = None,
           figures: bool = True) -> Path:
    """Write the study report of a fit folder: one self-contained HTML file.

    Parameters
    ----------
    folder : str or Path
        The folder ``bayes-ves fit FILES --out FOLDER`` (or :func:`bayes_ves.fit_many`) wrote: its
        ``manifest.csv`` and ``<name>.nc`` results are read (nothing is refitted).
    pooled : str, Path or list of them, optional
        Pooled results (``pooled.nc`` of ``bayes-ves pool``, or its folder).  Default: ``FOLDER/pooled.nc``
        and ``FOLDER/*/pooled.nc`` where they exist.
    groups : str or Path, optional
        A groups CSV (columns ``file,group``, :func:`bayes_ves.read_groups`) for the study table's
        group column; a row names a curve by its result file, name or input file name, and curves
        without a row are left blank.  Default: ``FOLDER/groups.csv`` if it exists, else the groups
        of the pooled result.
    out : str or Path, optional
        The HTML file to write; default ``FOLDER/report.html``.
    command : str, optional
        The command line that fitted the folder, shown under "how to reproduce" (``bayes-ves fit
        --report`` passes its own); default: the one an earlier report of the same fits recorded, else
        reconstructed from the settings stored in the results.
    figures : bool
        Draw the per-curve and pooled figures (False: tables and text only, much faster).

    Returns
    -------
    Path
        The report written.

    Raises
    ------
    ResultFileError
        ``folder`` does not exist, is not a fit folder (no ``manifest.csv``), its manifest lists no
        curves, or a pooled result given cannot be read.
    OutputError
        The report cannot be written there.
    """
    t0 = time.perf_counter()
    folder, manifest = _study_folder(folder)
    out = folder / REPORT_FILE if out is None else Path(out)
    if out.is_dir():
        out = out / REPORT_FILE
    rows = _rows(manifest)
    used: set[str] = set()
    curves = [_Curve(r, folder, _anchor(str(r["name"]), used)) for r in rows]
    pools = [_Pooled(p, curves) for p in _pooled_paths(folder, pooled)]
    for p in pools:
        for m, c in p.curve_of.items():
            c.group = p.group_of.get(m, c.group)
    given_groups = groups
    groups = folder / "groups.csv" if groups is None and (folder / "groups.csv").is_file() else groups
    if groups is not None:
        _groups_from_csv(groups, curves)
    pool_figs: dict[int, list] = {}
    if figures:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.0, 5.4))
        for c in curves:
            if c.result is None:
                continue
            try:
                c.png = D.fit_figure(c.result, fig=fig, dpi=CURVE_DPI)
            except Exception as exc:  # one curve's figure must not cost the report: say why it is missing
                c.figure_error = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        for k, p in enumerate(pools):
            made = []
            for kind, par in (("forest", "K_A"), ("forest", "T0"), ("difference", "K_A"), ("difference", "T0")):
                if kind == "difference" and len(p.result.groups) < 2:
                    continue
                try:
                    cap = (f"forest plot of {par}: own fits (open), shrunken (filled), group medians (diamonds)"
                           if kind == "forest" else f"difference of the group means of log10 {par}, with P(Δ > 0)")
                    made.append((cap, D.pool_figure(p.result, kind, par, fig=fig, dpi=POOL_DPI)))
                except Exception:  # a figure that cannot be drawn is left out; its table stays
                    continue
            pool_figs[k] = made
        fig.clf()
    hashes = {str(c.row.get("config_hash", "")) for c in curves if c.row.get("config_hash")}
    recorded = command is not None
    if command is None:
        command = _recorded_command(out, hashes)
        recorded = command is not None
    notes: list[str] = []
    if command is None:
        command, notes = _reconstructed_fit(curves, folder)
    report_cmd = shlex.join(["bayes-ves", "report", str(folder), *(x for p in pools if pooled is not None
                                                                   for x in ("--pooled", str(p.path))),
                             *(["--groups", str(given_groups)] if given_groups is not None else [])])
    meta, nav = _header(folder, curves, pools, command, notes, recorded, report_cmd)
    amps = D.amplitudes_of({n for c in curves if c.result is not None for n in c.result.summary.index}) or ["T0", "K_A"]
    has_groups = any(c.group for c in curves)
    title = f"bayes_ves report: {folder.resolve().name}"
    body = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<meta name="generator" content="bayes_ves report">',
        f'<meta name="{_META_COMMAND}" content="{D.esc(command)}" data-hashes="{D.esc(" ".join(sorted(hashes)))}" '
        f'data-kind="{"recorded" if recorded else "reconstructed"}">',
        f"<title>{D.esc(title)}</title><style>{D.CSS}{_PAGE_CSS}</style></head>",
        "<body>", f"<script>{_ONERROR}</script>",
        f"<header><h1>{D.esc(title)}</h1>{meta}{nav}</header><main>",
        '<div id="script-errors" hidden></div>',
        '<section id="study"><h2>Study table</h2>',
        '<div id="study-controls" hidden><input id="filter-text" type="search" placeholder="filter: name, group, '
        'flag, status ..." aria-label="filter the curves"> <select id="filter-severity" aria-label="show">'
        '<option value="all">all curves</option><option value="attention">needing attention (warn, bad, fail)'
        '</option>' + "".join(f'<option value="{s}">{s} only</option>' for s in reversed(D.SEVERITIES))
        + '</select> <span id="filter-count" class="bv-muted"></span> <span class="bv-muted">- click a column '
        "heading to sort</span></div>",
        _study_table(curves, amps, has_groups), _legend(), "</section>",
        *(_pool_section(k, p, pool_figs, out.parent) for k, p in enumerate(pools)),
        f'<section id="curves"><h2>Curves ({len(curves)})</h2><div class="cards">',
        *(_card(c, folder, out.parent) for c in curves), "</div></section></main>",
        f"<footer>Made by bayes_ves report in {time.perf_counter() - t0:.1f} s from the stored results. "
        f"The tension-based membrane model: {D.esc(SEED_PAPER)}. Cite bayes_ves as in its CITATION.cff.</footer>",
        f"<script>{_SCRIPT}</script></body></html>",
    ]
    text = "\n".join(body)
    from bayes_ves.fileio import atomic_write

    try:
        return atomic_write(out, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    except OSError as exc:
        raise OutputError(f"writing {out} failed: {exc.strerror or exc}; choose another place (report(out=...), "
                          "CLI --out)") from None

