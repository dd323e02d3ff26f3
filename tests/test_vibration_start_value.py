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


@pytest.mark.parametrize("name", ["vibration-15min", "c130a-vibration"])
def test_start_value_summed_into_the_output_groups_equals_its_own_grouping(name):
    """The C-130A's nine tones at rest and at the start of the whole flight:
    the start value summed into the output-time structure's groups
    (output_oscillations.start_groups, as the propagator forms it) has the
    same pairs (+-m, column) as grouping its own entries (_summed: 17,876
    at rest), each coefficient within 1e-15 of its column's largest
    (measured 3.2e-16 at rest, 3.4e-17 in flight: the compiled passes form
    the entries in another order of operations). Rows handed on with group
    ids that are not their groups' are refused by name."""
    from covins.vibration.output_oscillations import (output_oscillations, start_groups,
                                                      window_skeleton)

    study = load_study(name)
    model = _live_blocks(study.model)
    terms = random_phase_terms(model)
    own = start_value(model, study.flight, terms)
    skeleton = window_skeleton(model, terms)
    into = start_value(model, study.flight, terms, start_groups(skeleton))
    # rows that carry their group ids must be those groups' (else a clear error)
    rest = (into.exponents, into.column, into.coefficient)
    output_oscillations(model, terms, rest + (into.group,), skeleton=skeleton)
    with pytest.raises(RuntimeError, match="other groups"):
        output_oscillations(model, terms, rest + (np.roll(into.group, 1),), skeleton=skeleton)
    a, b = ({(tuple(m), c): x for m, c, x in zip(s.exponents.tolist(), s.column.tolist(),
                                                   s.coefficient)} for s in (own, into))
    assert a.keys() == b.keys() and len(a) > 1000
    scale = np.abs(own.coefficient).max(axis=0)
    worst = max(float(np.max(np.abs(a[k] - b[k]) / scale)) for k in a)
    assert worst < 1e-15, worst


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


def test_tone_terms_use_each_tones_own_frequency():
    """Tones that are not harmonics of the first (random phases allow them):
    a tone's Y0 coefficient depends on that tone alone, so in a 51 + 75 Hz
    environment the 75 Hz tone's equals its own in a 75 Hz-only one (to
    1e-12; rounding the frequency to a harmonic of 51 Hz made it 1.47 times
    larger)."""
    from covins.models.core import core_dynamics
    from covins.vibration.start_value import _tone_parts

    base, flight = _case("rest")
    env = dataclasses.replace(one_tone_environment(), phase=None)
    two = dataclasses.replace(env, frequency=np.array([51.0, 75.0]),
                              amplitude=np.column_stack([env.amplitude[:, 0], env.amplitude[:, 0]]))
    alone = dataclasses.replace(env, frequency=np.array([75.0]))
    drive = base.drive(flight.sample(np.array([0.3])))
    A = core_dynamics(drive, base.earth, base.baro)
    _, nu2, y2, _ = _tone_parts(base, drive, A, two)
    _, nu1, y1, _ = _tone_parts(base, drive, A, alone)
    for a in range(3):
        assert nu2[2 * a + 1] == pytest.approx(nu1[a], rel=1e-15)
        np.testing.assert_allclose(y2[0, 2 * a + 1], y1[0, a], rtol=1e-12, atol=1e-12 * np.abs(y1).max())


