"""Benchmark: Monte Carlo of the 50-state SIGN-III model over the whole C-130A flight.

Runs the sampling simulator (RK4 at a 2 s step, noise at each step's
midpoint) for --runs runs on all local cores, in batches of --batch-size,
and prints the wall time, runs per second and, as the baseline measured in
the same run, the cost of the same runs one at a time (batches of 1)
extrapolated from a few runs.

    python benchmarks/bench_montecarlo.py [--runs 1000] [--batch-size 100]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from covins.montecarlo.runner import McSpec, run_batches, run_batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=100)
    parser.add_argument("--executor", default="local")
    args = parser.parse_args()
    spec = McSpec("c130a-total", (), args.runs, 1, 2.0, 600.0, args.batch_size)
    single = McSpec("c130a-total", (), 4, 1, 2.0, 600.0, 1)
    run_batch(single, 0)                                   # warm-up: study, caches
    start = time.perf_counter()
    for b in range(single.batches):
        run_batch(single, b)
    per_run_single = (time.perf_counter() - start) / single.runs
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        run_batches(spec, Path(tmp), args.executor)
        wall = time.perf_counter() - start
    print(f"SIGN-III (50 states), C-130A 28,950.5 s at a 2 s step: {args.runs} runs, "
          f"batches of {args.batch_size}, executor {args.executor}")
    print(f"  wall time:                        {wall:8.1f} s ({args.runs / wall:.1f} runs/s)")
    print(f"  baseline, one run per batch:      {per_run_single * args.runs:8.1f} s on one core "
          f"({per_run_single:.3f} s/run, from {single.runs} runs)")
    print(f"  ratio baseline / batched:         {per_run_single * args.runs / wall:8.1f}x")


if __name__ == "__main__":
    main()
