"""The 9-state navigation error core (phi-angle form, ENU, spherical Earth).

State (all in the true local-level frame, SI)::

    lon, lat, alt     longitude and latitude errors (rad), altitude error (m)
    vel_e, vel_n, vel_u   velocity errors (m/s)
    tilt_e, tilt_n, tilt_u   attitude errors phi (rad)

Error definitions (computed minus true): dx = x~ - x, and
C~_b^n = (I - [phi x]) C_b^n. The sensors measure f~ = f + df, w~ = w + dw.
With r = R + h, Omega_ie^n = Omega (0, cos L, sin L),
omega_en^n = (-v_N / r, v_E / r, v_E tan L / r), omega_in = Omega_ie + omega_en,
the linearised mechanization (Britting 1971; Titterton and Weston ch. 12;
the seed's Fig. 1 and XSDOT) is

    lon' = v_E tan L sec L / r dL - v_E sec L / r^2 dh + sec L / r dv_E
    lat' = -v_N / r^2 dh + dv_N / r
    alt' = dv_U                                         (- k1 e, baro loop)
    dv'  = f^n x phi + C_b^n df - (2 Omega_ie + omega_en) x dv
           + v x (2 dOmega_ie + domega_en) + (0, 0, 2 g / r dh)   (- k2 e)
    phi' = -omega_in x phi + dOmega_ie + domega_en - C_b^n dw

with dOmega_ie = Omega (0, -sin L, cos L) dL and
domega_en = d omega_en / d(L, h, v) applied to (dL, dh, dv). The gravity
of the mechanization is radial, g(h) = g0 R^2 / r^2, hence the 2 g / r
gradient. The seed's code has +C dw: its gyro states carry the opposite sign
(a convention for zero-mean states, MODEL.md section 3).

Baro-inertial loop (seed Eqs. 4-8; MODEL.md section 5), e = dh - dh_baro:

- second order: alt' -= k1 e, dv_U' -= k2 e;
- third order: also dv_U' -= da and da' = k3 e with an added state
  ``baro_accel`` (Widnall and Sinha 1980: k1, k2, k3 = 3w, 3w^2, w^3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from covins.errors import InputError
from covins.frames import skew
from covins.models.states import ErrorState

__all__ = ["SphericalEarth", "SEED_EARTH", "BaroLoop", "CORE_STATES", "core_states",
           "core_dynamics", "Drive", "schuler_frequency"]

_FT = 0.3048


@dataclass(frozen=True)
class SphericalEarth:
    """Constants of the error model's spherical Earth (SI).

    Defaults are the seed's Table 2: R = 20,925,640 ft, g = 32.12698510 ft/s^2,
    Omega = 7.2921151e-5 rad/s. (The seed's code also uses g = 32.0881576 ft/s^2
    in places; covins keeps Table 2.)
    """

    radius: float = 20925640.0 * _FT
    gravity: float = 32.12698510 * _FT
    earth_rate: float = 7.2921151e-5

    def __post_init__(self) -> None:
        if not (self.radius > 0 and self.gravity > 0 and self.earth_rate >= 0):
            raise InputError(f"earth constants must be positive, got {self}", key="earth")


SEED_EARTH = SphericalEarth()


@dataclass(frozen=True)
class BaroLoop:
    """Baro-inertial vertical loop: order 0 (none), 2 or 3, gains k1 (1/s), k2 (1/s^2), k3 (1/s^3)."""

    order: int = 2
    k1: float = 3e-2
    k2: float = 3e-4
    k3: float = 0.0

    def __post_init__(self) -> None:
        if self.order not in (0, 2, 3):
            raise InputError(f"baro loop order must be 0, 2 or 3 (got {self.order!r})",
                             key="baro_loop")
        if self.order == 3 and not self.k3 > 0:
            raise InputError("a third-order baro loop needs k3 > 0", key="k3")
        if self.order >= 2 and not (self.k1 > 0 and self.k2 > 0):
            raise InputError("baro loop gains k1, k2 must be positive", key="k1")

    @classmethod
    def triple_pole(cls, w: float) -> BaroLoop:
        """Third-order loop with gains 3w, 3w^2, w^3 (a triple pole at -w, 2g/R aside)."""
        return cls(order=3, k1=3 * w, k2=3 * w * w, k3=w**3)


CORE_STATES = ("lon", "lat", "alt", "vel_e", "vel_n", "vel_u", "tilt_e", "tilt_n", "tilt_u")
_UNITS = ("arcmin", "arcmin", "ft", "ft/s", "ft/s", "ft/s", "arcmin", "arcmin", "arcmin")


def core_states(baro: BaroLoop, sigma0: dict[str, float] | None = None) -> tuple[ErrorState, ...]:
    """The core's states (9, or 10 with a third-order baro loop)."""
    sigma0 = sigma0 or {}
    states = [ErrorState(f"core.{n}", u, sigma0.get(n, 0.0), "dynamic")
              for n, u in zip(CORE_STATES, _UNITS)]
    if baro.order == 3:
        states.append(ErrorState("core.baro_accel", "micro-g", sigma0.get("baro_accel", 0.0),
                                 "dynamic"))
    return tuple(states)


