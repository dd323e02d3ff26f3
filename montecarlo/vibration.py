"""The seed's sinusoidal-series vibration Monte Carlo, as a compiled kernel.

Following the seed's split (its Eqs. 25-26), the vibration-affected part is
simulated on its own: the navigation core driven by the anisoelastic gyro
terms D_i (fbar_a + v_a)(fbar_b + v_b), with the vibration v the sinusoidal
series sampled at a high rate (RK4 at ``rate`` Hz; 1 kHz by default, where no
sum or difference of the C-130A's 51 Hz harmonics aliases to zero, since
51 k Hz is never a multiple of 1000 Hz for k <= 18). By linearity its
statistics add to those of the rest of the model. The slowly varying parts
(the core matrix A, C_s^n, the specific force fbar) are held over each
second of the flight, as the seed held its 50-state part at a slow step.

Each run draws its g^2 coefficients D ~ N(0, sigma_D^2) and its phases
(uniform on [0, 2 pi), with the environment's cross-axis coherence,
:mod:`covins.montecarlo.phases`; or the environment's fixed phases) from its
own stream. The sinusoids are advanced by complex phasors, so no cosine is
evaluated in the loop.

Only the anisoelastic terms are simulated: the terms linear in the
vibration of the g-sensitive gyro and accelerometer scale-factor and
misalignment errors (which the covariance integrates for fixed phases) are
bounded oscillations at the tone frequencies, of order sigma A / w (2e-10 rad
in the tilts, 1e-7 m/s in velocity for the SIGN-III and the C-130A), with no
rectified part.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*args, **kwargs):
        return (lambda f: f) if not args or not callable(args[0]) else args[0]

from covins.errors import InputError
from covins.montecarlo.simulate import run_generator

__all__ = ["simulate_vibration", "check_resolution"]


@njit(cache=True, nogil=True, inline="always")
def _stage(a, x, c, k, b, out, y):
    """out = a (x + c k) + b: one Runge-Kutta stage of x' = a x + b (y: scratch)."""
    n = x.shape[0]
    for j in range(n):
        y[j] = x[j] + c * k[j]
    for i in range(n):
        v = 0.0
        for j in range(n):
            v += a[i, j] * y[j]
        out[i] = v + b[i]


@njit(cache=True, nogil=True)
def _kernel(A, C, fbar, slow_dt, h, steps, D, amp_c, rot_half, record, out, static,
            wander_every, wander_sigma, wander_seed):
    """RK4 over ``steps`` steps of h for every run; see the module docstring.

    A (S, 9, 9), C (S, 3, 3) sensor -> ENU, fbar (S, 3); D (R, 3); amp_c (R, 3, K)
    complex amplitudes A e^{j alpha}; rot_half (K,) = e^{j w_k h / 2};
    record (M,) step indices; out (R, M, 9).
    """
    R = D.shape[0]
    K = rot_half.shape[0]
    S = A.shape[0]
    x = np.zeros(9)
    k1 = np.zeros(9)
    k2 = np.zeros(9)
    k3 = np.zeros(9)
    k4 = np.zeros(9)
    y = np.zeros(9)
    b0 = np.zeros(9)
    bm = np.zeros(9)
    b1 = np.zeros(9)
    ph = np.zeros(K, dtype=np.complex128)
    for r in range(R):
        if wander_every > 0:
            np.random.seed(wander_seed[r])      # numba's own generator, one seed per run
        x[:] = 0.0
        for k in range(K):
            ph[k] = 1.0 + 0.0j
        m = 0
        while m < record.shape[0] and record[m] == 0:
            out[r, m, :] = x
            m += 1
        for n in range(steps):
            s = min(int(n * h / slow_dt), S - 1)
            a = A[s]
            for which in range(3):
                # phasors at t, t + h/2, t + h: advance after using
                vx = 0.0
                vy = 0.0
                vz = 0.0
                for k in range(K):
                    vx += (amp_c[r, 0, k] * ph[k]).real
                    vy += (amp_c[r, 1, k] * ph[k]).real
                    vz += (amp_c[r, 2, k] * ph[k]).real
                fx = fbar[s, 0] + vx
                fy = fbar[s, 1] + vy
                fz = fbar[s, 2] + vz
                e0 = D[r, 0] * fy * fz
                e1 = D[r, 1] * fx * fz
                e2 = D[r, 2] * fx * fy
                if not static:      # the static product belongs to the slow part
                    e0 -= D[r, 0] * fbar[s, 1] * fbar[s, 2]
                    e1 -= D[r, 1] * fbar[s, 0] * fbar[s, 2]
                    e2 -= D[r, 2] * fbar[s, 0] * fbar[s, 1]
                target = b0 if which == 0 else (bm if which == 1 else b1)
                for i in range(9):
                    target[i] = 0.0
                for i in range(3):
                    target[6 + i] = -(C[s, i, 0] * e0 + C[s, i, 1] * e1 + C[s, i, 2] * e2)
                if which < 2:
                    for k in range(K):
                        ph[k] *= rot_half[k]
            # RK4 on x' = a x + b(t)
            _stage(a, x, 0.0, x, b0, k1, y)
            _stage(a, x, 0.5 * h, k1, bm, k2, y)
            _stage(a, x, 0.5 * h, k2, bm, k3, y)
            _stage(a, x, h, k3, b1, k4, y)
            for i in range(9):
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if wander_every > 0 and n % wander_every == wander_every - 1:
                for ax in range(3):              # each phase takes a Gaussian step
                    for k in range(K):
                        d = np.random.normal(0.0, wander_sigma)
                        amp_c[r, ax, k] *= np.cos(d) + 1j * np.sin(d)
            if n % 1000 == 999:          # keep the phasors on the unit circle
                for k in range(K):
                    ph[k] /= abs(ph[k])
            while m < record.shape[0] and record[m] == n + 1:
                out[r, m, :] = x
                m += 1


