"""Vibration as rectified anisoelastic drift (first part of the vibration issue).

References: the time average of products of sinusoids (computed here by
uniform sampling over a common period, exact for trigonometric polynomials);
the single-channel Schuler response to a constant gyro drift,
-R eps (t - sin(w t) / w) (REFERENCES.md; Titterton and Weston ch. 12);
E[cos^2] = 1/2 over a uniform phase.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from covins.cli import main
from covins.covariance.propagate import propagate
from covins.errors import InputError
from covins.models import load_model
from covins.models.core import SphericalEarth
from covins.profile import Mission, Segment, Start, fly
from covins.vibration import (ToneEnvironment, load_environment, mean_square_products,
                              phase_difference_rate, rectified_products, with_vibration)


def test_c130a_environment_has_the_seed_amplitudes():
    env = load_environment("c130a")
    assert np.allclose(env.frequency, 51.0 * np.arange(1, 10))
    assert env.amplitude[2, 0] == pytest.approx(1.8238 * 0.3048, rel=1e-12)
    assert env.amplitude[1, 4] == pytest.approx(0.011 * 0.3048, rel=1e-12)


def test_rectified_products_are_the_time_average_of_the_vibration_products():
    env = load_environment("c130a")
    rng = np.random.default_rng(3)
    phase = rng.uniform(0, 2 * np.pi, env.amplitude.shape)
    t = np.arange(4096) / 4096 / 51.0            # one period of the 51 Hz fundamental
    v = np.einsum("am,tam->ta", env.amplitude,
                  np.cos(env.omega[None, None, :] * t[:, None, None] + phase[None]))
    average = np.array([np.mean(v[:, 1] * v[:, 2]), np.mean(v[:, 0] * v[:, 2]),
                        np.mean(v[:, 0] * v[:, 1])])
    assert np.allclose(rectified_products(env, phase), average, rtol=1e-12, atol=1e-15)


def test_mean_square_over_uniform_phases():
    """E[r^2] = sum_i (A_ai A_bi)^2 / 8; here by quadrature over the phase difference."""
    env = ToneEnvironment("one", np.array([51.0]), np.array([[0.3], [0.0], [1.2]]))
    d = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    r_xz = 0.3 * 1.2 * np.cos(d) / 2
    assert mean_square_products(env)[1] == pytest.approx(np.mean(r_xz**2), rel=1e-12)


def _one_tone_model(phases: str, rate=None):
    """sign3, only the Y gyro's g^2 term, non-rotating Earth, no alignment."""
    from covins.models import Alignment

    model = load_model("sign3").only(["gyro_g2.y"])
    model = dataclasses.replace(model, earth=SphericalEarth(model.earth.radius,
                                                            model.earth.gravity, 0.0),
                                alignment=Alignment("none"))
    env = ToneEnvironment("xz", np.array([51.0]), np.array([[0.3], [0.0], [1.2]]),
                          phase=np.array([[0.4], [0.0], [1.5]]))
    return with_vibration(model, env, phases, rate), env


def _rest(duration=3000.0):
    return fly(Mission("rest", Start(math.radians(35), 0.0, 0.0, 0.0, 0.0),
                       (Segment(duration, "straight"),)))


def test_fixed_phases_give_a_constant_drift_and_the_schuler_growth():
    """One tone on x and z: the Y gyro (nose, north) sees the constant drift
    D_y A B cos(dphi) / 2; the east position error is R eps (t - sin(w t)/w).
    (The rectified part alone: the oscillatory terms are switched off here and
    tested against their own closed form in test_vibration_exact.py.)"""
    model, env = _one_tone_model("fixed")
    model = dataclasses.replace(model, vibration_tones=None)
    flight = _rest()
    times = np.arange(0.0, 3000.0 + 1, 50.0)
    result = propagate(model, flight, times)
    r_xz = 0.3 * 1.2 * math.cos(0.4 - 1.5) / 2
    sigma_d = model.layout.state("gyro_g2.y").sigma0
    f_up = flight.sample(np.array([0.0])).f_n[0, 2]         # WGS-84 normal gravity
    R = model.earth.radius
    w = math.sqrt(f_up / R)
    expected = sigma_d * r_xz * R * (times - np.sin(w * times) / w)
    east = np.sqrt(result.state_var[:, 0]) * R * math.cos(math.radians(35))
    assert np.allclose(east, expected, rtol=1e-7, atol=1e-9 * expected.max())


