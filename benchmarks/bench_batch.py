"""Batch benchmark: throughput of fit_many on 1 and 2 worker processes (goal: >= 1.8x), and a study
at scale: 100 real-like vesicles fitted with the default settings on 2 processes, then pooled
(goal: <= 5 min end to end).

Part 1 - 8 simulated 1000-point curves, in curves per minute on 1 and 2 workers.

Part 2 - 100 curves from :func:`bayes_ves.curves.simulate.simulate_real_like` (5000 points, slow waves of
0.5 % of the peak, drift, the radius measured to 10 %), fitted by ``fit_many(..., jobs=2)`` with
the library's defaults (noise, method, priors), then pooled into two groups of 50 (two-stage, the
default sampler).  Printed: the wall time of each stage and in all, which path computed the
fits (the manifest's ``method`` column), how many fits carry flags, and how many 90 % intervals of T0 and
K_A hold the truth (with the binomial 95 % band).  The default noise model is the Gaussian process, the one
calibrated on such curves (``bench_real_like.py``).

    python benchmarks/bench_batch.py              # both parts
    python benchmarks/bench_batch.py --study 20   # a quicker study
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from scipy.stats import binom  # noqa: E402

from bayes_ves import load_result, pool, simulate_real_like  # noqa: E402
from bayes_ves.batch.run import fit_many  # noqa: E402
from bayes_ves.curves.simulate import simulate_curve  # noqa: E402
from bayes_ves.curves.text import save_text  # noqa: E402


def scaling(tmp: Path) -> None:
    paths = [save_text(simulate_curve(T0=6e-4, K_A=0.02 + 0.01 * k, radius=11e-6, n_points=1000, rng=k),
                       tmp / f"c{k}.csv") for k in range(8)]
    fit_many(paths[:2], out_dir=tmp / "warm", jobs=2)          # warm the numba cache and imports
    rates = {}
    for jobs in (1, 2):
        t0 = time.perf_counter()
        rows = fit_many(paths, out_dir=tmp / f"j{jobs}", jobs=jobs, resume=False)
        dt = time.perf_counter() - t0
        assert all(r["status"] == "done" for r in rows)
        rates[jobs] = len(paths) / dt * 60
        print(f"{jobs} worker(s): {dt:.1f} s for {len(paths)} curves = {rates[jobs]:.1f} curves per minute")
    print(f"speed-up 1 -> 2 workers: {rates[2] / rates[1]:.2f}x (goal >= 1.8x; {os.cpu_count()} CPUs here)")


def study(tmp: Path, n: int) -> None:
    curves = [simulate_real_like(3000 + k) for k in range(n)]
    paths = [save_text(c, tmp / f"v{k:03d}.csv") for k, c in enumerate(curves)]
    t0 = time.perf_counter()
    rows = fit_many(paths, out_dir=tmp / "study", jobs=2, progress=False)
    t_fit = time.perf_counter() - t0
    status = collections.Counter(r["status"] for r in rows)
    methods = collections.Counter(str(getattr(r.get("method"), "value", r.get("method") or "?")) for r in rows)
    flagged = sum(1 for r in rows if r.get("flags"))
    print(f"study: {n} real-like vesicles (5000 points) fitted on 2 processes in {t_fit:.1f} s "
          f"({t_fit / n:.2f} s a curve); status {dict(status)}; paths {dict(methods)}; {flagged} with flags")
    t1 = time.perf_counter()
    done = [k for k, r in enumerate(rows) if r["status"] == "done"]
    results = [load_result(tmp / "study" / f"{rows[k]['name']}.nc") for k in done]
    labels = ["bare" if k % 2 == 0 else "actin" for k in range(len(results))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pooled = pool(results, labels)
    t_pool = time.perf_counter() - t1
    print(f"study: pooled {len(results)} vesicles in {t_pool:.1f} s; {pooled.sampler_text()}")
    cover = {name: sum(int(r.summary.loc[name, "q05"] <= curves[k].truth[name] <= r.summary.loc[name, "q95"])
                       for k, r in zip(done, results, strict=True)) for name in ("T0", "K_A")}
    lo, hi = (int(x) for x in binom.interval(0.95, len(done), 0.9))
    noise = collections.Counter(r.settings["noise"] for r in results)
    print(f"study: noise {dict(noise)}; 90 % intervals holding the truth: T0 {cover['T0']} and K_A {cover['K_A']} "
          f"of {len(done)} (binomial 95 % band {lo}-{hi})")
    total = t_fit + t_pool
    print(f"study: {total:.1f} s end to end = {total / 60:.2f} min (goal <= 5 min)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=int, default=100, help="vesicles in the study (default 100; 0: skip)")
    ap.add_argument("--no-scaling", action="store_true", help="skip the 1-vs-2 worker comparison")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.no_scaling:
            scaling(tmp)
        if args.study:
            study(tmp, args.study)


if __name__ == "__main__":
    main()
