"""Nonlinear truth: simulated IMU data navigated by the nonlinear equations.

This checks the linear error model itself, not only its propagation. Per
run:

1. the error states are drawn as in :mod:`covins.montecarlo.simulate`
   (initial values, tilts from alignment) and the sensor and environment
   states evolve by their own exact discrete dynamics (random walks:
   increments N(0, q dt); Markov: AR(1) with exp(-lambda dt) and
   N(0, sigma^2 (1 - exp(-2 lambda dt)))), at every half step;
2. the IMU measures f~ = f + df, w~ = w + dw in sensor axes, with df, dw
   from the model's blocks (the model definition); the gravity model errs by
   dg and the baro altimeter reads h + surface + k h;
3. the strapdown equations (:mod:`covins.navigation`, on the trajectory's
   ellipsoid) integrate the measurements by RK4 from the perturbed initial
   state;
4. the error is the navigated state minus that of the same integration fed
   with perfect data from the true initial state: the true trajectory up to
   RK4's truncation error, which cancels to first order in the difference
   (tests/test_profile_navigation.py shows that reference converging onto the
   trajectory). Angles: dL, dlon, dh, dv; tilts from C~ C' = I - [phi x].

The navigation runs on the ellipsoid, the linear model on a sphere: their
error dynamics differ at the order of the flattening (0.3 %), well inside a
Monte Carlo's confidence interval.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from covins.models.model import ErrorModel
from covins.montecarlo.simulate import increment_sigma, initial_states, noise_model, run_generator
from covins.navigation import NavState, navigation_rates, nearest_rotation

__all__ = ["nonlinear_errors"]


def nonlinear_errors(model: ErrorModel, flight, times, step: float, runs, seed: int
                     ) -> np.ndarray:
    """Core error states (R, K, n_c) of nonlinear navigation with simulated IMU errors.

    The integration grid is every ``step`` plus the flight's phase boundaries,
    and each RK4 step takes the IMU data of its own phase (one-sided at its
    ends): across a boundary inside a step, RK4 would otherwise err by a
    fraction of the rate jump times the step, in the reference as much as in
    the perturbed run, and that reference error does not cancel in the
    difference. ``times`` must lie on the grid.
    """
    times = np.asarray(times, dtype=float)
    grid = np.unique(np.concatenate([np.arange(0.0, flight.duration, step),
                                     [p.t0 for p in flight.phases], [flight.duration]]))
    grid = grid[np.concatenate([[True], np.diff(grid) > 1e-9])]
    record = np.searchsorted(grid, times - 1e-9)
    if np.any(np.abs(grid[np.minimum(record, grid.size - 1)] - times) > 1e-6):
        raise ValueError("output times must lie on the integration grid")
    starts = np.array([p.t0 for p in flight.phases])
    J = grid.size - 1
    # three IMU samples per interval, from the interval's own phase
    pts = np.stack([grid[:-1], 0.5 * (grid[:-1] + grid[1:]), grid[1:]], axis=1)   # (J, 3)
    phase = np.clip(np.searchsorted(starts, pts[:, 1], side="right") - 1, 0, len(starts) - 1)
    flat = pts.ravel()
    owner = np.repeat(phase, 3)
    traj_parts = {}
    for k in np.unique(phase):
        idx = np.nonzero(owner == k)[0]
        traj_parts[k] = (idx, flight.sample(flat[idx], phase=int(k)))
    traj = _concat(traj_parts, flat.size)
    drive = model.drive(traj)
    decay = -model.evaluate(drive).decay                                  # (3J, n_s)
    nc = model.n_core
    gens = [run_generator(seed, r) for r in runs]
    x0 = initial_states(model, flight.sample(np.array([0.0])), gens)
    R = x0.shape[0]
    sens = _sensor_values(model, x0, decay.reshape(J, 3, -1), np.diff(grid), gens)  # (J,3,R,ns)
    sens = sens.reshape(3 * J, R, -1)

    df = np.zeros((3 * J, R, 3))
    dw = np.zeros((3 * J, R, 3))
    dg = np.zeros((3 * J, R, 3))
    h_baro = np.repeat(traj.alt[:, None], R, axis=1)
    for block in model.blocks:
        cols = slice(model.layout[block.name].start - nc, model.layout[block.name].stop - nc)
        x = sens[:, :, cols]
        kind = block.type.target
        if kind == "baro":
            h_baro = h_baro + x[..., 0] + x[..., 1] * traj.alt[:, None]
            continue
        e = np.einsum("jak,jrk->jra", block.type.columns(drive), x)
        if kind == "gyro":
            dw += e
        elif kind == "accel":
            df += e
        else:
            dg += e
    c_sb = model.c_sb
    f_b = np.einsum("ba,jra->jrb", c_sb, drive.f_s[:, None, :] + df).reshape(J, 3, R, 3)
    w_b = np.einsum("ba,jra->jrb", c_sb, drive.w_s[:, None, :] + dw).reshape(J, 3, R, 3)
    dg = dg.reshape(J, 3, R, 3)
    h_baro = h_baro.reshape(J, 3, R)
    f_true = traj.f_b.reshape(J, 3, 1, 3)
    w_true = traj.omega_ib_b.reshape(J, 3, 1, 3)
    h_true = traj.alt.reshape(J, 3, 1)

    e0 = x0[:, :nc]
    t0 = flight.sample(np.array([0.0]))
    rot = Rotation.from_rotvec(-e0[:, 6:9]).as_matrix()
    nav = NavState(t0.lon[0] + e0[:, 0], t0.lat[0] + e0[:, 1], t0.alt[0] + e0[:, 2],
                   t0.vel_enu[0] + e0[:, 3:6], rot @ t0.c_bn[0], np.zeros(R))
    ref = NavState(t0.lon[:1], t0.lat[:1], t0.alt[:1], t0.vel_enu[:1], t0.c_bn[:1], np.zeros(1))
    out = np.empty((R, times.size, nc))
    k_out = 0
    while k_out < times.size and record[k_out] == 0:
        out[:, k_out] = _errors(nav, ref, nc)
        k_out += 1
    earth, baro = traj.earth, model.baro
    for j in range(J):
        h = grid[j + 1] - grid[j]
        nav = _rk4(nav, h, f_b[j], w_b[j], earth, baro, h_baro[j], dg[j])
        ref = _rk4(ref, h, f_true[j], w_true[j], earth, baro, h_true[j], None)
        while k_out < times.size and record[k_out] == j + 1:
            out[:, k_out] = _errors(nav, ref, nc)
            k_out += 1
    return out


def _concat(parts, n):
    """Reassemble per-phase trajectory samples into one Trajectory in sample order."""
    from dataclasses import fields, replace

    first = next(iter(parts.values()))[1]
    arrays = {}
    for f in fields(first):
        if f.name == "earth":
            continue
        sample = getattr(first, f.name)
        arrays[f.name] = np.empty((n,) + sample.shape[1:], dtype=sample.dtype)
    for idx, tr in parts.values():
        for name in arrays:
            arrays[name][idx] = getattr(tr, name)
    return replace(first, **arrays)


def _rk4(x, h, f, w, earth, baro, hb, dg):
    """One RK4 step with IMU data at the start, midpoint and end, (3, R, 3)."""
    def rates(k, state):
        return navigation_rates(state, f[k], w[k], earth, baro, hb[k],
                                None if dg is None else dg[k])
    r1 = rates(0, x)
    r2 = rates(1, x._combine(r1, h / 2))
    r3 = rates(1, x._combine(r2, h / 2))
    r4 = rates(2, x._combine(r3, h))
    x = x._combine(r1, h / 6)._combine(r2, h / 3)._combine(r3, h / 3)._combine(r4, h / 6)
    return NavState(x.lon, x.lat, x.alt, x.vel, nearest_rotation(x.c_bn), x.baro_accel)


def _errors(nav, ref, nc) -> np.ndarray:
    """Error states (R, n_c): angle and velocity differences, tilts from C~ C'."""
    R = np.shape(nav.lat)[0]
    out = np.empty((R, nc))
    out[:, 0] = nav.lon - ref.lon
    out[:, 1] = nav.lat - ref.lat
    out[:, 2] = nav.alt - ref.alt
    out[:, 3:6] = nav.vel - ref.vel
    psi = nav.c_bn @ np.swapaxes(np.broadcast_to(ref.c_bn, nav.c_bn.shape), -1, -2)
    out[:, 6] = -0.5 * (psi[:, 2, 1] - psi[:, 1, 2])
    out[:, 7] = -0.5 * (psi[:, 0, 2] - psi[:, 2, 0])
    out[:, 8] = -0.5 * (psi[:, 1, 0] - psi[:, 0, 1])
    if nc > 9:
        out[:, 9] = nav.baro_accel - ref.baro_accel
    return out


def _sensor_values(model: ErrorModel, x0, decay, dt, gens):
    """Sensor/environment states at each interval's start, middle and end, (J, 3, R, n_s).

    Exact discrete dynamics: decay over each half interval, and one noise
    increment per interval at its midpoint (the middle sample takes the value
    before it, the end the value after), as in the linear simulator.
    """
    nc = model.n_core
    noise = noise_model(model)
    noisy = noise[0] - nc                                    # into the non-core states
    markov = noise[2][nc:]
    J = dt.size
    R = x0.shape[0]
    z = np.stack([rng.standard_normal((J, noisy.size)) for rng in gens], axis=1)   # (J, R, k)
    out = np.empty((J, 3, R, model.layout.size - nc))
    x = x0[:, nc:].copy()
    for j in range(J):
        lam = decay[j, 1]
        half = np.exp(-lam * dt[j] / 2)
        out[j, 0] = x
        x = x * half
        out[j, 1] = x
        x[:, noisy] += z[j] * increment_sigma(noise, lam[markov], dt[j])
        x = x * half
        out[j, 2] = x
    return out
