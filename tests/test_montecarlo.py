"""Monte Carlo: the independent cross-check of the covariance, and its machinery.

References: the covariance propagator (covins.covariance), checked here by
sample statistics with chi-square and Student-t intervals (an independent
sampling simulator sharing only the model definition); determinism of
numpy's SeedSequence spawn keys.

Each statistical test uses a fixed seed, so it is deterministic; the
per-output level 0.999 keeps the family-wise false-alarm rate of ten outputs
near 1 %.
"""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

import covins.models.model as model_module
from covins.cli import main
from covins.covariance.outputs import output_sigma, resolve
from covins.covariance.propagate import propagate
from covins.errors import InputError
from covins.montecarlo.compare import cross_check, merge
from covins.montecarlo.runner import McSpec, _prepared, mc_outputs, run_batches
from covins.montecarlo.simulate import run_generator
from covins.montecarlo.statistics import Moments

LEVEL = 0.999


def write_rest_mission(folder, seconds: float):
    """A mission file at rest at 35 N (as the built-in rest-35n-15min) for ``seconds``."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"rest{seconds:g}.toml"
    path.write_text(textwrap.dedent(f"""
        [mission]
        name = "rest {seconds:g} s"
        [start]
        latitude = "35 deg"
        longitude = "-90 deg"
        heading = "0 deg"
        speed = "0 kt"
        [[segment]]
        duration = "{seconds:g} s"
        maneuver = "straight"
    """))
    return path


def write_short(folder):
    from covins.profile import load_mission

    mission = (folder / "short.toml")
    text = textwrap.dedent("""
        [mission]
        name = "C-130A departure"
        [start]
        latitude = "35 deg"
        longitude = "-90 deg"
        heading = "315 deg"
        speed = "0 kt"
        [[segment]]
        duration = "28.5 s"
        maneuver = "straight"
        path_acceleration = "0.195 g"
        [[segment]]
        duration = "202 s"
        maneuver = "pitch"
        angle = "3 deg"
        normal_acceleration = "0.1 g"
        path_acceleration = "0.0196 g"
        [[segment]]
        duration = "605 s"
        maneuver = "turn"
        angle = "90 deg"
        normal_acceleration = "0.5 g"
        [[segment]]
        duration = "364.5 s"
        maneuver = "turn"
        angle = "45 deg"
        normal_acceleration = "0.5 g"
    """)
    mission.write_text(text)
    load_mission(mission)
    study = folder / "study.toml"
    study.write_text(textwrap.dedent(f"""
        [study]
        name = "departure"
        model = "sign3"
        mission = "{mission}"
        step = "60 s"
        [mission]
        alignment_heading = "uniform"
    """))
    return str(study)


@pytest.fixture(scope="module")
def departure(tmp_path_factory):
    return write_short(tmp_path_factory.mktemp("departure"))


def run_check(study_path, runs, seed, folder, executor="local:1", model_patch=None):
    spec = McSpec(study_path, (), runs, seed, 2.0, 60.0, 25)
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    batches = run_batches(spec, folder, executor)
    names = mc_outputs(study)
    cov = propagate(study.model, study.flight, times, budget=False)
    sig = np.stack([output_sigma(cov, n) for n in names], -1)
    kinds = [resolve(n, study.model).kind for n in names]
    return cross_check(merge(batches), names, kinds, sig, level=LEVEL), batches


def test_covariance_lies_inside_the_monte_carlo_intervals(departure, tmp_path):
    check, _ = run_check(departure, 400, 11, tmp_path / "mc", "local:2")
    failed = {k: (v["ratio"], v["ratio_ci"]) for k, v in check.items() if not v["pass"]}
    assert not failed, failed
    assert len(check) == 10


def test_a_wrong_covariance_fails_the_check(departure, tmp_path, monkeypatch):
    """Flip the sign of one core coupling (north velocity from east tilt) in the
    covariance only: the Monte Carlo of the right model must reject it."""
    spec = McSpec(departure, (), 400, 11, 2.0, 60.0, 25)
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    batches = run_batches(spec, tmp_path / "mc", "local:2")
    original = model_module.core_dynamics

    def flipped(drive, earth, baro):
        F = original(drive, earth, baro)
        F[:, 3, 1] *= -1.0      # dv_E' from dL: the Coriolis/transport term
        F[:, 4, 6] *= -1.0      # dv_N' from phi_E: f_U
        return F

    monkeypatch.setattr(model_module, "core_dynamics", flipped)
    names = mc_outputs(study)
    cov = propagate(study.model, study.flight, times, budget=False)
    sig = np.stack([output_sigma(cov, n) for n in names], -1)
    kinds = [resolve(n, study.model).kind for n in names]
    check = cross_check(merge(batches), names, kinds, sig, level=LEVEL)
    assert not all(v["pass"] for v in check.values())


def test_a_doubled_noise_fails_the_check(departure, tmp_path, monkeypatch):
    """Double the noise that matters most at the end of the departure (its
    spectral density x 4, as the covariance sees it; the Monte Carlo keeps the
    right one): that output must fail."""
    import dataclasses

    from covins.covariance.outputs import output_budget

    spec = McSpec(departure, (), 400, 11, 2.0, 60.0, 25)
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    batches = run_batches(spec, tmp_path / "mc", "local:2")
    names = mc_outputs(study)
    budget = propagate(study.model, study.flight, times, budget=True)
    best = (0.0, None, None)
    for name in names:
        shares = output_budget(budget, name) ** 2 / output_sigma(budget, name)[-1] ** 2
        for src, share in zip(budget.sources, shares):
            if src.kind == "noise" and share > best[0]:
                best = (share, src.index, name)
    share, index, output = best
    assert share > 0.3, best
    evaluate = model_module.ErrorModel.evaluate

    def doubled(self, drive):
        m = evaluate(self, drive)
        noise = m.noise.copy()
        noise[:, index] *= 4.0
        return dataclasses.replace(m, noise=noise)

    monkeypatch.setattr(model_module.ErrorModel, "evaluate", doubled)
    cov = propagate(study.model, study.flight, times, budget=False)
    sig = np.stack([output_sigma(cov, n) for n in names], -1)
    kinds = [resolve(n, study.model).kind for n in names]
    check = cross_check(merge(batches), names, kinds, sig, level=LEVEL)
    assert not check[output]["pass"], (study.model.layout.names[index], output, check[output])


def test_same_seed_same_statistics_with_one_two_workers_and_dask(departure, tmp_path):
    results = []
    for executor in ("local:1", "local:2", "dask-local:2"):
        spec = McSpec(departure, (), 60, 5, 2.0, 60.0, 20)
        batches = run_batches(spec, tmp_path / executor.replace(":", "_"), executor)
        results.append(merge(batches))
    for other in results[1:]:
        assert np.array_equal(results[0].mean, other.mean)
        assert np.array_equal(results[0].m2, other.m2)


def test_resume_after_losing_batches_gives_identical_statistics(departure, tmp_path):
    spec = McSpec(departure, (), 60, 5, 2.0, 60.0, 20)
    whole = merge(run_batches(spec, tmp_path / "a", "local:1"))
    folder = tmp_path / "b"
    run_batches(spec, folder, "local:1")
    (folder / "batches" / "batch_00001.npz").unlink()      # interrupted before batch 1 landed
    resumed = merge(run_batches(spec, folder, "local:1", resume=True))
    assert np.array_equal(whole.mean, resumed.mean) and np.array_equal(whole.m2, resumed.m2)


def test_a_corrupt_checkpoint_is_a_clear_error_and_keeps_the_others(departure, tmp_path):
    spec = McSpec(departure, (), 40, 5, 2.0, 60.0, 20)
    folder = tmp_path / "c"
    run_batches(spec, folder, "local:1")
    bad = folder / "batches" / "batch_00000.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="corrupt checkpoint"):
        run_batches(spec, folder, "local:1", resume=True)
    assert (folder / "batches" / "batch_00001.npz").exists()


def test_run_streams_do_not_depend_on_batching():
    a = run_generator(7, 3).standard_normal(5)
    b = run_generator(7, 3).standard_normal(5)
    c = run_generator(7, 4).standard_normal(5)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_moments_merge_equals_one_pass():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((100, 3, 2))
    merged = Moments.of(x[:37]).merge(Moments.of(x[37:]))
    whole = Moments.of(x)
    assert np.allclose(merged.mean, whole.mean, rtol=1e-14)
    assert np.allclose(merged.m2, whole.m2, rtol=1e-13)


@pytest.mark.parametrize("args, message", [
    (["--runs", "0"], "--runs must be at least 2"),
    (["--runs", "10", "--executor", "threads"], "unknown executor"),
    (["--runs", "10", "--step", "7"], "whole multiple of the integration step"),
])
def test_bad_monte_carlo_input_is_a_clear_error(departure, tmp_path, capsys, args, message):
    assert main(["mc", departure, "--out", str(tmp_path / "o")] + args) == 2
    assert message in capsys.readouterr().err


def test_mc_refuses_what_it_cannot_simulate(tmp_path, capsys):
    assert main(["mc", "vibration-15min", "--runs", "10", "--out", str(tmp_path / "o"),
                 "--set", 'vibration.phases="fixed"']) == 2
    err = capsys.readouterr().err
    assert "fixed vibration phases" in err and "--vibration series" in err
    assert not (tmp_path / "o" / "batches").exists()


def test_mc_command_writes_stats_compare_and_summary(departure, tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["mc", departure, "--runs", "40", "--seed", "2", "--out", str(out),
                 "--executor", "local:1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 40
    assert set(summary["compare"]["alt_ft"]) == {"ratio", "ratio_ci", "pass"}
    assert set(summary["outputs"]["alt_ft"]) == {"mean", "std", "std_ci"}
    assert (out / "mc_stats.csv").read_text().startswith("time_s,north_nm_mean")
    assert "ratio" in (out / "compare.csv").read_text().splitlines()[0]


def test_nonlinear_truth_agrees_with_the_covariance(departure, tmp_path):
    """Simulated IMU errors through the nonlinear navigation equations (on the
    ellipsoid): the linear model's covariance lies inside the intervals."""
    spec = McSpec(departure, (), 200, 4, 1.0, 60.0, 100, "nonlinear")
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    batches = run_batches(spec, tmp_path / "nl", "local:2")
    names = mc_outputs(study, "nonlinear")
    cov = propagate(study.model, study.flight, times, budget=False)
    sig = np.stack([output_sigma(cov, n) for n in names], -1)
    kinds = [resolve(n, study.model).kind for n in names]
    check = cross_check(merge(batches), names, kinds, sig, level=LEVEL)
    failed = {k: (v["ratio"], v["ratio_ci"]) for k, v in check.items() if not v["pass"]}
    assert not failed, failed


