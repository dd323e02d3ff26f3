"""Kinematics of the flight-profile generator against independent references.

Every reference here is computed by a method that does not share the
generator's formulas:

- specific force and body rate from high-order finite differences of the
  sampled positions, converted to ECEF by pymap3d (its own WGS-84), and of the
  body-to-ECEF matrix C_b^e along the flight;
- distances from geodesics (geographiclib, Karney 2013) and from quadratures of
  the meridian and rhumb-line relations solved by root finding (scipy);
- normal gravity from the published WGS-84 values (NIMA TR8350.2, 3rd ed.,
  2000), Somigliana's formula in its k-form, the closed normal potential of
  the level ellipsoid in ellipsoidal-harmonic coordinates (Heiskanen and
  Moritz, *Physical Geodesy*, 1967, ch. 2) differentiated numerically, and
  Bruns' formula;
- attitude from a composition of elementary rotations written here.

Sections
--------
1. Published constants and independent reference helpers
2. Normal gravity
3. Frames and attitude
4. Specific force and angular rate by finite differences along the flight
5. At rest
6. Coordinated level turn
7. Climb at constant flight-path angle
8. Long straight flights: meridian, parallel, rhumb line

Tolerances are stated in SI (m/s^2, rad/s, m, s) next to each test with the
size of the terms the reference neglects.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pymap3d
import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from covins.earth import WGS84, normal_gravity
from covins.frames import dcm_body_to_enu, euler_rates_to_body_rates
from covins.profile import Mission, Segment, Start, fly, load_mission

DEG = math.pi / 180.0
KNOT = 1852.0 / 3600.0  # m/s

# =============================================================================
# 1. Published constants and independent reference helpers
# =============================================================================

# WGS-84 defining parameters, NIMA TR8350.2 Table 3.1.
A = 6378137.0                 # semi-major axis, m
INV_F = 298.257223563         # inverse flattening
GM = 3.986004418e14           # m^3/s^2
OMEGA = 7.292115e-5           # rad/s
F = 1.0 / INV_F
B = A * (1.0 - F)             # semi-minor axis, m
E2 = F * (2.0 - F)            # first eccentricity squared
LIN_ECC = math.sqrt(A * A - B * B)  # linear eccentricity E, m

# WGS-84 derived constants, NIMA TR8350.2 Tables 3.3 and 3.4.
GAMMA_E = 9.7803253359        # normal gravity at the equator, m/s^2
GAMMA_P = 9.8321849378        # normal gravity at the poles, m/s^2
K_SOMIGLIANA = 0.00193185265241  # k = b gamma_p / (a gamma_e) - 1
E2_PUBLISHED = 6.69437999014e-3

G0 = 9.80665                  # standard gravity (3rd CGPM, 1901), m/s^2


def somigliana(lat):
    """Normal gravity on the ellipsoid, k-form of Somigliana's formula.

    gamma = gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L) with the published
    gamma_e, k and e^2 (TR8350.2 Eq. 4-1 and Table 3.4).
    """
    s2 = np.sin(lat) ** 2
    return GAMMA_E * (1 + K_SOMIGLIANA * s2) / np.sqrt(1 - E2_PUBLISHED * s2)


def meridian_radius_ref(lat: float) -> float:
    """M = a (1 - e^2) / (1 - e^2 sin^2 L)^(3/2) from the published a, f."""
    return A * (1 - E2) / (1 - E2 * math.sin(lat) ** 2) ** 1.5


def transverse_radius_ref(lat: float) -> float:
    """N = a / sqrt(1 - e^2 sin^2 L) from the published a, f."""
    return A / math.sqrt(1 - E2 * math.sin(lat) ** 2)


def c_enu_to_ecef(lat, lon):
    """C_n^e: columns are the east, north and up unit vectors in ECEF.

    east = (-sin l, cos l, 0), north = (-sin L cos l, -sin L sin l, cos L),
    up = (cos L cos l, cos L sin l, sin L). Shape lat.shape + (3, 3).
    """
    sL, cL, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    east = np.stack([-sl, cl, np.zeros_like(sl)], axis=-1)
    north = np.stack([-sL * cl, -sL * sl, cL], axis=-1)
    up = np.stack([cL * cl, cL * sl, sL], axis=-1)
    return np.stack([east, north, up], axis=-1)


def rot_x(a):
    """Active rotation by a about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


