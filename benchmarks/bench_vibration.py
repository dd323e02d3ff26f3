"""Benchmark: the exact covariance of the vibration studies.

Prints the median time of `vibration-15min` (at rest, 15 min, 1 s output)
and `c130a-vibration` (the whole flight, 1 s output) for each phase model,
and, as the baseline, the seed's cost: 1.5 CPU s per mission second per run
for its sinusoidal series on a CDC Cyber 74 (20 runs). For fixed phases it
also times the oscillatory terms in their end-point form (the flight bound
to covins.vibration.oscillatory.oscillatory_phi_b, exact inside maneuvers),
relative to the mid-step form measured in the same run.

    python benchmarks/bench_vibration.py [--repeats 3] [--phases fixed]
"""

from __future__ import annotations

import argparse
import functools

from _timing import median_time

import covins.vibration.oscillatory as oscillatory
from covins.study import load_study, run_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--phases", nargs="+", default=["fixed", "uniform", "diffusing"])
    args = parser.parse_args()
    run_study(load_study("vibration-15min"))                    # warm-up (numba)
    mid_step = oscillatory.oscillatory_phi_b
    for name, seconds in (("vibration-15min", 900.0), ("c130a-vibration", 28950.5)):
        for phases in args.phases:
            study = load_study(name, [f'vibration.phases="{phases}"'])
            t = median_time(lambda: run_study(study), args.repeats)  # noqa: B023
            seed = 1.5 * seconds * 20
            print(f"{name:16s} {phases:9s} {t:7.3f} s   (seed, 20 runs: {seed:9,.0f} CPU s;"
                  f" ratio {seed / t:,.0f}x)")
            if phases == "fixed":
                oscillatory.oscillatory_phi_b = functools.partial(mid_step, flight=study.flight)
                try:
                    t_end = median_time(lambda: run_study(study), args.repeats)  # noqa: B023
                finally:
                    oscillatory.oscillatory_phi_b = mid_step
                print(f"{name:16s} {'fixed, end-point form':9s} {t_end:7.3f} s   "
                      f"({t_end / t:.2f} x the mid-step form)")


if __name__ == "__main__":
    main()
