"""Covariance discretisation and propagation against independent references.

Oracles (never the propagator against itself):

- published numbers and closed forms of /work/shared/spec/REFERENCES.md: Van Loan
  (IEEE Trans. AC-23(3), 1978) with the worked example of Brown and Hwang
  (Introduction to Random Signals and Applied Kalman Filtering, 4th ed., pp. 126-127),
  the constant-velocity model, the first-order Gauss-Markov process (Gelb, Applied
  Optimal Estimation, table 3.8-1) and the Schuler loop (Titterton and Weston ch. 12);
- identities of the exact discretisation: d/dt Qd(t) = F Qd + Qd F' + Qc = Phi Qc Phi'
  and the semigroup law, as Hypothesis properties;
- :func:`~covins.covariance.discretize.van_loan` (the dense reference) for
  :func:`~covins.covariance.discretize.structured_step`;
- THE main reference: the continuous Lyapunov differential equation
  P' = F P + P F' + Q integrated by scipy's ``solve_ivp`` (DOP853, rtol 1e-12), with
  F(t), q(t) evaluated at the solver's own times from the trajectory, restarted at
  every phase boundary (F has kinks there);
- linearity: the budget's sources add up to the total, and switching a source off
  removes exactly its budget entry.

Shortened C-130A flight. The first three segments of the seed mission (takeoff roll,
rotation and climb, the departure turn to 045) and the fourth (turn to 090) cut to
400 s: 1235.5 s with every kind of phase of the departure (rest, acceleration, pitch,
roll-in, steady turn, roll-out, climb). The whole flight is an opt-in slow test.

Tolerances (measured figures in each test's docstring):

- accuracy requirement of the propagator: sigma of every state within 1e-6 relative
  of the ODE reference at every output time (the issue's requirement). The reference
  itself is good to ~1e-10: its sigmas at rtol 1e-11 and 1e-12 agree to 1.2e-9, at
  1e-12 and 1e-13 (without Q) to 9e-11;
- closed forms through the propagator with constant F: 1e-8 of the amplitude;
- linear identities of one run (budget closure 1e-10, switching off 1e-9): rounding.

Findings. Against covins 3dd5136 (default max_step 5 s) everything here passes: the
worst sigma error is 4.8e-8 on the shortened flight and 9.5e-8 over the whole flight
(vel_u, t = 22,470 s, the descent). With 10-s steps, the default until 3dd5136, the
whole flight misses the requirement: 1.5e-6 there (slow test, xfail strict), all of
it in the transition part (the initial conditions' share is the same 1.5e-6, the
noise share 8e-8): the fourth-order Magnus step's local error (A h)^3 b' h^2 / 720,
with the baro loop's k1 h = 0.3 and the baro scale factor's altitude-dependent
coupling b (see :func:`test_initial_sources_propagate_as_the_noise_free_ode`).
Earlier versions failed these tests through the noise blocks of ``structured_step``:
b1f0bd7 (q_cc to first order in Omega_a, q held at its Gauss mean) by 9.1e-5 in
vel_u, c761e1a (leading-order q_cc) by 8.1e-4 on the shortened flight and 1.2e-3 over
the whole flight; 6dabd3c made them exact.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.integrate import solve_ivp

from covins.covariance.discretize import structured_step, van_loan
from covins.covariance.propagate import propagate
from covins.earth import WGS84, normal_gravity
from covins.models import Alignment, ErrorModel, SphericalEarth, load_model
from covins.models.alignment import initial_covariance
from covins.profile import Mission, Segment, Start, fly, load_mission

#: The issue's accuracy requirement: sigma relative to the ODE reference.
SIGMA_TOL = 1e-6
#: What runs with other internal steps (max_step 10 s vs 1 s, max_angle 0.05 vs 0.02)
#: may differ by: the requirement itself. ~1e-7 is out of reach at 10-s steps even for
#: exact noise blocks: the transition part (Magnus-4, O(h^4)) alone leaves 7.7e-7 of
#: vel_u's sigma at 10 s (see test_initial_sources_propagate_as_the_noise_free_ode).
STEP_TOL = SIGMA_TOL
OUTPUT_STEP = 10.0
NC = 9


# -- helpers ------------------------------------------------------------------------------

@functools.cache
def short_c130a():
    """The first 1235.5 s of the C-130A mission as its own flight (see module docstring)."""
    mission = load_mission("c130a")
    segments = mission.segments[:3] + (dataclasses.replace(mission.segments[3],
                                                           duration=400.0),)
    return fly(dataclasses.replace(mission, segments=segments))


@functools.cache
def whole_c130a():
    """The whole C-130A mission (28,950.5 s)."""
    return fly(load_mission("c130a"))


@functools.cache
def sign3() -> ErrorModel:
    """The shipped 50-state SIGN-III model (ground alignment at a uniform heading)."""
    return load_model("sign3")


def output_times(flight) -> np.ndarray:
    """Every OUTPUT_STEP seconds from 0 to the end of the flight."""
    return np.arange(0.0, flight.duration, OUTPUT_STEP)


def lyapunov_reference(model: ErrorModel, flight, times, P0, *, noise: bool = True,
                       rtol: float = 1e-12) -> np.ndarray:
    """P(t) of P' = F P + P F' + Q (Q = diag q) at ``times`` by ``solve_ivp``, (K, n, n).

    F(t) and q(t) are evaluated at the solver's t from the trajectory, phase by phase
    (``flight.sample(t, phase=k)``: the phase's own closed forms, one-sided at its
    ends), and the integration restarts at every phase boundary, where F has kinks.
    It runs in the coordinates y = x / s, s = sqrt(diag P0) (states span 1e-9 rad/s to
    150 m), so that one absolute tolerance (1e-14) fits every entry. ``noise=False``
    drops Q (the initial conditions alone).
    """
    times = np.asarray(times, dtype=float)
    n = model.layout.size
    s = np.sqrt(np.diag(P0))
    s = np.where(s > 0, s, 1.0)
    y = (P0 / np.outer(s, s)).ravel()
    out = np.empty((times.size, n, n))
    out[times == 0.0] = P0
    for k, phase in enumerate(flight.phases):
        def rhs(t, y, k=k):
            m = model.evaluate(flight.sample(np.array([t]), phase=k))
            F = m.dense()[0] * s[None, :] / s[:, None]
            FP = F @ y.reshape(n, n)
            dP = FP + FP.T
            if noise:
                dP[np.diag_indices(n)] += m.noise[0] / s**2
            return dP.ravel()

        inside = np.nonzero((times > phase.t0) & (times <= phase.t1))[0]
        t_eval = np.unique(np.append(times[inside], phase.t1))
        sol = solve_ivp(rhs, (phase.t0, phase.t1), y, method="DOP853", rtol=rtol,
                        atol=1e-14, t_eval=t_eval)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        out[inside] = sol.y[:, :inside.size].T.reshape(-1, n, n) * np.outer(s, s)
    return out


def diag(P: np.ndarray) -> np.ndarray:
    """Diagonals of a (K, n, n) stack, (K, n)."""
    return np.diagonal(P, axis1=1, axis2=2)


def sigma_error(var: np.ndarray, var_ref: np.ndarray) -> np.ndarray:
    """Relative error of the sigmas, |sqrt(var / var_ref) - 1| (0 where both are 0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.abs(np.sqrt(var / var_ref) - 1.0)
    return np.where((var == 0) & (var_ref == 0), 0.0, e)


def worst(err: np.ndarray, model: ErrorModel, times) -> str:
    """'state at t s: error' of the largest entry of a (K, n) error array."""
    k, j = np.unravel_index(np.argmax(err), err.shape)
    return f"{model.layout.states[j].name} at t = {times[k]:g} s: {err[k, j]:.3g}"


def budget_sum(result, kind: str) -> np.ndarray:
    """Sum of the core budgets of all sources of one kind ('initial' or 'noise'), (K, 9)."""
    pick = np.array([s.kind == kind for s in result.sources])
    return result.source_core_var[:, pick].sum(axis=1)


def with_state(model: ErrorModel, name: str, **changes) -> ErrorModel:
    """``model`` with the fields of one non-core state replaced (e.g. sigma0=0)."""
    def edit(state):
        return dataclasses.replace(state, **changes) if state.name == name else state
    blocks = tuple(dataclasses.replace(b, states=tuple(edit(s) for s in b.states))
                   for b in model.blocks)
    out = dataclasses.replace(model, blocks=blocks)
    assert out.layout.states[out.layout.index(name)] != model.layout.states[
        model.layout.index(name)]
    return out


def scaled_error(actual, expected, rows, cols) -> float:
    """max |actual - expected| in the units diag(rows)^-1 (.) diag(cols), over the
    largest |expected| in those units (the error relative to the block's size)."""
    unit = np.outer(1.0 / rows, cols)
    d = np.abs(np.asarray(actual) - expected) * unit
    return float(d.max() / max((np.abs(expected) * unit).max(), 1e-300))


def correlation_error(actual, expected, var_rows, var_cols) -> float:
    """max |actual_ij - expected_ij| / sqrt(var_rows_i var_cols_j) over entries with
    both variances > 0 (a covariance block's error against its own scale)."""
    scale = np.sqrt(np.outer(var_rows, var_cols))
    ok = scale > 0
    return float((np.abs(np.asarray(actual) - expected)[ok] / scale[ok]).max())


def constant_step(m, k: int, h: float):
    """structured_step over h with F and q of sample k at both Gauss points."""
    one = slice(k, k + 1)
    noisy = np.nonzero(m.noise[k, NC:] > 0)[0]
    return structured_step(np.array([h]), m.core[one], m.core[one], m.coupling[one],
                           m.coupling[one], m.decay[one], m.decay[one],
                           m.noise[one, NC:], m.noise[one, NC:], noisy)


# -- fixtures (computed once: the ODE reference is the expensive part, ~3.5 s each) --------

@pytest.fixture(scope="module")
def short_flight():
    """The shortened C-130A flight (1235.5 s)."""
    return short_c130a()


@pytest.fixture(scope="module")
def short_p0(short_flight):
    """sign3's alignment-consistent P0 for the shortened flight."""
    return initial_covariance(sign3(), short_flight.sample(np.array([0.0])))


@pytest.fixture(scope="module")
def ode_short(short_flight, short_p0):
    """Lyapunov ODE reference of sign3 on the shortened flight: (times, P (K, n, n))."""
    times = output_times(short_flight)
    return times, lyapunov_reference(sign3(), short_flight, times, short_p0)


@pytest.fixture(scope="module")
def ode_short_noise_free(short_flight, short_p0):
    """The same with Q = 0: the propagation of the initial covariance alone."""
    times = output_times(short_flight)
    return times, lyapunov_reference(sign3(), short_flight, times, short_p0, noise=False)


@pytest.fixture(scope="module")
def short_run(short_flight):
    """propagate(sign3) on the shortened flight with the default steps (max_step 5 s,
    max_angle 0.05 rad), with budget."""
    return propagate(sign3(), short_flight, output_times(short_flight))


# -- 1. van_loan: published values, closed forms, identities -----------------------------

def test_van_loan_reproduces_brown_and_hwang_worked_example():
    """y'' + y = 2u, unit white u, dt = 0.1 (Brown and Hwang, pp. 126-127): Phi and Qd as
    printed to 8 decimals."""
    F = np.array([[0.0, 1.0], [-1.0, 0.0]])
    G = np.array([[0.0], [2.0]])
    Phi, Qd = van_loan(F, G @ G.T, 0.1)
    np.testing.assert_allclose(Phi, [[0.99500417, 0.09983342], [-0.09983342, 0.99500417]],
                               rtol=0, atol=5e-9)
    np.testing.assert_allclose(Qd, [[0.00133067, 0.01993342], [0.01993342, 0.39866933]],
                               rtol=0, atol=5e-9)


@pytest.mark.parametrize("dt", [0.1, 0.5, 1.0, 3.0, 10.0])
def test_van_loan_matches_the_harmonic_oscillator_closed_form(dt):
    """Same system, any dt: Phi = rotation by dt, Qd = [[2dt - sin 2dt, 2 sin^2 dt],
    [2 sin^2 dt, 2dt + sin 2dt]] (G = [0, 2]': 4 int_0^dt of [sin, cos]' [sin, cos])."""
    F = np.array([[0.0, 1.0], [-1.0, 0.0]])
    Phi, Qd = van_loan(F, np.diag([0.0, 4.0]), dt)
    c, s = math.cos(dt), math.sin(dt)
    np.testing.assert_allclose(Phi, [[c, s], [-s, c]], rtol=0, atol=1e-13)
    want = np.array([[2 * dt - math.sin(2 * dt), 2 * s * s],
                     [2 * s * s, 2 * dt + math.sin(2 * dt)]])
    np.testing.assert_allclose(Qd, want, rtol=1e-12, atol=1e-14 * np.abs(want).max())


@pytest.mark.parametrize("q, dt", [(1.0, 1.0), (2.5e-3, 0.01), (3.7, 10.0), (1e-8, 300.0)])
def test_van_loan_double_integrator_with_white_acceleration(q, dt):
    """Constant velocity, white acceleration of density q: Qd = q [[dt^3/3, dt^2/2],
    [dt^2/2, dt]] (REFERENCES.md; not the piecewise-constant dt^4/4 form), to 1e-12."""
    Phi, Qd = van_loan(np.array([[0.0, 1.0], [0.0, 0.0]]), np.diag([0.0, q]), dt)
    np.testing.assert_allclose(Phi, [[1.0, dt], [0.0, 1.0]], rtol=0, atol=1e-14 * dt)
    np.testing.assert_allclose(Qd, q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]),
                               rtol=1e-12)


