"""Random-phase vibration: the oscillatory terms' exact expectation over the phases.

Reference: with fixed phases the propagator integrates every oscillatory
term exactly (tests/test_vibration_exact.py). For given phases the covariance
P(alpha) is a trigonometric polynomial in the phases: each error is linear in
the phase monomials e^{j alpha_ak}, e^{j (alpha_al +/- alpha_bm)} (and the
rectified constant in e^{j (alpha_ak - alpha_bk)}), so P has monomials e^{j m.alpha}
with |m|_1 <= 4 and |m_i| <= 2. An equal-weight rank-1 lattice rule
alpha_p = 2 pi p z / N is exact for every monomial with m.z != 0 mod N, so its
average over N fixed-phase runs *is* the expectation over independent uniform
phases, by a route that shares nothing with covins.vibration.random_phase. The
fixed-phase runs leave out the vibration in the core's f^n x tilt coupling
(``core=False``), and so do the random-phase models here; its sculling drift
under random phases is tested in tests/test_vibration_sculling.py.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from covins.covariance.propagate import propagate
from covins.study import load_study
from covins.vibration import load_environment, with_vibration
from covins.vibration.environment import ToneEnvironment
from covins.vibration.random_phase import advance_responses

SOURCES = ('sources.only=["gyro g^2-sensitivity", "gyro g-sensitivity", '
           '"accelerometer scale factor", "accelerometer misalignment"]')
TIMES = np.array([1.0, 5.0, 20.0])


@pytest.fixture(scope="module")
def at_rest():
    """The vibration-15min flight and its model with every specific-force
    coefficient a source, without vibration."""
    study = load_study("vibration-15min", [SOURCES])
    m = study.model
    base = dataclasses.replace(m, blocks=tuple(b for b in m.blocks if b.name != "vibration"),
                               vibration_dc=(0.0, 0.0, 0.0), vibration_random=None,
                               vibration_tones=None)
    return study.flight, base


def _two_tones(**kw) -> ToneEnvironment:
    c130 = load_environment("c130a")
    return ToneEnvironment("two", c130.frequency[:2], c130.amplitude[:, :2], axes=c130.axes,
                           **kw)


def _sigmas(model, flight):
    P = propagate(model, flight, TIMES, budget=False).core_cov
    return np.sqrt(np.diagonal(P, axis1=1, axis2=2))


def _phase_average(base, flight, env, phase_sets) -> np.ndarray:
    acc = 0.0
    for phases in phase_sets:
        fixed = with_vibration(base, dataclasses.replace(env, phase=phases), "fixed", core=False)
        acc = acc + propagate(fixed, flight, TIMES, budget=False).core_cov
    P = acc / len(phase_sets)
    return np.sqrt(np.diagonal(P, axis1=1, axis2=2))


def _korobov_lattice(dim: int) -> tuple[int, np.ndarray]:
    """Smallest N (and z = (1, a, a^2, ...) mod N) exact for |m|_1 <= 4, |m_i| <= 2."""
    ms = np.array([m for m in itertools.product(range(-2, 3), repeat=dim)
                   if 0 < sum(map(abs, m)) <= 4])
    for N in range(2 * dim + 1, 2000):
        for a in range(2, N):
            z = np.array([pow(a, i, N) for i in range(dim)])
            if np.all((ms @ z) % N != 0):
                return N, z
    raise AssertionError("no lattice found")


def test_uniform_phases_equal_the_lattice_average_of_fixed_phases(at_rest):
    """Two tones (51, 102 Hz) on three independent axes, every specific-force
    coefficient a source, at rest: the expected covariance with the oscillatory
    terms equals the exact phase average of fixed-phase runs to 1e-12 on every
    core sigma at 1, 5 and 20 s; without them (the rectified drift alone) it
    does not (by 7e-8 here: the check resolves them)."""
    flight, base = at_rest
    env = _two_tones()
    N, z = _korobov_lattice(6)
    phase_sets = [(2 * math.pi * p * z / N % (2 * math.pi)).reshape(3, 2) for p in range(N)]
    reference = _phase_average(base, flight, env, phase_sets)
    exact = _sigmas(with_vibration(base, env, "uniform", core=False), flight)
    drift_only = _sigmas(with_vibration(base, env, "uniform", oscillatory=False, core=False),
                         flight)
    assert np.max(np.abs(exact / reference - 1)) < 1e-12
    assert np.max(np.abs(drift_only / reference - 1)) > 1e-8       # measured 7e-8


def test_coherent_axes_equal_the_average_over_the_common_phases(at_rest):
    """Fully coherent axes (coherence 1, relative phases 0.4, 1.1, 0.7 rad for
    (y, z), (x, z), (x, y)): alpha_ak = phi_k + theta_a, so the expectation is
    a 2-D average over the common phases phi_1, phi_2; a 5 x 5 grid is exact
    (degree <= 4 in each). Exercises the gamma^2 weights of the swapped sum and
    the paired difference monomials."""
    flight, base = at_rest
    theta = np.array([1.1, 0.4, 0.0])                 # theta_x, theta_y, theta_z
    env = _two_tones(coherence=(1.0, 1.0, 1.0),
                     relative_phase=(theta[1] - theta[2], theta[0] - theta[2],
                                     theta[0] - theta[1]))
    grid = 2 * math.pi * np.arange(5) / 5
    phase_sets = [theta[:, None] + np.array([p1, p2])[None, :]
                  for p1, p2 in itertools.product(grid, grid)]
    reference = _phase_average(base, flight, env, phase_sets)
    exact = _sigmas(with_vibration(base, env, "uniform", core=False), flight)
    assert np.max(np.abs(exact / reference - 1)) < 1e-12


def test_budget_of_the_oscillatory_terms_adds_up_to_the_total(at_rest):
    """Each coefficient's share of the oscillatory covariance goes to its own
    source: the per-source core variances and cov(lat, lon) sum to the totals."""
    flight, base = at_rest
    result = propagate(with_vibration(base, _two_tones(), "uniform", core=False), flight, TIMES)
    total = np.diagonal(result.core_cov, axis1=1, axis2=2)
    np.testing.assert_allclose(result.source_core_var.sum(axis=1), total, rtol=1e-12)
    np.testing.assert_allclose(result.source_latlon.sum(axis=1), result.core_cov[:, 1, 0],
                               rtol=1e-10, atol=1e-30)


def test_segment_form_of_the_responses_equals_their_step_recursion():
    """The responses as y + Phi H per segment (covins.vibration.random_phase
    ChunkResponses) against the step recursion they telescope,
    J <- Phi J + y(t1) - Phi y(t0), stepped one by one with its quadratic
    form J G J^T at every record: 40 steps of the C-130A flight across the
    start of its turn to 180 (the roll-in and the turn: two phase boundaries,
    where the one-sided y jumps),
    random transitions, a nonzero J at the start; every entry the same to
    1e-12 of its array's largest, J at the end too."""
    from covins.vibration.random_phase import (chunk_responses, random_phase_terms,
                                               slaved_responses, weight_matrices)

    _, base, flight, env = _turn_with_one_tone()
    model = with_vibration(base, env, "uniform", core=False)
    terms = random_phase_terms(model)
    boundary = min(p.t0 for p in flight.phases if p.t0 > 10.0)
    t0 = boundary - 20.0 + np.arange(40) * 1.0
    h = np.ones(40)
    rng = np.random.default_rng(7)
    nc, M2 = model.n_core, 2 * terms.n_columns
    phi = np.eye(nc) + 0.05 * rng.normal(size=(40, nc, nc))
    weights = weight_matrices(terms, rng.uniform(0.5, 1.0, terms.affected.size))
    G = weights.G
    record = np.array([0, 3, 19, 20, 21, 33, 39])
    y, inverse = slaved_responses(model, terms, flight, t0, h)
    assert np.any(inverse[1:40] != inverse[40:79])          # the chunk crosses a boundary
    J0 = 1e-3 * np.abs(y).max() * rng.normal(size=(nc, M2))
    J, reference, per_ref = J0.copy(), [], []
    for k in range(40):
        J = phi[k] @ J + y[inverse[40 + k]] - phi[k] @ y[inverse[k]]
        if k in record:
            Y = J @ G
            reference.append(Y @ J.T)
            per_ref.append([np.sum(Y[:, c] * J[:, c], axis=1) for c in weights.columns])
    chunk = chunk_responses(model, terms, flight, t0, h, phi, record, weights)
    J_seg = J0.copy()
    dP, per, _ = advance_responses(J_seg, terms, chunk, weights)
    reference, per_ref = np.array(reference), np.array(per_ref)
    assert chunk.starts.size == 3                        # the roll-in and the turn
    assert np.abs(dP - reference).max() <= 1e-12 * np.abs(reference).max()
    assert np.abs(per - per_ref).max() <= 1e-12 * np.abs(per_ref).max()
    assert np.abs(J_seg - J).max() <= 1e-12 * np.abs(J).max()


