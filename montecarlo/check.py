"""A study's Monte Carlo against its covariance, and the files it writes.

:func:`check_study` runs (or resumes) the batches of a :class:`McSpec`,
merges them, propagates the covariance of the same study at the same output
times and compares them (:func:`covins.montecarlo.compare.cross_check`);
:func:`write_results` writes ``mc_stats.csv``, ``compare.csv`` and
``summary.json``, each atomically (a hidden temporary file, flushed, then
renamed), so a run killed while writing leaves the previous file or none.

Intervals: chi-square for the sample sigma when the errors are Gaussian
(every linear-equivalent run, and the sinusoidal series or single-rate run
with fixed phases, where the error is D times a deterministic function of
time); the kurtosis-corrected interval for both with random phases (D times
sums of cosines of random phases: far from Gaussian).
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covins.montecarlo.compare import cross_check, merge
from covins.montecarlo.runner import McSpec, check_spec, mc_outputs, run_batches, vibration_phases
from covins.montecarlo.statistics import Moments

__all__ = ["McResult", "check_study", "write_results", "atomic_write"]


@dataclass(frozen=True)
class McResult:
    """A study's Monte Carlo and its comparison with the covariance."""

    spec: McSpec
    study: object
    times: np.ndarray
    names: list[str]
    kinds: list[str]
    units: list[str]
    batches: list
    moments: Moments
    cov: object
    check: dict
    level: float
    kurtosis_corrected: bool

    @property
    def resumed(self) -> int:
        """Batches read from checkpoints rather than computed in this run."""
        return sum(b.resumed for b in self.batches)


def kurtosis_corrected(spec: McSpec) -> bool:
    """Whether the errors are non-Gaussian: the series or the single-rate run with
    random phases."""
    return (spec.vibration in ("series", "single-rate")
            and vibration_phases(spec) in ("uniform", "diffusing"))


def check_study(spec: McSpec, folder, executor: str = "local", resume: bool = False,
                progress=None, connect_timeout: float = 10.0, level: float = 0.95,
                kurtosis: bool | None = None) -> McResult:
    """Run (or resume) a study's Monte Carlo in ``folder`` and compare it.

    ``kurtosis``: kurtosis-corrected sigma intervals (True), chi-square ones
    (False), or as the spec implies (None: corrected for the vibration series
    and single-rate runs with random phases, whose errors are non-Gaussian)."""
    from covins.covariance.outputs import core_rows, output_sigma, resolve
    from covins.covariance.propagate import propagate

    study, times = check_spec(spec)
    names = mc_outputs(study, spec.truth)
    kinds = [resolve(n, study.model).kind for n in names]
    units = [resolve(n, study.model).unit for n in names]
    batches = run_batches(spec, folder, executor, resume, progress, connect_timeout)
    moments = merge(batches)
    cov = propagate(study.model, study.flight, times, max_step=study.max_step,
                    max_angle=study.max_angle, budget=False,
                    judge_rows=core_rows(names, study.model))
    cov_sigma = np.stack([output_sigma(cov, n) for n in names], axis=-1)
    corrected = kurtosis_corrected(spec) if kurtosis is None else bool(kurtosis)
    check = cross_check(moments, names, kinds, cov_sigma, level=level,
                        kurtosis_corrected=corrected)
    return McResult(spec, study, times, names, kinds, units, batches, moments, cov, check,
                    level, corrected)


def summary(result: McResult) -> dict:
    """What ``summary.json`` holds (report units)."""
    from covins.units import from_si

    spec, study = result.spec, result.study
    items = list(zip(result.check.items(), result.units))
    phases = vibration_phases(spec)
    out = {
        "study": study.name, "runs": result.moments.count, "seed": spec.seed,
        "step_s": spec.step, "output_step_s": spec.output_step, "truth": spec.truth,
        "batches": {"total": spec.batches, "size": spec.batch_size,
                    "resumed": result.resumed, "computed": spec.batches - result.resumed},
        "intervals": {"level": result.level,
                      "sigma": "kurtosis-corrected" if result.kurtosis_corrected
                      else "chi-square", "mean": "student-t"},
        "outputs": {nm: {"mean": from_si(c["mean"], u), "std": from_si(c["std"], u),
                         "std_ci": [from_si(v, u) for v in c["std_ci"]]}
                    for (nm, c), u in items},
        "compare": {nm: {"ratio": c["ratio"], "ratio_ci": c["ratio_ci"], "pass": c["pass"]}
                    for nm, c in result.check.items()},
        "units": dict(zip(result.names, result.units)),
    }
    if phases != "none":
        out["vibration"] = {"method": spec.vibration, "phases": phases}
        if spec.vibration != "equivalent":
            out["vibration"]["rate_hz"] = spec.rate
    return out


def write_results(result: McResult, folder) -> dict:
    """Write ``mc_stats.csv``, ``compare.csv`` and ``summary.json``; return the summary."""
    from covins.units import from_si

    folder = Path(folder)
    for name in ("mc_stats.csv", "compare.csv", "summary.json"):   # of a killed run
        for stale in folder.glob(f".{name}.*.tmp"):
            stale.unlink(missing_ok=True)
    m = result.moments
    n = m.count
    rms = np.sqrt((m.m2 + n * m.mean**2) / n)
    std = np.where(np.array(result.kinds) == "radial", rms, m.std)
    units = result.units
    header = ["time_s"] + [f"{nm}_{w}" for nm in result.names for w in ("mean", "std")]
    rows = [[f"{t:.3f}"] + [f"{from_si(v, u):.10g}" for o, u in enumerate(units)
                            for v in (m.mean[k, o], std[k, o])]
            for k, t in enumerate(result.times)]
    atomic_write(folder / "mc_stats.csv", _csv(header, rows))
    atomic_write(folder / "compare.csv", _csv(
        ["output", "unit", "mc_std", "std_ci_lo", "std_ci_hi", "cov_sigma", "ratio",
         "ratio_ci_lo", "ratio_ci_hi", "mean", "pass"],
        [[nm, u, f"{from_si(c['std'], u):.10g}", f"{from_si(c['std_ci'][0], u):.10g}",
          f"{from_si(c['std_ci'][1], u):.10g}", f"{from_si(c['cov_sigma'], u):.10g}",
          f"{c['ratio']:.6g}", f"{c['ratio_ci'][0]:.6g}", f"{c['ratio_ci'][1]:.6g}",
          f"{from_si(c['mean'], u):.10g}", c["pass"]]
         for (nm, c), u in zip(result.check.items(), units)]))
    info = summary(result)
    atomic_write(folder / "summary.json", json.dumps(info, indent=2) + "\n")
    return info


def _csv(header, rows) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def atomic_write(path, text: str) -> None:
    """Replace ``path`` by ``text`` atomically: hidden temporary file, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
