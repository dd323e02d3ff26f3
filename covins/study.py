"""Studies: a model, a mission, the sources on, and what to report.

A study file (TOML) or a built-in study (``c130a-total``)::

    [study]
    name = "c130a-total"
    model = "sign3"                 # built-in name or path
    mission = "c130a"               # built-in name or path
    outputs = ["cep_nm", "alt_ft"]  # see covins.covariance.outputs
    step = "1 s"                    # output grid (plus segment ends)
    at = ["3600 s"]                 # extra output times
    budget_at = "end"               # "end" or a time

    [sources]                       # scale or switch off sources by name
    scale = { "gyro drift" = 0.5 }
    off = ["gravity"]

    [mission]
    alignment = "ground"            # or "none": overrides the model's alignment mode
    alignment_heading = "315 deg"   # overrides the model's alignment heading

    [vibration]
    model = "none"
    method = "exact"                # or "integrated-effect" (the seed's; then also
    injection_interval = "2 s"      #   these two, see covins.vibration.integrated_effect)
    seed_factor = true              # its code's 1/2 (false: Eq. 34 as printed)

    [propagation]
    max_step = "5 s"
    max_angle = "0.05 rad"

Every key can be overridden from the command line with ``--set KEY=VALUE``
(``--set mission.alignment_heading="315 deg"``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.inputfiles import read_quantity, read_toml
from covins.models import Alignment, ErrorModel, load_model
from covins.profile import Flight, fly, load_mission
from covins.units import UnitError, parse_quantity

__all__ = ["Study", "load_study", "study_from_dict", "apply_overrides", "output_times"]

_KEYS = {
    "study": {"name", "description", "model", "mission", "outputs", "step", "at", "budget_at"},
    "sources": {"scale", "off", "only"},
    "mission": {"alignment_heading", "alignment"},
    "vibration": {"model", "phases", "phase_step", "phase_interval", "phase_seed", "method",
                  "injection_interval", "seed_factor", "oscillatory"},
    "propagation": {"max_step", "max_angle"},
    "requirement": None,
    "allocation": {"objective", "fixed", "bounds", "weights", "costs"},
}
_REQUIREMENT_KEYS = {"output", "max", "at"}


@dataclass(frozen=True)
class Study:
    """A resolved study: the model with its sources set, the flight, the outputs."""

    name: str
    description: str
    model: ErrorModel
    flight: Flight
    outputs: tuple[str, ...]
    times: np.ndarray
    budget_at: float
    max_step: float
    max_angle: float
    source: str
    requirements: tuple = ()
    allocation: dict = dataclasses.field(default_factory=dict)
    vibration_env: str = "none"
    vibration_wander: tuple[float, float] = (0.0, 0.0)   # phase step (rad), interval (s)


def apply_overrides(data: dict, overrides: list[str], source: str) -> dict:
    """Apply ``KEY=VALUE`` overrides (dotted keys; VALUE read as TOML, else a string)."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}", source=source)
        key, text = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        table = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise InputError(f"--set {key}: {part!r} is not a table", source=source)
        table[parts[-1]] = value
    return data


def load_study(name_or_path, overrides: list[str] = ()) -> Study:
    """Load a built-in study or a study file, with command-line overrides."""
    data, source = read_toml(name_or_path, "studies")
    return study_from_dict(apply_overrides(data, list(overrides), source), source)


def output_times(flight: Flight, step: float, extra=()) -> np.ndarray:
    """The output grid: every ``step`` s, the segment ends, extra times, the end."""
    times = np.arange(0.0, flight.duration, step)
    times = np.concatenate([times, flight.segment_ends, np.asarray(extra, dtype=float),
                            [flight.duration]])
    times = np.unique(np.round(times, 9))
    return times[(times >= 0) & (times <= flight.duration)]


