"""Trajectory tables and summaries in the units navigation engineers read.

This is the boundary where SI values become ft, kt, deg, ft/s: the column
names carry the unit (``alt_ft``, ``v_east_fps``).
"""

from __future__ import annotations

import numpy as np

from covins.profile.generator import Flight
from covins.profile.trajectory import Trajectory
from covins.units import from_si

__all__ = ["TRAJECTORY_COLUMNS", "trajectory_table", "write_trajectory_csv",
           "flight_summary", "output_times"]

#: (column name, unit, how to get the SI value from a Trajectory)
TRAJECTORY_COLUMNS: tuple[tuple[str, str, object], ...] = (
    ("time_s", "s", lambda t: t.time),
    ("segment", "", lambda t: t.segment + 1),
    ("lat_deg", "deg", lambda t: t.lat),
    ("lon_deg", "deg", lambda t: t.lon),
    ("alt_ft", "ft", lambda t: t.alt),
    ("v_east_fps", "ft/s", lambda t: t.vel_enu[:, 0]),
    ("v_north_fps", "ft/s", lambda t: t.vel_enu[:, 1]),
    ("v_up_fps", "ft/s", lambda t: t.vel_enu[:, 2]),
    ("ground_speed_kt", "kt", lambda t: t.ground_speed),
    ("roll_deg", "deg", lambda t: t.roll),
    ("pitch_deg", "deg", lambda t: t.pitch),
    ("yaw_deg", "deg", lambda t: t.yaw),
    ("roll_rate_dps", "deg/s", lambda t: t.roll_rate),
    ("pitch_rate_dps", "deg/s", lambda t: t.pitch_rate),
    ("yaw_rate_dps", "deg/s", lambda t: t.yaw_rate),
    ("f_east_fps2", "ft/s^2", lambda t: t.f_n[:, 0]),
    ("f_north_fps2", "ft/s^2", lambda t: t.f_n[:, 1]),
    ("f_up_fps2", "ft/s^2", lambda t: t.f_n[:, 2]),
    ("f_x_fps2", "ft/s^2", lambda t: t.f_b[:, 0]),
    ("f_y_fps2", "ft/s^2", lambda t: t.f_b[:, 1]),
    ("f_z_fps2", "ft/s^2", lambda t: t.f_b[:, 2]),
    ("w_x_dph", "deg/hr", lambda t: t.omega_ib_b[:, 0]),
    ("w_y_dph", "deg/hr", lambda t: t.omega_ib_b[:, 1]),
    ("w_z_dph", "deg/hr", lambda t: t.omega_ib_b[:, 2]),
) + tuple(
    (f"cbn_{'enu'[i]}{'xyz'[j]}", "", (lambda i, j: lambda t: t.c_bn[:, i, j])(i, j))
    for i in range(3) for j in range(3)
)


def output_times(duration: float, step: float) -> np.ndarray:
    """0, step, 2 step, ... and the final time, s."""
    if not step > 0:
        raise ValueError(f"step must be positive, got {step!r}")
    times = np.arange(0.0, duration, step)
    if duration - times[-1] > 1e-9 * step:
        times = np.append(times, duration)
    return times


def trajectory_table(traj: Trajectory) -> tuple[list[str], np.ndarray]:
    """Column names and an (N, columns) array in report units."""
    names, columns = [], []
    for name, unit, get in TRAJECTORY_COLUMNS:
        values = np.asarray(get(traj), dtype=float)
        names.append(name)
        columns.append(from_si(values, unit) if unit and unit != "s" else values)
    return names, np.column_stack(columns)


def write_trajectory_csv(traj: Trajectory, path) -> None:
    """Write the trajectory table as CSV with a header row."""
    names, table = trajectory_table(traj)
    fmt = ["%.3f", "%d"] + ["%.12g"] * (len(names) - 2)
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt=fmt)


def flight_summary(flight: Flight) -> dict:
    """Duration and the state at the end of every segment, in report units."""
    ends = flight.segment_ends
    at_end = flight.sample(ends)
    segments = []
    for i, seg in enumerate(flight.mission.segments):
        segments.append({
            "index": i + 1,
            "maneuver": seg.maneuver,
            "label": seg.label,
            "end_time_s": float(ends[i]),
            "speed_kt": float(from_si(at_end.speed[i], "kt")),
            "ground_speed_kt": float(from_si(at_end.ground_speed[i], "kt")),
            "heading_deg": round(float(np.degrees(at_end.yaw[i])), 9) % 360.0,
            "altitude_ft": float(from_si(at_end.alt[i], "ft")),
            "lat_deg": float(np.degrees(at_end.lat[i])),
            "lon_deg": float(np.degrees(at_end.lon[i])),
        })
    return {
        "mission": flight.mission.name,
        "earth": flight.mission.earth.name,
        "duration_s": float(flight.duration),
        "segments": segments,
    }
