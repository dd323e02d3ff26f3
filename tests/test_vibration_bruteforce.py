"""Fixed-phase vibration against a brute-force reference (issue 5, "What it must show").

Reference (tests/_bruteforce.py, independent of the propagator): the Lyapunov
ODE P' = F P + P F' + Q with F evaluated, at every RK4 sub-step of
1 / (800 x 51 Hz) = 1/40800 s, from the total specific force fbar + v(t)
(the tones of the C-130A environment at fixed phases) instead of the
propagator's rectified constant plus per-step closed forms. RK4 at this step
is converged to ~2e-7 on the smallest output (the east tilt at rest; its
error falls as h^5: 5e-6 at 400 steps per period, 1.7e-7 at 800).

What it shows (measured, see docs/vibration.md): with the vibration in
every specific-force term, the core's f^n x tilt coupling included, every
output sigma agrees to better than 1e-6, at rest and inside a coordinated
turn. The method carries the sensor columns' oscillation in its end-point
form (the slowly varying particular solution at the step ends; held at
mid-step it was off by 3e-2 in the turn), and the f^n x tilt coupling as the
sculling drift plus the second-order oscillations of
covins.vibration.oscillatory (left out: 4e-3 at rest, 1e-2 in the turn). At
the default max_angle of 0.05 rad the propagator's own Magnus error in the
roll-in (no vibration involved) is 1.2e-4 in the altitude sigma, so the turn
tests use 0.01 rad.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _bruteforce import bruteforce_covariance, phase_averaged_bruteforce  # noqa: E402

from covins.covariance.outputs import output_sigma
from covins.covariance.propagate import propagate
from covins.models import Alignment, load_model
from covins.profile import Start, fly, load_mission
from covins.study import load_study
from covins.vibration import load_environment

PER_PERIOD = 800          # RK4 steps per 51 Hz period: 40.8 kHz
TOLERANCE = 1e-6


def worst_relative(study_outputs, ours, reference) -> dict[str, float]:
    """max over output times of |sigma - sigma_ref| / sigma_ref, per study output."""
    out = {}
    for name in study_outputs:
        a, b = output_sigma(ours, name), output_sigma(reference, name)
        out[name] = float(np.max(np.abs(a - b) / b))
    return out


def rest_case():
    study = load_study("vibration-15min", ['vibration.phases="fixed"'])
    return study.outputs, study.model, study.flight


def turn_case(full_model: bool):
    """The C-130A's "Turn right to 180" (segment 7: 90 deg at 0.5 g, then straight)
    flown from the mission's own state at its start, 21770.5 s: same sources
    as c130a-vibration (fixed phases), or the whole sign3 model; errors start
    from the model's sigmas (alignment none)."""
    c130 = load_mission("c130a")
    at = fly(c130).sample(np.array([21770.5]))
    start = Start(float(at.lat[0]), float(at.lon[0]), float(at.alt[0]), float(at.yaw[0]),
                  float(at.speed[0]), float(at.pitch[0]))
    mission = dataclasses.replace(c130, start=start,
                                  segments=(dataclasses.replace(c130.segments[6], duration=60.0),))
    study = load_study("c130a-vibration", ['vibration.phases="fixed"'])
    model = study.model
    if full_model:
        model = dataclasses.replace(load_model("sign3"), vibration_dc=model.vibration_dc,
                                    vibration_tones=model.vibration_tones)
    return study.outputs, dataclasses.replace(model, alignment=Alignment("none")), fly(mission)


def compare(case, duration: float, core_vibration: bool, max_angle: float = 0.05):
    """Worst relative differences of propagate against the brute force."""
    outputs, model, flight = case
    times = np.arange(1.0, duration + 0.5, 1.0)
    reference = bruteforce_covariance(model, flight, times, per_period=PER_PERIOD,
                                      core_vibration=core_vibration)
    ours = propagate(model, flight, times, max_step=5.0, max_angle=max_angle, budget=False)
    return worst_relative(outputs, ours, reference)


def test_fixed_phases_at_rest_match_the_bruteforce_lyapunov_ode_short():
    """5 s of vibration-15min (fixed phases): every output sigma within 1e-6 of RK4
    on the Lyapunov ODE at 40.8 kHz with the full specific force in every term,
    the core's f^n x tilt included (measured worst 1.7e-7, the east tilt, where
    RK4 itself is at 2e-7; without the sculling drift and the second-order
    oscillations 4e-3, and the altitude, which at rest only vibration moves, 0.7)."""
    rel = compare(rest_case(), 5.0, core_vibration=True)
    assert max(rel.values()) < TOLERANCE, rel


@pytest.mark.slow
def test_fixed_phases_at_rest_match_the_bruteforce_lyapunov_ode_60s():
    """60 s of vibration-15min, as above."""
    rel = compare(rest_case(), 60.0, core_vibration=True)
    assert max(rel.values()) < TOLERANCE, rel


def test_fixed_phases_in_a_coordinated_turn_match_the_bruteforce_short():
    """5 s into the C-130A's turn to 180 (roll-in), c130a-vibration sources, the
    full specific force, max_angle 0.01 rad: within 1e-6 (measured 3.3e-7, the
    altitude; 2.2e-5 without the slowly varying correction of the sculling drift)."""
    rel = compare(turn_case(False), 5.0, core_vibration=True, max_angle=0.01)
    assert max(rel.values()) < TOLERANCE, rel


@pytest.mark.slow
@pytest.mark.parametrize("full_model", [False, True], ids=["study-sources", "sign3"])
def test_fixed_phases_in_a_coordinated_turn_match_the_bruteforce_60s(full_model):
    """60 s inside the turn (roll-in, 43 s at 0.5 g, roll-out), the full specific
    force, max_angle 0.01 rad: within 1e-6."""
    rel = compare(turn_case(full_model), 60.0, core_vibration=True, max_angle=0.01)
    assert max(rel.values()) < TOLERANCE, rel


def one_tone_environment():
    env = load_environment("c130a")
    return dataclasses.replace(env, frequency=env.frequency[:1], amplitude=env.amplitude[:, :1],
                               phase=np.zeros((3, 1)))


def test_phase_grid_average_is_exact_for_one_tone_per_axis():
    """Averaging over 3 and over 4 equally spaced phases per axis gives the same
    covariance (both exact: P is a trigonometric polynomial of degree <= 2 in
    each phase; phase_averaged_bruteforce), while single phase draws differ
    from it by far more (so the check can fail)."""
    _, model, flight = rest_case()
    env = one_tone_environment()
    times = np.array([0.1, 0.2])
    kw = dict(per_period=100)
    three = phase_averaged_bruteforce(model, flight, times, env, points=3, **kw)
    four = phase_averaged_bruteforce(model, flight, times, env, points=4, **kw)
    one = bruteforce_covariance(model, flight, times, env, np.full((3, 1), 0.3),
                                core_vibration=False, **kw)
    var3, var4, var1 = (np.diagonal(r.core_cov, axis1=1, axis2=2)[:, 6:9]
                        for r in (three, four, one))
    assert np.max(np.abs(var3 - var4) / var4) < 1e-10
    assert np.max(np.abs(var1 - var4) / var4) > 1e-2
