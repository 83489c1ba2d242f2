"""Pooling benchmark: the bare-vs-actin example end to end (goal <= 2 min) and the pooling of
its 14 fitted vesicles alone (goal <= 10 s).

    python benchmarks/bench_pool.py
"""

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import bare_vs_actin


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        bare_vs_actin.main(Path(tmp))           # prints the fitting and pooling times itself
        total = time.perf_counter() - t0
    print(f"\nwhole example: {total:.1f} s (goal <= 120 s)")


if __name__ == "__main__":
    main()
