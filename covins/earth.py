"""Reference ellipsoids: radii of curvature, normal gravity, earth rate.

All quantities are SI (metres, seconds, radians). Latitudes are geodetic.

References
----------
NIMA TR8350.2, *Department of Defense World Geodetic System 1984*, 3rd ed.,
2000: defining parameters (Table 3.1), normal gravity (Eqs. 4-1, 4-3).
H. Moritz, *Geodetic Reference System 1980*, J. Geodesy 74 (2000) 128-133:
closed forms of the equatorial and polar normal gravity.
DMA TR 8350.2, *WGS 72* (1974): a = 6378135 m, 1/f = 298.26,
GM = 3.986008e14 m^3/s^2, omega = 7.292115147e-5 rad/s.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Ellipsoid", "WGS84", "WGS72", "ELLIPSOIDS", "meridian_radius",
    "transverse_radius", "normal_gravity", "earth_rate_enu", "transport_rate_enu",
]


@dataclass(frozen=True)
class Ellipsoid:
    """A rotating reference ellipsoid with its normal gravity field.

    Attributes
    ----------
    name : str
    a : float
        Semi-major axis, m.
    inv_f : float
        Inverse flattening 1/f.
    gm : float
        Gravitational constant of the Earth, m^3/s^2.
    omega : float
        Rotation rate, rad/s.
    """

    name: str
    a: float
    inv_f: float
    gm: float
    omega: float

    def __post_init__(self) -> None:
        if not (self.a > 0 and self.inv_f > 1 and self.gm > 0 and self.omega >= 0):
            raise ValueError(f"ellipsoid {self.name!r}: need a > 0, 1/f > 1, GM > 0, "
                             f"omega >= 0; got {self}")

    @property
    def f(self) -> float:
        """Flattening."""
        return 1.0 / self.inv_f

    @property
    def b(self) -> float:
        """Semi-minor axis, m."""
        return self.a * (1.0 - self.f)

    @property
    def e2(self) -> float:
        """First eccentricity squared, e^2 = f (2 - f)."""
        return self.f * (2.0 - self.f)

    @functools.cached_property
    def gravity_poles(self) -> tuple[float, float]:
        """Normal gravity at the equator and at the poles, m/s^2.

        Closed forms of the level-ellipsoid theory (Moritz 2000, Eqs. for
        gamma_a, gamma_b), with linear eccentricity E = sqrt(a^2 - b^2),
        second eccentricity e' = E/b, m = omega^2 a^2 b / GM and

            q0  = ((1 + 3/e'^2) atan e' - 3/e') / 2
            q0' = 3 (1 + 1/e'^2) (1 - atan(e')/e') - 1
            gamma_e = GM/(a b) (1 - m - m e' q0' / (6 q0))
            gamma_p = GM/a^2 (1 + m e' q0' / (3 q0))
        """
        a, b = self.a, self.b
        ep = math.sqrt(a * a - b * b) / b
        q0 = 0.5 * ((1 + 3 / ep**2) * math.atan(ep) - 3 / ep)
        q0p = 3 * (1 + 1 / ep**2) * (1 - math.atan(ep) / ep) - 1
        m = self.omega**2 * a * a * b / self.gm
        gamma_e = self.gm / (a * b) * (1 - m - m * ep * q0p / (6 * q0))
        gamma_p = self.gm / a**2 * (1 + m * ep * q0p / (3 * q0))
        return gamma_e, gamma_p


WGS84 = Ellipsoid("WGS84", a=6378137.0, inv_f=298.257223563, gm=3.986004418e14,
                  omega=7.292115e-5)
WGS72 = Ellipsoid("WGS72", a=6378135.0, inv_f=298.26, gm=3.986008e14,
                  omega=7.292115147e-5)
ELLIPSOIDS = {e.name: e for e in (WGS84, WGS72)}


def meridian_radius(earth: Ellipsoid, lat):
    """Meridian radius of curvature M = a (1 - e^2) / (1 - e^2 sin^2 L)^(3/2), m."""
    s2 = np.sin(lat) ** 2
    return earth.a * (1 - earth.e2) / (1 - earth.e2 * s2) ** 1.5


def transverse_radius(earth: Ellipsoid, lat):
    """Transverse (prime-vertical) radius of curvature N = a / sqrt(1 - e^2 sin^2 L), m."""
    return earth.a / np.sqrt(1 - earth.e2 * np.sin(lat) ** 2)


def normal_gravity(earth: Ellipsoid, lat, alt):
    """Magnitude of normal gravity (gravitation plus centrifugal), m/s^2.

    On the ellipsoid, Somigliana's closed formula (NIMA TR8350.2 Eq. 4-1)

        gamma(L) = (a gamma_e cos^2 L + b gamma_p sin^2 L) / sqrt(a^2 cos^2 L + b^2 sin^2 L),

    and above it the second-order expansion in altitude h (Eq. 4-3)

        gamma(L, h) = gamma(L) [1 - 2 (1 + f + m - 2 f sin^2 L) h / a + 3 h^2 / a^2],

    with m = omega^2 a^2 b / GM. The direction is along the ellipsoid normal,
    down; the north component of normal gravity above the ellipsoid (about
    -8e-5 m/s^2 at 45 deg and 10 km, growing as h sin 2L) is neglected, as in
    PROFGEN and in strapdown navigation software generally.
    """
    gamma_e, gamma_p = earth.gravity_poles
    a, b, f = earth.a, earth.b, earth.f
    c2, s2 = np.cos(lat) ** 2, np.sin(lat) ** 2
    surface = (a * gamma_e * c2 + b * gamma_p * s2) / np.sqrt(a * a * c2 + b * b * s2)
    m = earth.omega**2 * a * a * b / earth.gm
    return surface * (1 - 2 * (1 + f + m - 2 * f * s2) * alt / a + 3 * alt**2 / a**2)


def earth_rate_enu(earth: Ellipsoid, lat):
    """Earth rate in the local-level ENU frame, Omega_ie^n = Omega (0, cos L, sin L).

    Returns an array of shape ``lat.shape + (3,)``, rad/s.
    """
    lat = np.asarray(lat, dtype=float)
    return earth.omega * np.stack([np.zeros_like(lat), np.cos(lat), np.sin(lat)], axis=-1)


def transport_rate_enu(earth: Ellipsoid, lat, alt, vel_enu):
    """Transport rate omega_en^n of the ENU frame over the ellipsoid, rad/s.

        omega_en^n = (-v_N / (M + h),  v_E / (N + h),  v_E tan L / (N + h))

    Parameters
    ----------
    lat, alt : array_like, shape (...)
    vel_enu : array_like, shape (..., 3)
        Velocity with respect to the Earth, east-north-up, m/s.
    """
    vel_enu = np.asarray(vel_enu, dtype=float)
    rm = meridian_radius(earth, lat) + alt
    rn = transverse_radius(earth, lat) + alt
    v_e, v_n = vel_enu[..., 0], vel_enu[..., 1]
    return np.stack([-v_n / rm, v_e / rn, v_e * np.tan(lat) / rn], axis=-1)
