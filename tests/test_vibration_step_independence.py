"""Step independence of the vibration covariance (issue 5, "What it must show").

Reference: the same propagation with 1 s maximum steps. Every step of the
propagator is exact for its own F (structured Magnus exponential; rectified
constant; oscillatory terms in closed form), so at rest, where F is constant,
1 s and 10 s steps differ by rounding only (tolerance 1e-10; measured 2e-13).
On a flight the Magnus generator is fourth order where F varies within a
step: the difference is its error, O(h^4) (measured 8.8e-6 in the altitude
sigma at 10 s in the takeoff roll, 5.5e-7 with 5 s steps: the ratio 16 of
h^4), so the tolerance there is 1e-5 and the h^4 scaling is checked too.

With fixed phases on the flight the oscillatory terms take the end-point form
(covins.vibration.oscillatory): held at mid-step, their tone coefficients
made 1 s and 10 s differ by 8e-5 (azimuth, in the pull-up).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from covins.covariance.outputs import output_sigma
from covins.covariance.propagate import propagate
from covins.profile import fly, load_mission
from covins.study import load_study

PHASES = ("fixed", "uniform", "diffusing")


def relative_differences(study, flight, times, coarse: float = 10.0) -> dict[str, float]:
    """max over times of |sigma(coarse) - sigma(1 s)| / sigma(1 s) per study output."""
    fine = propagate(study.model, flight, times, max_step=1.0, budget=False)
    other = propagate(study.model, flight, times, max_step=coarse, budget=False)
    return {name: float(np.max(np.abs(output_sigma(other, name) - output_sigma(fine, name))
                               / output_sigma(fine, name))) for name in study.outputs}


def departure():
    """The C-130A's first 300.5 s: takeoff roll, rotation and climb, and the
    departure turn to 045 with its roll-in and roll-out (segments 1-2 and the
    first 70 s of 3)."""
    c130 = load_mission("c130a")
    turn = dataclasses.replace(c130.segments[2], duration=70.0)
    return fly(dataclasses.replace(c130, segments=c130.segments[:2] + (turn,)))


@pytest.mark.parametrize("phases", PHASES)
def test_one_and_ten_second_steps_agree_at_rest(phases):
    """vibration-15min, outputs every 10 s to 300 s: within 1e-10 (rounding)."""
    study = load_study("vibration-15min", [f'vibration.phases="{phases}"'])
    rel = relative_differences(study, study.flight, np.arange(10.0, 301.0, 10.0))
    assert max(rel.values()) < 1e-10, rel


@pytest.mark.parametrize("phases, coarse", [("uniform", 10.0), ("diffusing", 6.0)])
def test_one_and_ten_second_steps_agree_through_takeoff_climb_and_turn(phases, coarse):
    """c130a-vibration sources on the departure: within 1e-5, and the coarse
    difference is 2^4 = 16 times the one at half the step (Magnus fourth
    order) within 20 %. Diffusing phases cap the step at 6.6 s (their
    sculling states of the triple products decorrelate in 26 s,
    covins.vibration.sculling), so there the steps are 6 and 3 s, with
    outputs every 12 s."""
    study = load_study("c130a-vibration", [f'vibration.phases="{phases}"'])
    flight, times = departure(), np.arange(2 * coarse, 301.0, 2 * coarse)
    big = relative_differences(study, flight, times, coarse)
    half = relative_differences(study, flight, times, coarse / 2)
    assert max(big.values()) < 1e-5, big
    worst = max(big, key=big.get)
    assert 16 / 1.2 < big[worst] / half[worst] < 16 * 1.2, (big[worst], half[worst])


def test_fixed_phases_one_and_ten_second_steps_agree_on_the_departure():
    """Fixed phases on the departure, oscillatory terms in the end-point form:
    within 1e-5 as for the other phase models (same Magnus error)."""
    study = load_study("c130a-vibration", ['vibration.phases="fixed"'])
    flight, times = departure(), np.arange(10.0, 301.0, 10.0)
    rel = relative_differences(study, flight, times)
    assert max(rel.values()) < 1e-5, rel


def test_fixed_phases_noise_shares_do_not_depend_on_the_step_at_rest():
    """Every SIGN-III source (c130a-total) with fixed-phase vibration, at rest:
    each noise source's budget share at 1 to 30 s with 5 s and 0.5 s steps
    within 1e-10 of its largest value (rounding; steps at rest are exact).
    The noise that enters the slow state over a step reaches x_c through
    (I + Y1), and a noise-driven sensor state's through Z1 (the gyro drifts,
    on which V has entries): without those, 1.6e-5 of the gyro x drift
    noise's share (covins.vibration.oscillatory.fixed_phase_step)."""
    study = load_study("c130a-total", ['vibration.model="c130a"', 'vibration.phases="fixed"'])
    flight = load_study("vibration-15min").flight
    times = np.array([0.0, 1.0, 2.0, 5.0, 10.0, 30.0])
    coarse, fine = (propagate(study.model, flight, times, max_step=h) for h in (5.0, 0.5))
    noise = [i for i, src in enumerate(fine.sources) if src.kind == "noise"]
    a, b = coarse.source_core_var[1:, noise], fine.source_core_var[1:, noise]
    scale = np.abs(b).max(axis=(0, 2))
    live = scale > 0
    rel = np.abs(a - b).max(axis=(0, 2))[live] / scale[live]
    assert live.sum() >= 6 and np.max(rel) < 1e-10, dict(zip(np.array(noise)[live], rel))
