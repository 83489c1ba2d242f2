"""
Tension model or Hertz? Ranking force models by LOO
===================================================

Peers fit cells with the Hertz/Sneddon model of an elastic half-space (Young's
modulus E); the tension model replaces it for vesicles. Which one a curve supports
is a question of model comparison: fit both to the same curve and rank them by
their expected log predictive density (PSIS-LOO, :func:`bayes_ves.results.compare`;
``bayes-ves compare tension.nc hertz.nc`` from the command line). Two simulated
curves, one from each model, show both answers - and what a wrong force model
looks like in the model checks.

::

    python examples/tension_vs_hertz.py [--out DIR] [--points 500]
"""

# %%
# A vesicle curve
# ---------------
# The tension model with the paper's Fig. 4 numbers: T0 = 0.76 mN/m,
# K_A = 0.026 N/m, R_v = 11.4 µm, an 18° cone, 20 pN of white noise.
import argparse
import math
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import bayes_ves as bv
from bayes_ves import plots

parser = argparse.ArgumentParser(description="Tension model vs Hertz/Sneddon by PSIS-LOO.")
parser.add_argument("--out", type=Path, default=Path("tension_vs_hertz_output"), help="folder for the results")
parser.add_argument("--points", type=int, default=500, help="points per simulated curve")
args, _ = parser.parse_known_args()

vesicle = bv.simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=args.points, noise_sd=20e-12,
                            d0=0.1e-6, rng=7)


def fit_both(curve):
    """The tension and the Hertz fit of one curve (warnings kept in each result)."""
    out = {}
    for model in ("tension", "hertz"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[model] = bv.fit(curve, model=model, seed=1)
    return out


fits = fit_both(vesicle)
for model, r in fits.items():
    print(f"--- {model}")
    print(r.format_summary())

# %%
# The Sneddon fit cannot follow the curve: a vesicle's force grows first linearly
# with depth (the pre-stress), then faster as the membrane stretches, while an
# elastic half-space gives F ∝ δ². The misfit shows in the model checks as
# structured residuals, and the contact offset runs to the bound of its prior.
# A correlated-noise model is *not* the cure for that: compare force models.
table = bv.compare(fits)
print(table[["rank", "elpd", "p", "elpd_diff", "dse", "weight"]].to_string(float_format=lambda v: f"{v:.4g}"))
print("preferred:", table.index[0])

fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
for ax, (model, r) in zip(axes, fits.items(), strict=True):
    curve = r.curve
    mean = np.median(bv.results.result.predict(r), axis=0)
    ax.plot(curve.depth * 1e6, (curve.force - mean) * 1e12, ".", ms=2)
    ax.axhline(0, color="C3")
    ax.set(title=f"{model}: residuals (lag-1 {r.diagnostics['checks']['lag1']:.2f})",
           xlabel="depth from the contact estimate [µm]")
axes[0].set_ylabel("residual [pN]")
fig.tight_layout()

# %%
# An elastic curve
# ----------------
# The other way round: a curve from Sneddon's cone, F = (2/π) E/(1 − ν²) tan θ δ²
# with E = 2 kPa and ν = 0.5, written as a :class:`~bayes_ves.ForceCurve` by hand.
# Now the Hertz fit wins, and the tension fit is the one with structured residuals.
rng = np.random.default_rng(5)
depth = np.linspace(-0.5e-6, 3e-6, args.points)
E, nu, theta = 2e3, 0.5, math.radians(18)
force = 2 / math.pi * E / (1 - nu**2) * math.tan(theta) * np.clip(depth - 50e-9, 0, None) ** 2
elastic = bv.ForceCurve(depth=depth, force=force + rng.normal(0, 20e-12, depth.size), radius=11.4e-6,
                        indenter=bv.Cone(18), source="Sneddon cone, E = 2 kPa")
fits2 = fit_both(elastic)
print(f"Hertz: E = {fits2['hertz'].summary.loc['E', 'mean'] / 1e3:.3f} kPa (truth 2 kPa)")
table2 = bv.compare(fits2)
print(table2[["rank", "elpd", "p", "elpd_diff", "dse", "weight"]].to_string(float_format=lambda v: f"{v:.4g}"))
for w in fits2["tension"].warnings:
    print("tension fit warning:", w)
fig_elastic = plots.plot_fit(fits2["hertz"], inset=False)

# %%
# Reading the table: ``elpd`` is the expected log predictive density (higher is
# better), ``elpd_diff`` the difference to the best model and ``dse`` its standard
# error; a difference of many ``dse`` is decisive. ``p`` is the effective number of
# parameters. The same comparison ranks noise models of one curve
# (:ref:`sphx_glr_auto_examples_noise_models.py`); fits of *different* curves cannot
# be compared (``compare`` refuses them).
args.out.mkdir(parents=True, exist_ok=True)
for name, fs in (("vesicle", fits), ("elastic", fits2)):
    for model, r in fs.items():
        r.to_netcdf(args.out / f"{name}_{model}.nc")
fig.savefig(args.out / "residuals.png", dpi=100)
print(f"wrote {args.out}/vesicle_*.nc, elastic_*.nc; compare them with: bayes-ves compare "
      f"{args.out}/vesicle_tension.nc {args.out}/vesicle_hertz.nc")
