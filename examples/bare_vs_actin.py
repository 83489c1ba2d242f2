"""Bare vs actin-shelled vesicles: does actin stiffen the membrane, by how much, how sure?

Simulates 7 bare and 7 actin vesicles from the population numbers of Schäfer et al.
(2015): K_A = 0.04 ± 0.02 N/m (bare) and 0.34 ± 0.3 N/m (actin; two of the actin
vesicles did not stiffen and look bare), T0 about 0.5-0.8 mN/m, radii 8-14 µm, 18° cone,
20 pN noise; fits each curve, pools them hierarchically and prints the comparison.

    python examples/bare_vs_actin.py [--out DIR] [--points 1000]
"""

import argparse
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bayes_ves import (
    Cone,
    fit,
    plots,
    simulate_curve,
)
from bayes_ves.pooling import pool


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


def main(out: Path, n_points: int = 1000, seed: int = 2015) -> None:
    rng = np.random.default_rng(seed)
    truths = population(rng)
    results, groups = [], []
    t0 = time.perf_counter()
    for k, (g, T0, KA, R) in enumerate(truths):
        curve = simulate_curve(T0=T0, K_A=KA, radius=R, indenter=Cone(18), n_points=n_points, max_depth_m=5e-6,
                               noise_sd=20e-12, d0=rng.uniform(-2e-7, 2e-7), rng=rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = fit(curve, seed=k)
        s = r.summary.loc["K_A"]
        print(f"vesicle {k:2d} ({g:5s}): K_A true {KA:.3f}, fitted {s['mean']:.3f} ± {s['sd']:.3f} N/m; "
              f"T0 true {T0 * 1e3:.2f}, fitted {r.summary.loc['T0', 'mean'] * 1e3:.2f} mN/m")
        results.append(r)
        groups.append(g)
    t_fit = time.perf_counter() - t0
    t1 = time.perf_counter()
    pooled = pool(results, groups, seed=1)
    t_pool = time.perf_counter() - t1
    print()
    print(pooled.format())
    print(f"\nfitting 14 curves took {t_fit:.1f} s, pooling {t_pool:.1f} s")
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    plots.plot_forest(pooled, parameter="K_A", ax=axes[0])
    plots.plot_group_difference(pooled, parameter="K_A", ax=axes[1])
    fig.tight_layout()
    fig.savefig(out / "bare_vs_actin.png", dpi=110)
    plt.close(fig)
    pooled.to_netcdf(out / "bare_vs_actin.nc")
    print(f"wrote {out / 'bare_vs_actin.png'} and {out / 'bare_vs_actin.nc'}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("bare_vs_actin_output"))
    p.add_argument("--points", type=int, default=1000, help="points per simulated curve")
    a = p.parse_args()
    main(a.out, a.points)