# -- inside a coordinated turn ---------------------------------------------------------

def _turn_with_one_tone():
    """The C-130A's turn to 180 (tests/test_vibration_bruteforce.py), its
    c130a-vibration sources, one tone per axis, random phases."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_vibration_bruteforce import one_tone_environment, turn_case

    outputs, model, flight = turn_case(False)
    base = dataclasses.replace(model, blocks=tuple(b for b in model.blocks
                                                   if b.name != "vibration"),
                               vibration_dc=(0.0, 0.0, 0.0), vibration_tones=None,
                               vibration_random=None)
    return outputs, base, flight, dataclasses.replace(one_tone_environment(), phase=None)


def test_uniform_phases_in_a_turn_equal_the_phase_average_of_fixed_phases():
    """20 s into the turn (roll-in and 0.5 g), where the tone coefficients turn
    with C_s^n: the expected covariance equals the 3 x 3 x 3 grid average of
    fixed-phase runs (exact for one tone per axis) to 1e-10 on every core sigma.
    The fixed-phase end-point form itself is checked against the 40.8 kHz
    brute force in tests/test_vibration_bruteforce.py."""
    _, base, flight, env = _turn_with_one_tone()
    times = np.array([2.0, 8.0, 20.0])
    grid = 0.1 + 2 * math.pi * np.arange(3) / 3
    acc = 0.0
    for ph in itertools.product(grid, repeat=3):
        fixed = with_vibration(base, dataclasses.replace(env, phase=np.array(ph)[:, None]),
                               "fixed", core=False)
        acc = acc + propagate(fixed, flight, times, max_angle=0.01, budget=False).core_cov
    reference = np.sqrt(np.diagonal(acc / 27, axis1=1, axis2=2))
    P = propagate(with_vibration(base, env, "uniform", core=False), flight, times, max_angle=0.01,
                  budget=False).core_cov
    exact = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
    assert np.max(np.abs(exact / reference - 1)) < 1e-10


@pytest.mark.slow
def test_uniform_phases_in_a_turn_match_the_phase_averaged_bruteforce():
    """5 s into the turn: the expected covariance against the brute-force
    Lyapunov ODE at 40.8 kHz averaged over the exact 27-point phase grid
    (tests/_bruteforce.py): every study output within 1e-6 (measured 2.6e-7
    at 2 s, the altitude, the reference's own step error); the rectified drift
    alone is off by 0.6."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _bruteforce import phase_averaged_bruteforce
    from test_vibration_bruteforce import worst_relative

    outputs, base, flight, env = _turn_with_one_tone()
    times = np.arange(1.0, 5.5, 1.0)
    reference = phase_averaged_bruteforce(base, flight, times, env, points=3, per_period=800)
    ours = propagate(with_vibration(base, env, "uniform", core=False), flight, times, max_angle=0.01,
                     budget=False)
    drift = propagate(with_vibration(base, env, "uniform", oscillatory=False, core=False),
                      flight, times,
                      max_angle=0.01, budget=False)
    assert max(worst_relative(outputs, ours, reference).values()) < 1e-6
    assert max(worst_relative(outputs, drift, reference).values()) > 0.1
