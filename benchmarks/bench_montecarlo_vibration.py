"""Benchmark: the seed's sinusoidal-series vibration Monte Carlo, compiled.

20 runs of the C-130A vibration (nine tones per axis, RK4 at 1 kHz) driving
the navigation core through the g^2 gyro terms, for 15 minutes at rest (the
seed's 4 CPU hours on a CDC Cyber 74) and, unless --short, for the whole
8-hour C-130A flight (the seed's estimated 10 days). The seed's cost, 1.5 CPU
s per mission second per run, is the baseline.

    python benchmarks/bench_montecarlo_vibration.py [--runs 20] [--short]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from covins.montecarlo.vibration import simulate_vibration
from covins.study import load_study
from covins.vibration import load_environment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--short", action="store_true", help="only the 15-minute case")
    args = parser.parse_args()
    env = load_environment("c130a")
    cases = [("vibration-15min", 900.0)]
    if not args.short:
        cases.append(("c130a-vibration", 28950.0))
    warm = load_study("vibration-15min")
    simulate_vibration(warm.model, env, warm.flight, np.array([0.0, 1.0]), range(1), 0)
    for name, seconds in cases:
        study = load_study(name)
        times = np.arange(0.0, seconds + 1e-9, 60.0)
        start = time.perf_counter()
        simulate_vibration(study.model, env, study.flight, times, range(args.runs), 1)
        wall = time.perf_counter() - start
        seed = 1.5 * seconds * args.runs
        print(f"{name:16s} {args.runs} runs x {seconds:8.0f} s at 1 kHz: {wall:8.1f} s "
              f"(seed: {seed:10,.0f} CPU s; ratio {seed / wall:8,.0f}x)")


if __name__ == "__main__":
    main()
