"""F(t) of the error models is the Jacobian of the nonlinear navigation error dynamics.

Reference: the linear error model is, by definition, the linearisation of the
strapdown mechanization about the true trajectory (Britting, *Inertial
Navigation Systems Analysis*, 1971, ch. 5; Titterton and Weston, *Strapdown
Inertial Navigation Technology*, 2nd ed., ch. 12). Here that Jacobian is
formed numerically, without any of covins' linear formulas:

- the true state X and IMU data (f^b, w_ib^b) come from the C-130A
  trajectory (and from a flight at rest);
- each of the model's states is perturbed in turn by +eps and -eps: the
  navigation state (position, velocity, C~ = expm(-[phi x]) C, the
  third-order loop's correction) and the sensor data, through sensor and
  environment error models written out below from MODEL.md section 3 (gyro
  and accelerometer misalignments as actual rotations of the input axes by
  scipy's Rotation, never the model's small-angle columns);
- :func:`covins.navigation.navigation_rates` (the nonlinear ENU equations on
  the model's sphere) gives the perturbed rates; position, velocity and the
  baro correction are differenced directly, the tilt rate is read from
  Psi = C~ C^T: Psi' = C~' C^T + C~ C'^T with the unperturbed mechanization
  rate C' (so Psi' = 0 without errors) and phi' = -vee(skew(Psi'));
- the rows of the sensor and environment states (which the navigation
  equations do not contain) are compared with the dynamics the model file
  states (Markov: -v / d over the ground, otherwise 0), read here with
  tomllib and plain arithmetic.

Tolerances (derived in :func:`numerical_jacobian`): a central difference with
step h errs by its truncation h^2 / 6 |g'''| plus rounding of order
macheps G / h, G being the size of the terms that form the rate (the
specific force and gravity in the velocity rows, the body rate in the tilt
rows, ...). g''' is estimated from the +-2h stencil. The rounding part is an
absolute floor per row and column, so entries that must vanish are tested at
the same level: a spurious coupling larger than that floor fails.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from covins.models import load_model
from covins.models.modelfile import model_from_dict
from covins.navigation import NavState, navigation_rates
from covins.profile import Mission, Segment, Start, fly, load_mission

MACHEPS = np.finfo(float).eps
#: safety factor on the error estimate: the per-operation rounding count and the
#: third-derivative estimate are order-of-magnitude figures
SAFETY = 10.0

#: SIGN-III sensor axes (x down, y nose, z right wing) as columns in body FRD axes
C_SB_DOWN_NOSE_RIGHT = np.column_stack([(0.0, 0.0, 1.0),   # x: down
                                        (1.0, 0.0, 0.0),   # y: nose
                                        (0.0, 1.0, 0.0)])  # z: right wing
AXES = "xyz"
E3 = np.eye(3)
NMI = 1852.0

#: (time s, what the aircraft does), each well inside a phase of the C-130A flight
FLIGHT_SAMPLES = (
    (10.0, "takeoff roll, accelerating on the runway"),
    (30.0, "rotation: pitching up"),
    (150.0, "climb at 3 deg, accelerating"),
    (231.8, "rolling into the climbing departure turn"),
    (247.0, "steady climbing turn, 0.5 g"),
    (845.0, "second climbing turn"),
    (1711.0, "pitching over to level flight"),
    (1850.0, "level, accelerating to cruise"),
    (12000.0, "cruise, heading east"),
    (21795.0, "turn at cruise speed"),
    (22200.0, "level, decelerating"),
    (22233.0, "pitching down into the descent"),
    (22560.0, "descent"),
    (22960.0, "left turn on the low-level route"),
    (28700.0, "last leg, heading west"),
)


# -- 1. The truth ---------------------------------------------------------------------

@dataclass(frozen=True)
class TruePoint:
    """True navigation state and IMU data at N times (body FRD axes, SI).

    Attributes
    ----------
    time : ndarray (N,)
    nav : NavState
        Fields of shape (N,), (N, 3), (N, 3, 3).
    f_b, w_b : ndarray (N, 3)
        Specific force and angular rate w.r.t. inertial space.
    """

    time: np.ndarray
    nav: NavState
    f_b: np.ndarray
    w_b: np.ndarray

    @classmethod
    def from_trajectory(cls, traj) -> TruePoint:
        return cls(traj.time, NavState.from_trajectory(traj), traj.f_b, traj.omega_ib_b)

    @property
    def ground_speed(self) -> np.ndarray:
        return np.hypot(self.nav.vel[:, 0], self.nav.vel[:, 1])


# -- 2. Sensor and environment errors, written out from MODEL.md section 3 ------------

#: block types whose errors the functions below model (a block of another type
#: would silently perturb nothing, so it is refused)
MODELLED_TYPES = ("gyro_drift", "gyro_g", "gyro_g2", "gyro_scale_factor", "gyro_misalignment",
                  "accel_bias", "accel_scale_factor", "accel_misalignment", "gravity", "baro")


def block_types(toml_data: dict) -> dict[str, str]:
    """Block name -> block type, from a parsed model file."""
    types = {b.get("name", b["type"]): b["type"] for b in toml_data.get("block", [])}
    unknown = set(types.values()) - set(MODELLED_TYPES)
    assert not unknown, f"no independent error model for block types {sorted(unknown)}"
    return types


class Errors:
    """Values of the error states (by full name), looked up by block type and suffix.

    ``errors("gyro_drift", "x")`` sums the values of every block of that type
    (zero where none is set); values broadcast against arrays of shape (N,).
    """

    def __init__(self, values: dict[str, np.ndarray | float], types: dict[str, str]) -> None:
        self.values, self.types = values, types

    def __call__(self, block_type: str, suffix: str):
        total = 0.0
        for name, value in self.values.items():
            block, state = name.split(".", 1)
            if self.types.get(block) == block_type and state == suffix:
                total = total + value
        return total

    def core(self, name: str):
        return self.values.get(f"core.{name}", 0.0)


def misaligned_axis(i: int, angles, n: int) -> np.ndarray:
    """Input axis e_i after rotations by angle m about each axis e_j, (n, 3).

    ``angles`` maps j to m (scalar or (n,)); rotations by scipy's Rotation.
    """
    axis = np.tile(E3[i], (n, 1))
    for j, m in angles.items():
        rotvec = np.broadcast_to(np.asarray(m, float), (n,))[:, None] * E3[j]
        axis = Rotation.from_rotvec(rotvec).apply(axis)
    return axis


def gyro_outputs(w_s: np.ndarray, f_s: np.ndarray, err: Errors) -> np.ndarray:
    """Gyro outputs in sensor axes: true rate plus the SIGN-III gyro errors.

    Gyro i senses w . u_i (u_i its misaligned input axis), plus drift,
    g-sensitivity (input and spin axes: X f_x, f_z; Y f_y, f_z; Z f_z, f_y),
    g^2-sensitivity (X f_y f_z; Y f_x f_z; Z f_x f_y) and scale factors on
    w+ = max(w_i, 0) and w- = min(w_i, 0).
    """
    n = w_s.shape[0]
    spin = {0: 2, 1: 2, 2: 1}
    out = np.empty_like(w_s)
    for i, a in enumerate(AXES):
        u = misaligned_axis(i, {j: err("gyro_misalignment", f"{a}_about_{AXES[j]}")
                                for j in range(3) if j != i}, n)
        others = [k for k in range(3) if k != i]
        out[:, i] = (np.einsum("nk,nk->n", w_s, u)
                     + err("gyro_drift", a)
                     + err("gyro_g", f"{a}_input") * f_s[:, i]
                     + err("gyro_g", f"{a}_spin") * f_s[:, spin[i]]
                     + err("gyro_g2", a) * f_s[:, others[0]] * f_s[:, others[1]]
                     + err("gyro_scale_factor", f"{a}_pos") * np.maximum(w_s[:, i], 0.0)
                     + err("gyro_scale_factor", f"{a}_neg") * np.minimum(w_s[:, i], 0.0))
    return out


def accelerometer_outputs(f_s: np.ndarray, err: Errors) -> np.ndarray:
    """Accelerometer outputs in sensor axes: f . u_i (1 + scale factor) + bias."""
    n = f_s.shape[0]
    out = np.empty_like(f_s)
    for i, a in enumerate(AXES):
        u = misaligned_axis(i, {j: err("accel_misalignment", f"{a}_about_{AXES[j]}")
                                for j in range(3) if j != i}, n)
        out[:, i] = (np.einsum("nk,nk->n", f_s, u) * (1.0 + err("accel_scale_factor", a))
                     + err("accel_bias", a))
    return out


# -- 3. The error-state derivative from the nonlinear equations -----------------------

def _vee_of_skew_part(a: np.ndarray) -> np.ndarray:
    """v with [v x] = (a - a^T) / 2, for (..., 3, 3)."""
    s = 0.5 * (a - np.swapaxes(a, -1, -2))
    return np.stack([s[..., 2, 1], s[..., 0, 2], s[..., 1, 0]], -1)


def navigation_inputs(model, point: TruePoint, err: Errors):
    """The perturbed navigation state and the inputs the mechanization receives."""
    nav, n = point.nav, point.time.size
    d_vel = np.stack([np.broadcast_to(np.asarray(err.core(f"vel_{c}"), float), (n,))
                      for c in "enu"], -1)
    phi = np.stack([np.broadcast_to(np.asarray(err.core(f"tilt_{c}"), float), (n,))
                    for c in "enu"], -1)
    c_bn = Rotation.from_rotvec(-phi).as_matrix() @ nav.c_bn       # expm(-[phi x]) C
    state = NavState(nav.lon + err.core("lon"), nav.lat + err.core("lat"),
                     nav.alt + err.core("alt"), nav.vel + d_vel, c_bn,
                     nav.baro_accel + err.core("baro_accel"))
    f_s, w_s = point.f_b @ C_SB_DOWN_NOSE_RIGHT, point.w_b @ C_SB_DOWN_NOSE_RIGHT
    f_b = accelerometer_outputs(f_s, err) @ C_SB_DOWN_NOSE_RIGHT.T
    w_b = gyro_outputs(w_s, f_s, err) @ C_SB_DOWN_NOSE_RIGHT.T
    zero = np.zeros(n)
    d_g = np.stack([zero + err("gravity", "deflection_e"), zero + err("gravity", "deflection_n"),
                    zero + err("gravity", "anomaly")], -1)
    h = nav.alt
    alt_baro = (h + err("baro", "surface") + err("baro", "scale_factor") * h
                if model.baro.order >= 2 else None)
    return state, f_b, w_b, alt_baro, d_g


def error_rates(model, point: TruePoint, err: Errors) -> dict[str, np.ndarray]:
    """Rates of the core states' computed values, by core name, (N,) each.

    Position, velocity and the baro correction: the mechanization's rates at
    the perturbed state (their true rates cancel in a central difference).
    Tilts: phi' = -vee(skew(C~' C^T + C~ C'^T)), with C' the mechanization's
    rate at the true state and inputs.
    """
    true_rates = navigation_rates(point.nav, point.f_b, point.w_b, model.earth, model.baro,
                                  point.nav.alt if model.baro.order >= 2 else None)
    state, f_b, w_b, alt_baro, d_g = navigation_inputs(model, point, err)
    rates = navigation_rates(state, f_b, w_b, model.earth, model.baro, alt_baro, d_g)
    c_true, c_rate_true = point.nav.c_bn, true_rates.c_bn
    psi_rate = (rates.c_bn @ np.swapaxes(c_true, -1, -2)
                + state.c_bn @ np.swapaxes(c_rate_true, -1, -2))
    phi_rate = -_vee_of_skew_part(psi_rate)
    out = {"lon": rates.lon, "lat": rates.lat, "alt": rates.alt}
    out.update({f"vel_{c}": rates.vel[:, k] for k, c in enumerate("enu")})
    out.update({f"tilt_{c}": phi_rate[:, k] for k, c in enumerate("enu")})
    out["baro_accel"] = np.broadcast_to(rates.baro_accel, point.time.shape)
    return out


def rounding_scales(model, point: TruePoint) -> dict[str, np.ndarray]:
    """Size G of the terms each core rate is formed from, at the true state (N,).

    Rounding in the rate is a few units of macheps G: the products and
    cancellations of the mechanization (f^n + g^n - Coriolis in the velocity
    rows, C [w_ib x] - [w_in x] C in the attitude, h - h_baro in the baro loop).
    """
    nav, earth, baro = point.nav, model.earth, model.baro
    r = earth.radius + nav.alt
    g = earth.gravity * (earth.radius / r) ** 2
    speed = np.linalg.norm(nav.vel, axis=-1)
    w_in = earth.earth_rate + speed / r * (1 + np.abs(np.tan(nav.lat)))
    baro_terms = 2 * np.abs(nav.alt)
    vel = np.linalg.norm(point.f_b, axis=-1) + g + 2 * w_in * speed + baro.k2 * baro_terms
    att = np.linalg.norm(point.w_b, axis=-1) + w_in
    out = {"lon": speed / (r * np.cos(nav.lat)), "lat": speed / r,
           "alt": np.abs(nav.vel[:, 2]) + baro.k1 * baro_terms, "baro_accel": baro.k3 * baro_terms}
    out.update({f"vel_{c}": vel for c in "enu"})
    out.update({f"tilt_{c}": att for c in "enu"})
    return out


def step_sizes(model) -> dict[str, float]:
    """Finite-difference step per state, SI.

    - Angles that enter through trigonometric functions or rotations
      (latitude, longitude, tilts, misalignments): h = 1e-4 rad. The
      truncation is then h^2 / 6 ~ 2e-9 relative; the rounding,
      macheps |w_ib| / h against the smallest entries (~ Omega = 7e-5 rad/s, with
      body rates to 0.2 rad/s in turns), is ~ 6e-9: the two balance.
    - Altitude: its nonlinearity scale is the radius r (g ~ 1/r^2,
      omega_en ~ 1/r), so the same relative step, h = 1e-4 R (640 m).
    - Velocity: the equations are at most quadratic in v (transport rate times
      v), so a central difference is exact up to rounding; h = 1 m/s.
    - The third-order loop's correction (h = 1e-2 m/s^2) and every other
      sensor and environment state enter linearly (additive to f, w, g or
      h_baro, with the true f and w in the g-sensitive and scale-factor terms):
      a central difference has no truncation error whatever the step, and
      rounding falls as 1 / h, so a large step, h = 100 sigma0 (18 deg/hr of
      drift, 3 milli-g of bias, 0.7 % of gyro scale factor; a linear response
      is indifferent even to 15 km of baro surface error).
    """
    angle = 1e-4
    steps = {"core.lon": angle, "core.lat": angle, "core.alt": angle * model.earth.radius,
             "core.vel_e": 1.0, "core.vel_n": 1.0, "core.vel_u": 1.0,
             "core.tilt_e": angle, "core.tilt_n": angle, "core.tilt_u": angle,
             "core.baro_accel": 1e-2}
    for state in model.layout.states[model.n_core:]:
        if "misalignment" in state.name:
            steps[state.name] = angle
        else:
            assert state.sigma0 > 0, f"{state.name} needs a scale for its step"
            steps[state.name] = 100.0 * state.sigma0
    return steps


@dataclass(frozen=True)
class NumericalJacobian:
    """Central-difference Jacobian of the core rows and its error bound.

    Attributes
    ----------
    value : ndarray (N, n_c, n)
        d(core rates) / d(state), rows the core states, columns all states.
    tolerance : ndarray (N, n_c, n)
        SAFETY * (truncation + rounding) per entry.
    """

    value: np.ndarray
    tolerance: np.ndarray


def _actual_step(point: TruePoint, name: str, h: float) -> np.ndarray:
    """(x + h) - (x - h) as represented in floating point, (N,)."""
    base = {"core.lon": point.nav.lon, "core.lat": point.nav.lat, "core.alt": point.nav.alt,
            "core.vel_e": point.nav.vel[:, 0], "core.vel_n": point.nav.vel[:, 1],
            "core.vel_u": point.nav.vel[:, 2]}.get(name, np.zeros(point.time.size))
    return (base + h) - (base - h)


def numerical_jacobian(model, point: TruePoint, types: dict[str, str]) -> NumericalJacobian:
    """Jacobian of the core rates with respect to every state, with its error bound.

    With g(x) the rates and h the step: J = (g(x + h) - g(x - h)) / 2h errs by
    the truncation h^2 / 6 g''' (g''' from the stencil
    (g(2h) - 2 g(h) + 2 g(-h) - g(-2h)) / 2h^3) plus rounding ~ macheps G / h,
    G the size of the terms forming the rate (:func:`rounding_scales`) or of
    the rate itself. The bound is SAFETY times their sum.
    """
    core_names = [s.name.split(".")[1] for s in model.core]
    names = model.layout.names
    n_t, n_c = point.time.size, len(core_names)
    value = np.zeros((n_t, n_c, len(names)))
    tolerance = np.zeros_like(value)
    scales = rounding_scales(model, point)
    G0 = np.stack([scales[c] for c in core_names], -1)
    steps = step_sizes(model)
    for j, name in enumerate(names):
        h = steps[name]
        g = {k: np.stack([r for c, r in error_rates(model, point, Errors({name: k * h}, types))
                          .items() if c in core_names], -1)
             for k in (-2, -1, 1, 2)}
        value[:, :, j] = (g[1] - g[-1]) / _actual_step(point, name, h)[:, None]
        third = (g[2] - 2 * g[1] + 2 * g[-1] - g[-2]) / (2 * h**3)
        size = np.maximum(G0, np.max(np.abs(np.stack(list(g.values()))), axis=0))
        tolerance[:, :, j] = SAFETY * (h**2 / 6 * np.abs(third) + MACHEPS * size / h)
    return NumericalJacobian(value, tolerance)


# -- 4. Sensor and environment rows, from the model file ------------------------------

_LENGTHS = {"m": 1.0, "km": 1000.0, "nmi": NMI, "ft": 0.3048}
_TIMES = {"s": 1.0, "min": 60.0, "hr": 3600.0, "h": 3600.0}


def _quantity(text: str, units: dict[str, float]) -> float:
    number, unit = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(\w+)\s*", text).groups()
    return float(number) * units[unit]


def expected_sensor_rows(toml_data: dict, names: tuple[str, ...], n_core: int,
                         ground_speed: np.ndarray) -> np.ndarray:
    """F rows of the sensor and environment states as the model file states them.

    A state with a correlation distance d decays at v / d (v the ground
    speed), one with a correlation time tau at 1 / tau; every other state
    (random constant, random walk) has zero dynamics, and none depends on
    another state. Shape (N, n - n_core, n).
    """
    rows = np.zeros((ground_speed.size, len(names) - n_core, len(names)))
    for block in toml_data.get("block", []):
        name = block.get("name", block["type"])
        for suffix, text in block.get("correlation_distance", {}).items():
            k = names.index(f"{name}.{suffix}")
            rows[:, k - n_core, k] = -ground_speed / _quantity(text, _LENGTHS)
        for suffix, text in block.get("correlation_time", {}).items():
            k = names.index(f"{name}.{suffix}")
            rows[:, k - n_core, k] = -1.0 / _quantity(text, _TIMES)
    return rows


# -- 5. Comparison --------------------------------------------------------------------

@dataclass(frozen=True)
class Mismatch:
    """One entry of F outside its tolerance: time (s), state names, values (SI)."""

    time: float
    row: str
    column: str
    model: float
    reference: float
    tolerance: float

    def __str__(self) -> str:
        return (f"t = {self.time:g} s, F[{self.row}, {self.column}] = {self.model:.9g}, "
                f"reference {self.reference:.9g} (|diff| {abs(self.model - self.reference):.3g}"
                f" > tol {self.tolerance:.3g})")


def mismatches(F: np.ndarray, reference: np.ndarray, tolerance: np.ndarray,
               row_names, column_names, times) -> list[Mismatch]:
    """Entries where |F - reference| > tolerance (all arrays (N, rows, columns))."""
    bad = np.argwhere(~(np.abs(F - reference) <= tolerance))
    return [Mismatch(float(times[t]), row_names[i], column_names[j], float(F[t, i, j]),
                     float(reference[t, i, j]), float(tolerance[t, i, j]))
            for t, i, j in bad]


def assert_no_mismatch(found: list[Mismatch], limit: int = 25) -> None:
    if found:
        lines = "\n".join(str(m) for m in found[:limit])
        more = f"\n... and {len(found) - limit} more" if len(found) > limit else ""
        pytest.fail(f"{len(found)} entries of F differ from the reference:\n{lines}{more}")


def model_mismatches(model, toml_data: dict, traj) -> list[Mismatch]:
    """Every entry of the model's F along a trajectory that misses its reference.

    Core rows: the numerical Jacobian (:func:`numerical_jacobian`); sensor and
    environment rows: :func:`expected_sensor_rows`, to rounding of the
    decay rates (the other entries there must be exactly zero).
    """
    point = TruePoint.from_trajectory(traj)
    F = model.evaluate(traj).dense()
    return compare(model, toml_data, point, F)


def compare(model, toml_data: dict, point: TruePoint, F: np.ndarray) -> list[Mismatch]:
    """Mismatches of a given F stack (N, n, n) against the references at ``point``."""
    names, n_c = model.layout.names, model.n_core
    jac = numerical_jacobian(model, point, block_types(toml_data))
    found = mismatches(F[:, :n_c, :], jac.value, jac.tolerance, names[:n_c], names,
                       point.time)
    # decay rates are one division (v / d) apart: a few ulps; the other entries
    # of these rows are structurally zero and must be exactly zero
    rows = expected_sensor_rows(toml_data, names, n_c, point.ground_speed)
    found += mismatches(F[:, n_c:, :], rows, 4 * MACHEPS * np.abs(rows), names[n_c:], names,
                        point.time)
    return found


# -- 6. Tests -------------------------------------------------------------------------

def read_model(name: str, **changes):
    """A built-in model and its parsed file (``changes`` replace top-level tables)."""
    model = load_model(name)
    data = tomllib.loads(Path(model.source).read_text(encoding="utf-8"))
    if changes:
        data = {**data, **changes}
        model = model_from_dict(data, source=model.source)
    return model, data


@pytest.fixture(scope="module")
def flight():
    return fly(load_mission("c130a"))


@pytest.fixture(scope="module")
def samples(flight):
    """The trajectory at :data:`FLIGHT_SAMPLES`."""
    return flight.sample([t for t, _ in FLIGHT_SAMPLES])


def parked(heading_deg: float):
    """A trajectory at rest on the ground at 35 N, 90 W (a custom one-segment Mission)."""
    mission = Mission("parked", Start(math.radians(35.0), math.radians(-90.0), 0.0,
                                      math.radians(heading_deg), 0.0), (Segment(600.0),))
    return fly(mission).sample([100.0, 400.0])


def test_the_samples_lie_inside_phases_and_cover_the_flight(flight, samples):
    bounds = np.array([p.t0 for p in flight.phases] + [flight.duration])
    times = samples.time
    assert np.min(np.abs(times[:, None] - bounds[None, :])) >= 0.3
    v_up, speed = samples.vel_enu[:, 2], samples.ground_speed
    assert np.any(np.abs(samples.yaw_rate) > 0.03)              # steady turns
    assert np.any(np.abs(samples.roll_rate) > 0.1)              # rolling into a turn
    assert np.any(np.abs(samples.pitch_rate) > 0.01)            # pitch maneuvers
    assert np.any(v_up > 3) and np.any(v_up < -3)               # climb and descent
    assert np.any((np.abs(v_up) < 1e-6) & (speed > 140))        # cruise
    assert np.any(speed < 20)                                   # takeoff roll


def test_the_reference_harness_is_independent_and_vanishes_without_errors(samples):
    model, data = read_model("sign3")
    np.testing.assert_array_equal(model.c_sb, C_SB_DOWN_NOSE_RIGHT)
    point = TruePoint.from_trajectory(samples)
    rates = error_rates(model, point, Errors({}, block_types(data)))
    tilt_rates = np.stack([rates[f"tilt_{c}"] for c in "enu"], -1)
    body_rate = np.linalg.norm(point.w_b, axis=-1)
    assert np.all(np.abs(tilt_rates) <= 8 * MACHEPS * body_rate[:, None])   # Psi'(0) = 0
    # a misalignment is a rotation of the input axis: x about y turns e_x towards -e_z
    axis = misaligned_axis(0, {1: 1e-3}, 1)[0]
    np.testing.assert_allclose(axis, [math.cos(1e-3), 0.0, -math.sin(1e-3)],
                               rtol=0, atol=4 * MACHEPS)


def test_sign3_F_is_the_jacobian_of_the_navigation_equations_along_the_c130a_flight(samples):
    model, data = read_model("sign3")
    assert model.layout.size == 50
    assert_no_mismatch(model_mismatches(model, data, samples))


def test_pinson9_baro_F_is_the_jacobian_along_the_c130a_flight(samples):
    model, data = read_model("pinson9-baro")
    assert model.baro.order == 2 and model.layout.size == 9
    assert_no_mismatch(model_mismatches(model, data, samples))


def test_third_order_baro_loop_F_is_the_jacobian_along_the_c130a_flight(samples):
    w = 0.01   # triple pole at -w: k1, k2, k3 = 3w, 3w^2, w^3 (Widnall and Sinha 1980)
    model, data = read_model("sign3", baro_loop={"order": 3, "k1": f"{3 * w} 1/s",
                                                 "k2": f"{3 * w * w} 1/s^2",
                                                 "k3": f"{w**3} 1/s^3"})
    assert "core.baro_accel" in model.layout.names
    assert_no_mismatch(model_mismatches(model, data, samples))


@pytest.mark.parametrize("model_name", ["sign3", "pinson9-baro"])
@pytest.mark.parametrize("case", ["c130a_start", "parked_heading_0", "parked_heading_30"])
def test_F_is_the_jacobian_at_rest(flight, model_name, case):
    """At rest: Markov states become random constants (v = 0); at heading 0 the
    right-wing gyro senses no rate (its scale factors see w = 0); at the C-130A's
    t = 0 the aircraft is at rest but accelerating down the runway."""
    traj = flight.sample([0.0]) if case == "c130a_start" else parked(float(case.split("_")[-1]))
    assert np.all(traj.ground_speed == 0)
    model, data = read_model(model_name)
    assert_no_mismatch(model_mismatches(model, data, traj))


def test_the_comparison_reports_a_flipped_coupling_and_a_spurious_one(samples):
    model, data = read_model("sign3")
    names = model.layout.names
    point = TruePoint.from_trajectory(samples)
    F = model.evaluate(samples).dense()
    assert compare(model, data, point, F) == []
    jac = numerical_jacobian(model, point, block_types(data))

    flipped = F.copy()
    col = names.index("gyro_drift.y")
    flipped[:, :, col] *= -1
    found = compare(model, data, point, flipped)
    assert found and {m.column for m in found} == {"gyro_drift.y"}
    reported = {(m.time, m.row) for m in found}
    n_c = model.n_core
    clear = np.abs(F[:, :n_c, col]) > 1e3 * jac.tolerance[:, :n_c, col]
    assert {(float(samples.time[t]), names[i]) for t, i in np.argwhere(clear)} <= reported

    spurious = F.copy()
    rows = [names.index("core.vel_n"), names.index("core.lat")]
    cols = [names.index("gyro_drift.x"), names.index("core.tilt_n")]
    # a gyro drift does not drive velocity, nor a tilt latitude: far below any
    # physical relevance, these entries still exceed the rounding floor
    spurious[:, rows[0], cols[0]] += 1e-6      # m/s^2 per rad/s
    spurious[:, rows[1], cols[1]] += 1e-12     # rad/s per rad
    found = compare(model, data, point, spurious)
    assert {(m.row, m.column) for m in found} == {("core.vel_n", "gyro_drift.x"),
                                                   ("core.lat", "core.tilt_n")}
    assert len(found) == 2 * len(samples.time)

    decaying = F.copy()
    k = names.index("gravity.anomaly")
    decaying[:, k, k] *= 1.0 + 1e-9            # a 60 nmi correlation read as 59.99999994
    found = compare(model, data, point, decaying)
    assert {(m.row, m.column) for m in found} == {("gravity.anomaly", "gravity.anomaly")}