def study_from_dict(data: dict, source: str = "<study>") -> Study:
    """Resolve a parsed study: load model and mission, apply sources, check outputs."""
    from covins.covariance.outputs import output_names

    for table, value in data.items():
        if table not in _KEYS:
            raise InputError(f"unknown table; expected {', '.join(_KEYS)}", source=source,
                             key=table)
        allowed = _KEYS[table]
        if allowed is not None:
            if not isinstance(value, dict):
                raise InputError("expected a table", source=source, key=table)
            for key in value:
                if key not in allowed:
                    raise InputError(f"unknown key; expected one of {', '.join(sorted(allowed))}",
                                     source=source, where=f"[{table}]", key=key)
    head = data.get("study", {})
    where = "[study]"
    for key in ("model", "mission"):
        if key not in head:
            raise InputError("missing", source=source, where=where, key=key)
    try:
        model = load_model(head["model"])
    except InputError as exc:
        raise InputError(f"cannot load model: {exc}", source=source, where=where,
                         key="model") from None
    try:
        flight = fly(load_mission(head["mission"]))
    except InputError as exc:
        raise InputError(f"cannot load mission: {exc}", source=source, where=where,
                         key="mission") from None

    mode = data.get("mission", {}).get("alignment")
    if mode is not None:
        try:
            model = dataclasses.replace(model, alignment=Alignment(str(mode),
                                                                   model.alignment.heading))
        except InputError as exc:
            raise InputError(exc.detail, source=source, where="[mission]",
                             key="alignment") from None
    heading = data.get("mission", {}).get("alignment_heading")
    if heading is not None:
        if heading not in ("mission", "uniform"):
            heading = read_quantity(data["mission"], "alignment_heading", "angle", source,
                                "[mission]")
        model = dataclasses.replace(model, alignment=Alignment(model.alignment.mode, heading))

    sources = data.get("sources", {})
    scale = dict(sources.get("scale", {}))
    for name in sources.get("off", []):
        scale[name] = 0.0
    try:
        if "only" in sources:
            model = model.only(list(sources["only"]))
        model = model.scaled({k: float(v) for k, v in scale.items()})
    except InputError as exc:
        raise InputError(exc.detail, source=source, where="[sources]", key=exc.key) from None
    except (TypeError, ValueError):
        raise InputError("scale factors must be numbers", source=source, where="[sources]",
                         key="scale") from None
    # after the sources: the vibration drift scales with the g^2 sensitivities
    model = _vibration(model, data.get("vibration", {}), source)

    known = output_names(model)
    outputs = head.get("outputs", ["north_nm", "east_nm", "radial_nm", "cep_nm",
                                   "cep_rate_nmph", "alt_ft", "vel_e_fps", "vel_n_fps",
                                   "vel_u_fps", "tilt_e_arcsec", "tilt_n_arcsec",
                                   "azimuth_arcmin"])
    for name in outputs:
        if name not in known:
            raise InputError(f"unknown output {name!r}; expected one of {', '.join(known[:15])}, "
                             "or state:<state name>", source=source, where=where,
                             key="outputs")
    step = read_quantity(head, "step", "time", source, where, 1.0)
    if not step > 0:
        raise InputError("step must be positive", source=source, where=where, key="step")
    extra = []
    for k, text in enumerate(head.get("at", [])):
        try:
            extra.append(parse_quantity(text, "time"))
        except UnitError as exc:
            raise InputError(str(exc), source=source, where=where, key=f"at[{k}]") from None
    if any(b <= a for a, b in zip(extra, extra[1:])):
        raise InputError("output times in 'at' must be increasing", source=source,
                         where=where, key="at")
    if any(t < 0 or t > flight.duration for t in extra):
        raise InputError(f"output times must lie in [0, {flight.duration:g}] s", source=source,
                         where=where, key="at")
    times = output_times(flight, step, extra)
    budget_at = head.get("budget_at", "end")
    budget_at = flight.duration if budget_at == "end" else read_quantity(
        head, "budget_at", "time", source, where)
    prop = data.get("propagation", {})
    max_step = read_quantity(prop, "max_step", "time", source, "[propagation]", 5.0)
    max_angle = read_quantity(prop, "max_angle", "angle", source, "[propagation]", 0.05)
    if not (max_step > 0 and 0 < max_angle <= math.pi):
        raise InputError("max_step and max_angle must be positive", source=source,
                         where="[propagation]", key="max_step")
    requirements = _requirements(data.get("requirement", []), model, flight, source)
    times = np.unique(np.concatenate([times, [t for _, _, t in requirements]]))
    allocation = dict(data.get("allocation", {}))
    return Study(name=str(head.get("name", source)), description=str(head.get("description", "")),
                 model=model, flight=flight, outputs=tuple(outputs), times=times,
                 budget_at=float(budget_at), max_step=max_step, max_angle=max_angle,
                 source=source, requirements=tuple(requirements), allocation=allocation,
                 vibration_env=str(data.get("vibration", {}).get("model", "none")),
                 vibration_wander=_wander(data.get("vibration", {}), source))


