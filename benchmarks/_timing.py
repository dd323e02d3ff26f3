"""Shared by the benchmark scripts: the median wall time of repeated calls."""

from __future__ import annotations

import statistics
import time


def median_time(func, repeats: int) -> float:
    """Median over ``repeats`` calls of func() of the wall time, s."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def paired_times(func, baseline, repeats: int) -> tuple[float, float, float]:
    """func() and baseline() timed alternately ``repeats`` times: the median
    wall time of each, s, and the median of the per-pair ratios (the ratio
    holds better than either time where the machine's speed drifts)."""
    t, b = [], []
    for _ in range(repeats):
        b.append(median_time(baseline, 1))
        t.append(median_time(func, 1))
    return (statistics.median(t), statistics.median(b),
            statistics.median(x / y for x, y in zip(t, b)))