@pytest.mark.parametrize("tones", [3, 14])
def test_monomial_grouping_is_exact_for_many_tones(tones):
    """The (monomial, column) entries are grouped by integer keys; for 14
    tones (42 phases, beyond one 53-bit key) every pair +-m on a column must
    be one group holding the sum of its entries, the partner's conjugated,
    as grouping the rows themselves (np.unique on a canonical form) gives;
    and the lookup table finds every entry under either sign."""
    from covins.vibration.start_value import _summed, _Table

    rng = np.random.default_rng(tones)
    P = 3 * tones
    base = np.zeros((60, P), dtype=np.int8)
    for row in base:
        row[rng.choice(P, 3, replace=False)] = rng.integers(-2, 3, 3)
    base[0] = 0
    base[1, 0], base[1, P - 1] = 1, 1                  # e_0 + e_last and e_last alone
    base[2, P - 1] = 1
    exps = np.concatenate([base, -base[:30], base[10:40]])
    cols = rng.integers(0, 3, exps.shape[0])
    cols[60:90] = cols[:30]
    cols[90:] = cols[10:40]
    coef = rng.normal(size=(exps.shape[0], 2)) + 1j * rng.normal(size=(exps.shape[0], 2))
    got_e, got_c, got_x = _summed(exps, cols, coef)
    want: dict = {}
    for m, c, x in zip(exps.tolist(), cols.tolist(), coef):
        key = (min(tuple(m), tuple(-v for v in m)), c)
        x = x if tuple(m) == key[0] else np.conj(x)
        want[key] = want.get(key, 0) + x
    assert len(want) == got_e.shape[0]
    for m, c, x in zip(got_e.tolist(), got_c.tolist(), got_x):
        key = (min(tuple(m), tuple(-v for v in m)), c)
        np.testing.assert_allclose(x if tuple(m) == key[0] else np.conj(x), want[key],
                                   rtol=1e-14)
    from covins.vibration.start_value import _keys, _keys_numpy

    for a, b in zip(_keys(exps, cols), _keys_numpy(exps, cols)):    # compiled and twin
        np.testing.assert_array_equal(a, b)
    table = _Table(got_e, got_c)
    rows, flips = table.rows(np.concatenate([got_e, -got_e]), np.concatenate([got_c, got_c]))
    n = got_e.shape[0]
    assert np.all(rows == np.tile(np.arange(n), 2))
    nonzero = np.any(got_e != 0, axis=1)
    assert np.all(flips[n:][nonzero] != flips[:n][nonzero])


def test_group_runs_compiled_equal_their_numpy_twin_and_catch_a_mix_collision(monkeypatch):
    """_groups sorts the rows by one integer mix of their keys and then
    walks the runs of equal mixes (_runs, compiled; _runs_numpy its twin):
    both give the same groups and starts on 2,000 random keys, and both
    report a collision (two rows of equal mix but different keys, made by
    hand) instead of merging them, where _groups then sorts on the keys
    themselves and still finds the two groups."""
    from covins.vibration.start_value import _groups, _mix, _runs, _runs_numpy

    rng = np.random.default_rng(5)
    keys = rng.integers(0, 4, (2000, 3)).astype(np.int64)
    mix = _mix(keys)
    order = np.argsort(mix, kind="stable")
    out = [(np.empty(2000, np.int64), np.empty(2000, bool)) for _ in range(2)]
    assert _runs(order, mix, keys, *out[0]) and _runs_numpy(order, mix, keys, *out[1])
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)
    assert out[0][1].sum() == np.unique(keys, axis=0).shape[0]
    clash = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.int64)
    mix = np.zeros(2, dtype=np.int64)                          # equal mixes, different keys
    for runs in (_runs, _runs_numpy):
        assert not runs(np.arange(2), mix, clash, np.empty(2, np.int64), np.empty(2, bool))
    from covins.vibration import start_value as sv

    exps = np.array([[1, 0], [0, 1], [-1, 0], [1, 0]], dtype=np.int8)
    want = _groups(exps, np.array([4, 4, 4, 5]))
    monkeypatch.setattr(sv, "_mix", lambda k: np.zeros(k.shape[0], dtype=np.int64))
    group, flip, first = _groups(exps, np.array([4, 4, 4, 5]))      # every mix collides
    assert first.size == 3 and group[0] == group[2] != group[1] != group[3] != group[0]
    np.testing.assert_array_equal(flip, want[1])
    assert len(set(zip(group.tolist(), want[0].tolist()))) == 3       # the same partition


def test_response_folds_use_the_responses_own_weights():
    """The start value folds into a unit response with the weight its
    quadratic form uses: for every product column the sum of its monomials'
    squared amplitudes is the response's phase-moment weight W_ik of
    covins.vibration.random_phase (independent axes, the C-130A's nine tones),
    whether or not the start value has an entry on each monomial."""
    from covins.vibration.start_value import _response_monomials

    model = _live_blocks(load_study("c130a-vibration").model)
    terms = random_phase_terms(model)
    cols, _, amps, _ = _response_monomials(model, terms)
    W = np.bincount(cols, weights=amps**2, minlength=terms.n_columns)
    first = terms.linear_omega.size * len(terms.live)
    for f in range(terms.pair_omega.size):
        for n, g in enumerate(terms.gyros):
            assert W[first + f * len(terms.gyros) + n] == pytest.approx(
                terms.pair_weight[g, f], rel=1e-12)