def test_van_loan_first_order_gauss_markov():
    """x' = -x/tau + w, density q = 2 sigma^2 / tau (stationary sigma): Phi = exp(-dt/tau),
    Qd = sigma^2 (1 - exp(-2 dt/tau)); tau = 300 s, sigma = 1e-3, dt = 10 s gives the
    published 0.9672161005 and 6.4493015e-8 (Gelb, table 3.8-1)."""
    tau, sigma, dt = 300.0, 1e-3, 10.0
    Phi, Qd = van_loan(np.array([[-1.0 / tau]]), np.array([[2 * sigma**2 / tau]]), dt)
    assert Phi[0, 0] == pytest.approx(0.9672161005, abs=5e-11)
    assert Qd[0, 0] == pytest.approx(6.4493015e-8, abs=5e-16)
    assert Phi[0, 0] == pytest.approx(math.exp(-dt / tau), rel=1e-15)
    assert Qd[0, 0] == pytest.approx(sigma**2 * -math.expm1(-2 * dt / tau), rel=1e-13)


def stable_system(draw_matrix, margin, noise):
    """A stable F (eigenvalues of a random matrix shifted left of -margin), Qc = G G', and
    the step 1 / ||F||_inf (steps are drawn as fractions of it)."""
    A = np.asarray(draw_matrix)
    F = A - (np.linalg.eigvals(A).real.max() + margin) * np.eye(A.shape[0])
    return F, noise @ noise.T, 1.0 / np.abs(F).sum(axis=1).max()


