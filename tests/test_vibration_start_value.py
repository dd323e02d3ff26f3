"""The slow state's start value under random phases (covins.vibration.start_value).

Reference: with fixed phases the propagator's own step operators
(covins.vibration.oscillatory.end_point_parts) give, for any phases alpha,
the start x_slow(0) = (I - Y0)(x_c(0) - Z0 s); its part beyond the unit
responses' -Z0_lin s is delta(alpha). The start value is that same function
written as a phase polynomial, built term by term (per tone, per monomial of
the tilt oscillation, per unit response) by a different route: evaluated at
arbitrary phases it must give delta(alpha). Its effect on the covariance is
tested against the exact phase average of fixed-phase runs in
tests/test_vibration_sculling.py.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from covins.covariance.propagate import _live_blocks, propagate
from covins.study import load_study
from covins.vibration import with_vibration
from covins.vibration.oscillatory import end_point_parts
from covins.vibration.random_phase import random_phase_terms
from covins.vibration.start_value import _random_states, start_value

sys.path.insert(0, str(Path(__file__).parent))
from test_vibration_bruteforce import one_tone_environment, turn_case  # noqa: E402
from test_vibration_sculling import _bare  # noqa: E402


def _case(name: str):
    if name == "rest":
        study = load_study("vibration-15min")
        return _bare(study.model), study.flight
    _, model, flight = turn_case(False)
    return _bare(model), flight


def _polynomial_at(start, alpha: np.ndarray, n: int) -> np.ndarray:
    """2 Re sum_r e^{j m_r.alpha} c_r on the columns, (n_c, n)."""
    out = np.zeros((start.coefficient.shape[1], n))
    phase = np.exp(1j * start.exponents @ alpha)
    np.add.at(out.T, start.column, (2 * (phase[:, None] * start.coefficient).real))
    return out


@pytest.mark.parametrize("case", ["rest", "turn"])
def test_start_value_is_the_fixed_phase_start_at_any_phases(case):
    """Two tones (51, 102 Hz) on three axes, g^2 sources, at rest and at the
    start of the C-130A's turn to 180: at five random phase draws the start
    value's polynomial equals delta(alpha) = Y0 (Z0 + WV0) - WV0 from the
    fixed-phase step operators, row by row within 1e-9 of the row's largest
    entry (measured 3.1e-12 at rest, 1.5e-12 in the turn: the left-out
    Y0 WV0, WV0 living on the velocity rows), and its tone terms give Y0 to
    1e-12 (measured 6e-16)."""
    base, flight = _case(case)
    env = dataclasses.replace(one_tone_environment(), phase=None)
    c130 = load_study("vibration-15min").model.vibration_random
    env = dataclasses.replace(env, frequency=c130.frequency[:2], amplitude=c130.amplitude[:, :2])
    model = _live_blocks(with_vibration(base, env, "uniform"))
    nc, n = model.n_core, model.layout.size
    start = start_value(model, flight, random_phase_terms(model))
    rng = np.random.default_rng(3)
    worst = worst_y = 0.0
    for _ in range(5):
        alpha = rng.uniform(0.0, 2 * np.pi, (3, 2))
        fixed = _live_blocks(with_vibration(base, dataclasses.replace(env, phase=alpha), "fixed"))
        Z, Y, WV, inverse, affected = end_point_parts(fixed, flight, np.array([0.0]),
                                                      np.array([1.0]))
        Y0, WV0 = Y[inverse[0]], WV[inverse[0]]
        Z0 = np.zeros_like(WV0)
        Z0[:, affected] = Z[inverse[0]]
        want = np.zeros((nc, n))
        for c, name in enumerate(fixed.layout.names[nc:]):
            want[:, model.layout.index(name)] = (Y0 @ (Z0 + WV0) - WV0)[:, c]
        got = _polynomial_at(start, alpha.reshape(-1), n)
        scale = np.abs(want).max(axis=1, keepdims=True)
        worst = max(worst, float(np.max(np.abs(got - want) / np.where(scale > 0, scale, 1))))
        y = sum(2 * (np.exp(1j * a) * t).real for a, t in zip(alpha.reshape(-1), start.tone_y))
        worst_y = max(worst_y, float(np.abs(y - Y0).max() / np.abs(Y0).max()))
    assert worst < 1e-9
    assert worst_y < 1e-12


@pytest.mark.parametrize("phases", ["uniform", "diffusing"])
def test_random_state_polynomials_carry_the_states_variances(phases):
    """Each ``vibration`` and sculling state is s_j p(alpha): sigma_j^2 E|p|^2
    (independent uniform phases: the sum of |coefficient|^2) is the state's
    own variance, to 1e-12, for the C-130A's nine tones."""
    model = load_study("c130a-vibration", [f'vibration.phases="{phases}"']).model
    layout = model.layout
    states = _random_states(model)
    assert len(states) == sum(1 for s in layout.names if s.startswith("vibration"))
    for q, (j, poly) in states.items():
        var = layout.states[j].sigma0 ** 2 * sum(abs(c) ** 2 for c in poly.values())
        assert var == pytest.approx(layout.states[q].sigma0 ** 2, rel=1e-12)


@pytest.mark.parametrize("phases", ["uniform", "diffusing"])
def test_budget_with_the_start_value_adds_up_to_the_total(phases):
    """vibration-15min for 30 s: the start value's mean and fluctuation go to
    the g^2 sources, its regression on the random states to the
    ``vibration`` sources, and the sources add up to the total on every core
    variance to 1e-12 at 1, 5 and 30 s."""
    study = load_study("vibration-15min", [f'vibration.phases="{phases}"'])
    result = propagate(study.model, study.flight, np.array([1.0, 5.0, 30.0]))
    total = np.diagonal(result.core_cov, axis1=1, axis2=2)
    parts = result.source_core_var.sum(axis=1)
    assert np.max(np.abs(parts / total - 1)) < 1e-12


@pytest.mark.parametrize("case", ["rest", "turn"])
def test_carried_state_and_output_oscillations_make_the_exact_phase_average(case, monkeypatch):
    """A closure check of what the propagator carries under uniform phases:
    its covariance plus the oscillations at the output times formed from its
    own carried state (tests/_output_oscillations.py) equals the exact
    125-run phase average of fixed-phase runs on every core sigma at 1, 2, 5,
    20 and 60 s, at rest within 1e-9 (measured 1.4e-10, the vertical velocity
    after 1 s) and in the turn to 180 within 3e-7 (measured 1.6e-7, the east
    velocity after 2 s: the sculling fluctuation's slope correction, not
    carried, tests/test_vibration_sculling.py). Without the start value the
    same closure is off by 0.84 at rest (the altitude) and 8.2e-4 in the turn."""
    from _output_oscillations import with_output_oscillations
    from test_vibration_sculling import full_phase_average

    import covins.vibration.start_value as start_value_module

    times = np.array([1.0, 2.0, 5.0, 20.0, 60.0])
    reference, _, base, flight, env, kw = full_phase_average(case, times)
    model = with_vibration(base, env, "uniform")
    want = np.sqrt(np.diagonal(reference.core_cov, axis1=1, axis2=2))

    def gap():
        P = with_output_oscillations(model, flight, times, **kw)
        return np.max(np.abs(np.sqrt(np.diagonal(P, axis1=1, axis2=2)) / want - 1))

    assert gap() < (1e-9 if case == "rest" else 3e-7)
    monkeypatch.setattr(start_value_module, "start_value", lambda *a: None)
    assert gap() > 1e-6
