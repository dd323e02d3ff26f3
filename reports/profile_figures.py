"""Figures of a flight profile: ground track, altitude and speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covins.profile.trajectory import Trajectory
from covins.units import from_si

__all__ = ["plot_profile"]


def plot_profile(traj: Trajectory, folder: str | Path, title: str = "") -> list[Path]:
    """Write ``ground_track.png`` and ``altitude_speed.png`` into ``folder``.

    matplotlib is imported here, with the non-interactive Agg backend, so that
    importing covins never needs it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    written = []
    hours = traj.time / 3600.0
    segment_starts = np.flatnonzero(np.diff(traj.segment, prepend=-1))

    lon, lat = np.degrees(traj.lon), np.degrees(traj.lat)
    aspect = 1.0 / np.cos(np.radians(np.mean(lat)))  # equal ground distances on both axes
    span = max(np.ptp(lon), 1e-6), max(np.ptp(lat), 1e-6)
    height = float(np.clip(9.0 * span[1] * aspect / span[0], 3.5, 9.0))
    fig, ax = plt.subplots(figsize=(9, height), layout="constrained")
    ax.plot(lon, lat, lw=1.2, color="tab:blue")
    ax.plot(lon[0], lat[0], "o", color="tab:green", label="start")
    ax.plot(lon[-1], lat[-1], "s", color="tab:red", label="end")
    for k in segment_starts[1:]:
        ax.annotate(str(traj.segment[k] + 1), (lon[k], lat[k]), fontsize=7,
                    textcoords="offset points", xytext=(3, 3), color="0.3")
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(f"{title} ground track (segment starts numbered)".strip())
    ax.set_aspect(aspect, adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    path = folder / "ground_track.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    ax1.plot(hours, from_si(traj.alt, "ft"), color="tab:blue")
    ax1.set_ylabel("altitude (ft)")
    ax1.set_title(f"{title} altitude and speed".strip())
    ax2.plot(hours, from_si(traj.speed, "kt"), color="tab:orange", label="true air speed")
    ax2.plot(hours, from_si(traj.ground_speed, "kt"), color="tab:green", ls="--",
             label="ground speed")
    ax2.set_ylabel("speed (kt)")
    ax2.set_xlabel("time (h)")
    ax2.legend(loc="best")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    path = folder / "altitude_speed.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
