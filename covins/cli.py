"""The ``covins`` command: one program, subcommands.

The CLI parses arguments, loads inputs, calls the library, writes files; it
does no numerics. Tests call :func:`main` directly.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from covins.errors import InputError

__all__ = ["main"]


def _cmd_profile(args: argparse.Namespace) -> int:
    from covins.outputs import atomic_directory
    from covins.profile import fly, load_mission
    from covins.profile.export import flight_summary, output_times, write_trajectory_csv

    mission = load_mission(args.mission)
    flight = fly(mission)
    traj = flight.sample(output_times(flight.duration, args.step))
    summary = flight_summary(flight) | {"step_s": args.step, "samples": len(traj)}
    with atomic_directory(args.out) as tmp:
        write_trajectory_csv(traj, tmp / "trajectory.csv")
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if args.plot:
            from covins.reports.profile_figures import plot_profile

            plot_profile(traj, tmp, title=mission.name)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{mission.name}: {flight.duration:.1f} s, {len(mission.segments)} segments, "
              f"{len(traj)} samples -> {Path(args.out) / 'trajectory.csv'}")
    return 0


class _Progress:
    """Progress on stderr: a line every 10 % of the internal steps."""

    def __init__(self, label: str) -> None:
        self.label, self.last = label, -1

    def __call__(self, done: int, total: int) -> None:
        tenth = int(10 * done / max(total, 1))
        if tenth != self.last:
            self.last = tenth
            print(f"{self.label}: {100 * done / max(total, 1):5.1f} % ({done}/{total} steps)",
                  file=sys.stderr, flush=True)


def _cmd_run(args: argparse.Namespace) -> int:
    from covins.outputs import atomic_directory
    from covins.study import load_study, run_study
    from covins.study_export import summary, write_study

    from covins.inputfiles import read_toml

    if "case" in read_toml(args.study, "studies")[0]:
        return _run_validation(args)
    study = load_study(args.study, args.set or [])
    run = run_study(study, progress=_Progress(study.name))
    with atomic_directory(args.out) as tmp:
        write_study(run, tmp)
        if args.report:  # rendered in the staging folder: a failed report keeps the old run
            from covins.reports.budget_report import write_budget_report

            write_budget_report(run, tmp / "report")
    info = summary(run)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{study.name}: {len(study.model.layout)} states, {info['final_time_s']:.1f} s, "
              f"{len(run.budget)} sources, {info['elapsed_s']:.2f} s -> {args.out}")
        for name, value in info["outputs"].items():
            print(f"  {name:<16} {value:14.6g} {run.units[name]}")
    return 0


def _run_validation(args: argparse.Namespace) -> int:
    """A single-error validation study (pinson-validation): responses per run."""
    from covins.models.validation import load_validation_study, write_responses
    from covins.outputs import atomic_directory

    if args.set:
        raise InputError("--set is not available for validation studies", source=args.study)
    if args.report:
        raise InputError("--report is not available for validation studies", source=args.study)
    study = load_validation_study(args.study)
    with atomic_directory(args.out) as tmp:
        files = write_responses(study, tmp)
    info = {"study": study.name, "runs": [r.name for r in study.runs],
            "cases": [c.name for c in study.cases], "files": [f.name for f in files]}
    print(json.dumps(info, indent=2) if args.json else
          f"{study.name}: {len(study.runs)} runs x {len(study.cases)} cases -> {args.out}")
    return 0


def _cmd_mc(args: argparse.Namespace) -> int:
    """Monte Carlo of a study, and its cross-check against the covariance."""
    from covins.montecarlo.check import check_study, write_results
    from covins.montecarlo.runner import McSpec, parse_executor

    if args.runs < 2:
        raise InputError(f"--runs must be at least 2 (got {args.runs})", key="runs")
    if args.batch_size < 1:
        raise InputError(f"--batch-size must be at least 1 (got {args.batch_size})",
                         key="batch_size")
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0 (got {args.seed})", key="seed")
    parse_executor(args.executor)
    spec = McSpec(args.study, tuple(args.set or ()), args.runs, args.seed, args.step,
                  args.output_step, args.batch_size, args.truth, args.vibration, args.rate)
    out = Path(args.out)

    def progress(done, total, elapsed, computed):
        left = elapsed / max(computed, 1) * (total - done)
        print(f"mc: {done}/{total} runs, {elapsed:6.1f} s, about {left:6.1f} s left",
              file=sys.stderr, flush=True)

    result = check_study(spec, out, args.executor, args.resume, progress, args.connect_timeout)
    summary = write_results(result, out)
    if args.report:
        from covins.reports.mc_report import write_mc_report

        write_mc_report(result.study, result.cov, result.batches, result.check, out / "report",
                        kurtosis_corrected=result.kurtosis_corrected)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        passed = sum(c["pass"] for c in result.check.values())
        resumed = f" ({result.resumed} batches resumed)" if result.resumed else ""
        print(f"{result.study.name}: {result.moments.count} runs{resumed}, {passed}/"
              f"{len(result.check)} outputs consistent with the covariance -> {out}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    """A whole study report: the seed's chapter IV (``c130a``)."""
    from covins.reports.c130a_study import Sizing, StudyProgress, check_destination, \
        run_c130a_study, write_c130a_study

    sizing = Sizing(runs=args.runs, seed=args.seed)
    check_destination(args.out)        # before a minute of computing, not after
    progress = StudyProgress()
    try:
        study = run_c130a_study(sizing, progress)
        folder = write_c130a_study(study, args.out, progress)
    except KeyboardInterrupt:
        print(f"covins: interrupted; {args.out} is as it was", file=sys.stderr)
        return 130
    print(f"c130a study: report.md, report.html, figures/, summary.json -> {folder} "
          f"({sum(study.elapsed_s.values()):.0f} s of computing, {args.runs} runs per "
          "Monte Carlo)")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from covins.inputfiles import builtin_files, read_toml
    from covins.models import load_model
    from covins.profile import load_mission

    missions, models, studies = {}, {}, {}
    for name in sorted(builtin_files("missions")):
        m = load_mission(name)
        missions[name] = {"name": m.name, "duration_s": m.duration,
                          "segments": len(m.segments), "description": m.description}
    for name in sorted(builtin_files("models")):
        m = load_model(name)
        models[name] = {"name": m.name, "states": m.layout.size, "description": m.description}
    for name in sorted(builtin_files("studies")):
        head = read_toml(name, "studies")[0].get("study", {})
        studies[name] = {"description": head.get("description", "")}
    if args.json:
        print(json.dumps({"missions": missions, "models": models, "studies": studies}, indent=2))
        return 0
    print("missions:")
    for key, info in missions.items():
        print(f"  {key:<20} {info['duration_s']:>9.1f} s  {info['segments']:>3} segments"
              f"  {info['description']}")
    print("models:")
    for key, info in models.items():
        print(f"  {key:<20} {info['states']:>3} states  {info['description']}")
    print("studies:")
    for key, info in studies.items():
        print(f"  {key:<20} {info['description']}")
    return 0


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="covins", description="Inertial-navigation error analysis.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("profile", help="generate a flight profile from a mission")
    p.add_argument("mission", help="a built-in mission name (see `covins list`) or a TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--step", type=_positive_float, default=1.0,
                   help="sample spacing of trajectory.csv, s (default 1)")
    p.add_argument("--plot", action="store_true", help="also write PNG figures")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(run=_cmd_profile)

    p = sub.add_parser("run", help="run a covariance study: sigmas and error budget")
    p.add_argument("study", help="a built-in study name (see `covins list`) or a TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a study key, e.g. mission.alignment_heading=\"315 deg\"")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--report", action="store_true",
                   help="also write the error-budget report (Markdown, PNG, one HTML file) "
                        "into OUT/report/")
    p.set_defaults(run=_cmd_run)

    p = sub.add_parser(
        "mc", help="Monte Carlo of a study, cross-checked against the covariance",
        description="Monte Carlo of a study (SOFE-class: sampled initial errors, noise and "
                    "vibration, RK4), compared with the study's covariance at the final time. "
                    "Writes OUT/mc_stats.csv, OUT/compare.csv and OUT/summary.json; every "
                    "batch is checkpointed atomically in OUT/batches/, so a killed run "
                    "continues with --resume, losing at most the batches in flight and giving "
                    "the same statistics as an uninterrupted run.")
    p.add_argument("study", help="a built-in study name or a TOML file")
    p.add_argument("--runs", type=int, required=True, help="number of runs (at least 2)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed, >= 0 (default 0); run i has its own stream, so the "
                        "statistics do not depend on the executor or the batching")
    p.add_argument("--out", required=True,
                   help="output folder (batches are checkpointed in OUT/batches/; a folder "
                        "holding checkpoints is refused without --resume)")
    p.add_argument("--executor", default="local",
                   help="local (all cores), local:N, dask-local:N or dask://HOST:PORT "
                        "(default local)")
    p.add_argument("--connect-timeout", type=_positive_float, default=10.0, metavar="S",
                   help="seconds to wait for a dask://HOST:PORT scheduler (default 10)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --out: keep its checkpoints (they must "
                        "be of the same study, seed, runs, batch size, steps and vibration "
                        "settings; a corrupt or different one is an error naming the file) "
                        "and run only the missing batches")
    p.add_argument("--step", type=_positive_float, default=2.0, help="integration step, s")
    p.add_argument("--output-step", type=_positive_float, default=60.0,
                   help="statistics every this many seconds (a multiple of --step)")
    p.add_argument("--batch-size", type=int, default=100, help="runs per batch (default 100)")
    p.add_argument("--vibration", choices=("equivalent", "series", "single-rate"),
                   default="equivalent",
                   help="vibration studies: the covariance's linear equivalent (default; "
                        "random phases only); the seed's sinusoidal series at --rate, "
                        "superposed on the slow model (series); or the whole model at --rate "
                        "with the vibration in every specific-force term, no superposition "
                        "(single-rate: slower, for short windows; noise injected at the "
                        "midpoints of --step). Phases random (with the environment's "
                        "cross-axis coherence; kurtosis-corrected intervals) or the study's "
                        "fixed phases in every run (chi-square intervals)")
    p.add_argument("--rate", type=_positive_float, default=1000.0, metavar="HZ",
                   help="sample rate of the sinusoidal series or the single-rate run, Hz "
                        "(default 1000); every tone must lie below half of it")
    p.add_argument("--truth", choices=("linear", "nonlinear"), default="linear",
                   help="linear error equations (default), or simulated IMU data through "
                        "the nonlinear navigation equations")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a study key")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--report", action="store_true",
                   help="also write the covariance vs Monte Carlo report into OUT/report/")
    p.set_defaults(run=_cmd_mc)

    p = sub.add_parser(
        "study", help="a whole study as one report: c130a, the seed's chapter IV",
        description="The seed's chapter IV as one report: core validation (Figs. 10-15), "
                    "15-minute vibration per phase model beside Table 11, the whole flight "
                    "with all sources against vibration alone (Figs. 26-37), error budgets "
                    "at the end of the cruise and of the flight, and a Monte Carlo "
                    "cross-check. Writes OUT/report.html, OUT/report.md, OUT/figures/ and "
                    "OUT/summary.json; the folder is replaced whole at the end, so an error "
                    "or an interruption leaves the previous report in place.")
    p.add_argument("name", choices=("c130a",), help="the study report to build")
    p.add_argument("--out", default="results/c130a-study",
                   help="output folder, replaced whole (default results/c130a-study)")
    p.add_argument("--runs", type=int, default=100,
                   help="runs of each Monte Carlo (default 100)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(run=_cmd_study)

    p = sub.add_parser("list", help="list the built-in missions, models and studies")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(run=_cmd_list)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except InputError as exc:
        print(f"covins: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
