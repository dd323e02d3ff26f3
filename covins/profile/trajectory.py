"""The sampled trajectory: what every error model is driven by."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covins.earth import Ellipsoid, earth_rate_enu, normal_gravity, transport_rate_enu

__all__ = ["Trajectory"]


@dataclass(frozen=True)
class Trajectory:
    """Kinematics of a flight at an array of N times, SI units.

    Attributes
    ----------
    time : ndarray, shape (N,)
        s from mission start.
    lat, lon, alt : ndarray, shape (N,)
        Geodetic latitude and longitude (rad), altitude above the ellipsoid (m).
    vel_enu : ndarray, shape (N, 3)
        Velocity with respect to the Earth, east-north-up, m/s.
    roll, pitch, yaw : ndarray, shape (N,)
        Euler angles body (FRD) from NED, rad; yaw is the true heading in
        [0, 2 pi).
    roll_rate, pitch_rate, yaw_rate : ndarray, shape (N,)
        Their time derivatives, rad/s.
    c_bn : ndarray, shape (N, 3, 3)
        C_b^n, body (FRD) to ENU.
    accel_enu : ndarray, shape (N, 3)
        Rate of change of the ENU velocity components, m/s^2.
    f_n, f_b : ndarray, shape (N, 3)
        Specific force in ENU and in body axes, m/s^2:
        f^n = v' + (2 Omega_ie^n + omega_en^n) x v - g^n.
    omega_ib_b : ndarray, shape (N, 3)
        Body angular rate with respect to inertial space, body axes, rad/s:
        C_n^b (Omega_ie^n + omega_en^n) + omega_nb^b.
    segment : ndarray of int, shape (N,)
        Index (0-based) of the segment each sample lies in.
    earth : Ellipsoid
    """

    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    vel_enu: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    roll_rate: np.ndarray
    pitch_rate: np.ndarray
    yaw_rate: np.ndarray
    c_bn: np.ndarray
    accel_enu: np.ndarray
    f_n: np.ndarray
    f_b: np.ndarray
    omega_ib_b: np.ndarray
    segment: np.ndarray
    earth: Ellipsoid

    def __len__(self) -> int:
        return self.time.shape[0]

    @property
    def ground_speed(self) -> np.ndarray:
        """Horizontal speed sqrt(v_E^2 + v_N^2), m/s."""
        return np.hypot(self.vel_enu[:, 0], self.vel_enu[:, 1])

    @property
    def speed(self) -> np.ndarray:
        """Speed along the path |v|, m/s (true air speed: no wind)."""
        return np.linalg.norm(self.vel_enu, axis=1)

    @property
    def omega_ie_n(self) -> np.ndarray:
        """Earth rate in ENU, rad/s, shape (N, 3)."""
        return earth_rate_enu(self.earth, self.lat)

    @property
    def omega_en_n(self) -> np.ndarray:
        """Transport rate in ENU, rad/s, shape (N, 3)."""
        return transport_rate_enu(self.earth, self.lat, self.alt, self.vel_enu)

    @property
    def gravity(self) -> np.ndarray:
        """Magnitude of normal gravity at each sample, m/s^2."""
        return normal_gravity(self.earth, self.lat, self.alt)
