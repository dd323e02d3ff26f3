"""The seed's core validation: responses of the unaided core to single initial errors.

The seed validated its 9-state core against Widnall and Grundy's plots of the
free-inertial responses to one initial error at a time (its Figs. 10-15):
latitude 1 arcmin, altitude 10 ft, east/north/up velocity 1 ft/s, east/north/up
attitude 1 arcmin. At rest F is constant, so each response is exactly
x(t) = expm(F t) x0, computed here as powers of Phi = expm(F dt) (scipy's
scaled-and-squared Pade exponential; Al-Mohy and Higham 2009).

The built-in study ``pinson-validation`` (covins/data/studies/pinson-validation.toml)
names the cases, the model, the place and the duration; a later issue's
reports draw them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from covins.earth import WGS84
from covins.errors import InputError
from covins.inputfiles import read_toml
from covins.models.alignment import rest_drive
from covins.models.model import ErrorModel
from covins.models.modelfile import load_model
from covins.units import parse_quantity

__all__ = ["ValidationCase", "ValidationRun", "ValidationStudy", "load_validation_study",
           "single_error_responses"]


@dataclass(frozen=True)
class ValidationCase:
    """One initial error: ``state`` (full name) starts at ``value`` (SI)."""

    name: str
    state: str
    value: float
    figure: str = ""


@dataclass(frozen=True)
class ValidationRun:
    """One model and duration of a validation study."""

    name: str
    model: ErrorModel
    duration: float


@dataclass(frozen=True)
class ValidationStudy:
    """Single-error responses of models at rest."""

    name: str
    runs: tuple[ValidationRun, ...]
    latitude: float
    altitude: float
    step: float
    cases: tuple[ValidationCase, ...]
    description: str = ""


def load_validation_study(name: str = "pinson-validation") -> ValidationStudy:
    """Load a single-error validation study (built-in name or path)."""
    data, source = read_toml(name, "studies")
    head = data["study"]
    runs = tuple(ValidationRun(r["name"], load_model(r["model"]),
                               parse_quantity(r["duration"], "time")) for r in data["run"])
    cases = []
    for i, case in enumerate(data["case"]):
        for run in runs:
            if case["state"] not in run.model.layout.names:
                raise InputError(f"no state {case['state']!r} in model {run.model.name!r}",
                                 source=source, where=f"case {i + 1}", key="state")
        unit_kind = {"core.lat": "angle", "core.lon": "angle", "core.alt": "length"}.get(
            case["state"], "speed" if ".vel_" in case["state"] else "angle")
        cases.append(ValidationCase(case["name"], case["state"],
                                    parse_quantity(case["value"], unit_kind),
                                    case.get("figure", "")))
    return ValidationStudy(name=head["name"], runs=runs,
                           latitude=parse_quantity(head["latitude"], "angle"),
                           altitude=parse_quantity(head.get("altitude", "0 ft"), "length"),
                           step=parse_quantity(head["step"], "time"),
                           cases=tuple(cases), description=head.get("description", ""))


def single_error_responses(study: ValidationStudy, run: ValidationRun
                           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times (s) and, per case, the state history x(t) = expm(F t) x0, shape (K, n).

    The specific force at rest is WGS-84 normal gravity at the study's place,
    as a trajectory at rest would give it.
    """
    model = run.model
    drive = rest_drive(model, WGS84, study.latitude, study.altitude, [0.0])
    F = model.evaluate(drive).dense()[0]
    steps = int(round(run.duration / study.step))
    phi = expm(F * study.step)
    times = np.arange(steps + 1) * study.step
    x0 = np.zeros((F.shape[0], len(study.cases)))
    for k, case in enumerate(study.cases):
        x0[model.layout.index(case.state), k] = case.value
    out = np.empty((steps + 1,) + x0.shape)
    out[0] = x0
    for i in range(steps):
        out[i + 1] = phi @ out[i]
    return times, {case.name: out[:, :, k] for k, case in enumerate(study.cases)}


def write_responses(study: ValidationStudy, folder) -> list:
    """Write ``responses_<run>.csv`` per run: time and every state of every case,
    in report units (columns ``<case> | <state> [unit]``)."""
    from pathlib import Path

    from covins.units import from_si

    files = []
    for run in study.runs:
        times, responses = single_error_responses(study, run)
        names, columns = ["time_s"], [times]
        for case in study.cases:
            for k, state in enumerate(run.model.layout.states):
                names.append(f"{case.name} | {state.name} [{state.unit}]")
                columns.append(from_si(responses[case.name][:, k], state.unit))
        path = Path(folder) / f"responses_{run.name.replace(' ', '_')}.csv"
        np.savetxt(path, np.column_stack(columns), delimiter=",", header=",".join(names),
                   comments="", fmt="%.10g")
        files.append(path)
    return files
