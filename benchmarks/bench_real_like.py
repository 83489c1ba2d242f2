"""Real-like curves: convergence, wall time and calibration of the default fits, one core.

Curves from :func:`bayes_ves.curves.simulate.simulate_real_like` (5000 points; three smooth waves of
0.5 % of the peak force with wavelengths of 1-3 µm - sums of sinusoids, not a Gaussian process;
a linear drift of 0.3 % of the peak; 4 pN white noise; the radius "measured" to 10 %), each fitted
with the defaults the checks advise:

* ``noise="gp"`` (the default), ``noise="gaussian"`` and ``noise="ar1"`` with the measured radius
  (normal prior, sd 10 %);
* the same with the radius unknown (log-uniform 2-50 µm).

Printed per configuration: the fraction converged by the rule (R-hat <= 1.01, ESS >= 400,
N >= 50 tau, tau stable), the median and largest wall time per curve, and how often the 90 %
intervals of T0 and K_A cover the truth (binomial 95 % band for n curves).  Then the white fit of
a clean 2000-point curve, with the amplitudes integrated out (the default) and sampled (as
before), and their ratio - measured in this run.

    python benchmarks/bench_real_like.py            # 40 curves per configuration (hours on one core)
    python benchmarks/bench_real_like.py --n 8      # a quick look
    python benchmarks/bench_real_like.py --only gp-known
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from bayes_ves import fit, simulate_curve, simulate_real_like  # noqa: E402

CONFIGS = {
    "gp-known": ("gp", True),                   # the default noise model
    "gaussian-known": ("gaussian", True),       # white noise, for the coverage table
    "ar1-known": ("ar1", True),
    "gp-unknown": ("gp", False),
    "ar1-unknown": ("ar1", False),
}


def _binomial_band(n: int, p: float = 0.9) -> tuple[int, int]:
    from scipy.stats import binom

    return int(binom.ppf(0.025, n, p)), int(binom.ppf(0.975, n, p))


def run_config(name: str, n: int, first_seed: int = 1000) -> dict:
    noise, known = CONFIGS[name]
    times, conv, cover = [], [], {"T0": [], "K_A": []}
    for i in range(n):
        curve = simulate_real_like(first_seed + i)
        kw = {"radius": curve.radius, "radius_sd": curve.radius_sd} if known else {"radius": None}
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = fit(curve, noise=noise, seed=i, **kw)
        times.append(time.perf_counter() - t0)
        d = r.diagnostics
        conv.append(bool(d["converged"]))
        for p in cover:
            q05, q95 = r.summary.loc[p, "q05"], r.summary.loc[p, "q95"]
            cover[p].append(bool(q05 <= curve.truth[p] <= q95))
        kept = ",".join(d["linear"].get("kept_sampled") or [])
        exact = d["linear"].get("by_quadrature")
        tmax = max((t for t in d["tau"].values() if t), default=math.nan)
        print(f"  {name} {i + 1:2d}/{n}: {times[-1]:6.1f} s, converged {conv[-1]}, {d['n_steps']} steps, "
              f"tau max {tmax:.0f}, path {d['method']['method']}, amplitudes {d['linear']['method']}"
              f"{f' ({kept} sampled)' if kept else ''}{f' ({exact} by quadrature)' if exact else ''}"
              f", T0 covered {cover['T0'][-1]}, K_A covered {cover['K_A'][-1]}"
              f"{'' if conv[-1] else ' - ' + d['failed'][:60]}", flush=True)
    return {"times": np.array(times), "converged": np.array(conv), "cover": {k: np.array(v) for k, v in cover.items()}}


def white_clean() -> tuple[float, float]:
    curve = simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=2000, max_depth_m=6e-6,
                           noise_sd=20e-12, d0=120e-9, rng=2015)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit(curve, seed=0, noise="gaussian")                 # warm-up: imports, JIT, tables
        out = []
        for linear in ("integrate", "sample"):
            best = math.inf
            for seed in (1, 2, 3):
                from bayes_ves.inference.config import ModelSpec, SamplerSettings
                from bayes_ves.inference.sampling import fit_spec

                t0 = time.perf_counter()
                fit_spec(curve, ModelSpec(radius=11.4e-6, noise="gaussian"), SamplerSettings(linear=linear),
                         seed=seed)
                best = min(best, time.perf_counter() - t0)
            out.append(best)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40, help="curves per configuration (default 40)")
    ap.add_argument("--only", choices=tuple(CONFIGS), action="append", help="run only these configurations")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit(simulate_real_like(0, n_points=500), noise="gp", seed=0, max_steps=200)    # warm-up
    integ, sampled = white_clean()
    print(f"white fit, clean 2000-point curve: {integ:.2f} s integrated vs {sampled:.2f} s sampled "
          f"(ratio {sampled / integ:.2f}; goal <= 1 s)", flush=True)
    results = {}
    for name in args.only or CONFIGS:
        results[name] = run_config(name, args.n)
    lo, hi = _binomial_band(args.n)
    print(f"\nreal-like curves, {args.n} per configuration (5000 points; 90 % intervals should cover "
          f"{lo}-{hi} of {args.n}):")
    print(f"{'configuration':<13} {'converged':>10} {'median s':>9} {'max s':>7} {'T0 cover':>9} {'K_A cover':>10}")
    for name, r in results.items():
        print(f"{name:<13} {r['converged'].mean():>9.0%} {np.median(r['times']):>9.1f} {r['times'].max():>7.1f} "
              f"{int(r['cover']['T0'].sum()):>5d}/{args.n:<3d} {int(r['cover']['K_A'].sum()):>6d}/{args.n:<3d}")
    print("goals: every configuration converged (or fallen back to emcee and converged) >= 97 %; the GP's "
          "coverage in the band")


if __name__ == "__main__":
    main()
