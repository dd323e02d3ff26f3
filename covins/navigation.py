"""Nonlinear strapdown navigation equations in the local-level ENU frame.

The reference the linear error model is the Jacobian of, and the "truth" a
Monte Carlo with simulated IMU data navigates with. Given body specific force
f^b and angular rate w_ib^b (FRD axes):

    L'      = v_N / (M + h)
    lambda' = v_E / ((N + h) cos L)
    h'      = v_U - k1 e                                   e = h - h_baro
    v'      = C_b^n f^b - (2 Omega_ie^n + omega_en^n) x v + g^n + dg - (0, 0, k2 e + a)
    C_b^n'  = C_b^n [w_ib^b x] - [(Omega_ie^n + omega_en^n) x] C_b^n
    a'      = k3 e                                        (third-order loop only)

with omega_en^n = (-v_N / (M + h), v_E / (N + h), v_E tan L / (N + h)) and
g^n = (0, 0, -g(L, h)). Two Earths: the error model's sphere
(:class:`~covins.models.core.SphericalEarth`: M = N = R, g = g0 R^2 / (R + h)^2)
and an ellipsoid (:class:`~covins.earth.Ellipsoid`: its radii and normal
gravity, as the profile generator flies). Baro terms apply when a baro loop of
order 2 or 3 and a baro altitude are given.

:func:`navigate` integrates the equations with the classical fourth-order
Runge-Kutta method on a uniform grid, with the IMU data at the grid points
and midpoints, vectorised over any leading (run) dimensions, and restores the
orthonormality of C_b^n after each step (nearest rotation, by SVD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covins.earth import Ellipsoid, meridian_radius, normal_gravity, transverse_radius
from covins.frames import skew
from covins.models.core import BaroLoop, SphericalEarth

__all__ = ["NavState", "navigation_rates", "navigate", "nearest_rotation"]


@dataclass(frozen=True)
class NavState:
    """Navigation state; every field may carry leading dimensions (runs, times).

    Attributes
    ----------
    lon, lat, alt : ndarray (...)
    vel : ndarray (..., 3)
        ENU velocity, m/s.
    c_bn : ndarray (..., 3, 3)
        Body (FRD) to ENU.
    baro_accel : ndarray (...)
        Third-order baro loop's vertical acceleration correction, m/s^2.
    """

    lon: np.ndarray
    lat: np.ndarray
    alt: np.ndarray
    vel: np.ndarray
    c_bn: np.ndarray
    baro_accel: np.ndarray | float = 0.0

    def _combine(self, other: NavState, a: float) -> NavState:
        """self + a * other, field by field (other holds rates)."""
        return NavState(self.lon + a * other.lon, self.lat + a * other.lat,
                        self.alt + a * other.alt, self.vel + a * other.vel,
                        self.c_bn + a * other.c_bn, self.baro_accel + a * other.baro_accel)

    @classmethod
    def from_trajectory(cls, traj, index=slice(None)) -> NavState:
        """The true state of a trajectory at the given sample(s)."""
        return cls(traj.lon[index], traj.lat[index], traj.alt[index], traj.vel_enu[index],
                   traj.c_bn[index], np.zeros_like(traj.lat[index]))


def _earth_terms(earth, lat, alt):
    """(M + h, N + h, g, Omega) for a sphere or an ellipsoid."""
    if isinstance(earth, Ellipsoid):
        return (meridian_radius(earth, lat) + alt, transverse_radius(earth, lat) + alt,
                normal_gravity(earth, lat, alt), earth.omega)
    r = earth.radius + alt
    return r, r, earth.gravity * (earth.radius / r) ** 2, earth.earth_rate


def navigation_rates(state: NavState, f_b, w_ib_b, earth: SphericalEarth | Ellipsoid,
                     baro: BaroLoop | None = None, alt_baro=None, gravity_error=None) -> NavState:
    """Time derivative of the navigation state (the equations of the module docstring).

    Parameters
    ----------
    state : NavState
    f_b, w_ib_b : ndarray (..., 3)
        Measured specific force (m/s^2) and angular rate (rad/s), body axes.
    earth : SphericalEarth or Ellipsoid
    baro : BaroLoop, optional
        With ``alt_baro`` (the baro altimeter's altitude, m), closes the
        vertical loop.
    gravity_error : ndarray (..., 3), optional
        Added to the modelled gravity (the gravity-model error dg, ENU).
    """
    lat, alt, vel, c = state.lat, state.alt, state.vel, state.c_bn
    rm, rn, g, omega = _earth_terms(earth, lat, alt)
    v_e, v_n, v_u = vel[..., 0], vel[..., 1], vel[..., 2]
    zero = np.zeros_like(lat)
    w_ie = omega * np.stack([zero, np.cos(lat), np.sin(lat)], -1)
    w_en = np.stack([-v_n / rm, v_e / rn, v_e * np.tan(lat) / rn], -1)
    gravity = np.stack([zero, zero, -g], -1)
    if gravity_error is not None:
        gravity = gravity + gravity_error
    f_n = np.einsum("...ij,...j->...i", c, f_b)
    vel_rate = f_n - np.cross(2 * w_ie + w_en, vel) + gravity
    alt_rate = v_u
    accel_rate = np.zeros_like(lat)
    if baro is not None and baro.order >= 2 and alt_baro is not None:
        e = alt - alt_baro
        alt_rate = alt_rate - baro.k1 * e
        vel_rate = vel_rate - np.stack([zero, zero, baro.k2 * e + state.baro_accel], -1)
        if baro.order == 3:
            accel_rate = baro.k3 * e
    c_rate = c @ skew(w_ib_b) - skew(w_ie + w_en) @ c
    return NavState(v_e / (rn * np.cos(lat)), v_n / rm, alt_rate, vel_rate, c_rate, accel_rate)


def nearest_rotation(c: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest to c in the Frobenius norm (polar factor, by SVD)."""
    u, _, vt = np.linalg.svd(c)
    return u @ vt


def navigate(x0: NavState, dt: float, f_b, w_ib_b, earth, baro: BaroLoop | None = None,
             alt_baro=None, gravity_error=None) -> NavState:
    """Integrate the navigation equations by RK4 on a uniform grid.

    Parameters
    ----------
    x0 : NavState
        Initial state (leading run dimensions allowed).
    dt : float
        Step, s.
    f_b, w_ib_b : ndarray (2 K + 1, ..., 3)
        IMU data at times 0, dt/2, dt, ..., K dt (grid points and midpoints).
    alt_baro, gravity_error : ndarray (2 K + 1, ...) and (2 K + 1, ..., 3), optional
        Baro altitude and gravity error at the same times.

    Returns
    -------
    NavState
        At times 0, dt, ..., K dt (a leading time dimension of K + 1).
    """
    f_b, w_ib_b = np.asarray(f_b), np.asarray(w_ib_b)
    if f_b.shape[0] % 2 != 1 or f_b.shape != w_ib_b.shape:
        raise ValueError("f_b and w_ib_b need the same shape (2 K + 1, ..., 3)")
    steps = (f_b.shape[0] - 1) // 2

    def at(k):
        hb = None if alt_baro is None else alt_baro[k]
        dg = None if gravity_error is None else gravity_error[k]
        return lambda x: navigation_rates(x, f_b[k], w_ib_b[k], earth, baro, hb, dg)

    x = x0
    out = [x0]
    for i in range(steps):
        k = 2 * i
        r1 = at(k)(x)
        r2 = at(k + 1)(x._combine(r1, dt / 2))
        r3 = at(k + 1)(x._combine(r2, dt / 2))
        r4 = at(k + 2)(x._combine(r3, dt))
        x = x._combine(r1, dt / 6)._combine(r2, dt / 3)._combine(r3, dt / 3)._combine(r4, dt / 6)
        x = NavState(x.lon, x.lat, x.alt, x.vel, nearest_rotation(x.c_bn), x.baro_accel)
        out.append(x)
    last = out[-1]
    return NavState(*(np.stack([np.broadcast_to(getattr(s, name), np.shape(getattr(last, name)))
                                for s in out])
                      for name in _FIELDS))


_FIELDS = ("lon", "lat", "alt", "vel", "c_bn", "baro_accel")
