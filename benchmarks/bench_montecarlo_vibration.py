"""Benchmark: the seed's sinusoidal-series vibration Monte Carlo, compiled.

20 runs of the C-130A vibration (nine tones per axis, RK4 at 1 kHz) driving
the navigation core through the g^2 gyro terms, for 15 minutes at rest (the
seed's 4 CPU hours on a CDC Cyber 74) and, unless --short, for the whole
8-hour C-130A flight (the seed's estimated 10 days). The seed's cost, 1.5 CPU
s per mission second per run, is the baseline.

Then the single-rate method (``--vibration single-rate``: the whole model at
1 kHz with the vibration in every specific-force term) against the split
(slow model at 1 s plus the series) in the same run, on vibration-15min
shortened to ``--window`` seconds (default 120), first as the study has it
(the g^2 terms only) and then with every source of the SIGN-III model on:
CPU time, runs x seconds of flight per CPU second, and the ratio.

    python benchmarks/bench_montecarlo_vibration.py [--runs 20] [--short] [--window 120]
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
    parser.add_argument("--window", type=float, default=120.0,
                        help="seconds of the single-rate comparison (default 120)")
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
    single_rate_against_split(args.runs, args.window)


def single_rate_against_split(runs: int, window: float) -> None:
    """CPU cost of the single-rate method and of the split, same runs, same window."""
    import tempfile
    from pathlib import Path

    from covins.montecarlo.runner import (McSpec, _prepared, _series_samples,
                                          _single_rate_samples)

    every = ('sources.only=["initial position", "initial velocity", "gyro drift", '
             '"gyro g-sensitivity", "gyro g^2-sensitivity", "gyro scale factor", '
             '"gyro misalignment", "accelerometer bias", "accelerometer scale factor", '
             '"accelerometer misalignment", "baro", "gravity"]')
    with tempfile.TemporaryDirectory() as folder:
        mission = Path(folder) / "rest.toml"
        mission.write_text(f"""[mission]
name = "rest {window:g} s"
[start]
latitude = "35 deg"
longitude = "-90 deg"
heading = "0 deg"
speed = "0 kt"
[[segment]]
duration = "{window:g} s"
maneuver = "straight"
""")
        base = (f'study.mission="{mission}"',)
        for label, sets in (("g^2 terms only", base), ("every source", base + (every,))):
            spec = McSpec("vibration-15min", sets, runs, 1, 1.0, window, runs)
            study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
            _single_rate_samples(study, times[:1], spec, 0)        # compile outside the timing
            cpu = {}
            for method, run in (("split", _series_samples), ("single-rate", _single_rate_samples)):
                start = time.process_time()
                run(study, times, spec, 0)
                cpu[method] = time.process_time() - start
            n = study.model.layout.size
            for method, seconds in cpu.items():
                print(f"vibration-15min, {window:g} s, {label:15s} ({n} states) {method:12s} "
                      f"{runs} runs: {seconds:6.2f} CPU s, "
                      f"{runs * window / seconds:8,.0f} run-seconds of flight per CPU s")
            print(f"  single-rate / split: {cpu['single-rate'] / cpu['split']:.2f} x the CPU time")


if __name__ == "__main__":
    main()
