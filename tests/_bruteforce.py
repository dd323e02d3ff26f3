"""Brute-force reference for vibration: the Lyapunov ODE with the vibration sampled.

The covariance of x' = F(t) x + w, E[w w'] = diag(q) delta, obeys

    P' = F(t) P + P F(t)' + diag(q),

and here F(t) is the model's F evaluated with the *total* specific force,
f_s(t) = fbar_s(t) + v_s(t), v_a(t) = sum_i A_ai cos(w_i t + alpha_ai), at
every sub-step: in the g- and g^2-sensitive gyro columns (the products
f_a f_b formed from the total force, no rectified constant), the
accelerometer scale-factor and misalignment columns and, with
``core_vibration``, the core's f_n x tilt coupling (f_n = fbar_n + C_s^n v_s).
It is integrated by the classical fourth-order Runge-Kutta method (a
different family from the propagator's Magnus exponential steps) at steps of
at most 1 / (per_period f0) (400 steps per 51 Hz period is 20.4 kHz), equal
between breakpoints: the output times and the flight's phase boundaries,
where F jumps (each piece is sampled one-sided in its own phase, so that no
RK4 step straddles a jump).

Only structure is used, and exactly: F = [[A, B], [0, diag(d)]] (sensor and
environment states are driven by nothing), so P_ss stays diagonal and the
ODE splits into

    P_cc' = A P_cc + B P_sc + P_cc A' + P_cs B'
    P_cs' = A P_cs + B diag(p_ss) + P_cs diag(d)
    p_ss' = 2 d p_ss + q;

and states with no initial variance and no noise stay exactly zero, so
they are dropped (with the blocks they belong to when all their states are).
The sub-steps are integrated by a compiled (numba) kernel, chunk by chunk.

:func:`phase_averaged_bruteforce` averages the conditional covariance over
independent uniform phases on an equally spaced grid (see there for why that
average is exact).
"""

from __future__ import annotations

import dataclasses
import itertools

import numba
import numpy as np

from covins.covariance.propagate import CovarianceResult
from covins.models.alignment import alignment_maps, covariance_from_maps

__all__ = ["vibration_drive", "bruteforce_covariance", "phase_averaged_bruteforce"]


def vibration_drive(model, traj, env, phase, core_vibration: bool = True):
    """The model's Drive along ``traj`` with the tones of ``env`` at ``phase`` added
    to the specific force (sensor axes; in f_n too with ``core_vibration``)."""
    drive = model.drive(traj)
    arg = env.omega[None, None, :] * traj.time[:, None, None] + phase[None]    # (N, 3, m)
    v_s = np.einsum("am,nam->na", env.amplitude, np.cos(arg))
    f_n = drive.f_n + np.einsum("nij,nj->ni", drive.c_sn, v_s) if core_vibration else drive.f_n
    return dataclasses.replace(drive, f_s=drive.f_s + v_s, f_n=f_n, f2_dc=np.zeros(3))


def _deriv(a, b, d, q, pcc, pcs, pss, dcc, dcs, dss):
    nc, ns = pcs.shape
    for i in range(nc):
        for j in range(nc):
            acc = 0.0
            for k in range(nc):
                acc += a[i, k] * pcc[k, j]
            for k in range(ns):
                acc += b[i, k] * pcs[j, k]
            dcc[i, j] = acc
        for j in range(ns):
            acc = b[i, j] * pss[j] + pcs[i, j] * d[j]
            for k in range(nc):
                acc += a[i, k] * pcs[k, j]
            dcs[i, j] = acc
    for i in range(nc):
        for j in range(i, nc):
            s = dcc[i, j] + dcc[j, i]
            dcc[i, j] = s
            dcc[j, i] = s
    for j in range(ns):
        dss[j] = 2.0 * d[j] * pss[j] + q[j]


_deriv_jit = numba.njit(cache=True)(_deriv)