#: NED -> ENU components: swap north and east, negate down.
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def body_to_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """C_b^NED of the 3-2-1 sequence: yaw about down, pitch about the new y,
    roll about the new x, so C_b^NED = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def body_to_enu(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return NED_TO_ENU @ body_to_ned(roll, pitch, yaw)


def vee(m):
    """Axial vector of the skew-symmetric part of m (shape (..., 3, 3))."""
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


# --- Central finite differences -------------------------------------------
#
# Seven-point central stencils at t + k d, k = -3..3 (Fornberg 1988). Leading
# truncation: D1 f / d   - f'  = d^6 f^(7) / 140 + ...
#             D2 f / d^2 - f'' = d^6 f^(8) / 560 + ...
STENCIL = np.arange(-3, 4)
D1 = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0
D2 = np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0
TRUNCATION = {1: 1.0 / 140.0, 2: 1.0 / 560.0}
WEIGHTS = {1: D1, 2: D2}


def fd_error(order: int, noise: float, bound: float, d: float) -> float:
    """Error estimate of the order-th derivative by the 7-point stencil:

    rounding noise * sum|w| / d^order  +  truncation C bound d^6,

    with ``noise`` the rounding level of the sampled values and ``bound`` an
    estimate of |f^(6 + order)|.
    """
    return noise * np.abs(WEIGHTS[order]).sum() / d**order + TRUNCATION[order] * bound * d**6


def fd_step(order: int, noise: float, bound: float, d_max: float) -> float:
    """Step minimising :func:`fd_error`, capped at d_max (stencil inside the phase).

    d(E)/dd = 0 gives d^(6 + order) = order noise sum|w| / (6 C bound).
    """
    if bound <= 0.0:
        return d_max
    amp = noise * np.abs(WEIGHTS[order]).sum()
    d = (order * amp / (6.0 * TRUNCATION[order] * bound)) ** (1.0 / (6 + order))
    return min(d, d_max)


# --- Exact normal gravity from the normal potential -------------------------


def _q(u: float) -> float:
    """q(u) = ((1 + 3 u^2/E^2) atan(E/u) - 3 u/E) / 2 by its series in x = E/u,

    q = 2 sum_{k>=1} (-1)^(k+1) k x^(2k+1) / ((2k+1)(2k+3)),

    which avoids the cancellation of the closed form (x ~ 0.08 near the Earth).
    """
    x = LIN_ECC / u
    return 2.0 * math.fsum((-1) ** (k + 1) * k * x ** (2 * k + 1) / ((2 * k + 1) * (2 * k + 3))
                           for k in range(1, 40))


_Q0 = _q(B)


def normal_potential(x: float, y: float, z: float) -> float:
    """Normal (gravity) potential U of the WGS-84 level ellipsoid at ECEF x, y, z.

    Heiskanen and Moritz (1967, ch. 2), in ellipsoidal-harmonic coordinates
    (u, beta):

        U = GM/E atan(E/u) + w^2 a^2 q(u)/(2 q0) (sin^2 beta - 1/3)
            + w^2 (u^2 + E^2) cos^2 beta / 2,

    u^2 = (r^2 - E^2)(1 + sqrt(1 + 4 E^2 z^2 / (r^2 - E^2)^2)) / 2,
    tan beta = z sqrt(u^2 + E^2) / (u sqrt(x^2 + y^2)).
    """
    r2 = x * x + y * y + z * z
    d = r2 - LIN_ECC**2
    u = math.sqrt(0.5 * d * (1.0 + math.sqrt(1.0 + 4.0 * LIN_ECC**2 * z * z / d**2)))
    beta = math.atan2(z * math.sqrt(u * u + LIN_ECC**2), u * math.hypot(x, y))
    sb2 = math.sin(beta) ** 2
    return (GM / LIN_ECC * math.atan(LIN_ECC / u)
            + 0.5 * OMEGA**2 * A**2 * _q(u) / _Q0 * (sb2 - 1.0 / 3.0)
            + 0.5 * OMEGA**2 * (u * u + LIN_ECC**2) * (1.0 - sb2))


#: Step of the potential's numerical gradient, m: rounding of U (6.3e7 m^2/s^2,
#: a few ulp: 3e-8) gives 3e-8 * 1.83 / 500
#: = 1e-10 m/s^2; truncation d^6 |U^(7)| / 140 ~ 36 gamma (d/r)^6 < 1e-20.
_U_STEP = 500.0


def exact_gravity_component(lat: float, h: float, direction: str = "up") -> float:
    """Component of the exact normal gravity -grad U along the local "up" or
    "north" of the geodetic point (lat, h), by the 7-point derivative of U."""
    lon = 0.3  # any longitude: the field is axisymmetric
    x0 = np.array(pymap3d.geodetic2ecef(lat, lon, h, deg=False))
    axis = c_enu_to_ecef(lat, lon)[:, {"north": 1, "up": 2}[direction]]
    values = np.array([normal_potential(*(x0 + k * _U_STEP * axis)) for k in STENCIL])
    return float(D1 @ values) / _U_STEP  # gravity = +grad U; its "up" component < 0


def exact_normal_gravity(lat: float, h: float) -> float:
    """Magnitude of exact normal gravity, |-grad U|, from its up and north
    components (the east component vanishes by symmetry)."""
    up = exact_gravity_component(lat, h, "up")
    north = exact_gravity_component(lat, h, "north")
    return math.hypot(up, north)


# --- Geodesy by quadrature --------------------------------------------------

_QUAD = dict(epsabs=0.0, epsrel=1e-13, limit=200)


def meridian_arc(lat0: float, lat1: float, h: float = 0.0) -> float:
    """Integral of (M + h) dL from lat0 to lat1, m (scipy quad)."""
    return quad(lambda x: meridian_radius_ref(x) + h, lat0, lat1, **_QUAD)[0]


def latitude_after(lat0: float, northing: float, h: float = 0.0) -> float:
    """Latitude reached after a meridian arc ``northing`` at height h (root finding)."""
    guess = lat0 + northing / (meridian_radius_ref(lat0) + h)
    return brentq(lambda x: meridian_arc(lat0, x, h) - northing, guess - 1e-2, guess + 1e-2,
                  xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=200)


def rhumb_line(lat0: float, lon0: float, heading: float, distance: float, h: float):
    """End point of a rhumb line of length ``distance`` at constant height h.

    Along a rhumb line of azimuth alpha, ds cos(alpha) = (M + h) dL and
    dlon = tan(alpha) (M + h) / ((N + h) cos L) dL. So the latitude solves
    meridian_arc(lat0, L, h) = s cos(alpha), and the longitude change is
    tan(alpha) times a second quadrature. Returns (lat, lon) in rad.
    """
    lat = latitude_after(lat0, distance * math.cos(heading), h)
    integrand = (lambda x: (meridian_radius_ref(x) + h)
                 / ((transverse_radius_ref(x) + h) * math.cos(x)))
    dlon = math.tan(heading) * quad(integrand, lat0, lat, **_QUAD)[0]
    return lat, lon0 + dlon


def wrap(angle):
    """Angle in [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


def position_error_m(lat, lon, lat_ref, lon_ref, h):
    """North and east separation (m) between two nearby geodetic points."""
    north = (lat - lat_ref) * (meridian_radius_ref(lat_ref) + h)
    east = wrap(lon - lon_ref) * (transverse_radius_ref(lat_ref) + h) * math.cos(lat_ref)
    return float(north), float(east)


def test_reference_stencils_are_exact_on_polynomials_with_the_stated_truncation():
    """The 7-point weights differentiate polynomials of degree <= 6 (first
    derivative) and <= 7 (second) exactly, and their leading errors on t^7 and
    t^8 are d^6 7!/140 and d^6 8!/560 (Fornberg 1988). Rounding level 1e-12
    on values of size 3^8 with d = 1."""
    t = STENCIL.astype(float)
    for p in range(7):
        assert D1 @ t**p == pytest.approx(1.0 if p == 1 else 0.0, abs=1e-12)
    for p in range(8):
        assert D2 @ t**p == pytest.approx(2.0 if p == 2 else 0.0, abs=1e-12)
    assert D1 @ t**7 == pytest.approx(math.factorial(7) * TRUNCATION[1], rel=1e-12)
    assert D2 @ t**8 == pytest.approx(math.factorial(8) * TRUNCATION[2], rel=1e-12)


def test_reference_quadratures_match_geographiclib_and_the_mercator_closed_form():
    """Self-check of the geodesy references used below.

    - meridian_arc at h = 0 against the meridian geodesic of geographiclib
      (accurate to 15 nm; Karney 2013), over 30 deg of latitude;
    - rhumb_line at h = 0 against its closed form through the isometric
      latitude psi = atanh(sin L) - e atanh(e sin L): dlon = tan(alpha) dpsi.
    Tolerance 1e-8 m: quad at epsrel 1e-13 on an analytic integrand is
    accurate to rounding (~1e-16 relative, 1e-9 m on 3000 km), brentq to
    1 ulp of latitude (7e-10 m).
    """
    geod = Geodesic.WGS84
    for lat0, lat1 in [(0.0, 30.0), (-20.0, 10.0), (40.0, 70.0)]:
        s12 = geod.Inverse(lat0, 7.0, lat1, 7.0)["s12"]
        assert meridian_arc(lat0 * DEG, lat1 * DEG) == pytest.approx(s12, abs=1e-8)

    e = math.sqrt(E2)

    def isometric(x):
        return math.atanh(math.sin(x)) - e * math.atanh(e * math.sin(x))

    for lat0, heading, distance in [(0.7, 60 * DEG, 2.6e6), (-0.3, 300 * DEG, 1.5e6)]:
        lat, lon = rhumb_line(lat0, 0.1, heading, distance, 0.0)
        assert meridian_arc(lat0, lat) == pytest.approx(distance * math.cos(heading), abs=1e-8)
        lon_closed = 0.1 + math.tan(heading) * (isometric(lat) - isometric(lat0))
        _, east = position_error_m(lat, lon, lat, lon_closed, 0.0)
        assert abs(east) < 1e-8


# =============================================================================
# 2. Normal gravity
# =============================================================================


def test_wgs84_ellipsoid_has_the_published_defining_parameters():
    """TR8350.2 Table 3.1: a, 1/f, GM, omega, exactly."""
    assert (WGS84.a, WGS84.inv_f, WGS84.gm, WGS84.omega) == (A, INV_F, GM, OMEGA)


def test_normal_gravity_at_equator_and_poles_is_the_published_wgs84_value():
    """TR8350.2 Table 3.4: gamma_e = 9.7803253359, gamma_p = 9.8321849378 m/s^2.

    Tolerance 1e-10 m/s^2, one unit in the last published digit (the values
    are rounded to 1e-10; the closed forms are evaluated to ~1e-15 relative).
    """
    gamma_e, gamma_p = WGS84.gravity_poles
    assert abs(gamma_e - GAMMA_E) < 1e-10
    assert abs(gamma_p - GAMMA_P) < 1e-10
    assert abs(normal_gravity(WGS84, 0.0, 0.0) - GAMMA_E) < 1e-10
    assert abs(normal_gravity(WGS84, math.pi / 2, 0.0) - GAMMA_P) < 1e-10


def test_normal_gravity_at_45_deg_and_all_latitudes_matches_somigliana_from_published_values():
    """Somigliana's formula in its k-form with the published gamma_e, k, e^2
    (TR8350.2 Eq. 4-1, Table 3.4), a different algebraic form from the code's.
    At 45 deg it gives 9.8061977694 m/s^2. Tolerance 1e-9 m/s^2: the published
    constants carry 11-12 significant digits (relative 1e-11 -> 1e-10 m/s^2).
    """
    lats = np.linspace(-90, 90, 37) * DEG
    assert np.abs(normal_gravity(WGS84, lats, 0.0) - somigliana(lats)).max() < 1e-9
    assert abs(normal_gravity(WGS84, 45 * DEG, 0.0) - 9.8061977694) < 1e-9


def test_exact_normal_potential_reference_reproduces_somigliana_on_the_ellipsoid():
    """Validation of the exact reference: -dU/dh on the ellipsoid, from the
    closed normal potential (Heiskanen and Moritz 1967, ch. 2) by numerical
    differentiation, equals the published-value Somigliana gravity.
    Tolerance 1e-9 m/s^2: numerical derivative 1e-10 (see _U_STEP), published
    constants 1e-10, the north component is zero on the ellipsoid (the
    ellipsoid is a level surface)."""
    for lat_deg in (0.0, 20.0, 45.0, 70.0, 89.9):
        lat = lat_deg * DEG
        assert abs(-exact_gravity_component(lat, 0.0, "up") - somigliana(lat)) < 1e-9
        assert abs(exact_gravity_component(lat, 0.0, "north")) < 1e-9


#: Size of the second-order quantities of the level ellipsoid: max(f, m)^2,
#: m = omega^2 a^2 b / GM = 0.00345.
SECOND_ORDER = max(F, OMEGA**2 * A**2 * B / GM) ** 2


def test_free_air_gradient_at_45_deg_is_bruns_value_about_minus_3_086e_6_per_s2():
    """Vertical gradient of normal gravity on the ellipsoid at 45 deg.

    Independent references: Bruns' formula (Heiskanen and Moritz 1967, ch. 2),
    exact for the normal field, d gamma/dh = -gamma (1/M + 1/N) - 2 omega^2,
    and the numerical derivative of the exact field; the textbook value
    -3.086e-6 s^-2 (0.3086 mGal/m).

    The code's second-order formula (TR8350.2 Eq. 4-3) is quadratic in h, so
    its central difference over +-1 m is its exact slope to rounding (1e-15).
    Its coefficient -2 gamma (1 + f + m - 2 f sin^2 L) / a is first order in f
    and m: it drops O(f^2, f m, m^2) gamma / a. Expanding Bruns at the
    equator (1/M + 1/N = (2 + e^2 + e^4 + ...) / a, e^2 = 2f - f^2,
    2 omega^2 = (2m + 3m^2 + ...) gamma / a) leaves (3 f^2 + 3 m^2 + O(f m))
    gamma / a: tolerance 10 max(f, m)^2 gamma / a = 1.8e-10 s^-2 (the
    difference is 1.1e-10 at the equator, 4.9e-11 at 45 deg). The exact field
    agrees with Bruns to 1e-11 (numerical-derivative noise 1e-10 m/s^2 over a
    1 km step). The textbook value has 4 digits: tolerance 5e-10.
    """
    lat = 45 * DEG
    gamma = somigliana(lat)
    bruns = -gamma * (1 / meridian_radius_ref(lat) + 1 / transverse_radius_ref(lat)) \
        - 2 * OMEGA**2
    code = (normal_gravity(WGS84, lat, 1.0) - normal_gravity(WGS84, lat, -1.0)) / 2.0
    step = 1000.0
    exact = D1 @ np.array([exact_normal_gravity(lat, k * step) for k in STENCIL]) / step
    assert abs(exact - bruns) < 1e-11
    assert abs(code - bruns) < 10 * SECOND_ORDER * gamma / A
    assert abs(code - (-3.086e-6)) < 5e-10


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 60.0, 90.0])
def test_free_air_slope_and_curvature_match_bruns_and_the_exact_normal_field(lat_deg):
    """Taylor coefficients in h of TR8350.2 Eq. 4-3 at h = 0 against the
    exact normal field (7-point derivatives of the potential-based gravity
    over 2 km steps: noise 1e-10 m/s^2 -> 1e-13 s^-2 in the slope and 2e-16
    m^-1 s^-2 in the curvature; truncation ~ (d/a)^6 relative, negligible)
    and, for the slope, Bruns' formula.

    Slope: the formula drops O(f^2, fm, m^2) gamma / a: tolerance
    10 max(f, m)^2 gamma / a = 1.8e-10 s^-2 (see the 45 deg test).
    Curvature: the formula's 6 gamma / a^2 is the zeroth order; the exact one
    differs at O(f, m): tolerance 3 max(f, m) 6 gamma / a^2 (found up to
    2 max(f, m)). Both central differences of the code are exact to rounding
    (it is quadratic in h).
    """
    lat = lat_deg * DEG
    gamma = somigliana(lat)
    step = 2000.0
    exact = np.array([exact_normal_gravity(lat, k * step) for k in STENCIL])
    code = np.array([normal_gravity(WGS84, lat, k * step) for k in STENCIL])
    bruns = -gamma * (1 / meridian_radius_ref(lat) + 1 / transverse_radius_ref(lat)) \
        - 2 * OMEGA**2
    slope_exact, slope_code = D1 @ exact / step, D1 @ code / step
    curv_exact, curv_code = D2 @ exact / step**2, D2 @ code / step**2
    assert abs(slope_exact - bruns) < 1e-11
    assert abs(slope_code - bruns) < 10 * SECOND_ORDER * gamma / A
    assert abs(curv_code - curv_exact) < 3 * math.sqrt(SECOND_ORDER) * 6 * gamma / A**2


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 45.0, 60.0, 80.0])
@pytest.mark.parametrize("h", [100.0, 1000.0, 5000.0, 10000.0, 20000.0])
def test_second_order_free_air_formula_matches_exact_normal_gravity_up_to_20_km(lat_deg, h):
    """TR8350.2 Eq. 4-3 against the exact normal field (magnitude of -grad U).

    Eq. 4-3 keeps the linear coefficient to first order in f and m and the
    quadratic one to zeroth order. It drops O(f^2, fm, m^2) gamma h / a
    (<= 10 max(f, m)^2, see the gradient test), O(f, m) gamma (h/a)^2 (bound
    10 max(f, m)) and the cubic term of 1/r^2, -4 gamma (h/a)^3 (bound 8).
    At 10 km the bound is 1.3e-6 m/s^2 (the difference is 4e-7 to 7e-7);
    at 20 km 9e-6 (difference 1.3e-6).
    """
    lat = lat_deg * DEG
    gamma = somigliana(lat)
    x = h / A
    tol = gamma * (10 * SECOND_ORDER * x + 10 * math.sqrt(SECOND_ORDER) * x**2 + 8 * x**3)
    assert abs(normal_gravity(WGS84, lat, h) - exact_normal_gravity(lat, h)) < tol


