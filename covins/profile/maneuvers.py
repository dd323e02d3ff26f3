"""Closed-form kinematics of one flight phase.

A segment is flown as a few *phases*: the maneuver (a turn as roll-in,
steady turn and roll-out), then, if time is left, straight flight. Within a
phase every angle is a closed-form function of the time tau since the phase
began, with speed V = V0 + a_p tau and a normal acceleration linear in time,
a_n(tau) = a0 + j tau (j = 0 except while rolling into or out of a turn):

- pitch: gamma' = s a_n / V;
- turn: psi' = s a_n / (V cos gamma);
- sturn: psi = psi0 + A (1 - cos w tau), a sinusoidal heading change that
  starts and ends at zero heading rate (so the bank does not step);
- roll: roll offset r0 + s p tau;

with s = +1 or -1 the direction, and both angle integrals given by
:func:`accel_integral`. The coordinated bank is tan(phi_b) = V psi' / g0
(= a_n / (g0 cos gamma) in a turn), with g0 standard gravity: the bank of a
turn with normal load a_n, fixed by the maneuver rather than by local gravity
and Earth rotation, as in PROFGEN. Its rate is
phi_b' = g0 (V' psi' + V psi'') / (g0^2 + (V psi')^2).

Every angle is continuous in time, so the body rates are the whole story of
the attitude: integrating w_ib^b reproduces C_b^n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["STANDARD_GRAVITY", "Phase", "Kinematics", "accel_integral"]

#: Standard gravity g0, m/s^2 (the "g" of normal and path accelerations).
STANDARD_GRAVITY = 9.80665


def _x_minus_log1p(x):
    """x - ln(1 + x), accurate also for small |x| (series below 1e-2)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 1e-2
    xs = np.where(small, x, 0.0)
    series = sum((-1) ** k * xs**k / k for k in range(2, 12))
    return np.where(small, series, x - np.log1p(np.where(small, 0.0, x)))


def accel_integral(tau, speed0: float, path_acc: float, a0: float, jerk: float = 0.0):
    """Closed form of int_0^tau (a0 + j u) / (V0 + a_p u) du, rad.

    With x = a_p tau / V0 (a_p != 0):

        (a0 / a_p) ln(1 + x) + (j V0 / a_p^2) (x - ln(1 + x)),

    and (a0 tau + j tau^2 / 2) / V0 when a_p = 0.
    """
    tau = np.asarray(tau, dtype=float)
    if path_acc == 0.0:
        return (a0 * tau + 0.5 * jerk * tau**2) / speed0
    x = path_acc * tau / speed0
    return (a0 / path_acc) * np.log1p(x) + (jerk * speed0 / path_acc**2) * _x_minus_log1p(x)


@dataclass(frozen=True)
class Kinematics:
    """Speed, Euler angles and their rates at an array of phase times."""

    speed: np.ndarray
    speed_rate: np.ndarray
    pitch: np.ndarray
    pitch_rate: np.ndarray
    heading: np.ndarray
    heading_rate: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray


@dataclass(frozen=True)
class Phase:
    """One smooth piece of a flight: a maneuver or straight flight.

    Attributes
    ----------
    t0, t1 : float
        Start and end, s from mission start.
    segment : int
        Index of the segment (0-based) the phase belongs to.
    kind : str
        ``straight``, ``pitch``, ``turn``, ``sturn`` or ``roll``.
    speed0, path_acc : float
        Speed at t0 (m/s) and path acceleration (m/s^2).
    pitch0, heading0, roll0 : float
        Flight-path angle, heading and roll offset at t0, rad.
    sign : float
        +1 or -1: direction of the maneuver.
    normal_acc, jerk : float
        Normal acceleration a0 at t0 (m/s^2) and its rate j (m/s^3): pitch, turn.
    amplitude, omega : float
        sturn half heading change A (rad, signed) and angular frequency (rad/s).
    roll_rate : float
        rad/s (roll).
    """

    t0: float
    t1: float
    segment: int
    kind: str
    speed0: float
    path_acc: float
    pitch0: float
    heading0: float
    roll0: float
    sign: float = 1.0
    normal_acc: float = 0.0
    jerk: float = 0.0
    amplitude: float = 0.0
    omega: float = 0.0
    roll_rate: float = 0.0

    def kinematics(self, tau) -> Kinematics:
        """Closed-form speed, angles and rates at phase times ``tau`` (s)."""
        tau = np.asarray(tau, dtype=float)
        zero, one = np.zeros_like(tau), np.ones_like(tau)
        speed = self.speed0 + self.path_acc * tau
        speed_rate = self.path_acc * one
        pitch, pitch_rate = self.pitch0 * one, zero
        heading, heading_rate, heading_acc = self.heading0 * one, zero, zero
        offset, offset_rate = self.roll0 * one, zero
        if self.kind == "pitch":
            theta = accel_integral(tau, self.speed0, self.path_acc, self.normal_acc)
            pitch = self.pitch0 + self.sign * theta
            pitch_rate = self.sign * self.normal_acc / speed
        elif self.kind == "turn":
            s_cos = self.sign / math.cos(self.pitch0)
            a_n = self.normal_acc + self.jerk * tau
            heading = self.heading0 + s_cos * accel_integral(
                tau, self.speed0, self.path_acc, self.normal_acc, self.jerk)
            heading_rate = s_cos * a_n / speed
            heading_acc = s_cos * (self.jerk - a_n * self.path_acc / speed) / speed
        elif self.kind == "sturn":
            wt = self.omega * tau
            heading = self.heading0 + self.amplitude * (1 - np.cos(wt))
            heading_rate = self.amplitude * self.omega * np.sin(wt)
            heading_acc = self.amplitude * self.omega**2 * np.cos(wt)
        elif self.kind == "roll":
            offset = self.roll0 + self.sign * self.roll_rate * tau
            offset_rate = self.sign * self.roll_rate * one
        g0 = STANDARD_GRAVITY
        lateral = speed * heading_rate  # V psi' = a_lat / cos(gamma)
        bank = np.arctan(lateral / g0)
        bank_rate = g0 * (speed_rate * heading_rate + speed * heading_acc) / (g0**2 + lateral**2)
        return Kinematics(speed, speed_rate, pitch, pitch_rate, heading, heading_rate,
                          bank + offset, bank_rate + offset_rate)

    def end_state(self) -> Kinematics:
        """Kinematics at t1, carried into the next phase."""
        return self.kinematics(np.array([self.t1 - self.t0]))

    def end_roll_offset(self) -> float:
        """Roll offset at t1 (the coordinated bank does not carry over)."""
        if self.kind == "roll":
            return self.roll0 + self.sign * self.roll_rate * (self.t1 - self.t0)
        return self.roll0
