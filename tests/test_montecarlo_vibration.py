"""The sinusoidal-series vibration Monte Carlo against the exact covariance.

References: the closed form at rest with every oscillatory term
(tests/test_vibration_exact.py) for the compiled kernel with fixed phases;
for `covins mc --vibration series` the covariance (independent numerics:
Van Loan and the closed-form oscillatory integrals) through sample statistics,
with chi-square intervals for fixed phases (Gaussian errors) and the
kurtosis-corrected interval for random phases (far from Gaussian: D times sums
of cosines of random phases); for the coherent phase draws, the moments the
covariance assumes (covins.vibration.rectification.mean_square_products).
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
from test_montecarlo import write_rest_mission  # noqa: E402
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


# --- fixed phases and cross-axis coherence in `covins mc --vibration series` ---------------

def coherent_environment(folder) -> str:
    """The C-130A tones with coherent axes: (y, z) 0.9 at 20 deg, (x, z) 0.7 at
    30 deg, (x, y) 0.7 at 10 deg (= 30 - 20, as three coherent axes need; the
    distances sqrt(-2 ln gamma) 0.46, 0.84, 0.84 form a triangle)."""
    from covins.inputfiles import builtin_files

    text = builtin_files("vibration")["c130a"].read_text()
    path = folder / "c130a-coherent.toml"
    path.write_text(text + """
