"""`covins mc --vibration single-rate`: the whole model at 1 kHz with the vibration in F.

References: the model's own F (covins.models) for the specific-force
expansion; a plain-numpy twin on the dense F for the compiled kernel; the
covariance (independent numerics: Van Loan and the closed-form oscillatory
integrals) through sample statistics, with chi-square intervals for fixed
phases (Gaussian errors) and kurtosis-corrected intervals for uniform phases
(the intervals of tests/test_montecarlo_vibration.py); the seed's split
(slow model plus the sinusoidal series, covins.montecarlo.vibration) run by
run, with the same seed.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from covins.cli import main
from covins.covariance.outputs import output_sigma
from covins.covariance.propagate import propagate
from covins.montecarlo.check import check_study
from covins.montecarlo.compare import cross_check, merge
from covins.montecarlo.runner import (McSpec, _prepared, _series_environment, _series_samples,
                                      _single_rate_samples, mc_outputs, output_values,
                                      run_batches)
from covins.montecarlo.single_rate import (force_expansion, reference_paths,
                                           simulate_single_rate, vibration_free)
from covins.study import load_study

sys.path.insert(0, str(Path(__file__).parent))
from test_montecarlo import write_rest_mission  # noqa: E402

#: every source group of the SIGN-III model but the vibration (which follows the g^2 sigmas)
ALL_SOURCES = ('sources.only=["initial position", "initial velocity", "gyro drift", '
               '"gyro g-sensitivity", "gyro g^2-sensitivity", "gyro scale factor", '
               '"gyro misalignment", "accelerometer bias", "accelerometer scale factor", '
               '"accelerometer misalignment", "baro", "gravity"]')


def rest_mission(folder: Path, seconds: float) -> str:
    """The study override for a rest mission of ``seconds``."""
    return f'study.mission="{write_rest_mission(folder, seconds)}"'



def turn_mission(folder: Path, seconds: float = 60.0) -> str:
    """200 kt at 1000 ft, 5 s straight, then a 0.5 g turn through 120 deg."""
    path = folder / "turn.toml"
    path.write_text(textwrap.dedent(f"""
        [mission]
        name = "turn"
        [start]
        latitude = "35 deg"
        longitude = "-90 deg"
        altitude = "1000 ft"
        heading = "0 deg"
        speed = "200 kt"
        [[segment]]
        duration = "5 s"
        maneuver = "straight"
        [[segment]]
        duration = "{seconds - 5:g} s"
        maneuver = "turn"
        angle = "120 deg"
        normal_acceleration = "0.5 g"
    """))
    return str(path)


def test_force_expansion_reproduces_the_models_F_with_vibration(tmp_path):
    """F0 + sum_f phi_f(v) G_f against the model's own F evaluated at fbar + v
    (f^n = fbar^n + C_s^n v), every source on, at a vibration sample that is
    not one of the probing points: equal to 1e-12 of F's largest entry."""
    study = load_study("vibration-15min", [rest_mission(tmp_path, 10.0), ALL_SOURCES])
    model = vibration_free(study.model)
    drive = model.drive(study.flight.sample(np.array([0.5, 5.0])))
    F0, G = force_expansion(model, drive)
    v = np.array([3.1, -7.4, 12.9])          # m/s^2, of the order of the C-130A's tones
    m = model.evaluate(dataclasses.replace(drive, f_s=drive.f_s + v,
                                           f_n=drive.f_n + drive.c_sn @ v))
    direct = np.concatenate([m.core, m.coupling], axis=2)
    phi = np.array([v[0], v[1], v[2], v[0] ** 2, v[1] ** 2, v[2] ** 2, v[1] * v[2],
                    v[0] * v[2], v[0] * v[1]])
    rebuilt = F0 + np.einsum("f,pfij->pij", phi, G)
    assert np.abs(rebuilt - direct).max() <= 1e-12 * np.abs(direct).max()
    assert np.abs(G).max() > 0                 # the vibration does enter F


