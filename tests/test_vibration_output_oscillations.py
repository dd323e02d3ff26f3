"""The oscillations at the output times under random phases
(covins.vibration.output_oscillations).

References: the brute bookkeeping of tests/_output_oscillations.py (every
term written out per phase monomial, one output at a time, from the state
read out of the recursion after every step), a direct group-by-group sum of
the random states' terms for their closed form, and the propagator with
every term at every output for the tolerance that stops them. Against the
exact phase average of fixed-phase runs: tests/test_vibration_sculling.py.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import covins.covariance.propagate as propagate_module
from covins.covariance.propagate import _live_blocks, propagate
from covins.study import load_study
from covins.vibration import with_vibration
from covins.vibration import output_oscillations as oo
from covins.vibration.random_phase import random_phase_terms

sys.path.insert(0, str(Path(__file__).parent))
from test_vibration_bruteforce import one_tone_environment, turn_case  # noqa: E402
from test_vibration_sculling import _bare  # noqa: E402


def _one_tone_case(case: str):
    if case == "rest":
        study = load_study("vibration-15min")
        base, flight, kw = _bare(study.model), study.flight, {}
    else:
        _, model, flight = turn_case(False)
        base, kw = _bare(model), {"max_angle": 0.01}
    env = dataclasses.replace(one_tone_environment(), phase=None)
    return _live_blocks(with_vibration(base, env, "uniform")), flight, kw


def _with_tolerance(monkeypatch, tol):
    monkeypatch.setattr(propagate_module, "OUTPUT_TERMS_TOL", tol)


@pytest.mark.parametrize("case", ["rest", "turn"])
def test_output_terms_equal_the_brute_bookkeeping(case, monkeypatch):
    """One tone per axis at rest and in the turn to 180: what the propagator
    adds at the outputs (every term at every output: tolerance 0) equals the
    brute bookkeeping of the same terms from the same carried state
    (tests/_output_oscillations.py) on every core variance at 1, 2, 5 and
    20 s to 1e-12 of the variance (measured 5e-16 at rest, 2.5e-16 in the
    turn; the terms themselves are up to 0.7 of the vertical velocity's
    variance at rest after 2 s and 1e-3 in the turn after 1 s)."""
    from _output_oscillations import with_output_oscillations

    model, flight, kw = _one_tone_case(case)
    times = np.array([1.0, 2.0, 5.0, 20.0])
    want = with_output_oscillations(model, flight, times, terms_only=True, **kw)
    every = np.arange(1.0, times.max() + 0.5)
    rows = (times - 1).astype(int)
    _with_tolerance(monkeypatch, 0.0)
    full = propagate(model, flight, every, chunk=1, max_step=1.0, budget=False, **kw).core_cov
    _with_tolerance(monkeypatch, None)
    bare = propagate(model, flight, every, chunk=1, max_step=1.0, budget=False, **kw).core_cov
    got, P = (full - bare)[rows], np.diagonal(full[rows], axis1=1, axis2=2)
    assert np.max(np.abs(np.diagonal(want, axis1=1, axis2=2)) / P) > 1e-4   # they matter
    gap = np.abs(np.diagonal(got - want, axis1=1, axis2=2)) / P
    assert np.max(gap) < 1e-12, gap


@pytest.mark.slow
def test_output_terms_equal_the_brute_bookkeeping_for_nine_tones(monkeypatch):
    """The same with the C-130A's nine tones at rest (vibration-15min: 94,000
    entries in 36,000 groups, where monomials of different tones collide) at
    1, 2, 5 and 20 s, to 1e-12 of each variance (measured 2.4e-15; the
    terms are up to 0.36 of the vertical velocity's variance)."""
    from _output_oscillations import with_output_oscillations

    study = load_study("vibration-15min")
    model, flight = _live_blocks(study.model), study.flight
    times = np.array([1.0, 2.0, 5.0, 20.0])
    want = with_output_oscillations(model, flight, times, terms_only=True)
    every = np.arange(1.0, times.max() + 0.5)
    rows = (times - 1).astype(int)
    _with_tolerance(monkeypatch, 0.0)
    full = propagate(model, flight, every, chunk=1, max_step=1.0, budget=False).core_cov
    _with_tolerance(monkeypatch, None)
    bare = propagate(model, flight, every, chunk=1, max_step=1.0, budget=False).core_cov
    got, P = (full - bare)[rows], np.diagonal(full[rows], axis1=1, axis2=2)
    gap = np.abs(np.diagonal(got - want, axis1=1, axis2=2)) / P
    assert np.max(gap) < 1e-12, gap


def test_at_rest_the_turned_vibration_sums_equal_their_recomputation(monkeypatch):
    """vibration-15min (nine tones at rest), every term at every output over
    20 s: where the drive stands still, output_terms turns the V and W group
    sums of the first output by e^{j n.nu (t - t')} instead of forming them
    again. Against forming them at every output (the drive made to differ by
    its time), every core variance agrees to 1e-12 of itself (measured
    8.7e-16). The outputs are 0.93 s apart, so that the tones' phases differ
    between them (at whole seconds the harmonics of 51 Hz are all back at
    theirs): turning by e^{-j n.nu (t - t')} instead is off by 2.5e-2."""
    study = load_study("vibration-15min")
    model, flight = _live_blocks(study.model), study.flight
    times = 0.93 * np.arange(1.0, 22.0)
    _with_tolerance(monkeypatch, 0.0)
    kw = dict(chunk=8, max_step=1.0, budget=False)
    turns, turn = [], oo._turned_sums
    monkeypatch.setattr(oo, "_turned_sums", lambda *a: turns.append(1) or turn(*a))
    turned = propagate(model, flight, times, **kw).core_cov
    assert len(turns) >= times.size - 1                 # every output after the first
    calls = []
    drive_at = oo._drive_at
    monkeypatch.setattr(oo, "_drive_at", lambda d, o: calls.append(o) or
                        drive_at(d, o) + (d.time[o],))
    formed = propagate(model, flight, times, **kw).core_cov
    assert len(calls) >= times.size                   # every output formed
    P = np.diagonal(formed, axis1=1, axis2=2)
    gap = np.abs(np.diagonal(turned - formed, axis1=1, axis2=2)) / P
    assert np.max(gap) < 1e-12, gap


@pytest.mark.parametrize("case", ["nine tones at rest", "one tone in the turn"])
def test_the_outside_groups_closed_forms_and_bound_hold(case, monkeypatch):
    """covins.vibration.outside_groups against forming every group one by
    one, at every output of the first 20 s (vibration-15min's nine tones at
    rest; one tone per axis in the turn to 180). The groups split exactly:
    the inside pass plus a pass over the outside groups alone equals the pass
    over all of them (to 1e-13 of each variance; measured 4.8e-16 at rest,
    3.2e-21 in the turn); and of the outside pass, what the closed forms
    (Y_p rho_m against itself and against the start rest) leave is within
    the bound, at every output and core variance (measured at most 3.0e-6
    of the bound at rest, 0.23 in the turn: at rest the start rest's largest
    groups are inside, and what is left of it is far below its share of the
    bound). The bound is below 1e-6 of every judged variance from the first
    output on, so every output takes the inside and the closed forms only."""
    from covins.covariance.outputs import core_rows
    from covins.vibration import outside_groups as og

    if case == "nine tones at rest":
        study = load_study("vibration-15min")
        model, flight, kw = _live_blocks(study.model), study.flight, {}
        rows = core_rows(study.outputs, study.model)
    else:
        model, flight, kw = _one_tone_case("turn")
        rows = np.arange(model.n_core)
    windows, calls = [], []
    init, terms = oo.OutputWindow.__init__, oo.output_terms
    monkeypatch.setattr(oo.OutputWindow, "__init__",
                        lambda self, *a, **k: init(self, *a, **k) or windows.append(self))
    monkeypatch.setattr(oo, "output_terms", lambda osc, *a: calls.append((osc, a)) or
                        terms(osc, *a))
    _with_tolerance(monkeypatch, 0.0)                   # every output: both passes
    times = np.arange(1.0, 21.0)
    result = propagate(model, flight, times, chunk=8, max_step=1.0, budget=False, **kw)
    variance = dict(zip(times, np.diagonal(result.core_cov, axis1=1, axis2=2)))
    window = windows[0]
    out, osc, n = window.outside, window.osc, window.sigma2.size
    keep = out.inside_groups
    assert out.inside.column.size == keep.sum() < (0.15 if case[0] == "n" else 0.7) * keep.size
    outside = og._restricted(osc, ~keep)
    split, ratio, certified, seen = [], [], [], []
    for osc_call, args in calls:
        if osc_call is not osc:
            continue
        t, tr, R, phi0, points = args[2], args[4], args[6], args[8], args[9]
        P = np.array([variance[x] for x in t])
        seen += list(t)
        full, inside, rest = (terms(o, *args[:-1])[0] for o in (osc, out.inside, outside))
        split.append(np.max(np.abs(np.diagonal(inside + rest - full, axis1=1, axis2=2)) / P))
        Yt = points[2][2][..., 6:9]
        gram = oo.random_state_terms(osc, Yt, R, n, out.pairs)[0]
        left = rest - gram - og.rest_cross_terms(out, phi0, Yt, R, n)[0]
        rc, _, ra, _ = osc.response
        bound = og.outside_bound(out, model, points, np.swapaxes(tr[:, 6:9][:, :, rc] * ra, 1, 2),
                                 phi0)
        ratio.append(np.max(np.abs(np.diagonal(left, axis1=1, axis2=2)) / bound))
        certified += [x for x, b, p in zip(t, bound, P) if np.all(b[rows] <= 1e-6 * p[rows])]
    assert seen == list(times) and max(split) < 1e-13, split
    assert max(ratio) < 1.0, ratio
    assert certified == list(times), certified


def test_random_state_closed_form_equals_its_group_sum():
    """The part quadratic in the random states' responses
    (random_state_terms: 2 Re sum_(a, a') Y~_a M_aa' Y~_a'^H with the
    precomputed Gamma) equals the same terms summed group by group,
    sum_g 2 sigma_g^2 Re(Z_g Z_g^H) with Z_g the sum of the group's entries
    Y_p rho_m (each pair +-n once, conjugated where the entry is its pair's
    second), for the C-130A's nine tones and random Y and R, to 1e-13
    (measured 4e-15)."""
    study = load_study("vibration-15min")
    model = _live_blocks(study.model)
    terms = random_phase_terms(model)
    osc = oo.output_oscillations(model, terms, (), oo.v_columns(model, oo._generic_drive(model)))
    rng = np.random.default_rng(5)
    P, nc = osc.monomial.shape[1], model.n_core
    Yt = rng.normal(size=(2, P, nc, 3)) + 1j * rng.normal(size=(2, P, nc, 3))
    R = rng.normal(size=(2, osc.random_states.size, nc))
    n = model.layout.size
    got, per, _ = oo.random_state_terms(osc, Yt, R, n)
    lo, hi = osc.missing_cuts[2], osc.missing_cuts[3]
    group, flip = osc.missing_group[lo:hi], osc.missing_flip[lo:hi]
    Nm = osc.rho.shape[0]
    sigma2 = np.array([s.sigma0 ** 2 for s in model.layout.states])
    for o in range(2):
        rho = osc.rho @ R[o]                                           # (Nm, nc)
        Z = np.zeros((osc.column.size, nc), dtype=complex)
        for p in range(P):
            for m in range(Nm):
                e = p * Nm + m
                v = Yt[o, p] @ rho[m, 6:9]
                Z[group[e]] += np.conj(v) if flip[e] else v
        w = sigma2[osc.column][:, None]
        want = 2 * (Z.T @ np.conj(w * Z)).real
        assert np.max(np.abs(got[o] - want)) < 1e-13 * np.max(np.abs(want))
        np.testing.assert_allclose(per[o].sum(axis=0), np.diagonal(want), rtol=1e-13)


@pytest.mark.parametrize("outputs", ["whole seconds", "in a trough"])
def test_the_tolerance_leaves_out_less_than_it_states(outputs, monkeypatch):
    """vibration-15min (the C-130A's nine tones at rest from zero errors, the
    slowest case: only vibration moves the errors): with the default
    tolerance (1e-6 of every core variance) against every term at every
    output, every core variance agrees within 1e-6, at whole seconds over
    150 s (measured 6.9e-7, the vertical velocity after 93 s, where the second
    stage ends: every term over the first 25-32 s, the outside groups' rest
    only where its bound is not below the tolerance, the growing part to
    89-96 s) and with eight more outputs at 11.71 + n / 51 s, where the terms
    left out first nearly cancel at every one of them (the stop is judged by
    a bound valid at any phase of the tones: measured 1.0e-7; judged by the
    records' own values the first stage ended at 11.85 s and left out 7.5e-6
    at 12 s, from an independent review). A chunk of 7 steps gives the same
    to 1e-12 (the window decides record by record)."""
    study = load_study("vibration-15min")
    times = np.arange(0.0, 151.0)
    if outputs != "whole seconds":
        times = np.unique(np.concatenate([np.arange(0.0, 41.0), 11.71 + np.arange(8) / 51]))
    kw = dict(max_step=study.max_step, max_angle=study.max_angle, budget=False)
    default = propagate(study.model, study.flight, times, **kw).core_cov
    short = propagate(study.model, study.flight, times, chunk=7, **kw).core_cov
    _with_tolerance(monkeypatch, 0.0)
    every = propagate(study.model, study.flight, times, **kw).core_cov
    d, e = np.diagonal(default, axis1=1, axis2=2)[1:], np.diagonal(every, axis1=1, axis2=2)[1:]
    gap = np.abs(d - e) / np.where(e > 0, e, 1)
    assert np.max(gap) < 1e-6, np.max(gap)
    assert np.max(gap) > 1e-8                                  # something was left out
    s = np.diagonal(short, axis1=1, axis2=2)[1:]
    assert np.max(np.abs(s - d) / np.where(d > 0, d, 1)) < 1e-12


def test_the_tolerance_judged_on_the_study_outputs_holds_for_them(monkeypatch):
    """vibration-15min as the study runs it: the tolerance judged on the core
    variances its outputs are read from (covins.covariance.outputs.core_rows:
    all but the vertical velocity). Against every term at every output
    (whole seconds over 150 s), every study output's sigma agrees within
    5e-7 (1e-6 of its variance; measured 1.3e-7, the horizontal velocities
    at 18 s) and every judged core variance within 1e-6; the vertical
    velocity, not judged, leaves out more than that (the terms stop after
    17 s instead of 96 s: measured 9.6e-5 at 26 s)."""
    from covins.covariance.outputs import core_rows, output_sigma

    study = load_study("vibration-15min")
    rows = core_rows(study.outputs, study.model)
    assert study.model.layout.index("core.vel_u") not in rows and rows.size == 8
    times = np.arange(0.0, 151.0)
    kw = dict(max_step=study.max_step, max_angle=study.max_angle, budget=False)
    judged = propagate(study.model, study.flight, times, judge_rows=rows, **kw)
    _with_tolerance(monkeypatch, 0.0)
    every = propagate(study.model, study.flight, times, **kw)
    for name in study.outputs:
        a, b = output_sigma(judged, name)[1:], output_sigma(every, name)[1:]
        assert np.max(np.abs(a / b - 1)) < 5e-7, name
    d = np.diagonal(judged.core_cov, axis1=1, axis2=2)[1:]
    e = np.diagonal(every.core_cov, axis1=1, axis2=2)[1:]
    gap = np.max(np.abs(d / e - 1), axis=0)
    assert np.max(gap[rows]) < 1e-6, gap
    assert gap[study.model.layout.index("core.vel_u")] > 1e-6, gap


def test_a_ground_alignment_over_a_uniform_heading_matches_the_full_phase_average():
    """At rest after a ground alignment over a uniform heading (gyro drift,
    accelerometer bias and g^2 sources, one tone per axis), uniform phases
    against the exact phase average of 125 fixed-phase runs
    (tests/test_vibration_sculling.py): every core variance at 1, 5 and 20 s
    within 1e-12 (measured 4.2e-15), and the budget adds up to 1e-12. The
    start's -Y_p(0) (T_k - tbar) x_o, the maps' spread folded into the
    fluctuation, meets Y_p(t) Phi T_k x_o at the output times (StartEntries.spread);
    without that cross term the north velocity was 8.3e-3 off (an
    independent review had found 3.8e-9 of it on c130a-total's sources,
    where the other initial errors dominate)."""
    from test_vibration_sculling import _cube

    study = load_study("vibration-15min", [
        'mission.alignment="ground"', 'mission.alignment_heading="uniform"',
        'sources.only=["gyro drift", "accelerometer bias", "gyro g^2-sensitivity"]'])
    base, flight = _bare(study.model), study.flight
    env = dataclasses.replace(one_tone_environment(), phase=None)
    times = np.array([1.0, 5.0, 20.0])
    average = sum(propagate(with_vibration(base, dataclasses.replace(env, phase=phases), "fixed"),
                            flight, times, budget=False).core_cov for phases in _cube(5)) / 125
    ours = propagate(with_vibration(base, env, "uniform"), flight, times)
    got = np.diagonal(ours.core_cov, axis1=1, axis2=2)
    want = np.diagonal(average, axis1=1, axis2=2)
    assert np.max(np.abs(got / want - 1)) < 1e-12
    assert np.max(np.abs(ours.source_core_var.sum(axis=1) / got - 1)) < 1e-12


@pytest.mark.parametrize("sigma0, noise, markov", [(0.0, 1e4, False), (1.0, 1e4, False),
                                                   (1.0, 0.0, True)],
                         ids=["random walk from zero", "random walk from SIGN-III sigma",
                              "Markov, 30 s"])
def test_noise_driven_sensor_states_match_the_full_phase_average(sigma0, noise, markov,
                                                                 monkeypatch):
    """At rest with the gyro drifts (random walks, on whose columns V has
    entries, their noise 1e4 times SIGN-III's, their initial sigma as given
    or zero; or first-order Markov states of 30 s with SIGN-III's sigma,
    d = e^{-t/30 s}) and the g^2 sources, one tone per axis: uniform phases against
    the exact phase average of 125 fixed-phase runs (fixed phases carry the
    noise through (I + Y1) and Z1 in the step): every core variance at 1, 5
    and 20 s within 1e-12, and each drift source's share (initial and noise)
    within 1e-12 of the total. The terms of s_j(t) = s_j(0) + n_j(t) at the
    output times weigh with Var s_j(t) and meet X_0 through E[X_0 s_j(t)],
    the carried ones through s_j(0) and E[X_0 s_j(0)]. With sigma0^2 as the
    weight and P_sx for both, the random walk from zero was 5.9e-2 off in the
    altitude (its budget 5.6e-2 short), from SIGN-III's sigma 2.2e-4
    (measured now: 1.6e-14 and 1.1e-15; the shares 2e-15). Every term at
    every output (tolerance 0): with the default the outside groups' rest
    is left out where its bound is below 1e-6 of the variance (here from
    1 s on, 2.7e-10 of the vertical velocity's)."""
    from test_vibration_sculling import _cube

    study = load_study("vibration-15min", ['sources.only=["gyro drift", "gyro g^2-sensitivity"]'])
    base = _bare(study.model)
    base = dataclasses.replace(base, blocks=tuple(
        dataclasses.replace(b, states=tuple(dataclasses.replace(
            st, sigma0=st.sigma0 * sigma0, noise=st.noise * noise,
            **({"kind": "markov", "time_constant": 30.0} if markov else {})) for st in b.states))
        if b.name == "gyro_drift" else b for b in base.blocks))
    env = dataclasses.replace(one_tone_environment(), phase=None)
    times = np.array([1.0, 5.0, 20.0])
    _with_tolerance(monkeypatch, 0.0)
    cov, shares, last = 0.0, 0.0, None
    for phases in _cube(5):
        last = propagate(with_vibration(base, dataclasses.replace(env, phase=phases), "fixed"),
                         study.flight, times)
        cov, shares = cov + last.core_cov, shares + last.source_core_var
    ours = propagate(with_vibration(base, env, "uniform"), study.flight, times)
    got = np.diagonal(ours.core_cov, axis1=1, axis2=2)
    want = np.diagonal(cov / 125, axis1=1, axis2=2)
    assert np.max(np.abs(got / want - 1)) < 1e-12
    assert np.max(np.abs(ours.source_core_var.sum(axis=1) / got - 1)) < 1e-12
    names = [src.name for src in ours.sources]
    drift = [(names.index(src.name), i) for i, src in enumerate(last.sources)
             if src.name.startswith("gyro_drift")]
    assert len(drift) == (6 if sigma0 and (noise or markov) else 3)
    for j, i in drift:
        gap = np.abs(ours.source_core_var[:, j] - shares[:, i] / 125) / got
        assert np.max(gap) < 1e-12, (names[j], np.max(gap))


@pytest.mark.parametrize("phases", ["uniform", "fixed"])
def test_vibration_reaching_a_white_input_is_refused_by_name(phases):
    """White gyro drifts (an angle random walk as a white input): the
    oscillation of the tilt they drive at the vibration's frequencies needs
    the input's value at an instant, which a white input has not; both phase
    models refuse it and name the state."""
    study = load_study("vibration-15min", ['sources.only=["gyro drift", "gyro g^2-sensitivity"]'])
    base = _bare(study.model)
    base = dataclasses.replace(base, blocks=tuple(
        dataclasses.replace(b, states=tuple(dataclasses.replace(
            st, kind="white", sigma0=0.0, noise=1e-12) for st in b.states))
        if b.name == "gyro_drift" else b for b in base.blocks))
    env = dataclasses.replace(one_tone_environment(), phase=None)
    if phases == "fixed":
        env = dataclasses.replace(env, phase=np.zeros((3, 1)))
    with pytest.raises(ValueError, match="white input 'gyro_drift.x'"):
        propagate(with_vibration(base, env, phases), study.flight, np.array([1.0, 2.0]))


def test_every_source_of_the_full_model_with_vibration_adds_up():
    """c130a-total with the C-130A's vibration (uniform phases): every
    SIGN-III source, the asymmetric gyro scale factors among them (each acts
    on one sign of the rate: the structure must hold both), the ground
    alignment's initial errors; the output-time terms split over the sources
    so that the budget adds up to the total within 1e-12 over the first
    40 s (measured 5e-14)."""
    study = load_study("c130a-total", ['vibration.model="c130a"'])
    result = propagate(study.model, study.flight, np.arange(0.0, 41.0),
                       max_step=study.max_step, max_angle=study.max_angle)
    total = np.diagonal(result.core_cov, axis1=1, axis2=2)[1:]
    parts = result.source_core_var.sum(axis=1)[1:]
    assert np.max(np.abs(parts / total - 1)) < 1e-12
    latlon = result.source_latlon.sum(axis=1)[1:] - result.core_cov[1:, 1, 0]
    assert np.max(np.abs(latlon) / np.sqrt(total[:, 0] * total[:, 1])) < 1e-12


@pytest.mark.skipif(oo.njit is None, reason="numba not installed: the numpy twins run")
def test_compiled_group_kernels_equal_their_numpy_twins():
    """The compiled Y and W sums, the turned sums and the quadratic form (with
    the phase-free bound) against their numpy twins on random groups,
    conjugated entries, zero-weight groups and groups without carried terms
    among them, the sums also with entries of left-out groups (group -1,
    not in the order): within 1e-13 of each result's largest element
    (summation order only)."""
    from covins.vibration import group_sums as gs

    rng = np.random.default_rng(5)
    G, nc, P, R, L, n = 400, 9, 6, 30, 900, 20
    cplx = lambda *shape: rng.normal(size=shape) + 1j * rng.normal(size=shape)  # noqa: E731
    f, X, inv = cplx(P, 3), cplx(R, 3), cplx(L)
    tone, row, group = rng.integers(0, P, L), rng.integers(0, R, L), rng.integers(0, G, L)
    flip = rng.random(L) < 0.5
    a1, a2 = rng.normal(size=(nc, 3)), rng.normal(size=(nc, 3))
    T, Yt = cplx(R, 3), cplx(P, 3, nc)
    start = cplx(G, nc)                     # the sums add to what is there
    sums, groups = cplx(G // 3, nc), rng.permutation(G)[:G // 3]
    omega = rng.normal(0, 3e3, groups.size)
    Z = [start.copy(), start.copy()]
    for turn in (gs._turned_sums, gs._turned_sums_numpy):
        turn(sums, groups, omega, 0.93, Z[turn is gs._turned_sums])
    assert np.abs(Z[0] - Z[1]).max() <= 1e-13 * np.abs(Z[1]).max()
    # a restricted structure (covins.vibration.outside_groups) marks the entries
    # of the groups it leaves out by the group -1 and leaves them out of the order
    cut = np.where(rng.random(L) < 0.3, -1, group)
    kept = rng.permutation(np.nonzero(cut >= 0)[0])
    values, Z = cplx(L, nc), [start.copy(), start.copy()]
    gs._group_sums(values, cut, flip, Z[0])
    gs._group_sums_numpy(values, cut, flip, Z[1])
    assert np.abs(Z[0] - Z[1]).max() <= 1e-13 * np.abs(Z[1]).max()
    for compiled, twin, args in ((gs._w_sums, gs._w_sums_numpy,
                                  (f, X, tone, row, inv, a1, a2, group, flip,
                                   rng.permutation(L))),
                                 (gs._y_sums, gs._y_sums_numpy,
                                  (T, Yt, group[:P * R], flip[:P * R], rng.permutation(P * R))),
                                 (gs._w_sums, gs._w_sums_numpy,
                                  (f, X, tone, row, inv, a1, a2, cut, flip, kept)),
                                 (gs._y_sums, gs._y_sums_numpy,
                                  (T, Yt, cut[:P * R], flip[:P * R], kept[kept < P * R]))):
        Z = [start.copy(), start.copy()]
        compiled(*args, Z[0])
        twin(*args, Z[1])
        assert np.abs(Z[0] - Z[1]).max() <= 1e-13 * np.abs(Z[1]).max()
    Zg, Cg, Z2 = cplx(G, nc), cplx(G // 2, nc), cplx(G, nc)
    Z2[::3] = 0.0
    weight = np.where(rng.random(G) < 0.1, 0.0, rng.random(G))
    column = rng.integers(0, n, G)
    outs = []
    for form in (oo._form, oo._form_numpy):
        out = (np.zeros((nc, nc)), np.zeros((n, nc)), np.zeros(n), np.zeros(nc))
        form(Zg, Cg, Z2, weight, column, *out)
        outs.append(out)
    for compiled, twin in zip(*outs):
        assert np.abs(compiled - twin).max() <= 1e-13 * np.abs(twin).max()