@numba.njit(cache=True)
def _rk4_chunk(h, a, b, d, q, pcc, pcs, pss, record, out_cc, out_ss):
    """RK4 over len(a) // 2 steps; node 2i is the step's start, 2i + 1 its middle.

    Advances (pcc, pcs, pss) in place; after step ``record[r]`` (0-based) stores
    pcc and pss in out_cc[r], out_ss[r].
    """
    nc, ns = pcs.shape
    k_cc = np.empty((4, nc, nc))
    k_cs = np.empty((4, nc, ns))
    k_ss = np.empty((4, ns))
    t_cc = np.empty((nc, nc))
    t_cs = np.empty((nc, ns))
    t_ss = np.empty(ns)
    r = 0
    half = 0.5 * h
    for step in range((a.shape[0] - 1) // 2):
        n0, n1, n2 = 2 * step, 2 * step + 1, 2 * step + 2
        _deriv_jit(a[n0], b[n0], d[n0], q[n0], pcc, pcs, pss, k_cc[0], k_cs[0], k_ss[0])
        for s in range(1, 4):
            fac = h if s == 3 else half
            m = n2 if s == 3 else n1
            t_cc[:, :] = pcc + fac * k_cc[s - 1]
            t_cs[:, :] = pcs + fac * k_cs[s - 1]
            t_ss[:] = pss + fac * k_ss[s - 1]
            _deriv_jit(a[m], b[m], d[m], q[m], t_cc, t_cs, t_ss, k_cc[s], k_cs[s], k_ss[s])
        w = h / 6.0
        pcc += w * (k_cc[0] + 2.0 * k_cc[1] + 2.0 * k_cc[2] + k_cc[3])
        pcs += w * (k_cs[0] + 2.0 * k_cs[1] + 2.0 * k_cs[2] + k_cs[3])
        pss += w * (k_ss[0] + 2.0 * k_ss[1] + 2.0 * k_ss[2] + k_ss[3])
        while r < record.size and record[r] == step:
            out_cc[r] = pcc
            out_ss[r] = pss
            r += 1


def _active_model(model):
    """The model without vibration states or constants, and without blocks whose
    states all have zero sigma and zero noise (they stay exactly zero)."""
    blocks = tuple(b for b in model.blocks if b.name != "vibration"
                   and any(s.sigma0 > 0 or s.noise > 0 for s in b.states))
    return dataclasses.replace(model, blocks=blocks, vibration_dc=(0.0, 0.0, 0.0),
                               vibration_tones=None)


def bruteforce_covariance(model, flight, times, env=None, phase=None, *, per_period: int = 400,
                          chunk_s: float = 0.25, core_vibration: bool = True) -> CovarianceResult:
    """Covariance of ``model`` along ``flight`` with the tones of ``env`` at ``phase``,
    by RK4 on the Lyapunov ODE at 1 / (per_period f0) s (module docstring).

    Parameters
    ----------
    model : ErrorModel
        Any vibration states or rectified constants it carries are ignored: the
        vibration enters here only through the sampled specific force.
    flight : covins.profile.Flight
    times : array_like
        Increasing output times, s.
    env : ToneEnvironment, optional
        Default ``model.vibration_tones``; ``None`` there too: no vibration.
    phase : ndarray (3, m), optional
        Default ``env.phase``.
    per_period : int
        RK4 steps per period of the first tone, at least (steps end on the
        output times and on the flight's phase boundaries).
    core_vibration : bool
        Include the vibration in the core's f_n x tilt coupling.

    Returns
    -------
    CovarianceResult
        core_cov and state_var at ``times`` (state_var zero for dropped states);
        no budget.
    """
    env = model.vibration_tones if env is None else env
    phase = (env.phase if phase is None else np.asarray(phase, dtype=float)) if env else None
    full = model
    model = _active_model(model)
    nc, n = model.n_core, model.layout.size
    f0 = env.frequency[0] if env is not None else 51.0
    h = 1.0 / (per_period * f0)
    times = np.asarray(times, dtype=float)

    T, weights = alignment_maps(model, flight.sample(np.array([0.0])))
    P0 = covariance_from_maps(model, T, weights)
    pcc, pcs, pss = P0[:nc, :nc].copy(), P0[:nc, nc:].copy(), np.diag(P0)[nc:].copy()
    if np.any(np.abs(P0[nc:, nc:] - np.diag(pss)) > 0):
        raise ValueError("the non-core states must start uncorrelated")

    out_cc = np.zeros((times.size, nc, nc))
    out_ss = np.zeros((times.size, n - nc))
    # sub-steps of at most h between breakpoints (outputs and the flight's phase
    # boundaries, where F jumps), each piece sampled one-sided in its own phase
    starts = np.array([p.t0 for p in flight.phases])
    breaks = np.unique(np.concatenate([[0.0], times, starts[(starts > 0) & (starts < times[-1])]]))
    out_cc[times == 0], out_ss[times == 0] = pcc, pss
    per_chunk = max(1, int(round(chunk_s / h)))
    total = 0
    for a, b in zip(breaks[:-1], breaks[1:]):
        which = int(np.clip(np.searchsorted(starts, 0.5 * (a + b), side="right") - 1, 0,
                            len(starts) - 1))
        steps = int(np.ceil((b - a) / h - 1e-9))
        step = (b - a) / steps
        for lo in range(0, steps, per_chunk):
            hi = min(steps, lo + per_chunk)
            t = a + (lo + 0.5 * np.arange(2 * (hi - lo) + 1)) * step
            traj = flight.sample(t, phase=which)
            drive = (vibration_drive(model, traj, env, phase, core_vibration) if env is not None
                     else model.drive(traj))
            m = model.evaluate(drive)
            _rk4_chunk(step, np.ascontiguousarray(m.core), np.ascontiguousarray(m.coupling),
                       np.ascontiguousarray(m.decay), np.ascontiguousarray(m.noise[:, nc:]),
                       pcc, pcs, pss, np.empty(0, dtype=np.int64), out_cc[:0], out_ss[:0])
        total += steps
        at_b = times == b
        out_cc[at_b], out_ss[at_b] = pcc, pss

    # back to the full model's layout (dropped states have zero variance)
    keep = np.array([full.layout.names.index(s) for s in model.layout.names[nc:]], dtype=int)
    state_var = np.zeros((times.size, full.layout.size))
    state_var[:, :nc] = np.diagonal(out_cc, axis1=1, axis2=2)
    state_var[:, keep] = out_ss
    at = flight.sample(times)
    return CovarianceResult(times, full, at.lat, at.alt, 0.5 * (out_cc + np.swapaxes(out_cc, 1, 2)),
                            state_var, (), None, None, None, 0.0, int(total))


def phase_averaged_bruteforce(model, flight, times, env, *, points: int = 3,
                              core_vibration: bool = False, **kwargs) -> CovarianceResult:
    """The brute-force covariance averaged over independent uniform phases.

    Every tone of ``env`` with a nonzero amplitude gets its own phase; the
    conditional covariance (:func:`bruteforce_covariance`, zero-mean errors, so
    its average over the phases is the unconditional covariance) is averaged
    over the product grid alpha = alpha_0 + 2 pi k / points, k = 0..points-1,
    per phase (alpha_0 = 0.1 rad, off any symmetry).

    Why the grid average is exact: an equally spaced grid of M points averages
    e^{j k alpha} exactly to its mean (zero) for 0 < |k| < M. Without the core
    coupling (``core_vibration=False``) F depends on the phases only through
    terms of degree 1 in each e^{+-j alpha} (f_a in the g-sensitive and
    accelerometer columns; f_a f_b with a != b in the anisoelastic pairs),
    and only in the columns of sensor states, which no other state drives, so
    the transition to the core is of degree <= 1 and P of degree <= 2 in each
    phase: ``points`` = 3 is exact (for one tone per axis, or generally, at a
    cost of points^(number of tones)). With ``core_vibration`` the core
    coupling f_n x tilt (the tilt oscillation times f_n, e^{j alpha} twice)
    makes the state of degree <= 2 and P of degree <= 4 in each phase:
    ``points`` = 5 is then exact (3 points are off by 1.4e-2 in the at-rest
    altitude after 1 s, measured with fixed-phase propagations).
    """
    amp = env.amplitude
    live = [tuple(ix) for ix in np.argwhere(amp != 0)]
    if points ** len(live) > 4096:
        raise ValueError(f"{points}^{len(live)} phase combinations: use fewer tones")
    grid = 0.1 + 2 * np.pi * np.arange(points) / points
    acc_cc = acc_var = None
    count = 0
    for combo in itertools.product(grid, repeat=len(live)):
        phase = np.zeros(amp.shape)
        for ix, alpha in zip(live, combo):
            phase[ix] = alpha
        r = bruteforce_covariance(model, flight, times, env, phase,
                                  core_vibration=core_vibration, **kwargs)
        acc_cc = r.core_cov if acc_cc is None else acc_cc + r.core_cov
        acc_var = r.state_var if acc_var is None else acc_var + r.state_var
        count += 1
    return dataclasses.replace(r, core_cov=acc_cc / count, state_var=acc_var / count)
