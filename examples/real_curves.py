"""
Real curves: inspect, fit, check, and what the data identify
============================================================

Real force curves are rarely the clean curves of a simulation: their noise is
correlated (slow waves, drift, interference), the radius is measured only roughly,
and some curves do not come from vesicles at all. This example takes the JPK file
bundled with bayes_ves (``fmt-jpk-fd_spot3-0192.jpk-force`` in ``bayes_ves/data/``,
from the afmformats test data under afmformats' MIT licence, a curve on a cell), and
the other JPK files of a folder you name with ``BAYES_VES_AFM_DATA`` (the shared
afmformats test data ``../shared/data/afm`` beside a development checkout is used
when it is there), through the steps of ``bayes-ves inspect``, fits one of them, and reads the
identifiability report. Those curves hold no vesicle indentation the tension model
could explain, so the noise-model part uses a simulated curve with the pathologies
of real GUV curves instead (:func:`bayes_ves.simulate_real_like`): a white-noise fit
whose model checks flag structured residuals, then a correlated-noise (Gaussian
process) fit, and the identifiability report of both.

::

    python examples/real_curves.py [--out DIR] [--points 400]
"""

# %%
# The files, as ``bayes-ves inspect`` sees them
# ---------------------------------------------
# ``inspect`` reads every curve of a file without preprocessing
# (:func:`bayes_ves.curves.afm.read_raw`: metadata, height and force channels), then
# preprocesses it (:func:`bayes_ves.load_curve`). Files that lack their calibration
# are refused with a message naming what to pass.
import argparse
import importlib.util
import os
import warnings
from importlib import resources
from pathlib import Path

import matplotlib.pyplot as plt

import bayes_ves as bv
from bayes_ves import plots
from bayes_ves.curves.afm import read_raw
from bayes_ves.curves.preprocess import Preprocessing
from bayes_ves.errors import BayesVesError

parser = argparse.ArgumentParser(description="Real JPK curves: inspect, fit, checks, identifiability.")
parser.add_argument("--out", type=Path, default=Path("real_curves_output"), help="folder for figures and results")
parser.add_argument("--points", type=int, default=400, help="bin each fitted curve to about this many points")
args, _ = parser.parse_known_args()

if importlib.util.find_spec("afmformats") is None:
    print('skipped: afmformats is not installed (pip install "bayes_ves[afm]"): instrument files cannot be read')
    raise SystemExit(0)
