"""The unaided 9-state core at rest against closed forms.

Oracles: the closed forms of /work/shared/spec/REFERENCES.md ("Unaided INS, single
channel", "9-state core at rest", "Baro-inertial loop"), which are the textbook results
of Britting (Inertial Navigation Systems Analysis, 1971), Titterton and Weston
(Strapdown Inertial Navigation Technology, ch. 12) and Widnall and Sinha (1980), and
the psi-angle closed form derived below. Solver: ``scipy.linalg.expm(F t)`` applied to
the core's own F (``ErrorModel.evaluate(...).core``); at rest F is constant, so this
is the exact transition matrix, independent of any covins propagator.

Drive. The tests build the rest drive themselves with f^n = (0, 0, g) and g the
model's own gravity (``rest_drive`` uses WGS-84 normal gravity, which changes the
Schuler frequency to sqrt(gamma(L) / R): that is tested separately). Position errors
are shown as distances: east E = r cos L dlon, north N = r dlat (r = R at h = 0).

The psi-angle decomposition (Benson, IEEE Trans. AES-11(4), 1975). With
dtheta = (-dlat, dlon cos L, dlon sin L) = (-N, E, E tan L) / R, the error angle of
the computed navigation frame, let psi = phi - dtheta. At rest the core gives
dtheta' = domega_en and dOmega_ie = Omega_ie x dtheta, so

    psi' = -Omega_ie x psi + u                              (exactly)
    z'' + 2 j w_f z' + w_s^2 z = g (-psi_N + j psi_E) + a   (exactly, vertical removed)

with z = E + j N, w_s^2 = g / R, w_f = Omega sin L, u the constant forcing of the
tilt rates (a gyro drift eps enters as u = -C eps, the core's phi' = ... - C dw) and
a = a_E + j a_N the constant forcing of the horizontal velocity rates. The horizontal
closed form :func:`rest_closed_form` solves these two equations (psi by Rodrigues'
formula, z by undetermined coefficients); it contains every closed form of
REFERENCES.md for the rotating Earth as a special case.

Tolerances. expm on these matrices reproduces the closed forms to about 1e-13 of
the response amplitude (measured), so exact closed forms are asserted to 1e-9 of the
amplitude (scale-relative: pointwise relative errors are meaningless at zero
crossings); eigenvalues to 1e-9 relative. Where a closed form is approximate the
tolerance is its stated order, derived in the test's docstring.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from covins.earth import WGS84, normal_gravity
from covins.frames import skew
from covins.models import BaroLoop, ErrorModel, SphericalEarth, load_model
from covins.models.alignment import rest_drive
from covins.models.core import Drive, core_states, schuler_frequency

ARCMIN = math.pi / (180 * 60)
FT = 0.3048
HOUR = 3600.0
EXACT = 1e-9                      # scale-relative tolerance of exact closed forms

#: The horizontal core (vertical channel removed), in the core's order.
HORIZONTAL = ("lon", "lat", "vel_e", "vel_n", "tilt_e", "tilt_n", "tilt_u")
VERTICAL = ("alt", "vel_u")


# -- helpers ------------------------------------------------------------------------------

def unaided(**earth) -> ErrorModel:
    """The pinson9 preset (no baro loop), with SphericalEarth fields replaced by ``earth``."""
    model = load_model("pinson9")
    return dataclasses.replace(model, earth=dataclasses.replace(model.earth, **earth))


def with_baro(model: ErrorModel, baro: BaroLoop) -> ErrorModel:
    """``model`` with another baro loop (the core states follow the loop's order)."""
    return dataclasses.replace(model, baro=baro, core=core_states(baro))


def at_rest(model: ErrorModel, lat: float, f_up: float | None = None) -> Drive:
    """A one-sample drive at rest, level, at h = 0, with f^n = (0, 0, f_up).

    ``f_up`` defaults to the model's own gravity, so that the specific force and the
    mechanization's gravity agree and the closed forms are exact.
    """
    f = np.array([[0.0, 0.0, model.earth.gravity if f_up is None else f_up]])
    return Drive(time=np.zeros(1), lat=np.array([lat]), alt=np.zeros(1),
                 ground_speed=np.zeros(1), vel=np.zeros((1, 3)), f_n=f,
                 c_sn=np.eye(3)[None], f_s=f, w_s=np.zeros((1, 3)))


def index(model: ErrorModel, names) -> list[int]:
    """Positions of core states (short names such as ``"lat"``) in the model's layout."""
    return [model.layout.index(f"core.{n}") for n in names]


def core_matrix(model: ErrorModel, lat: float, names=None,
                drive: Drive | None = None) -> np.ndarray:
    """F of the core at rest at ``lat``, restricted to the states ``names`` (all if None)."""
    F = model.evaluate(drive or at_rest(model, lat)).core[0]
    if names is None:
        return F
    k = index(model, names)
    return F[np.ix_(k, k)]


def propagate(F: np.ndarray, x0, times, forcing=None) -> np.ndarray:
    """x(t) = expm(F t) x0 at each time, shape (N, n).

    ``forcing`` (n,) is a constant input b of x' = F x + b, carried as an extra
    constant state of value 1 (the augmented matrix [[F, b], [0, 0]]).
    """
    x0 = np.asarray(x0, dtype=float)
    if forcing is not None:
        n = F.shape[0]
        Fa = np.zeros((n + 1, n + 1))
        Fa[:n, :n], Fa[:n, n] = F, forcing
        return propagate(Fa, np.append(x0, 1.0), times)[:, :n]
    return np.array([expm(F * t) @ x0 for t in np.atleast_1d(times)])


def scale_error(actual, expected) -> float:
    """max |actual - expected| / max |expected| (the error relative to the amplitude)."""
    expected = np.asarray(expected)
    return float(np.max(np.abs(np.asarray(actual) - expected)) / np.max(np.abs(expected)))


def assert_states_close(x: np.ndarray, want: np.ndarray, earth: SphericalEarth, lat: float,
                        rel: float = EXACT) -> None:
    """Horizontal states x, want (N, 7) agree state by state to ``rel`` of the amplitude.

    States are compared in balanced units (metres: E, N, dv / w_s, R phi) so that a
    state that does not move in a case (e.g. the velocities after a longitude error) is
    checked against 1e-6 of the largest state's amplitude instead of its own zero.
    """
    w_s = math.sqrt(earth.gravity / earth.radius)
    units = np.array([earth.radius * math.cos(lat), earth.radius, 1 / w_s, 1 / w_s,
                      earth.radius, earth.radius, earth.radius])
    x, want = x * units, want * units
    amp = np.max(np.abs(want), axis=0)
    floor = 1e-6 * amp.max()
    for k, name in enumerate(HORIZONTAL):
        err = np.max(np.abs(x[:, k] - want[:, k]))
        assert err <= rel * max(amp[k], floor), (name, err, amp[k])


def horizontal_state(**values) -> np.ndarray:
    """A horizontal state vector (order :data:`HORIZONTAL`) from named entries."""
    x = np.zeros(len(HORIZONTAL))
    for name, v in values.items():
        x[HORIZONTAL.index(name)] = v
    return x


def distances(x: np.ndarray, earth: SphericalEarth, lat: float):
    """East and north position errors (m) of horizontal states x (N, 7)."""
    return (earth.radius * math.cos(lat) * x[:, HORIZONTAL.index("lon")],
            earth.radius * x[:, HORIZONTAL.index("lat")])


def psi_angles(x: np.ndarray, earth: SphericalEarth, lat: float) -> np.ndarray:
    """psi = phi - dtheta of horizontal states x (N, 7), shape (N, 3)."""
    dlon, dlat = x[:, HORIZONTAL.index("lon")], x[:, HORIZONTAL.index("lat")]
    dtheta = np.stack([-dlat, dlon * math.cos(lat), dlon * math.sin(lat)], -1)
    return x[:, 4:7] - dtheta


def rest_closed_form(earth: SphericalEarth, lat: float, t, x0, tilt_rate=(0.0, 0.0, 0.0),
                     accel=(0.0, 0.0)) -> np.ndarray:
    """Exact horizontal response of the core at rest, h = 0 (psi-angle form).

    Solves, for a rotating Earth (Omega > 0),

        psi' = -Omega_ie x psi + u,
        z'' + 2 j w_f z' + w_s^2 z = g (-psi_N + j psi_E) + a_E + j a_N,

    (module docstring) from the core state ``x0`` (order :data:`HORIZONTAL`, SI), with
    u = ``tilt_rate`` (rad/s, added to phi') and a = ``accel`` (m/s^2, added to dv_E',
    dv_N'). With K = [Omega_hat x], Rodrigues' formula gives

        psi(t) = (I + K^2) psi0 - K u / Omega + (I + K^2) u t
                 + (K u / Omega - K^2 psi0) cos(Omega t) - (K psi0 + K^2 u / Omega) sin(Omega t),

    so the forcing is P0 + P1 t + P+ e^{j Omega t} + P- e^{-j Omega t}. The particular
    solution is alpha + beta t + c+ e^{j Omega t} + c- e^{-j Omega t} with
    beta = g P1 / w_s^2, alpha = (g P0 - 2 j w_f beta) / w_s^2,
    c+- = g P+- / D(+-Omega), D(nu) = w_s^2 - nu^2 - 2 w_f nu; the homogeneous part is
    A e^{j (W - w_f) t} + B e^{-j (W + w_f) t}, W = sqrt(w_s^2 + w_f^2), fitted to
    z(0), z'(0). Returns the states (N, 7) in the order :data:`HORIZONTAL`.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    x0 = np.asarray(x0, dtype=float)
    R, g, om = earth.radius, earth.gravity, earth.earth_rate
    ws2 = g / R
    wf = om * math.sin(lat)
    W = math.sqrt(ws2 + wf * wf)
    u = np.asarray(tilt_rate, dtype=float)
    K = skew(np.array([0.0, math.cos(lat), math.sin(lat)]))
    K2 = K @ K

    e0, n0 = R * math.cos(lat) * x0[0], R * x0[1]
    psi0 = x0[4:7] - np.array([-n0, e0, e0 * math.tan(lat)]) / R
    coef = {"const": psi0 + K2 @ psi0 - K @ u / om, "t": (np.eye(3) + K2) @ u,
            "cos": K @ u / om - K2 @ psi0, "sin": -K @ psi0 - K2 @ u / om}

    def p(vec):
        return -vec[1] + 1j * vec[0]

    P0 = p(coef["const"]) + (accel[0] + 1j * accel[1]) / g
    P1 = p(coef["t"])
    Pp = (p(coef["cos"]) - 1j * p(coef["sin"])) / 2
    Pm = (p(coef["cos"]) + 1j * p(coef["sin"])) / 2

    def D(nu):
        return ws2 - nu * nu - 2 * wf * nu

    beta = g * P1 / ws2
    alpha = (g * P0 - 2j * wf * beta) / ws2
    cp, cm = g * Pp / D(om), g * Pm / D(-om)
    ep, em = np.exp(1j * om * t), np.exp(-1j * om * t)
    zp = alpha + beta * t + cp * ep + cm * em
    zp_dot = beta + 1j * om * (cp * ep - cm * em)

    s1, s2 = 1j * (W - wf), -1j * (W + wf)
    d0 = (e0 + 1j * n0) - (alpha + cp + cm)
    d1 = (x0[2] + 1j * x0[3]) - (beta + 1j * om * (cp - cm))
    A = (d1 - s2 * d0) / (s1 - s2)
    B = d0 - A
    z = zp + A * np.exp(s1 * t) + B * np.exp(s2 * t)
    z_dot = zp_dot + s1 * A * np.exp(s1 * t) + s2 * B * np.exp(s2 * t)

    psi = (coef["const"][:, None] + np.outer(coef["t"], t)
           + np.outer(coef["cos"], np.cos(om * t)) + np.outer(coef["sin"], np.sin(om * t)))
    east, north = z.real, z.imag
    phi = psi + np.stack([-north, east, east * math.tan(lat)]) / R
    return np.column_stack([east / (R * math.cos(lat)), north / R, z_dot.real, z_dot.imag,
                            phi.T])


def rest_polynomial(earth: SphericalEarth, lat: float, baro: BaroLoop) -> np.ndarray:
    """Roots of the characteristic polynomial of the full core at rest (rad/s).

    psi is decoupled (eigenvalues 0, +/- j Omega); with vU = (s + k1) h from the
    altitude row, (E, N, h) satisfy M(s) (E, N, h)' = 0 with

        M = [[a, -2 w_f s, 2 Omega cos L (s + k1)],
             [2 w_f s, a, 0],
             [-2 Omega cos L s, 0, b]],   a = s^2 + w_s^2,
        b = s^2 + k1 s + k2 - 2 w_s^2 (- k3 / s with a third-order loop),

    so det M = a^2 b + 4 w_f^2 s^2 b + 4 Omega^2 cos^2 L s (s + k1) a (times s for the
    third-order loop). Roots are found in sigma = s / w_s, where the coefficients are
    O(1..1e3), then scaled back.
    """
    P = np.polynomial.Polynomial
    ws = math.sqrt(earth.gravity / earth.radius)
    om, wf = earth.earth_rate / ws, earth.earth_rate * math.sin(lat) / ws
    oc = earth.earth_rate * math.cos(lat) / ws
    k1, k2, k3 = (baro.k1 / ws, baro.k2 / ws**2, baro.k3 / ws**3) if baro.order else (0, 0, 0)
    s = P([0.0, 1.0])
    a = s * s + 1
    b = s * s + k1 * s + k2 - 2
    det = a * a * b + 4 * wf**2 * s * s * b + 4 * oc**2 * s * (s + k1) * a
    if baro.order == 3:
        b3 = b * s + k3
        det = a * a * b3 + 4 * wf**2 * s * s * b3 + 4 * oc**2 * s * s * (s + k1) * a
    psi_block = s * (s * s + om * om)
    return (psi_block * det).roots() * ws


def assert_same_spectrum(actual, expected, rel: float, floor: float) -> None:
    """Each expected eigenvalue matched by a distinct computed one within rel |lambda| + floor."""
    remaining = list(np.asarray(actual, dtype=complex))
    assert len(remaining) == len(expected)
    for lam in sorted(np.asarray(expected, dtype=complex), key=abs, reverse=True):
        k = int(np.argmin([abs(mu - lam) for mu in remaining]))
        assert abs(remaining[k] - lam) <= rel * abs(lam) + floor, (lam, remaining[k])
        remaining.pop(k)


# -- 1. single-channel Schuler loop, non-rotating Earth -----------------------------------

def test_schuler_period_of_the_seed_constants():
    """T_s = 2 pi sqrt(R / g) = 84.515 min for the seed's R = 20,925,640 ft and
    g = 32.12698510 ft/s^2 (REFERENCES.md's 84.4 min is for R = 6371 km, g = 9.80665)."""
    earth = unaided().earth
    w_s = math.sqrt(earth.gravity / earth.radius)
    assert schuler_frequency(earth) == pytest.approx(w_s, rel=1e-15)
    assert 2 * math.pi / w_s / 60 == pytest.approx(84.5148, abs=1e-4)
    assert round(2 * math.pi * math.sqrt(6371e3 / 9.80665) / 60, 1) == 84.4   # 84.406 min


def single_channel(source: str, value: float, w: float, R: float, g: float, t):
    """REFERENCES.md's zero-state responses (position, velocity, tilt) of
    x' = v, v' = -g phi + b_a, phi' = v / R + eps to one source."""
    c, s = np.cos(w * t), np.sin(w * t)
    if source == "dv0":
        return value * s / w, value * c, value / (R * w) * s
    if source == "phi0":
        return -R * value * (1 - c), -math.sqrt(g * R) * value * s, value * c
    if source == "b_a":
        return value * (1 - c) / w**2, value / w * s, value / g * (1 - c)
    if source == "eps":
        return -R * value * (t - s / w), -R * value * (1 - c), value / w * s
    raise ValueError(source)


#: How the single-channel model sits in the core (Omega = 0): per channel, the core's
#: position, velocity and tilt states, the sign of phi in terms of the tilt state, and
#: the factor from the position state to the distance x.
CHANNELS = {
    # N: dlat' = dv_N / R, dv_N' = g tilt_e, tilt_e' = -dv_N / R: phi = -tilt_e, x = R dlat
    "north": ("lat", "vel_n", "tilt_e", -1.0, lambda R, L: R),
    # E: dlon' = dv_E / (R cos L), dv_E' = -g tilt_n, tilt_n' = dv_E / R: phi = tilt_n
    "east": ("lon", "vel_e", "tilt_n", +1.0, lambda R, L: R * math.cos(L)),
}


@pytest.mark.parametrize("channel", CHANNELS)
@pytest.mark.parametrize("source, value", [("dv0", 1 * FT), ("phi0", 1 * ARCMIN),
                                           ("b_a", 30e-6 * 9.80665),
                                           ("eps", 0.01 * math.pi / 180 / HOUR)])
def test_non_rotating_channel_is_the_single_channel_schuler_loop(channel, source, value):
    """With Omega = 0 each horizontal channel of the core is exactly the Schuler loop of
    REFERENCES.md (Titterton and Weston ch. 12; Britting 1971), sources one at a time,
    over 4 Schuler periods. Exact: 1e-9 of each response's amplitude."""
    model, lat = unaided(earth_rate=0.0), math.radians(45.0)
    R, g = model.earth.radius, model.earth.gravity
    w = math.sqrt(g / R)
    pos, vel, tilt, sign, to_distance = CHANNELS[channel]
    F = core_matrix(model, lat, HORIZONTAL)
    k_pos, k_vel, k_tilt = (HORIZONTAL.index(n) for n in (pos, vel, tilt))
    x0, b = np.zeros(len(HORIZONTAL)), np.zeros(len(HORIZONTAL))
    if source == "dv0":
        x0[k_vel] = value
    elif source == "phi0":
        x0[k_tilt] = sign * value
    elif source == "b_a":
        b[k_vel] = value
    else:
        b[k_tilt] = sign * value
    t = np.linspace(0.0, 4 * 2 * math.pi / w, 401)
    x = propagate(F, x0, t, forcing=b)

    expected = single_channel(source, value, w, R, g, t)
    actual = (to_distance(R, lat) * x[:, k_pos], x[:, k_vel], sign * x[:, k_tilt])
    for got, want in zip(actual, expected):
        assert scale_error(got, want) < EXACT
    if source in ("dv0", "phi0"):          # the zero-state response returns after T_s
        T_s = 2 * math.pi / w
        assert np.allclose(propagate(F, x0, T_s)[0], x0, rtol=0, atol=EXACT * np.abs(x0).max())


def test_non_rotating_channels_are_decoupled():
    """With Omega = 0 a north velocity error leaves the east channel untouched (the
    single-channel model is exact, not only its north part)."""
    model, lat = unaided(earth_rate=0.0), math.radians(45.0)
    F = core_matrix(model, lat, HORIZONTAL)
    x = propagate(F, horizontal_state(vel_n=FT), np.linspace(0, 8 * HOUR, 97))
    east = [HORIZONTAL.index(n) for n in ("lon", "vel_e", "tilt_n", "tilt_u")]
    assert np.all(x[:, east] == 0.0)


# -- 2. eigenvalues of the horizontal core on the rotating Earth --------------------------

def horizontal_spectrum(earth: SphericalEarth, lat: float, f_up: float | None = None):
    """0, +/- j Omega, +/- j (W +/- w_f): W = sqrt(w_s^2 + w_f^2), w_s^2 = f / R."""
    om = earth.earth_rate
    wf = om * math.sin(lat)
    W = math.sqrt((f_up or earth.gravity) / earth.radius + wf * wf)
    return np.array([0.0, 1j * om, -1j * om, 1j * (W + wf), -1j * (W + wf),
                     1j * (W - wf), -1j * (W - wf)])


@pytest.mark.parametrize("lat_deg", [-70.0, -20.0, 0.0, 30.0, 45.0, 60.0, 85.0])
def test_horizontal_eigenvalues_are_earth_rate_and_foucault_split_schuler(lat_deg):
    """REFERENCES.md, 9-state core at rest: with the vertical channel removed the
    eigenvalues are exactly 0, +/- j Omega, +/- j (sqrt(w_s^2 + w_f^2) +/- w_f),
    w_f = Omega sin L. 1e-9 relative; the zero eigenvalue to 1e-9 Omega."""
    model, lat = unaided(), math.radians(lat_deg)
    eig = np.linalg.eigvals(core_matrix(model, lat, HORIZONTAL))
    assert_same_spectrum(eig, horizontal_spectrum(model.earth, lat), rel=EXACT,
                         floor=EXACT * model.earth.earth_rate)


def test_foucault_split_periods_at_45_deg():
    """REFERENCES.md quotes 81.01 and 88.04 min at 45 deg for R = 6,378,137 m,
    g = 9.80665 m/s^2: the core gives 81.0141 and 88.0379 min (agreement to the quoted
    digits; Schuler 84.4530 min, sidereal day 23.9345 h). Omega = 7.2921151e-5 rad/s."""
    model, lat = unaided(radius=6378137.0, gravity=9.80665), math.radians(45.0)
    eig = np.linalg.eigvals(core_matrix(model, lat, HORIZONTAL))
    w = np.sort(np.abs(eig.imag[eig.imag > 0]))          # Omega, W - w_f, W + w_f
    periods = 2 * math.pi / w
    assert periods[1] / 60 == pytest.approx(88.0379, abs=1e-4)
    assert periods[2] / 60 == pytest.approx(81.0141, abs=1e-4)
    assert round(periods[2] / 60, 2) == 81.01 and round(periods[1] / 60, 2) == 88.04
    assert periods[0] / HOUR == pytest.approx(23.9345, abs=1e-4)


def test_rest_drive_normal_gravity_sets_the_schuler_frequency():
    """``rest_drive`` puts WGS-84 normal gravity gamma(L) in f^n, while the tilt rates use
    1 / R: the horizontal modes are then exactly those of w_s^2 = gamma(L) / R (not the
    model's g / R; at 45 deg gamma = 9.8062 vs g = 9.7923, T_s shorter by 0.07 %)."""
    model, lat = unaided(), math.radians(45.0)
    gamma = float(normal_gravity(WGS84, lat, 0.0))
    F = core_matrix(model, lat, HORIZONTAL,
                    drive=rest_drive(model, WGS84, lat, 0.0, [0.3]))
    eig = np.linalg.eigvals(F)
    assert_same_spectrum(eig, horizontal_spectrum(model.earth, lat, f_up=gamma), rel=EXACT,
                         floor=EXACT * model.earth.earth_rate)
    assert gamma / model.earth.gravity - 1 == pytest.approx(1.42e-3, abs=1e-5)


# -- 3. Foucault-modulated response to an initial north velocity error --------------------

@pytest.mark.parametrize("lat_deg", [45.0, 20.0, -60.0])
def test_north_velocity_error_gives_the_exact_foucault_modulated_schuler_response(lat_deg):
    """REFERENCES.md: E = (dv0/W) sin(W t) sin(w_f t), N = (dv0/W) sin(W t) cos(w_f t).

    Exact for this core, not an approximation: for a pure velocity error psi(0) = 0 and
    psi' = -Omega x psi holds exactly at rest (module docstring), so psi stays 0 and the
    tilt coupling to earth rate (the dOmega_ie dL and Omega x phi terms) adds nothing;
    the core also has no centrifugal Omega x Omega x dR terms, the one approximation of
    the textbook derivation. Hence 1e-9 of dv0/W over 8 h, plus the velocities
    (derivatives of the same closed form). Using w_s for W would be off by metres
    (asserted, to show the test can tell).
    """
    model, lat = unaided(), math.radians(lat_deg)
    earth = model.earth
    dv0 = 1 * FT
    ws = math.sqrt(earth.gravity / earth.radius)
    wf = earth.earth_rate * math.sin(lat)
    W = math.hypot(ws, wf)
    t = np.linspace(0.0, 8 * HOUR, 961)
    x = propagate(core_matrix(model, lat, HORIZONTAL), horizontal_state(vel_n=dv0), t)
    east, north = distances(x, earth, lat)
    S, C = np.sin(W * t), np.cos(W * t)
    sf, cf = np.sin(wf * t), np.cos(wf * t)
    amp = dv0 / W
    assert np.max(np.abs(east - amp * S * sf)) < EXACT * amp
    assert np.max(np.abs(north - amp * S * cf)) < EXACT * amp
    assert scale_error(x[:, 2], dv0 * (C * sf + wf / W * S * cf)) < EXACT
    assert scale_error(x[:, 3], dv0 * (C * cf - wf / W * S * sf)) < EXACT
    naive = dv0 / ws * np.sin(ws * t) * cf
    assert np.max(np.abs(north - naive)) > 1.0          # metres after 8 h


@pytest.mark.parametrize("lat_deg", [45.0, -30.0])
@pytest.mark.parametrize("case", ["lon", "lat", "vel_e", "vel_n", "tilt_e", "tilt_n",
                                  "tilt_u", "gyro", "accel"])
def test_horizontal_core_matches_the_psi_angle_closed_form(case, lat_deg):
    """Every horizontal state against :func:`rest_closed_form` over 30 h, for each
    initial error and for constant gyro (tilt-rate) and accelerometer forcing. Exact
    (the psi decomposition is an identity of this core at rest): 1e-9 of each state's
    amplitude (balanced units, :func:`assert_states_close`). A longitude error alone is the
    zero eigenvalue's mode (psi0 = -dlon Omega_hat, along the polar axis): it stays
    constant and nothing else moves."""
    model, lat = unaided(), math.radians(lat_deg)
    gyro, accel = np.zeros(3), np.zeros(2)
    x0 = np.zeros(len(HORIZONTAL))
    if case == "gyro":
        gyro = np.array([1.0, -2.0, 0.5]) * 0.01 * math.pi / 180 / HOUR
    elif case == "accel":
        accel = np.array([-20e-6, 30e-6]) * 9.80665
    else:
        x0 = horizontal_state(**{case: {"vel_e": FT, "vel_n": FT}.get(case, ARCMIN)})
    b = np.concatenate([[0.0, 0.0], accel, gyro])
    t = np.linspace(0.0, 30 * HOUR, 721)
    x = propagate(core_matrix(model, lat, HORIZONTAL), x0, t, forcing=b)
    want = rest_closed_form(model.earth, lat, t, x0, tilt_rate=gyro, accel=accel)
    assert_states_close(x, want, model.earth, lat)


# -- 4. the sidereal (24 h) mode ----------------------------------------------------------

def test_initial_azimuth_error_rotates_psi_with_the_sidereal_period():
    """psi' = -Omega_ie x psi: an initial azimuth error phi_U0 (psi0 = (0, 0, phi_U0))
    rotates about the polar axis with period 2 pi / Omega = 23.9345 h and is back to
    psi0 after exactly one sidereal day (1e-9 of |psi0|). Its position response is the
    earth-rate one, E = -R phi_U0 sin L cos L (1 - cos Omega t), N = -R phi_U0 cos L
    sin Omega t, plus a Schuler ripple: with z(0) = z'(0) = 0 but the quasi-static
    solution's velocity R p'(0) = -j R Omega cos L phi_U0 at t = 0, the ripple amplitude
    is R phi_U0 cos L Omega / W (5.9 % of R phi_U0 cos L) and the quasi-static part is
    off by O((Omega / w_s)^2); with the O(Omega / w_s) = 6 % corrections to the ripple,
    bound used: 1.1 R |phi_U0| cos L Omega / W.
    """
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    om, R = earth.earth_rate, earth.radius
    a = ARCMIN
    T_sid = 2 * math.pi / om
    assert T_sid / HOUR == pytest.approx(23.9345, abs=1e-4)
    F = core_matrix(model, lat, HORIZONTAL)
    x0 = horizontal_state(tilt_u=a)
    t = np.linspace(0.0, 2 * T_sid, 577)
    x = propagate(F, x0, t)
    psi = psi_angles(x, earth, lat)
    c, s = math.cos(lat), math.sin(lat)
    polar = np.array([0.0, c, s])
    K = skew(polar)
    rotated = np.array([(np.eye(3) - math.sin(om * tk) * K
                         + (1 - math.cos(om * tk)) * K @ K) @ [0, 0, a] for tk in t])
    assert np.max(np.abs(psi - rotated)) < EXACT * a
    back = psi_angles(propagate(F, x0, [T_sid]), earth, lat)[0]
    assert np.max(np.abs(back - [0.0, 0.0, a])) < EXACT * a

    east, north = distances(x, earth, lat)
    W = math.hypot(math.sqrt(earth.gravity / R), om * s)
    ripple = 1.1 * R * a * c * om / W
    assert np.max(np.abs(east + R * a * s * c * (1 - np.cos(om * t)))) < ripple
    assert np.max(np.abs(north + R * a * c * np.sin(om * t))) < ripple
    assert np.max(np.abs(north)) > 0.9 * R * a * c            # the 24 h mode is there


def polar_rate(earth: SphericalEarth, lat: float, eps_n: float, eps_u: float) -> float:
    """REFERENCES.md: east error rate R cos L (eps_N cos L + eps_U sin L), m/s."""
    return earth.radius * math.cos(lat) * (eps_n * math.cos(lat) + eps_u * math.sin(lat))


@pytest.mark.parametrize("lat_deg", [30.0, 45.0, -60.0])
@pytest.mark.parametrize("axis", ["north", "up"])
def test_polar_axis_gyro_drift_gives_a_secular_east_error(axis, lat_deg):
    """A gyro drift eps (nav axes; it enters as phi' = ... - eps) grows psi along the
    polar axis at eps . Omega_hat, and E = -R psi_N, so E grows at
    R cos L (eps_N cos L + eps_U sin L) (REFERENCES.md; Britting 1971).

    Measured rate: E(T) / T at T = 10 sidereal days. At a whole number of sidereal days
    the 24 h terms are back to their t = 0 values, so E(T) - rate T = z_h(T) - z_h(0),
    z_h the Schuler (homogeneous) part. Its amplitude is |z_p'(0)| / W plus
    |z_p(0)| = O(R eps Omega / w_s^2), with |z_p'(0)| = R eps (1 + O((Omega / w_s)^2)),
    z_p the particular (secular + 24 h) solution: tolerance 2 (1.1 R |eps| / W) / T,
    0.3 to 0.8 % of the rate here. (The exact response is also checked against
    :func:`rest_closed_form` above.)
    """
    model, lat = unaided(), math.radians(lat_deg)
    earth = model.earth
    eps_value = 0.01 * math.pi / 180 / HOUR
    eps = {"north": np.array([0.0, eps_value, 0.0]), "up": np.array([0.0, 0.0, eps_value])}[axis]
    forcing = np.concatenate([np.zeros(4), -eps])
    T = 10 * 2 * math.pi / earth.earth_rate
    x = propagate(core_matrix(model, lat, HORIZONTAL), np.zeros(7), [T], forcing=forcing)
    east, _ = distances(x, earth, lat)
    rate = polar_rate(earth, lat, eps[1], eps[2])
    W = math.hypot(math.sqrt(earth.gravity / earth.radius), earth.earth_rate * math.sin(lat))
    tol = 2 * 1.1 * earth.radius * eps_value / W / T
    assert abs(east[0] / T - rate) < tol
    assert tol < 0.01 * abs(rate)                        # the test resolves the rate


def test_north_gyro_drift_rate_matches_the_peer_value():
    """pyins (nmayorov/pyins, examples/error_dynamics.ipynb) [pub]: a north gyro bias of
    1e-7 rad/s grows the longitude error at 1.72 km/h at 30 deg (its flight at 90 m/s
    eastward; the polar-axis rate R eps_N cos^2 L does not depend on the speed)."""
    model, lat = unaided(), math.radians(30.0)
    assert polar_rate(model.earth, lat, 1e-7, 0.0) * HOUR / 1e3 == pytest.approx(1.72, abs=5e-3)


def test_east_gyro_drift_stays_bounded():
    """An east drift is perpendicular to the polar axis: psi stays within 2 |eps| / Omega
    (a circle of the 24 h mode), so |z| <= R 2 |eps| / Omega (1 + O(Omega / w_s)) over
    any time -- bound 2.2 R |eps| / Omega asserted over 10 days, against a polar-axis
    drift of the same size, which reaches many times that."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    eps = 0.01 * math.pi / 180 / HOUR
    t = np.linspace(0.0, 10 * 86400.0, 2401)
    F = core_matrix(model, lat, HORIZONTAL)
    bound = 2.2 * earth.radius * eps / earth.earth_rate
    x = propagate(F, np.zeros(7), t, forcing=np.concatenate([np.zeros(4), [-eps, 0, 0]]))
    east, north = distances(x, earth, lat)
    assert np.max(np.hypot(east, north)) < bound
    y = propagate(F, np.zeros(7), t[-1:], forcing=np.concatenate([np.zeros(4), [0, -eps, 0]]))
    assert abs(distances(y, earth, lat)[0][0]) > 5 * bound


# -- 5. the vertical channel --------------------------------------------------------------

def test_unaided_vertical_block_has_the_real_pair_sqrt_2g_over_r():
    """REFERENCES.md: the (alt, vel_u) block at rest is [[0, 1], [2 g / R, 0]], real pair
    +/- sqrt(2 g / R) = +/- 1.75231e-3 1/s (time constant 570.7 s). Exact, 1e-12."""
    model = unaided()
    earth = model.earth
    lam0 = math.sqrt(2 * earth.gravity / earth.radius)
    block = core_matrix(model, math.radians(45.0), VERTICAL)
    np.testing.assert_allclose(block, [[0.0, 1.0], [lam0**2, 0.0]], rtol=1e-15, atol=0)
    eig = np.sort(np.linalg.eigvals(block).real)
    np.testing.assert_allclose(eig, [-lam0, lam0], rtol=1e-12)
    assert 1 / lam0 == pytest.approx(570.68, abs=0.01)


@pytest.mark.parametrize("lat_deg", [0.0, 45.0, 80.0])
def test_coriolis_coupling_lowers_the_divergent_vertical_root(lat_deg):
    """The full unaided core couples dv_U and dv_E by Coriolis (dv_E' -= 2 Omega cos L dv_U,
    dv_U' += 2 Omega cos L dv_E). Its exact eigenvalues are the roots of
    s (s^2 + Omega^2) det M(s) (:func:`rest_polynomial`): asserted to 1e-9 relative. At
    s^2 = u near 2 w_s^2, det M = (u + w_s^2)^2 (u - 2 w_s^2) + 4 w_f^2 u (u - 2 w_s^2)
    + 4 Omega^2 cos^2 L u (u + w_s^2) gives u = 2 w_s^2 - (8/3) Omega^2 cos^2 L, i.e.

        lambda = sqrt(2 g / R) - (4/3) Omega^2 cos^2 L / sqrt(2 g / R)

    to first order; the next terms are O((Omega / w_s)^2) ~ 3.5e-3 relative to the shift
    (tolerance 1e-2 of the shift; the shift itself is 2.3e-3 cos^2 L of lambda).
    """
    model, lat = unaided(), math.radians(lat_deg)
    earth = model.earth
    eig = np.linalg.eigvals(core_matrix(model, lat))
    exact = rest_polynomial(earth, lat, model.baro)
    assert_same_spectrum(eig, exact, rel=EXACT, floor=EXACT * earth.earth_rate)
    lam0 = math.sqrt(2 * earth.gravity / earth.radius)
    lam = max(eig.real)
    shift = -4 / 3 * (earth.earth_rate * math.cos(lat)) ** 2 / lam0
    assert abs((lam - lam0) - shift) <= 1e-2 * abs(shift) + EXACT * lam0
    if lat_deg < 80:
        assert lam - lam0 < -1e-3 * lam0 * math.cos(lat) ** 2      # the coupling is visible


def test_second_order_baro_loop_roots():
    """pinson9-baro (k1 = 3e-2, k2 = 3e-4): the (alt, vel_u) block has exactly the roots
    of s^2 + k1 s + k2 - 2 g / R (REFERENCES.md, baro-inertial loop): -0.015 +/- 0.00848 j,
    zeta = 0.87. The full core (Coriolis-coupled) matches :func:`rest_polynomial` to 1e-9
    and has no eigenvalue with a positive real part: its largest real part is 0 (the
    psi modes 0, +/- j Omega) up to rounding, 1e-12 of |lambda|max ~ 2e-14 1/s. The
    exact polynomial's Schuler/Foucault roots get real parts of about -2.7e-7 1/s (the
    Coriolis coupling to the damped vertical channel): damped, not growing.
    """
    model, lat = load_model("pinson9-baro"), math.radians(45.0)
    earth, baro = model.earth, model.baro
    assert (baro.order, baro.k1, baro.k2) == (2, 3e-2, 3e-4)
    block = core_matrix(model, lat, VERTICAL)
    roots = np.roots([1.0, baro.k1, baro.k2 - 2 * earth.gravity / earth.radius])
    assert_same_spectrum(np.linalg.eigvals(block), roots, rel=1e-12, floor=0.0)
    assert roots[0].real == pytest.approx(-0.015, rel=1e-12)
    assert abs(roots[0].imag) == pytest.approx(0.00848, abs=5e-6)
    assert -roots[0].real / abs(roots[0]) == pytest.approx(0.87, abs=5e-3)

    eig = np.linalg.eigvals(core_matrix(model, lat))
    exact = rest_polynomial(earth, lat, baro)
    assert_same_spectrum(eig, exact, rel=EXACT, floor=EXACT * earth.earth_rate)
    assert max(eig.real) <= 1e-12 * max(abs(eig))
    assert max(exact.real) <= 1e-12 * max(abs(exact))


def test_third_order_baro_loop_roots():
    """BaroLoop.triple_pole(0.01) (Widnall and Sinha 1980; gains 3w, 3w^2, w^3): the
    (alt, vel_u, baro_accel) block has exactly the roots of
    s^3 + k1 s^2 + (k2 - 2 g / R) s + k3 (1e-9 relative): -0.013457, -0.008271 +/- 0.002428 j.
    The triple pole at -0.01 is split by 2 g / R (the cubic is (s + w)^3 - (2 g / R) s, so
    the roots move by about (2 g w / R)^(1/3) = 3e-3: the 2 g / R term is not compensated
    in k2). The full 10-state core matches :func:`rest_polynomial` with no growing mode
    (largest real part 0 to rounding)."""
    baro = BaroLoop.triple_pole(0.01)
    model, lat = with_baro(unaided(), baro), math.radians(45.0)
    earth = model.earth
    F = core_matrix(model, lat)
    k = index(model, ("alt", "vel_u", "baro_accel"))
    roots = np.roots([1.0, baro.k1, baro.k2 - 2 * earth.gravity / earth.radius, baro.k3])
    assert_same_spectrum(np.linalg.eigvals(F[np.ix_(k, k)]), roots, rel=EXACT, floor=0.0)
    assert_same_spectrum(roots, [-0.013457, -0.008271 + 0.002428j, -0.008271 - 0.002428j],
                         rel=1e-4, floor=0.0)
    eig = np.linalg.eigvals(F)
    assert_same_spectrum(eig, rest_polynomial(earth, lat, baro), rel=EXACT,
                         floor=EXACT * earth.earth_rate)
    assert max(eig.real) <= 1e-12 * max(abs(eig))


# -- 6. the seed's validation cases (its Figs. 10-15) -------------------------------------

def test_latitude_error_at_the_equator_follows_the_earth_rate_cosine():
    """Initial latitude error dL0 with the attitude right (phi0 = 0): psi0 = (dL0, 0, 0)
    turns with the earth rate, so the latitude error follows the 24 h mode, not the
    Schuler one (Britting 1971). At the equator (w_f = 0) exactly
    dL = dL0 (w_s^2 cos Omega t - Omega^2 cos w_s t) / (w_s^2 - Omega^2): a Schuler ripple
    of relative size Omega^2 / (w_s^2 - Omega^2) = 0.35 %, asserted to 1e-9."""
    model, lat = unaided(), 0.0
    earth = model.earth
    ws2, om = earth.gravity / earth.radius, earth.earth_rate
    t = np.linspace(0.0, 30 * HOUR, 721)
    x = propagate(core_matrix(model, lat, HORIZONTAL), horizontal_state(lat=ARCMIN), t)
    want = ARCMIN * (ws2 * np.cos(om * t) - om**2 * np.cos(math.sqrt(ws2) * t)) / (ws2 - om**2)
    assert scale_error(x[:, 1], want) < EXACT


def test_latitude_error_at_45_deg_is_a_bounded_24_hour_oscillation():
    """At 45 deg (phi0 = 0): dL ~ dL0 cos Omega t and dlon ~ dL0 tan L sin Omega t (the
    quasi-static psi response, N = R psi_E, E = -R psi_N), plus a Schuler ripple of
    amplitude dL0 Omega sin L / W (4.2 % of dL0; the quasi-static solution starts with
    east velocity R Omega sin L dL0, the core with none). Bound 1.1 dL0 Omega sin L / W
    (the factor 1.1 for the O(Omega / w_s) corrections). Exact comparison with
    :func:`rest_closed_form` is in the psi-angle test."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    om = earth.earth_rate
    W = math.hypot(math.sqrt(earth.gravity / earth.radius), om * math.sin(lat))
    t = np.linspace(0.0, 30 * HOUR, 1441)
    x = propagate(core_matrix(model, lat, HORIZONTAL), horizontal_state(lat=ARCMIN), t)
    ripple = 1.1 * ARCMIN * om * math.sin(lat) / W
    lat_ripple = np.abs(x[:, 1] - ARCMIN * np.cos(om * t))
    lon_ripple = np.abs(x[:, 0] - ARCMIN * math.tan(lat) * np.sin(om * t))
    assert np.max(lat_ripple) < ripple
    assert np.max(lon_ripple) < ripple / math.cos(lat)       # E = r cos L dlon
    assert np.max(lat_ripple) > 0.5 * ripple                  # the ripple is there


def test_latitude_error_levelled_to_the_computed_frame_shows_the_schuler_period():
    """The other reading of "an initial latitude error": attitude levelled to the
    computed frame, phi0 = dtheta0 (tilt_e0 = -dL0), so psi0 = 0 and psi stays 0. Then
    z = j N0 e^{-j w_f t} (cos W t + j (w_f / W) sin W t) exactly, i.e.
    dL = dL0 (cos w_f t cos W t + (w_f / W) sin w_f t sin W t): the Schuler period
    2 pi / W (84.44 min at 45 deg with the seed's constants), Foucault-modulated,
    bounded by dL0. 1e-9."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    wf = earth.earth_rate * math.sin(lat)
    W = math.hypot(math.sqrt(earth.gravity / earth.radius), wf)
    t = np.linspace(0.0, 24 * HOUR, 1441)
    x0 = horizontal_state(lat=ARCMIN, tilt_e=-ARCMIN)
    x = propagate(core_matrix(model, lat, HORIZONTAL), x0, t)
    S, C, sf, cf = np.sin(W * t), np.cos(W * t), np.sin(wf * t), np.cos(wf * t)
    assert scale_error(x[:, 1], ARCMIN * (cf * C + wf / W * sf * S)) < EXACT
    assert scale_error(x[:, 0] * math.cos(lat), ARCMIN * (sf * C - wf / W * cf * S)) < EXACT
    assert 2 * math.pi / W / 60 == pytest.approx(84.44, abs=0.005)


@pytest.mark.parametrize("state", ["vel_e", "vel_n"])
def test_velocity_errors_give_bounded_schuler_position_errors(state):
    """1 ft/s east or north: |z| = (dv0 / W) |sin W t| exactly (z = j^k (dv0/W) sin(W t)
    e^{-j w_f t}): bounded by dv0 / W = 245.78 m, zero every pi / W = 42.22 min. 1e-9."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    W = math.hypot(math.sqrt(earth.gravity / earth.radius), earth.earth_rate * math.sin(lat))
    t = np.linspace(0.0, 24 * HOUR, 1441)
    x = propagate(core_matrix(model, lat, HORIZONTAL), horizontal_state(**{state: FT}), t)
    east, north = distances(x, earth, lat)
    assert np.max(np.abs(np.hypot(east, north) - FT / W * np.abs(np.sin(W * t)))) < EXACT * FT / W
    assert FT / W == pytest.approx(245.78, abs=0.005)
    assert math.pi / W / 60 == pytest.approx(42.22, abs=0.005)


@pytest.mark.parametrize("state", ["tilt_e", "tilt_n"])
def test_level_tilt_errors_give_bounded_schuler_position_errors(state):
    """1 arcmin east or north tilt: the Schuler response of REFERENCES.md, size
    R phi0 (1 - cos w_s t) (up to 2 R phi0 = 3.71 km), on top of the psi rotation with
    the earth rate. Bounded: the quasi-static (24 h) part is R |psi_horizontal| <= R phi0
    and the Schuler part, fitted to z(0) = 0, has size R phi0, both up to
    O(Omega / w_s): |z| <= 2 R phi0 (1 + Omega / w_s) over 30 h."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    t = np.linspace(0.0, 30 * HOUR, 1441)
    x = propagate(core_matrix(model, lat, HORIZONTAL), horizontal_state(**{state: ARCMIN}), t)
    size = np.hypot(*distances(x, earth, lat))
    R_phi0 = earth.radius * ARCMIN
    assert R_phi0 == pytest.approx(1855.3, abs=0.1)
    w_s = math.sqrt(earth.gravity / earth.radius)
    assert np.max(size) < 2 * R_phi0 * (1 + earth.earth_rate / w_s)
    assert np.max(size[t < 2 * HOUR]) > 1.9 * R_phi0         # the first Schuler swing


@pytest.mark.parametrize("state, closed_form", [
    ("alt", lambda h0, lam, t: h0 * np.cosh(lam * t)),
    ("vel_u", lambda v0, lam, t: v0 * np.sinh(lam * t) / lam),
])
def test_vertical_errors_diverge_at_the_vertical_root(state, closed_form):
    """10 ft altitude or 1 ft/s vertical velocity error in the full unaided core: the
    vertical block alone gives h0 cosh(lambda0 t) and v0 sinh(lambda0 t) / lambda0,
    lambda0 = sqrt(2 g / R) (unbounded: e-fold 570.7 s). The Coriolis coupling to the
    east channel lowers the root by (4/3) Omega^2 cos^2 L / lambda0 (test above) and
    perturbs the mode shape at O((Omega / w_s)^2 cos^2 L) ~ 1.7e-3 at 45 deg. With the
    exact root lambda of :func:`rest_polynomial`, the closed form holds to that order
    over 2 h (tolerance 2 (Omega / w_s)^2); with lambda0 the error grows as
    (lambda - lambda0) t (asserted to be larger: 1.3 to 1.4 % at 2 h)."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    value = {"alt": 10 * FT, "vel_u": 1 * FT}[state]
    x0 = np.zeros(model.n_core)
    x0[index(model, [state])[0]] = value
    t = np.linspace(60.0, 2 * HOUR, 120)
    alt = propagate(core_matrix(model, lat), x0, t)[:, index(model, ["alt"])[0]]
    lam0 = math.sqrt(2 * earth.gravity / earth.radius)
    lam = max(rest_polynomial(earth, lat, model.baro).real)
    order = (earth.earth_rate / math.sqrt(earth.gravity / earth.radius)) ** 2
    assert np.max(np.abs(alt / closed_form(value, lam, t) - 1)) < 2 * order
    assert abs(alt[-1] / closed_form(value, lam0, t[-1]) - 1) > 2 * order
    assert alt[-1] > 250 * value * (1 if state == "alt" else 1 / lam0)   # unbounded growth

def test_east_velocity_error_diverges_through_the_vertical_channel():
    """Bounded/unbounded in the full unaided core: Coriolis (dv_U' = 2 g / R h
    + 2 Omega cos L dv_E) feeds the Schuler east velocity dv0 cos(W t) into the unstable
    vertical channel, so even a horizontal error diverges:
    h = 2 Omega cos L dv0 (cosh(lambda t) - cos(W t)) / (W^2 + lambda^2), lambda the exact
    vertical root (:func:`rest_polynomial`). Leading order in Omega / w_s; neglected
    terms (Foucault modulation of dv_E, the mode-shape perturbation) are
    O((Omega / w_s)^2): tolerance 2 (Omega / w_s)^2 = 0.7 % over 3 h."""
    model, lat = unaided(), math.radians(45.0)
    earth = model.earth
    w_s = math.sqrt(earth.gravity / earth.radius)
    W = math.hypot(w_s, earth.earth_rate * math.sin(lat))
    lam = max(rest_polynomial(earth, lat, model.baro).real)
    x0 = np.zeros(model.n_core)
    x0[index(model, ["vel_e"])[0]] = FT
    t = np.linspace(600.0, 3 * HOUR, 64)
    alt = propagate(core_matrix(model, lat), x0, t)[:, index(model, ["alt"])[0]]
    want = (2 * earth.earth_rate * math.cos(lat) * FT / (W**2 + lam**2)
            * (np.cosh(lam * t) - np.cos(W * t)))
    assert np.max(np.abs(alt / want - 1)) < 2 * (earth.earth_rate / w_s) ** 2
    assert alt[-1] > 1e5                                  # 1 ft/s east -> > 100 km in 3 h
