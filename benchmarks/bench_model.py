"""Benchmark: evaluate F, G, Q of the 50-state SIGN-III model along the C-130A flight.

Prints the median time to evaluate the structured model matrices at 1 s
(28,951 samples), to expand them to a dense (N, 50, 50) stack, and, as a
baseline measured in the same run, a per-sample Python loop over the same
evaluation (one sample per call) extrapolated from 500 samples.

    python benchmarks/bench_model.py [--repeats 5]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import median_time

from covins.models import load_model
from covins.profile import fly, load_mission
from covins.profile.export import output_times



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    model = load_model("sign3")
    flight = fly(load_mission("c130a"))
    traj = flight.sample(output_times(flight.duration, 1.0))
    n = len(traj)
    t_eval = median_time(lambda: model.evaluate(traj), args.repeats)
    matrices = model.evaluate(traj)
    t_dense = median_time(matrices.dense, args.repeats)
    sub = flight.sample(traj.time[:500])
    singles = [flight.sample(np.array([t])) for t in sub.time]
    t_loop = median_time(lambda: [model.evaluate(s) for s in singles], 3) * n / len(singles)
    print(f"SIGN-III (50 states) along C-130A at 1 s: {n:,d} samples")
    print(f"  evaluate F (structured), G = I, q:  {t_eval * 1e3:8.1f} ms "
          f"({n / t_eval:,.0f} samples/s)")
    print(f"  expand to dense F (N, 50, 50):     {t_dense * 1e3:8.1f} ms")
    print(f"  baseline, per-sample loop:         {t_loop * 1e3:8.1f} ms (extrapolated)")
    print(f"  ratio loop / vectorised:           {t_loop / t_eval:8.0f}x")


if __name__ == "__main__":
    main()
