"""A Monte Carlo killed mid-way and resumed: the same statistics, no batch lost or redone.

References: an uninterrupted run of the same study and seed (bit-identical
statistics expected, since the batches merge in batch order and each run has
its own random stream); the checkpoint files themselves (their inode, time
stamp and bytes before and after the resume) for "not redone"; POSIX rename
atomicity for "no half-written file".
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import covins.montecarlo.runner as runner
from covins.cli import main
from covins.errors import InputError
from covins.montecarlo.compare import merge
from covins.montecarlo.runner import McSpec, checkpoint_files, load_batches, run_batches

sys.path.insert(0, str(Path(__file__).parent))
from test_montecarlo import write_short  # noqa: E402

RUNS, BATCH, SEED = 48, 4, 7          # 12 batches of about 0.07 s each


@pytest.fixture(scope="module")
def departure(tmp_path_factory):
    return write_short(tmp_path_factory.mktemp("departure"))


def mc_args(study, out, *extra):
    return ["mc", study, "--runs", str(RUNS), "--batch-size", str(BATCH), "--seed", str(SEED),
            "--step", "2", "--output-step", "60", "--out", str(out), *extra]


def snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    """name -> (inode, mtime_ns, bytes) of every checkpoint."""
    out = {}
    for path in checkpoint_files(folder):
        st = path.stat()
        out[path.name] = (st.st_ino, st.st_mtime_ns, path.read_bytes())
    return out


def kill_after_checkpoints(args, folder: Path, cwd: Path, at_least: int, timeout: float = 120.0):
    """Start ``covins ARGS`` in its own process group, SIGKILL the group as soon as
    ``at_least`` checkpoints exist (polling the folder); returns the exit status."""
    log = open(cwd / "killed.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "covins", *args], cwd=cwd, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if len(checkpoint_files(folder)) >= at_least:
                os.killpg(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.005)
        else:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                pytest.fail("no checkpoint appeared in time")
        return proc.wait(timeout=30)
    finally:
        log.close()


def test_a_killed_run_resumes_to_identical_statistics_losing_and_redoing_no_batch(
        departure, tmp_path):
    whole = tmp_path / "whole"
    assert main(mc_args(departure, whole, "--executor", "local:2", "--json")) == 0

    killed = tmp_path / "killed"
    status = kill_after_checkpoints(mc_args(departure, killed, "--executor", "local:1"),
                                    killed, tmp_path, at_least=3)
    assert status == -signal.SIGKILL, (tmp_path / "killed.log").read_text()
    before = snapshot(killed)
    batches = -(-RUNS // BATCH)
    assert 3 <= len(before) < batches, "the run must be killed mid-way"
    # nothing half-written under a final name: every checkpoint is complete,
    # and the result files of the unfinished run do not exist yet
    spec = McSpec(departure, (), RUNS, SEED, 2.0, 60.0, BATCH)
    assert len(load_batches(killed, spec)) == len(before)
    others = [p.name for p in (killed / "batches").iterdir() if p.name not in before]
    assert all(n.startswith(".batch_") and n.endswith(".tmp") for n in others), others
    assert not any((killed / f).exists() for f in ("mc_stats.csv", "compare.csv",
                                                     "summary.json"))

    assert main(mc_args(departure, killed, "--executor", "local:2", "--resume", "--json")) == 0
    after = snapshot(killed)
    assert sorted(after) == [f"batch_{b:05d}.npz" for b in range(batches)]
    assert all(after[name] == before[name] for name in before), "a completed batch was redone"
    summary = json.loads((killed / "summary.json").read_text())
    assert summary["batches"] == {"total": batches, "size": BATCH, "resumed": len(before),
                                  "computed": batches - len(before)}
    assert not list((killed / "batches").glob(".*")), "temporary files left behind"

    reference = json.loads((whole / "summary.json").read_text())
    assert summary["batches"]["resumed"] > 0 and reference["batches"]["resumed"] == 0
    for key in ("runs", "outputs", "compare"):
        assert summary[key] == reference[key], key
    for name in ("mc_stats.csv", "compare.csv"):
        assert (killed / name).read_text() == (whole / name).read_text(), name
    a, b = merge(load_batches(whole, spec).values()), merge(load_batches(killed, spec).values())
    for field in ("mean", "m2", "m4_sum"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    finals = [np.concatenate([s.final for s in load_batches(f, spec).values()])
              for f in (whole, killed)]
    assert np.array_equal(*finals)


def test_a_write_interrupted_before_its_rename_leaves_no_checkpoint(departure, tmp_path,
                                                                     monkeypatch):
    """The interruption arrives while the second checkpoint is being written (after
    its temporary file is complete, before the rename): the first checkpoint is
    whole, the second absent, no temporary file is left; a resume then runs only
    the missing batches and matches an uninterrupted run."""
    spec = McSpec(departure, (), 12, 3, 2.0, 60.0, 4)
    whole = merge(run_batches(spec, tmp_path / "whole", "local:1"))
    folder = tmp_path / "cut"
    calls = []
    replace = os.replace

    def interrupted(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return replace(src, dst)

    monkeypatch.setattr(runner.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_batches(spec, folder, "local:1")
    monkeypatch.setattr(runner.os, "replace", replace)
    assert [p.name for p in checkpoint_files(folder)] == ["batch_00000.npz"]
    assert not list((folder / "batches").glob(".*"))
    kept = snapshot(folder)
    resumed = run_batches(spec, folder, "local:1", resume=True)
    assert [b.resumed for b in resumed] == [True, False, False]
    assert snapshot(folder)["batch_00000.npz"] == kept["batch_00000.npz"]
    total = merge(resumed)
    assert np.array_equal(total.mean, whole.mean) and np.array_equal(total.m2, whole.m2)


def test_a_temporary_file_of_a_killed_writer_is_never_read_and_is_removed(departure, tmp_path):
    """SIGKILL in the middle of np.savez leaves a partial hidden temporary file:
    the resume does not read it as a checkpoint, recomputes that batch, and
    removes it."""
    spec = McSpec(departure, (), 12, 3, 2.0, 60.0, 4)
    whole = merge(run_batches(spec, tmp_path / "whole", "local:1"))
    folder = tmp_path / "cut"
    run_batches(spec, folder, "local:1")
    good = (folder / "batches" / "batch_00002.npz").read_bytes()
    (folder / "batches" / "batch_00002.npz").unlink()
    stale = folder / "batches" / ".batch_00002.npz.12345.tmp"
    stale.write_bytes(good[: len(good) // 2])
    resumed = run_batches(spec, folder, "local:1", resume=True)
    assert [b.resumed for b in resumed] == [True, True, False]
    assert not stale.exists()
    assert np.array_equal(merge(resumed).m2, whole.m2)


_run_batch = runner.run_batch


def _fails_on_batch_2(spec, b):       # module level: worker processes unpickle it by name
    if b == 2:
        raise RuntimeError("worker lost")
    return _run_batch(spec, b)


@pytest.mark.parametrize("executor", ["local:1", "local:2"])
def test_a_failing_batch_keeps_the_completed_ones(departure, tmp_path, monkeypatch, executor):
    """A batch that raises in the worker: the error surfaces, the batches completed
    before it or alongside it are on disk, and a resume finishes the run."""
    spec = McSpec(departure, (), 16, 3, 2.0, 60.0, 4)
    whole = merge(run_batches(spec, tmp_path / "whole", "local:1"))
    monkeypatch.setattr(runner, "run_batch", _fails_on_batch_2)
    with pytest.raises(RuntimeError, match="worker lost"):
        run_batches(spec, tmp_path / "f", executor)
    names = {p.name for p in checkpoint_files(tmp_path / "f")}
    assert {"batch_00000.npz", "batch_00001.npz"} <= names and "batch_00002.npz" not in names
    if executor == "local:1":
        assert "batch_00003.npz" not in names       # not started after the failure
    kept = snapshot(tmp_path / "f")
    monkeypatch.setattr(runner, "run_batch", _run_batch)
    done = run_batches(spec, tmp_path / "f", "local:1", resume=True)
    assert [b.resumed for b in done] == [f"batch_{b:05d}.npz" in names for b in range(4)]
    assert all(snapshot(tmp_path / "f")[k] == v for k, v in kept.items())
    assert np.array_equal(merge(done).m2, whole.m2)


def test_a_folder_with_checkpoints_is_not_overwritten_without_resume(departure, tmp_path):
    spec = McSpec(departure, (), 8, 3, 2.0, 60.0, 4)
    run_batches(spec, tmp_path / "r", "local:1")
    before = snapshot(tmp_path / "r")
    other = McSpec(departure, (), 8, 4, 2.0, 60.0, 4)
    with pytest.raises(InputError, match="add --resume"):
        run_batches(other, tmp_path / "r", "local:1")
    with pytest.raises(InputError, match="seed 3 in the checkpoint, 4 now"):
        run_batches(other, tmp_path / "r", "local:1", resume=True)
    assert snapshot(tmp_path / "r") == before
