"""Running a Monte Carlo in batches: executors, checkpoints, resume, statistics.

Runs 0..N-1 are split into fixed batches; batch b holds runs
[b B, (b + 1) B). Each batch is simulated wherever the executor sends it,
summarised (count, mean, M2, fourth moment; the final values of every run),
and written atomically to ``DIR/batches/batch_<b>.npz`` (a temporary file,
then a rename). The statistics merge the batches in batch order, so the same
seed gives identical statistics with one worker, several, or a Dask cluster;
``resume`` keeps the batches already on disk and runs only the missing ones.

Executors: ``local`` (one process per core), ``local:N``, ``dask-local:N``
(a local Dask cluster of N workers), ``dask://HOST:PORT`` (an existing
scheduler).
"""

from __future__ import annotations

import functools
import os
import time
import zipfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covins.errors import InputError
from covins.montecarlo.statistics import Moments

__all__ = ["McSpec", "BatchSummary", "run_batches", "parse_executor", "load_batches"]


@dataclass(frozen=True)
class McSpec:
    """What every worker needs to rebuild the study and run a batch (picklable)."""

    study: str
    overrides: tuple[str, ...]
    runs: int
    seed: int
    step: float
    output_step: float
    batch_size: int
    truth: str = "linear"     # or "nonlinear": simulated IMU data and the navigation equations
    vibration: str = "equivalent"   # or "series": the seed's sinusoidal series at 1 kHz

    @property
    def batches(self) -> int:
        return -(-self.runs // self.batch_size)

    def batch_runs(self, b: int) -> range:
        return range(b * self.batch_size, min(self.runs, (b + 1) * self.batch_size))


@dataclass(frozen=True)
class BatchSummary:
    """Moments of the outputs over one batch's runs (times x outputs)."""

    index: int
    moments: Moments
    final: np.ndarray        # (runs in batch, outputs): values at the final time


@functools.lru_cache(maxsize=4)
def _prepared(study_name: str, overrides: tuple[str, ...], step: float, output_step: float):
    """Study, output times and output extraction, built once per process."""
    from covins.study import load_study

    study = load_study(study_name, list(overrides))
    ratio = output_step / step
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise InputError(f"the output step ({output_step:g} s) must be a whole multiple of the "
                         f"integration step ({step:g} s)", key="output_step")
    duration = study.flight.duration
    times = np.unique(np.append(np.arange(0.0, duration, output_step), duration))
    return study, times


def output_values(study, samples: np.ndarray, times_traj, truth: str = "linear") -> np.ndarray:
    """Per-run output values (R, K, outputs) from state samples (R, K, n)."""
    from covins.covariance.outputs import resolve

    model = study.model
    r = model.earth.radius + times_traj.alt
    cols = []
    for name in mc_outputs(study, truth):
        out = resolve(name, model)
        if out.kind == "state":
            k = model.layout.index(out.state)
            scale = {"north": r, "east": r * np.cos(times_traj.lat)}.get(out.scale, 1.0)
            cols.append(samples[:, :, k] * scale)
        else:  # radial: the horizontal error magnitude, compared through its RMS
            north = samples[:, :, 1] * r
            east = samples[:, :, 0] * r * np.cos(times_traj.lat)
            cols.append(np.hypot(north, east))
    return np.stack(cols, axis=-1)


def mc_outputs(study, truth: str = "linear") -> list[str]:
    """The study's outputs a Monte Carlo estimates (sigma-type and radial; with the
    nonlinear truth, those of the navigation states only)."""
    from covins.covariance.outputs import resolve

    nc = study.model.n_core
    out = []
    for n in study.outputs:
        o = resolve(n, study.model)
        if o.kind == "radial" or (o.kind == "state" and (
                truth == "linear" or study.model.layout.index(o.state) < nc)):
            out.append(n)
    return out


def run_batch(spec: McSpec, b: int) -> BatchSummary:
    """Simulate one batch and summarise it (runs in any worker)."""
    from covins.montecarlo.simulate import simulate

    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    if spec.truth == "nonlinear":
        from covins.montecarlo.truth import nonlinear_errors

        core = nonlinear_errors(study.model, study.flight, times, spec.step,
                                spec.batch_runs(b), spec.seed)
        samples = np.zeros(core.shape[:2] + (study.model.layout.size,))
        samples[..., :core.shape[2]] = core
    elif spec.vibration == "series":
        samples = _series_samples(study, times, spec, b)
    else:
        samples = simulate(study.model, study.flight, times, spec.step, spec.batch_runs(b),
                           spec.seed)
    values = output_values(study, samples, study.flight.sample(times), spec.truth)
    return BatchSummary(b, Moments.of(values), values[:, -1, :])


def _series_samples(study, times, spec: McSpec, b: int) -> np.ndarray:
    """The seed's split: the model without vibration at the slow step, plus the
    vibration-induced part from the sinusoidal series at 1 kHz, superposed run by
    run with the same g^2 coefficients (seed Eqs. 25-26)."""
    import dataclasses

    from covins.montecarlo.simulate import initial_states, run_generator, simulate
    from covins.montecarlo.vibration import simulate_vibration
    from covins.vibration import load_environment

    model = study.model
    if "vibration" not in model.layout:
        raise InputError("--vibration series needs a study with vibration (random phases)",
                         source=study.source, where="[vibration]", key="model")
    slow = dataclasses.replace(model, blocks=tuple(b_ for b_ in model.blocks
                                                   if b_.name != "vibration"))
    runs = spec.batch_runs(b)
    samples = simulate(slow, study.flight, times, spec.step, runs, spec.seed)
    x0 = initial_states(slow, study.flight.sample(np.array([0.0])),
                        [run_generator(spec.seed, r) for r in runs])
    g2 = slow.layout["gyro_g2"]
    env = load_environment(study.vibration_env)
    step, interval = study.vibration_wander
    fast = simulate_vibration(slow, env, study.flight, times, runs, spec.seed,
                              D=x0[:, g2], static=False, phase_step=step,
                              phase_interval=interval)
    full = np.zeros(samples.shape[:2] + (model.layout.size,))
    full[..., :slow.layout.size] = samples
    full[..., :9] += fast
    return full


def _batch_path(folder: Path, b: int) -> Path:
    return folder / "batches" / f"batch_{b:05d}.npz"


def _save(folder: Path, summary: BatchSummary, spec: McSpec) -> None:
    path = _batch_path(folder, summary.index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    m = summary.moments
    np.savez(tmp, count=m.count, mean=m.mean, m2=m.m2, m4=m.m4_sum, final=summary.final,
             seed=spec.seed, runs=spec.runs, batch_size=spec.batch_size, step=spec.step,
             truth=spec.truth, vibration=spec.vibration)
    os.replace(tmp, path)


def load_batches(folder: Path, spec: McSpec) -> dict[int, BatchSummary]:
    """Batches already on disk; a corrupt or mismatched one is an error."""
    found = {}
    for b in range(spec.batches):
        path = _batch_path(folder, b)
        if not path.exists():
            continue
        try:
            with np.load(path) as data:
                if (str(data["truth"]) != spec.truth or str(data["vibration"]) != spec.vibration
                        or int(data["seed"]) != spec.seed
                        or int(data["runs"]) != spec.runs
                        or int(data["batch_size"]) != spec.batch_size
                        or float(data["step"]) != spec.step):
                    raise InputError("checkpoint from a different run (truth, seed, runs, batch "
                                     "size or step differ); use another --out or drop --resume",
                                     source=str(path))
                found[b] = BatchSummary(b, Moments(int(data["count"]), data["mean"], data["m2"],
                                                   data["m4"]), data["final"])
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"corrupt checkpoint ({exc}); delete it to run that batch again",
                             source=str(path)) from None
    return found


def parse_executor(text: str):
    """('local', workers) or ('dask-local', workers) or ('dask', address)."""
    if text == "local":
        return "local", os.cpu_count() or 1
    if text.startswith("local:") or text.startswith("dask-local:"):
        kind, _, n = text.partition(":")
        if not n.isdigit() or int(n) < 1:
            raise InputError(f"expected {kind}:N with N >= 1, got {text!r}", key="executor")
        return kind, int(n)
    if text.startswith("dask://"):
        return "dask", text[len("dask://"):]
    raise InputError(f"unknown executor {text!r}; expected local, local:N, dask-local:N or "
                     "dask://HOST:PORT", key="executor")


def run_batches(spec: McSpec, folder: Path, executor: str = "local", resume: bool = False,
                progress=None) -> list[BatchSummary]:
    """All batches, from disk (with ``resume``) or computed, in batch order."""
    kind, arg = parse_executor(executor)
    folder = Path(folder)
    done = load_batches(folder, spec) if resume else {}
    todo = [b for b in range(spec.batches) if b not in done]
    start = time.perf_counter()

    def finished(summary: BatchSummary):
        _save(folder, summary, spec)
        done[summary.index] = summary
        if progress is not None:
            progress(sum(s.moments.count for s in done.values()), spec.runs,
                     time.perf_counter() - start)

    if todo and kind == "local" and arg == 1:
        for b in todo:
            finished(run_batch(spec, b))
    elif todo and kind == "local":
        with ProcessPoolExecutor(max_workers=arg) as pool:
            futures = [pool.submit(run_batch, spec, b) for b in todo]
            for fut in as_completed(futures):
                finished(fut.result())
    elif todo:
        _run_dask(kind, arg, spec, todo, finished)
    return [done[b] for b in range(spec.batches)]


def _run_dask(kind, arg, spec, todo, finished) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError:  # pragma: no cover
        raise InputError("the dask executors need dask.distributed installed",
                         key="executor") from None
    if kind == "dask-local":
        cluster = LocalCluster(n_workers=arg, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(arg, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {arg}: {exc}",
                             key="executor") from None
        cluster = None
    try:
        futures = [client.submit(run_batch, spec, b, pure=False) for b in todo]
        for fut in dask_completed(futures):
            finished(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
