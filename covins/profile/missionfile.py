"""Mission files (TOML) and the built-in missions.

A mission file::

    [mission]
    name = "C-130A"
    earth = "WGS84"            # or "WGS72"

    [start]
    latitude = "35 deg"
    longitude = "-90 deg"
    altitude = "0 ft"
    heading = "315 deg"
    speed = "0 kt"

    [[segment]]
    duration = "28.5 s"
    maneuver = "straight"
    path_acceleration = "0.195 g"

    [[segment]]
    duration = "605 s"
    maneuver = "turn"
    angle = "90 deg"            # positive: right turn / pitch up / roll right
    normal_acceleration = "0.5 g"

Quantities are strings with units (see :mod:`covins.units`); every error
names the file, the segment and the key.
"""

from __future__ import annotations

import math
from pathlib import Path

from covins.earth import ELLIPSOIDS
from covins.errors import InputError
from covins.inputfiles import builtin_files, read_quantity, read_toml
from covins.profile.mission import Mission, Segment, Start

__all__ = ["builtin_missions", "load_mission", "mission_from_dict"]

_START_KEYS = {"latitude": "angle", "longitude": "angle", "altitude": "length",
               "heading": "angle", "speed": "speed", "pitch": "angle"}
_SEGMENT_KEYS = {"duration": "time", "angle": "angle", "normal_acceleration": "acceleration",
                 "path_acceleration": "acceleration", "roll_rate": "angular_rate"}
_SEGMENT_TEXT = {"maneuver", "label", "cycles"}
_MISSION_KEYS = {"name", "earth", "description", "turn_roll_rate"}


def builtin_missions() -> dict[str, Path]:
    """Built-in mission names and the shipped files that define them."""
    return builtin_files("missions")


def load_mission(name_or_path: str | Path) -> Mission:
    """Load a built-in mission by name, or a mission file by path."""
    data, source = read_toml(name_or_path, "missions")
    return mission_from_dict(data, source=source)


def _check_keys(table, allowed: set[str], source: str, where: str) -> None:
    if not isinstance(table, dict):
        raise InputError(f"expected a table, got {type(table).__name__}", source=source,
                         where=where)
    for key in table:
        if key not in allowed:
            raise InputError(f"unknown key; expected one of {', '.join(sorted(allowed))}",
                             source=source, where=where, key=key)


def mission_from_dict(data: dict, source: str = "<mission>") -> Mission:
    """Build a :class:`Mission` from parsed TOML, validating every key."""
    _check_keys(data, {"mission", "start", "segment"}, source, "top level")
    head = data.get("mission", {})
    _check_keys(head, _MISSION_KEYS, source, "[mission]")
    earth_name = head.get("earth", "WGS84")
    if earth_name not in ELLIPSOIDS:
        raise InputError(f"unknown earth model {earth_name!r}; expected one of "
                         f"{', '.join(ELLIPSOIDS)}", source=source, where="[mission]",
                         key="earth")
    if "start" not in data:
        raise InputError("missing [start] table", source=source, key="start")
    start_table = data["start"]
    _check_keys(start_table, set(_START_KEYS), source, "[start]")
    values = {}
    for key, kind in _START_KEYS.items():
        required = key in ("latitude", "longitude")
        values[key] = read_quantity(start_table, key, kind, source, "[start]",
                                None if required else 0.0)
    try:
        start = Start(**values)
    except InputError as exc:
        raise exc.located(source=source) from None
    segments_data = data.get("segment", [])
    if not isinstance(segments_data, list) or not segments_data:
        raise InputError("expected one or more [[segment]] tables", source=source,
                         key="segment")
    segments = [_segment(table, i, source) for i, table in enumerate(segments_data)]
    roll_rate = read_quantity(head, "turn_roll_rate", "angular_rate", source, "[mission]",
                          math.radians(10.0))
    try:
        return Mission(name=str(head.get("name", Path(source).stem)), start=start,
                       segments=tuple(segments), earth=ELLIPSOIDS[earth_name],
                       turn_roll_rate=roll_rate, description=str(head.get("description", "")),
                       source=source)
    except InputError as exc:
        raise exc.located(source=source) from None


def _segment(table, index: int, source: str) -> Segment:
    where = f"segment {index + 1}"
    _check_keys(table, set(_SEGMENT_KEYS) | _SEGMENT_TEXT, source, where)
    if "maneuver" not in table:
        raise InputError("missing; expected one of straight, pitch, turn, sturn, roll",
                         source=source, where=where, key="maneuver")
    values = {key: read_quantity(table, key, kind, source, where, None if key == "duration" else 0.0)
              for key, kind in _SEGMENT_KEYS.items()}
    cycles = table.get("cycles", 1)
    if isinstance(cycles, bool) or not isinstance(cycles, int):
        raise InputError(f"expected a whole number, got {cycles!r}", source=source,
                         where=where, key="cycles")
    try:
        return Segment(maneuver=str(table["maneuver"]), cycles=cycles,
                       label=str(table.get("label", "")), **values)
    except InputError as exc:
        raise exc.located(source=source, where=where) from None