#: The JPK file bundled with bayes_ves (a path inside the installed package).
BUNDLED = Path(str(resources.files("bayes_ves") / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"))
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
DATA = Path(os.environ.get("BAYES_VES_AFM_DATA", HERE.parent.parent / "shared" / "data" / "afm"))
more = sorted(p for p in DATA.glob("*.jpk-force*") if p.name != BUNDLED.name) if DATA.is_dir() else []
print(f"the bundled file and {len(more)} more JPK file(s)" + (f" of {DATA}" if more else
      " (set BAYES_VES_AFM_DATA to a folder of JPK files to inspect yours too)"))

loaded = {}
for path in [BUNDLED, *more]:
    print(f"== {path.name}")
    try:
        raws = read_raw(path)
        curves = bv.load_curve(path)
    except BayesVesError as exc:                     # e.g. DataFormatError: missing calibration
        print(f"   refused: {exc}")
        continue
    curves = curves if isinstance(curves, list) else [curves]
    m = raws[0].metadata
    print(f"   {len(raws)} curve(s), {m.get('instrument')}, k = {m.get('spring constant'):.4g} N/m, "
          f"sensitivity {m.get('sensitivity'):.3g} m/V")
    for c in curves:
        print(f"   {c.n_points} points, depth {c.depth.min() * 1e6:.3g} to {c.depth.max() * 1e6:.3g} µm, "
              f"force up to {c.force.max() * 1e9:.3g} nN")
    loaded[path.name] = curves

# %%
# All preprocessed curves on one figure: steep rises to 2-4 nN over well under a
# micrometre - curves of cells, not the micrometres of a floppy giant vesicle. For
# some of them the first contact estimate (where the force first leaves the baseline
# noise) lies well before the steep rise: the force creeps up slowly first.
fig, ax = plt.subplots(figsize=(7, 4))
for name, curves in loaded.items():
    for k, c in enumerate(curves):
        ax.plot(c.depth * 1e6, c.force * 1e9, lw=0.7, label=name.split("_")[1][:22] + (f" #{k}" if len(curves) > 1
                                                                                         else ""))
ax.set(xlim=(-1, 2.6), xlabel="depth from the contact estimate [µm]", ylabel="force [nN]",
       title="preprocessed JPK curves (cells)")
ax.legend(fontsize=7)
fig_files = fig

# %%
# A real curve through the tension model
# --------------------------------------
# Fitting one of them as if it were a vesicle of radius 10 µm shows what the
# package says about data the model cannot explain: the pre-stress comes out at
# tens of mN/m with a tight interval (bilayers: 0.01-1 mN/m; they lyse at about
# 5-10 mN/m), which a warning says no intact vesicle holds, and K_A is flagged as
# not identified - the IdentifiabilityWarning says the data do not determine it.
real = bv.load_curve(BUNDLED, settings=Preprocessing(n_points=args.points),
                     radius=10e-6)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    fit_real = bv.fit(real, seed=1)
print(fit_real.format_summary())
for w in caught:
    print(f"{w.category.__name__}: {str(w.message)[:140]}...")
print("flags:", fit_real.flags)

# %%
# So for the noise models we turn to a simulated curve.
#
# A curve with the pathologies of real ones
# -----------------------------------------
# :func:`bayes_ves.simulate_real_like` draws a vesicle at random and adds, to white
# noise, a few smooth waves (0.5 % of the peak force), a linear drift, and a radius
# "measured" with a 10 % error (recorded as ``radius_sd``, so the fit samples the
# radius under a normal prior).
curve = bv.simulate_real_like(1, n_points=600)
truth = curve.truth
print(f"truth: T0 = {truth['T0'] * 1e3:.3g} mN/m, K_A = {truth['K_A']:.3g} N/m, R_v = {truth['radius'] * 1e6:.3g} µm "
      f"(measured {curve.radius * 1e6:.3g} ± {curve.radius_sd * 1e6:.2g} µm)")

# %%
# White noise: the checks flag the residuals
# ------------------------------------------
# With white noise (``noise="gaussian"``, for clean data) the fit is fast and its intervals are narrow - too narrow: the
# lag-1 autocorrelation of the residuals is near 1 and the runs test rejects
# independence, so :mod:`bayes_ves.inference.checks` warns and names the better noise model.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")          # they are all in result.warnings
    white = bv.fit(curve, noise="gaussian", seed=1)
checks = white.diagnostics["checks"]
print(f"lag-1 autocorrelation {checks['lag1']:.2f}, runs test z = {checks['runs_z']:.1f} (p = {checks['runs_p']:.2g}), "
      f"structured: {checks['structured']}")
for w in white.warnings:
    print("warning:", w)
fig_white = plots.plot_fit(white)

# %%
# Correlated noise: a Gaussian process (the default)
# --------------------------------------------------
# ``noise="gp"``, the default, adds a Matérn-3/2 process along the depth (amplitude ``gp_sigma``,
# length ``gp_length``) to the white noise. (``noise="ar1"``, correlated noise
# along the curve, is the cheaper choice; waves this smooth push its correlation
# onto the upper bound of its prior.) The waves are now part of the model, the
# innovations are white, and the intervals widen to what the data support. The
# residual panel shows the inferred waves (the process' conditional mean).
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    gp = bv.fit(curve, seed=1)                # noise="gp", the default
print(gp.format_summary())
c = gp.diagnostics["checks"]
print(f"innovations: lag-1 {c['lag1']:.2f}, runs test p = {c['runs_p']:.2g}, coverage {c['coverage']:.2f} "
      f"({c['coverage_kind']})")
fig_gp = plots.plot_fit(gp)

# %%
# Which interval holds the truth
# ------------------------------
for name in ("T0", "K_A"):
    for label, r in (("white", white), ("gp", gp)):
        s = r.summary.loc[name]
        hit = s["q05"] <= truth[name] <= s["q95"]
        print(f"{name:3s} {label:5s}: 90 % interval [{s['q05']:.3g}, {s['q95']:.3g}] N/m, truth {truth[name]:.3g} "
              f"-> {'inside' if hit else 'outside'}")

fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
for ax, name in zip(axes, ("T0", "K_A"), strict=True):
    for y, r in enumerate((white, gp)):
        s = r.summary.loc[name]
        ax.errorbar(s["mean"], y, xerr=[[s["mean"] - s["q05"]], [s["q95"] - s["mean"]]], fmt="o", capsize=3)
    ax.axvline(truth[name], color="C3", lw=1, label="truth")
    ax.set(yticks=[0, 1], yticklabels=["white", "gp"], ylim=(-0.7, 1.7), xlabel=f"{name} [N/m] (90 % interval)")
    ax.set_xscale("log")
    ax.legend(fontsize=8)
fig.tight_layout()
fig_intervals = fig

# %%
# What the data identify
# ----------------------
# After sampling, every parameter with a bounded prior is checked
# (:func:`bayes_ves.results.identify.identifiability`): *on a bound* when 5 % of the
# posterior lies within 2 % of the prior range from one end, *not identified* when
# its 90 % interval covers half the prior range or more. ``result.flags`` lists the
# flagged parameters (``ON PRIOR BOUND`` / ``NOT IDENTIFIED`` in the summary, a
# ``flags`` column in a batch manifest); noise-shape parameters are only recorded.
# Here the contact offset is not identified once the waves are modelled: a wave
# near the contact looks like the start of the indentation.
for label, r in (("real JPK curve, gp", fit_real), ("simulated, white", white), ("simulated, gp", gp)):
    print(f"{label}: flags {r.flags}")
    for name, rep in r.diagnostics["identifiability"].items():
        print(f"    {name:10s} {rep['status']:15s} edge mass {rep['edge_mass']:.2f}, "
              f"interval/prior range {rep['interval_fraction']:.2f}")

# %%
# The results are ordinary result files: rank the two noise models of the same
# curve with ``bayes-ves compare white.nc gp.nc`` (see
# :ref:`sphx_glr_auto_examples_noise_models.py`).
args.out.mkdir(parents=True, exist_ok=True)
white.to_netcdf(args.out / "white.nc")
gp.to_netcdf(args.out / "gp.nc")
for name, f in (("files", fig_files), ("white_fit", fig_white), ("gp_fit", fig_gp), ("intervals", fig_intervals)):
    f.savefig(args.out / f"{name}.png", dpi=100)
print(f"wrote {args.out}/white.nc, gp.nc and four figures")