systems = st.integers(1, 6).flatmap(lambda n: st.tuples(
    hnp.arrays(float, (n, n), elements=st.floats(-1, 1, allow_subnormal=False)),
    st.floats(0.05, 2.0),
    hnp.arrays(float, (n, n), elements=st.floats(-1, 1, allow_subnormal=False))))


@settings(max_examples=150, deadline=None)
@given(systems, st.floats(1e-3, 4.0))
@example((np.array([[0.0, 1.0], [-1.0, 0.0]]), 0.1, np.array([[0.0, 0.0], [0.0, 2.0]])), 0.1)
def test_van_loan_satisfies_the_lyapunov_identity(system, fraction):
    """Qd(t) = int_0^t e^{Fs} Qc e^{F's} ds has d/dt Qd = F Qd + Qd F' + Qc (the Lyapunov
    equation from Qd(0) = 0) = Phi Qc Phi' (the integrand at s = t), so
    F Qd + Qd F' + Qc - Phi Qc Phi' = 0. Checked to 1e-11 of the terms' size (measured
    5e-13) for steps with ||F dt||_inf <= 4 (the propagator's steps are far shorter).

    Longer steps lose accuracy in proportion to ||e^{-F dt}||, the B11 block of Van
    Loan's exponential (measured: residual <= 8e-12 ||e^{-F dt}||, 3e-6 at
    ||F dt|| = 22): a property of the formula, which is only the reference here."""
    F, Qc, unit = stable_system(*system)
    Phi, Qd = van_loan(F, Qc, fraction * unit)
    residual = F @ Qd + Qd @ F.T + Qc - Phi @ Qc @ Phi.T
    size = 2 * np.abs(F).max() * np.abs(Qd).max() + np.abs(Qc).max() * (
        1 + np.abs(Phi).max() ** 2)
    assert np.abs(residual).max() <= 1e-11 * max(size, 1e-300)
    assert np.allclose(Qd, Qd.T, rtol=0, atol=1e-15 * np.abs(Qd).max())
    assert np.linalg.eigvalsh(Qd).min() >= -1e-12 * np.abs(Qd).max()


