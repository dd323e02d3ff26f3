"""Noise budgets of the random-walk and Markov states where F varies within the steps.

Oracle: the Lyapunov differential equation P' = F P + P F' + Q integrated by the
classical fourth-order Runge-Kutta method (a different family from the
propagator's Magnus exponentials and Gauss-Legendre noise quadrature) at steps of
at most 0.01 s, ending on every output time and phase boundary, F and q sampled
from the model one-sided in each phase (``flight.sample(t, phase=k)``: F has kinks
at the boundaries). Each noise source j lives in the subspace of the core and its
own state, so its contribution is the (n_c + 1)-square P of
P' = F_j P + P F_j' + q_j e e' from P = 0 (F_j = [[A, B_j], [0, d_j]]); the total is
the full 50-state P from the model's P0. The reference is converged: at 0.005 s it
moves by <= 2.8e-10 relative (every entry, both windows).

Windows: 60 s of two segments of the C-130A mission (covins.profile), each flown
from its own start state (position, heading, speed, flight-path angle on the
mission at the segment's start) with sign3 without ground alignment (the windows
start in flight):

- "Low-level leg 3" (t = 24,150.5 s on the mission): a coordinated turn left by
  135 deg at 0.5 g, roll-in 2.7 s, turning until 65.9 s; the gyro-drift and
  accelerometer-bias columns B = -+C_b^n turn with the aircraft;
- "Level off near 900 ft" (t = 22,890.5 s): pull-up from the -5.1 deg descent at
  0.25 g for 4.8 s, then level: the columns pitch, and f^n, the vertical speed and
  the ground speed (the gravity Markov states' decay and density) change.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from covins.covariance.propagate import propagate
from covins.models import Alignment, load_model
from covins.models.alignment import initial_covariance
from covins.profile import Start, fly, load_mission

WINDOW = 60.0
TIMES = np.array([0.0, 20.0, 40.0, WINDOW])
RK4_STEP = 0.01
#: Budget entries and totals against the ODE, relative (the budget time: the window's end).
TOL = 1e-7
#: Budget entries held to TOL of their own value: those carrying at least this share
#: of the state's noise-driven variance (all others: TOL of that variance).
SHARE = 1e-3


@functools.cache
def sign3_in_flight():
    """sign3 with its tilts as independent states (no ground alignment in flight)."""
    return dataclasses.replace(load_model("sign3"), alignment=Alignment("none"))


@functools.cache
def window_flight(label: str):
    """The C-130A segment ``label`` flown alone from its state on the mission,
    for WINDOW s (a turn keeps the time it needs)."""
    mission = load_mission("c130a")
    index = [s.label for s in mission.segments].index(label)
    t0 = float(np.concatenate([[0.0], fly(mission).segment_ends])[index])
    at = fly(mission).sample(np.array([t0]))
    start = Start(float(at.lat[0]), float(at.lon[0]), float(at.alt[0]), float(at.yaw[0]),
                  float(at.speed[0]), float(at.pitch[0]))
    segment = mission.segments[index]
    if segment.maneuver != "turn":
        segment = dataclasses.replace(segment, duration=WINDOW)
    else:
        segment = dataclasses.replace(segment, duration=66.0)     # the turn needs 65.9 s
    return fly(dataclasses.replace(mission, start=start, segments=(segment,)))


def noise_states(model) -> np.ndarray:
    """Indices (into the non-core states) of the random-walk and Markov noises."""
    nc = model.n_core
    return np.array([k - nc for k, s in enumerate(model.layout.states) if k >= nc and (
        s.kind == "random_walk" and s.noise > 0 or s.kind == "markov" and s.sigma0 > 0)])


def rk4_lyapunov(model, flight, times, noisy):
    """RK4 on the Lyapunov ODE (module docstring).

    Returns the core variances of each noise source's P, (K, k, n_c), its own
    state's variance (K, k), and the diagonal of the total P from P0, (K, n).
    """
    nc, n = model.n_core, model.layout.size
    k = noisy.size
    P_src = np.zeros((k, nc + 1, nc + 1))
    P = initial_covariance(model, flight.sample(np.array([0.0])))
    src_core, src_own = np.zeros((times.size, k, nc)), np.zeros((times.size, k))
    total = np.zeros((times.size, n))
    total[0] = np.diag(P)
    starts = np.array([p.t0 for p in flight.phases])
    edges = np.unique(np.concatenate([times, starts[starts < times[-1]]]))
    for a, b in zip(edges[:-1], edges[1:]):
        phase = int(np.searchsorted(starts, 0.5 * (a + b), side="right") - 1)
        steps = int(np.ceil((b - a) / RK4_STEP - 1e-9))
        dt = (b - a) / steps
        m = model.evaluate(flight.sample(a + 0.5 * dt * np.arange(2 * steps + 1), phase=phase))
        F, q = m.dense(), m.noise                                 # nodes: start, middle, end
        F_src = np.zeros((F.shape[0], k, nc + 1, nc + 1))
        F_src[:, :, :nc, :nc] = m.core[:, None]
        F_src[:, :, :nc, nc] = np.swapaxes(m.coupling[:, :, noisy], 1, 2)
        F_src[:, :, nc, nc] = m.decay[:, noisy]
        q_src = q[:, nc + noisy]

        def rate_src(i, X):
            FX = F_src[i] @ X
            dX = FX + np.swapaxes(FX, 1, 2)
            dX[:, nc, nc] += q_src[i]
            return dX

        def rate_total(i, X):
            FX = F[i] @ X
            dX = FX + FX.T
            dX[np.diag_indices(n)] += q[i]
            return dX

        for step in range(steps):
            i0, i1, i2 = 2 * step, 2 * step + 1, 2 * step + 2
            for X, rate in ((P_src, rate_src), (P, rate_total)):
                k1 = rate(i0, X)
                k2 = rate(i1, X + dt / 2 * k1)
                k3 = rate(i1, X + dt / 2 * k2)
                k4 = rate(i2, X + dt * k3)
                X += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if b in times:
            r = int(np.searchsorted(times, b))
            diag_src = np.diagonal(P_src, axis1=1, axis2=2)
            src_core[r], src_own[r], total[r] = diag_src[:, :nc], diag_src[:, nc], np.diag(P)
    return src_core, src_own, total


@functools.cache
def window_case(label: str):
    """(propagate's result with budget, default steps; the RK4 reference)."""
    model, flight = sign3_in_flight(), window_flight(label)
    return propagate(model, flight, TIMES), rk4_lyapunov(model, flight, TIMES,
                                                         noise_states(model))


def budget_errors(label: str):
    """At the window's end: each noise source's core contributions, their relative
    errors, their shares of the state's noise-driven variance, and the errors of
    the totals (all states, from P0) and of the noise-driven total (core)."""
    run, (ref_core, ref_own, ref_total) = window_case(label)
    model = sign3_in_flight()
    nc = model.n_core
    noise = [i for i, s in enumerate(run.sources) if s.kind == "noise"]
    assert [run.sources[i].index - nc for i in noise] == list(noise_states(model))
    got = run.source_core_var[-1, noise]                            # (k, nc)
    ref = ref_core[-1]
    share = ref / ref.sum(axis=0)
    own = np.abs(run.source_own_var[-1, noise] / ref_own[-1] - 1)
    assert np.all(ref_total[-1] > 0)                # every state has an initial sigma or noise
    total = np.abs(run.state_var[-1] / ref_total[-1] - 1)
    noise_total = np.abs(got.sum(axis=0) / ref.sum(axis=0) - 1)
    return got, ref, share, own, total, noise_total


@pytest.mark.parametrize("label", ["Low-level leg 3", "Level off near 900 ft"],
                         ids=["turn", "pitch"])
def test_noise_budget_where_f_varies_matches_the_lyapunov_ode(label):
    """Every noise source's contribution to every core variance after 60 s of a turn
    and of a pitch manoeuvre (propagate, default 5 s / 0.05 rad steps, budget) against
    RK4 on the Lyapunov ODE (module docstring), relative 1e-7: entries carrying at
    least 1e-3 of the state's noise-driven variance against themselves, the others
    against that variance; the source's own-state variance, the noise-driven total
    and the total from P0 likewise.

    Measured (window's end), turn and pitch: entries >= 1e-3 3.4e-8 and 4.5e-8 of
    themselves, the others 2.6e-11 and 1.7e-11 of the state's noise variance; own
    states 1.4e-13 and 7.1e-11; noise totals 1.1e-8 and 2.2e-8; totals from P0 (all
    50 states) 4.6e-9 and 1.2e-9. Earlier in the windows the error is larger,
    because the within-step variation that the two Gauss-point samples cannot
    resolve (the curvature of B = C_b^n as it rotates, of the ground speed in the
    Markov densities and decays) is still a large share of what has accumulated:
    at 20 s, entries >= 1e-3 2.8e-7 (turn, accel_bias.z -> lat, from the roll-in)
    and 5.8e-7 (pitch, accel_bias.y -> lat), noise totals 8.3e-8 and 4.6e-7
    (gravity.deflection_e -> lon); both fall by 16 per halving of max_angle
    (fourth order). Entries below 1e-3 of their state (near-cancelling cross
    terms) are further off against themselves: up to 1.3e-5 where above 1e-6.

    The whole-step form this replaced (the transition over the last fraction s of
    the step as e^{s Omega_a}, the coupling as the whole step's omega_b) fails:
    at the window's end entries >= 1e-3 are off by 5.0e-4 (turn) and 9.4e-6
    (pitch), the others by 5.5e-7 and 1.1e-7 of the state's noise variance, the
    noise totals by 2.1e-4 and 2.9e-6.
    """
    got, ref, share, own, total, noise_total = budget_errors(label)
    big = share >= SHARE
    rel = np.abs(got / ref - 1)
    assert rel[big].max() <= TOL, rel[big].max()
    small = np.abs(got - ref) / ref.sum(axis=0)
    assert small[~big].max() <= TOL, small[~big].max()
    assert own.max() <= TOL, own.max()
    assert noise_total.max() <= TOL, noise_total.max()
    assert total.max() <= TOL, total.max()


def test_only_steps_in_manoeuvres_take_the_sub_interval_forms():
    """Along the whole C-130A mission (default internal steps) the steps whose noise
    integrals take the sub-interval exponentials (``_varying_steps``) are exactly
    those flown with a nonzero heading, pitch or roll rate or speed change at the
    step's middle (the mission's kinematics, covins.profile): 782 in turns, 18 in
    pitch manoeuvres, 550 where the speed changes; the 27,899 steps at rest or in
    straight flight at constant speed keep the whole-step forms (their F changes by
    at most 2.5e-8 within a step, the criterion is 1e-7)."""
    from covins.covariance import discretize
    from covins.covariance.propagate import internal_grid

    model, flight = load_model("sign3"), fly(load_mission("c130a"))
    grid = internal_grid(flight, np.arange(0.0, flight.duration, 1.0), 5.0, 0.05)
    noisy = noise_states(model)
    varying, manoeuvre = [], []
    for lo in range(0, grid.size - 1, 2048):
        t0, h = grid[lo:lo + 2049][:-1], np.diff(grid[lo:lo + 2049])
        m1, m2 = (model.evaluate(flight.sample(t0 + g * h)) for g in discretize.GAUSS2)
        omega = 0.5 * h[:, None, None] * (m1.core + m2.core)
        varying.append(lo + discretize._varying_steps(
            h, discretize._balancing(omega), m1.core, m2.core, m1.coupling[..., noisy],
            m2.coupling[..., noisy], m1.decay[:, noisy], m2.decay[:, noisy]))
        mid = t0 + 0.5 * h
        starts = np.array([p.t0 for p in flight.phases])
        phase = np.searchsorted(starts, mid, side="right") - 1
        moving = np.zeros(mid.size, dtype=bool)
        for k in np.unique(phase):
            kin = flight.phases[k].kinematics(mid[phase == k] - starts[k])
            moving[phase == k] = ((kin.heading_rate != 0) | (kin.pitch_rate != 0)
                                  | (kin.roll_rate != 0) | (kin.speed_rate != 0))
        manoeuvre.append(lo + np.nonzero(moving)[0])
    varying, manoeuvre = np.concatenate(varying), np.concatenate(manoeuvre)
    assert varying.size == manoeuvre.size == 1350
    np.testing.assert_array_equal(varying, manoeuvre)
