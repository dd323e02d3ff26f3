"""The seed's integrated-effect method (covins.vibration.integrated_effect).

References, independent of the propagator and of the module:

- at rest F is constant; a gyro drift u that is a random constant of
  variance v gives the core covariance v x(t) x(t)', with
  x(t) = integral_0^t exp(A s) ds b (one Van Loan exponential), b = -C_s^n e_i
  in the tilt rows; a first-order Markov drift (time constant tau, variance v)
  gives the covariance of the augmented system [[A, b], [0, -1/tau]] with
  white noise 2 v / tau on u (again one Van Loan exponential);
- the seed's increment per interval for one tone per axis: D k T c cos(dphi),
  c the product of the pair's amplitudes, k = 1/2 (its code) or 1 (its
  printed Eq. 34): with a uniform phase difference the drift has variance
  sigma_D^2 k^2 c^2 / 2;
- for t much shorter than the Schuler period a horizontal tilt drift u(s)
  gives the position error g integral_0^t (t - s)^2 / 2 u(s) ds, so a Markov
  drift against a constant one scales the position variance by
  E[exp(-t |X - Y| / tau)], X, Y independent with density 3 x^2 on [0, 1]
  (a double quadrature here).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import dblquad
from scipy.linalg import expm

from covins.covariance.outputs import output_sigma
from covins.covariance.propagate import propagate
from covins.errors import InputError
from covins.models import Alignment, load_model
from covins.profile import Mission, Segment, Start, fly
from covins.study import load_study
from covins.vibration import ToneEnvironment
from covins.vibration.integrated_effect import (SEED_TABLE_11, equivalent_time_constant,
                                                injection_lag_factor, interval_effect,
                                                seed_method_comparison, with_integrated_effect)
from covins.vibration.rectification import PAIRS

FT = 0.3048


def one_tone(amplitude_ft) -> ToneEnvironment:
    """One 51 Hz tone per sensor axis (x down, y nose, z right wing)."""
    return ToneEnvironment("one tone", np.array([51.0]),
                           np.asarray(amplitude_ft, dtype=float)[:, None] * FT)


def at_rest(duration: float):
    model = load_model("sign3").only(["gyro_g2"])
    model = dataclasses.replace(model, alignment=Alignment("none"))
    flight = fly(Mission("rest", Start(math.radians(35), math.radians(-90), 0.0, 0.0, 0.0),
                         (Segment(duration, "straight"),)))
    return model, flight


def closed_form_core_variance(model, flight, env, times, k, tau=math.inf) -> np.ndarray:
    """Core variances at ``times`` for the seed's drifts D_i k c_i cos(dphi), uniform
    phase differences, constant (tau infinite) or Markov with time constant tau."""
    drive = model.drive(flight.sample(np.array([0.0])))
    A = model.evaluate(drive).core[0]
    nc = A.shape[0]
    c_sn = drive.c_sn[0]
    var = np.zeros((len(times), nc))
    for i, (a, b_axis) in enumerate(PAIRS):
        c = env.amplitude[a, 0] * env.amplitude[b_axis, 0]
        sigma_d = model.layout.state(f"gyro_g2.{'xyz'[i]}").sigma0
        v = sigma_d**2 * k**2 * c**2 / 2
        n = nc + 1
        F = np.zeros((n, n))
        F[:nc, :nc] = A
        F[6:9, nc] = -c_sn[:, i]
        Q = np.zeros((n, n))
        if math.isfinite(tau):
            F[nc, nc] = -1 / tau
            Q[nc, nc] = 2 * v / tau
        P = np.zeros((n, n))
        P[nc, nc] = v
        h = 1.0                                     # Van Loan step, s: [[-F, Q], [0, F']] h
        big = np.zeros((2 * n, 2 * n))
        big[:n, :n], big[:n, n:], big[n:, n:] = -F * h, Q * h, F.T * h
        E = expm(big)
        phi = E[n:, n:].T
        qd = phi @ E[:n, n:]
        now = 0.0
        for m, t in enumerate(times):
            while now < t - 1e-9:
                P = phi @ P @ phi.T + qd
                now += h
            var[m] += np.diag(P)[:nc]
    return var


@pytest.mark.parametrize("seed_factor, k", [(True, 0.5), (False, 1.0)])
def test_one_tone_per_axis_at_rest_matches_the_closed_form(seed_factor, k):
    """Constant uniform phases, 15 minutes: every navigation sigma within 1e-9 of
    the closed form (module docstring), for the code's k = 1/2 and Eq. 34's k = 1."""
    model, flight = at_rest(900.0)
    env = one_tone([0.3, 0.6, 1.8])
    times = np.array([60.0, 300.0, 900.0])
    ours = propagate(with_integrated_effect(model, env, 2.0, "uniform", 0.0, seed_factor),
                     flight, times, max_step=5.0, budget=False).state_var[:, :9]
    exact = closed_form_core_variance(model, flight, env, times, k)[:, :9]
    rel = np.abs(np.sqrt(ours) - np.sqrt(exact)) / np.sqrt(exact)
    assert rel.max() < 1e-9, rel.max(axis=0)


@pytest.mark.parametrize("interval", [0.5, 2.0, 20.0])
def test_phase_step_per_injection_matches_the_markov_closed_form(interval):
    """The code's phase step once per injection (10 deg): a Markov drift of time
    constant T / step^2 (correlation exp(-step^2) per interval, exact at every
    lag kT); against the augmented closed form within 1e-9 at 15 minutes."""
    model, flight = at_rest(900.0)
    env = one_tone([0.3, 0.6, 1.8])
    step = math.radians(10.0)
    tau = equivalent_time_constant(interval, step)
    assert math.exp(-interval / tau) == pytest.approx(math.exp(-step**2), rel=1e-14)
    times = np.array([300.0, 900.0])
    ours = propagate(with_integrated_effect(model, env, interval, "diffusing", step),
                     flight, times, max_step=5.0, budget=False).state_var[:, :9]
    exact = closed_form_core_variance(model, flight, env, times, 0.5, tau)[:, :9]
    rel = np.abs(np.sqrt(ours) - np.sqrt(exact)) / np.sqrt(exact)
    assert rel.max() < 1e-9, rel.max(axis=0)


def short_time_ratio(x: float) -> float:
    """sqrt(E[exp(-x |X - Y|)]), X, Y with density 3 u^2 on [0, 1]."""
    # symmetric in X, Y: twice the integral over w < u, where the kernel is smooth
    value, _ = dblquad(lambda w, u: 9 * u**2 * w**2 * math.exp(-x * (u - w)), 0, 1, 0,
                       lambda u: u, epsabs=1e-13, epsrel=1e-12)
    return math.sqrt(2 * value)


@pytest.mark.parametrize("interval", [0.2, 2.0, 20.0])
def test_the_interval_sets_how_much_the_phase_steps_average_away(interval):
    """One horizontal gyro (Z, about east at heading north: a_z = 0 leaves only
    the x-y pair), 60 s at rest, 10 deg per injection: the north position
    sigma over that with constant phases is sqrt(E[exp(-t|X-Y|/tau)]),
    tau = T / step^2 (module docstring). Tolerance 1e-3: the t^2 weights hold
    to (w_s t)^2 / 12 = 4.6e-4 (Schuler) and the earth-rate coupling enters at
    (Omega t)^2 = 2e-5; the ratio is a weighted mean of a kernel in [0, 1]."""
    t = 60.0
    model, flight = at_rest(t)
    env = one_tone([0.3, 0.6, 0.0])
    step = math.radians(10.0)
    tau = equivalent_time_constant(interval, step)

    def north(phases, s):
        result = propagate(with_integrated_effect(model, env, interval, phases, s), flight,
                           np.array([t]), max_step=1.0, budget=False)
        return output_sigma(result, "north_ft")[-1]

    ratio = north("diffusing", step) / north("uniform", 0.0)
    assert ratio == pytest.approx(short_time_ratio(t / tau), abs=1e-3)
    assert ratio < 1 - 1e-3 if interval < 20 else ratio < 1


@pytest.mark.parametrize("interval", [2.0, 6.0, 20.0])
def test_the_seeds_attitude_only_injection_lags_by_the_short_time_factor(interval):
    """What the equivalent drift leaves out: the seed adds T u to the tilts at
    the end of each interval (x_k = exp(A T) x_(k-1) + T b, at rest, the Z gyro
    alone) instead of integrating u through the dynamics (integral_0^t
    exp(A s) ds b). Their horizontal position ratio at 60 s against
    (1 - 1/N)(1 - 1/(2N)); tolerance 1e-3, the Schuler and earth-rate terms
    the factor neglects (as in the test above)."""
    t = 60.0
    model, flight = at_rest(t)
    drive = model.drive(flight.sample(np.array([0.0])))
    A = model.evaluate(drive).core[0]
    nc = A.shape[0]
    b = np.zeros(nc)
    b[6:9] = -drive.c_sn[0][:, 2]
    step = expm(A * interval)
    seed = np.zeros(nc)
    for _ in range(int(round(t / interval))):
        seed = step @ seed + interval * b
    big = np.zeros((2 * nc, 2 * nc))
    big[:nc, :nc], big[:nc, nc:] = A * t, np.eye(nc) * t
    continuous = expm(big)[:nc, nc:] @ b
    ratio = np.hypot(*seed[:2]) / np.hypot(*continuous[:2])
    assert ratio == pytest.approx(injection_lag_factor(t, interval), abs=1e-3)


def radial_ft(overrides) -> float:
    study = load_study("vibration-15min", overrides)
    result = propagate(study.model, study.flight, study.times[-1:], budget=False)
    return output_sigma(result, "radial_ft")[-1] / FT


IE = ['vibration.method="integrated-effect"', 'vibration.injection_interval="2 s"']


def test_with_the_code_factor_the_integrated_effect_is_the_exact_rectified_drift():
    """The explanation's prediction: the code's factor 1/2 makes the injected
    drift the exact time average r_ab, so at 15 min with constant random phases
    the integrated effect over exact uniform is 1, and Eq. 34 as printed 2.
    Tolerance 2e-3: all the methods differ in is the oscillatory terms the
    interval integral drops, bounded by 2e-3 of the east position sigma at
    15 min in tests/test_vibration_exact.py (zero where the exact uniform
    model does not carry them)."""
    exact = radial_ft([])
    seed = radial_ft(IE)
    printed = radial_ft(IE + ["vibration.seed_factor=false"])
    assert seed / exact == pytest.approx(1.0, abs=2e-3)
    assert printed / seed == pytest.approx(2.0, rel=1e-12)


def test_the_codes_phase_step_at_the_seeds_wander_rate_is_the_exact_diffusing_result():
    """Only step^2 / T matters: 1 deg per injection every 0.02 s is the exact
    diffusing model at the seed's 1 deg every 0.02 s (both time constant
    T / step^2 = 65.7 s), up to the oscillatory terms (2e-3, as above); at
    T = 2 s the same step averages almost nothing away (tau = 6566 s: by the
    short-time formula 1 - 3 t / (28 tau) = 0.985, within 2 % of constant phases)."""
    walk = ['vibration.phases="diffusing"', 'vibration.phase_step="1 deg"']
    exact = radial_ft(walk + ['vibration.phase_interval="0.02 s"'])
    ie = radial_ft(['vibration.method="integrated-effect"',
                    'vibration.injection_interval="0.02 s"'] + walk)
    assert ie / exact == pytest.approx(1.0, abs=2e-3)
    slow = radial_ft(IE + walk)
    assert 0.98 < slow / radial_ft(IE) < 1.0


def test_interval_effect_is_eq_34_with_the_codes_half():
    """Eq. 32 for one tone per axis: I = T A B cos(a - b) / 2 for the pair,
    by hand: T = 2 s, A_y = 0.6, A_z = 1.8 ft/s^2, phases 0 and 60 deg."""
    env = dataclasses.replace(one_tone([0.3, 0.6, 1.8]),
                              phase=np.array([[0.0], [0.0], [math.radians(60)]]))
    x_gyro = 2.0 * (0.6 * FT) * (1.8 * FT) * 0.5 / 2
    assert interval_effect(env, 2.0)[0] == pytest.approx(x_gyro, rel=1e-14)
    assert interval_effect(env, 2.0, seed_factor=False)[0] == pytest.approx(2 * x_gyro,
                                                                            rel=1e-14)
    with pytest.raises(InputError, match="injection interval must be positive"):
        interval_effect(env, 0.0)


def test_bad_study_keys_name_the_file_and_key():
    with pytest.raises(InputError, match="key 'method'.*exact.*integrated-effect"):
        load_study("vibration-15min", ['vibration.method="integrated"'])
    with pytest.raises(InputError, match="key 'injection_interval'.*positive"):
        load_study("vibration-15min", IE[:1] + ['vibration.injection_interval="0 s"'])
    with pytest.raises(InputError, match="key 'injection_interval'.*expected time"):
        load_study("vibration-15min", IE[:1] + ['vibration.injection_interval="2 m"'])
    with pytest.raises(InputError, match="key 'seed_factor'.*true or false"):
        load_study("vibration-15min", IE + ["vibration.seed_factor=1"])
    with pytest.raises(InputError, match="key 'phase_step'.*positive"):
        load_study("vibration-15min", IE + ['vibration.phases="diffusing"',
                                            'vibration.phase_step="0 deg"'])


def test_seed_method_comparison_keeps_the_published_numbers_apart():
    """The published numbers verbatim (Table 11), the computed ones as above:
    exact uniform 0.2478 ft (docs/vibration.md), the code's factor equal to it
    within 2e-3, Eq. 34 as printed twice that."""
    out = seed_method_comparison()
    for name, value in SEED_TABLE_11.items():
        assert out[name] == value
    assert out["exact, uniform phases"] == pytest.approx(0.2478, abs=5e-4)
    assert "exact, fixed phases (the environment's)" not in out     # c130a has none
    seed = out["integrated effect (seed code, factor 1/2), T = 2 s, constant phases"]
    printed = out["integrated effect (Eq. 34 as printed, no 1/2), T = 2 s, constant phases"]
    assert seed / out["exact, uniform phases"] == pytest.approx(1.0, abs=2e-3)
    assert printed / seed == pytest.approx(2.0, rel=1e-12)


def test_coherent_in_phase_axes_give_the_summed_products():
    """A single sinusoid along one direction has in-phase axis components, so
    each pair rectifies to D sum_i A_ai A_bi / 2 with no phase averaging: the
    15-minute radial sigma over that with independent uniform phases is, gyro
    by gyro, sum_i c_i / 2 over sqrt(sum_i c_i^2 / 8). One tone per axis
    makes it sqrt(2) for every gyro, hence for the radial sigma; the oscillatory
    terms differ between the two (2e-3, as above)."""
    from covins.vibration.integrated_effect import _coherent_radial_ft, _radial_ft
    from covins.vibration.rectification import with_vibration

    env = one_tone([0.3, 0.6, 1.8])
    bare = load_study("vibration-15min", ['vibration.model="none"']).model
    independent = _radial_ft([], with_vibration(bare, env, "uniform"))
    assert _coherent_radial_ft(env, 900.0) / independent == pytest.approx(math.sqrt(2), rel=2e-3)