def test_uniform_phases_give_the_phase_averaged_variance():
    """Rectified parts: uniform / fixed variance = E[r^2] / r^2 exactly (the
    oscillatory terms off on both sides; with them, tests/test_vibration_random_phase.py)."""
    fixed, env = _one_tone_model("fixed")
    fixed = dataclasses.replace(fixed, vibration_tones=None)
    uniform, _ = _one_tone_model("uniform")
    uniform = dataclasses.replace(uniform, vibration_random=None)
    flight = _rest(1500.0)
    times = np.arange(100.0, 1501.0, 100.0)
    a = propagate(fixed, flight, times).state_var[:, 0]
    b = propagate(uniform, flight, times).state_var[:, 0]
    r_xz = 0.3 * 1.2 * math.cos(0.4 - 1.5) / 2
    assert np.allclose(b / a, (0.3 * 1.2) ** 2 / 8 / r_xz**2, rtol=1e-9)


def test_diffusing_phases_with_coherent_axes_are_refused():
    """Even at a 90 deg relative phase (zero mean drift) the coherence shapes
    E[r^2], and independent diffusion would wipe it out: not stationary."""
    env = ToneEnvironment("xz", np.array([51.0]), np.array([[0.3], [0.0], [1.2]]),
                          coherence=(0.0, 0.5, 0.0), relative_phase=(0.0, math.pi / 2, 0.0))
    model, _ = _one_tone_model("uniform")
    base = dataclasses.replace(model, blocks=tuple(b for b in model.blocks
                                                   if b.name != "vibration"))
    with pytest.raises(InputError, match="diffusing phases lose any cross-axis coherence"):
        with_vibration(base, env, "diffusing", 0.03)


def test_diffusing_phases_make_a_markov_drift():
    rate = phase_difference_rate(math.radians(1.0), 0.02)
    model, env = _one_tone_model("diffusing", rate)
    state = model.layout.state("vibration.y")
    assert state.kind == "markov"
    assert state.time_constant == pytest.approx(2 / rate)
    assert state.sigma0 == pytest.approx(model.layout.state("gyro_g2.y").sigma0
                                         * math.sqrt((0.3 * 1.2) ** 2 / 8))


def test_vibration_is_a_source_group_in_budgets(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["run", "vibration-15min", "--out", str(out), "--json"]) == 0
    import json
    summary = json.loads(capsys.readouterr().out)
    assert "vibration" in summary["group_budget"]
    # the rectified drift per gyro in deg/hr: sigma_D sqrt(E[r^2]) for random phases
    env = load_environment("c130a")
    sigma_d = 0.07 * math.pi / 180 / 3600 / 9.80665**2
    expected = sigma_d * np.sqrt(mean_square_products(env)) * 180 / math.pi * 3600
    got = [summary["vibration_drift_dph"][f"{a} gyro"] for a in "xyz"]
    assert np.allclose(got, expected, rtol=1e-12)
    # at rest the static g^2 products vanish: the rectified drift (group
    # "vibration") and the oscillatory terms, which multiply D and so stay with
    # its group, are all there is; the oscillatory share is ~1e-6 after 15 min
    groups = summary["group_budget"]
    vib, osc = groups["vibration"]["radial_ft"], groups["gyro g^2-sensitivity"]["radial_ft"]
    total = summary["outputs"]["radial_ft"]
    assert vib**2 + osc**2 == pytest.approx(total**2, rel=1e-9)
    assert 0 < osc**2 < 1e-4 * total**2


@pytest.mark.parametrize("phases", ["fixed", "uniform", "diffusing"])
def test_vibration_studies_run_for_each_phase_model(tmp_path, phases):
    assert main(["run", "vibration-15min", "--out", str(tmp_path / phases),
                 "--set", f'vibration.phases="{phases}"']) == 0


