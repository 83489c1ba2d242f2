"""Forward model: cost per point for 32 parameter sets x 2000 depths, and the speed-up
over the exact solver on the same work (goals: <= 15 ns per point, <= 1 ms per call,
>= 1000x).

    python benchmarks/bench_forward.py
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time

from bayes_ves import (
    Cone,
    FlatPlate,
    Sphere,
    compiled,
    force_curve,
    solve_shape,
)
from bayes_ves.physics.forward import (
    ForwardModel,
    _angle_table,
    _table,
)


def accuracy_report() -> None:
    """Worst relative force error against the exact solver at random depths off the nodes."""
    rng = np.random.default_rng(0)
    Rv = 10e-6
    for ind in (Cone(18), Cone(70), FlatPlate(), Sphere(3e-6)):
        fm = ForwardModel(ind)
        xmax = fm.max_depth(Rv) / Rv
        x = np.sort(np.exp(rng.uniform(np.log(1e-12), np.log(xmax), 4000)))
        f = fm.force(x * Rv, 3e-4, 0.1, Rv)
        err = np.abs(f / solve_shape(x * Rv, radius=Rv, indenter=ind).force(3e-4, 0.1) - 1)
        k = int(np.argmax(err))
        print(f"accuracy {ind!r:32s}: worst relative error {err[k]:.2e} at x = {x[k]:.4g} (goal <= 1e-7)")


def main() -> None:
    print(f"numba kernels: {'yes' if compiled.enabled() else 'no (numpy path)'}")
    accuracy_report()
    W, N = 32, 2000
    rng = np.random.default_rng(0)
    Rv = 11.4e-6
    depth = np.linspace(-0.5e-6, 6e-6, N)
    d0 = rng.normal(0, 1e-7, W)
    T0 = 10 ** rng.uniform(-4, -3, W)
    K_A = 10 ** rng.uniform(-2, -0.5, W)

    _table.cache_clear()
    t0 = time.perf_counter()
    fm = ForwardModel(Cone(18))
    build = time.perf_counter() - t0
    print(f"build ForwardModel(Cone(18)): {build * 1e3:.1f} ms (goal <= 200 ms)")

    def call():
        return fm.force(depth, T0, K_A, Rv, shift=d0)

    t_fm = best_time(call, repeat=20, number=5)
    print(f"force, {W} x {N}: {t_fm * 1e3:.3f} ms per call, {t_fm / (W * N) * 1e9:.2f} ns per point "
          "(goals <= 1 ms, <= 15 ns)")

    def exact():
        for w in range(W):
            d = np.clip(depth - d0[w], 0, None)
            force_curve(d, T0=T0[w], K_A=K_A[w], radius=Rv, indenter=Cone(18))

    t_ex = best_time(exact, repeat=3)
    print(f"exact solver on the same work: {t_ex * 1e3:.1f} ms; speed-up {t_ex / t_fm:.0f}x (goal >= 1000x)")

    _angle_table.cache_clear()
    t0 = time.perf_counter()
    fa = ForwardModel(Cone(18), half_angle_range_deg=(10, 40))
    print(f"build the half-angle table 10-40°: {(time.perf_counter() - t0) * 1e3:.0f} ms")
    theta = rng.uniform(12, 30, W)
    t_a = best_time(lambda: fa.force(depth, T0, K_A, Rv, shift=d0, half_angle_deg=theta),
                    repeat=20, number=5)
    print(f"force with a half-angle per set, {W} x {N}: {t_a * 1e3:.3f} ms per call, "
          f"{t_a / (W * N) * 1e9:.2f} ns per point ({t_a / t_fm:.2f}x the fixed-angle model)")


if __name__ == "__main__":
    main()
