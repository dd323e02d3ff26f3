"""Running a Monte Carlo in batches: executors, checkpoints, resume, statistics.

Runs 0..N-1 are split into fixed batches; batch b holds runs
[b B, (b + 1) B). Each batch is simulated wherever the executor sends it,
summarised (count, mean, M2, fourth moment; the final values of every run),
and written atomically to ``DIR/batches/batch_<b>.npz``: into a hidden
temporary file beside it (``.batch_<b>.npz.<pid>.tmp``), flushed to disk,
then renamed, so a run killed at any moment leaves every checkpoint either
complete or absent (a leftover temporary file is removed by the next run).
The statistics merge the batches in batch order, so the same seed gives
identical statistics with one worker, several, or a Dask cluster;
``resume`` keeps the batches already on disk and runs only the missing ones,
so an interrupted run loses at most the batches in flight.

Every checkpoint records what it is a batch of (:meth:`McSpec.identity`: the
study's definition after ``--set``, seed, runs, batch size, steps, truth,
vibration and rate); resuming with anything different, or from a corrupt
file, is an error naming the file, and nothing is overwritten. Without
``resume`` a folder that already holds checkpoints is refused rather than
overwritten.

The run is checked before any batch starts (:func:`check_spec`: the study
loads, the output step fits the step, the vibration can be simulated as
asked and the sample rate resolves it), so bad input fails at once in the
calling process. If a batch fails in a worker, the batches not yet started
are cancelled, those running are waited for and kept, and the first error
is raised.

Executors: ``local`` (one process per core), ``local:N``, ``dask-local:N``
(a local Dask cluster of N workers), ``dask://HOST:PORT`` (an existing
scheduler, reached within ``connect_timeout`` seconds).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import time
import zipfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covins.errors import InputError
from covins.montecarlo.statistics import Moments

__all__ = ["McSpec", "BatchSummary", "run_batches", "parse_executor", "load_batches",
           "check_spec", "vibration_phases", "VIBRATION_METHODS"]

#: version of the checkpoint files' layout
_FORMAT = 2

#: the --vibration methods: the covariance's linear equivalent, the seed's split
#: (slow model plus the sinusoidal series), the whole model at the high rate
VIBRATION_METHODS = ("equivalent", "series", "single-rate")


@dataclass(frozen=True)
class McSpec:
    """What every worker needs to rebuild the study and run a batch (picklable).

    Attributes
    ----------
    study : str
        A built-in study name or a study file.
    overrides : tuple of str
        ``KEY=VALUE`` overrides of the study (``--set``).
    runs : int
        N >= 2.
    seed : int
        >= 0; run i draws from ``SeedSequence(seed, spawn_key=(i,))``.
    step, output_step : float
        Integration step and statistics spacing, s (a whole multiple of it).
    batch_size : int
        Runs per batch, >= 1.
    truth : str
        ``"linear"`` or ``"nonlinear"`` (simulated IMU data through the
        navigation equations).
    vibration : str
        ``"equivalent"`` (the covariance's linear equivalent, at ``step``),
        ``"series"`` (the seed's sinusoidal series at ``rate`` Hz, superposed on
        the slow model) or ``"single-rate"`` (the whole model at ``rate`` Hz with
        the vibration in every specific-force term,
        :mod:`covins.montecarlo.single_rate`).
    rate : float
        Sample rate of the sinusoidal series (or of the single-rate run), Hz.
    """

    study: str
    overrides: tuple[str, ...]
    runs: int
    seed: int
    step: float
    output_step: float
    batch_size: int
    truth: str = "linear"     # or "nonlinear": simulated IMU data and the navigation equations
    vibration: str = "equivalent"   # or "series" (the seed's split) or "single-rate"
    rate: float = 1000.0

    def __post_init__(self) -> None:
        def integer(value, name, least):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or value < least:
                raise InputError(f"{name} must be an integer >= {least} (got {value!r})",
                                 key=name)

        integer(self.runs, "runs", 2)
        integer(self.batch_size, "batch_size", 1)
        integer(self.seed, "seed", 0)
        for name in ("step", "output_step", "rate"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive number (got {value!r})", key=name)
        if self.truth not in ("linear", "nonlinear"):
            raise InputError(f"truth must be linear or nonlinear (got {self.truth!r})",
                             key="truth")
        if self.vibration not in VIBRATION_METHODS:
            raise InputError("vibration must be equivalent, series or single-rate (got "
                             f"{self.vibration!r})", key="vibration")
        if self.truth == "nonlinear" and self.vibration != "equivalent":
            raise InputError("the nonlinear truth carries vibration as its linear equivalent "
                             "only; use --vibration equivalent with --truth nonlinear, or the "
                             f"linear truth with --vibration {self.vibration}", key="vibration")

    @property
    def batches(self) -> int:
        return -(-self.runs // self.batch_size)

    def batch_runs(self, b: int) -> range:
        return range(b * self.batch_size, min(self.runs, (b + 1) * self.batch_size))

    def identity(self) -> dict:
        """What a checkpoint must match to be resumed: the study's definition
        (its parsed file after the overrides, hashed, so a path and a copy agree)
        and every setting that changes the numbers."""
        out = {"format": _FORMAT, "study": _definition(self.study, self.overrides),
               "runs": self.runs, "seed": self.seed, "batch_size": self.batch_size,
               "step": float(self.step), "output_step": float(self.output_step),
               "truth": self.truth, "vibration": self.vibration}
        if self.vibration != "equivalent":
            out["rate"] = float(self.rate)
        return out


@functools.lru_cache(maxsize=16)
def _study_data(study: str, overrides: tuple[str, ...]) -> dict:
    """A study's parsed definition after the overrides (read once per process)."""
    from covins.inputfiles import read_toml
    from covins.study import apply_overrides

    data, source = read_toml(study, "studies")
    return apply_overrides(data, list(overrides), source)


def _definition(study: str, overrides: tuple[str, ...]) -> str:
    """A hash of a study's parsed definition after the overrides."""
    text = json.dumps(_study_data(study, overrides), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class BatchSummary:
    """Moments of the outputs over one batch's runs (times x outputs)."""

    index: int
    moments: Moments
    final: np.ndarray        # (runs in batch, outputs): values at the final time
    resumed: bool = False    # read from a checkpoint rather than computed in this run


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


def vibration_phases(spec: McSpec) -> str:
    """The study's vibration phases: ``none``, ``fixed``, ``uniform`` or ``diffusing``
    (its ``[vibration]`` table after the overrides, as covins.study reads it)."""
    table = _study_data(spec.study, spec.overrides).get("vibration", {})
    if not isinstance(table, dict) or table.get("model", "none") == "none":
        return "none"
    return str(table.get("phases", "uniform"))


def _series_environment(spec: McSpec, study):
    """The tone environment the sinusoidal series simulates; with fixed phases
    the study's phases (those the covariance uses)."""
    from covins.vibration import ToneEnvironment, load_environment

    if study.model.vibration_tones is not None:
        return study.model.vibration_tones
    env = load_environment(study.vibration_env)
    if (vibration_phases(spec) == "fixed" and isinstance(env, ToneEnvironment)
            and env.phase is None):
        # a model that keeps only the rectified constant (the integrated-effect
        # method) does not carry the phases: the same draw as covins.study's
        import dataclasses

        seed = _study_data(spec.study, spec.overrides)["vibration"].get("phase_seed", 0)
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        env = dataclasses.replace(env, phase=rng.uniform(0, 2 * np.pi, env.amplitude.shape))
    return env


def check_spec(spec: McSpec):
    """Everything that can be checked before a batch runs; returns (study, times).

    Raises
    ------
    InputError
        If the study does not load, the output step is not a whole multiple
        of the step, the model has states the simulator does not carry, or
        the vibration cannot be simulated as asked (fixed phases without the
        series; a series without tones, with unrealisable cross-axis
        coherence, or at a rate that does not resolve the tones).
    """
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    white = [s.name for s in study.model.layout.states if s.kind == "white"]
    if white:
        raise InputError(f"the Monte Carlo does not simulate white-noise states yet "
                         f"({', '.join(white)}: random vibration from a PSD)",
                         source=study.source, where="[vibration]", key="model")
    phases = vibration_phases(spec)
    if study.model.vibration_tones is not None and spec.vibration == "equivalent":
        raise InputError("with fixed vibration phases the error depends on the oscillatory "
                         "terms, which the linear equivalent does not carry: use --vibration "
                         "series or single-rate (the sinusoidal series with the study's phases "
                         "in every run)", source=study.source, where="[vibration]", key="phases")
    if spec.vibration != "equivalent":
        if phases == "none":
            raise InputError(f"--vibration {spec.vibration} needs a study with vibration "
                             "([vibration] model)", source=study.source, where="[vibration]",
                             key="model")
        from covins.montecarlo.phases import phase_model
        from covins.montecarlo.vibration import check_resolution
        from covins.vibration import ToneEnvironment

        env = _series_environment(spec, study)
        if not isinstance(env, ToneEnvironment):
            raise InputError("the sinusoidal series needs a tone environment (got a PSD "
                             "environment)", source=study.source, where="[vibration]",
                             key="model")
        try:
            phase_model(env, phases)
            check_resolution(env, spec.rate, times, study.vibration_wander[1]
                             if phases == "diffusing" else 0.0)
            if spec.vibration == "single-rate":
                from covins.montecarlo.single_rate import check_injection, force_expansion

                check_injection(study.flight, spec.step, spec.rate)
                slow = vibration_free(study.model)
                force_expansion(slow, slow.drive(study.flight.sample(np.array([0.0]))))
        except InputError as exc:
            raise InputError(exc.detail, source=study.source, where="[vibration]",
                             key=exc.key) from None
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
    elif spec.vibration == "single-rate":
        samples = _single_rate_samples(study, times, spec, b)
    else:
        samples = simulate(study.model, study.flight, times, spec.step, spec.batch_runs(b),
                           spec.seed)
    values = output_values(study, samples, study.flight.sample(times), spec.truth)
    return BatchSummary(b, Moments.of(values), values[:, -1, :])


def _series_samples(study, times, spec: McSpec, b: int) -> np.ndarray:
    """The seed's split: the model without vibration at the slow step, plus the
    vibration-induced part from the sinusoidal series at ``spec.rate``,
    superposed run by run with the same g^2 coefficients (seed Eqs. 25-26).

    The slow model drops everything the covariance adds for vibration (the
    vibration states, the rectified constant, the oscillatory terms), since the
    series produces all of it: D (fbar + v)(fbar + v) - D fbar fbar, with the
    study's phases in every run (fixed) or each run's own (random, with the
    environment's coherence).
    """
    from covins.montecarlo.simulate import initial_states, run_generator, simulate
    from covins.montecarlo.vibration import simulate_vibration

    model = study.model
    phases = vibration_phases(spec)
    slow = vibration_free(model)
    runs = spec.batch_runs(b)
    samples = simulate(slow, study.flight, times, spec.step, runs, spec.seed)
    x0 = initial_states(slow, study.flight.sample(np.array([0.0])),
                        [run_generator(spec.seed, r) for r in runs])
    g2 = slow.layout["gyro_g2"]
    step, interval = study.vibration_wander
    fast = simulate_vibration(slow, _series_environment(spec, study), study.flight, times, runs,
                              spec.seed, rate=spec.rate, D=x0[:, g2], static=False,
                              phase_step=step if phases == "diffusing" else 0.0,
                              phase_interval=interval, phases=phases)
    full = np.zeros(samples.shape[:2] + (model.layout.size,))
    full[..., :slow.layout.size] = samples
    full[..., :9] += fast
    return full


def vibration_free(model):
    """The model without the covariance's vibration parts
    (:func:`covins.montecarlo.single_rate.vibration_free`)."""
    from covins.montecarlo.single_rate import vibration_free as strip

    return strip(model)


def _single_rate_samples(study, times, spec: McSpec, b: int) -> np.ndarray:
    """The whole model at ``spec.rate`` with the vibration in every specific-force
    term (:func:`covins.montecarlo.single_rate.simulate_single_rate`): the same
    initial states, noise, g^2 coefficients, phases and wander as the split."""
    from covins.montecarlo.single_rate import simulate_single_rate

    phases = vibration_phases(spec)
    step, interval = study.vibration_wander
    return simulate_single_rate(study.model, _series_environment(spec, study), study.flight,
                                times, spec.step, spec.batch_runs(b), spec.seed,
                                rate=spec.rate, phases=phases,
                                phase_step=step if phases == "diffusing" else 0.0,
                                phase_interval=interval)


def _batch_path(folder: Path, b: int) -> Path:
    return folder / "batches" / f"batch_{b:05d}.npz"


def _save(folder: Path, summary: BatchSummary, identity: dict) -> None:
    """Write a checkpoint atomically: temporary file, flush to disk, rename."""
    path = _batch_path(folder, summary.index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    m = summary.moments
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, count=m.count, mean=m.mean, m2=m.m2, m4=m.m4_sum, final=summary.final,
                     index=summary.index, identity=json.dumps(identity, sort_keys=True))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def _sync_folder(folder: Path) -> None:
    """Make a rename durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def checkpoint_files(folder: Path) -> list[Path]:
    """The batch checkpoints in ``folder/batches``, in name order."""
    return sorted((Path(folder) / "batches").glob("batch_*.npz"))


def _remove_stale_temporaries(folder: Path) -> None:
    """Temporary files of a run that was killed while writing (never a checkpoint)."""
    for tmp in (Path(folder) / "batches").glob(".batch_*.tmp"):
        tmp.unlink(missing_ok=True)


def load_batches(folder: Path, spec: McSpec, shape: tuple[int, int] | None = None
                 ) -> dict[int, BatchSummary]:
    """Batches already on disk; a corrupt or mismatched one is an error naming it.

    ``shape`` (output times, outputs), when given, is checked too.
    """
    identity = spec.identity()
    found = {}
    for path in checkpoint_files(folder):
        stem = path.stem.partition("_")[2]
        if not stem.isdigit() or int(stem) >= spec.batches:
            raise InputError(f"checkpoint of a batch this run does not have ({spec.batches} "
                             "batches); it is from a different run: use another --out or drop "
                             "--resume", source=str(path))
        b = int(stem)
        try:
            with np.load(path) as data:
                theirs = json.loads(str(data["identity"])) if "identity" in data.files else {}
                if theirs != identity:
                    raise InputError(_mismatch(theirs, identity), source=str(path))
                summary = BatchSummary(b, Moments(int(data["count"]), data["mean"], data["m2"],
                                                  data["m4"]), data["final"], resumed=True)
                index = int(data["index"])
        except InputError:
            raise
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError) as exc:
            raise InputError(f"corrupt checkpoint ({type(exc).__name__}: {exc}); delete it to run "
                             "that batch again", source=str(path)) from None
        m = summary.moments
        expected = len(spec.batch_runs(b))
        shapes_ok = (m.mean.shape == m.m2.shape == m.m4_sum.shape and m.mean.ndim == 2
                     and summary.final.shape == (m.count, m.mean.shape[1])
                     and (shape is None or m.mean.shape == tuple(shape)))
        if index != b or m.count != expected or not shapes_ok:
            raise InputError(f"corrupt checkpoint (batch {index} of {m.count} runs, moments "
                             f"{m.mean.shape}, where batch {b} of {expected} runs"
                             + (f", moments {tuple(shape)}" if shape is not None else "")
                             + " was expected); delete it to run that batch again",
                             source=str(path))
        found[b] = summary
    return found


def _mismatch(theirs: dict, ours: dict) -> str:
    if not theirs or theirs.get("format") != _FORMAT:
        return ("checkpoint written by another version of covins (no matching run record); "
                "use another --out, or delete the batches to run them again")
    keys = [k for k in ours if theirs.get(k) != ours[k]]
    keys += [k for k in theirs if k not in ours]
    diff = ", ".join(
        ("the study definition differs (another file or --set)" if k == "study" else
         f"{k} {theirs.get(k, 'unset')} in the checkpoint, {ours.get(k, 'unset')} now")
        for k in keys)
    return (f"checkpoint from a different run ({diff}); use another --out, or drop "
            "--resume and delete the batches")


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
        address = text[len("dask://"):]
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise InputError(f"expected dask://HOST:PORT, got {text!r}", key="executor")
        return "dask", address
    raise InputError(f"unknown executor {text!r}; expected local, local:N, dask-local:N or "
                     "dask://HOST:PORT", key="executor")


def run_batches(spec: McSpec, folder: Path, executor: str = "local", resume: bool = False,
                progress=None, connect_timeout: float = 10.0) -> list[BatchSummary]:
    """All batches, from disk (with ``resume``) or computed, in batch order.

    Parameters
    ----------
    spec : McSpec
    folder : path
        Checkpoints go to ``folder/batches``.
    executor : str
        ``local``, ``local:N``, ``dask-local:N`` or ``dask://HOST:PORT``.
    resume : bool
        Keep the checkpoints already there (they must be of this run) and run
        only the missing batches. Without it a folder holding checkpoints is
        refused.
    progress : callable, optional
        ``progress(done, total, elapsed, computed)`` after each batch: runs
        done (resumed ones included), all runs, seconds since the start, and
        the runs computed in this call.
    connect_timeout : float
        Seconds to wait for a Dask scheduler.
    """
    kind, arg = parse_executor(executor)
    if not connect_timeout > 0:
        raise InputError(f"the connect timeout must be positive (got {connect_timeout!r})",
                         key="connect_timeout")
    study, times = check_spec(spec)
    shape = (times.size, len(mc_outputs(study, spec.truth)))
    folder = Path(folder)
    existing = checkpoint_files(folder)
    if existing and not resume:
        raise InputError(f"{folder} already holds {len(existing)} batch checkpoint(s) of a "
                         "Monte Carlo: add --resume to continue that run, or choose another "
                         "--out (nothing was overwritten)", source=str(folder / "batches"))
    done = load_batches(folder, spec, shape) if resume else {}
    _remove_stale_temporaries(folder)
    todo = [b for b in range(spec.batches) if b not in done]
    identity = spec.identity()
    start = time.perf_counter()
    computed = 0

    def finished(summary: BatchSummary):
        nonlocal computed
        _save(folder, summary, identity)
        done[summary.index] = summary
        computed += summary.moments.count
        if progress is not None:
            progress(sum(s.moments.count for s in done.values()), spec.runs,
                     time.perf_counter() - start, computed)

    if todo and kind == "local" and (arg == 1 or len(todo) == 1):
        for b in todo:
            finished(run_batch(spec, b))
    elif todo and kind == "local":
        with ProcessPoolExecutor(max_workers=min(arg, len(todo))) as pool:
            futures = [pool.submit(run_batch, spec, b) for b in todo]
            _collect(futures, as_completed(futures), finished,
                     lambda: [f.cancel() for f in futures])
    elif todo:
        _run_dask(kind, arg, spec, todo, finished, connect_timeout)
    return [done[b] for b in range(spec.batches)]


def _collect(futures, completed, finished, cancel) -> None:
    """Save every batch that completes; after a failure cancel the batches not
    started, keep those that still complete, and raise the first error."""
    error = None
    try:
        for fut in completed:
            if fut.cancelled():
                continue
            try:
                summary = fut.result()
            except Exception as exc:    # a failed batch: stop starting new ones
                if error is None:
                    error = exc
                    cancel()
                continue
            finished(summary)
    except BaseException:               # interrupted: keep what is already complete
        cancel()
        for fut in futures:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                try:
                    finished(fut.result())
                except Exception:  # pragma: no cover
                    pass
        raise
    if error is not None:
        raise error


def _run_dask(kind, arg, spec, todo, finished, connect_timeout: float = 10.0) -> None:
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
            client = Client(arg, timeout=connect_timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {arg} within "
                             f"{connect_timeout:g} s: {exc}", key="executor") from None
        cluster = None
    try:
        futures = [client.submit(run_batch, spec, b, pure=False) for b in todo]
        _collect(futures, dask_completed(futures), finished,
                 lambda: client.cancel([f for f in futures if not f.done()]))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