def test_slow_parts_do_not_depend_on_the_chunking(tmp_path):
    """The vibration coefficients gathered 3 knots at a time (each chunk with
    its own nonzero pattern, merged on their union) equal those of one chunk,
    on a window whose pattern changes (rest, then a 0.5 g turn)."""
    from covins.montecarlo.single_rate import _slow_parts

    study = load_study("vibration-15min", [ALL_SOURCES, f'study.mission="{turn_mission(tmp_path)}"'])
    model = vibration_free(study.model)
    knots = np.linspace(0.0, 20.0, 11)
    order = np.arange(model.layout.size)
    dyn = np.arange(model.layout.size - model.n_core)     # decay columns: non-core states

    def dense(chunk):
        F0, (row, col, fac, val), dd = _slow_parts(model, study.flight, knots, order, dyn, chunk)
        G = np.zeros((knots.size, 9) + F0.shape[1:])
        G[:, fac, row, col] = val
        return F0, G, dd

    one, three = dense(1000), dense(3)
    for a, b in zip(one, three):
        assert np.array_equal(a, b)
    assert np.abs(one[1]).max() > 0


def test_compiled_kernel_matches_its_numpy_twin(tmp_path):
    """Every source on (random walks, Markov states, noise injected at the
    midpoints of 0.1 s steps), ground alignment, uniform phases, 0.3 s at
    1 kHz: the numba kernel (sparse vibration entries, constants folded into
    the drive) equals the dense-F numpy twin to 1e-10 of each state's spread."""
    study = load_study("vibration-15min", [rest_mission(tmp_path, 10.0), ALL_SOURCES,
                                           'mission.alignment="ground"'])
    spec = McSpec("vibration-15min", (), 4, 7, 0.1, 0.1, 4, vibration="single-rate")
    env = _series_environment(spec, study)
    times = np.array([0.0, 0.1, 0.2, 0.3])
    args = (study.model, env, study.flight, times, 0.1, range(4), 7)
    fast = simulate_single_rate(*args)
    twin = reference_paths(*args)
    scale = np.abs(twin).max(axis=(0, 1)) + 1e-300
    moving = study.model.layout.index("gyro_drift.x")
    assert np.any(fast[:, -1, moving] != fast[:, 1, moving])     # the noise was injected
    assert np.all(np.abs(fast - twin) <= 1e-10 * scale)


def test_single_rate_uses_none_of_the_covariance_numerics(tmp_path, monkeypatch):
    """Every function of covins.covariance and covins.vibration (Van Loan,
    Phi/Qd, the oscillatory and rectification integrals) replaced by one that
    raises: the single-rate simulation still runs (the issue: share the model
    definition, not the numerics)."""
    import inspect
    import sys

    import covins.covariance.propagate  # noqa: F401  (load the packages to patch them)
    import covins.vibration.oscillatory  # noqa: F401

    study = load_study("vibration-15min", [rest_mission(tmp_path, 10.0), ALL_SOURCES,
                                           'vibration.phases="fixed"'])
    spec = McSpec("vibration-15min", (), 2, 1, 1.0, 1.0, 2, vibration="single-rate")
    env = _series_environment(spec, study)

    def forbidden(*args, **kwargs):
        raise AssertionError("covariance numerics used by the Monte Carlo")

    patched = 0
    for name, module in list(sys.modules.items()):
        if name.startswith(("covins.covariance", "covins.vibration")):
            for attr, value in vars(module).items():
                if inspect.isfunction(value) and value.__module__ == name:
                    monkeypatch.setattr(module, attr, forbidden)
                    patched += 1
    assert patched > 20
    out = simulate_single_rate(study.model, env, study.flight, np.array([0.0, 1.0]), 1.0,
                               range(2), 1, phases="fixed")
    assert np.all(np.isfinite(out)) and np.abs(out[:, -1]).max() > 0


