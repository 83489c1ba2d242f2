"""
Fitting one curve (the paper's Fig. 4)
======================================

The curve bundled with the package (``bayes-ves demo`` fits the same one): a
simulated bare GUV like the one of Schäfer et al. 2015, Fig. 4 - radius
R_v = 11.4 µm, an 18° cone, T0 = 0.76 mN/m, K_A = 0.026 N/m, 2000 points to
6 µm with 20 pN white noise, and the true contact 120 nm past the first contact
estimate. The paper fitted it by least squares (K_A = 0.026 ± 0.001 N/m,
T0 = 0.76 mN/m); here we get the posterior of every parameter, its diagnostics
and its checks.

As a script it also writes the result file and the three figures::

    python examples/fit_one_curve.py [--out DIR]
"""

# %%
# The curve
# ---------
# A :class:`~bayes_ves.ForceCurve` holds the depth relative to a first contact
# estimate [m] (negative before it) and the force [N], with what is known about the
# measurement: here the vesicle radius (optically measured, say), the indenter and,
# because it is simulated, the truth.
import argparse
from pathlib import Path

import matplotlib.pyplot as plt

import bayes_ves as bv
from bayes_ves import plots
from bayes_ves.curves.demo import demo_curve
from bayes_ves.results.result import method_lines

parser = argparse.ArgumentParser(description="Fit the bundled Fig. 4-like curve.")
parser.add_argument("--out", type=Path, default=Path("fit_one_curve_output"), help="folder for the result")
args, _ = parser.parse_known_args()

curve = demo_curve()
print(f"{curve.n_points} points, depth {curve.depth.min() * 1e6:.2f} to {curve.depth.max() * 1e6:.2f} µm, "
      f"radius {curve.radius * 1e6:g} µm, {curve.indenter!r}")
print("truth:", {k: v for k, v in curve.truth.items() if k in ("T0", "K_A", "d0", "sigma")})

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(curve.depth * 1e6, curve.force * 1e9, ".", ms=2)
ax.set(xlabel="depth from the contact estimate [µm]", ylabel="force [nN]", title="the data")

# %%
# The fit
# -------
# :func:`bayes_ves.fit` runs the whole pipeline: the no-signal checks, a
# deterministic start (the force is linear in T0 and K_A, so a least-squares step per
# trial contact offset finds it), the posterior - deterministic where its own error
# estimate passes, else MCMC until its convergence rule holds; the summary says which
# ran - and the model checks. The model is F = b + b' d + f(d - d0) plus noise: by
# default white noise and a Matérn-3/2 Gaussian process along the depth
# (``noise="gp"``, the model calibrated on curves with the waves and drift of real
# ones). This curve's noise is white, so the process' amplitude comes out near zero
# and its length is not determined (both recorded, not warned of: it nests white
# noise); ``noise="gaussian"`` fits white noise alone, faster (0.1 s here), for
# data known to be clean. The radius is fixed at the measured value (give
# ``radius_sd=`` to sample it). The seed makes the run reproducible.
result = bv.fit(curve, seed=1)
print(result.format_summary())

# %%
# Every interval is a 90 % equal-tailed posterior interval (the columns 5 % and 95 %).
# The summary is a pandas table in SI units. A 90 % interval should miss the truth in
# about one fit out of ten; that the intervals are calibrated over many simulated
# curves is what the statistical tests check (``tests/test_fit.py`` and the ``slow``
# coverage tests), not something one curve can show.
s = result.summary
for name in ("T0", "K_A"):
    inside = s.loc[name, "q05"] <= curve.truth[name] <= s.loc[name, "q95"]
    print(f"{name}: {s.loc[name, 'mean']:.4g} ± {s.loc[name, 'sd']:.2g} N/m, 90 % interval "
          f"[{s.loc[name, 'q05']:.4g}, {s.loc[name, 'q95']:.4g}]; truth {curve.truth[name]:.4g} "
          f"{'inside' if inside else 'OUTSIDE'}")

# %%
# How the posterior was computed
# ------------------------------
# With Gaussian noise T0, K_A and the baseline are integrated out exactly
# (:mod:`bayes_ves.inference.marginal`), and the noise scale analytically as well
# (:mod:`bayes_ves.inference.quadrature`): with the radius known only the contact offset is left,
# integrated on a grid refined until halving its step moves every quantile by less than
# 1 % of its sd - no MCMC.  The amplitudes are drawn afterwards, importance-weighted by
# their priors.  Where that path does not apply, emcee runs until N >= 50 autocorrelation
# times, the largest of them no longer growing, R-hat <= 1.01 and the bulk ESS >= 400
# (:mod:`bayes_ves.inference.engine`), and the summary says why.
d = result.diagnostics
print(f"converged: {d['converged']}; " + "; ".join(method_lines(d)))
lin = d["linear"]
print(f"amplitudes: {lin['method']} ({', '.join(lin['integrated_out'])}); Pareto k = {lin['pareto_k']:.2f}, "
      f"importance ESS = {lin['importance_ess']:.0f}")

# %%
# Data and fit
# ------------
# The dark band is the model's 90 % interval, the light one the posterior
# predictive (model plus noise); the residuals are below. The inset is the vesicle's
# outline at the deepest point for the posterior medians.
fig_fit = plots.plot_fit(result)

# %%
# Corner plot
# -----------
# The joint posterior, in display units; the lines mark the truth. T0 is correlated
# with the contact offset d0 and the baseline b: a later contact needs a larger
# pre-stress to reach the same force. K_A, which shows in the stretching regime at
# larger depths, is nearly independent of both.
fig_corner = plots.plot_corner(result, truths=curve.truth)

# %%
# Traces
# ------
# The stored (thinned) draws of every walker: they should look like noise around a
# steady level, with no trend and no walker stuck apart.
fig_trace = plots.plot_trace(result)

# %%
# Checks and warnings
# -------------------
# The fit checks its own noise model: the fraction of data in the 90 % predictive
# band, the lag-1 autocorrelation of the residuals and a runs test. ``warnings``
# lists every convergence, physics and identifiability warning (none here);
# ``flags`` the parameters the data do not determine (none).
c = d["checks"]
print(f"coverage {c['coverage']:.2f} ({c['coverage_kind']}), lag-1 {c['lag1']:.2f}, runs test p = {c['runs_p']:.2g}")
print("warnings:", result.warnings, " flags:", result.flags)
print(f"largest area strain {d['max_area_strain']:.2%} (lysis warning above {bv.inference.sampling.LYSIS_STRAIN:.0%})")

# %%
# The result file
# ---------------
# A result is an arviz DataTree written as netCDF; :func:`bayes_ves.load_result`
# reads it back (and checks its checksum).
args.out.mkdir(parents=True, exist_ok=True)
path = result.to_netcdf(args.out / "fig4.nc")
again = bv.load_result(path)
print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB); reloaded K_A mean {again.summary.loc['K_A', 'mean']:.4g}")
for name, f in (("fit", fig_fit), ("corner", fig_corner), ("trace", fig_trace)):
    f.savefig(args.out / f"fig4_{name}.png", dpi=100)
