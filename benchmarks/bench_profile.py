"""Benchmark: generate the C-130A mission at 1 s and at 0.01 s.

Prints the time to fly the mission (plan phases and integrate the position),
the time to sample it, and samples per second, as medians over repeats.
The baseline, measured in the same run, samples the same flight one time at
a time in a Python loop (what a per-sample generator would do); the ratio is
the speed-up of vectorised sampling.

    python benchmarks/bench_profile.py [--repeats 5]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import median_time

from covins.profile import fly, load_mission
from covins.profile.export import output_times



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    mission = load_mission("c130a")
    t_fly = median_time(lambda: fly(mission), args.repeats)
    flight = fly(mission)
    print(f"fly C-130A (plan + integrate position): {t_fly * 1e3:8.1f} ms (median of {args.repeats})")
    rates = {}
    for step in (1.0, 0.01):
        times = output_times(flight.duration, step)
        reps = args.repeats if step >= 1 else max(1, args.repeats // 2)
        t = median_time(lambda: flight.sample(times), reps)
        rates[step] = times.size / t
        print(f"sample at {step:5.2f} s: {times.size:>9,d} samples in {t:7.3f} s "
              f"-> {times.size / t:12,.0f} samples/s")
    loop_times = output_times(flight.duration, 1.0)[:: max(1, int(flight.duration) // 2000)]
    t_loop = median_time(lambda: [flight.sample(np.array([t])) for t in loop_times], 3)
    loop_rate = loop_times.size / t_loop
    print(f"baseline, one sample per call in a Python loop: {loop_rate:12,.0f} samples/s")
    for step, rate in rates.items():
        print(f"ratio vectorised/loop at {step:5.2f} s: {rate / loop_rate:8.0f}x")


if __name__ == "__main__":
    main()