def _wander(table: dict, source: str) -> tuple[float, float]:
    """(phase step, interval) of diffusing phases, else (0, 0)."""
    if table.get("phases", "uniform") != "diffusing":
        return 0.0, 0.0
    return (read_quantity(table, "phase_step", "angle", source, "[vibration]", math.radians(1.0)),
            read_quantity(table, "phase_interval", "time", source, "[vibration]", 0.02))


def _integrated_effect(model, table: dict, source: str):
    """``method = "integrated-effect"``: the seed's injections every ``injection_interval``
    as their equivalent drift (covins.vibration.integrated_effect); with diffusing
    phases every phase steps by ``phase_step`` once per injection, as in its code."""
    from covins.vibration import ToneEnvironment, load_environment
    from covins.vibration.integrated_effect import with_integrated_effect

    where = "[vibration]"
    if table["method"] != "integrated-effect":
        raise InputError(f'expected "exact" or "integrated-effect", got {table["method"]!r}',
                         source=source, where=where, key="method")
    try:
        env = load_environment(table["model"])
    except InputError as exc:
        raise InputError(f"cannot load vibration environment: {exc}", source=source,
                         where=where, key="model") from None
    if not isinstance(env, ToneEnvironment):
        raise InputError("the integrated-effect method needs a tone environment", source=source,
                         where=where, key="model")
    interval = read_quantity(table, "injection_interval", "time", source, where, 2.0)
    seed_factor = table.get("seed_factor", True)
    if not isinstance(seed_factor, bool):
        raise InputError(f"expected true or false, got {seed_factor!r}", source=source,
                         where=where, key="seed_factor")
    phases = table.get("phases", "uniform")
    step = 0.0
    if phases == "diffusing":
        step = read_quantity(table, "phase_step", "angle", source, where, math.radians(1.0))
    if phases == "fixed" and env.phase is None:
        rng = np.random.default_rng(np.random.SeedSequence(int(table.get("phase_seed", 0))))
        env = dataclasses.replace(env, phase=rng.uniform(0, 2 * math.pi, env.amplitude.shape))
    try:
        return with_integrated_effect(model, env, interval, phases, step, seed_factor)
    except InputError as exc:
        raise InputError(exc.detail, source=source, where=where,
                         key=exc.key or "phases") from None


