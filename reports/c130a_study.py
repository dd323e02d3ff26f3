"""The seed's chapter IV rebuilt as one report: ``covins study c130a``.

This module assembles; the numbers come from :mod:`covins` (covariance
studies, the validation responses, the integrated-effect method) and
:mod:`covins.montecarlo` (the Monte Carlo runs). :func:`run_c130a_study`
computes everything into a :class:`C130aStudy`; :func:`study_summary` turns it
into the ``summary.json`` dictionary and :func:`study_sections` into report
sections, both reading the same result objects; :func:`write_c130a_study`
writes ``report.md``, ``report.html``, ``figures/`` and ``summary.json`` into
a staging folder that then replaces the destination whole, so an error or an
interruption at any point leaves the previous report as it was.

The parts, each naming the seed figure or table it rebuilds:

1. core validation: responses of the unaided core to single initial errors
   (the seed's Figs. 10-15; study ``pinson-validation``);
2. vibration only, 15 minutes at rest (Table 11): the exact covariance for
   each phase model, the sinusoidal-series Monte Carlo, the integrated-effect
   method, and the seed's own figures;
3. the whole flight (Figs. 26-37): every navigation error with all sources
   (``c130a-total``) against vibration alone (``c130a-vibration``), and their
   ratio in orders of magnitude;
4. the error budget at the end of the cruise leg and at the end of the
   flight, with the sensitivity table;
5. a Monte Carlo cross-check of the total.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from covins.errors import InputError
from covins.outputs import swap_directory

__all__ = ["Sizing", "C130aStudy", "StudyProgress", "run_c130a_study", "study_sections",
           "study_summary", "write_c130a_study", "check_destination", "recover",
           "SEED_TABLE_11"]

#: What a study folder holds; an existing folder with anything else is not replaced.
REPORT_FILES = frozenset({"report.md", "report.html", "figures", "summary.json"})

#: The seed's Table 11: RSS position error after 15 minutes at rest, ft.
SEED_TABLE_11 = {
    "Fontana 1972, scaled to the C-130A levels": 0.2286,
    "sinusoidal series (20 runs)": 0.0996,
    "integrated effect (20 runs)": 0.0350,
}
#: Outputs shown for the whole flight, all sources against vibration alone.
FLIGHT_OUTPUTS = ("north_ft", "east_ft", "radial_ft", "alt_ft", "vel_e_fps", "vel_n_fps",
                  "vel_u_fps", "tilt_e_arcsec", "tilt_n_arcsec", "azimuth_arcmin")
#: Outputs of the error budget of the whole flight (c130a-total's, the ones a budget
#: is read for; every navigation error is in the whole-flight comparison).
BUDGET_OUTPUTS = ("cep_nm", "cep_rate_nmph", "radial_nm", "alt_ft", "vel_e_fps", "vel_n_fps",
                  "azimuth_arcmin")
PHASE_MODELS = ("fixed", "uniform", "diffusing")
#: Which states the seed plotted after each single initial error (its Figs. 10-15;
#: the figure numbers are the validation study's ``figure`` keys).
_VALIDATION_PLOTS = {
    "core.lat": ("core.tilt_n", "core.lat"),
    "core.tilt_n": ("core.lon", "core.tilt_e"),
    "core.tilt_u": ("core.lon", "core.tilt_e"),
    "core.vel_e": ("core.lat", "core.vel_e"),
}
STAGES = ("core validation", "vibration 15 min: exact covariance",
          "vibration 15 min: sinusoidal-series Monte Carlo", "vibration 15 min: integrated effect",
          "whole flight: all sources", "whole flight: vibration alone",
          "whole flight: Monte Carlo", "report")


@dataclass(frozen=True)
class Sizing:
    """How much the study computes.

    ``runs`` is the number of runs of each Monte Carlo (the whole flight and
    the 15-minute sinusoidal series); the default keeps ``covins study c130a``
    near a minute on two cores. ``quick`` (for the test suite) flies a
    shortened C-130A mission (the cruise cut to 10 minutes, the low-level
    route left out); the 15-minute runs stay as they are.
    """

    runs: int = 100
    seed: int = 0
    executor: str = "local"
    quick: bool = False
    flight_step: float = 2.0           # Monte Carlo integration step of the whole flight, s
    flight_output_step: float = 300.0  # its statistics every this many seconds
    flight_report_step: float = 10.0   # covariance output grid of the whole flight, s

    def __post_init__(self) -> None:
        if self.runs < 2:
            raise InputError(f"--runs must be at least 2 (got {self.runs})", key="runs")
        if self.seed < 0:
            raise InputError(f"--seed must be >= 0 (got {self.seed})", key="seed")


@dataclass
class StudyProgress:
    """Progress on a stream (stderr): the stage, then a bar in tenths."""

    stream: object = None
    stage_index: int = 0
    started: float = field(default_factory=time.perf_counter)
    _tenth: int = -1

    def stage(self, name: str) -> None:
        self.stage_index += 1
        self._tenth = -1
        self._print(f"[{self.stage_index}/{len(STAGES)}] {name} "
                    f"({time.perf_counter() - self.started:5.1f} s)")

    def __call__(self, done: int, total: int, *_) -> None:
        tenth = int(10 * done / max(total, 1))
        if tenth != self._tenth:
            self._tenth = tenth
            bar = "#" * tenth + "." * (10 - tenth)
            self._print(f"      [{bar}] {100 * done / max(total, 1):3.0f} % ({done}/{total})")

    def _print(self, text: str) -> None:
        print(text, file=self.stream or sys.stderr, flush=True)


@dataclass(frozen=True)
class C130aStudy:
    """Everything the report shows, as result objects."""

    sizing: Sizing
    validation: object                          # ValidationStudy
    responses: dict                             # run name -> (times, {case: (K, n)})
    vibration: dict                             # phase model -> StudyResult (15 min)
    series: object                              # McResult: sinusoidal-series Monte Carlo
    integrated: dict                            # method -> RSS position error, ft
    total: object                               # StudyResult, c130a-total
    vibration_flight: object                    # StudyResult, c130a-vibration
    flight_mc: object                           # McResult: the whole flight's Monte Carlo
    cruise_end: float
    elapsed_s: dict


# --- computing ---------------------------------------------------------------------

def run_c130a_study(sizing: Sizing = Sizing(), progress: StudyProgress | None = None
                    ) -> C130aStudy:
    """Compute every part of the study (nothing is written)."""
    from covins.models.validation import load_validation_study, single_error_responses
    from covins.study import load_study, run_study

    progress = progress or StudyProgress()
    elapsed = {}
    with tempfile.TemporaryDirectory(prefix="covins-c130a-") as scratch:
        scratch = Path(scratch)
        flight_set = _mission_overrides(sizing, scratch)

        def timed(name, fn):
            progress.stage(name)
            start = time.perf_counter()
            value = fn()
            elapsed[name] = time.perf_counter() - start
            return value

        def validation():
            study = load_validation_study("pinson-validation")
            return study, {run.name: single_error_responses(study, run) for run in study.runs}

        validation_study, responses = timed(STAGES[0], validation)

        def exact():
            runs = {}
            for k, phases in enumerate(PHASE_MODELS):
                runs[phases] = run_study(load_study("vibration-15min", [
                    f'vibration.phases="{phases}"']))
                progress(k + 1, len(PHASE_MODELS))
            return runs

        vibration = timed(STAGES[1], exact)
        series = timed(STAGES[2], lambda: _monte_carlo(
            "vibration-15min", [], sizing, scratch / "series", progress, series=True,
            step=1.0, output_step=60.0))
        integrated = timed(STAGES[3], _integrated_effect)
        outputs = list(dict.fromkeys(BUDGET_OUTPUTS + FLIGHT_OUTPUTS))
        # the whole flight reported every 10 s (and at every segment end): plots need no
        # more, and the exact CEP of each output time is the dearest output to evaluate
        grid = [f'study.step="{sizing.flight_report_step:g} s"']
        total_set = flight_set + grid + [f"study.outputs={json.dumps(outputs)}"]
        total = timed(STAGES[4], lambda: run_study(load_study("c130a-total", total_set),
                                                   progress=progress))
        vib_flight = timed(STAGES[5], lambda: run_study(
            load_study("c130a-vibration", flight_set + grid), progress=progress))
        flight_mc = timed(STAGES[6], lambda: _monte_carlo(
            "c130a-total", flight_set, sizing, scratch / "flight", progress, series=False,
            step=sizing.flight_step, output_step=sizing.flight_output_step))
    return C130aStudy(sizing, validation_study, responses, vibration, series, integrated, total,
                      vib_flight, flight_mc, _cruise_end(total.study.flight), elapsed)


def _mission_overrides(sizing: Sizing, scratch: Path) -> list[str]:
    """Study overrides choosing the whole flight's mission (shortened with ``quick``)."""
    if not sizing.quick:
        return []
    from covins.inputfiles import read_toml

    data, _ = read_toml("c130a", "missions")
    segments = data["segment"][:10]                     # departure, cruise, descent
    segments[5] = dict(segments[5], duration="600 s")   # the cruise leg, shortened
    flight = scratch / "c130a-quick.toml"
    flight.write_text(_mission_toml(dict(data, segment=segments)))
    return [f'study.mission="{flight}"']


