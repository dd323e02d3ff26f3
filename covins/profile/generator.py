"""Fly a mission: phases in closed form, position by high-accuracy integration.

The angles and speed of every phase are closed-form functions of time
(:mod:`covins.profile.maneuvers`). The geodetic position follows from the
position rates over the ellipsoid,

    L' = v_N / (M + h),   lambda' = v_E / ((N + h) cos L),   h' = v_U,

with M, N the meridian and transverse radii of curvature. These depend on L,
so the position is integrated phase by phase with an explicit Runge-Kutta
method of order 8 (Dormand-Prince DOP853, Hairer, Norsett and Wanner,
*Solving Ordinary Differential Equations I*, 1993) at a relative tolerance of
1e-13, and its dense output gives the position at any time. A phase starts
where the last one ended, so its integrand is smooth (C-infinity) throughout.

Everything else at a sample follows in closed form from the phase kinematics
and the position: velocity, its rate, C_b^n, specific force and body rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from covins.earth import (earth_rate_enu, meridian_radius, normal_gravity,
                          transport_rate_enu, transverse_radius)
from covins.errors import InputError
from covins.frames import dcm_body_to_enu, euler_rates_to_body_rates
from covins.profile.maneuvers import STANDARD_GRAVITY, Kinematics, Phase, accel_integral
from covins.profile.mission import Mission, Segment
from covins.profile.trajectory import Trajectory

__all__ = ["Flight", "fly", "plan_phases"]

_RTOL = 1e-13
_ATOL = np.array([1e-16, 1e-16, 1e-9])  # rad, rad, m: about 1e-9 m on the changes


def _velocity_enu(kin: Kinematics) -> np.ndarray:
    """v = V (cos g sin psi, cos g cos psi, sin g), shape (N, 3)."""
    cg = np.cos(kin.pitch)
    return kin.speed[:, None] * np.stack(
        [cg * np.sin(kin.heading), cg * np.cos(kin.heading), np.sin(kin.pitch)], axis=-1)


def _accel_enu(kin: Kinematics) -> np.ndarray:
    """v' = V' u + V (gamma' du/dgamma + psi' du/dpsi), shape (N, 3)."""
    sg, cg = np.sin(kin.pitch), np.cos(kin.pitch)
    sp, cp = np.sin(kin.heading), np.cos(kin.heading)
    u = np.stack([cg * sp, cg * cp, sg], axis=-1)
    du_dg = np.stack([-sg * sp, -sg * cp, cg], axis=-1)
    du_dp = np.stack([cg * cp, -cg * sp, np.zeros_like(cg)], axis=-1)
    return (kin.speed_rate[:, None] * u
            + kin.speed[:, None] * (kin.pitch_rate[:, None] * du_dg
                                    + kin.heading_rate[:, None] * du_dp))


def plan_phases(mission: Mission) -> list[Phase]:
    """Split every segment into its maneuver phases and its straight remainder.

    Raises
    ------
    InputError
        If a maneuver cannot start (zero speed) or cannot complete inside its
        segment, or the speed would become negative. The error names the
        segment and the key.
    """
    start = mission.start
    t, speed, pitch, heading, roll = 0.0, start.speed, start.pitch, start.heading, 0.0
    phases: list[Phase] = []
    for index, seg in enumerate(mission.segments):
        where = f"segment {index + 1}"
        try:
            pieces = _maneuver_phases(seg, index, t, speed, pitch, heading, roll,
                                      mission.turn_roll_rate)
        except InputError as exc:
            raise exc.located(source=mission.source or None, where=where) from None
        t_end = t + seg.duration
        t_straight = pieces[-1].t1 if pieces else t
        if pieces:
            end = pieces[-1].end_state()
            speed, pitch = float(end.speed[0]), float(end.pitch[0])
            heading, roll = float(end.heading[0]), pieces[-1].end_roll_offset()
        if t_end - t_straight > 1e-9 * max(1.0, seg.duration):
            pieces.append(Phase(t_straight, t_end, index, "straight", speed,
                                seg.path_acceleration, pitch, heading, roll))
        elif pieces:  # the maneuver fills the segment
            pieces[-1] = replace(pieces[-1], t1=t_end)
        end_speed = speed + seg.path_acceleration * (t_end - t_straight)
        if end_speed < -1e-9:
            raise InputError(
                f"the path acceleration {seg.path_acceleration:g} m/s^2 would make the "
                f"speed negative before the segment ends", source=mission.source or None,
                where=where, key="path_acceleration")
        phases.extend(pieces)
        t, speed = t_end, max(end_speed, 0.0)
    return phases


def _maneuver_phases(seg: Segment, index: int, t: float, speed: float, pitch: float,
                     heading: float, roll: float, turn_roll_rate: float) -> list[Phase]:
    """The maneuver part of a segment as a list of phases (empty for straight)."""
    if seg.maneuver == "straight":
        return []
    sign = math.copysign(1.0, seg.angle)
    if seg.maneuver in ("pitch", "turn", "sturn") and speed <= 0:
        raise InputError(f"a {seg.maneuver} needs a positive speed at the start of the "
                         f"segment (got {speed:g} m/s)", key="maneuver")
    first = Phase(t, t, index, seg.maneuver, speed, seg.path_acceleration, pitch, heading,
                  roll, sign)
    if seg.maneuver == "pitch":
        target = pitch + seg.angle
        if not abs(target) < math.pi / 2:
            raise InputError(f"the pitch change would take the flight-path angle to "
                             f"{math.degrees(target):g} deg", key="angle")
        a_n, a_p = seg.normal_acceleration, seg.path_acceleration
        theta = abs(seg.angle)
        # inverse of accel_integral with j = 0; with a_p < 0 it stays below
        # V0 / |a_p|, so the maneuver completes before the speed could vanish
        duration = (speed * theta / a_n if a_p == 0 else
                    speed * math.expm1(a_p * theta / a_n) / a_p)
        _check_fits(duration, seg)
        return [replace(first, t1=t + duration, normal_acc=a_n)]
    if seg.maneuver == "turn":
        phases = _turn_phases(first, seg, turn_roll_rate)
        _check_fits(phases[-1].t1 - t, seg)
        return phases
    if seg.maneuver == "sturn":
        amplitude = seg.angle / 2
        omega = seg.normal_acceleration / (speed * math.cos(pitch) * abs(amplitude))
        duration = seg.cycles * 2 * math.pi / omega
        _check_fits(duration, seg)
        return [replace(first, t1=t + duration, normal_acc=seg.normal_acceleration,
                        amplitude=amplitude, omega=omega)]
    duration = abs(seg.angle) / seg.roll_rate  # roll
    _check_fits(duration, seg, key="roll_rate")
    return [replace(first, t1=t + duration, roll_rate=seg.roll_rate)]


def _turn_phases(first: Phase, seg: Segment, roll_rate: float) -> list[Phase]:
    """Roll-in, steady turn and roll-out through the heading change of a turn.

    The normal acceleration ramps linearly from 0 to a_n over the roll time
    tau_r = atan(a_n / (g0 cos gamma)) / roll_rate, holds, and ramps back,
    so the bank is continuous. The steady time t_c makes the heading change
    exact: sum of the accel_integral of the three pieces = |dpsi| cos gamma
    (t_c = |dpsi| V0 cos gamma / a_n - tau_r in closed form when a_p = 0;
    by Brent's method otherwise). A heading change too small for the ramps is
    flown as roll-in then roll-out with the same ramp slope and a lower peak.
    """
    a_n, a_p, v0 = seg.normal_acceleration, seg.path_acceleration, first.speed0
    theta = abs(seg.angle) * math.cos(first.pitch0)
    tau_r = math.atan(a_n / (STANDARD_GRAVITY * math.cos(first.pitch0))) / roll_rate
    jerk = a_n / tau_r

    def swept(ramp: float, steady: float) -> float:
        peak = jerk * ramp
        v1 = v0 + a_p * ramp
        v2 = v1 + a_p * steady
        return float(accel_integral(ramp, v0, a_p, 0.0, jerk)
                     + accel_integral(steady, v1, a_p, peak)
                     + accel_integral(ramp, v2, a_p, peak, -jerk))

    def speed_left(duration: float) -> float:
        return v0 + a_p * duration

    if swept(tau_r, 0.0) >= theta:
        ramp, steady = brentq(lambda r: swept(r, 0.0) - theta, 0.0, tau_r, xtol=1e-14,
                              rtol=4 * np.finfo(float).eps), 0.0
    elif a_p == 0.0:
        ramp, steady = tau_r, theta * v0 / a_n - tau_r
    else:
        upper = max(theta * v0 / a_n, 1.0)
        while swept(tau_r, upper) < theta:
            upper *= 2
            if upper > 1e3 * seg.duration or speed_left(2 * tau_r + upper) <= 0:
                raise InputError("the speed would reach zero before the turn completes",
                                 key="path_acceleration")
        ramp, steady = tau_r, brentq(lambda c: swept(tau_r, c) - theta, 0.0, upper,
                                     xtol=1e-13, rtol=4 * np.finfo(float).eps)
    if speed_left(2 * ramp + steady) <= 0:
        raise InputError("the speed would reach zero before the turn completes",
                         key="path_acceleration")
    pieces = [replace(first, t1=first.t0 + ramp, normal_acc=0.0, jerk=jerk)]
    for a0, j, length in ((jerk * ramp, 0.0, steady), (jerk * ramp, -jerk, ramp)):
        if length <= 0:
            continue
        end = pieces[-1].end_state()
        t0 = pieces[-1].t1
        pieces.append(replace(first, t0=t0, t1=t0 + length, speed0=float(end.speed[0]),
                              heading0=float(end.heading[0]), normal_acc=a0, jerk=j))
    return pieces


def _check_fits(duration: float, seg: Segment, key: str = "normal_acceleration") -> None:
    if duration > seg.duration * (1 + 1e-12):
        raise InputError(
            f"the {seg.maneuver} needs {duration:.6g} s but the segment lasts "
            f"{seg.duration:g} s; raise the normal acceleration or the duration", key=key)


@dataclass(frozen=True)
class Flight:
    """A flown mission: its phases and the position along each of them.

    Use :meth:`sample` to get a :class:`~covins.profile.trajectory.Trajectory`
    at any times in [0, duration].
    """

    mission: Mission
    phases: tuple[Phase, ...]
    positions: tuple  # per phase: tau -> (lat, lon, alt), shape (3, n)

    @property
    def duration(self) -> float:
        return self.phases[-1].t1

    @property
    def segment_ends(self) -> np.ndarray:
        """End time of every segment, s."""
        return np.cumsum([s.duration for s in self.mission.segments])

    def sample(self, times, phase: int | None = None) -> Trajectory:
        """The trajectory at the given times (any order, s from mission start).

        At a phase boundary the sample takes the phase that begins there
        (accelerations are right-continuous); at the final time, the last.
        With ``phase`` given, every time is evaluated with that phase's closed
        forms (its one-sided values at its own ends), for integrators that
        step phase by phase.
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if times.ndim != 1:
            raise ValueError(f"times must be one-dimensional, got shape {times.shape}")
        if times.size and (times.min() < 0 or times.max() > self.duration * (1 + 1e-15)):
            raise ValueError(f"times must lie in [0, {self.duration:g}] s; got "
                             f"[{times.min():g}, {times.max():g}]")
        starts = np.array([p.t0 for p in self.phases])
        which = np.clip(np.searchsorted(starts, times, side="right") - 1, 0,
                        len(self.phases) - 1)
        if phase is not None:
            which = np.full(times.shape, phase)
        n = times.size
        fields = {k: np.empty(n) for k in Kinematics.__dataclass_fields__}
        position = np.empty((3, n))
        segment = np.empty(n, dtype=int)
        for k in np.unique(which):
            idx = np.nonzero(which == k)[0]
            phase = self.phases[k]
            tau = times[idx] - phase.t0
            kin = phase.kinematics(tau)
            for name in fields:
                fields[name][idx] = getattr(kin, name)
            position[:, idx] = self.positions[k](tau)
            segment[idx] = phase.segment
        kin = Kinematics(**fields)
        return _assemble(self.mission, times, position, kin, segment)


def _assemble(mission: Mission, times, position, kin: Kinematics, segment) -> Trajectory:
    earth = mission.earth
    lat, lon, alt = position
    vel = _velocity_enu(kin)
    accel = _accel_enu(kin)
    omega_ie = earth_rate_enu(earth, lat)
    omega_en = transport_rate_enu(earth, lat, alt, vel)
    gravity_n = np.zeros_like(vel)
    gravity_n[:, 2] = -normal_gravity(earth, lat, alt)
    f_n = accel + np.cross(2 * omega_ie + omega_en, vel) - gravity_n
    c_bn = dcm_body_to_enu(kin.roll, kin.pitch, kin.heading)
    f_b = np.einsum("nji,nj->ni", c_bn, f_n)  # C_n^b = (C_b^n)^T
    omega_nb_b = euler_rates_to_body_rates(kin.roll, kin.pitch, kin.roll_rate,
                                           kin.pitch_rate, kin.heading_rate)
    omega_ib_b = np.einsum("nji,nj->ni", c_bn, omega_ie + omega_en) + omega_nb_b
    lon = (lon + np.pi) % (2 * np.pi) - np.pi
    roll = (kin.roll + np.pi) % (2 * np.pi) - np.pi
    return Trajectory(
        time=times, lat=lat, lon=lon, alt=alt, vel_enu=vel, roll=roll,
        pitch=kin.pitch, yaw=kin.heading % (2 * np.pi), roll_rate=kin.roll_rate,
        pitch_rate=kin.pitch_rate, yaw_rate=kin.heading_rate, c_bn=c_bn,
        accel_enu=accel, f_n=f_n, f_b=f_b, omega_ib_b=omega_ib_b, segment=segment,
        earth=earth)


def _integrate_position(mission: Mission, phase: Phase, start):
    """Dense solution of the position over one phase (tau from 0).

    The integrated variables are the changes of latitude, longitude and
    altitude since the phase began, so that the error control (relative
    1e-13, absolute 1e-16 rad and 1e-9 m) does not depend on where on the
    Earth the phase is flown.
    """
    earth = mission.earth
    lat0, lon0, alt0 = start

    def rates(tau, dy):
        kin = phase.kinematics(np.array([tau]))
        lat, alt = lat0 + dy[0], alt0 + dy[2]
        cg = math.cos(kin.pitch[0])
        v_h = kin.speed[0] * cg
        v_e, v_n = v_h * math.sin(kin.heading[0]), v_h * math.cos(kin.heading[0])
        v_u = kin.speed[0] * math.sin(kin.pitch[0])
        return [v_n / (meridian_radius(earth, lat) + alt),
                v_e / ((transverse_radius(earth, lat) + alt) * math.cos(lat)), v_u]

    length = phase.t1 - phase.t0
    sol = solve_ivp(rates, (0.0, length), np.zeros(3), method="DOP853", rtol=_RTOL,
                    atol=_ATOL, dense_output=True)
    if not sol.success:  # pragma: no cover - smooth integrands do not fail
        raise RuntimeError(f"position integration failed in segment {phase.segment + 1}: "
                           f"{sol.message}")
    origin = np.array([lat0, lon0, alt0])

    def position(tau):
        return origin[:, None] + np.atleast_2d(sol.sol(tau).T).T

    return position, origin + sol.y[:, -1]


def fly(mission: Mission) -> Flight:
    """Fly a mission: plan its phases and integrate the position along them."""
    phases = plan_phases(mission)
    y = np.array([mission.start.latitude, mission.start.longitude, mission.start.altitude])
    positions = []
    for phase in phases:
        solution, y = _integrate_position(mission, phase, y)
        if not abs(y[0]) < math.pi / 2 - 1e-9:
            raise InputError("the flight reaches a pole, where the ENU frame is undefined",
                             source=mission.source or None, where=f"segment {phase.segment + 1}")
        positions.append(solution)
    return Flight(mission, tuple(phases), tuple(positions))
