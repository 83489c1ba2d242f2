"""Timing helper for the benchmark scripts: best of several repeats."""

import time

__all__ = ["best_time"]


def best_time(fn, *, repeat: int = 7, number: int = 1) -> float:
    """Best wall time [s] of ``number`` calls of ``fn``, over ``repeat`` repeats."""
    fn()  # warm caches
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best
