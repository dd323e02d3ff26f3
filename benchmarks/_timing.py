"""Shared by the benchmark scripts: the median wall (and CPU) time of repeated calls."""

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


def paired_times(func, baseline, repeats: int) -> tuple[float, float, float, float]:
    """func() and baseline() timed alternately ``repeats`` times: the median
    wall time of each, s, the median of the per-pair ratios (the ratio
    holds better than either time where the machine's speed drifts), and the
    median CPU time of func() (process time of all its threads, s: steadier
    than the wall time on a shared machine, and above it where threads overlap)."""
    t, b, cpu = [], [], []
    for _ in range(repeats):
        b.append(median_time(baseline, 1))
        start = time.process_time()
        t.append(median_time(func, 1))
        cpu.append(time.process_time() - start)
    return (statistics.median(t), statistics.median(b),
            statistics.median(x / y for x, y in zip(t, b)), statistics.median(cpu))
