"""Benchmark: the 50-state SIGN-III covariance along the whole C-130A flight, 1 s output.

Measured in one run (medians of --repeats, after one warm-up call that also
compiles the numba kernel):

- covins.propagate, total covariance only, and with the full per-source budget;
- the whole `c130a-total` study (run_study: the propagation with budget, every
  output at every second, CEP included, the budget, elasticity and what-if
  tables), what ``covins run c130a-total`` computes before writing files;
- baseline (a), the straightforward implementation: a dense 100 x 100 Van Loan
  expm (scipy.linalg.expm) per 1 s step, P = Phi P Phi' + Qd, and the budget by
  re-running the whole propagation once per source; timed on the first 600
  steps and scaled by the number of steps and runs;
- baseline (b): scipy solve_ivp (DOP853, rtol 1e-10) on the Lyapunov ODE
  P' = F P + P F' + Q over the first 600 s, scaled to the flight's duration.

    python benchmarks/bench_covariance.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import median_time
from scipy.integrate import solve_ivp

from covins.covariance.discretize import van_loan
from covins.covariance.propagate import propagate
from covins.models import initial_covariance, load_model
from covins.profile import fly, load_mission
from covins.study import load_study, run_study



def dense_van_loan(model, flight, steps: int) -> float:
    """Seconds for ``steps`` 1-s steps of the dense Van Loan recursion."""
    traj = flight.sample(np.array([0.0]))
    P = initial_covariance(model, traj)
    start = time.perf_counter()
    for k in range(steps):
        m = model.evaluate(flight.sample(np.array([k + 0.5])))
        phi, qd = van_loan(m.dense()[0], np.diag(m.noise[0]), 1.0)
        P = phi @ P @ phi.T + qd
    return time.perf_counter() - start


def lyapunov_ivp(model, flight, window: float) -> float:
    """Seconds for solve_ivp on P' = F P + P F' + Q over [0, window]."""
    n = model.layout.size
    P0 = initial_covariance(model, flight.sample(np.array([0.0])))

    def rhs(t, p):
        m = model.evaluate(flight.sample(np.array([t])))
        F, P = m.dense()[0], p.reshape(n, n)
        return (F @ P + P @ F.T + np.diag(m.noise[0])).ravel()

    start = time.perf_counter()
    for phase in flight.phases:
        if phase.t0 >= window:
            break
        sol = solve_ivp(rhs, (phase.t0, min(phase.t1, window)), P0.ravel(), method="DOP853",
                        rtol=1e-10, atol=1e-30)
        P0 = sol.y[:, -1].reshape(n, n)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    model = load_model("sign3")
    flight = fly(load_mission("c130a"))
    times = np.append(np.arange(0.0, flight.duration, 1.0), flight.duration)
    warm = propagate(model, flight, times[:100], budget=True)      # compile the kernel
    del warm
    t_total = median_time(lambda: propagate(model, flight, times, budget=False), args.repeats)
    t_budget = median_time(lambda: propagate(model, flight, times, budget=True), args.repeats)
    study = load_study("c130a-total")
    t_study = median_time(lambda: run_study(study), args.repeats)
    result = propagate(model, flight, times, budget=True)
    n_steps, n_sources = result.steps, len(result.sources)
    probe = 600
    t_dense = dense_van_loan(model, flight, probe) / probe
    dense_total = t_dense * n_steps
    dense_budget = dense_total * (1 + n_sources)
    window = 600.0
    t_ivp = lyapunov_ivp(model, flight, window) * flight.duration / window
    print(f"SIGN-III ({model.layout.size} states), C-130A {flight.duration:.1f} s, "
          f"{times.size:,d} outputs at 1 s, {n_steps:,d} internal steps, {n_sources} sources")
    print(f"  covins propagate, total only:        {t_total:8.2f} s (median of {args.repeats})")
    print(f"  covins propagate, with full budget:  {t_budget:8.2f} s")
    print(f"  the c130a-total study (run_study):   {t_study:8.2f} s")
    print(f"  (a) dense Van Loan expm per step:    {dense_total:8.1f} s "
          f"({t_dense * 1e3:.2f} ms/step x {n_steps:,d} steps, from {probe} steps)")
    print(f"  (a) with budget by re-running:       {dense_budget:8.1f} s (x {1 + n_sources} runs)")
    print(f"  (b) solve_ivp Lyapunov ODE:          {t_ivp:8.1f} s (from the first {window:.0f} s)")
    print(f"  ratio (a) / covins, total:           {dense_total / t_total:8.0f}x")
    print(f"  ratio (a) / covins, with budget:     {dense_budget / t_budget:8.0f}x")
    print(f"  ratio (b) / covins, total:           {t_ivp / t_total:8.0f}x")


if __name__ == "__main__":
    main()
