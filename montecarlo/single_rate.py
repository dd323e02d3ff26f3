"""The single-rate vibration Monte Carlo: the whole model at the high rate.

Where the seed's split (:mod:`covins.montecarlo.vibration`, its Eqs. 25-26)
simulates the model without vibration at the slow step and superposes the
vibration-affected core, driven by the anisoelastic terms alone, at 1 kHz,
this integrates every state of the model (all its sources, initial
conditions with the alignment correlations, driving noises) at the high
rate h = 1 / rate with the vibration in every specific-force term:

    x' = F(t, fbar(t) + v(t)) x,    v_a(t) = sum_k A_ak cos(w_k t + alpha_ak),

so the error is one sample path and needs no superposition. F is the model's
own (:meth:`ErrorModel.evaluate`), with f = fbar + v wherever the specific
force enters: the core's f^n x phi (f^n = fbar^n + C_s^n v), the g-sensitive
and g^2 gyro terms, the accelerometer scale factors and misalignments. The
model's blocks are at most quadratic in f, so

    F(fbar + v) = F0 + sum_f phi_f(v) G_f,
    phi = (v_x, v_y, v_z, v_x^2, v_y^2, v_z^2, v_y v_z, v_x v_z, v_x v_y),

and F0, G_f follow exactly from ten evaluations of F at fbar + s e_a,
fbar - s e_a and fbar + s (e_a + e_b) (checked at an eleventh point: a model
that is not quadratic in f is refused). The model used is the study's
without what the covariance adds for vibration (the rectified-drift states,
the rectified constant, the oscillatory terms): the series produces all of
it. No transition matrix, Van Loan or covariance recursion is used.

Numerics:

- RK4 at h with F at t, t + h/2, t + h (the tones advanced by phasors, as in
  the series kernel); the slow parts (F0, G_f: trajectory, C_s^n, fbar) are
  held over hold intervals of ``HOLD`` = 0.05 s at their midpoints, a
  second-order hold whose error, (0.05 s)^2 / 24 relative to the time scale
  of the motion squared, is far below a Monte Carlo interval (the series
  holds them over 1 s);
- noise: injected at the midpoints of the slow steps (``step``) with the
  slow simulator's variances and the very same draws (q step for random
  walks; sigma^2 (1 - exp(-2 lambda step)) for Markov states, exact,
  Gelb table 3.8-1). The increments over each slow step have the exact
  variance, so the states' statistics are exact on the slow grid; between
  its points the core sees each increment up to step/2 early or late, an
  error of order step / T with T the core's time constants (84-min
  Schuler, 30 s baro loop): the same approximation the slow simulator makes
  and the covariance comparison checks. Drawing increments per fast step
  would cost 1000 times more draws and lose the run-by-run agreement with
  the slow simulator's noise, without changing the second-order statistics;
- streams: run i's initial states and noise come from
  ``SeedSequence(seed, spawn_key=(i,))`` exactly as in the slow simulator,
  its phases from spawn key (i, 1) and its phase wander from (i, 2) (numba's
  generator), exactly as the split, so the two methods run on the same
  D, phases, wander and noise, run by run, whatever the batching.

The compiled kernel (:mod:`covins.montecarlo._single_rate_kernel`) loops over
runs and samples; it is tested against :func:`reference_paths`, a plain
numpy twin on the dense F.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from covins.errors import InputError
from covins.models.model import ErrorModel
from covins.montecarlo._single_rate_kernel import FACTORS, advance
from covins.montecarlo.simulate import increment_sigma, initial_states, noise_model, run_generator

__all__ = ["simulate_single_rate", "vibration_free", "force_expansion", "check_injection",
           "reference_paths", "HOLD"]

#: hold interval of the slow parts of F, s
HOLD = 0.05
#: the probing step of the specific-force expansion, m/s^2
_PROBE = 1.0
_PAIRS = ((1, 2), (0, 2), (0, 1))      # phi_6..8: v_y v_z, v_x v_z, v_x v_y


def vibration_free(model: ErrorModel) -> ErrorModel:
    """The model without what the covariance adds for vibration: the rectified-drift
    block, the rectified constant and the oscillatory terms (the series makes them)."""
    extra = {"vibration_random": None} if hasattr(model, "vibration_random") else {}
    return dataclasses.replace(model, blocks=tuple(b for b in model.blocks
                                                   if b.name != "vibration"),
                               vibration_dc=(0.0, 0.0, 0.0), vibration_tones=None, **extra)


def _phi(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.array([v[0], v[1], v[2], v[0] ** 2, v[1] ** 2, v[2] ** 2,
                     v[1] * v[2], v[0] * v[2], v[0] * v[1]])


def force_expansion(model: ErrorModel, drive) -> tuple[np.ndarray, np.ndarray]:
    """F's core rows as F0 + sum_f phi_f(v) G_f in the vibration v (sensor axes).

    Parameters
    ----------
    model : ErrorModel
        Without rectified vibration (:func:`vibration_free`).
    drive : covins.models.core.Drive
        The slow drive (fbar) at P times.

    Returns
    -------
    F0 : ndarray (P, nc, n)
        The core rows [F_cc, F_cs] at fbar.
    G : ndarray (P, 9, nc, n)
        Their coefficients of phi (module docstring), 1/s per m/s^2 or m^2/s^4.

    Raises
    ------
    InputError
        If F is not a quadratic polynomial in the specific force (checked at a
        further point), or its decay or noise depend on it.
    """
    s = _PROBE

    def rows(dv):
        dv = np.asarray(dv, dtype=float)
        d = dataclasses.replace(drive, f_s=drive.f_s + dv,
                                f_n=drive.f_n + np.einsum("pij,j->pi", drive.c_sn, dv))
        m = model.evaluate(d)
        return np.concatenate([m.core, m.coupling], axis=2), m.decay, m.noise

    e = np.eye(3) * s
    F0, decay0, noise0 = rows(np.zeros(3))
    plus = [rows(e[a])[0] for a in range(3)]
    minus = [rows(-e[a])[0] for a in range(3)]
    G = np.empty((F0.shape[0], FACTORS) + F0.shape[1:])
    for a in range(3):
        G[:, a] = (plus[a] - minus[a]) / (2 * s)
        G[:, 3 + a] = (plus[a] + minus[a] - 2 * F0) / (2 * s * s)
    for k, (a, b) in enumerate(_PAIRS):
        both = rows(e[a] + e[b])[0]
        G[:, 6 + k] = (both - F0 - s * (G[:, a] + G[:, b])
                       - s * s * (G[:, 3 + a] + G[:, 3 + b])) / (s * s)
    probe = np.array([0.7, -1.3, 2.1]) * s
    F, decay, noise = rows(probe)
    rebuilt = F0 + np.einsum("f,pfij->pij", _phi(probe), G)
    scale = np.abs(F0).max() + np.abs(G).max() * 10 * s * s
    if not (np.allclose(F, rebuilt, rtol=0, atol=1e-10 * scale)
            and np.array_equal(decay, decay0) and np.array_equal(noise, noise0)):
        raise InputError(f"model {model.name!r}: F is not a quadratic polynomial in the "
                         "specific force (or its decay or noise depends on it); the "
                         "single-rate simulation cannot expand it", key="model")
    return F0, G


def check_injection(flight, step: float, rate: float) -> None:
    """The slow steps' midpoints, where noise is injected, must be whole samples."""
    duration = float(flight.duration)
    grid = _slow_grid(duration, step)
    mids = 0.5 * (grid[:-1] + grid[1:]) * rate
    if np.any(np.abs(mids - np.rint(mids)) > 1e-6):
        bad = float(0.5 * (grid[:-1] + grid[1:])[np.argmax(np.abs(mids - np.rint(mids)))])
        raise InputError(f"the single-rate simulation injects the noise at the midpoints of the "
                         f"steps ({step:g} s); {bad:g} s is not a whole number of samples at "
                         f"{rate:g} Hz: choose --step and --rate so that step * rate / 2 is a "
                         "whole number", key="step")