def test_neglected_north_component_of_normal_gravity_is_0_17_arcsec_per_km():
    """The generator directs normal gravity along the ellipsoid normal and
    neglects the exact field's north component (the curvature of the normal
    plumb line). Its size, from the exact potential:

    - the curl-free relation d g_N / dh = d g_up / dx_N = -(1/M) d gamma / dL
      gives g_N = -(h / M) d gamma / dL to relative O(h / a) (tolerance
      3 h / a relative; found 1.1e-3 at 10 km);
    - Heiskanen and Moritz (1967), curvature of the normal plumb line:
      0.17" per km of height times sin 2L (two digits: tolerance 0.005"/km).

    At 10 km and 45 deg it is -8.1e-5 m/s^2 (1.71", southward). The
    docstring of normal_gravity and docs/kinematics.md say "below 1e-5 m/s^2
    at 10 km": too small by a factor 8 (see the report).
    """
    for lat_deg in (30.0, 45.0, 60.0):
        lat = lat_deg * DEG
        slope = (somigliana(lat + 1e-5) - somigliana(lat - 1e-5)) / 2e-5  # d gamma / dL
        for h in (5000.0, 10000.0):
            north = exact_gravity_component(lat, h, "north")
            curl_free = -h / meridian_radius_ref(lat) * slope
            assert north == pytest.approx(curl_free, rel=3 * h / A)
            arcsec = abs(north) / exact_normal_gravity(lat, h) / (DEG / 3600)
            assert abs(arcsec / (h / 1000.0) / math.sin(2 * lat) - 0.17) < 0.005
    assert exact_gravity_component(45 * DEG, 10000.0, "north") == pytest.approx(-8.1e-5, rel=0.01)


