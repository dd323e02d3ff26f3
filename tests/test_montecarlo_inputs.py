"""Bad input to the Monte Carlo: a clear error, before any work, and no completed batch lost.

Each case runs ``covins mc`` (main([...]), as a user would) and checks the
message (STYLE.md habit 4) and that the checkpoints of an earlier,
interrupted run of the same study are still there byte for byte.
"""

from __future__ import annotations

import socket
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

from covins.cli import main
from covins.errors import InputError
from covins.montecarlo.runner import McSpec, checkpoint_files, run_batches

sys.path.insert(0, str(Path(__file__).parent))
from test_montecarlo import write_rest_mission, write_short  # noqa: E402


@pytest.fixture(scope="module")
def departure(tmp_path_factory):
    return write_short(tmp_path_factory.mktemp("departure"))


@pytest.fixture
def interrupted(departure, tmp_path):
    """A folder holding batches 0 and 1 of a 3-batch run (as if killed during batch 2)."""
    folder = tmp_path / "mc"
    spec = McSpec(departure, (), 12, 5, 2.0, 60.0, 4)
    run_batches(spec, folder, "local:1")
    (folder / "batches" / "batch_00002.npz").unlink()
    return folder


def args_of(study, folder, *extra):
    return ["mc", study, "--runs", "12", "--batch-size", "4", "--seed", "5", "--out",
            str(folder), "--executor", "local:1", *extra]


def contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in checkpoint_files(folder)}


def closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("runs", ["0", "-3", "1"])
def test_too_few_runs(departure, tmp_path, capsys, runs):
    assert main(["mc", departure, "--runs", runs, "--out", str(tmp_path / "o")]) == 2
    assert f"--runs must be at least 2 (got {runs})" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("field, value, message", [
    ("runs", 0, "runs must be an integer >= 2 (got 0)"),
    ("runs", -5, "runs must be an integer >= 2 (got -5)"),
    ("batch_size", 0, "batch_size must be an integer >= 1 (got 0)"),
    ("seed", -1, "seed must be an integer >= 0 (got -1)"),
    ("step", 0.0, "step must be a positive number (got 0.0)"),
    ("truth", "exact", "truth must be linear or nonlinear"),
])
def test_the_run_specification_is_validated_at_construction(field, value, message):
    kwargs = dict(study="c130a-total", overrides=(), runs=10, seed=0, step=2.0,
                  output_step=60.0, batch_size=5)
    kwargs[field] = value
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        McSpec(**kwargs)


@pytest.mark.parametrize("extra, message", [
    (["--batch-size", "0"], "--batch-size must be at least 1 (got 0)"),
    (["--seed", "-1"], "--seed must be >= 0 (got -1)"),
    (["--executor", "threads"], "unknown executor 'threads'"),
    (["--executor", "dask://localhost"], "expected dask://HOST:PORT"),
    (["--executor", "local:0"], "expected local:N with N >= 1"),
    (["--step", "7"], "whole multiple of the integration step"),
])
def test_bad_settings_are_clear_errors_and_keep_the_checkpoints(departure, interrupted, capsys,
                                                                extra, message):
    before = contents(interrupted)
    assert main(args_of(departure, interrupted, "--resume", *extra)) == 2
    assert message in capsys.readouterr().err
    assert contents(interrupted) == before


def test_an_unreachable_scheduler_fails_within_the_timeout_and_keeps_the_checkpoints(
        departure, interrupted, capsys):
    before = contents(interrupted)
    port = closed_port()
    start = time.monotonic()
    assert main(args_of(departure, interrupted, "--resume", "--executor",
                        f"dask://127.0.0.1:{port}", "--connect-timeout", "1")) == 2
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err
    assert f"cannot reach the Dask scheduler at 127.0.0.1:{port} within 1 s" in err, err
    assert elapsed < 8.0, elapsed
    assert contents(interrupted) == before
    # and the run then finishes locally from the same checkpoints
    assert main(args_of(departure, interrupted, "--resume")) == 0
    assert {k: v for k, v in contents(interrupted).items() if k in before} == before


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _garbage(path: Path) -> None:
    path.write_bytes(b"\x00not a checkpoint")


def _missing_key(path: Path) -> None:
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist() if n != "m2.npy"}
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


def _wrong_shape(path: Path) -> None:
    import numpy as np

    with np.load(path) as d:
        data = {k: d[k] for k in d.files}
    data["mean"] = data["mean"][:-1]
    with open(path, "wb") as fh:
        np.savez(fh, **data)


@pytest.mark.parametrize("damage, message", [
    (_truncate, "corrupt checkpoint"),
    (_garbage, "corrupt checkpoint"),
    (_missing_key, "corrupt checkpoint"),
    (_wrong_shape, "corrupt checkpoint"),
])
def test_a_corrupt_checkpoint_is_named_and_nothing_is_lost(departure, interrupted, capsys,
                                                           damage, message):
    bad = interrupted / "batches" / "batch_00001.npz"
    damage(bad)
    before = contents(interrupted)
    assert main(args_of(departure, interrupted, "--resume")) == 2
    err = capsys.readouterr().err
    assert message in err and str(bad) in err and "delete it" in err, err
    assert contents(interrupted) == before          # the damaged file is kept for a look
    bad.unlink()                                    # as the message says: then resume
    assert main(args_of(departure, interrupted, "--resume")) == 0
    assert (interrupted / "batches" / "batch_00000.npz").read_bytes() == \
        before["batch_00000.npz"]


