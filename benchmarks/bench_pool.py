"""Pooling benchmark: two-stage pooling of 14 and of 200 vesicles (goals <= 10 s and <= 60 s), by the
default path (importance sampling, emcee when its diagnostics fail) and by emcee, in the same run,
printed as times and as ratios; optionally the bare-vs-actin example end to end (goal <= 2 min).

The vesicles' posteriors are synthetic (as in tests/test_pooling.py): per vesicle, 1000 normal draws
of (log10 T0, log10 K_A) around a value drawn from its group's population, under a wide log-uniform
interim prior - what pooling sees of a fit, without fitting 200 curves.

    python benchmarks/bench_pool.py [--example] [--no-emcee-200]
"""

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bayes_ves.population.pooling import VesiclePosterior, pool
from bayes_ves.priors.collection import LogUniform

INTERIM = (LogUniform(1e-9, 1.0), LogUniform(1e-5, 1e3))
#: group -> (population mean, spread [dex], measurement sd [dex]) of (log10 T0, log10 K_A)
POP = {"bare": (np.array([-3.15, -1.4]), np.array([0.1, 0.2]), 0.05),
       "actin": (np.array([-3.3, -0.6]), np.array([0.15, 0.4]), 0.05)}


def study(n_vesicles: int, seed: int = 1, n_draws: int = 1000):
    """Synthetic posteriors of ``n_vesicles`` (half per group), measurement errors scattered by 50 %."""
    rng = np.random.default_rng(seed)
    members, labels = [], []
    for g, (mu, tau, err) in POP.items():
        for j in range(n_vesicles // 2):
            e = err * np.exp(0.5 * rng.standard_normal())
            obs = mu + tau * rng.standard_normal(2) + e * rng.standard_normal(2)
            members.append(VesiclePosterior(f"{g}{j}", obs + e * rng.standard_normal((n_draws, 2)), INTERIM))
            labels.append(g)
    return members, labels


def timed(members, labels, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        r = pool(members, labels, seed=0, **kw)
    return time.perf_counter() - t0, r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", action="store_true", help="also run the bare-vs-actin example end to end")
    ap.add_argument("--no-emcee-200", action="store_true", help="skip the (slow) emcee run on 200 vesicles")
    args = ap.parse_args()
    m, lab = study(4)
    timed(m, lab)                                       # compile the kernel (cached on disk after the first run)
    for n, goal in ((14, 10.0), (200, 60.0)):
        members, labels = study(n)
        t_auto, r = timed(members, labels)
        print(f"{n:3d} vesicles, default: {t_auto:6.1f} s (goal <= {goal:.0f} s)  {r.sampler_text()}")
        if n == 200 and args.no_emcee_200:
            continue
        t_mc, r_mc = timed(members, labels, sampler="emcee")
        print(f"{n:3d} vesicles, emcee:   {t_mc:6.1f} s  {r_mc.sampler_text()}")
        print(f"{n:3d} vesicles: default / emcee = {t_auto / t_mc:.3f} ({t_mc / t_auto:.1f}x faster)")
    if args.example:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
        import bare_vs_actin

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            bare_vs_actin.main(Path(tmp))           # prints the fitting and pooling times itself
            total = time.perf_counter() - t0
        print(f"\nwhole example: {total:.1f} s (goal <= 120 s)")


if __name__ == "__main__":
    main()