# =============================================================================
# 3. Frames and attitude
# =============================================================================

ENU_EAST, ENU_NORTH, ENU_UP = np.eye(3)
BODY_NOSE, BODY_RIGHT, BODY_DOWN = np.eye(3)


@pytest.mark.parametrize(
    "roll, pitch, yaw, nose, right, down",
    [
        (0.0, 0.0, 0.0, ENU_NORTH, ENU_EAST, -ENU_UP),            # level, heading north
        (0.0, 0.0, 90 * DEG, ENU_EAST, -ENU_NORTH, -ENU_UP),      # level, heading east
        (0.0, 90 * DEG, 0.0, ENU_UP, ENU_EAST, ENU_NORTH),        # nose straight up
        (90 * DEG, 0.0, 0.0, ENU_NORTH, -ENU_UP, -ENU_EAST),      # rolled right 90 deg
        (0.0, 0.0, 180 * DEG, -ENU_NORTH, -ENU_EAST, -ENU_UP),    # level, heading south
    ],
    ids=["north", "east", "pitch-up-90", "roll-right-90", "south"],
)
def test_dcm_body_to_enu_maps_body_axes_to_the_expected_enu_directions(
        roll, pitch, yaw, nose, right, down):
    """C_b^n columns are the body axes in ENU. Known attitudes, by inspection:
    heading north nose -> north, right wing -> east, down -> -up; heading east
    right wing -> south; nose up 90 deg the belly faces north; right wing down
    90 deg the body's down axis points west. Rounding: cos(pi/2) = 6e-17."""
    c = dcm_body_to_enu(roll, pitch, yaw)
    np.testing.assert_allclose(c @ BODY_NOSE, nose, atol=1e-15)
    np.testing.assert_allclose(c @ BODY_RIGHT, right, atol=1e-15)
    np.testing.assert_allclose(c @ BODY_DOWN, down, atol=1e-15)


angles = st.tuples(
    st.floats(-math.pi, math.pi),                    # roll
    st.floats(-math.pi / 2, math.pi / 2),            # pitch
    st.floats(0.0, 2 * math.pi),                     # yaw
)


@settings(max_examples=200, deadline=None)
@given(angles)
@example((0.0, 0.0, 0.0))
@example((math.pi, 0.0, 0.0))
@example((0.0, math.pi / 2, 0.0))
@example((0.3, -math.pi / 2, 5.0))
@example((-2.0, 1.2, 2 * math.pi))
def test_dcm_body_to_enu_is_a_proper_rotation_equal_to_the_3_2_1_composition(rpy):
    """C_b^n is orthonormal with det +1 and equals NED->ENU Rz(yaw) Ry(pitch)
    Rx(roll), composed here from elementary rotations (Titterton and Weston,
    2nd ed., ch. 3). Entries are O(1) products of a few sines: rounding
    1e-15."""
    roll, pitch, yaw = rpy
    c = dcm_body_to_enu(roll, pitch, yaw)
    np.testing.assert_allclose(c.T @ c, np.eye(3), atol=1e-15)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(c, body_to_enu(roll, pitch, yaw), atol=1e-15)


euler_motion = st.tuples(
    st.floats(-math.pi, math.pi), st.floats(-1.4, 1.4), st.floats(0.0, 2 * math.pi),
    st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
)