def covariance_check(tmp_path, sets, runs, seconds, other_sets=None):
    """Single-rate Monte Carlo of vibration-15min at rest for ``seconds`` and
    its cross-check at level 0.999; with ``other_sets`` also against the
    covariance of that other study (to show the check can fail)."""
    sets = [rest_mission(tmp_path, seconds), *sets]
    spec = McSpec("vibration-15min", tuple(sets), runs, 13, 1.0, seconds / 2, runs // 2,
                  vibration="single-rate")
    result = check_study(spec, tmp_path / "mc", "local:2", level=0.999)
    other = None
    if other_sets is not None:
        study = load_study("vibration-15min", [sets[0], *other_sets])
        cov = propagate(study.model, study.flight, result.times, budget=False)
        sigma = np.stack([output_sigma(cov, n) for n in result.names], -1)
        other = cross_check(result.moments, result.names, result.kinds, sigma, level=0.999,
                            kurtosis_corrected=result.kurtosis_corrected)
    return result, other


def failures(check):
    return {k: (v["ratio"], v["ratio_ci"], v["mean_ci"]) for k, v in check.items()
            if not v["pass"]}


def assert_fixed_phases_agree(tmp_path, runs, seconds):
    result, uniform = covariance_check(tmp_path, ['vibration.phases="fixed"'], runs, seconds,
                                       ['vibration.phases="uniform"'])
    assert not result.kurtosis_corrected
    assert not failures(result.check), failures(result.check)
    assert failures(uniform), "the uniform-phase covariance should be rejected"


def assert_uniform_phases_agree(tmp_path, runs, seconds):
    result, fixed = covariance_check(tmp_path, ['vibration.phases="uniform"'], runs, seconds,
                                     ['vibration.phases="fixed"'])
    assert result.kurtosis_corrected
    kurt = result.moments.kurtosis[-1]
    tilts = [result.names.index(n) for n in ("tilt_e_arcsec", "tilt_n_arcsec")]
    assert np.all(kurt[tilts] > 4.0), kurt          # far from Gaussian: chi-square would not hold
    assert not failures(result.check), failures(result.check)
    assert failures(fixed), "the fixed-phase covariance should be rejected"


def test_fixed_phase_single_rate_agrees_with_the_covariance(tmp_path):
    """Fixed phases (the study's, from phase_seed), 200 runs of 60 s: the
    covariance (rectified constant plus every oscillatory term integrated
    exactly) inside every chi-square interval at 0.999, every mean consistent
    with zero; the uniform-phase covariance is rejected by the same runs."""
    assert_fixed_phases_agree(tmp_path, 200, 60.0)


def test_uniform_phase_single_rate_agrees_with_the_covariance(tmp_path):
    """Uniform independent phases, 200 runs of 60 s: kurtosis above 4 in the
    tilts, the covariance inside every kurtosis-corrected interval at 0.999
    and every mean consistent with zero; the fixed-phase covariance rejected."""
    assert_uniform_phases_agree(tmp_path, 200, 60.0)


@pytest.mark.slow
def test_single_rate_agrees_with_the_covariance_over_two_minutes(tmp_path):
    """The same checks with 600 runs of 120 s each."""
    assert_fixed_phases_agree(tmp_path / "fixed", 600, 120.0)
    assert_uniform_phases_agree(tmp_path / "uniform", 600, 120.0)


@pytest.mark.slow
def test_single_rate_agrees_with_the_covariance_in_a_turn(tmp_path):
    """200 runs of 60 s at 200 kt, 55 s of them in a 0.5 g turn (C_s^n and
    fbar changing, the hold of the slow parts exercised): fixed phases with
    the g^2 terms (chi-square), and uniform phases with every source and its
    noise (kurtosis-corrected intervals), each covariance sigma inside its
    99.9 % interval and every mean consistent with zero (measured ratios 1.06
    to 1.12 and 0.88 to 1.09)."""
    mission = f'study.mission="{turn_mission(tmp_path)}"'
    for name, sets in (("fixed", [mission, 'vibration.phases="fixed"']),
                       ("every", [mission, 'vibration.phases="uniform"', ALL_SOURCES])):
        spec = McSpec("vibration-15min", tuple(sets), 200, 13, 1.0, 30.0, 100,
                      vibration="single-rate")
        result = check_study(spec, tmp_path / name, "local:2", level=0.999)
        assert result.kurtosis_corrected == (name == "every")
        assert not failures(result.check), (name, failures(result.check))


