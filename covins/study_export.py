"""Files of a study run: sigma.csv, budget.csv, budget_groups.csv, summary.json."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from covins.study import StudyResult

__all__ = ["write_study", "summary"]


def summary(run: StudyResult) -> dict:
    """The JSON summary: final sigmas, the budget at the budget time, timing."""
    result = run.result
    return {
        "study": run.study.name,
        "model": run.study.model.name,
        "mission": run.study.flight.mission.name,
        "final_time_s": float(result.time[-1]),
        "units": run.units,
        "outputs": run.final,
        "budget_time_s": run.budget_time,
        "budget_total": run.at_budget_time,
        "budget": run.budget,
        "group_budget": run.group_budget,
        "groups": run.groups,
        "elasticity": run.elasticity,
        "what_if": run.what_if,
        "allocation": run.allocation,
        "vibration_drift_dph": _vibration_drift(run.study.model),
        "vibration_random_walk_dprh": _vibration_random_walk(run.study.model),
        "elapsed_s": float(result.elapsed_s),
        "internal_steps": int(result.steps),
    }


def _vibration_drift(model) -> dict:
    from covins.vibration.rectification import drift_deg_per_hour

    return {k: float(v) for k, v in drift_deg_per_hour(model).items()}


def _vibration_random_walk(model) -> dict:
    """Random (PSD) vibration: the white drift per gyro as a random walk, deg/sqrt(hr)."""
    from covins.vibration.random_vibration import random_walk_deg_per_root_hour

    return {k: float(v) for k, v in random_walk_deg_per_root_hour(model).items()}


def write_study(run: StudyResult, folder: Path) -> list[Path]:
    """Write the run's files into ``folder`` (a staging folder of the caller)."""
    folder = Path(folder)
    names = list(run.sigma)
    table = np.column_stack([run.result.time] + [run.sigma[n] for n in names])
    np.savetxt(folder / "sigma.csv", table, delimiter=",", header=",".join(["time_s"] + names),
               comments="", fmt=["%.3f"] + ["%.10g"] * len(names))
    total = run.at_budget_time        # the budget rows add up to the sigma at the budget time
    with open(folder / "budget.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["source", "group"] + names)
        for source, values in run.budget.items():
            writer.writerow([source, run.groups[source]] + [f"{values[n]:.10g}" for n in names])
        writer.writerow(["total", ""] + [f"{total[n]:.10g}" for n in names])
    with open(folder / "budget_groups.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["group"] + names)
        for group, values in run.group_budget.items():
            writer.writerow([group] + [f"{values[n]:.10g}" for n in names])
        writer.writerow(["total"] + [f"{total[n]:.10g}" for n in names])
    with open(folder / "sensitivity.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["source", "group"] + [f"elasticity {n}" for n in names]
                        + [f"{n} x{k}" for k in ("0.5", "2") for n in names])
        for source, values in run.elasticity.items():
            writer.writerow([source, run.groups[source]] + [f"{values[n]:.6g}" for n in names]
                            + [f"{run.what_if[source][k][n]:.10g}" for k in ("x0.5", "x2")
                               for n in names])
    files = ["sigma.csv", "budget.csv", "budget_groups.csv", "sensitivity.csv", "summary.json"]
    if run.allocation is not None:
        with open(folder / "allocation.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["source", "group", "sigma_factor"])
            for source, factor in run.allocation["scale"].items():
                writer.writerow([source, run.groups[source], f"{factor:.6g}"])
        files.append("allocation.csv")
    (folder / "summary.json").write_text(json.dumps(summary(run), indent=2) + "\n")
    return [folder / n for n in files]