@settings(max_examples=100, deadline=None)
@given(euler_motion)
@example((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
@example((0.0, 0.0, 0.0, 0.5, 0.0, 0.0))    # pure roll: p = phi'
@example((0.4, 0.3, 1.0, 0.0, 0.0, 0.2))    # banked turn
@example((1.0, -1.3, 4.0, -1.0, 1.0, -1.0))  # steep pitch, all rates
def test_euler_rates_to_body_rates_matches_finite_difference_of_the_dcm(motion):
    """omega_nb^b from the skew part of C_n^b dC_b^n/dt, with the angles
    moving at the constant rates (phi', theta', psi') and the matrix composed
    here (independent of covins.frames). Computed with C_b^ENU and with
    C_b^NED: equal, since C_b^ENU = T C_b^NED with T constant, so
    C_n^b dC_b^n/dt does not depend on the level-frame convention.

    Step by fd_error: entries O(1) with rounding 1e-15, seventh derivative
    <= |w|^7 with |w| <= 3 rad/s: d ~ 5e-3 s, error <= 5e-13 rad/s.
    Tolerance 1e-11 rad/s.
    """
    roll, pitch, yaw, roll_rate, pitch_rate, yaw_rate = motion
    rate = abs(roll_rate) + abs(pitch_rate) + abs(yaw_rate)
    d = fd_step(1, 1e-15, rate**7, d_max=0.05)
    assert fd_error(1, 1e-15, rate**7, d) < 1e-12

    def dcm(k, frame):
        args = (roll + roll_rate * k * d, pitch + pitch_rate * k * d, yaw + yaw_rate * k * d)
        return body_to_enu(*args) if frame == "enu" else body_to_ned(*args)

    expected = euler_rates_to_body_rates(roll, pitch, roll_rate, pitch_rate, yaw_rate)
    for frame in ("enu", "ned"):
        mats = np.array([dcm(k, frame) for k in STENCIL])
        rate_fd = vee(mats[3].T @ np.einsum("k,kij->ij", D1, mats) / d)
        np.testing.assert_allclose(expected, rate_fd, rtol=0, atol=1e-11)


# =============================================================================
# 4. Specific force and angular rate by finite differences along the flight
# =============================================================================
#
# Reference: positions of the sampled trajectory in ECEF (pymap3d, its own
# WGS-84 ellipsoid), v_e and a_e by the 7-point first and second derivatives,
#
#     f_e = a_e + 2 Omega_ie^e x v_e - g_e,   g_e = -gamma(L, h) up_e,
#
# rotated by C_e^n (own formula) and C_n^b = (C_b^n)^T; and
# omega_ib^b = omega_eb^b + C_e^b Omega_ie^e with omega_eb^b the axial vector
# of C_b^e^T dC_b^e/dt, C_b^e = C_n^e C_b^n, by the 7-point first derivative.
#
# Error budget and tolerances:
#
# - Position samples carry rounding of ~4e-9 m (a few ulp at the Earth's
#   radius: ECEF conversion and the lat/lon floats). The second difference
#   amplifies it by sum|D2| / d^2 = 6.04 / d^2; the truncation is
#   d^6 |x^(8)| / 560 with |x^(8)| <~ V w^7 + 7 V' w^6 for a path turning at
#   rate w (derivative_bounds). fd_step picks d, capped at 1 s and by the
#   phase length (0.44 to 1 s here; the optimum is above 1 s in most phases).
# - The generator's positions are a DOP853 dense output at relative tolerance
#   1e-13: its error (<~ 1e-13 |lon| a ~ 1e-6 m) is smooth within an
#   integration step (5 to 60 s) but its slope jumps between steps; the imprint
#   on the second difference is ~ 1e-6 m / (step * d) <~ 3e-7 m/s^2 (seen up
#   to 3.5e-7).
#   => F_TOL = 1e-6 m/s^2 (1e-7 g). The smallest terms of f the scenarios
#   exercise are larger: the altitude part of the transport term
#   V^2 h / R^2 ~ 1e-5 m/s^2 (200 m/s at 10 km), the second-order altitude term
#   of gravity 3 gamma h^2 / a^2 = 7e-5, the e^2 difference of M and N in
#   V^2/R, 4e-5.
# - DCM samples carry rounding ~1e-15; the first difference amplifies it by
#   sum|D1| / d = 1.83 / d; truncation d^6 w^7 / 140 with w the attitude rate
#   (derivative_bounds); d from fd_step (0.012 s in the 30 deg/s roll, 0.1 to
#   0.35 s in turns, pitch maneuvers and sturns, 1 s in straight flight). The
#   lat/lon dense-output error (1e-13 rad, kinked between steps) adds
#   <~ 1e-12 rad/s.
#   => W_TOL = 1e-11 rad/s. The smallest rate terms exercised: the altitude
#   part of the transport rate V h / R^2 ~ 5e-8 rad/s, the e^2 part of V/R,
#   2e-7 rad/s.

F_TOL = 1e-6       # m/s^2
W_TOL = 1e-11      # rad/s
POSITION_NOISE = 4e-9   # m
DCM_NOISE = 1e-15
D_STEP_MAX = 1.0   # s; beyond it the gain in rounding is small
OMEGA_IE_E = np.array([0.0, 0.0, OMEGA])


def ecef(traj) -> np.ndarray:
    """ECEF positions (N, 3) of the samples by pymap3d on its own WGS-84."""
    return np.stack(pymap3d.geodetic2ecef(traj.lat, traj.lon, traj.alt, deg=False), axis=-1)


def derivative_bounds(flight, phase):
    """Bounds for the truncation estimates over a phase: (|x^(8)|, |C^(7)|).

    Largest values over the phase, not at the sample (an sturn's heading rate
    vanishes where its acceleration peaks). With v = V u, x^(8) = v^(7) =
    V u^(7) + 7 V' u^(6) (V'' = 0). The direction u turns at
    w = |v x a| / V^2 (doubled for the harmonics of the laws), and the turn
    rates scale as 1/V, so |u^(n)| <= w (w + |V'|/V)^(n-1):
    |x^(8)| <= V w (w + s)^6 + 7 |V'| w (w + s)^5, s = |V'|/V. The Earth's
    curvature turns the path at V/R and adds V (V/R)^7 (negligible). The
    attitude turns at w_a = 2 (|phi'| + |theta'| + |psi'|) + Omega + V/b:
    |C^(7)| <= w_a^7.
    """
    traj = flight.sample(np.linspace(phase.t0, phase.t1, 65)[:-1])
    speed = traj.speed
    moving = speed > 0.1
    safe = np.where(moving, speed, 1.0)
    turn = 2 * np.where(moving, np.linalg.norm(np.cross(traj.vel_enu, traj.accel_enu), axis=1)
                        / safe**2, 0.0)
    speed_rate = np.abs(np.einsum("ij,ij->i", traj.vel_enu, traj.accel_enu)) / safe
    scale = turn + np.where(moving, speed_rate / safe, 0.0)
    position_bound = (speed * turn * scale**6 + 7 * speed_rate * turn * scale**5).max() \
        + speed.max() * (speed.max() / B) ** 7
    w_att = (2 * (np.abs(traj.roll_rate) + np.abs(traj.pitch_rate) + np.abs(traj.yaw_rate)).max()
             + OMEGA + speed.max() / B)
    return float(position_bound), float(w_att**7)


def finite_difference_kinematics(flight, t: float, phase):
    """(f_b, omega_ib_b, traj, estimated errors, steps) by finite differences
    at time t inside ``phase``; the stencils t + k d, |k| <= 3, stay within
    90 % of the distance to the phase's ends. ``traj`` holds the stencil of
    the position differences, its middle sample (index 3) at t.
    """
    position_bound, dcm_bound = derivative_bounds(flight, phase)
    d_fit = 0.9 * min(t - phase.t0, phase.t1 - t) / 3
    d_max = min(D_STEP_MAX, d_fit)

    d_pos = fd_step(2, POSITION_NOISE, position_bound, d_max)
    pos = flight.sample(t + STENCIL * d_pos)
    x = ecef(pos)
    v_e = D1 @ x / d_pos
    a_e = D2 @ x / d_pos**2
    c_ne = c_enu_to_ecef(pos.lat[3], pos.lon[3])
    g_e = -normal_gravity(WGS84, pos.lat[3], pos.alt[3]) * c_ne[:, 2]
    f_e = a_e + 2 * np.cross(OMEGA_IE_E, v_e) - g_e
    f_b = pos.c_bn[3].T @ c_ne.T @ f_e

    d_att = fd_step(1, DCM_NOISE, dcm_bound, d_max)
    att = flight.sample(t + STENCIL * d_att)
    c_be = c_enu_to_ecef(att.lat, att.lon) @ att.c_bn
    omega_eb_b = vee(c_be[3].T @ np.einsum("k,kij->ij", D1, c_be) / d_att)
    omega_ib_b = omega_eb_b + c_be[3].T @ OMEGA_IE_E

    estimates = (fd_error(2, POSITION_NOISE, position_bound, d_pos),
                 fd_error(1, DCM_NOISE, dcm_bound, d_att))
    return f_b, omega_ib_b, pos, estimates, (d_pos, d_att)


def assert_matches_finite_differences(flight, t: float, phase) -> None:
    f_b, omega_ib_b, traj, (f_est, w_est), steps = finite_difference_kinematics(
        flight, t, phase)
    # The chosen steps must leave room for the generator's own error budget.
    assert f_est < F_TOL / 4 and w_est < W_TOL / 4, (t, steps, f_est, w_est)
    f_err = np.abs(f_b - traj.f_b[3]).max()
    w_err = np.abs(omega_ib_b - traj.omega_ib_b[3]).max()
    assert f_err < F_TOL, f"t={t:.3f} s, steps={steps}: |df| = {f_err:.2e} m/s^2"
    assert w_err < W_TOL, f"t={t:.3f} s, steps={steps}: |dw| = {w_err:.2e} rad/s"


def mid_phase_times(flight, kind: str, fractions=(0.25, 0.5, 0.75), segment=None):
    """(t, phase) at fractions of every phase of the given kind (and segment);
    only the middle of a phase too short to leave 3 s to its ends elsewhere."""
    out = []
    for phase in flight.phases:
        if phase.kind != kind or (segment is not None and phase.segment != segment):
            continue
        length = phase.t1 - phase.t0
        qs = fractions if length * min(min(fractions), 1 - max(fractions)) >= 3.0 else (0.5,)
        out += [(phase.t0 + q * length, phase) for q in qs]
    assert out, f"no {kind} phase"
    return out


def start(**overrides) -> Start:
    """A start at 52 N 4.5 E, 10 km, heading 030, 200 m/s, level."""
    base = dict(latitude=52 * DEG, longitude=4.5 * DEG, altitude=10000.0,
                heading=30 * DEG, speed=200.0, pitch=0.0)
    return Start(**{**base, **overrides})


SCENARIOS = {
    # name: (mission, phase kind probed)
    "rest": (Mission("rest", start(latitude=-60 * DEG, longitude=-170 * DEG, altitude=0.0,
                                   heading=315 * DEG, speed=0.0),
                     (Segment(duration=100.0),)), "straight"),
    "takeoff-roll": (Mission("takeoff", start(latitude=35 * DEG, longitude=-90 * DEG,
                                              altitude=0.0, heading=315 * DEG, speed=0.0),
                             (Segment(duration=28.5, path_acceleration=0.195 * G0),)),
                     "straight"),
    "climb": (Mission("climb", start(speed=150.0, pitch=6 * DEG, altitude=3000.0),
                      (Segment(duration=200.0),)), "straight"),
    "pitch-accelerating": (Mission("pitch", start(speed=150.0, altitude=3000.0),
                                   (Segment(duration=60.0, maneuver="pitch", angle=15 * DEG,
                                            normal_acceleration=0.3 * G0,
                                            path_acceleration=1.0),)), "pitch"),
    "level-turn": (Mission("turn", start(),
                           (Segment(duration=140.0, maneuver="turn", angle=180 * DEG,
                                    normal_acceleration=0.5 * G0),)), "turn"),
    "climbing-turn": (Mission("climbing turn",
                              start(latitude=-33 * DEG, longitude=151 * DEG, speed=150.0,
                                    pitch=8 * DEG, altitude=2000.0),
                              (Segment(duration=150.0, maneuver="turn", angle=-120 * DEG,
                                       normal_acceleration=0.4 * G0,
                                       path_acceleration=0.8),)), "turn"),
    "sturn": (Mission("sturn", start(),
                      (Segment(duration=300.0, maneuver="sturn", angle=30 * DEG,
                               normal_acceleration=0.3 * G0),)), "sturn"),
    "roll": (Mission("roll", start(pitch=5 * DEG),
                     (Segment(duration=20.0, maneuver="roll", angle=360 * DEG,
                              roll_rate=30 * DEG),)), "roll"),
    # A 45 deg roll, then a turn flown with the roll offset on top of the bank.
    "roll-then-turn": (Mission("roll then turn", start(),
                               (Segment(duration=5.0, maneuver="roll", angle=45 * DEG,
                                        roll_rate=15 * DEG),
                                Segment(duration=100.0, maneuver="turn", angle=90 * DEG,
                                        normal_acceleration=0.4 * G0))), "turn"),
    # A pitch-up flown rolled 60 deg: pitch rate and roll together.
    "roll-then-pitch": (Mission("roll then pitch", start(speed=150.0),
                                (Segment(duration=5.0, maneuver="roll", angle=60 * DEG,
                                         roll_rate=15 * DEG),
                                 Segment(duration=60.0, maneuver="pitch", angle=10 * DEG,
                                         normal_acceleration=0.2 * G0,
                                         path_acceleration=-0.5))), "pitch"),
}


@pytest.fixture(scope="module")
def scenario_flights():
    return {name: fly(mission) for name, (mission, _) in SCENARIOS.items()}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_specific_force_and_body_rate_match_finite_differences_of_ecef_motion(
        name, scenario_flights):
    """f_b within F_TOL = 1e-6 m/s^2 and omega_ib_b within W_TOL = 1e-11 rad/s
    of the finite-difference reference at 1/4, 1/2 and 3/4 of the probed
    phase (error budget in the section comment above)."""
    flight = scenario_flights[name]
    for t, phase in mid_phase_times(flight, SCENARIOS[name][1]):
        assert_matches_finite_differences(flight, t, phase)


@pytest.fixture(scope="module")
def c130a_flight():
    return fly(load_mission("c130a"))


# (segment index, phase kind) of the C-130A mission probed at mid-phase.
# The level-off pitch of segment 5 lasts 1.0 s: too short for a stencil that
# meets F_TOL (d <= 0.15 s gives 1e-6 m/s^2 of rounding), so its straight
# remainder is probed instead.
C130A_PROBES = [(0, "straight"), (1, "pitch"), (1, "straight"), (2, "turn"),
                (4, "straight"), (5, "straight"), (6, "turn"), (7, "straight"), (8, "pitch"),
                (12, "turn")]


def test_c130a_specific_force_and_body_rate_match_finite_differences_at_mid_phase(
        c130a_flight):
    """The built-in C-130A mission (35 N, 90 W; cruise east for 5.5 h) at the
    middle of its take-off roll, rotation, climb, departure turn, the
    acceleration after level-off, cruise, turn south, deceleration, descent
    and a low-level turn; same tolerances and budget as the scenarios (at
    longitude -90 deg the generator's local position tolerance is
    ~1e-13 * 1.6 rad * a = 1e-6 m, covered by the budget)."""
    for segment, kind in C130A_PROBES:
        for t, phase in mid_phase_times(c130a_flight, kind, (0.5,), segment=segment):
            assert_matches_finite_differences(c130a_flight, t, phase)


# =============================================================================
# 5. At rest
# =============================================================================


@pytest.mark.parametrize("lat_deg, lon_deg, alt, heading_deg",
                         [(35.0, -90.0, 0.0, 315.0), (-60.0, 100.0, 1500.0, 10.0),
                          (0.0, 0.0, 0.0, 90.0), (89.0, 45.0, 300.0, 180.0)])
def test_at_rest_specific_force_is_normal_gravity_up_and_body_rate_is_earth_rate(
        lat_deg, lon_deg, alt, heading_deg):
    """Stationary on the Earth: f^n = (0, 0, gamma(L, h)) (the reaction to
    normal gravity; covins.earth.normal_gravity is tested above) and
    omega_ib^n = Omega (0, cos L, sin L) (published Omega), both rotated to
    the body by C_n^b composed here. Nothing is neglected: equality to
    rounding, 1e-14 m/s^2 on 9.8 m/s^2 and 1e-19 rad/s on 7e-5 rad/s."""
    lat = lat_deg * DEG
    mission = Mission("rest", Start(latitude=lat, longitude=lon_deg * DEG, altitude=alt,
                                    heading=heading_deg * DEG, speed=0.0),
                      (Segment(duration=600.0),))
    traj = fly(mission).sample(np.linspace(0.0, 600.0, 7))
    c_nb = body_to_enu(0.0, 0.0, heading_deg * DEG).T
    f_expected = c_nb @ np.array([0.0, 0.0, normal_gravity(WGS84, lat, alt)])
    w_expected = c_nb @ (OMEGA * np.array([0.0, math.cos(lat), math.sin(lat)]))
    np.testing.assert_allclose(traj.f_b, np.broadcast_to(f_expected, (7, 3)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(traj.omega_ib_b, np.broadcast_to(w_expected, (7, 3)),
                               rtol=0, atol=1e-19)
    np.testing.assert_allclose(traj.f_n, np.broadcast_to([0.0, 0.0, traj.gravity[0]], (7, 3)),
                               rtol=0, atol=1e-14)
    assert np.all(traj.lat == lat) and np.all(traj.alt == alt)


# =============================================================================
# 6. Coordinated level turn
# =============================================================================

TURN_SPEED = 100.0             # m/s
TURN_LOAD = 0.5 * G0           # horizontal normal acceleration, m/s^2
TURN_BANK = math.atan(TURN_LOAD / G0)

#: Segment durations that fit a 360 deg turn (389 s at a_p = 1.5 m/s^2) and
#: keep the speed positive (25 m/s at the end with a_p = -0.5 m/s^2).
TURN_SEGMENT = {0.0: 150.0, 1.5: 400.0, -0.5: 150.0}

#: The steady part of a turn is probed from this heading change on, and up to
#: 360 deg minus it: clear of any roll-in or roll-out at either end.
TURN_ENTRY = 30 * DEG


def equator_turn(path_acceleration: float = 0.0, earth=WGS84):
    """A 360 deg right turn at the equator, sea level, starting heading north."""
    duration = TURN_SEGMENT[path_acceleration]
    mission = Mission("turn", Start(latitude=0.0, longitude=0.0, altitude=0.0, heading=0.0,
                                    speed=TURN_SPEED),
                      (Segment(duration=duration, maneuver="turn", angle=360 * DEG,
                               normal_acceleration=TURN_LOAD,
                               path_acceleration=path_acceleration),), earth=earth)
    return fly(mission)


def time_of_heading_change(flight, change: float) -> float:
    """Time at which the sampled (unwrapped) heading has changed by ``change``
    (0 < change < 360 deg) in the first segment, found by root finding on the
    generator's output alone."""
    psi0 = float(flight.sample([0.0]).yaw[0])

    def turned(t):
        return np.unwrap(flight.sample(np.linspace(0.0, t, 65)).yaw)[-1] - psi0 - change

    return brentq(turned, 1e-6, float(flight.segment_ends[0]), xtol=1e-12, rtol=1e-15)


def steady_turn_times(flight, n: int) -> np.ndarray:
    """n times spread over the steady part of the turn."""
    return np.linspace(time_of_heading_change(flight, TURN_ENTRY),
                       time_of_heading_change(flight, 2 * math.pi - TURN_ENTRY), n)


@pytest.mark.parametrize("path_acceleration", [0.0, 1.5, -0.5])
@pytest.mark.parametrize("change_deg", [45.0, 180.0, 270.0])
def test_turn_duration_follows_the_closed_form_of_heading_change(path_acceleration, change_deg):
    """In a level coordinated turn at horizontal normal acceleration a_n,
    psi' = a_n / V with V = V1 + a_p t, so a heading change dpsi takes
    V1 dpsi / a_n (a_p = 0) or V1 (exp(a_p dpsi / a_n) - 1) / a_p, V1 the
    speed when it begins. Both times are detected from the sampled heading,
    from 30 deg into the turn on (the steady part). Tolerance 1e-10 s: the
    heading is closed form (rounding 1e-15 rad, i.e. 1e-13 s at psi' >= 0.01
    rad/s) and the root finder stops at 1e-12 s."""
    flight = equator_turn(path_acceleration)
    dpsi = change_deg * DEG
    t1 = time_of_heading_change(flight, TURN_ENTRY)
    t2 = time_of_heading_change(flight, TURN_ENTRY + dpsi)
    speed1 = TURN_SPEED + path_acceleration * t1
    if path_acceleration == 0.0:
        expected = speed1 * dpsi / TURN_LOAD
    else:
        expected = speed1 * math.expm1(path_acceleration * dpsi / TURN_LOAD) / path_acceleration
    assert abs((t2 - t1) - expected) < 1e-10


def test_turn_ground_track_radius_is_v_squared_over_a_by_the_geodesic_diameter():
    """Points half a turn apart are a diameter apart: geodesic distance
    (geographiclib) = 2 r, r = V^2 / a_n = 2039 m, at the equator, sea level.

    East-west diameter, heading change 30 -> 210 deg (near the 0 -> 180 deg
    pair, clear of the turn entry). Neglected: the rhumb term of the heading
    rate, psi' - kappa_g V = V sin(psi) tan(L) / N, which lowers the geodesic
    curvature by up to (r/R)^2 relative (|L| <= r/M), and the Earth's
    curvature, which shortens the geodesic diameter of a circle of geodesic
    curvature 1/r by 2 r (r/R)^2 / 3. Tolerance r (r/M)^2 = 2.1e-4 m on the
    radius (found 5e-5 m; 7e-5 m for 0 -> 180 deg).

    North-south diameter, heading change 90 -> 270 deg: with L' = V cos(psi)
    / (M + h) and psi' = V / r, the meridian arc between the two points is
    r (sin 90 - sin 270) = 2 r exactly, and both lie on one meridian (the
    east rates on either side of the equator cancel pairwise), so the
    geodesic is that arc. Only the generator's integration error remains:
    absolute tolerance 1e-16 rad (0.6 nm) per step at |L| <= 3e-4 rad, tens of
    steps: tolerance 1e-8 m (found 1e-10 m).
    """
    flight = equator_turn()
    radius = TURN_SPEED**2 / TURN_LOAD
    m_equator = A * (1 - E2)

    def half_chord(change):
        traj = flight.sample([time_of_heading_change(flight, change),
                              time_of_heading_change(flight, change + math.pi)])
        return Geodesic.WGS84.Inverse(traj.lat[0] / DEG, traj.lon[0] / DEG,
                                      traj.lat[1] / DEG, traj.lon[1] / DEG)["s12"] / 2

    assert abs(half_chord(TURN_ENTRY) - radius) < radius * (radius / m_equator) ** 2
    assert abs(half_chord(90 * DEG) - radius) < 1e-8


@pytest.mark.parametrize("path_acceleration", [0.0, 1.5])
def test_turn_bank_is_atan_of_normal_load_over_standard_gravity(path_acceleration):
    """The documented coordination law: tan(phi) = V psi' / g0 = a_n / g0 in
    a level turn, with g0 = 9.80665 m/s^2 (maneuvers.py), whatever the speed.
    Definition: equal to 2 ulp (4e-16 rad) over the steady part."""
    flight = equator_turn(path_acceleration)
    np.testing.assert_allclose(flight.sample(steady_turn_times(flight, 50)).roll, TURN_BANK,
                               rtol=0, atol=4e-16)


def test_turn_side_force_is_small_bounded_and_carries_the_eotvos_term():
    """Residual lateral specific force f_b[1] in the coordinated turn.

    The bank is set by g0 and the kinematic load alone, so the body y axis,
    y = cos(phi) right - sin(phi) up, sees
    f_y = cos(phi) (a_n + c_right) - sin(phi) (gamma + c_up) with
    c = (2 Omega_ie + omega_en) x v; with tan(phi) = a_n / g0,
    f_y = sin(phi) (g0 - gamma - c_up) + cos(phi) c_right. Bound:
    |f_y| <= sin(phi) |g0 - gamma| + (2 Omega + V sec(L) / M) V. The brief's
    2 Omega V + V^2 tan L / R alone is not a bound at the equator: local gravity
    there is 0.026 m/s^2 below g0 (the documented g0 choice), which adds
    sin(phi) 0.026 = 0.012 m/s^2; f_y reaches 0.019 m/s^2 (1.9e-3 g).

    Not zero on a rotating Earth: at the equator c_up = -2 Omega v_E - V^2/R,
    so f_y(heading 090) - f_y(heading 270) = 4 Omega V sin(phi) = 0.0130 m/s^2
    (Eotvos). Neglected there: the horizontal Coriolis term 2 Omega V sin L at
    the two points (L = +-r/M), contributing <= 4 Omega V r / M = 9.4e-6 m/s^2;
    V^2 tan L / N cancels between the two. Tolerance 1e-5 m/s^2.
    """
    flight = equator_turn()
    traj = flight.sample(steady_turn_times(flight, 400))
    side = traj.f_b[:, 1]
    gamma = somigliana(traj.lat)
    m_min = A * (1 - E2)
    bound = (math.sin(TURN_BANK) * np.abs(G0 - gamma)
             + (2 * OMEGA + TURN_SPEED / (np.cos(traj.lat) * m_min)) * TURN_SPEED)
    assert np.all(np.abs(side) <= bound)
    assert np.abs(side).max() < 2e-3 * G0

    east, west = flight.sample([time_of_heading_change(flight, 90 * DEG),
                                time_of_heading_change(flight, 270 * DEG)]).f_b[:, 1]
    eotvos = 4 * OMEGA * TURN_SPEED * math.sin(TURN_BANK)
    assert abs((east - west) - eotvos) < 1e-5


@pytest.mark.parametrize("omega", [0.0, OMEGA])
def test_straight_flight_north_from_the_equator_has_only_the_coriolis_side_force(omega):
    """Level, heading north, no bank: f_b[1] is the east component of f^n.
    Transport rate omega_en = (-v_N/(M+h), 0, 0) is parallel to the east
    axis and gives no east force; the Coriolis term 2 Omega_ie x v gives
    -2 Omega V sin L. So on a non-rotating Earth (omega = 0) f_b[1] = 0 to
    rounding (it is 0 at the equator on the rotating Earth too), and on the
    rotating Earth f_b[1] = -2 Omega V sin L. Nothing neglected: tolerance
    1e-15 m/s^2 (rounding of products of size 1e-2)."""
    earth = replace(WGS84, omega=omega)
    mission = Mission("north", Start(latitude=0.0, longitude=0.5, altitude=0.0, heading=0.0,
                                     speed=TURN_SPEED), (Segment(duration=3600.0),), earth=earth)
    traj = fly(mission).sample(np.linspace(0.0, 3600.0, 13))
    expected = -2 * omega * TURN_SPEED * np.sin(traj.lat)
    assert expected[0] == 0.0
    np.testing.assert_allclose(traj.f_b[:, 1], expected, rtol=0, atol=1e-15)
    if omega:
        assert np.abs(traj.f_b[1:, 1]).min() > 1e-5  # not zero off the equator


# =============================================================================
# 7. Climb at constant flight-path angle
# =============================================================================


def test_climb_at_constant_flight_path_angle_altitude_and_meridian_distance():
    """Straight climb heading north at gamma = 6 deg, V = 150 m/s for 1200 s.

    Altitude: h0 + V sin(gamma) t; h' is constant, so the integration is exact
    to rounding; tolerance 1e-9 m (the generator's absolute altitude
    tolerance).

    Latitude: the horizontal distance s = V cos(gamma) t satisfies
    ds = (M(L) + h) dL with h = h0 + s tan(gamma), a linear equation in s
    whose integrating factor gives the quadrature
    s(L) = e^{k (L - L0)} int_{L0}^{L} (M(x) + h0) e^{-k (x - L0)} dx,
    k = tan(gamma); L(t) by root finding. Reference error <= 1e-9 m (quad to
    rounding, brentq to 1 ulp). The generator's local error tolerance is
    1e-13 |L| (M + h) = 4e-7 m per step: tolerance 1e-6 m.
    Longitude: constant (v_E = 0 exactly at heading 0), up to the rounding of
    the generator's wrap to [-pi, pi) (1 ulp of pi, 4e-16 rad).
    """
    lat0, lon0, h0, speed, gamma, duration = 0.6, 0.1, 500.0, 150.0, 6 * DEG, 1200.0
    mission = Mission("climb", Start(latitude=lat0, longitude=lon0, altitude=h0, heading=0.0,
                                     speed=speed, pitch=gamma), (Segment(duration=duration),))
    t = np.linspace(0.0, duration, 13)
    traj = fly(mission).sample(t)
    np.testing.assert_allclose(traj.alt, h0 + speed * math.sin(gamma) * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.lon, lon0, rtol=0, atol=1e-15)  # wrap to [-pi, pi): 1 ulp

    k = math.tan(gamma)

    def distance(lat):
        integral = quad(lambda x: (meridian_radius_ref(x) + h0) * math.exp(-k * (x - lat0)),
                        lat0, lat, **_QUAD)[0]
        return math.exp(k * (lat - lat0)) * integral

    for ti, lat in zip(t, traj.lat):
        s = speed * math.cos(gamma) * ti
        guess = lat0 + s / meridian_radius_ref(lat0)
        lat_ref = brentq(lambda x: distance(x) - s, guess - 1e-2, guess + 1e-2,
                         xtol=1e-16, rtol=4 * np.finfo(float).eps)
        assert abs((lat - lat_ref) * meridian_radius_ref(lat_ref)) < 1e-6


# =============================================================================
# 8. Long straight flights: meridian, parallel, rhumb line
# =============================================================================

CRUISE_SPEED = 280 * KNOT      # 144.04 m/s
CRUISE_TIME = 5 * 3600.0       # s, 2593 km


def cruise(lat0: float, lon0: float, heading: float, alt: float):
    mission = Mission("cruise", Start(latitude=lat0, longitude=lon0, altitude=alt,
                                      heading=heading, speed=CRUISE_SPEED),
                      (Segment(duration=CRUISE_TIME),))
    t = np.linspace(0.0, CRUISE_TIME, 41)
    return t, fly(mission).sample(t)


def test_long_flight_due_north_at_sea_level_covers_the_geographiclib_meridian_distance():
    """5 h at 280 kt heading 000 from 10 N at sea level: the geodesic
    distance (geographiclib, accurate to 15 nm) from the start equals V t
    and the azimuth stays 0 (a meridian is a geodesic). Tolerance 1e-6 m:
    the generator's local error tolerance 1e-13 |L| M ~ 3e-7 m per step;
    the largest difference found is 7e-8 m. Longitude: constant (1 ulp of
    pi from the generator's wrap to [-pi, pi))."""
    lat0, lon0 = 10 * DEG, 20 * DEG
    t, traj = cruise(lat0, lon0, 0.0, 0.0)
    np.testing.assert_allclose(traj.lon, lon0, rtol=0, atol=1e-15)  # wrap to [-pi, pi): 1 ulp
    for ti, lat in zip(t[1:], traj.lat[1:]):
        line = Geodesic.WGS84.Inverse(lat0 / DEG, lon0 / DEG, lat / DEG, lon0 / DEG)
        assert abs(line["s12"] - CRUISE_SPEED * ti) < 1e-6
        assert line["azi1"] == 0.0


def test_long_flight_due_east_keeps_latitude_and_longitude_rate_v_over_n_plus_h_cos_l():
    """5 h at 280 kt heading 090 at 5 km: the latitude stays put (v_N =
    V cos(pi/2 in floating point) = 9e-15 m/s drifts 1.6e-10 m in 5 h;
    tolerance 1e-9 m) and the longitude grows at exactly
    V / ((N + h) cos L) (constant along the parallel); the integration of a
    constant rate is exact to rounding of the longitude, a few ulp of 3 rad
    (3e-9 m); tolerance 1e-8 m."""
    lat0, lon0, h = 0.6, 3.0, 5000.0   # crosses the antimeridian
    t, traj = cruise(lat0, lon0, 90 * DEG, h)
    assert np.abs(traj.lat - lat0).max() * (meridian_radius_ref(lat0) + h) < 1e-9
    rate = CRUISE_SPEED / ((transverse_radius_ref(lat0) + h) * math.cos(lat0))
    east = wrap(traj.lon - (lon0 + rate * t)) * (transverse_radius_ref(lat0) + h) \
        * math.cos(lat0)
    assert np.abs(east).max() < 1e-8
    np.testing.assert_allclose(traj.alt, h, rtol=0, atol=1e-9)


RHUMB_CASES = [  # lat0, heading, altitude
    (40 * DEG, 60 * DEG, 3000.0),
    (-40 * DEG, 60 * DEG, 3000.0),
    (20 * DEG, 300 * DEG, 10000.0),
    (0.0, 135 * DEG, 0.0),
]


@pytest.mark.parametrize("lat0, heading, alt", RHUMB_CASES)
def test_long_rhumb_line_agrees_with_quadrature_and_root_finding(lat0, heading, alt):
    """5 h at 280 kt at a constant general heading and altitude: the
    generator integrates the position ODE (DOP853); the reference solves the
    rhumb-line relations by quadrature and root finding (rhumb_line), error
    <= 1e-8 m (checked above against the Mercator closed form). Tolerance
    1e-6 m north and east. Justification: the generator's local error
    tolerance is 1e-13 of the change of each coordinate since the phase began
    (found: <= 1.2e-7 m). The next test checks that this does not depend on
    the longitude origin."""
    lon0 = 5 * DEG
    t, traj = cruise(lat0, lon0, heading, alt)
    for ti, lat, lon in zip(t, traj.lat, traj.lon):
        lat_ref, lon_ref = rhumb_line(lat0, lon0, heading, CRUISE_SPEED * ti, alt)
        north, east = position_error_m(lat, lon, lat_ref, lon_ref, alt)
        assert abs(north) < 1e-6 and abs(east) < 1e-6, (ti, north, east)
    np.testing.assert_allclose(traj.alt, alt, rtol=0, atol=1e-9)


def test_long_rhumb_line_accuracy_does_not_depend_on_the_longitude_origin():
    """Rhumb lines like those of the test above (5 h at 280 kt, here from the
    equator at headings 030, 045, 060) started near the antimeridian instead
    of at 5 E must meet the same 1e-6 m: the physics is invariant under a shift of
    longitude, and the reference (rhumb_line) is exact to 1e-8 m at any
    longitude. The worst case over 4 origins x 3 headings is taken (a single
    case depends on where the integrator happens to step)."""
    worst = 0.0
    for lon0 in (170 * DEG, 179 * DEG, -179 * DEG, -170 * DEG):
        for heading in (30 * DEG, 45 * DEG, 60 * DEG):
            t, traj = cruise(0.0, lon0, heading, 0.0)
            for ti, lat, lon in zip(t, traj.lat, traj.lon):
                lat_ref, lon_ref = rhumb_line(0.0, lon0, heading, CRUISE_SPEED * ti, 0.0)
                worst = max(worst, *map(abs, position_error_m(lat, lon, lat_ref, lon_ref, 0.0)))
    assert worst < 1e-6, f"worst position difference {worst:.2e} m"