@settings(max_examples=100, deadline=None)
@given(systems, st.floats(1e-3, 2.0), st.floats(1e-3, 2.0))
def test_van_loan_steps_compose(system, f1, f2):
    """Semigroup law: Phi(t1 + t2) = Phi(t2) Phi(t1) and
    Qd(t1 + t2) = Phi(t2) Qd(t1) Phi(t2)' + Qd(t2) (||F (t1 + t2)||_inf <= 4), to 1e-12
    and 1e-11 relative (measured 8e-15 and 8e-13)."""
    F, Qc, unit = stable_system(*system)
    t1, t2 = f1 * unit, f2 * unit
    phi1, q1 = van_loan(F, Qc, t1)
    phi2, q2 = van_loan(F, Qc, t2)
    phi, q = van_loan(F, Qc, t1 + t2)
    assert np.abs(phi - phi2 @ phi1).max() <= 1e-12 * max(1.0, np.abs(phi).max())
    assert np.abs(q - (phi2 @ q1 @ phi2.T + q2)).max() <= 1e-11 * max(np.abs(q).max(), 1e-300)


# -- 2. structured_step against van_loan --------------------------------------------------

#: Samples of the whole C-130A flight: at rest, takeoff roll, climb, departure turn,
#: cruise, a low-level turn; every kind of F the mission produces.
STEP_TIMES = (0.0, 15.0, 100.0, 245.0, 5000.0, 27170.0)


@functools.cache
def state_units() -> np.ndarray:
    """sign3's initial sigmas on the C-130A (all > 0): one 'unit' per state."""
    return np.sqrt(np.diag(initial_covariance(sign3(), whole_c130a().sample(np.array([0.0])))))


def van_loan_in_state_units(F, q, h, s):
    """van_loan of (F, diag q) computed for y = x / s and mapped back (a similarity).

    The states' units span 1e-9 to 1e2, and expm does not balance: in SI units the
    dense exponential loses the small entries of Qd (the core-sensor block of sign3 to
    1.6e-9 of its own scale, measured); in state units it is exact to ~1e-15."""
    Phi, Qd = van_loan(F * s[None, :] / s[:, None], np.diag(q / s**2), h)
    return Phi * s[:, None] / s[None, :], Qd * np.outer(s, s)


@pytest.fixture(scope="module")
def constant_steps():
    """For each STEP_TIMES and h = 10, 5 (max_step's old and new default) and 1 s: the
    structured_step operators with F and q constant, and van_loan's dense Phi, Qd."""
    m = sign3().evaluate(whole_c130a().sample(np.array(STEP_TIMES)))
    F = m.dense()
    out = []
    for k, t in enumerate(STEP_TIMES):
        for h in (10.0, 5.0, 1.0):
            Phi, Qd = van_loan_in_state_units(F[k], m.noise[k], h, state_units())
            out.append((t, h, constant_step(m, k, h), Phi, Qd))
    return out


def test_structured_step_transition_blocks_match_van_loan(constant_steps):
    """phi_a, phi_b, phi_d are the blocks of the dense Phi, to 1e-12 of each block in
    state units (diag(1/s) Phi diag(s), s = sign3's initial sigmas). Measured <= 6e-16."""
    s = state_units()
    for t, h, ops, Phi, _ in constant_steps:
        assert scaled_error(ops.phi_a[0], Phi[:NC, :NC], s[:NC], s[:NC]) <= 1e-12, (t, h)
        assert scaled_error(ops.phi_b[0], Phi[:NC, NC:], s[:NC], s[NC:]) <= 1e-12, (t, h)
        np.testing.assert_allclose(ops.phi_d[0], np.diag(Phi)[NC:], rtol=1e-12)
        assert np.all(np.triu(Phi[NC:, NC:], 1) == 0) and np.all(Phi[NC:, :NC] == 0)


def test_structured_step_noise_blocks_q_ss_and_q_cs_match_van_loan(constant_steps):
    """q_ss is the diagonal of Qd's sensor block (which is diagonal), q_cs its
    core-sensor block (noise j reaches column j only), to 1e-12 relative (q_cs against
    sqrt(Qd_ii Qd_jj)). Measured: q_ss 7e-16, q_cs 1.5e-14."""
    s = state_units()
    for t, h, ops, _, Qd in constant_steps:
        qd_c, qd_s = np.diag(Qd)[:NC], np.diag(Qd)[NC:]
        np.testing.assert_allclose(ops.q_ss[0], qd_s, rtol=1e-12, atol=0)
        assert correlation_error(ops.q_cs[0], Qd[:NC, NC:], qd_c, qd_s) <= 1e-12, (t, h)
        in_units = Qd / np.outer(s, s)
        off = np.ones(Qd.shape[0] - NC, bool)
        off[ops.noisy] = False
        assert np.all(ops.q_cs[0][:, off] == 0) and np.all(ops.q_ss[0][off] == 0)
        assert np.abs(in_units[:NC, NC:][:, off]).max() <= 1e-15 * np.abs(in_units).max()
        assert np.abs(in_units[NC:, NC:] - np.diag(np.diag(in_units)[NC:])).max() <= \
            1e-15 * np.abs(in_units).max()


