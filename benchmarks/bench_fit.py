"""Fit benchmark: wall time for a converged posterior of a 2000-point curve, one core.

``python benchmarks/bench_fit.py paths`` compares the two ways of exploring the posterior in one run
(issue 21): ``method="auto"`` (the deterministic path of bayes_ves.inference.quadrature where its diagnostics
pass, emcee otherwise) against ``method="emcee"``, the median over ``--curves`` curves (default 10) of
each configuration - white 2000 points radius known and unknown, AR(1) 2000 points, GP 5000 points
(real-like) radius known and unknown, GP on the white configuration's clean curves - printed as times, as
ratios to emcee, and as the fraction of curves the deterministic path took; and the time of the first use of a
result's DataTree, which a fit leaves until it is asked for (arviz groups, predictive, pointwise log-likelihood).
``python benchmarks/bench_fit.py paths 5 GP`` runs only the configurations whose label contains "GP".

Also the correlated-noise models: the cost of one likelihood evaluation (32 walkers x
2000 points) of AR(1) and of the Gaussian processes (celerite2) against white noise, a
converged AR(1) fit's wall time (goal <= 3x white), and a converged GP fit's (no goal).
``python benchmarks/bench_fit.py noise`` runs only the noise-model part.
"Converged" as the issue states it: N >= 50 tau and ESS >= 1000 for T0 and K_A (goal <= 3 s).
The default ``fit`` asks more - the largest tau no longer growing (by 5 %), R-hat <= 1.01 and bulk ESS >= 400 for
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
from bayes_ves.curves.simulate import simulate_curve  # noqa: E402


def main() -> None:
    curve = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6,
                           noise_sd=20e-12, d0=120e-9, rng=2015)
    warnings.simplefilter("ignore")
    fit(curve, seed=0, max_steps=300)               # warm-up: imports, JIT, tables
    times = []
    for seed in (1, 2, 3):
        t0 = time.perf_counter()
        r = fit(curve, seed=seed)
        times.append(time.perf_counter() - t0)
    print(f"the default fit (noise={r.settings['noise']!r}, path {r.diagnostics['method']['method']}) of this "
          f"clean curve: {min(times):.2f} s best, {sorted(times)[1]:.2f} s median of 3")
    for label, kw in (("white noise, N >= 50 tau, ESS >= 1000 (the benchmark's criterion)",
                       {"tau_rtol": 10.0, "max_rhat": 10.0, "min_ess": 1000.0}),
                      ("white noise (tau no longer growing, R-hat <= 1.01, ESS >= 400)", {})):
        times = []
        for seed in (1, 2, 3):
            t0 = time.perf_counter()
            r = fit(curve, seed=seed, noise="gaussian", **kw)
            times.append(time.perf_counter() - t0)
        d = r.diagnostics
        tau = max(d["tau"].values())
        print(f"{label}:\n  wall time {min(times):.2f} s best, {sorted(times)[1]:.2f} s median of 3 "
              f"(goal <= 3 s); last run: {d['n_steps']} steps x {d['n_walkers']} walkers, "
              f"N/tau = {d['n_steps'] / tau:.0f}, ESS bulk T0 {r.summary.loc['T0', 'ess_bulk']:.0f}, "
              f"K_A {r.summary.loc['K_A', 'ess_bulk']:.0f}, max R-hat {r.summary['r_hat'].max():.3f}")


def ar1() -> None:
    import numpy as np

    from bayes_ves.inference.config import ModelSpec
    from bayes_ves.inference.sampling import posterior_for

    curve = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6,
                           noise_sd=20e-12, ar1_rho=0.9, rng=7)
    costs = {}
    models = ("gaussian", "ar1", "gp", "gp_ripple")
    for noise in models:
        lp = posterior_for(curve, ModelSpec(radius=11.4e-6, noise=noise))
        v = {"T0": 7.6e-4, "K_A": 0.026, "d0": 0.0, "sigma": 2e-11, "baseline": 0.0, "rho": 0.9,
             "gp_sigma": 1e-10, "gp_length": 3e-7, "ripple_sigma": 3e-11, "ripple_period": 1.5e-6, "ripple_q": 10.0}
        th = lp.pack(v) + np.zeros((32, lp.ndim))
        assert np.all(np.isfinite(lp(th)))
        n = 200 if noise in ("gaussian", "ar1") else 20
        t0 = time.perf_counter()
        for _ in range(n):
            lp(th)
        costs[noise] = (time.perf_counter() - t0) / n
    print("one log-posterior call, 32 walkers x 2000 points: "
          + ", ".join(f"{m} {costs[m] * 1e3:.3f} ms ({costs[m] / costs['gaussian']:.2f}x)" for m in models))
    times = {}
    for noise in ("gaussian", "ar1"):
        t0 = time.perf_counter()
        r = fit(curve, seed=1, noise=noise)
        times[noise] = time.perf_counter() - t0
        print(f"  converged fit of an AR(1) curve with noise={noise}: {times[noise]:.2f} s, "
              f"{r.diagnostics['n_steps']} steps, K_A sd {r.summary.loc['K_A', 'sd']:.2g} N/m")
    print(f"AR(1) fit / white fit wall time: {times['ar1'] / times['gaussian']:.2f}x (goal <= 3x)")


def gp() -> None:
    wavy = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6,
                          noise_sd=20e-12, waves_sd=100e-12, waves_length=0.3e-6, rng=8)
    for noise in ("gaussian", "gp"):
        t0 = time.perf_counter()
        r = fit(wavy, seed=1, noise=noise, max_steps=60000)
        d = r.diagnostics
        print(f"  converged fit of a wavy curve (SE waves 100 pN, 0.3 um) with noise={noise}: "
              f"{time.perf_counter() - t0:.1f} s, {d['n_steps']} steps (max tau {max(d['tau'].values()):.0f}, "
              f"converged {d['converged']}), K_A {r.summary.loc['K_A', 'mean']:.4g} sd "
              f"{r.summary.loc['K_A', 'sd']:.2g} N/m (truth 0.026)")


def paths(n_curves: int = 10, only: str = "") -> None:
    import numpy as np

    from bayes_ves.curves.simulate import simulate_real_like

    configs = {
        "white, 2000 points, radius known": ({"noise": "gaussian"}, lambda k: simulate_curve(
            T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6, noise_sd=20e-12, d0=120e-9,
            rng=100 + k)),
        "white, 2000 points, radius unknown": ({"noise": "gaussian", "radius": None}, lambda k: simulate_curve(
            T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6, noise_sd=20e-12, d0=120e-9,
            rng=200 + k)),
        "AR(1), 2000 points": ({"noise": "ar1"}, lambda k: simulate_curve(
            T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6, noise_sd=20e-12, d0=120e-9,
            ar1_rho=0.9, rng=300 + k)),
        "GP, 5000 points (real-like)": ({"noise": "gp"}, lambda k: simulate_real_like(400 + k)),
        "GP, 5000 points (real-like), radius unknown": ({"noise": "gp", "radius": None},
                                                        lambda k: simulate_real_like(400 + k)),
        # the default noise model on the white configuration's clean curves
        "GP, 2000 points (clean), radius known": ({"noise": "gp"}, lambda k: simulate_curve(
            T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6, noise_sd=20e-12, d0=120e-9,
            rng=100 + k)),
    }
    warnings.simplefilter("ignore")
    fit(configs["white, 2000 points, radius known"][1](0), seed=0, max_steps=300)      # warm-up
    for label, (kw, make) in configs.items():
        if only and only not in label:
            continue
        t_auto, t_mc, took, t_tree = [], [], [], []
        for k in range(n_curves):
            c = make(k)
            t0 = time.perf_counter()
            r = fit(c, seed=k, method="auto", **kw)
            t_auto.append(time.perf_counter() - t0)
            took.append(r.diagnostics["method"]["method"] != "emcee")
            t0 = time.perf_counter()
            _ = r.datatree                  # what a fit leaves to first use: arviz groups, predictive, pointwise LL
            t_tree.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            fit(c, seed=k, method="emcee", **kw)
            t_mc.append(time.perf_counter() - t0)
        a, m = float(np.median(t_auto)), float(np.median(t_mc))
        print(f"{label}: auto {a * 1e3:.0f} ms, emcee {m * 1e3:.0f} ms (median of {n_curves}); auto/emcee "
              f"{a / m:.2f}; deterministic path taken on {sum(took)}/{n_curves}; the result's first use of its "
              f"DataTree (arviz groups, posterior predictive, pointwise log-likelihood) {np.median(t_tree) * 1e3:.0f} "
              "ms more", flush=True)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["paths"]:
        paths(int(sys.argv[2]) if len(sys.argv) > 2 else 10, sys.argv[3] if len(sys.argv) > 3 else "")
    else:
        if sys.argv[1:] != ["noise"]:
            main()
        ar1()
        gp()
