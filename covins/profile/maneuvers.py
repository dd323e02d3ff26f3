"""Closed-form kinematics of one flight phase.

A segment is flown as one or two *phases*: the maneuver, then (if time is
left) straight flight. Within a phase every angle is a closed-form function
of the time tau since the phase began, with speed V = V0 + a_p tau:

- pitch: gamma' = s a_n / V, so gamma = gamma0 + s (a_n / a_p) ln(1 + a_p tau / V0)
  (gamma0 + s a_n tau / V0 when a_p = 0);
- turn: psi' = s a_n / (V cos gamma), the same integral divided by cos gamma;
- sturn: psi = psi0 + A sin(w tau);
- roll: roll offset r0 + s p tau.

The coordinated bank is tan(phi_b) = V psi' / g0 (= a_n / (g0 cos gamma) in
a turn), with g0 standard gravity: the bank of a turn with normal load
a_n in level flight, fixed by the maneuver rather than by local gravity and
Earth rotation, as in PROFGEN. Its rate is
phi_b' = g0 (V' psi' + V psi'') / (g0^2 + (V psi')^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["STANDARD_GRAVITY", "Phase", "Kinematics", "turning_time", "turned_angle"]

#: Standard gravity g0, m/s^2 (the "g" of normal and path accelerations).
STANDARD_GRAVITY = 9.80665


def turned_angle(tau, speed0: float, path_acc: float, normal_acc: float):
    """Integral of a_n / V over [0, tau] with V = V0 + a_p tau, rad.

    theta(tau) = (a_n / a_p) ln(1 + a_p tau / V0), or a_n tau / V0 if a_p = 0.
    """
    if path_acc == 0.0:
        return normal_acc * np.asarray(tau) / speed0
    return (normal_acc / path_acc) * np.log1p(path_acc * np.asarray(tau) / speed0)


def turning_time(theta: float, speed0: float, path_acc: float, normal_acc: float) -> float:
    """Time for :func:`turned_angle` to reach ``theta`` > 0, s.

    tau = V0 (exp(a_p theta / a_n) - 1) / a_p, or V0 theta / a_n if a_p = 0.
    """
    if path_acc == 0.0:
        return speed0 * theta / normal_acc
    return speed0 * math.expm1(path_acc * theta / normal_acc) / path_acc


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
    normal_acc : float
        m/s^2 (pitch, turn, sturn).
    amplitude, omega : float
        sturn heading amplitude (rad) and angular frequency (rad/s).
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
            theta = turned_angle(tau, self.speed0, self.path_acc, self.normal_acc)
            pitch = self.pitch0 + self.sign * theta
            pitch_rate = self.sign * self.normal_acc / speed
        elif self.kind == "turn":
            cos_g = math.cos(self.pitch0)
            theta = turned_angle(tau, self.speed0, self.path_acc, self.normal_acc)
            heading = self.heading0 + self.sign * theta / cos_g
            heading_rate = self.sign * self.normal_acc / (speed * cos_g)
            heading_acc = -heading_rate * self.path_acc / speed
        elif self.kind == "sturn":
            wt = self.omega * tau
            heading = self.heading0 + self.amplitude * np.sin(wt)
            heading_rate = self.amplitude * self.omega * np.cos(wt)
            heading_acc = -self.amplitude * self.omega**2 * np.sin(wt)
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
