"""Timing helper shared by the benchmarks: best of several repeats, interleaved."""

from __future__ import annotations

import time


def best_of(func, repeat: int = 5, number: int = 1) -> float:
    """Smallest wall time of ``number`` calls of ``func`` over ``repeat`` repeats, in seconds per call."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - start) / number)
    return best


def ratio(candidate, baseline, repeat: int = 5, number: int = 1) -> tuple[float, float, float]:
    """(t_candidate, t_baseline, t_candidate / t_baseline), the two interleaved repeat by repeat."""
    tc = tb = float("inf")
    for _ in range(repeat):
        tc = min(tc, best_of(candidate, 1, number))
        tb = min(tb, best_of(baseline, 1, number))
    return tc, tb, tc / tb