def test_structured_step_core_noise_block_q_cc_matches_van_loan(constant_steps):
    """The per-source core blocks q_cc sum to the core block of Qd, to 1e-12 relative to
    sqrt(Qd_ii Qd_jj), at h = 10, 5 and 1 s. Measured 9.6e-14.

    History: this test caught the truncated q_cc of earlier versions (F constant):
    leading order in Omega_a (c761e1a) was 0.25 off in vel_u and 0.16 in alt at 10 s
    (2.3e-2, 1.5e-2 at 1 s), and missed lon and lat entirely (q_cc = 0: position is
    driven by no noise directly); first order (b1f0bd7) was 1.3e-2 off in vel_u and
    0.18 in alt at rest (two integrations from accel_bias.z's noise). Their docstrings'
    bounds (|Omega_a| or |Omega_a|^2, "a few per cent", "below 1e-2") did not hold for
    the baro loop: |Omega_a| >= k1 h = 0.3 at h = 10 s.
    """
    worst_err = []
    for t, h, ops, _, Qd in constant_steps:
        qd_c = np.diag(Qd)[:NC]
        worst_err.append((correlation_error(ops.q_cc[0].sum(axis=0), Qd[:NC, :NC], qd_c, qd_c),
                          t, h))
    assert max(worst_err)[0] <= 1e-12, max(worst_err)


# -- 3. THE reference: the Lyapunov ODE along the flight ----------------------------------

def test_lyapunov_reference_starts_at_p0_and_is_symmetric(ode_short, short_p0):
    """Sanity of the reference itself: P(0) = P0 exactly, P(t) symmetric to rounding."""
    times, P = ode_short
    assert times[0] == 0.0 and np.array_equal(P[0], short_p0)
    scale = np.sqrt(np.einsum("kii,kjj->kij", P, P))
    assert np.max(np.abs(P - np.swapaxes(P, 1, 2)) / scale) <= 1e-12


def test_propagate_matches_the_lyapunov_ode_with_default_steps(ode_short, short_run):
    """Every state's sigma at every output time (10 s) within 1e-6 of the ODE reference,
    sign3 on the shortened C-130A, propagate's defaults (max_step 5 s, max_angle 0.05).

    Measured: vel_u 4.8e-8 (t = 1200 s), tilt_e 1.9e-8 (t = 270 s, the roll-out),
    tilt_n 9.6e-9, all other core states <= 4e-9, sensor and environment states
    <= 1e-14. With max_step 10 s (the default before 3dd5136): vel_u 7.7e-7 at
    t = 1120 s, the transition part's error (see the two tests that split the
    covariance into its initial and noise parts). [10-s steps in b1f0bd7: 9.1e-5;
    c761e1a: 8.1e-4.]
    """
    times, P = ode_short
    err = sigma_error(short_run.state_var, diag(P))
    assert err.max() <= SIGMA_TOL, worst(err, sign3(), times)


def test_propagate_converges_to_the_lyapunov_ode_with_1s_steps(ode_short, short_flight):
    """With max_step 1 s the sigmas are within 1e-7 of the ODE, an order inside the
    requirement: measured 1.9e-8 (tilt_e, t = 270 s, the Magnus error of the roll-out,
    set by max_angle), vel_u 3.2e-10. Sensor and environment states are exact to
    rounding (<= 3e-14: diagonal dynamics)."""
    times, P = ode_short
    run = propagate(sign3(), short_flight, times, max_step=1.0, budget=False)
    err = sigma_error(run.state_var, diag(P))
    assert err.max() <= 0.1 * SIGMA_TOL, worst(err, sign3(), times)
    assert err[:, NC:].max() <= 1e-12, worst(err[:, NC:], sign3(), times)


def test_initial_sources_propagate_as_the_noise_free_ode(ode_short_noise_free, short_run):
    """The initial conditions alone (sum of the 'initial' budget entries) against the ODE
    with Q = 0, default steps: the error as a share of the total sigma
    (|d var| / 2 var_total) within 1e-6. Measured 4.8e-8 (vel_u, t = 1120 s), tilt_e
    1.9e-8, <= 1e-8 elsewhere.

    This is the transition part of structured_step (Magnus-4): it converges as h^4
    (vel_u: 7.7e-7 at 10-s steps, 4.8e-8 at 5 s, 2.5e-10 at 1 s), and 10-s steps miss
    the requirement in the whole flight's descent (1.5e-6: the slow test). For a
    coupling b(t) linear in t (baro.scale_factor enters as k1 alt(t), k2 alt(t)) the
    two-point Magnus phi_b has the local error (A h)^3 b' h^2 / 720 (the series
    coefficient 1/72 against the exact 1/80), with ||A h|| ~ k1 h = 0.3: measured
    3.5e-7 relative per step of the vel_u <- baro.scale_factor entry in the climb.
    """
    times, P = ode_short_noise_free
    initial = budget_sum(short_run, "initial")
    err = np.abs(initial - diag(P)[:, :NC]) / (2 * short_run.state_var[:, :NC])
    assert err.max() <= SIGMA_TOL, worst(err, sign3(), times)