def check_resolution(env, rate: float, times=(), phase_interval: float = 0.0) -> None:
    """Refuse a sample rate that cannot resolve the environment (InputError).

    Every tone must lie below half the rate: then every sum and difference of
    two tones lies below the rate, and none aliases to zero frequency (RK4
    samples the forcing at each step; a sum frequency at a multiple of the
    rate would add a spurious rectified drift). The output times and the
    phase-wander interval must be whole numbers of samples.
    """
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"the vibration sample rate must be positive (got {rate!r})", key="rate")
    top = float(np.max(env.frequency))
    if not top < rate / 2:
        raise InputError(
            f"the sinusoidal series at {rate:g} Hz cannot resolve the {top:g} Hz tone of "
            f"{env.name!r}: every tone must lie below half the sample rate ({rate / 2:g} Hz), "
            "or sums of two tones alias to zero frequency (a spurious rectified drift); "
            f"use a rate above {2 * top:g} Hz (--rate)", key="rate")
    samples = np.asarray(times, dtype=float) * rate
    if samples.size and np.any(np.abs(samples - np.rint(samples)) > 1e-6):
        bad = float(np.asarray(times)[np.argmax(np.abs(samples - np.rint(samples)))])
        raise InputError(f"output time {bad:g} s is not a whole number of samples at "
                         f"{rate:g} Hz", key="rate")
    if phase_interval > 0:
        every = phase_interval * rate
        if round(every) < 1 or abs(every - round(every)) > 1e-6:
            raise InputError(f"the phase-wander interval ({phase_interval:g} s) must be a whole "
                             f"number of samples at {rate:g} Hz ({1 / rate:g} s)",
                             key="phase_interval")


def simulate_vibration(model, env, flight, times, runs, seed: int, rate: float = 1000.0,
                       D=None, static: bool = True, phase_step: float = 0.0,
                       phase_interval: float = 0.0, phases: str | None = None):
    """Core error states (R, K, 9) from the sinusoidal-series vibration alone.

    The model gives sigma_D (its gyro_g2 states) and the core; ``env`` the
    tones. ``phases``: ``"uniform"`` (default; random per run, with the
    environment's cross-axis coherence, :mod:`covins.montecarlo.phases`),
    ``"fixed"`` (the environment's phases in every run: the error is then
    D times a deterministic function of time, Gaussian) or ``"diffusing"``
    (the default when ``phase_step`` > 0). ``times`` must be multiples of
    1/rate, and every tone below rate / 2 (:func:`check_resolution`).
    With ``D`` (R, 3) given (the runs' g^2 coefficients drawn by the slow
    simulation) and ``static`` False, only the vibration-induced part is
    simulated, to be superposed on the slow part (the seed's Eqs. 25-26);
    the phases then come from the second stream of each run. With
    ``phase_step`` > 0 every phase takes an independent Gaussian step of that
    sigma (rad) every ``phase_interval`` seconds (the seed: 1 deg every 20
    samples), drawn by numba's generator seeded per run from the run's third
    stream.
    """
    from covins.montecarlo.phases import phase_model

    if phases is None:
        phases = "diffusing" if phase_step > 0 else "uniform"
    if phases == "fixed" and phase_step > 0:
        raise InputError("fixed phases do not wander; give phase_step = 0", key="phases")
    draw = phase_model(env, phases)
    h = 1.0 / rate
    times = np.asarray(times, dtype=float)
    check_resolution(env, rate, times, phase_interval if phase_step > 0 else 0.0)
    steps = int(round(times[-1] / h))
    record = np.rint(times / h).astype(np.int64)
    slow = np.arange(0.0, times[-1] + 1.0, 1.0)
    slow = np.minimum(slow + 0.5, flight.duration)
    drive = model.drive(flight.sample(slow))
    A = np.ascontiguousarray(model.evaluate(drive).core[:, :9, :9])
    C = np.ascontiguousarray(drive.c_sn)
    fbar = np.ascontiguousarray(drive.f_s)
    sigma = np.array([model.layout.state(f"gyro_g2.{a}").sigma0 for a in "xyz"])
    runs = list(runs)
    R, K = len(runs), env.frequency.size
    amp_c = np.empty((R, 3, K), dtype=complex)
    if D is None:
        gens = [run_generator(seed, r) for r in runs]
        D = np.empty((R, 3))
        for i, rng in enumerate(gens):
            D[i] = rng.standard_normal(3) * sigma
    else:
        gens = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed,
                                                                           spawn_key=(r, 1))))
                for r in runs]
    for i, rng in enumerate(gens):
        amp_c[i] = env.amplitude * np.exp(1j * draw.draw(rng))
    rot_half = np.exp(1j * env.omega * h / 2)
    out = np.zeros((R, times.size, 9))
    every = int(round(phase_interval / h)) if phase_step > 0 else 0
    wander_seed = np.array([np.random.SeedSequence(seed, spawn_key=(r, 2)).generate_state(1)[0]
                            for r in runs], dtype=np.int64)
    _kernel(A, C, fbar, 1.0, h, steps, np.ascontiguousarray(D, dtype=float), amp_c, rot_half,
            record, out, static, every, float(phase_step), wander_seed)
    return out
