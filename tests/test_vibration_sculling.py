"""The sculling drift under random phases (covins.vibration.sculling).

Reference: with fixed phases the propagator carries the vibration in the
core's f^n x tilt coupling exactly (tests/test_vibration_bruteforce.py),
through a slow system with the sculling drift in its coupling and the
non-accumulating oscillations Y, W, V on top (covins.vibration.oscillatory).
With the latter switched off, the fixed-phase covariance P(alpha) is a
trigonometric polynomial of degree <= 2 in each phase (the sculling drift is
linear in e^{j (alpha_b - alpha_c)}, the sensor columns' oscillation in
e^{j alpha_a}), so its average over a 3-point grid per phase is exactly the
expectation over independent uniform phases: a route that shares nothing
with the phase-moment algebra of covins.vibration.sculling. With Y, W, V the
reference is the 5-point grid per phase (the full-phase-average tests at
the end): random phases carry the slow state's start they imply
(covins.vibration.start_value) but not their oscillation at the output
times (docs/vibration.md measures it).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import covins.vibration.oscillatory as oscillatory
import covins.vibration.start_value as start_value
from covins.covariance.propagate import propagate
from covins.study import load_study
from covins.vibration import with_vibration
from covins.vibration.environment import ToneEnvironment
from covins.vibration.rectification import mean_square_products, mean_products
from covins.vibration.sculling import phase_moment, sculling_states, sculling_variables

sys.path.insert(0, str(Path(__file__).parent))
from test_vibration_bruteforce import one_tone_environment, turn_case  # noqa: E402


def _bare(model):
    return dataclasses.replace(model, blocks=tuple(b for b in model.blocks
                                                   if not b.name.startswith("vibration")),
                               vibration_dc=(0.0, 0.0, 0.0), vibration_random=None,
                               vibration_tones=None, vibration_sculling=None)


@pytest.fixture
def slow_part_only(monkeypatch):
    """Fixed phases with the sculling drift but without Y, W, V (and random
    phases without the slow state's start value, which comes from them)."""
    parts = oscillatory.oscillating_parts
    monkeypatch.setattr(oscillatory, "oscillating_parts",
                        lambda *a: tuple(np.zeros_like(x) for x in parts(*a)))
    monkeypatch.setattr(start_value, "start_value", lambda *a: None)


def _grid_average(base, flight, env, times, phase_sets, **kw):
    acc = 0.0
    for phases in phase_sets:
        fixed = with_vibration(base, dataclasses.replace(env, phase=phases), "fixed")
        acc = acc + propagate(fixed, flight, times, budget=False, **kw).core_cov
    return np.sqrt(np.diagonal(acc / len(phase_sets), axis1=1, axis2=2))


def _sigmas(model, flight, times, **kw):
    P = propagate(model, flight, times, budget=False, **kw).core_cov
    return np.sqrt(np.diagonal(P, axis1=1, axis2=2))


def _cube(points: int = 3):
    grid = 0.1 + 2 * math.pi * np.arange(points) / points
    return [np.array(p)[:, None] for p in itertools.product(grid, repeat=3)]


def test_sculling_with_uniform_phases_equals_the_phase_average_at_rest(slow_part_only):
    """vibration-15min, one tone per axis: the sculling states and the mean
    sculling equal the exact 27-point average of fixed-phase runs on every
    core sigma at 5, 20 and 60 s to 5e-11 (measured 9.5e-12, the altitude at
    5 s, where the sculling fluctuation's second-order terms, a relative
    |A| / nu, are not carried; 4e-13 elsewhere); without them (core=False)
    the difference is 2.2e-6."""
    study = load_study("vibration-15min")
    base, flight = _bare(study.model), study.flight
    env = dataclasses.replace(one_tone_environment(), phase=None)
    times = np.array([5.0, 20.0, 60.0])
    reference = _grid_average(base, flight, env, times, _cube())
    ours = _sigmas(with_vibration(base, env, "uniform"), flight, times)
    without = _sigmas(with_vibration(base, env, "uniform", core=False), flight, times)
    assert np.max(np.abs(ours / reference - 1)) < 5e-11
    assert np.max(np.abs(without / reference - 1)) > 1e-6


def test_sculling_with_uniform_phases_equals_the_phase_average_in_a_turn(slow_part_only):
    """The C-130A's turn to 180 (roll-in and 0.5 g), c130a-vibration sources,
    one tone per axis, max_angle 0.01 rad: within 3e-7 at 2, 8 and 20 s
    (measured 1.6e-7, the east velocity at 2 s: the slope correction of the
    fluctuation, rate / nu ~ 3e-4 of it, is not carried); without the
    sculling 6e-6."""
    _, model, flight = turn_case(False)
    base = _bare(model)
    env = dataclasses.replace(one_tone_environment(), phase=None)
    times = np.array([2.0, 8.0, 20.0])
    reference = _grid_average(base, flight, env, times, _cube(), max_angle=0.01)
    ours = _sigmas(with_vibration(base, env, "uniform"), flight, times, max_angle=0.01)
    without = _sigmas(with_vibration(base, env, "uniform", core=False), flight, times,
                      max_angle=0.01)
    assert np.max(np.abs(ours / reference - 1)) < 3e-7
    assert np.max(np.abs(without / reference - 1)) > 1e-6


def test_coherent_axes_give_the_mean_sculling_of_the_common_phase_average(slow_part_only):
    """Fully coherent axes, one tone (relative phases 0.4, 1.1, 0.7 rad):
    alpha_a = phi + theta_a, so the expectation is the average over the common
    phase phi (5 points, exact for degree <= 4). The sculling then has a mean
    (E[e^{j (alpha_b - alpha_c)}] = e^{j (theta_b - theta_c)}), carried as a
    coupling of the g^2 coefficients (mean_sculling_couplings): within 1e-10
    at 5, 20 and 60 s (measured 1.3e-15; 2.4e-3 without the sculling)."""
    study = load_study("vibration-15min")
    base, flight = _bare(study.model), study.flight
    theta = np.array([1.1, 0.4, 0.0])
    env = dataclasses.replace(one_tone_environment(), phase=None, coherence=(1.0, 1.0, 1.0),
                              relative_phase=(theta[1] - theta[2], theta[0] - theta[2],
                                              theta[0] - theta[1]))
    times = np.array([5.0, 20.0, 60.0])
    phase_sets = [(theta + phi)[:, None] for phi in 0.1 + 2 * math.pi * np.arange(5) / 5]
    reference = _grid_average(base, flight, env, times, phase_sets)
    model = with_vibration(base, env, "uniform")
    assert np.max(np.abs(_sigmas(model, flight, times) / reference - 1)) < 1e-10


@pytest.mark.parametrize("coherence, phase", [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                                              ((0.6, 0.3, 0.5), (0.2, 0.9, 0.7))])
def test_phase_moments_give_the_closed_form_rectified_variance(coherence, phase):
    """The rectified drift's variance from the phase-moment algebra equals
    the closed form of covins.vibration.rectification.mean_square_products
    (E[r^2] - rbar^2, wrapped-normal phase differences) to 1e-12, for
    independent and for partly coherent axes (the relative phases close:
    0.9 = 0.7 + 0.2)."""
    study = load_study("vibration-15min")
    c130 = study.model.vibration_random
    env = dataclasses.replace(c130, coherence=coherence, relative_phase=phase)
    model = with_vibration(_bare(study.model), env, "uniform")
    _, _, rect = sculling_states(model, env, "uniform", None)
    closed = np.sqrt(mean_square_products(env) - mean_products(env) ** 2)
    for k, axis in enumerate("xyz"):
        sigma_d = model.layout.state(f"gyro_g2.{axis}").sigma0
        assert rect[axis] == pytest.approx(sigma_d * closed[k], rel=1e-12)


def test_diffusing_groups_decorrelate_as_a_monte_carlo_of_the_phase_walks():
    """Diffusing phases: the sculling variables of one gyro, split by |n|^2
    into groups decorrelating with time constants 4 / (|n|^2 s2), predict
    E[xi(0) xi(T)] = sum_g Sigma_g e^{-T / tau_g}; a Monte Carlo of 200,000
    phase random walks (each phase Brownian at s2 / 2) agrees within 4
    standard errors at T = 30 s, for every variable of two tones (51 and
    102 Hz, where the triple products of |n|^2 = 3 and 5 appear)."""
    c130 = load_study("vibration-15min").model.vibration_random
    env = ToneEnvironment("two", c130.frequency[:2], c130.amplitude[:, :2], axes=c130.axes)
    model = with_vibration(_bare(load_study("vibration-15min").model), env, "uniform")
    items = sculling_variables(model, env)["gyro_g2.y"]
    s2, T = 0.03, 30.0
    predicted = []
    for _, poly in items:
        acc = 0.0
        for n, c in poly.items():
            acc += abs(c) ** 2 * math.exp(-sum(x * x for x in n) * s2 * T / 4)
        predicted.append(acc)           # E[xi(0) xi(T)] = sum_n |c_n|^2 e^{-|n|^2 s2 T / 4}
    rng = np.random.default_rng(7)
    draws = 200_000
    a0 = rng.uniform(0, 2 * math.pi, (draws, 6))
    aT = a0 + rng.normal(0.0, math.sqrt(s2 / 2 * T), (draws, 6))
    for (label, poly), expect in zip(items, predicted):
        if not poly:
            continue
        keys = np.array(list(poly), dtype=float)
        coef = np.array(list(poly.values()))
        x0 = (np.exp(1j * a0 @ keys.T) @ coef).real
        xT = (np.exp(1j * aT @ keys.T) @ coef).real
        prod = x0 * xT
        assert abs(prod.mean() - expect) < 4 * prod.std() / math.sqrt(draws) + 1e-30, label
    # the groups are those of the monomials, and the diffusing model's states
    # decorrelate with their time constants
    groups = {sum(x * x for x in n) for _, p in items for n, c in p.items() if c != 0}
    assert groups == {2, 3, 5}
    diffusing = with_vibration(_bare(load_study("vibration-15min").model), env, "diffusing", s2)
    taus = {round(s.time_constant, 9) for s in diffusing.layout.states
            if s.name.startswith("vibration_sculling.gyro_g2_y")}
    assert taus == {round(4 / (g * s2), 9) for g in groups}


@pytest.mark.parametrize("phases", ["uniform", "diffusing"])
def test_the_sculling_block_is_one_source_equal_to_its_states_taken_one_by_one(phases):
    """c130a-vibration's first 300 s (takeoff, climb, the departure turn): the
    sculling block is one budget source of the vibration group; it equals the
    sum of its states' initial and noise sources propagated one by one (the
    per-source kernel, an independent route through the recursion) to 1e-12
    of itself in each core variance (4e-15 measured), and the budget adds up to the total core variance
    and to the total variance of each sculling state to 1e-10."""
    from covins.covariance.outputs import own_variance

    study = load_study("c130a-vibration", [f'vibration.phases="{phases}"'])
    times = np.arange(30.0, 301.0, 30.0)
    result = propagate(study.model, study.flight, times)
    block = [s for s in result.sources if s.kind == "block"]
    (src,) = block
    rows = study.model.layout["vibration_sculling"]
    assert (src.name, src.group, src.index, src.size) == (
        "vibration_sculling", "vibration", rows.start, rows.stop - rows.start)
    one_by_one = dataclasses.replace(study.model, blocks=tuple(
        dataclasses.replace(b, one_source=False) for b in study.model.blocks))
    split = propagate(one_by_one, study.flight, times)
    parts = [i for i, s in enumerate(split.sources) if s.state.startswith("vibration_sculling.")]
    assert len(parts) == (2 if phases == "diffusing" else 1) * src.size
    total = np.diagonal(result.core_cov, axis1=1, axis2=2)
    j = result.sources.index(src)
    np.testing.assert_allclose(result.source_core_var[:, j],
                               split.source_core_var[:, parts].sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(result.source_core_var.sum(axis=1), total, rtol=1e-10)
    for k in range(rows.start, rows.stop):
        own = np.array([own_variance(result, at, k).sum() for at in range(times.size)])
        np.testing.assert_allclose(own, result.state_var[:, k], rtol=1e-10)


def test_independent_phases_have_no_first_order_sculling_mean():
    """E[e^{j n.alpha}] = [n = 0] for independent phases, and the moment of
    a coherent pair is gamma e^{j theta} (n = (1, -1) on the pair)."""
    env = dataclasses.replace(one_tone_environment(), phase=None)
    n = np.zeros((2, 3), dtype=int)
    n[1, 0], n[1, 2] = 1, -1
    assert np.allclose(phase_moment(env, n), [1.0, 0.0])
    coherent = dataclasses.replace(env, coherence=(0.0, 0.7, 0.0), relative_phase=(0.0, 0.3, 0.0))
    assert phase_moment(coherent, n)[1] == pytest.approx(0.7 * np.exp(0.3j), rel=1e-12)


def full_phase_average(case: str, times: np.ndarray):
    """The exact phase average of fixed-phase runs with every term, one tone
    per axis (with Y the state is of degree <= 2 in each phase, P of degree
    <= 4, so 5 points per phase, 125 runs, are exact; 5 and 7 points agree
    to 4e-15), at rest (vibration-15min) or in the C-130A's turn to 180:
    (its result at ``times``, the study outputs, the model without vibration,
    the flight, the environment, propagate's keywords)."""
    if case == "rest":
        study = load_study("vibration-15min")
        outputs, base, flight, kw = study.outputs, _bare(study.model), study.flight, {}
    else:
        outputs, model, flight = turn_case(False)
        base, kw = _bare(model), {"max_angle": 0.01}
    env = dataclasses.replace(one_tone_environment(), phase=None)
    acc, last = 0.0, None
    for phases in _cube(5):
        last = propagate(with_vibration(base, dataclasses.replace(env, phase=phases), "fixed"),
                         flight, times, budget=False, **kw)
        acc = acc + last.core_cov
    P = acc / 125
    reference = dataclasses.replace(last, core_cov=P, state_var=np.concatenate(
        [np.diagonal(P, axis1=1, axis2=2), last.state_var[:, P.shape[1]:]], axis=1))
    return reference, outputs, base, flight, env, kw


def _full_phase_average_gaps(case: str, times: np.ndarray) -> dict[str, np.ndarray]:
    """Relative difference of every study output, uniform phases against
    :func:`full_phase_average`, at ``times``."""
    from covins.covariance.outputs import output_sigma

    reference, outputs, base, flight, env, kw = full_phase_average(case, times)
    ours = propagate(with_vibration(base, env, "uniform"), flight, times, budget=False, **kw)
    return {o: output_sigma(ours, o) / output_sigma(reference, o) - 1 for o in outputs}


@pytest.mark.parametrize("case", ["rest", "turn"])
def test_uniform_phases_match_the_full_phase_average_within_a_minute(case):
    """Uniform phases (the slow state's start value, covins.vibration.start_value,
    and the oscillations at the output times, covins.vibration.output_oscillations)
    against the exact phase average of fixed-phase runs with every term, at
    1, 2, 5, 20 and 60 s: every study output within 1e-9 at rest (measured
    1.0e-10, the velocities after 1 s; without the output-time terms 1.6e-5,
    without the start value too 0.84 in the altitude) and within 3e-7 in the
    turn to 180 (measured 1.6e-7, the east velocity after 2 s: the sculling
    fluctuation's slope correction, not carried, above; without the output-time
    terms 5.1e-4, the vertical velocity after 1 s), so the issue's 1e-6 holds
    for random phases at every output of both windows."""
    times = np.array([1.0, 2.0, 5.0, 20.0, 60.0])
    gaps = _full_phase_average_gaps(case, times)
    for name, gap in gaps.items():
        assert np.all(np.abs(gap) < (1e-9 if case == "rest" else 3e-7)), (name, gap)


def test_sculling_polynomials_give_the_fixed_phase_sculling_drift():
    """Every specific-force coefficient a source (g^2, g-sensitive,
    accelerometer scale factor and misalignment), the C-130A's nine tones at
    fixed phases, in flight (the turn to 180, where fbar and C_s^n turn): the
    sculling polynomials Q_p evaluated at the phases give the coupling
    -C_s^n sum_p fhat_p Q_p that covins.vibration.oscillatory.sculling_couplings
    computes for those phases, to 1e-5 of its largest entry (measured
    7.4e-6, gyro_g2.y: the latter also has the second Neumann term, a
    relative |A| / nu; with the tones at ten times their frequency the
    difference is ten times smaller)."""
    from covins.covariance.propagate import _live_blocks
    from covins.vibration.oscillatory import sculling_couplings
    from covins.vibration.sculling import G0

    _, model, flight = turn_case(True)
    c130 = load_study("c130a-vibration").model.vibration_random
    phases = np.random.default_rng(3).uniform(0, 2 * np.pi, c130.amplitude.shape)
    fixed = _live_blocks(with_vibration(_bare(model), dataclasses.replace(c130, phase=phases),
                                        "fixed"))
    t = np.array([5.0, 20.0, 40.0])
    drive = fixed.drive(flight.sample(t))
    core = fixed.evaluate(drive).core
    ours, _ = sculling_couplings(fixed, (drive, drive), (core, core), np.ones(t.size))
    exps = np.exp(1j * phases.reshape(-1))
    fhat = np.concatenate([np.ones((t.size, 1)), drive.f_s / G0], axis=1)
    nc, checked = fixed.n_core, 0
    for name, items in sculling_variables(fixed, c130).items():
        w = np.zeros((4, 3))
        for label, poly in items:
            if label != "rectified" and poly:
                n = np.array(list(poly), dtype=float)
                w[label] += (np.prod(exps[None, :] ** n, axis=1) @ np.array(list(poly.values()))).real
        column = -np.einsum("nij,nj->ni", drive.c_sn, fhat @ w)
        reference = ours[:, 3:6, fixed.layout.index(name) - nc]
        assert np.max(np.abs(column - reference)) < 1e-5 * np.max(np.abs(reference)), name
        checked += 1
    assert checked == 9          # the three g^2 and six g-sensitive coefficients