def test_noise_sources_match_the_ode_from_zero_covariance(ode_short, ode_short_noise_free,
                                                          short_run):
    """The noise-driven part (sum of the 'noise' budget entries) against the ODE's
    P_total - P_noise_free (by linearity the response to Q from P = 0): its error, as a
    share of the total sigma (|d var| / 2 var_total), within 1e-7, default steps.
    Measured 5.7e-9 (vel_u, t = 300 s), <= 1.5e-9 elsewhere (10-s steps: 4.5e-8).

    The tolerance is a tenth of the requirement because the noise blocks are meant to
    be exact for F, q and the Markov decay linear within the step; what is left is the
    quadrature of a time-varying F. History: the approximations of earlier versions
    failed this by 9.1e-5 (b1f0bd7) and 8.1e-4 (c761e1a) in vel_u, 3.5e-5 and 4.8e-5
    in alt:

    - q held at its Gauss mean over the step: the impulse weights of q_cc and q_cs
      (~ s^2, s) are not symmetric in the step, so a q that varies linearly is
      integrated with a first-order error ~ h q'/(4 q). The Markov densities
      q = 2 sigma^2 v / d follow the ground speed: in the takeoff roll (v from 0 to
      55 m/s in 28.5 s) one 10-s step's q_cs of baro.surface and gravity.* was 9-14 %
      off, the q_cc of the states they drive directly 10 % (against solve_ivp over the
      step);
    - q_cc truncated in Omega_a (see the q_cc test).

    The baro loop (time constant ~67 s) holds alt and vel_u in a noise-driven steady
    state, so per-step errors of q_cc pass into their variances instead of being a
    (h / T_Schuler)^2 share of them.
    """
    times, P = ode_short
    _, P_free = ode_short_noise_free
    total = diag(P)[:, :NC]
    noise_ref = total - diag(P_free)[:, :NC]
    err = np.abs(budget_sum(short_run, "noise") - noise_ref)[1:] / (2 * total[1:])
    assert err.max() <= 0.1 * SIGMA_TOL, worst(err, sign3(), times[1:])


@pytest.fixture(scope="module")
def ode_whole():
    """Lyapunov ODE reference of sign3 over the whole C-130A flight (~17 s)."""
    flight = whole_c130a()
    times = output_times(flight)
    P0 = initial_covariance(sign3(), flight.sample(np.array([0.0])))
    return times, diag(lyapunov_reference(sign3(), flight, times, P0, rtol=1e-11))


@pytest.mark.slow
@pytest.mark.parametrize("max_step", [
    None,
    pytest.param(10.0, marks=pytest.mark.xfail(strict=True, reason="1.5e-6 (vel_u, t = 22470 s, "
                                               "descent): Magnus-4 error in the baro loop")),
    1.0], ids=["default", "10s", "1s"])
def test_propagate_matches_the_lyapunov_ode_over_the_whole_flight(ode_whole, max_step):
    """Whole C-130A flight, sigma of every state every 10 s within 1e-6 of the ODE
    (rtol 1e-11; ~30 s). Measured: default (5-s) steps 9.5e-8 (vel_u, t = 22,470 s);
    1-s steps 4.8e-8 (vel_e, t = 5320 s).

    10-s steps FAIL, measured: vel_u 1.5e-6 at t = 22,470 s (segment 9, the descent at
    -5.1 deg), alt 1.4e-7, vel_e 5.7e-8, others <= 2.2e-8. Split as in the short-flight
    tests, the initial conditions' share is 1.5e-6 and the noise share 8e-8: it is the
    transition part, the error of the two-point Magnus step for the altitude-dependent
    coupling of the baro scale factor (k1 alt(t), k2 alt(t)), largest where the altitude
    changes fastest (see test_initial_sources_propagate_as_the_noise_free_ode).
    [b1f0bd7: 9.1e-5; c761e1a: 1.2e-3.]"""
    times, var = ode_whole
    steps = {} if max_step is None else {"max_step": max_step}
    run = propagate(sign3(), whole_c130a(), times, budget=False, **steps)
    err = sigma_error(run.state_var, var)
    assert err.max() <= SIGMA_TOL, worst(err, sign3(), times)


# -- 4. closed forms through propagate ----------------------------------------------------

def test_markov_noise_budget_grows_to_the_stationary_variance():
    """Gauss-Markov state in steady cruise (gravity.anomaly, d = 60 nmi, v = 100 m/s,
    tau = d / v = 1111 s): its noise source's own variance is sigma^2 (1 - e^{-2t/tau}),
    its initial source's sigma^2 e^{-2t/tau}, the total sigma^2 (stationary; Gelb table
    3.8-1). sign3 without ground alignment (the flight starts moving). Measured 1.5e-15."""
    speed = 100.0
    model = dataclasses.replace(sign3(), alignment=Alignment("none"))
    flight = fly(Mission("cruise", Start(math.radians(35.0), math.radians(-90.0), 6000.0,
                                         math.radians(90.0), speed),
                         (Segment(4000.0, "straight"),)))
    times = np.arange(0.0, 4000.0 + 1, 100.0)
    run = propagate(model, flight, times)
    state = model.layout.states[model.layout.index("gravity.anomaly")]
    sigma2, tau = state.sigma0**2, state.distance / speed
    names = [s.name for s in run.sources]
    noise = run.source_own_var[:, names.index("gravity.anomaly noise")]
    initial = run.source_own_var[:, names.index("gravity.anomaly initial")]
    decay = np.exp(-2 * times / tau)
    np.testing.assert_allclose(noise / sigma2, 1 - decay, rtol=0, atol=1e-12)
    np.testing.assert_allclose(initial / sigma2, decay, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.state_var[:, model.layout.index("gravity.anomaly")],
                               sigma2, rtol=1e-12)


def pinson9_at_rest_without_earth_rate():
    """pinson9 (free inertial, no baro loop, independent tilts) with Omega = 0."""
    model = load_model("pinson9")
    return dataclasses.replace(model, earth=SphericalEarth(model.earth.radius,
                                                           model.earth.gravity, 0.0))


SCHULER_LAT = math.radians(45.0)


def rest_flight(duration: float):
    """At rest at 45 deg N, 0 E, on the ellipsoid (h = 0), heading north."""
    return fly(Mission("rest", Start(SCHULER_LAT, 0.0, 0.0, 0.0, 0.0),
                       (Segment(duration, "straight"),)))