def split_and_single_rate(tmp_path, sets, runs, seconds):
    sets = (rest_mission(tmp_path, seconds), *sets)
    spec = McSpec("vibration-15min", sets, runs, 13, 1.0, seconds / 2, runs)
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    traj = study.flight.sample(times)
    split = output_values(study, _series_samples(study, times, spec, 0), traj)[:, -1]
    single = output_values(study, _single_rate_samples(study, times, spec, 0), traj)[:, -1]
    names = mc_outputs(study)
    return names, np.abs(single - split).max(axis=0), split.std(axis=0)


@pytest.mark.parametrize("phases", ["fixed", "uniform"])
def test_single_rate_follows_the_split_run_by_run(tmp_path, phases):
    """Same seed, 20 runs of 60 s, the g^2 terms alone: the same D, phases and
    initial states in both. The split leaves out the vibration in the core's
    f^n x phi: an oscillation A phi / w in velocity and, with the tilts'
    oscillation D fbar A / w, a rectified velocity drift A^2 D fbar / w (the
    seed left both out). Against the horizontal error g phi T / 2 that is of
    order 4 / (w_1 T) = 2.1e-4 (w_1 = 2 pi 51 Hz, T = 60 s); the bound is five
    times that, of the largest spread of each kind (horizontal position,
    horizontal velocity: one axis's rectified drift can nearly cancel with
    fixed phases, while the left-out terms follow the tilts of all axes).
    Measured: 1.2e-4 to 5e-4. Altitude (the split drives it only through the
    earth rate) within 1e-2 of its spread (measured 2.8e-3 and 4.9e-3); the
    tilts and azimuth see the same forcing in both, within 1e-5 (RK4 and the
    hold of the core; measured 2.5e-6)."""
    names, diff, spread = split_and_single_rate(tmp_path, [f'vibration.phases="{phases}"'],
                                                20, 60.0)
    kind = {"north_ft": "position", "east_ft": "position", "radial_ft": "position",
            "vel_e_fps": "velocity", "vel_n_fps": "velocity", "alt_ft": "alt",
            "tilt_e_arcsec": "tilt", "tilt_n_arcsec": "tilt", "azimuth_arcmin": "azimuth"}
    scale = {k: max(s for n, s in zip(names, spread) if kind[n] == k) for k in kind.values()}
    bound = {"position": 5 * 4 / (2 * math.pi * 51 * 60), "alt": 1e-2, "tilt": 1e-5,
             "azimuth": 1e-5}
    bound["velocity"] = bound["position"]
    for name, d in zip(names, diff):
        assert d <= bound[kind[name]] * scale[kind[name]], (name, d / scale[kind[name]])


def test_single_rate_follows_the_split_with_every_source_and_noise(tmp_path):
    """Every source on (random walks and Markov states driven by noise): the
    noise draws and initial states are the slow simulator's, so the runs
    still agree to 1e-4 of the spread (measured at most 1.3e-5): the terms
    linear in the vibration (g-sensitive gyro, accelerometer scale factor
    and misalignment), which only the single-rate run carries, are bounded
    oscillations sigma A / w."""
    names, diff, spread = split_and_single_rate(
        tmp_path, ['vibration.phases="uniform"', ALL_SOURCES], 20, 60.0)
    assert np.all(diff <= 1e-4 * spread), dict(zip(names, diff / spread))


