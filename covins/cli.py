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
    study = load_validation_study(args.study)
    with atomic_directory(args.out) as tmp:
        files = write_responses(study, tmp)
    info = {"study": study.name, "runs": [r.name for r in study.runs],
            "cases": [c.name for c in study.cases], "files": [f.name for f in files]}
    print(json.dumps(info, indent=2) if args.json else
          f"{study.name}: {len(study.runs)} runs x {len(study.cases)} cases -> {args.out}")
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
    p.set_defaults(run=_cmd_run)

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