@pytest.mark.parametrize("text, message", [
    ('frequency = ["102 Hz", "51 Hz"]\nx = ["1 g", "1 g"]\ny = ["1 g", "1 g"]\nz = ["1 g", "1 g"]',
     "positive and increasing"),
    ('frequency = ["51 Hz"]\nx = ["-1 g"]\ny = ["1 g"]\nz = ["1 g"]', "finite and >= 0"),
    ('frequency = ["51 kt"]\nx = ["1 g"]\ny = ["1 g"]\nz = ["1 g"]', "expected a frequency"),
])
def test_bad_environments_are_clear_errors(tmp_path, text, message):
    path = tmp_path / "env.toml"
    path.write_text("[environment]\nname = \"bad\"\n[tones]\n" + textwrap.dedent(text) + "\n")
    with pytest.raises(InputError) as info:
        load_environment(path)
    assert str(path) in str(info.value) and message in str(info.value)


@pytest.mark.parametrize("gamma, theta", [(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.6, 0.7)])
def test_cross_axis_coherence_mean_square_by_sampling_the_phases(gamma, theta):
    """E[r^2] against a large sample of wrapped-normal phase differences
    (mean resultant length gamma: variance -2 ln gamma); gamma = 1, theta = 0 is
    the coherent limit r = sum c / 2."""
    env = ToneEnvironment("c", np.array([51.0, 102.0]), np.array([[0.3, 0.2], [0.0, 0.0],
                                                                    [1.2, 0.5]]),
                          coherence=(0.0, gamma, 0.0), relative_phase=(0.0, theta, 0.0))
    c = np.array([0.3 * 1.2, 0.2 * 0.5])
    rng = np.random.default_rng(0)
    n = 400000
    if gamma == 0:
        d = rng.uniform(0, 2 * np.pi, (n, 2))
    else:
        d = theta + rng.normal(0, math.sqrt(-2 * math.log(gamma)) if gamma < 1 else 0, (n, 2))
    r = (c * np.cos(d)).sum(axis=1) / 2
    got = mean_square_products(env)[1]
    assert got == pytest.approx(np.mean(r**2), rel=1e-2)
    if gamma == 1 and theta == 0:
        assert got == pytest.approx(c.sum() ** 2 / 4, rel=1e-12)


def test_coherence_outside_0_1_is_refused(tmp_path):
    path = tmp_path / "env.toml"
    path.write_text('[tones]\nfrequency = ["51 Hz"]\nx = ["1 g"]\ny = ["1 g"]\nz = ["1 g"]\n'
                    '[correlation.xy]\ncoherence = 1.5\n')
    with pytest.raises(InputError, match=r"coherence must lie in \[0, 1\]"):
        load_environment(path)


def test_coherent_axes_keep_the_mean_rectified_drift_correlated_with_d():
    """Fully coherent x and z in phase: r is the constant sum c / 2, so uniform
    phases give exactly the fixed-phase (in-phase) rectified result."""
    import dataclasses as dc

    base, _ = _one_tone_model("uniform")
    model = load_model("sign3").only(["gyro_g2.y"])
    model = dc.replace(model, earth=base.earth, alignment=base.alignment)
    env = ToneEnvironment("xz", np.array([51.0]), np.array([[0.3], [0.0], [1.2]]),
                          coherence=(0.0, 1.0, 0.0), relative_phase=(0.0, 0.0, 0.0))
    coherent = with_vibration(model, env, "uniform")
    coherent = dc.replace(coherent, vibration_random=None)      # rectified parts only
    fixed = dc.replace(with_vibration(model, dc.replace(env, phase=np.zeros((3, 1))), "fixed"),
                       vibration_tones=None)
    flight = _rest(1200.0)
    times = np.arange(100.0, 1201.0, 100.0)
    a = propagate(coherent, flight, times).state_var[:, :9]
    b = propagate(fixed, flight, times).state_var[:, :9]
    assert np.allclose(a, b, rtol=1e-10, atol=1e-30)