def test_mc_command_runs_the_single_rate_simulation(tmp_path, capsys):
    """covins mc --vibration single-rate --json: the summary names the method,
    phases and rate, and its final sample sigmas are those of the library's
    simulate_single_rate for the same seed and runs (computed here directly)."""
    import json

    sets = [rest_mission(tmp_path, 10.0)]
    out = tmp_path / "mc"
    assert main(["mc", "vibration-15min", "--runs", "6", "--seed", "4", "--out", str(out),
                 "--vibration", "single-rate", "--executor", "local:1", "--batch-size", "3",
                 "--step", "1", "--output-step", "10", "--json", "--set", sets[0]]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["vibration"] == {"method": "single-rate", "phases": "uniform",
                                    "rate_hz": 1000.0}
    study = load_study("vibration-15min", sets)
    spec = McSpec("vibration-15min", tuple(sets), 6, 4, 1.0, 10.0, 3)
    env = _series_environment(spec, study)
    times = np.array([0.0, 10.0])
    direct = simulate_single_rate(study.model, env, study.flight, times, 1.0, range(6), 4)
    values = output_values(study, direct, study.flight.sample(times))[:, -1]
    from covins.units import from_si

    for o, name in enumerate(mc_outputs(study)):
        unit = summary["units"][name]
        expected = (np.sqrt(np.mean(values[:, o] ** 2)) if name == "radial_ft"
                    else values[:, o].std(ddof=1))
        assert math.isclose(summary["outputs"][name]["std"], from_si(expected, unit),
                            rel_tol=1e-9), name


def test_statistics_do_not_depend_on_workers_or_batches(tmp_path):
    """Same seed, 6 runs of 5 s, every source, diffusing phases: 1 and 2
    workers (batches of 2) give identical moments; batches of 3 give
    identical per-run values (each run's streams come from its spawn keys)
    and the same moments to rounding (Chan merges in another grouping)."""
    sets = (rest_mission(tmp_path, 5.0), 'vibration.phases="diffusing"', ALL_SOURCES)

    def run(executor, batch, name):
        spec = McSpec("vibration-15min", sets, 6, 21, 1.0, 5.0, batch, vibration="single-rate")
        batches = run_batches(spec, tmp_path / name, executor)
        return merge(batches), np.concatenate([b.final for b in batches])

    one, final_one = run("local:1", 2, "a")
    two, final_two = run("local:2", 2, "b")
    three, final_three = run("local:1", 3, "c")
    assert np.array_equal(one.mean, two.mean) and np.array_equal(one.m2, two.m2)
    assert np.array_equal(final_one, final_two) and np.array_equal(final_one, final_three)
    # other batches merge in another order: the same to rounding
    assert np.allclose(one.m2, three.m2, rtol=1e-12, atol=0)
    assert np.all(one.m2[-1] > 0)


@pytest.mark.parametrize("case, message", [
    ("rate", "cannot resolve the 459 Hz tone of 'C-130A'"),
    ("no-vibration", "--vibration single-rate needs a study with vibration"),
    ("builtin-no-vibration", "--vibration single-rate needs a study with vibration"),
    ("injection", "is not a whole number of samples at 1000 Hz"),
    ("nonlinear", "the linear truth with --vibration single-rate"),
    ("fixed-equivalent", "use --vibration series or single-rate"),
])
def test_bad_single_rate_input_is_a_clear_error(tmp_path, capsys, case, message):
    """Refused before any batch, with the message naming the problem, and
    nothing written."""
    study = "vibration-15min"
    sets = [rest_mission(tmp_path, 10.0)]
    extra = ["--vibration", "single-rate", "--step", "1", "--output-step", "10"]
    if case == "rate":
        extra += ["--rate", "800"]
    elif case == "no-vibration":
        sets.append('vibration.model="none"')
    elif case == "builtin-no-vibration":
        study, sets = "c130a-total", []
    elif case == "injection":
        extra = ["--vibration", "single-rate", "--step", "0.001", "--output-step", "10"]
    elif case == "nonlinear":
        extra += ["--truth", "nonlinear"]
    elif case == "fixed-equivalent":
        sets.append('vibration.phases="fixed"')
        extra = extra[2:]
    folder = tmp_path / "o"
    argv = ["mc", study, "--runs", "4", "--out", str(folder), "--executor", "local:1", *extra]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not (folder / "batches").exists() or not any((folder / "batches").iterdir())