@dataclass(frozen=True)
class Drive:
    """What the error model needs from the trajectory at N times (SI).

    Attributes
    ----------
    time, lat, alt, ground_speed : ndarray (N,)
    vel : ndarray (N, 3)
        True ENU velocity.
    f_n : ndarray (N, 3)
        Specific force in ENU.
    c_sn : ndarray (N, 3, 3)
        Sensor axes to ENU, C_s^n = C_b^n C_s^b.
    f_s, w_s : ndarray (N, 3)
        Specific force and angular rate w.r.t. inertial space in sensor axes.
    f2_dc : ndarray (3,)
        Constant parts added to the specific-force products (f_y f_z, f_x f_z,
        f_x f_y) of the anisoelastic terms: the rectified vibration
        sum_i A_ai A_bi cos(alpha_ai - alpha_bi) / 2 for fixed phases, m^2/s^4.
    """

    time: np.ndarray
    lat: np.ndarray
    alt: np.ndarray
    ground_speed: np.ndarray
    vel: np.ndarray
    f_n: np.ndarray
    c_sn: np.ndarray
    f_s: np.ndarray
    w_s: np.ndarray
    f2_dc: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_trajectory(cls, traj, c_sb: np.ndarray, f2_dc=(0.0, 0.0, 0.0)) -> Drive:
        """Sensor-frame quantities from a :class:`~covins.profile.Trajectory`."""
        c_sn = traj.c_bn @ c_sb
        c_bs = c_sb.T
        return cls(time=traj.time, lat=traj.lat, alt=traj.alt,
                   ground_speed=traj.ground_speed, vel=traj.vel_enu, f_n=traj.f_n,
                   c_sn=c_sn, f_s=traj.f_b @ c_bs.T, w_s=traj.omega_ib_b @ c_bs.T,
                   f2_dc=np.asarray(f2_dc, dtype=float))

    def __len__(self) -> int:
        return self.time.shape[0]


def _rates(drive: Drive, earth: SphericalEarth):
    """omega_ie, omega_en and their partials with respect to L, h, v (N, 3[, 3])."""
    lat, r = drive.lat, earth.radius + drive.alt
    v_e, v_n = drive.vel[:, 0], drive.vel[:, 1]
    tan, sec2 = np.tan(lat), 1.0 / np.cos(lat) ** 2
    zero = np.zeros_like(lat)
    om = earth.earth_rate
    w_ie = om * np.stack([zero, np.cos(lat), np.sin(lat)], -1)
    w_en = np.stack([-v_n / r, v_e / r, v_e * tan / r], -1)
    dw_ie_dlat = om * np.stack([zero, -np.sin(lat), np.cos(lat)], -1)
    dw_en_dlat = np.stack([zero, zero, v_e * sec2 / r], -1)
    dw_en_dh = np.stack([v_n / r**2, -v_e / r**2, -v_e * tan / r**2], -1)
    dw_en_dv = np.zeros((lat.size, 3, 3))
    dw_en_dv[:, 1, 0] = 1.0 / r          # d omega_N / d v_E
    dw_en_dv[:, 2, 0] = tan / r          # d omega_U / d v_E
    dw_en_dv[:, 0, 1] = -1.0 / r         # d omega_E / d v_N
    return w_ie, w_en, dw_ie_dlat, dw_en_dlat, dw_en_dh, dw_en_dv


def core_dynamics(drive: Drive, earth: SphericalEarth, baro: BaroLoop) -> np.ndarray:
    """F of the core at every sample, shape (N, n_c, n_c) with n_c = 9 or 10.

    Rows and columns follow :data:`CORE_STATES` (then ``baro_accel``); the
    equations are in the module docstring.
    """
    n = len(drive)
    nc = 10 if baro.order == 3 else 9
    F = np.zeros((n, nc, nc))
    lat, r = drive.lat, earth.radius + drive.alt
    v_e, v_n = drive.vel[:, 0], drive.vel[:, 1]
    sec, tan = 1.0 / np.cos(lat), np.tan(lat)
    w_ie, w_en, dw_ie_dlat, dw_en_dlat, dw_en_dh, dw_en_dv = _rates(drive, earth)
    LAT, ALT = 1, 2
    VEL, ATT = slice(3, 6), slice(6, 9)

    # position rows
    F[:, 0, 1] = v_e * tan * sec / r
    F[:, 0, 2] = -v_e * sec / r**2
    F[:, 0, 3] = sec / r
    F[:, 1, 2] = -v_n / r**2
    F[:, 1, 4] = 1.0 / r
    F[:, 2, 5] = 1.0

    # velocity rows: v x (2 dOmega_ie + domega_en) is [v x] applied to the partials
    v_x = skew(drive.vel)
    F[:, VEL, LAT] = np.einsum("nij,nj->ni", v_x, 2 * dw_ie_dlat + dw_en_dlat)
    F[:, VEL, ALT] = np.einsum("nij,nj->ni", v_x, dw_en_dh)
    g_h = earth.gravity * (earth.radius / r) ** 2
    F[:, 5, ALT] += 2 * g_h / r
    F[:, VEL, VEL] = -skew(2 * w_ie + w_en) + v_x @ dw_en_dv
    F[:, VEL, ATT] = skew(drive.f_n)

    # attitude rows
    F[:, ATT, LAT] = dw_ie_dlat + dw_en_dlat
    F[:, ATT, ALT] = dw_en_dh
    F[:, ATT, VEL] = dw_en_dv
    F[:, ATT, ATT] = -skew(w_ie + w_en)

    if baro.order >= 2:
        F[:, 2, ALT] -= baro.k1
        F[:, 5, ALT] -= baro.k2
    if baro.order == 3:
        F[:, 5, 9] = -1.0
        F[:, 9, ALT] = baro.k3
    return F


def schuler_frequency(earth: SphericalEarth) -> float:
    """omega_s = sqrt(g / R), rad/s."""
    return math.sqrt(earth.gravity / earth.radius)