def test_core_f_uses_the_trajectory_specific_force_at_rest():
    """F's tilt -> velocity entries are skew(f^n) of the trajectory, and at rest f^n is
    WGS-84 normal gravity at the place (9.80620 m/s^2 at 45 deg), not the model's
    spherical-Earth g (9.79231): the Schuler frequency below uses the former."""
    model = pinson9_at_rest_without_earth_rate()
    traj = rest_flight(600.0).sample(np.array([0.0, 300.0]))
    F = model.evaluate(traj).dense()
    gamma = normal_gravity(WGS84, SCHULER_LAT, 0.0)
    k = model.layout.index
    np.testing.assert_allclose(traj.f_n, [[0.0, 0.0, gamma]] * 2, rtol=1e-15, atol=1e-12)
    np.testing.assert_allclose(F[:, k("core.vel_n"), k("core.tilt_e")], gamma, rtol=1e-15)
    np.testing.assert_allclose(F[:, k("core.vel_e"), k("core.tilt_n")], -gamma, rtol=1e-15)
    assert abs(gamma / model.earth.gravity - 1) > 1e-3


#: (source, position, closed form of the position error / sigma0 with w the Schuler
#: frequency): REFERENCES.md "Unaided INS, single channel"; east/north by symmetry.
SCHULER_CASES = [
    ("core.vel_n", "north", lambda w, R, t: np.sin(w * t) / w),
    ("core.vel_e", "east", lambda w, R, t: np.sin(w * t) / w),
    ("core.tilt_e", "north", lambda w, R, t: R * (1 - np.cos(w * t))),
    ("core.tilt_n", "east", lambda w, R, t: -R * (1 - np.cos(w * t))),
]


@pytest.mark.parametrize("source, axis, response", SCHULER_CASES,
                         ids=[c[0] for c in SCHULER_CASES])
def test_single_initial_error_gives_the_schuler_closed_form_variance(source, axis, response):
    """pinson9 at rest, Omega = 0, one initial source on (model.only): the variance of the
    position error over three Schuler periods is (sigma0 x closed form)^2 with
    w = sqrt(f / R), f the trajectory's specific force (WGS-84 normal gravity), R the
    model's radius (r = R at h = 0). To 1e-8 of the amplitude; measured 1e-14 (F is
    constant, each step's exponential exact). With the model's g in w instead the error
    is 1.4e-2: the test tells the two apart. North = R dlat, east = R cos L dlon."""
    model = pinson9_at_rest_without_earth_rate().only([source])
    R = model.earth.radius
    f = normal_gravity(WGS84, SCHULER_LAT, 0.0)
    w = math.sqrt(f / R)
    flight = rest_flight(3 * 2 * math.pi / w)
    times = np.linspace(0.0, flight.duration, 301)
    run = propagate(model, flight, times)
    sigma0 = model.layout.states[model.layout.index(source)].sigma0
    if axis == "north":
        var = run.state_var[:, model.layout.index("core.lat")] * R**2
    else:
        var = run.state_var[:, model.layout.index("core.lon")] * (R * math.cos(SCHULER_LAT))**2
    want = (sigma0 * response(w, R, times)) ** 2
    amplitude = want.max()
    assert np.abs(var - want).max() <= 1e-8 * amplitude
    w_model = math.sqrt(model.earth.gravity / R)
    assert np.abs(var - (sigma0 * response(w_model, R, times)) ** 2).max() > 1e-3 * amplitude


# -- 5. budget closure and switching sources off ------------------------------------------

ALIGNMENTS = {"uniform heading (sign3 as shipped)": None,
              "mission heading": Alignment("ground", "mission")}


@functools.cache
def sign3_aligned(alignment_key: str) -> ErrorModel:
    """sign3 with the alignment named by a key of ALIGNMENTS."""
    alignment = ALIGNMENTS[alignment_key]
    return sign3() if alignment is None else dataclasses.replace(sign3(), alignment=alignment)


@pytest.mark.parametrize("alignment", list(ALIGNMENTS))
def test_budget_sums_to_the_total_variance(alignment, short_flight):
    """The sources' core budgets add up to the separately propagated total at every output
    time, to 1e-10 relative (measured 1.4e-13), for a uniform and for a fixed alignment
    heading; the budget includes the alignment's tilts (sources map through T)."""
    model = sign3_aligned(alignment)
    run = propagate(model, short_flight, output_times(short_flight))
    total = run.state_var[:, :NC]
    np.testing.assert_allclose(run.source_core_var.sum(axis=1), total, rtol=1e-10, atol=0)
    assert np.all(run.source_core_var >= -1e-12 * total[:, None, :])


#: state switched off -> the sources it removes.
SWITCHED = {
    "gyro_g.y_input": ["gyro_g.y_input initial"],              # constant: initial only
    "core.vel_n": ["core.vel_n initial"],                      # core, also tilts via T
    "accel_bias.z": ["accel_bias.z initial", "accel_bias.z noise"],      # random walk
    "gravity.anomaly": ["gravity.anomaly initial", "gravity.anomaly noise"],  # Markov
    "baro.surface": ["baro.surface initial", "baro.surface noise"],
}