def _vibration(model, table: dict, source: str):
    """Add the study's vibration environment to the model (covins.vibration)."""
    name = table.get("model", "none")
    if name == "none":
        return model
    if table.get("method", "exact") != "exact":
        return _integrated_effect(model, table, source)
    from covins.vibration import load_environment, phase_difference_rate, with_vibration
    from covins.vibration.environment import PsdEnvironment
    from covins.vibration.random_vibration import with_random_vibration

    where = "[vibration]"
    try:
        env = load_environment(name)
    except InputError as exc:
        raise InputError(f"cannot load vibration environment: {exc}", source=source,
                         where=where, key="model") from None
    phases = table.get("phases", "uniform")
    rate = None
    if phases == "diffusing":
        step = read_quantity(table, "phase_step", "angle", source, where, math.radians(1.0))
        interval = read_quantity(table, "phase_interval", "time", source, where, 0.02)
        rate = phase_difference_rate(step, interval)
    random_part = None          # a PSD environment: its tones, then its random part
    if isinstance(env, PsdEnvironment):
        random_part, env = env, env.tones
    if env is not None and phases == "fixed" and env.phase is None:
        seed = table.get("phase_seed", 0)
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        env = dataclasses.replace(env, phase=rng.uniform(0, 2 * math.pi, env.amplitude.shape))
    oscillatory = table.get("oscillatory", True)
    if not isinstance(oscillatory, bool):
        raise InputError("expected true or false (carry the oscillatory terms with random "
                         "phases)", source=source, where=where, key="oscillatory")
    try:
        if env is not None:
            model = with_vibration(model, env, phases, rate, oscillatory=oscillatory)
        if random_part is not None:
            model = with_random_vibration(model, dataclasses.replace(random_part, tones=env),
                                          phases)
        return model
    except InputError as exc:
        raise InputError(exc.detail, source=source, where=where, key="phases") from None


def _requirements(tables, model, flight, source) -> list[tuple[str, float, float]]:
    """[[requirement]] tables -> (output, limit SI, time) triples."""
    from covins.covariance.outputs import resolve
    from covins.units import kind_of

    out = []
    if not isinstance(tables, list):
        raise InputError("expected [[requirement]] tables", source=source, key="requirement")
    for i, req in enumerate(tables):
        where = f"requirement {i + 1}"
        if not isinstance(req, dict):
            raise InputError("expected a table", source=source, where=where)
        for key in req:
            if key not in _REQUIREMENT_KEYS:
                raise InputError(f"unknown key; expected one of {', '.join(sorted(_REQUIREMENT_KEYS))}",
                                 source=source, where=where, key=key)
        name = req.get("output")
        try:
            output = resolve(str(name), model)
        except KeyError:
            raise InputError(f"unknown output {name!r}", source=source, where=where,
                             key="output") from None
        try:  # a Kind compares dimensions, so the report unit itself can stand as reference
            limit = parse_quantity(req.get("max"), kind_of(output.unit, f"a limit in {output.unit}"))
        except UnitError as exc:
            raise InputError(str(exc), source=source, where=where, key="max") from None
        if not limit > 0:
            raise InputError("a requirement must be positive", source=source, where=where,
                             key="max")
        at = req.get("at", "end")
        t = flight.duration if at == "end" else read_quantity(req, "at", "time", source, where)
        if not 0 < t <= flight.duration:
            raise InputError(f"requirement time must lie in (0, {flight.duration:g}] s",
                             source=source, where=where, key="at")
        out.append((output.name, limit, float(t)))
    return out


@dataclass(frozen=True)
class StudyResult:
    """What a study run produced, in report units (see ``units``).

    Attributes
    ----------
    study : Study
    result : covins.covariance.propagate.CovarianceResult
    sigma : dict
        Output name -> 1-sigma (or CEP, CEP rate) at every output time.
    units : dict
        Output name -> report unit.
    budget : dict
        Source name -> output name -> 1-sigma contribution at ``budget_time``.
    group_budget : dict
        Group -> output name -> the same for the group's sources together.
    budget_time : float
    groups : dict
        Source name -> budget group.
    elasticity : dict
        Source name -> output name -> d ln(output) / d ln(sigma of the source).
    what_if : dict
        Source name -> "x0.5" / "x2" -> output name -> value (report units).
    allocation : dict or None
        With requirements: source name -> allowed factor on its sigma, and the
        outputs it gives.
    """

    study: Study
    result: object
    sigma: dict
    units: dict
    budget: dict
    group_budget: dict
    budget_time: float
    groups: dict
    elasticity: dict = dataclasses.field(default_factory=dict)
    what_if: dict = dataclasses.field(default_factory=dict)
    allocation: dict | None = None

    @property
    def final(self) -> dict:
        return {name: float(values[-1]) for name, values in self.sigma.items()}

    @property
    def at_budget_time(self) -> dict:
        """Output name -> total 1-sigma at ``budget_time`` (what the budget adds up to)."""
        at = int(np.argmin(np.abs(self.result.time - self.budget_time)))
        return {name: float(values[at]) for name, values in self.sigma.items()}


