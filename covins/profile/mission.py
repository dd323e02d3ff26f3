"""A mission: a start state and a list of maneuver segments (SI units).

The structure follows PROFGEN (seed, Appendix B and Table 8): each segment
lasts its duration, flies one maneuver with a given normal acceleration,
completes it inside the segment and flies straight for the rest; the path
acceleration (along the velocity) acts through the whole segment. Final
values carry into the next segment.

Maneuvers
---------
``straight``
    Constant heading and flight-path angle (a rhumb line when level).
``pitch``
    Change the flight-path angle by ``angle`` (positive up) at normal
    acceleration ``normal_acceleration``: gamma' = a_n / V.
``turn``
    Coordinated change of heading by ``angle`` (positive right) at horizontal
    normal acceleration ``normal_acceleration``: psi' = a_n / (V cos gamma);
    the bank follows, tan(phi) = a_n / (g0 cos gamma). The turn rolls in and
    out at the mission's ``turn_roll_rate`` (a linear ramp of a_n).
``sturn``
    Sinusoidal heading change psi0 + (angle / 2)(1 - cos w t) for ``cycles``
    full periods: out to ``angle`` and back, starting and ending wings level;
    w is set so that the peak normal acceleration at the segment's starting
    speed is ``normal_acceleration``.
``roll``
    Roll the body about the velocity by ``angle`` at ``roll_rate``; the path
    is unchanged (a point-mass model, as PROFGEN). The roll offset carries on
    top of any later coordinated bank; a 360 deg roll leaves none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from covins.earth import WGS84, Ellipsoid
from covins.errors import InputError

__all__ = ["MANEUVERS", "Start", "Segment", "Mission"]

MANEUVERS = ("straight", "pitch", "turn", "sturn", "roll")


@dataclass(frozen=True)
class Start:
    """Initial state: geodetic position, heading, speed, flight-path angle.

    Attributes
    ----------
    latitude, longitude : float
        Geodetic, rad.
    altitude : float
        Above the ellipsoid, m.
    heading : float
        True heading, rad clockwise from north.
    speed : float
        Speed along the path with respect to the Earth, m/s (no wind: air
        speed equals ground speed in level flight).
    pitch : float
        Initial flight-path angle, rad.
    """

    latitude: float
    longitude: float
    altitude: float = 0.0
    heading: float = 0.0
    speed: float = 0.0
    pitch: float = 0.0

    def __post_init__(self) -> None:
        if not abs(self.latitude) < math.pi / 2:
            raise InputError("latitude must lie strictly between -90 and 90 deg "
                             f"(got {math.degrees(self.latitude):g} deg)",
                             where="start", key="latitude")
        if self.speed < 0:
            raise InputError(f"speed must be >= 0 (got {self.speed:g} m/s)",
                             where="start", key="speed")
        if not abs(self.pitch) < math.pi / 2:
            raise InputError("pitch must lie strictly between -90 and 90 deg",
                             where="start", key="pitch")


@dataclass(frozen=True)
class Segment:
    """One segment of a mission (SI units).

    Attributes
    ----------
    duration : float
        s, > 0.
    maneuver : str
        One of :data:`MANEUVERS`.
    angle : float
        Change of flight-path angle (pitch), heading (turn) or roll (roll), or
        the heading amplitude (sturn); rad, signed.
    normal_acceleration : float
        m/s^2, > 0 for pitch, turn and sturn; 0 otherwise.
    path_acceleration : float
        Along the path, through the whole segment, m/s^2, signed.
    roll_rate : float
        rad/s, > 0, for roll only.
    cycles : int
        Full periods of an sturn.
    label : str
        Free text shown in reports.
    """

    duration: float
    maneuver: str = "straight"
    angle: float = 0.0
    normal_acceleration: float = 0.0
    path_acceleration: float = 0.0
    roll_rate: float = 0.0
    cycles: int = 1
    label: str = ""

    def __post_init__(self) -> None:
        if self.maneuver not in MANEUVERS:
            raise InputError(f"unknown maneuver {self.maneuver!r}; expected one of "
                             f"{', '.join(MANEUVERS)}", key="maneuver")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise InputError(f"duration must be positive (got {self.duration:g} s)",
                             key="duration")
        curved = self.maneuver in ("pitch", "turn", "sturn")
        if curved and not self.normal_acceleration > 0:
            raise InputError(f"a {self.maneuver} needs a positive normal acceleration "
                             f"(got {self.normal_acceleration:g} m/s^2)",
                             key="normal_acceleration")
        if not curved and self.normal_acceleration != 0:
            raise InputError(f"a {self.maneuver} has no normal acceleration "
                             f"(got {self.normal_acceleration:g} m/s^2)",
                             key="normal_acceleration")
        if self.maneuver != "straight" and self.angle == 0:
            raise InputError(f"a {self.maneuver} needs a nonzero angle", key="angle")
        if self.maneuver == "straight" and self.angle != 0:
            raise InputError("a straight segment has no angle", key="angle")
        if self.maneuver == "roll" and not self.roll_rate > 0:
            raise InputError(f"a roll needs a positive roll_rate (got {self.roll_rate:g})",
                             key="roll_rate")
        if self.maneuver != "roll" and self.roll_rate != 0:
            raise InputError(f"roll_rate applies to a roll only, not a {self.maneuver}",
                             key="roll_rate")
        if self.maneuver == "pitch" and not abs(self.angle) < math.pi / 2:
            raise InputError("a pitch change must be less than 90 deg", key="angle")
        if self.maneuver == "sturn" and not abs(self.angle) < math.pi / 2:
            raise InputError("an sturn amplitude must be less than 90 deg", key="angle")
        if self.maneuver == "sturn" and not (isinstance(self.cycles, int) and self.cycles >= 1):
            raise InputError(f"cycles must be a whole number >= 1 (got {self.cycles!r})",
                             key="cycles")


@dataclass(frozen=True)
class Mission:
    """A flight: a start state, segments flown in order, and the Earth model.

    ``turn_roll_rate`` (rad/s) sets how fast turns roll in and out: the normal
    acceleration ramps linearly over atan(a_n / (g0 cos gamma)) / turn_roll_rate
    seconds at both ends of every turn (PROFGEN's roll rate), so that the
    attitude is continuous and fully described by the body rates.
    """

    name: str
    start: Start
    segments: tuple[Segment, ...]
    earth: Ellipsoid = WGS84
    turn_roll_rate: float = math.radians(10.0)
    description: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not self.turn_roll_rate > 0:
            raise InputError(f"turn_roll_rate must be positive (got {self.turn_roll_rate:g})",
                             source=self.source or None, where="[mission]",
                             key="turn_roll_rate")
        if not self.segments:
            raise InputError("a mission needs at least one segment", source=self.source or None,
                             key="segment")

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return math.fsum(s.duration for s in self.segments)
