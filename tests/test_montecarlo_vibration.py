"""The sinusoidal-series vibration Monte Carlo against the exact covariance.

References: the closed form at rest with every oscillatory term
(tests/test_vibration_exact.py) for the compiled kernel with fixed phases;
for random phases, sample statistics with the kurtosis-corrected interval
(the errors are far from Gaussian: D times sums of cosines of random phases).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from covins.covariance.propagate import propagate
from covins.montecarlo.statistics import Moments, sigma_interval
from covins.montecarlo.vibration import _kernel, simulate_vibration
from covins.study import load_study
from covins.vibration import load_environment

sys.path.insert(0, str(Path(__file__).parent))
from test_vibration_exact import exact_core_variance, setup  # noqa: E402


def test_kernel_follows_the_exact_closed_form_with_fixed_phases():
    """One g^2 coefficient at a time, RK4 at 1 kHz: within 3e-3 of each state's
    largest value (RK4's error on the oscillatory part: (w h)^4 / 2880 = 2.5e-2
    per cycle at 459 Hz and 1 ms steps, on a share of a few per cent; measured
    at most 2.8e-3, and 3e-4 at the final time)."""
    env, model, flight = setup(60.0)
    times = np.linspace(5.0, 60.0, 12)
    h = 1e-3
    drive = model.drive(flight.sample(np.array([0.5])))
    A = np.ascontiguousarray(model.evaluate(drive).core[:, :9, :9])
    C, fbar = np.ascontiguousarray(drive.c_sn), np.ascontiguousarray(drive.f_s)
    sigma = np.array([model.layout.state(f"gyro_g2.{a}").sigma0 for a in "xyz"])
    for i in range(3):
        D = np.zeros((1, 3))
        D[0, i] = sigma[i]
        out = np.zeros((1, times.size, 9))
        _kernel(A, C, fbar, 1.0, h, int(round(60 / h)), D,
                (env.amplitude * np.exp(1j * env.phase))[None],
                np.exp(1j * env.omega * h / 2), np.rint(times / h).astype(np.int64), out,
                True, 0, 0.0, np.zeros(1, dtype=np.int64))
        alone = model.scaled({f"gyro_g2.{a}": 0.0 for j, a in enumerate("xyz") if j != i})
        exact = np.sqrt(exact_core_variance(env, alone, flight, times))
        scale = exact.max(axis=0) + 1e-300
        assert np.all(np.abs(np.abs(out[0]) - exact) <= 3e-3 * scale), \
            (np.abs(np.abs(out[0]) - exact) / scale).max(axis=0)


def test_random_phase_monte_carlo_agrees_with_the_covariance():
    study = load_study("vibration-15min")
    env = load_environment("c130a")
    times = np.arange(0.0, 120.1, 30.0)
    runs = 150
    samples = simulate_vibration(study.model, env, study.flight, times, range(runs), seed=5)
    cov = propagate(study.model, study.flight, times)
    sigma = np.sqrt(cov.state_var[-1, :9])
    m = Moments.of(samples)
    kurt = m.kurtosis[-1]
    assert np.all(kurt > 4.0), kurt            # heavy tails: a chi-square interval would not hold
    lo, hi = sigma_interval(m.std[-1], runs, 0.999, kurt)
    inside = (lo <= sigma) & (sigma <= hi)
    assert inside.all(), (m.std[-1] / sigma, lo / sigma, hi / sigma)


def test_mc_command_superposes_the_sinusoidal_series_on_the_slow_model(tmp_path, capsys):
    """covins mc --vibration series: the seed's split (slow model + sinusoidal
    series at 1 kHz with the same g^2 coefficients), checked against the
    covariance with kurtosis-corrected intervals."""
    import json

    from covins.cli import main

    out = tmp_path / "mc"
    assert main(["mc", "vibration-15min", "--runs", "40", "--seed", "3", "--out", str(out),
                 "--vibration", "series", "--executor", "local:2", "--batch-size", "20",
                 "--output-step", "300", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert all(c["pass"] for c in summary["compare"].values()), summary["compare"]


def test_phase_wander_is_reproducible_and_off_by_default():
    import math

    study = load_study("vibration-15min")
    env = load_environment("c130a")
    times = np.array([0.0, 10.0, 20.0])
    base = simulate_vibration(study.model, env, study.flight, times, range(3), 2)
    still = simulate_vibration(study.model, env, study.flight, times, range(3), 2,
                               phase_step=0.0, phase_interval=0.02)
    a = simulate_vibration(study.model, env, study.flight, times, range(3), 2,
                           phase_step=math.radians(1.0), phase_interval=0.02)
    b = simulate_vibration(study.model, env, study.flight, times, [0, 1, 2], 2,
                           phase_step=math.radians(1.0), phase_interval=0.02)
    assert np.array_equal(base, still)
    assert np.array_equal(a, b) and not np.array_equal(a, base)


@pytest.mark.slow
def test_diffusing_phase_monte_carlo_agrees_with_the_covariance():
    """The seed's phase wander (1 deg every 20 samples at 1 kHz), 600 runs over
    15 minutes (about 2.5 min): the covariance's Markov equivalent lies inside
    the kurtosis-corrected intervals (measured ratios 0.89-1.08)."""
    import math

    study = load_study("vibration-15min", ['vibration.phases="diffusing"'])
    env = load_environment("c130a")
    times = np.arange(0.0, 900.1, 150.0)
    runs = 600
    samples = simulate_vibration(study.model, env, study.flight, times, range(runs), 5,
                                 phase_step=math.radians(1.0), phase_interval=0.02)
    sigma = np.sqrt(propagate(study.model, study.flight, times).state_var[-1, :9])
    m = Moments.of(samples)
    lo, hi = sigma_interval(m.std[-1], runs, 0.999, m.kurtosis[-1])
    assert np.all((lo <= sigma) & (sigma <= hi)), (m.std[-1] / sigma)
