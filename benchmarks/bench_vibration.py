"""Benchmark: the exact covariance of the vibration studies.

Prints the median time of `vibration-15min` (at rest, 15 min, 1 s output)
and `c130a-vibration` (the whole flight, 1 s output) for each phase model;
as the baseline measured in the same run, the same study without vibration
(``vibration.model = "none"``: the same flight, steps and sources), timed
alternately with it, and the median of the per-pair ratios (steadier than
either time on a shared machine), the CPU time of the study (all threads);
and the seed's cost, 1.5 CPU s per mission second per run for its
sinusoidal series on a CDC Cyber 74 (20 runs). For
fixed phases it also times the model without the vibration in the core's
f^n x tilt coupling (``vibration_core=False``: the sensor columns'
oscillation only), to show what the sculling terms cost; for random
phases the study without the oscillations at the output times
(``OUTPUT_TERMS_TOL = None``), to show what they cost.

    python benchmarks/bench_vibration.py [--repeats 3] [--phases fixed]
"""

from __future__ import annotations

import argparse
import dataclasses

from _timing import median_time, paired_times

import covins.covariance.propagate as propagate_module
from covins.study import load_study, run_study


def _without_output_terms(study):
    tol = propagate_module.OUTPUT_TERMS_TOL
    propagate_module.OUTPUT_TERMS_TOL = None
    try:
        return run_study(study)
    finally:
        propagate_module.OUTPUT_TERMS_TOL = tol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--phases", nargs="+", default=["fixed", "uniform", "diffusing"])
    args = parser.parse_args()
    run_study(load_study("vibration-15min"))                    # warm-up (numba)
    for name, seconds in (("vibration-15min", 900.0), ("c130a-vibration", 28950.5)):
        for phases in args.phases:
            study = load_study(name, [f'vibration.phases="{phases}"'])
            bare_study = load_study(name, ['vibration.model="none"'])
            t, t0, ratio, cpu = paired_times(lambda: run_study(study),   # noqa: B023
                                             lambda: run_study(bare_study),  # noqa: B023
                                             args.repeats)
            seed = 1.5 * seconds * 20
            print(f"{name:16s} {phases:9s} {t:7.3f} s, CPU {cpu:6.3f} s   (no vibration"
                  f" {t0:6.3f} s, ratio {ratio:5.2f}; seed, 20 runs: {seed:9,.0f} CPU s,"
                  f" {seed / t:,.0f}x)")
            if phases == "fixed":
                bare = dataclasses.replace(study, model=dataclasses.replace(
                    study.model, vibration_core=False))
                t_bare = median_time(lambda: run_study(bare), args.repeats)  # noqa: B023
                print(f"{name:16s} {'fixed, no f^n x tilt':9s} {t_bare:7.3f} s   "
                      f"(with it: {t / t_bare:.2f} x)")
            else:
                t_out = median_time(lambda: _without_output_terms(study),  # noqa: B023
                                    args.repeats)
                print(f"{name:16s} {phases + ', no output-time terms':9s} {t_out:7.3f} s   "
                      f"(with them: {t / t_out:.2f} x)")


if __name__ == "__main__":
    main()
