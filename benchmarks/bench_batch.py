"""Batch benchmark: throughput of fit_many on 1 and 2 worker processes (goal: >= 1.8x),
in curves per minute, for 8 simulated 1000-point curves.

    python benchmarks/bench_batch.py
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from bayes_ves.batch import fit_many  # noqa: E402
from bayes_ves.data import save_text  # noqa: E402
from bayes_ves.simulate import simulate_curve  # noqa: E402


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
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


if __name__ == "__main__":
    main()
