"""Fit benchmark: wall time for a converged posterior of a 2000-point curve, one core.

"Converged" as the issue states it: N >= 50 tau and ESS >= 1000 for T0 and K_A (goal <= 3 s).
The default ``fit`` asks more - tau stable to 1 %, R-hat <= 1.01 and bulk ESS >= 400 for
every parameter - and its time is printed too.  Imports, numba compilation and the
forward model's table are warmed up first: they are paid once per process.

    python benchmarks/bench_fit.py
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import time  # noqa: E402
import warnings  # noqa: E402

from bayes_ves import fit  # noqa: E402
from bayes_ves.simulate import simulate_curve  # noqa: E402


def main() -> None:
    curve = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6,
                           noise_sd=20e-12, contact_offset=120e-9, rng=2015)
    warnings.simplefilter("ignore")
    fit(curve, seed=0, max_steps=300)               # warm-up: imports, JIT, tables
    for label, kw in (("N >= 50 tau, ESS >= 1000 (the benchmark's criterion)",
                       {"tau_rtol": 10.0, "max_rhat": 10.0, "min_ess": 1000.0}),
                      ("default fit (tau stable to 1 %, R-hat <= 1.01, ESS >= 400)", {})):
        times = []
        for seed in (1, 2, 3):
            t0 = time.perf_counter()
            r = fit(curve, seed=seed, **kw)
            times.append(time.perf_counter() - t0)
        d = r.diagnostics
        tau = max(d["tau"].values())
        print(f"{label}:\n  wall time {min(times):.2f} s best, {sorted(times)[1]:.2f} s median of 3 "
              f"(goal <= 3 s); last run: {d['n_steps']} steps x {d['n_walkers']} walkers, "
              f"N/tau = {d['n_steps'] / tau:.0f}, ESS bulk T0 {r.summary.loc['T0', 'ess_bulk']:.0f}, "
              f"K_A {r.summary.loc['K_A', 'ess_bulk']:.0f}, max R-hat {r.summary['r_hat'].max():.3f}")


if __name__ == "__main__":
    main()
