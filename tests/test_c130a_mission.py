"""The C-130A mission of the seed (Table 8) against the checks of MODEL.md section 7.

The seed states rounded figures (105 kt, 180 kt, 280 kt, 260 kt, about 900 ft,
28,950.5 s). Each check below first asserts the exact closed form that the
table's accelerations imply (V = V0 + a_p t; the pitch-maneuver altitude
integral) and then that the seed's rounded figure is met to its own rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covins.profile import fly, load_mission
from covins.units import from_si, to_si

G0 = 9.80665


@pytest.fixture(scope="module")
def flight():
    return fly(load_mission("c130a"))


@pytest.fixture(scope="module")
def ends(flight):
    return flight.sample(flight.segment_ends)


def test_total_duration_is_28950_5_s(flight):
    assert flight.duration == 28950.5
    assert len(flight.mission.segments) == 20


def test_takeoff_roll_ends_near_105_kt(ends):
    v = G0 * 0.195 * 28.5  # from rest, path acceleration 0.195 g for 28.5 s
    assert ends.speed[0] == pytest.approx(v, rel=1e-13)
    assert from_si(ends.speed[0], "kt") == pytest.approx(105, abs=1.0)


def test_climb_speed_is_about_180_kt(ends):
    v = G0 * (0.195 * 28.5 + 0.0196 * 202)
    assert ends.speed[1] == pytest.approx(v, rel=1e-13)
    assert from_si(ends.speed[1], "kt") == pytest.approx(180, rel=0.01)


def test_departure_turns_315_to_045_to_090(ends):
    assert np.degrees(ends.yaw[2]) == pytest.approx(45.0, abs=1e-9)
    assert np.degrees(ends.yaw[3]) == pytest.approx(90.0, abs=1e-9)


def test_cruise_is_280_kt_true_heading_090_and_level(flight, ends):
    v = G0 * (0.195 * 28.5 + 0.0196 * 202 + 0.0194 * 260)
    assert ends.speed[4] == pytest.approx(v, rel=1e-13)
    # the seed's "280 kt" rounds 277.6 kt (its CONVRT g = 32.2 ft/s^2 gives 277.8)
    assert from_si(ends.speed[4], "kt") == pytest.approx(280, rel=0.01)
    cruise = flight.sample(np.linspace(flight.segment_ends[4], flight.segment_ends[5], 50))
    assert np.all(np.abs(np.degrees(cruise.yaw) - 90.0) < 1e-9)
    assert np.ptp(cruise.alt) < 1e-6
    # heading 090 at constant altitude flies along a parallel
    assert np.ptp(cruise.lat) < 1e-13


def test_heading_180_and_about_260_kt_before_the_descent(ends):
    assert np.degrees(ends.yaw[6]) == pytest.approx(180.0, abs=1e-9)
    v = G0 * (0.195 * 28.5 + 0.0196 * 202 + 0.0194 * 260 - 0.01885 * 60)
    assert ends.speed[7] == pytest.approx(v, rel=1e-13)
    # the seed's "260 kt" rounds 256.0 kt (256.2 kt with its g = 32.2 ft/s^2)
    assert from_si(ends.speed[7], "kt") == pytest.approx(260, rel=0.02)


def test_eleven_minute_descent_levels_off_near_900_ft(ends):
    """Altitude lost in segments 9-10, by the closed form of the pitch maneuvers.

    At constant speed V a pitch change d at normal acceleration a_n takes
    t_c = V d / a_n, and h' = V sin(gamma) integrates to (V^2 / a_n)(cos d - 1)
    for each of the push-over and the pull-out; the straight dive between
    loses V sin(d) (660 s - t_c).
    """
    v, a_n, d = ends.speed[7], 0.25 * G0, math.radians(5.1)
    t_c = v * d / a_n
    drop = 2 * v**2 / a_n * (1 - math.cos(d)) + v * math.sin(d) * (660 - t_c)
    assert ends.alt[7] - ends.alt[9] == pytest.approx(drop, abs=1e-6)
    assert from_si(ends.alt[9], "ft") == pytest.approx(900, abs=50)
    assert to_si(1, "ft") * 20000 < ends.alt[7]  # the descent starts from cruise altitude


def test_low_level_route_heading_changes(ends):
    turns = [-45, 90, -135, 90, -135, -45, 45, -90, 45, -90]
    headings = (180 + np.cumsum(turns)) % 360
    got = np.degrees(ends.yaw[10:20])
    assert np.allclose((got - headings + 180) % 360 - 180, 0, atol=1e-9)


def test_low_level_route_stays_level_at_constant_speed(flight):
    low = flight.sample(np.linspace(flight.segment_ends[9], flight.duration, 400))
    assert np.ptp(low.alt) < 1e-6
    assert np.ptp(low.speed) < 1e-9
