"""
Bare vs actin-shelled vesicles: pooling and group comparison
============================================================

Does an actin shell stiffen the membrane, by how much, and how sure are we?
The example simulates 7 bare and 7 actin vesicles from the population numbers of
Schäfer et al. (2015): K_A = 0.04 ± 0.02 N/m (bare) and 0.34 ± 0.3 N/m (actin; two
of the actin vesicles did not stiffen and look bare), T0 about 0.5-0.8 mN/m, radii
8-14 µm, an 18° cone, 20 pN noise. It fits each curve, pools the vesicles
hierarchically by group (:func:`bayes_ves.pool`) and prints the comparison, with a
forest plot of the vesicles and the posterior of the difference between the groups.

::

    python examples/bare_vs_actin.py [--out DIR] [--points 1000] [--draws 1000]

From the command line the same study is ``bayes-ves fit`` on the curves, then
``bayes-ves pool results/*.nc --groups groups.csv`` (a CSV with columns file,group).
"""

# %%
# Fourteen vesicles
# -----------------
# The truths are drawn from log-normal populations with the quoted means and sds.
import argparse
import time
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from bayes_ves import Cone, fit, plots, simulate_curve
from bayes_ves.population.pooling import pool

parser = argparse.ArgumentParser(description="Pool simulated bare and actin vesicles and compare the groups.")
parser.add_argument("--out", type=Path, default=Path("bare_vs_actin_output"), help="folder for the figure and result")
parser.add_argument("--points", type=int, default=1000, help="points per simulated curve")
parser.add_argument("--draws", type=int, default=1000, help="posterior draws stored per vesicle")
args, _ = parser.parse_known_args()


def population(rng):
    """Truths of 14 vesicles: (group, T0 [N/m], K_A [N/m], radius [m])."""
    out = []
    for g, mean, sd, n in (("bare", 0.04, 0.02, 7), ("actin", 0.34, 0.3, 7)):
        # log-normal with the quoted mean and sd
        s2 = np.log(1 + (sd / mean) ** 2)
        ka = np.exp(rng.normal(np.log(mean) - s2 / 2, np.sqrt(s2), n))
        if g == "actin":
            ka[:2] = rng.uniform(0.03, 0.05, 2)        # actin vesicles that did not stiffen
        t0 = 10 ** rng.normal(np.log10(0.65e-3), 0.1, n)
        radius = rng.uniform(8e-6, 14e-6, n)
        out += [(g, t, k, r) for t, k, r in zip(t0, ka, radius, strict=True)]
    return out


rng = np.random.default_rng(2015)
truths = population(rng)

# %%
# One fit per vesicle
# -------------------
# Each curve is fitted on its own, under the default priors; each result records
# the priors its draws were made under, which the pooling needs. ``max_draws`` is the
# number of posterior draws each result stores (1000 by default); the pooling's cost
# grows with it.
results, groups = [], []
t0 = time.perf_counter()
for k, (g, T0, KA, R) in enumerate(truths):
    curve = simulate_curve(T0=T0, K_A=KA, radius=R, indenter=Cone(18), n_points=args.points, max_depth_m=5e-6,
                           noise_sd=20e-12, d0=rng.uniform(-2e-7, 2e-7), rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit(curve, seed=k, max_draws=args.draws)
    s = r.summary.loc["K_A"]
    print(f"vesicle {k:2d} ({g:5s}): K_A true {KA:.3f}, fitted {s['mean']:.3f} ± {s['sd']:.3f} N/m; "
          f"T0 true {T0 * 1e3:.2f}, fitted {r.summary.loc['T0', 'mean'] * 1e3:.2f} mN/m")
    results.append(r)
    groups.append(g)
t_fit = time.perf_counter() - t0

# %%
# Pooling
# -------
# Per group, (log10 T0, log10 K_A) of the vesicles are normal with a mean and a
# spread; each vesicle's posterior draws are reweighted by the prior they were made
# under (Hogg, Myers & Bovy 2010). The table gives the group medians and spreads
# (dex), the difference actin − bare with its 90 % interval, the probability that it
# is positive, the ratio of the group medians, and the range of a new vesicle.
t1 = time.perf_counter()
pooled = pool(results, groups, seed=1)
t_pool = time.perf_counter() - t1
print(pooled.format())
print(f"\nfitting 14 curves took {t_fit:.1f} s, pooling {t_pool:.1f} s")

# %%
# Forest plot and difference
# --------------------------
# Left: each vesicle's own 90 % interval (open) and its shrunken estimate under the
# group's population (filled), with the group medians. Each vesicle's own posterior is
# so narrow here (20 pN of noise) that shrinkage hardly moves it; the two actin
# vesicles that did not stiffen keep their bare-like values and widen the actin
# group's spread rather than being forced into it. Right: the posterior of the
# difference of the group means of log10 K_A, with P(> 0).
fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
plots.plot_forest(pooled, parameter="K_A", ax=axes[0])
plots.plot_group_difference(pooled, parameter="K_A", ax=axes[1])
fig.tight_layout()

# %%
# The pooled result is an arviz DataTree too (netCDF).
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "bare_vs_actin.png", dpi=110)
pooled.to_netcdf(args.out / "bare_vs_actin.nc")
print(f"wrote {args.out / 'bare_vs_actin.png'} and {args.out / 'bare_vs_actin.nc'}")