def _slow_grid(duration: float, step: float) -> np.ndarray:
    nsteps = int(np.ceil(duration / step - 1e-9))
    return np.minimum(np.arange(nsteps + 1) * step, duration)


@dataclasses.dataclass(frozen=True)
class _Prepared:
    """Everything the kernel needs, in the kernel's state order."""

    slow: ErrorModel
    order: np.ndarray          # kernel state -> slow layout index: core, dynamic, constant
    nc: int
    nd: int
    h: float
    steps: int
    hold: int
    F0: np.ndarray             # (P, nc, m) core rows, kernel column order
    entries: tuple             # vibration coefficients: row, column, factor (E,), values (P, E)
    decay: np.ndarray          # (P, nd)
    knots: np.ndarray          # (P,) the hold intervals' midpoints, s
    x0: np.ndarray             # (R, m)
    inject: np.ndarray         # (J,) step indices
    inc: np.ndarray            # (R, J, nd)
    amp_c: np.ndarray          # (R, 3, K)
    rot_half: np.ndarray
    record: np.ndarray
    every: int
    wander_sigma: float
    wander_seed: np.ndarray


def _prepare(model, env, flight, times, step, runs, seed, rate, phases, phase_step,
             phase_interval) -> _Prepared:
    from covins.montecarlo.phases import phase_model
    from covins.montecarlo.vibration import check_resolution

    if phases == "fixed" and phase_step > 0:
        raise InputError("fixed phases do not wander; give phase_step = 0", key="phases")
    draw = phase_model(env, phases)
    times = np.asarray(times, dtype=float)
    check_resolution(env, rate, times, phase_interval if phase_step > 0 else 0.0)
    check_injection(flight, step, rate)
    slow = vibration_free(model)
    h = 1.0 / rate
    steps = int(round(times[-1] * rate))
    record = np.rint(times * rate).astype(np.int64)
    # kernel state order: core, dynamic (random walks, Markov), constants; the states
    # of switched-off sources (sigma0 = noise = 0) stay zero and are left out
    states = slow.layout.states
    nc = slow.n_core
    moving = ("random_walk", "markov")
    active = [k for k in range(nc, len(states)) if states[k].sigma0 > 0 or states[k].noise > 0]
    dyn = [k for k in active if states[k].kind in moving]
    const = [k for k in active if states[k].kind not in moving]
    order = np.array(list(range(nc)) + dyn + const, dtype=np.int64)
    # initial states and noise: the slow simulator's draws, in its order
    gens = [run_generator(seed, r) for r in runs]
    x0 = initial_states(slow, flight.sample(np.array([0.0])), gens)
    grid = _slow_grid(float(flight.duration), step)
    grid = grid[grid <= times[-1] + 1e-9]
    hs = np.diff(grid)
    mids = grid[:-1] + hs / 2
    noise = noise_model(slow)
    noisy, markov = noise[0], noise[2]
    lam = -slow.evaluate(flight.sample(mids)).decay[:, markov[nc:]]
    sd = increment_sigma(noise, lam, hs)                              # (J, k)
    R = len(gens)
    inc_full = np.zeros((R, hs.size, len(states)))
    for i, rng in enumerate(gens):
        inc_full[i][:, noisy] = rng.standard_normal((hs.size, noisy.size)) * sd
    assert np.all(np.isin(noisy, dyn))
    inc = inc_full[:, :, dyn]
    inject = np.rint(mids * rate).astype(np.int64)
    # phases and wander: the split's streams
    amp_c = np.empty((R, 3, env.frequency.size), dtype=complex)
    for i, r in enumerate(runs):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(r, 1))))
        amp_c[i] = env.amplitude * np.exp(1j * draw.draw(rng))
    wander_seed = np.array([np.random.SeedSequence(seed, spawn_key=(r, 2)).generate_state(1)[0]
                            for r in runs], dtype=np.int64)
    every = int(round(phase_interval * rate)) if phase_step > 0 else 0
    # the slow parts on the hold intervals, at their midpoints
    hold = max(1, int(round(HOLD * rate)))
    P = max(1, -(-steps // hold))
    mid = np.minimum((np.arange(P) * hold + np.minimum(hold, steps - np.arange(P) * hold) / 2)
                     * h, float(flight.duration))
    F0, entries, dd = _slow_parts(slow, flight, mid, order, np.array(dyn, dtype=np.int64) - nc)
    return _Prepared(slow, order, nc, len(dyn), h, steps, hold, F0, entries,
                     dd.reshape(P, len(dyn)), mid, x0[:, order], inject, inc, amp_c,
                     np.exp(1j * env.omega * h / 2), record, every, float(phase_step),
                     wander_seed)


def _slow_parts(slow, flight, knots, order, dyn, chunk: int = 256):
    """F0 (P, nc, m), the nonzero vibration coefficients and the decay (P, nd) at
    the knots, in the kernel's column order; computed ``chunk`` knots at a time
    so that the dense G (9 nc m per knot) is never held for the whole window."""
    F0, dd, parts = [], [], []
    for lo in range(0, knots.size, chunk):
        drive = slow.drive(flight.sample(knots[lo:lo + chunk]))
        f0, g = force_expansion(slow, drive)
        F0.append(f0[:, :, order])
        dd.append(slow.evaluate(drive).decay[:, dyn])
        g = g[:, :, :, order]
        mask = np.any(g != 0.0, axis=0)
        parts.append((mask, g[:, mask]))
    union = np.zeros_like(parts[0][0])
    for mask, _ in parts:
        union |= mask
    values = []
    for mask, v in parts:             # each chunk's values on the union pattern
        out = np.zeros((v.shape[0], int(union.sum())))
        out[:, mask[union]] = v
        values.append(out)
    f, i, j = np.nonzero(union)
    entries = (i.astype(np.int64), j.astype(np.int64), f.astype(np.int64),
               np.concatenate(values))
    return np.concatenate(F0), entries, np.concatenate(dd)


def _split_entries(entries, lo: int, hi: int):
    """The entries in columns [lo, hi), their columns counted from lo."""
    row, col, fac, val = entries
    keep = (col >= lo) & (col < hi)
    return row[keep], col[keep] - lo, fac[keep], np.ascontiguousarray(val[:, keep])


def simulate_single_rate(model: ErrorModel, env, flight, times, step: float, runs, seed: int,
                         rate: float = 1000.0, phases: str = "uniform",
                         phase_step: float = 0.0, phase_interval: float = 0.0) -> np.ndarray:
    """Sample paths (R, K, n) of every state of ``model`` with the vibration in F.

    Parameters
    ----------
    model : ErrorModel
        The study's model (its rectified-vibration parts are dropped, see
        :func:`vibration_free`; their states are returned as zeros).
    env : covins.vibration.ToneEnvironment
        The tones, sensor axes, m/s^2; with ``phases="fixed"`` its phases.
    flight : covins.profile.Flight
    times : array_like (K,)
        Output times from 0, whole numbers of samples at ``rate``.
    step : float
        The slow step, s: noise is injected at its midpoints as the slow
        simulator does (:func:`check_injection`).
    runs : sequence of int
    seed : int
    rate : float
        Sample rate, Hz; every tone below rate / 2.
    phases : str
        ``"fixed"``, ``"uniform"`` or ``"diffusing"`` (:mod:`covins.montecarlo.phases`).
    phase_step, phase_interval : float
        Phase wander (diffusing): a Gaussian step of ``phase_step`` rad every
        ``phase_interval`` s.
    """
    runs = list(runs)
    p = _prepare(model, env, flight, times, step, runs, seed, rate, phases, phase_step,
                 phase_interval)
    nc, nd = p.nc, p.nd
    m = p.order.size
    e_row, e_col, e_fac, e_val = _split_entries(p.entries, 0, nc + nd)
    k_row, k_col, k_fac, k_val = _split_entries(p.entries, nc + nd, m)
    out = np.zeros((len(runs), p.record.size, nc + nd))
    advance(p.h, p.steps, p.hold, np.ascontiguousarray(p.F0[:, :, :nc]),
            np.ascontiguousarray(p.F0[:, :, nc:nc + nd]), np.ascontiguousarray(p.decay),
            np.ascontiguousarray(p.F0[:, :, nc + nd:]), e_row, e_col, e_fac, e_val,
            k_row, k_col, k_fac, k_val, np.ascontiguousarray(p.x0[:, :nc + nd]),
            np.ascontiguousarray(p.x0[:, nc + nd:]), p.inject, np.ascontiguousarray(p.inc),
            p.amp_c, p.rot_half, p.record, out, p.every, p.wander_sigma, p.wander_seed)
    constants = np.broadcast_to(p.x0[:, None, nc + nd:], out.shape[:2] + (m - nc - nd,))
    return _full(model, p, np.concatenate([out, constants], axis=2))


def reference_paths(model: ErrorModel, env, flight, times, step: float, runs, seed: int,
                    rate: float = 1000.0, phases: str = "uniform") -> np.ndarray:
    """Plain-numpy twin of :func:`simulate_single_rate` (no wander), for tests.

    The same draws (initial states, noise, phases) and hold intervals, but the
    expansion of F evaluated afresh and dense, F = F0 + sum_f phi_f G_f built
    for every run at each stage point with numpy (runs vectorised, a Python
    loop over samples), the constants kept in the state: slow, for short
    windows.
    """
    runs = list(runs)
    p = _prepare(model, env, flight, times, step, runs, seed, rate, phases, 0.0, 0.0)
    nc, nd = p.nc, p.nd
    m = p.order.size
    omega = env.omega
    decay = np.zeros((p.decay.shape[0], m))
    decay[:, nc:nc + nd] = p.decay
    F0, G = force_expansion(p.slow, p.slow.drive(flight.sample(p.knots)))
    F0, G = F0[:, :, p.order], G[:, :, :, p.order]
    x = p.x0.copy()
    out = np.zeros((len(runs), p.record.size, m))
    rec = {int(n): i for i, n in enumerate(p.record)}
    inj = {int(n): j for j, n in enumerate(p.inject)}
    if 0 in rec:
        out[:, rec[0]] = x

    def rates(t, q, y):
        v = np.real(np.einsum("rak,k->ra", p.amp_c, np.exp(1j * omega * t)))
        phi = np.stack([v[:, 0], v[:, 1], v[:, 2], v[:, 0] ** 2, v[:, 1] ** 2, v[:, 2] ** 2,
                        v[:, 1] * v[:, 2], v[:, 0] * v[:, 2], v[:, 0] * v[:, 1]], -1)
        F = F0[q][None] + np.einsum("rf,fij->rij", phi, G[q])
        dx = np.zeros_like(y)
        dx[:, :nc] = np.einsum("rij,rj->ri", F, y)
        dx[:, nc:] = decay[q][None, nc:] * y[:, nc:]
        return dx

    h = p.h
    for n in range(p.steps):
        q = min(n // p.hold, p.F0.shape[0] - 1)
        t = n * h
        a = rates(t, q, x)
        b = rates(t + h / 2, q, x + h / 2 * a)
        c = rates(t + h / 2, q, x + h / 2 * b)
        d = rates(t + h, q, x + h * c)
        x = x + h / 6 * (a + 2 * b + 2 * c + d)
        if n + 1 in inj:
            x[:, nc:nc + nd] += p.inc[:, inj[n + 1]]
        if n + 1 in rec:
            out[:, rec[n + 1]] = x
    return _full(model, p, out)


def _full(model, p: _Prepared, states: np.ndarray) -> np.ndarray:
    """Kernel-ordered states (R, K, m) into the model's layout (others zero)."""
    R, K = states.shape[:2]
    full = np.zeros((R, K, model.layout.size))
    names = p.slow.layout.names
    where = np.array([model.layout.index(names[k]) for k in p.order], dtype=np.int64)
    full[:, :, where] = states
    return full