@pytest.mark.parametrize("extra, difference", [
    (["--seed", "6"], "seed 5 in the checkpoint, 6 now"),
    (["--runs", "16"], "runs 12 in the checkpoint, 16 now"),
    (["--output-step", "120"], "output_step 60.0 in the checkpoint, 120.0 now"),
    (["--set", "sources.off=[\"gravity\"]"], "the study definition"),
])
def test_a_checkpoint_of_another_run_is_refused(departure, interrupted, capsys, extra,
                                                difference):
    before = contents(interrupted)
    argv = args_of(departure, interrupted, "--resume")
    for flag, value in zip(extra[::2], extra[1::2]):
        if flag in argv:
            argv[argv.index(flag) + 1] = value
        else:
            argv += [flag, value]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "checkpoint from a different run" in err and difference in err, err
    assert contents(interrupted) == before


def test_checkpoints_are_not_overwritten_without_resume(departure, interrupted, capsys):
    before = contents(interrupted)
    assert main(args_of(departure, interrupted)) == 2
    assert "add --resume" in capsys.readouterr().err
    assert contents(interrupted) == before


def tone_file(folder: Path, frequency: str) -> str:
    path = folder / "tone.toml"
    path.write_text(textwrap.dedent(f"""
        [environment]
        name = "one tone"
        [tones]
        frequency = ["{frequency}"]
        x = ["0.2 ft/s^2"]
        y = ["0.5 ft/s^2"]
        z = ["1.8 ft/s^2"]
    """))
    return str(path)


@pytest.mark.parametrize("case, message", [
    ("rate", "cannot resolve the 459 Hz tone of 'C-130A'"),
    ("tone", "cannot resolve the 600 Hz tone of 'one tone'"),
    ("interval", "must be a whole number of samples at 1000 Hz"),
    ("no-vibration", "--vibration series needs a study with vibration"),
    ("fixed-equivalent", "use --vibration series"),
    ("nonlinear-series", "use --vibration equivalent with --truth nonlinear"),
    ("incoherent-pair", "cannot be realised with wrapped-normal phase differences"),
    ("psd", "does not simulate white-noise states yet"),
])
def test_vibration_the_simulation_cannot_resolve_is_a_clear_error(tmp_path, capsys, case,
                                                                  message):
    """Each refused before any batch runs, in a folder holding batch 0 of an
    interrupted series run (4 runs of 10 s at rest), which must survive."""
    study = "vibration-15min"
    sets = [f'study.mission="{write_rest_mission(tmp_path, 10.0)}"']
    folder = tmp_path / "o"
    run_batches(McSpec(study, tuple(sets), 4, 5, 1.0, 10.0, 2, vibration="series"), folder,
                "local:1")
    (folder / "batches" / "batch_00001.npz").unlink()
    before = contents(folder)
    head = ["mc", study, "--runs", "4", "--out", str(folder), "--executor", "local:1"]
    same = ["--output-step", "10", "--step", "1", "--batch-size", "2", "--seed", "5", "--resume"]
    extra = ["--vibration", "series", *same]
    if case == "rate":
        extra += ["--rate", "800"]
    elif case == "tone":
        sets.append(f'vibration.model="{tone_file(tmp_path, "600 Hz")}"')
    elif case == "interval":
        sets += ['vibration.phases="diffusing"', 'vibration.phase_interval="0.0105 s"']
    elif case == "no-vibration":
        sets.append('vibration.model="none"')
    elif case == "fixed-equivalent":
        sets.append('vibration.phases="fixed"')
        extra = extra[2:]             # without --vibration series
    elif case == "nonlinear-series":
        extra += ["--truth", "nonlinear"]
    elif case == "psd":
        from covins.inputfiles import builtin_files

        if "c130a-psd" not in builtin_files("vibration"):
            pytest.skip("no PSD environment built in")
        sets.append('vibration.model="c130a-psd"')
    elif case == "incoherent-pair":
        env = Path(tone_file(tmp_path, "51 Hz"))
        env.write_text(env.read_text() + textwrap.dedent("""
            [correlation.xz]
            coherence = 0.6
            [correlation.xy]
            coherence = 0.6
        """))
        sets.append(f'vibration.model="{env}"')
    argv = [*head, *extra]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert contents(folder) == before
    assert not list((folder / "batches").glob(".*"))
    # the unchanged run resumes from its checkpoint
    assert main([*head, "--vibration", "series", *same, "--set", sets[0]]) == 0
    assert contents(folder)["batch_00000.npz"] == before["batch_00000.npz"]
