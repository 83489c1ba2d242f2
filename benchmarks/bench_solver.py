"""Exact solver: time force_curve for 1000 depths (goal <= 20 ms).

    python benchmarks/bench_solver.py
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time

from bayes_ves import Cone, Sphere, force_curve, max_depth


def main() -> None:
    Rv = 11.4e-6
    for ind, label in ((Cone(18), "cone 18°"), (Sphere(2.5e-6), "sphere 2.5 µm")):
        depth = np.linspace(0, 0.9 * max_depth(radius=Rv, indenter=ind), 1000)
        t = best_time(lambda d=depth, i=ind: force_curve(d, T0=7.6e-4, K_A=0.026, radius=Rv, indenter=i))
        print(f"force_curve, 1000 depths, {label:14s}: {t * 1e3:7.2f} ms   "
              f"({t / 1000 * 1e6:.1f} µs per depth; goal 20 ms for the cone)")
    depth = np.geomspace(1e-6, 1.9, 1000) * Rv
    t = best_time(lambda: force_curve(depth, T0=7.6e-4, K_A=0.026, radius=Rv, indenter=Cone(18)))
    print(f"force_curve, 1000 depths from x = 1e-6 to 1.9 (log-spaced): {t * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