@pytest.mark.parametrize("alignment", list(ALIGNMENTS))
@pytest.mark.parametrize("state", list(SWITCHED))
def test_switching_a_source_off_removes_exactly_its_budget_entry(state, alignment,
                                                                 short_flight):
    """model.scaled({state: 0}) lowers the total core variance by the state's budget
    entries (initial and noise), to 1e-9 of the total. Measured 1.4e-13."""
    model = sign3_aligned(alignment)
    times = output_times(short_flight)
    full = propagate(model, short_flight, times)
    off = propagate(model.scaled({state: 0.0}), short_flight, times, budget=False)
    names = [s.name for s in full.sources]
    entry = sum(full.source_core_var[:, names.index(n)] for n in SWITCHED[state])
    total = full.state_var[:, :NC]
    assert np.all(np.abs(total - off.state_var[:, :NC] - entry) <= 1e-9 * total)
    assert (entry / total).max() > 1e-3            # the entry is not trivially zero


def test_switching_a_noise_source_off_removes_exactly_its_budget_entry(short_flight):
    """A noise source alone: accel_bias.z with sigma0 = 0 keeps only its noise source;
    switching it off lowers the total by that entry, to 1e-9 of the total."""
    model = with_state(sign3(), "accel_bias.z", sigma0=0.0)
    times = output_times(short_flight)
    full = propagate(model, short_flight, times)
    names = [s.name for s in full.sources]
    assert "accel_bias.z noise" in names and "accel_bias.z initial" not in names
    off = propagate(model.scaled({"accel_bias.z": 0.0}), short_flight, times, budget=False)
    entry = full.source_core_var[:, names.index("accel_bias.z noise")]
    total = full.state_var[:, :NC]
    assert np.all(np.abs(total - off.state_var[:, :NC] - entry) <= 1e-9 * total)
    assert (entry / total).max() > 1e-5            # 4.5e-5 of alt's variance


# -- 6. independence of the internal steps ------------------------------------------------

@pytest.fixture(scope="module")
def step_runs(short_flight):
    """Total sigmas of sign3 on the shortened flight for (max_step, max_angle) pairs."""
    times = output_times(short_flight)
    return {(ms, ma): np.sqrt(propagate(sign3(), short_flight, times, max_step=ms,
                                        max_angle=ma, budget=False).state_var)
            for ms, ma in [(10.0, 0.05), (10.0, 0.02), (1.0, 0.05)]}


def test_sigmas_do_not_depend_on_max_angle(step_runs, short_flight):
    """max_angle 0.05 vs 0.02 rad (10-s steps): same sigmas to STEP_TOL = 1e-6. Measured
    1.8e-8 (tilt_e, t = 270 s: the Magnus error of the roll phases) [c761e1a: 4.1e-7 in
    vel_u, from its noise blocks]."""
    err = np.abs(step_runs[10.0, 0.02] / step_runs[10.0, 0.05] - 1)
    assert err.max() <= STEP_TOL, worst(err, sign3(), output_times(short_flight))


def test_sigmas_do_not_depend_on_max_step(step_runs, short_flight):
    """max_step 10 s vs 1 s: same sigmas to STEP_TOL = 1e-6. Measured 7.7e-7 (vel_u,
    t = 1120 s: the 10-s run's Magnus error, the 1-s run being within 3e-10 of the ODE
    there), alt 6.0e-8, others <= 1.2e-8. [b1f0bd7: 9.0e-5; c761e1a: 8.1e-4.]"""
    err = np.abs(step_runs[10.0, 0.05] / step_runs[1.0, 0.05] - 1)
    assert err.max() <= STEP_TOL, worst(err, sign3(), output_times(short_flight))


# -- 7. P symmetric positive semidefinite --------------------------------------------------

def test_core_covariance_stays_symmetric_positive_semidefinite(short_run):
    """At every output time the total core covariance is symmetric, its smallest
    eigenvalue >= -1e-12 of its largest (measured +8.8e-15: positive), and so is the
    correlation matrix's (units removed: the raw check is dominated by alt in m^2;
    measured min 7e-4); every variance is >= 0."""
    P = short_run.core_cov
    assert np.array_equal(P, np.swapaxes(P, 1, 2))
    eig = np.linalg.eigvalsh(P)
    assert np.all(eig[:, 0] >= -1e-12 * eig[:, -1])
    s = np.sqrt(diag(P))
    corr = np.linalg.eigvalsh(P / (s[:, :, None] * s[:, None, :]))
    assert corr.min() >= -1e-12
    assert np.all(short_run.state_var >= 0)


def test_blocks_that_carry_no_variance_are_left_out_without_changing_anything(monkeypatch):
    """sign3 with the g^2 sensitivities its only source (vibration-15min's
    model, fixed phases, at rest, 60 s): propagating the three live states
    gives the same covariance as propagating all 50 (the dead states are
    driven by nothing, so they stay exactly zero): every core element to
    1e-12, the dead states' variances exactly zero, and each budget source
    indexed at its own state in the full layout."""
    import covins.covariance.propagate as pp
    from covins.study import load_study

    study = load_study("vibration-15min", ['vibration.phases="fixed"'])
    times = np.arange(5.0, 61.0, 5.0)
    reduced = propagate(study.model, study.flight, times)
    monkeypatch.setattr(pp, "_live_blocks", lambda model: model)
    full = propagate(study.model, study.flight, times)
    assert reduced.model is study.model
    scale = np.abs(full.core_cov).max(axis=(1, 2))[:, None, None]
    assert np.max(np.abs(reduced.core_cov - full.core_cov) / scale) < 1e-12
    np.testing.assert_allclose(reduced.state_var, full.state_var, rtol=1e-12, atol=0.0)
    assert [s.index for s in reduced.sources] == [s.index for s in full.sources]
    np.testing.assert_allclose(reduced.source_core_var, full.source_core_var, rtol=1e-10,
                               atol=1e-30)
    dead = [k for k, s in enumerate(study.model.layout.states) if s.sigma0 == 0 and s.noise == 0
            and not s.name.startswith("core.")]
    assert len(dead) > 30 and np.all(reduced.state_var[:, dead] == 0.0)
