"""Mission files: bad input gets a clear error naming file, segment and key."""

from __future__ import annotations

import json
import math
import textwrap

import pytest

from covins.cli import main
from covins.errors import InputError
from covins.profile import fly, load_mission

HEAD = """
[mission]
name = "test"

[start]
latitude = "35 deg"
longitude = "-90 deg"
altitude = "1000 ft"
heading = "0 deg"
speed = "200 kt"
"""


def write(tmp_path, segments: str):
    path = tmp_path / "mission.toml"
    path.write_text(HEAD + textwrap.dedent(segments))
    return path


GOOD = """
[[segment]]
duration = "60 s"
maneuver = "straight"
"""

CASES = {
    "unknown maneuver": ("""
        [[segment]]
        duration = "60 s"
        maneuver = "loop"
        """, "segment 1", "maneuver", "unknown maneuver 'loop'"),
    "missing duration": ("""
        [[segment]]
        maneuver = "straight"
        """, "segment 1", "duration", "missing; expected time"),
    "negative duration": ("""
        [[segment]]
        duration = "-5 s"
        maneuver = "straight"
        """, "segment 1", "duration", "duration must be positive"),
    "turn with zero normal acceleration": ("""
        [[segment]]
        duration = "60 s"
        maneuver = "turn"
        angle = "90 deg"
        normal_acceleration = "0 g"
        """, "segment 1", "normal_acceleration", "needs a positive normal acceleration"),
    "unit that does not fit": ("""
        [[segment]]
        duration = "60 s"
        maneuver = "turn"
        angle = "3 kt"
        normal_acceleration = "0.5 g"
        """, "segment 1", "angle", "expected angle (e.g. '3 deg'), got '3 kt', which is a speed"),
    "maneuver that cannot complete": (GOOD + """
        [[segment]]
        duration = "10 s"
        maneuver = "turn"
        angle = "180 deg"
        normal_acceleration = "0.1 g"
        """, "segment 2", "normal_acceleration", "needs 330.179 s"),  # pi V / a_n + atan(0.1) / (10 deg/s) = 329.608 + 0.571
    "unknown key": ("""
        [[segment]]
        duration = "60 s"
        maneuver = "straight"
        normal_g = "0.5 g"
        """, "segment 1", "normal_g", "unknown key"),
    "missing maneuver": ("""
        [[segment]]
        duration = "60 s"
        """, "segment 1", "maneuver", "missing"),
    "speed driven negative": ("""
        [[segment]]
        duration = "600 s"
        maneuver = "straight"
        path_acceleration = "-0.1 g"
        """, "segment 1", "path_acceleration", "speed negative"),
    "roll without a rate": ("""
        [[segment]]
        duration = "60 s"
        maneuver = "roll"
        angle = "360 deg"
        """, "segment 1", "roll_rate", "positive roll_rate"),
}


@pytest.mark.parametrize("case", CASES)
def test_bad_mission_errors_name_file_segment_and_key(tmp_path, case):
    segments, where, key, detail = CASES[case]
    path = write(tmp_path, segments)
    with pytest.raises(InputError) as info:
        fly(load_mission(path))
    message = str(info.value)
    assert str(path) in message
    assert where in message
    assert f"key {key!r}" in message
    assert detail in message


@pytest.mark.parametrize("case", CASES)
def test_bad_mission_writes_no_output(tmp_path, capsys, case):
    path = write(tmp_path, CASES[case][0])
    out = tmp_path / "out"
    assert main(["profile", str(path), "--out", str(out)]) == 2
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [path]  # no staging folder left behind
    assert str(path) in capsys.readouterr().err


def test_a_failed_run_leaves_an_earlier_good_output_untouched(tmp_path):
    good = write(tmp_path, GOOD)
    out = tmp_path / "out"
    assert main(["profile", str(good), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = tmp_path / "bad.toml"
    bad.write_text(HEAD + textwrap.dedent(CASES["maneuver that cannot complete"][0]))
    assert main(["profile", str(bad), "--out", str(out)]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(InputError, match="not a built-in mission"):
        load_mission(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[start\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_mission(bad)


def test_start_errors_name_the_start_table(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(HEAD.replace('"35 deg"', '"95 deg"') + GOOD)
    with pytest.raises(InputError) as info:
        load_mission(path)
    assert "[start]" in str(info.value) or "start" in str(info.value)
    assert "key 'latitude'" in str(info.value)


def test_profile_command_writes_trajectory_and_summary(tmp_path, capsys):
    out = tmp_path / "c130a"
    assert main(["profile", "c130a", "--out", str(out), "--json", "--plot"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["duration_s"] == 28950.5
    first = summary["segments"][0]
    assert set(first) >= {"index", "end_time_s", "speed_kt", "heading_deg", "altitude_ft",
                          "lat_deg", "lon_deg"}
    assert [s["index"] for s in summary["segments"]] == list(range(1, 21))
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["time_s", "segment", "lat_deg", "lon_deg", "alt_ft"]
    assert "v_east_fps" in header
    rows = (out / "trajectory.csv").read_text().count("\n") - 1
    assert rows == 28952  # 0..28950 s at 1 s, and the final 28950.5 s
    for png in ("ground_track.png", "altitude_speed.png"):
        assert (out / png).stat().st_size > 10_000


def test_list_shows_builtin_missions(capsys):
    assert main(["list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["missions"]["c130a"]["duration_s"] == 28950.5
    assert listed["models"]["sign3"]["states"] == 50
    assert listed["models"]["pinson9"]["states"] == 9
    assert "pinson-validation" in listed["studies"]


def test_shipped_example_mission_flies(tmp_path):
    """examples/sturn_and_roll.toml exercises every maneuver kind (docs/missions.md)."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "sturn_and_roll.toml"
    flight = fly(load_mission(path))
    kinds = {p.kind for p in flight.phases}
    assert kinds == {"straight", "pitch", "sturn", "roll"}
    end = flight.sample([flight.duration])
    assert abs(end.pitch[0]) < 1e-12          # climbed 5 deg, descended 5 deg
    assert min(end.yaw[0], 2 * math.pi - end.yaw[0]) < 1e-9  # sturn returns to heading 000
    assert abs(end.roll[0]) < 1e-12                           # a 360 deg roll leaves no offset