def test_nonlinear_truth_follows_the_linear_simulation_run_by_run(departure):
    """Constant error sources only (no noise): the same draws through the
    nonlinear equations and through the linear model agree run by run to a
    few per cent of the spread in the horizontal channels and the tilts (the
    residual: the sphere of the linear model against the ellipsoid, second
    order terms); the vertical channel's tiny errors are left out."""
    import dataclasses

    from covins.montecarlo.simulate import simulate
    from covins.montecarlo.truth import nonlinear_errors
    from covins.models import Alignment

    study, times = _prepared(departure, (), 1.0, 60.0)
    model = study.model.only(["initial velocity", "gyro g-sensitivity", "gyro misalignment",
                              "accelerometer scale factor", "accelerometer misalignment"])
    model = dataclasses.replace(model, alignment=Alignment("ground", "mission"))
    e = nonlinear_errors(model, study.flight, times, 1.0, range(12), 9)
    x = simulate(model, study.flight, times, 1.0, range(12), 9)[:, :, :9]
    rms = np.sqrt((x**2).mean(axis=(0, 1)))
    horizontal = [0, 1, 3, 4, 6, 7, 8]
    worst = (np.abs(e - x).max(axis=(0, 1)) / rms)[horizontal]
    assert np.all(worst < 0.05), worst