[correlation.yz]
coherence = 0.9
phase = "20 deg"
[correlation.xz]
coherence = 0.7
phase = "30 deg"
[correlation.xy]
coherence = 0.7
phase = "10 deg"
""")
    return str(path)


def series_check(tmp_path, sets, runs, covariance_sets=None):
    """Monte Carlo (sinusoidal series, 60 s at rest, 1 kHz) and its cross-check
    at level 0.999; with ``covariance_sets``, also against the covariance of
    that other study (to show the check can fail)."""
    from covins.covariance.outputs import output_sigma
    from covins.montecarlo.check import check_study
    from covins.montecarlo.compare import cross_check
    from covins.montecarlo.runner import McSpec

    spec = McSpec("vibration-15min", tuple(sets), runs, 13, 1.0, 30.0, 50, vibration="series")
    result = check_study(spec, tmp_path / "mc", "local:2", level=0.999)
    other = None
    if covariance_sets is not None:
        study = load_study("vibration-15min", list(covariance_sets))
        cov = propagate(study.model, study.flight, result.times, budget=False)
        sigma = np.stack([output_sigma(cov, n) for n in result.names], -1)
        other = cross_check(result.moments, result.names, result.kinds, sigma, level=0.999,
                            kurtosis_corrected=result.kurtosis_corrected)
    return result, other


def test_fixed_phase_series_agrees_with_the_covariance(tmp_path):
    """Fixed phases (the study's, from phase_seed): every run uses them, so the
    error is D times a deterministic function of time, Gaussian, and the
    chi-square intervals apply. 200 runs of 60 s: the covariance (rectified
    constant plus every oscillatory term integrated exactly) lies inside every
    interval and the means are consistent with zero. The uniform-phase
    covariance (sigmas 1.1 to 8 times larger here) is rejected by the same runs."""
    mission = f'study.mission="{write_rest_mission(tmp_path, 60.0)}"'
    result, uniform = series_check(tmp_path, [mission, 'vibration.phases="fixed"'], 200,
                                   [mission, 'vibration.phases="uniform"'])
    assert not result.kurtosis_corrected
    failed = {k: (v["ratio"], v["ratio_ci"], v["mean_ci"]) for k, v in result.check.items()
              if not v["pass"]}
    assert not failed, failed
    assert len(result.check) == 9
    assert sum(not v["pass"] for v in uniform.values()) >= 5, uniform


def test_fixed_phases_are_the_same_in_every_run():
    """With fixed phases the per-run error is exactly proportional to its D:
    two runs differ only by their g^2 coefficients (the kernel is linear in D)."""
    study = load_study("vibration-15min", ['vibration.phases="fixed"'])
    env = study.model.vibration_tones
    times = np.array([0.0, 5.0])
    D = np.zeros((3, 3))
    D[:, 0] = [1e-6, 2e-6, -3e-6]         # only the X gyro's coefficient
    out = simulate_vibration(study.model, env, study.flight, times, range(3), 4, D=D,
                             static=False, phases="fixed")
    assert np.allclose(out[1] / 2.0, out[0], rtol=1e-12, atol=0)
    assert np.allclose(out[2] / -3.0, out[0], rtol=1e-12, atol=0)
    assert np.abs(out[0, -1]).max() > 0


def test_coherent_phases_have_the_moments_the_covariance_uses():
    """Per pair and harmonic, E[e^{j d}] = gamma e^{j theta} and E[e^{2 j d}] =
    gamma^4 e^{2 j theta} (covins.vibration.rectification.mean_square_products),
    harmonics independent: E[e^{j (d_l - d_m)}] = gamma^2 for l != m. 20,000
    draws: standard error below 0.007 per moment."""
    import dataclasses
    import math

    from covins.montecarlo.phases import phase_model

    env = load_environment("c130a")
    gamma = (0.9, 0.7, 0.7)
    theta = tuple(math.radians(t) for t in (20.0, 30.0, 10.0))
    env = dataclasses.replace(env, coherence=gamma, relative_phase=theta)
    model = phase_model(env)
    rng = np.random.default_rng(3)
    alpha = np.array([model.draw(rng) for _ in range(20000)])          # (N, 3, K)
    for k, (a, b) in enumerate(((1, 2), (0, 2), (0, 1))):
        d = alpha[:, a] - alpha[:, b]
        m1, m2 = np.exp(1j * d).mean(axis=0), np.exp(2j * d).mean(axis=0)
        assert np.all(np.abs(m1 - gamma[k] * np.exp(1j * theta[k])) < 0.03), (k, m1)
        assert np.all(np.abs(m2 - gamma[k] ** 4 * np.exp(2j * theta[k])) < 0.03), (k, m2)
        cross = np.exp(1j * (d[:, 0] - d[:, 1])).mean()
        assert abs(cross - gamma[k] ** 2) < 0.03, (k, cross)
    u = np.exp(1j * alpha[:, 0]).mean(axis=0)          # each phase itself uniform
    assert np.all(np.abs(u) < 0.03)


@pytest.mark.parametrize("gamma, theta, message", [
    ((0.0, 0.6, 0.6), (0.0, 0.0, 0.0), "triangle"),
    ((0.99, 0.99, 0.1), (0.0, 0.0, 0.0), "triangle"),
    ((0.8, 0.8, 0.8), (0.3, 0.5, 0.5), "must close"),
    ((0.0, 0.6, 0.0), (0.0, 0.0, 0.0), None),          # one coherent pair: fine
    ((0.8, 0.8, 0.8), (0.3, 0.5, 0.2), None),
])
def test_unrealisable_coherence_is_a_clear_error(gamma, theta, message):
    import dataclasses

    from covins.errors import InputError
    from covins.montecarlo.phases import phase_model

    env = dataclasses.replace(load_environment("c130a"), coherence=gamma, relative_phase=theta)
    if message is None:
        phase_model(env).draw(np.random.default_rng(0))
        return
    with pytest.raises(InputError, match=message):
        phase_model(env)


def test_coherent_series_agrees_with_the_covariance(tmp_path):
    """Random phases with coherent axes: the sinusoidal-series Monte Carlo
    (phases drawn with the environment's coherence) against the covariance
    (the mean rectified drift a multiple of D, the fluctuation its own state),
    kurtosis-corrected intervals, 200 runs of 60 s. The independent-axes
    covariance is rejected by the same runs (coherence doubles the sigmas here)."""
    mission = f'study.mission="{write_rest_mission(tmp_path, 60.0)}"'
    coherent = f'vibration.model="{coherent_environment(tmp_path)}"'
    result, independent = series_check(tmp_path, [mission, coherent], 200, [mission])
    assert result.kurtosis_corrected
    failed = {k: (v["ratio"], v["ratio_ci"]) for k, v in result.check.items() if not v["pass"]}
    assert not failed, failed
    assert sum(not v["pass"] for v in independent.values()) >= 5, independent