def _mission_toml(data: dict) -> str:
    """A mission dictionary as TOML (tables of strings and integers)."""
    def value(v):
        return json.dumps(v) if isinstance(v, str) else str(v)

    lines = []
    for table in ("mission", "start"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in data.get(table, {}).items()]
    for seg in data["segment"]:
        lines.append("[[segment]]")
        lines += [f"{k} = {value(v)}" for k, v in seg.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)   # it must read back
    return text


def _cruise_end(flight) -> float:
    """End of the cruise leg: the longest segment labelled cruise, else the longest one."""
    segments = flight.mission.segments
    labelled = [k for k, s in enumerate(segments) if "cruise" in s.label.lower()]
    candidates = labelled or range(len(segments))
    k = max(candidates, key=lambda j: segments[j].duration)
    return float(flight.segment_ends[k])


def _integrated_effect() -> dict:
    """The rows of covins.vibration.integrated_effect.seed_method_comparison that this
    report does not compute itself: the seed's integrated-effect method rebuilt (its
    variants) and Fontana's geometry (all axes coherent and in phase); ft."""
    from covins.vibration.integrated_effect import seed_method_comparison

    return {str(k): float(v) for k, v in seed_method_comparison().items()
            if str(k).startswith("integrated effect") or "coherent" in str(k)}