def run_study(study: Study, progress=None) -> StudyResult:
    """Propagate the study's covariance with its budget; tabulate in report units."""
    from covins.covariance.outputs import core_rows, output_budget, output_sigma, resolve
    from covins.covariance.propagate import propagate
    from covins.units import from_si

    result = propagate(study.model, study.flight, study.times, max_step=study.max_step,
                       max_angle=study.max_angle, budget=True, progress=progress,
                       judge_rows=core_rows(study.outputs, study.model))
    at = int(np.argmin(np.abs(result.time - study.budget_at)))
    groups = {s.name: s.group for s in result.sources}
    group_names = list(dict.fromkeys(groups.values()))
    membership = np.array([[s.group == g for s in result.sources] for g in group_names])
    sigma, units, budget, group_budget = {}, {}, {}, {}

    def report(values, unit):
        return from_si(values, unit) if unit else values

    for name in study.outputs:
        unit = resolve(name, study.model).unit
        units[name] = unit
        sigma[name] = report(output_sigma(result, name), unit)
        for src, value in zip(result.sources, report(output_budget(result, name, at), unit)):
            budget.setdefault(src.name, {})[name] = float(value)
        for group, value in zip(group_names, report(
                output_budget(result, name, at, membership), unit)):
            group_budget.setdefault(group, {})[name] = float(value)
    from covins.covariance.sensitivity import Requirement, allocate, elasticities, what_if

    names = list(study.outputs)
    elastic = elasticities(result, names, at)
    factors = (0.5, 2.0)
    table = what_if(result, names, factors, at)
    elasticity = {src.name: {n: float(elastic[j, o]) for o, n in enumerate(names)}
                  for j, src in enumerate(result.sources)}
    whatif = {src.name: {f"x{k:g}": {n: float(report(table[j, f, o], units[n]))
                                      for o, n in enumerate(names)}
                         for f, k in enumerate(factors)}
              for j, src in enumerate(result.sources)}
    allocation = None
    if study.requirements:
        reqs = [Requirement(name, limit, int(np.argmin(np.abs(result.time - t))))
                for name, limit, t in study.requirements]
        opts = study.allocation
        objective = opts.get("objective", "largest sigmas")
        costs = None
        if objective == "least cost":
            costs = [float(opts.get("costs", {}).get(s.name, opts.get("costs", {}).get(
                s.group, 1.0))) for s in result.sources]
        weights = [float(opts.get("weights", {}).get(s.name, opts.get("weights", {}).get(
            s.group, 1.0))) for s in result.sources]
        bounds = tuple(float(b) for b in opts.get("bounds", (1e-2, 1e2)))
        try:
            alloc = allocate(result, reqs, weights=weights, costs=costs,
                             fixed=tuple(opts.get("fixed", ())), bounds=bounds)
        except InputError as exc:
            raise InputError(exc.detail, source=study.source, where="[[requirement]]",
                             key="max") from None
        allocation = {
            "objective": alloc.objective,
            "conservative_cep": alloc.conservative,
            "scale": {s.name: float(f) for s, f in zip(result.sources, alloc.scale)},
            "outputs": {n: float(report(v, resolve(n, study.model).unit))
                        for n, v in alloc.outputs.items()},
        }
    return StudyResult(study, result, sigma, units, budget, group_budget,
                       float(result.time[at]), groups, elasticity, whatif, allocation)
