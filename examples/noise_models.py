"""
Noise models and model checks on a wavy curve
=============================================

Real curves carry slow waves along the depth (drift, interference, the
cantilever's hydrodynamics) on top of white noise. A white-noise fit of such a
curve reports intervals that are too narrow, and its model checks say so. This
example simulates a curve with waves (:func:`bayes_ves.simulate_curve` with
``waves_sd`` and ``waves_length``: a squared-exponential process, deliberately not
the one the package fits), fits it with the white (``gaussian``), ``ar1`` and ``gp``
noise models, reads the checks of each, and ranks them with
:func:`bayes_ves.results.compare` (PSIS-LOO).

::

    python examples/noise_models.py [--out DIR] [--points 600]
"""

# %%
# A wavy curve
# ------------
# 10 pN of white noise plus waves of 40 pN sd and 0.4 µm length, on a 10 µm vesicle
# indented 4 µm, with 1.5 µm of baseline before the contact (a long baseline helps to
# tell the waves from the indentation).
import argparse
import warnings
from pathlib import Path

import matplotlib.pyplot as plt

import bayes_ves as bv
from bayes_ves import plots

parser = argparse.ArgumentParser(description="White, AR(1) and GP noise on a wavy curve.")
parser.add_argument("--out", type=Path, default=Path("noise_models_output"), help="folder for results and figures")
parser.add_argument("--points", type=int, default=600, help="points of the simulated curve")
args, _ = parser.parse_known_args()

curve = bv.simulate_curve(T0=0.5e-3, K_A=0.05, radius=10e-6, n_points=args.points, max_depth_m=4e-6,
                          pre_contact_m=1.5e-6, noise_sd=10e-12, waves_sd=40e-12, waves_length=0.4e-6, rng=3)
truth = curve.truth

# %%
# Three fits of the same curve
# ----------------------------
# ``gp`` is the default noise model (``bayes_ves.noise.DEFAULT_NOISE``): this curve shows why.
# Each fit records its checks in ``result.diagnostics["checks"]`` and turns a failed
# check into a warning in ``result.warnings``. Warnings are also issued as Python
# warnings (:class:`~bayes_ves.ConvergenceWarning`, :class:`~bayes_ves.IdentifiabilityWarning`);
# here they are silenced and read from the results.
results = {}
for noise in ("gaussian", "ar1", "gp"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results[noise] = bv.fit(curve, noise=noise, seed=1)

for noise, r in results.items():
    c = r.diagnostics["checks"]
    what = "innovations" if noise != "gaussian" else "residuals"
    print(f"{noise:8s}: {what} lag-1 {c['lag1']:5.2f}, runs test p = {c['runs_p']:.2g}, "
          f"coverage {c['coverage']:.2f} ({c['coverage_kind']}); {r.diagnostics['wall_time_s']:.1f} s")
    for w in r.warnings:
        print(f"          warning: {w}")

# %%
# The white-noise fit: structured residuals
# -----------------------------------------
# The residuals wander in long runs above and below zero: the lag-1 autocorrelation
# is near 0.9, and the warning names the noise models that would describe them.
fig_white = plots.plot_fit(results["gaussian"])

# %%
# The Gaussian-process fit
# ------------------------
# The residual panel shows the waves the process has taken up (its conditional
# mean). For the checks of correlated-noise fits the residuals are whitened first
# (innovations: for AR(1) r_i - rho r_(i-1); for a GP the one-step-ahead
# prediction errors), and the coverage is that of the one-step-ahead band.
fig_gp = plots.plot_fit(results["gp"])

# %%
# The intervals
# -------------
# White noise claims a precision the data do not have: its K_A interval is a
# quarter as wide as the AR(1) one and misses the truth. AR(1) describes smooth waves only
# roughly - its innovations come out anti-correlated (negative lag-1) and still fail
# the runs test; the checks warn only for positive lag-1 autocorrelation above 0.2,
# so read the numbers too. The GP's intervals are the widest: waves as long as a good
# part of the indentation are partly confounded with the membrane's force curve, and
# that is the honest answer for this curve. (Its contact offset is flagged as not
# identified for the same reason.)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
for ax, name in zip(axes, ("T0", "K_A"), strict=True):
    for y, (noise, r) in enumerate(results.items()):
        s = r.summary.loc[name]
        ax.errorbar(s["mean"], y, xerr=[[s["mean"] - s["q05"]], [s["q95"] - s["mean"]]], fmt="o", capsize=3)
        print(f"{name:3s} {noise:8s}: [{s['q05']:.3g}, {s['q95']:.3g}] N/m (truth {truth[name]:.3g})")
    ax.axvline(truth[name], color="C3", lw=1, label="truth")
    ax.set(yticks=range(len(results)), yticklabels=list(results), ylim=(-0.7, len(results) - 0.3),
           xlabel=f"{name} [N/m] (90 % interval)")
    ax.legend(fontsize=8)
fig.tight_layout()

# %%
# Ranking the noise models
# ------------------------
# :func:`bayes_ves.results.compare` ranks fits of the same curve by their expected log
# predictive density (PSIS-LOO through arviz; ``bayes-ves compare a.nc b.nc`` from the
# command line). AR(1) and GP fits enter with conditional pointwise terms,
# log p(r_i | earlier points): a one-step-ahead check rather than an exact
# leave-one-out - the ``note`` column says so.
table = bv.compare(results)
print(table[["rank", "elpd", "p", "elpd_diff", "dse", "weight"]].to_string(float_format=lambda v: f"{v:.4g}"))
for name, note in table["note"].items():
    if note:
        print(f"{name}: {note}")

# %%
# Outliers
# --------
# Isolated spikes rather than waves call for ``noise="student"`` (Student-t noise
# with its degrees of freedom ``nu`` sampled); ``noise="gp_ripple"`` adds a damped
# oscillation (SHO term) for an interference ripple of a fixed period.
args.out.mkdir(parents=True, exist_ok=True)
for noise, r in results.items():
    r.to_netcdf(args.out / f"wavy_{noise}.nc")
fig_white.savefig(args.out / "white_fit.png", dpi=100)
fig_gp.savefig(args.out / "gp_fit.png", dpi=100)
fig.savefig(args.out / "intervals.png", dpi=100)
print(f"wrote {args.out}/wavy_*.nc and three figures")