def _monte_carlo(name: str, overrides: list[str], sizing: Sizing, folder: Path, progress,
                 *, series: bool, step: float, output_step: float):
    """A study's Monte Carlo (checkpoints in ``folder``) against its covariance, as
    ``covins mc`` runs it (``--vibration series`` for the sinusoidal series)."""
    from covins.montecarlo.check import check_study
    from covins.montecarlo.runner import McSpec

    # the whole flight costs most per batch (the model along the trajectory), the series
    # per run (1 kHz): few large batches for the one, ten for the other's progress
    batch = max(1, -(-sizing.runs // (10 if series else 4)))
    spec = McSpec(name, tuple(overrides), sizing.runs, sizing.seed, step, output_step, batch,
                  "linear", "series" if series else "equivalent")
    return check_study(spec, folder, sizing.executor, False, progress, level=MC_LEVEL,
                       kurtosis=True)


#: Confidence level of each output's Monte Carlo intervals. The tables test about
#: ten correlated outputs twice (sigma and mean): at 99.9 % each, the table as a
#: whole fails by chance about 2 % of the time (at 95 % each it would be ~60 %).
#: The sigma intervals are kurtosis-corrected: the series errors with random
#: phases and the flight's with a uniformly random alignment heading are
#: mixtures of Gaussians, with heavier tails than the chi-square interval assumes.
MC_LEVEL = 0.999


# --- the numbers (summary.json) ------------------------------------------------------

def _to(value, unit):
    from covins.units import from_si

    return float(from_si(value, unit))


def _log_ratio(a: float, b: float) -> float | None:
    return math.log10(a / b) if a > 0 and b > 0 else None


def _vibration_only(run, name: str, at: int = -1) -> float:
    """The ``vibration`` group's 1-sigma share of an output (report units) at ``at``."""
    from covins.covariance.outputs import output_budget

    members = np.array([[s.group == "vibration" for s in run.result.sources]], dtype=float)
    return _to(output_budget(run.result, name, at, members)[0], run.units[name])


def study_summary(study: C130aStudy) -> dict:
    """The numbers of the report, from the result objects (``summary.json``)."""
    from covins.study_export import summary as run_summary

    validation = {}
    for run in study.validation.runs:
        times, responses = study.responses[run.name]
        validation[run.name] = {"model": run.model.name, "duration_s": float(times[-1]),
                                "peak": {case.name: _peaks(run, responses[case.name])
                                         for case in study.validation.cases}}
    rest = study.vibration["uniform"]
    t15 = float(rest.result.time[-1])
    twenty = _twenty_runs(study.series, rest.final["radial_ft"])
    exact = {p: {n: float(v) for n, v in r.final.items()} for p, r in study.vibration.items()}
    series = _mc_numbers(study.series)
    rss = {f"exact covariance, {p} phases": exact[p]["radial_ft"] for p in PHASE_MODELS}
    rss["sinusoidal-series Monte Carlo (covins)"] = series["outputs"]["radial_ft"]["std"]
    for method, value in study.integrated.items():
        rss[method] = value
    total, vib = study.total, study.vibration_flight
    flight = {}
    for name in FLIGHT_OUTPUTS:
        all_sources = total.final[name]
        g2 = vib.final[name]
        alone = _vibration_only(vib, name)
        flight[name] = {"unit": total.units[name], "all_sources": all_sources,
                        "g2_with_vibration": g2, "vibration_alone": alone,
                        "orders_all_vs_g2": _log_ratio(all_sources, g2),
                        "orders_all_vs_vibration": _log_ratio(all_sources, alone)}
    budget = run_summary(total)
    return {
        "report": "c130a-study",
        "sizing": {"runs": study.sizing.runs, "seed": study.sizing.seed,
                   "quick": study.sizing.quick, "executor": study.sizing.executor},
        "elapsed_s": study.elapsed_s,
        "validation": validation,
        "vibration_15min": {
            "time_s": t15,
            "exact": exact,
            "vibration_drift_dph": run_summary(rest)["vibration_drift_dph"],
            "monte_carlo": series,
            "integrated_effect": study.integrated,
            "rss_position_ft": rss,
            "seed_table_11_ft": dict(SEED_TABLE_11),
            "twenty_runs_ft": twenty,
        },
        "whole_flight": {"final_time_s": float(total.result.time[-1]), "outputs": flight},
        "budget": {"cruise_end_s": study.cruise_end,
                   "end_s": float(total.result.time[-1]),
                   "outputs": {n: budget["outputs"][n] for n in BUDGET_OUTPUTS},
                   "at_cruise_end": {n: _at(total, n, study.cruise_end) for n in BUDGET_OUTPUTS},
                   "units": {n: total.units[n] for n in BUDGET_OUTPUTS},
                   "group_budget": budget["group_budget"],
                   "elapsed_s": budget["elapsed_s"]},
        "monte_carlo": _mc_numbers(study.flight_mc),
    }


def _twenty_runs(mc, sigma_ft: float) -> list[float]:
    """95 % range of a 20-run estimate of ``sigma_ft`` (the RSS position error), with
    the kurtosis of the Monte Carlo's radial error at the final time."""
    from covins.montecarlo.statistics import sigma_interval

    o = mc.names.index("radial_ft")
    lo, hi = sigma_interval(sigma_ft, 20, 0.95, float(mc.moments.kurtosis[-1, o]))
    return [float(lo), float(hi)]


def _at(run, name: str, t: float) -> float:
    k = int(np.argmin(np.abs(run.result.time - t)))
    return float(run.sigma[name][k])


def _peaks(run, response: np.ndarray) -> dict:
    """Largest magnitude of every core state of one response, report units."""
    out = {}
    for k, state in enumerate(run.model.layout.states[:9]):
        out[f"{state.name} [{state.unit}]"] = _to(np.max(np.abs(response[:, k])), state.unit)
    return out


def _mc_numbers(mc) -> dict:
    outputs = {}
    for o, (name, unit) in enumerate(zip(mc.names, mc.units)):
        c = mc.check[name]
        outputs[name] = {"unit": unit, "std": _to(c["std"], unit),
                         "std_ci": [_to(v, unit) for v in c["std_ci"]],
                         "cov_sigma": _to(c["cov_sigma"], unit), "mean": _to(c["mean"], unit),
                         "ratio": c["ratio"], "ratio_ci": list(c["ratio_ci"]),
                         "pass": c["pass"], "kurtosis": float(mc.moments.kurtosis[-1, o])}
    return {"study": mc.study.name, "runs": mc.moments.count, "seed": mc.spec.seed,
            "final_time_s": float(mc.times[-1]), "vibration": mc.spec.vibration,
            "kurtosis_corrected": mc.kurtosis_corrected, "outputs": outputs}


# --- the report ------------------------------------------------------------------------

def study_sections(study: C130aStudy, numbers: dict | None = None) -> list:
    """The report's sections; ``numbers`` is :func:`study_summary` of the same study."""
    numbers = numbers or study_summary(study)
    return [_about(study, numbers), _validation_section(study, numbers),
            _vibration_section(study, numbers), _flight_section(study, numbers),
            _budget_section(study, numbers), _mc_section(study, numbers)]


def _about(study: C130aStudy, numbers: dict):
    from covins.reports.document import Table

    s = study.sizing
    total_time = sum(numbers["elapsed_s"].values())
    text = (
        "The seed study (a 1980s thesis on the effect of C-130A airframe vibration on a "
        "SIGN-III strapdown INS, simulated with SOFE/PROFGEN in 20-run Monte Carlo "
        "ensembles) reported its results in chapter IV. This report rebuilds that "
        "chapter with covins: every number the seed estimated by sampling is computed "
        "here exactly by covariance propagation, and an independent Monte Carlo checks "
        "it. Each section names the seed figure or table it corresponds to.\n\n"
        f"Regenerate with `covins study c130a --out DIR` (`--runs N` for larger Monte "
        f"Carlo ensembles, `--seed S`). This copy: {s.runs} runs per Monte Carlo, seed "
        f"{s.seed}{', shortened missions (test variant)' if s.quick else ''}. The numbers "
        "are also in `summary.json` beside this report.")
    rows = [[name, seconds] for name, seconds in numbers["elapsed_s"].items()]
    rows.append(["total (without rendering)", total_time])
    return _section("About this report", [text, Table("Computing time by stage", ["stage", "s"],
                                                        rows)],
                    "chapter IV (Simulation Results)")


def _section(title, blocks, seed_ref, folded=False):
    from covins.reports.document import Section

    return Section(title, blocks, seed_ref=seed_ref, folded=folded)


# 1. core validation -------------------------------------------------------------------

def _validation_section(study: C130aStudy, numbers: dict):
    from covins.reports.document import Figure, Table

    from covins.models.core import schuler_frequency

    v = study.validation
    earth = v.runs[0].model.earth
    schuler_min = 2 * math.pi / schuler_frequency(earth) / 60
    vertical_s = math.sqrt(earth.radius / (2 * earth.gravity))
    blocks = [
        "The seed validated its 9-state core against Widnall and Grundy's plots of the "
        "unaided system's responses to one initial error at a time (latitude 1 arcmin, "
        "altitude 10 ft, east/north/up velocity 1 ft/s, east/north/up attitude 1 arcmin) "
        "and found \"no discernible difference\". At rest F is constant and each response "
        "is exactly x(t) = expm(F t) x0 (`covins.models.validation`, study "
        f"`{v.name}`). Two runs: "
        + "; ".join(f"**{r.name}** ({r.model.name}, {r.duration / 3600:g} h)" for r in v.runs)
        + ". Without the baro loop the vertical channel diverges (time constant "
        f"sqrt(R / 2g) = {vertical_s:.0f} s) and drags the horizontal channels along; with "
        f"it, the Schuler ({schuler_min:.1f} min), Foucault and 24-hour modes show "
        "undisturbed.",
    ]
    plotted = [c for c in v.cases if c.figure and c.state in _VALIDATION_PLOTS]
    for case in sorted(plotted, key=lambda c: int(re.search(r"\d+", c.figure).group())):
        states = _VALIDATION_PLOTS[case.state]
        blocks.append(Figure(f"validation_{case.state.split('.')[1]}",
                             f"Seed {case.figure}: {', '.join(_state_label(s) for s in states)} "
                             "after "
                             f"an initial {case.name} error",
                             _plot_responses(study, case, states)))
    states = [s.name for s in v.runs[0].model.layout.states[:9]]
    for run in v.runs:
        peaks = numbers["validation"][run.name]["peak"]
        cols = list(next(iter(peaks.values())))
        blocks.append(Table(f"Largest magnitude of each error over {run.duration / 3600:g} h, "
                            f"{run.name} ({run.model.name})",
                            ["initial error", "seed figure"] + [c.replace("core.", "")
                                                                 for c in cols],
                            [[c.name, c.figure or "-"] + [peaks[c.name][k] for k in cols]
                             for c in v.cases],
                            note=f"States {', '.join(states)}; values in the units shown."))
    return _section("Core validation: responses to single initial errors", blocks,
                    "Figs. 10-15")


def _state_label(name: str) -> str:
    return {"core.lat": "latitude", "core.lon": "longitude", "core.alt": "altitude",
            "core.vel_e": "east velocity", "core.vel_n": "north velocity",
            "core.vel_u": "up velocity", "core.tilt_e": "east attitude",
            "core.tilt_n": "north attitude", "core.tilt_u": "up attitude"}.get(name, name)


def _plot_responses(study: C130aStudy, case, states):
    from covins.reports.document import new_figure

    runs = study.validation.runs
    fig = new_figure(8.5, 4.4)
    axes = fig.subplots(len(states), len(runs), squeeze=False)
    for j, run in enumerate(runs):
        times, responses = study.responses[run.name]
        layout = run.model.layout
        for i, state in enumerate(states):
            unit = layout.state(state).unit
            ax = axes[i, j]
            ax.plot(times / 3600, [_to(v, unit) for v in
                                   responses[case.name][:, layout.index(state)]], lw=1.2)
            ax.axhline(0, color="0.6", lw=0.6)
            ax.set_title(f"{run.name}: {_state_label(state)}", fontsize=9)
            ax.set_ylabel(f"{_state_label(state)} error ({unit})", fontsize=8)
            ax.set_xlim(0, times[-1] / 3600)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
            if i == len(states) - 1:
                ax.set_xlabel("time (h)", fontsize=8)
    fig.suptitle(f"Response to an initial {case.name} error")
    return fig


# 2. vibration, 15 minutes -------------------------------------------------------------

_VIBRATION_DOC = "../vibration.md#the-seeds-three-numbers-and-the-factor-of-five"


def _vibration_section(study: C130aStudy, numbers: dict):
    from covins.reports.document import Figure, Table

    vib = numbers["vibration_15min"]
    t15 = vib["time_s"]
    uniform = vib["exact"]["uniform"]["radial_ft"]
    mc = vib["monte_carlo"]["outputs"]["radial_ft"]
    rows = []
    for p in PHASE_MODELS:
        value = vib["exact"][p]["radial_ft"]
        rows.append([f"exact covariance, {p} phases", "covins", value, value / uniform,
                     _PHASE_NOTE[p]])
    rows.append([f"sinusoidal-series Monte Carlo, {vib['monte_carlo']['runs']} runs", "covins",
                 mc["std"], mc["std"] / uniform,
                 f"uniform phases, 1 kHz; {100 * MC_LEVEL:g} % interval {mc['std_ci'][0]:.4g} to "
                 f"{mc['std_ci'][1]:.4g} ft (kurtosis-corrected)"])
    for method, value in study.integrated.items():
        note = ("Fontana's geometry: one sinusoid, every axis in phase"
                if "coherent" in method else
                "the seed's method rebuilt (covins.vibration.integrated_effect)")
        rows.append([method, "covins", value, value / uniform, note])
    for label, value in SEED_TABLE_11.items():
        rows.append([label, "seed, Table 11", value, value / uniform, "as printed"])
    blocks = [
        "With vibration the only motion, at rest at 35 N, the g^2-sensitive (anisoelastic) "
        "gyro coefficients the only error source (sigma 0.07 deg/hr/g^2) and the C-130A "
        "tones (51 Hz and 8 harmonics per axis), the seed ran 20-run Monte Carlo "
        "ensembles of two vibration simulations for 15 minutes. covins computes the "
        "exact covariance for each assumption on the tone phases (study "
        "`vibration-15min`), runs the seed's sinusoidal series at 1 kHz as an independent "
        "Monte Carlo, and rebuilds the seed's integrated-effect method.",
        Table(f"RSS (drms) position error after {t15 / 60:g} min",
              ["method", "by", "RSS position error (ft)", "ratio to exact, uniform phases",
               "notes"], rows,
              note="RSS position error: sqrt(sigma_north^2 + sigma_east^2), the seed's "
                   "measure; the Monte Carlo value is the RMS over runs."),
        Figure("vibration_15min", f"Vibration-only horizontal errors over {t15 / 60:g} min: "
               "exact covariance per phase model and the sinusoidal-series Monte Carlo",
               _plot_vibration(study)),
        _vibration_outputs_table(study, numbers),
        _vibration_explanation(numbers),
    ]
    return _section("Vibration only, 15 minutes at rest", blocks,
                    "Table 11 (and Table 10, Figs. 16-25)")


_PHASE_NOTE = {
    "fixed": "one draw of the phases (phase_seed 0); conditional on it",
    "uniform": "independent phases, uniform, fixed per run: the seed's assumption",
    "diffusing": "phases wandering 1 deg per 0.02 s, as the seed let them",
}


def _vibration_outputs_table(study: C130aStudy, numbers: dict):
    from covins.reports.document import Table

    vib = numbers["vibration_15min"]
    mc = vib["monte_carlo"]["outputs"]
    names = list(vib["exact"]["uniform"])
    units = study.vibration["uniform"].units
    rows = [[n, units[n]] + [vib["exact"][p][n] for p in PHASE_MODELS]
            + ([mc[n]["std"], "yes" if mc[n]["pass"] else "no"] if n in mc else ["-", "-"])
            for n in names]
    return Table(f"Every navigation error after {vib['time_s'] / 60:g} min (1 sigma)",
                 ["output", "unit"] + [f"exact, {p}" for p in PHASE_MODELS]
                 + ["Monte Carlo (series)", "covariance inside MC interval"], rows,
                 note="The Monte Carlo runs uniform phases; its check is against the exact "
                      f"uniform-phase covariance, with kurtosis-corrected {100 * MC_LEVEL:g} % "
                      "intervals per output.")


def _vibration_explanation(numbers: dict) -> str:
    """The explanation of the differences, stated from the numbers of the section."""
    vib = numbers["vibration_15min"]
    exact = {p: vib["exact"][p]["radial_ft"] for p in PHASE_MODELS}
    seed_series = SEED_TABLE_11["sinusoidal series (20 runs)"]
    seed_ie = SEED_TABLE_11["integrated effect (20 runs)"]
    drift = vib["vibration_drift_dph"]
    lo, hi = (v / exact["uniform"] for v in vib["twenty_runs_ft"])
    mc = vib["monte_carlo"]
    failed = [n for n, v in mc["outputs"].items() if not v["pass"]]
    ie = vib["integrated_effect"]

    def inside(ratio):
        return "inside" if lo <= ratio <= hi else "outside"

    lines = [
        "**Why the numbers differ.** The vibration enters only through the rectified part of "
        "the products of the tones, D r_ab with r_ab = sum_i A_ai A_bi cos(alpha_ai - "
        "alpha_bi) / 2: a gyro drift whose size depends on the relative phases of the axes "
        "(with random phases its RMS is "
        + ", ".join(f"{v:.2g} deg/hr ({k})" for k, v in drift.items()) + "). What the "
        "numbers above show:",
        "",
        f"- The phase model matters most: {exact['uniform']:.4g} ft with independent uniform "
        f"phases fixed per run, {exact['fixed']:.4g} ft for one fixed draw, "
        f"{exact['diffusing']:.4g} ft with the phases wandering 1 deg every 0.02 s as the "
        "seed's text describes (the wander decorrelates the drift within seconds).",
    ]
    text = (f"- The sinusoidal-series Monte Carlo ({mc['runs']} runs, uniform phases), "
            "independent of the covariance, ")
    if not failed:
        text += "agrees with the exact uniform-phase values within its intervals."
    elif mc["outputs"]["radial_ft"]["pass"]:
        text += ("agrees with the exact uniform-phase RSS error within its interval; "
                 f"outside their intervals: {', '.join(failed)}")
    else:
        text += f"is outside its intervals for {', '.join(failed)}"
    if failed:
        text += (" (every output is linear in the same three random coefficients D, times "
                 "cosines of the same phases, so one unlucky set of draws moves several "
                 "outputs together; `--runs` and `--seed` show how it varies).")
    lines.append(text)
    half = [v for k, v in ie.items() if "seed code" in k and "constant" in k]
    printed = [v for k, v in ie.items() if "as printed" in k and "constant" in k]
    if half and printed:
        lines.append(
            f"- The integrated-effect method, rebuilt, gives {half[0] / exact['uniform']:.4g} "
            "times the exact uniform-phase value with the seed code's factor 1/2 and "
            f"{printed[0] / exact['uniform']:.3g} times with Eq. 34 as printed (no 1/2): "
            "injecting the rectified drift every 2 s with the transition matrix held over "
            "the interval is not what makes a factor of 5; the phase wander per injection "
            "is what the method averages (the rows above with a phase step).")
    coherent = [v for k, v in ie.items() if "coherent" in k and "10 min" in k]
    fontana = SEED_TABLE_11["Fontana 1972, scaled to the C-130A levels"]
    if coherent:
        lines.append(
            f"- Fontana's scaled figure ({fontana} ft) is of a different geometry: one "
            "sinusoid, every axis in phase, errors at 10 minutes. The exact covariance of "
            f"that geometry at the C-130A levels gives {coherent[0]:.4g} ft at 10 minutes, "
            f"{coherent[0] / fontana:.3g} times Fontana's.")
    series_ratio = seed_series / exact["diffusing"]
    lines += [
        f"- 20 runs are few for errors this far from Gaussian: a 20-run ensemble estimates "
        f"an RSS error only within {lo:.2f} to {hi:.2f} times its true value (95 %, with "
        "the kurtosis of the covins runs).",
        f"- The seed's sinusoidal series ({seed_series} ft) is {series_ratio:.2f} of the "
        f"exact diffusing-phase value, {inside(series_ratio)} that spread, and "
        f"{seed_series / exact['uniform']:.2f} of the uniform-phase value, "
        f"{inside(seed_series / exact['uniform'])} it. Its integrated effect ({seed_ie} "
        f"ft, {seed_series / seed_ie:.2g} times smaller than its series: the "
        "\"factor of about 5\" it could not explain) is "
        f"{seed_ie / exact['diffusing']:.2f} of the diffusing-phase value and "
        f"{seed_ie / exact['uniform']:.2f} of the uniform one: not what the method gives as "
        "the seed describes it.",
        "",
        "The full explanation, with what the seed's listings leave unstated, is in "
        f"[docs/vibration.md]({_VIBRATION_DOC}) (\"The seed's three numbers and the factor "
        "of five\").",
    ]
    return "\n".join(lines)


def _plot_vibration(study: C130aStudy):
    from covins.reports.document import new_figure

    names = ("north_ft", "east_ft", "radial_ft")
    fig = new_figure(9.5, 3.4)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    mc = study.series
    sigma = mc.moments.std
    rms = np.sqrt((mc.moments.m2 + mc.moments.count * mc.moments.mean**2) / mc.moments.count)
    for ax, name in zip(axes, names):
        for p, run in study.vibration.items():
            t = run.result.time
            ax.plot(t / 60, run.sigma[name], lw=1.3, label=f"exact, {p} phases")
        if name in mc.names:
            o = mc.names.index(name)
            values = (rms if mc.kinds[o] == "radial" else sigma)[:, o]
            ax.plot(mc.times / 60, [_to(v, mc.units[o]) for v in values], "k.", ms=4,
                    label=f"Monte Carlo, series ({mc.moments.count} runs)")
        for label, value in SEED_TABLE_11.items():
            if name == "radial_ft":
                ax.axhline(value, lw=0.8, ls="--", color="0.45")
                ax.annotate(f"seed: {label.split(' (')[0].split(',')[0]}", (0.01, value),
                            xycoords=("axes fraction", "data"), fontsize=6, color="0.3",
                            va="bottom")
        ax.set_title(name.replace("_ft", "").replace("radial", "RSS (drms)"), fontsize=9)
        ax.set_xlabel("time (min)", fontsize=8)
        ax.set_ylabel("1 sigma (ft)", fontsize=8)
        ax.set_ylim(bottom=0)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("Vibration only, at rest: horizontal position error")
    return fig


# 3. the whole flight ------------------------------------------------------------------

_FLIGHT_PANELS = (
    ("position", ("north_ft", "east_ft", "radial_ft")),
    ("altitude and vertical velocity", ("alt_ft", "vel_u_fps")),
    ("horizontal velocity", ("vel_e_fps", "vel_n_fps")),
    ("attitude", ("tilt_e_arcsec", "tilt_n_arcsec", "azimuth_arcmin")),
)


def _flight_section(study: C130aStudy, numbers: dict):
    from covins.covariance.outputs import resolve
    from covins.reports.document import Figure, Table

    flight = numbers["whole_flight"]
    hours = flight["final_time_s"] / 3600
    rows = []
    for name, v in flight["outputs"].items():
        rows.append([resolve(name, study.total.study.model).description, name, v["unit"],
                     v["all_sources"], v["g2_with_vibration"], v["vibration_alone"],
                     _cell(v["orders_all_vs_g2"]), _cell(v["orders_all_vs_vibration"])])
    orders = [v["orders_all_vs_vibration"] for v in flight["outputs"].values()
              if v["orders_all_vs_vibration"] is not None]
    blocks = [
        "The seed's Figs. 26-37 put, for each navigation error, a 20-run ensemble of the "
        "8-hour C-130A flight with vibration and only the g^2-sensitive gyro terms (top "
        "panels) above one with every error source and no vibration (bottom panels). "
        f"Here both are exact covariances: `c130a-total` (all {len(study.total.budget)} "
        "independent sources of the SIGN-III model) and `c130a-vibration` (the g^2 terms "
        "with the C-130A vibration, uniform random phases). The g^2 terms also multiply the static specific force (1 g "
        "and the maneuvers), so the vibration-induced part alone is shown as well: the "
        "`vibration` group of the budget of `c130a-vibration`.",
        Table(f"1-sigma navigation errors at the end of the flight ({hours:.3g} h)",
              ["navigation error", "output", "unit", "all sources", "g^2 terms with vibration",
               "vibration alone", "orders of magnitude, all / g^2",
               "orders of magnitude, all / vibration"], rows,
              note="Orders of magnitude: log10 of the ratio of the 1-sigma values at the end."),
        f"Vibration alone stays {min(orders):.2g} to {max(orders):.2g} orders of magnitude "
        "below the errors of all the other sources (the seed: \"4 to 6 orders of "
        "magnitude smaller\", with its integrated effect, which it thought a factor of "
        "about 5 too small).",
    ]
    for title, names in _FLIGHT_PANELS:
        blocks.append(Figure(f"flight_{title.split()[0]}",
                             f"Whole flight, {title}: all sources against vibration alone "
                             "(log scale)", _plot_flight(study, title, names)))
    return _section("The whole flight: all sources against vibration alone", blocks,
                    "Figs. 26-37")


def _cell(value):
    return "-" if value is None else value


def _plot_flight(study: C130aStudy, title: str, names):
    from covins.covariance.outputs import resolve
    from covins.reports.document import new_figure

    total, vib = study.total, study.vibration_flight
    idx = np.unique(np.linspace(0, len(vib.result.time) - 1, 400).round().astype(int))
    fig = new_figure(9.5, 3.3)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        unit = total.units[name]
        alone = np.array([_vibration_only(vib, name, int(k)) for k in idx])
        curves = ((total.result.time, total.sigma[name], "all sources"),
                  (vib.result.time, vib.sigma[name], "g^2 terms with vibration"),
                  (vib.result.time[idx], alone, "vibration alone"))
        for t, values, label in curves:
            keep = (t > 0) & (np.asarray(values) > 0)
            ax.semilogy(t[keep] / 3600, np.asarray(values)[keep], lw=1.2, label=label)
        # three decades below where vibration alone ends: the early start-up is off-scale
        ax.set_ylim(bottom=10.0 ** (math.floor(math.log10(max(alone[-1], 1e-300))) - 3))
        ax.set_title(resolve(name, total.study.model).description, fontsize=9)
        ax.set_xlabel("time (h)", fontsize=8)
        ax.set_ylabel(f"1 sigma ({unit})", fontsize=8)
        ax.set_xlim(0, total.result.time[-1] / 3600)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="center right")
    fig.suptitle(f"C-130A flight, {title}")
    return fig


# 4. the error budget ------------------------------------------------------------------

def _budget_section(study: C130aStudy, numbers: dict):
    from covins.covariance.outputs import resolve
    from covins.reports.budget_report import budget_sections
    from covins.reports.document import Table

    budget = numbers["budget"]
    cruise, end = budget["cruise_end_s"], budget["end_s"]
    intro = (f"The error budget of the whole flight with every source (`c130a-total`), at "
             f"the end of the cruise leg ({cruise / 3600:.3g} h, {cruise:.0f} s) and at the "
             f"end of the flight ({end / 3600:.3g} h): which sources dominate, how the error "
             "grows, how sensitive the result is to each source. The seed gave no budget; "
             "its bottom panels of Figs. 26-37 are the totals.")
    model = study.total.study.model
    rows = [[resolve(n, model).description, n, budget["units"][n], budget["at_cruise_end"][n],
             budget["outputs"][n]] for n in BUDGET_OUTPUTS]
    table = Table("Budget outputs at the two budget times",
                  ["navigation error", "output", "unit", "end of the cruise leg",
                   "end of the flight"], rows,
                  note="All sources together; the budgets below split them by source.")
    return _section("Error budget at the end of the cruise leg and of the flight",
                    [intro, table] + budget_sections(study.total, list(BUDGET_OUTPUTS),
                                                     budget_times=[cruise, end]),
                    "Figs. 26-37, bottom panels (the seed gave no budget table)")


# 5. Monte Carlo cross-check -----------------------------------------------------------

def _mc_section(study: C130aStudy, numbers: dict):
    from covins.reports.mc_report import mc_sections

    mc, outcome = numbers["monte_carlo"], study.flight_mc
    heavy = {n: v["kurtosis"] for n, v in mc["outputs"].items() if v["kurtosis"] > 4}
    intro = (
        f"An independent Monte Carlo of `c130a-total` ({mc['runs']} runs, seed {mc['seed']}, "
        f"RK4 at {study.sizing.flight_step:g} s, statistics every "
        f"{study.sizing.flight_output_step:g} s; `covins.montecarlo`) shares the model "
        "definition but none of the covariance numerics: the seed's SOFE ensembles, with "
        f"more runs. Each of the {len(mc['outputs'])} correlated outputs is tested at "
        f"{100 * MC_LEVEL:g} % (sigma and mean), so that the table as a whole fails by chance "
        "about 2 % of the time; `--runs N` narrows the intervals.")
    if heavy:
        intro += (" The sigma intervals are kurtosis-corrected: the sample kurtosis of the "
                  "final errors (3 for a Gaussian) is "
                  + ", ".join(f"{v:.2g} for {n}" for n, v in heavy.items())
                  + ": the alignment heading is uniformly random, so some errors are a "
                    "mixture of Gaussians with heavier tails than a chi-square interval "
                    "allows.")
    return _section("Monte Carlo cross-check of the total",
                    [intro] + mc_sections(outcome.study, outcome.cov, outcome.batches,
                                          outcome.check, level=outcome.level,
                                          kurtosis_corrected=outcome.kurtosis_corrected),
                    "SOFE/SOFEPL 20-run ensembles of Figs. 26-37 (bottom panels)")


# --- writing -----------------------------------------------------------------------------

def write_c130a_study(study: C130aStudy, folder, progress: StudyProgress | None = None) -> Path:
    """Write the report and summary.json; the folder is replaced whole, at the end."""
    from covins.reports.document import write_report

    progress = progress or StudyProgress()
    progress.stage(STAGES[-1])
    folder = check_destination(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    recover(folder)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.study-{os.getpid()}-",
                                    dir=folder.parent))
    try:
        numbers = study_summary(study)
        sections = study_sections(study, numbers)
        report = write_report("The C-130A study: the seed's chapter IV rebuilt", sections,
                              staging / "report",
                              subtitle="Inertial-navigation errors of a SIGN-III strapdown "
                                       "INS on a C-130A flight, with and without airframe "
                                       "vibration (covins)")
        (report / "summary.json").write_text(_json_text(numbers))
        swap_directory(report, folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


def check_destination(folder) -> Path:
    """The output folder, resolved; refused if replacing it whole could lose other files.

    Raises
    ------
    InputError
        If ``folder`` is a file, the current folder or one of its parents, or an
        existing folder holding anything but a previous report (report.md,
        report.html, figures/, summary.json).
    """
    folder = Path(folder).resolve()
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", source=str(folder))
    if folder == Path.cwd() or folder in Path.cwd().parents:
        raise InputError("is the current folder or holds it; the study replaces its output "
                         "folder whole: choose a new or a report folder", source=str(folder))
    if folder.is_dir():
        other = sorted(p.name for p in folder.iterdir() if p.name not in REPORT_FILES)
        if other:
            raise InputError(f"holds files that are not a study report ({', '.join(other[:3])}"
                             f"{', ...' if len(other) > 3 else ''}); the study replaces its "
                             "output folder whole: choose a new or a report folder",
                             source=str(folder))
    return folder


def _json_text(numbers: dict) -> str:
    return json.dumps(_finite(numbers), indent=2, allow_nan=False) + "\n"


def _finite(value):
    """NaN and infinities as null (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def recover(folder) -> None:
    """Tidy what a killed run (SIGKILL, power loss) left beside ``folder``.

    A run writes into ``.<name>.study-<pid>-*`` and, when replacing, moves the
    old report aside to ``.<name>.old-*`` for the moment of two renames. Staging
    folders of processes that no longer run are removed; a moved-aside report
    is put back if ``folder`` is missing (killed between the renames), else
    removed.
    """
    folder = Path(folder)
    for stale in folder.parent.glob(f".{folder.name}.study-*"):
        pid = stale.name[len(f".{folder.name}.study-"):].split("-")[0]
        if pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    for old in sorted(folder.parent.glob(f".{folder.name}.old-*")):
        pid = old.name[len(f".{folder.name}.old-"):].split("-")[0]
        if pid.isdigit() and _running(int(pid)):
            continue                                   # another run, between its renames
        if not folder.exists() and (old / "report.html").is_file():
            os.rename(old, folder)
        else:
            shutil.rmtree(old, ignore_errors=True)


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
