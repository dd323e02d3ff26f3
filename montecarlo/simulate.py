"""SOFE-class Monte Carlo of the linear error model, independent of the covariance code.

The model definition is shared (states, F(t), noise densities, alignment);
the numerics are not: no transition matrix, no Van Loan, no covariance
recursion. Each run is a sample path of x' = F(t) x + w:

- initial conditions: every independent state drawn N(0, sigma0^2) from the
  run's own random stream; the tilts follow from the alignment relations at
  the run's alignment heading (drawn uniformly when the model says
  ``uniform``: a sample, where the covariance takes the exact average);
- deterministic motion: the classical fourth-order Runge-Kutta method on
  x' = F(t) x, in two half-steps per step h;
- noise: at each step's midpoint the random-walk states receive increments
  N(0, q h) and the Markov states N(0, sigma^2 (1 - exp(-2 lambda h))) (the
  exact variance for a first-order Gauss-Markov process over h, Gelb table
  3.8-1), so the injection is centred in the step (no h/2 lag).

Runs are vectorised: a batch of R runs is an (R, n) array advanced together,
in the block structure x_c' = A x_c + B x_s, x_s' = d * x_s.
"""

from __future__ import annotations

import numpy as np

from covins.models.alignment import alignment_map, rest_drive
from covins.models.model import ErrorModel

__all__ = ["run_generator", "initial_states", "simulate"]


def run_generator(seed: int, run: int) -> np.random.Generator:
    """The random stream of run ``run``: the same whatever the batching.

    numpy's SeedSequence with spawn key (run,) is the run-th child of
    SeedSequence(seed), so run i draws the same numbers in any batch or worker.
    """
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run,))))


def initial_states(model: ErrorModel, traj0, generators) -> np.ndarray:
    """Initial error states of a batch of runs, shape (R, n)."""
    n = model.layout.size
    sigma = np.array([s.sigma0 for s in model.layout.states])
    tilt = [model.layout.index(f"core.tilt_{a}") for a in "enu"]
    runs = len(generators)
    x = np.empty((runs, n))
    headings = np.empty(runs)
    for r, rng in enumerate(generators):
        x[r] = rng.standard_normal(n) * sigma
        headings[r] = rng.uniform(0.0, 2 * np.pi)
    if model.alignment.mode == "none":
        return x
    heading = model.alignment.heading
    if heading == "mission":
        headings[:] = float(traj0.yaw[0])
    elif heading != "uniform":
        headings[:] = float(heading)
    x[:, tilt] = 0.0
    T = alignment_map(model, rest_drive(model, traj0.earth, float(traj0.lat[0]),
                                        float(traj0.alt[0]), headings, float(traj0.pitch[0])))
    return np.einsum("rij,rj->ri", T, x)


def noise_model(model: ErrorModel):
    """The noise-driven states of a model: (indices into all states, random-walk
    mask, Markov mask, sigma0, spectral density), for :func:`increment_sigma`."""
    states = model.layout.states
    rw = np.array([s.kind == "random_walk" and s.noise > 0 for s in states])
    markov = np.array([s.kind == "markov" and s.sigma0 > 0 for s in states])
    return (np.nonzero(rw | markov)[0], rw, markov, np.array([s.sigma0 for s in states]),
            np.array([s.noise for s in states]))


def increment_sigma(noise, lam: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Sigma of the noise increment over dt of every noise-driven state, (..., k).

    Random walks: sqrt(q dt). First-order Markov states with decay rate lam:
    sigma0 sqrt(1 - exp(-2 lam dt)) (Gelb, table 3.8-1), which keeps them
    exactly stationary. ``lam`` has the Markov states' rates, in state order.
    """
    noisy, rw, markov, sig, q = noise
    dt = np.asarray(dt, dtype=float)[..., None]
    var = np.zeros(dt.shape[:-1] + (sig.size,))
    var[..., rw] = q[rw] * dt
    var[..., markov] = sig[markov] ** 2 * -np.expm1(-2 * lam * dt)
    return np.sqrt(var[..., noisy])


def _rates(x, A, B, d, nc):
    """x' for a batch: core A x_c + B x_s, others d * x_s."""
    out = np.empty_like(x)
    out[:, :nc] = x[:, :nc] @ A.T + x[:, nc:] @ B.T
    out[:, nc:] = x[:, nc:] * d
    return out


def _rk4_half(x, mats, k, h2, nc):
    """One RK4 step of length h2 from quarter-point index k (0 or 2) of a step."""
    (A0, B0, d0), (A1, B1, d1), (A2, B2, d2) = mats[k], mats[k + 1], mats[k + 2]
    k1 = _rates(x, A0, B0, d0, nc)
    k2 = _rates(x + 0.5 * h2 * k1, A1, B1, d1, nc)
    k3 = _rates(x + 0.5 * h2 * k2, A1, B1, d1, nc)
    k4 = _rates(x + h2 * k3, A2, B2, d2, nc)
    return x + (h2 / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(model: ErrorModel, flight, times, step: float, runs, seed: int,
             chunk: int = 1024) -> np.ndarray:
    """Sample paths of the error state at the output times, shape (R, K, n).

    Parameters
    ----------
    model : ErrorModel
    flight : covins.profile.Flight
    times : array_like (K,)
        Output times; each must be a multiple of ``step`` from 0 (or the end).
    step : float
        Integration step h, s.
    runs : sequence of int
        Run indices (their streams come from ``seed``).
    seed : int
    """
    times = np.asarray(times, dtype=float)
    duration = float(flight.duration)
    nsteps = int(np.ceil(duration / step - 1e-9))
    grid = np.minimum(np.arange(nsteps + 1) * step, duration)
    where = np.searchsorted(grid, times - 1e-9)
    if np.any(np.abs(grid[np.minimum(where, nsteps)] - times) > 1e-6):
        raise ValueError("output times must fall on the integration grid (multiples of the step)")
    gens = [run_generator(seed, r) for r in runs]
    x = initial_states(model, flight.sample(np.array([0.0])), gens)
    nc, n = model.n_core, model.layout.size
    R, K = x.shape[0], times.size
    out = np.empty((R, K, n))
    k_out = 0
    while k_out < K and where[k_out] == 0:
        out[:, k_out] = x
        k_out += 1
    noise = noise_model(model)
    noisy, markov = noise[0], noise[2]
    for lo in range(0, nsteps, chunk):
        hi = min(nsteps, lo + chunk)
        t0, h = grid[lo:hi], np.diff(grid[lo:hi + 1])
        quarter = (t0[:, None] + h[:, None] * np.array([0.0, 0.25, 0.5, 0.75, 1.0])).ravel()
        m = model.evaluate(flight.sample(np.minimum(quarter, duration)))
        A = m.core.reshape(hi - lo, 5, nc, nc)
        B = m.coupling.reshape(hi - lo, 5, nc, n - nc)
        D = m.decay.reshape(hi - lo, 5, n - nc)
        # increment sigmas at each step's midpoint (decay rates at the midpoint)
        sd = increment_sigma(noise, -D[:, 2][:, markov[nc:]], h)
        # each run's stream is consumed in order, so chunks do not change the draws
        z = np.stack([rng.standard_normal((hi - lo, noisy.size)) for rng in gens])
        for i in range(hi - lo):
            mats = [(A[i, j], B[i, j], D[i, j]) for j in range(5)]
            x = _rk4_half(x, mats, 0, h[i] / 2, nc)
            x[:, noisy] += z[:, i] * sd[i]
            x = _rk4_half(x, mats, 2, h[i] / 2, nc)
            step_done = lo + i + 1
            while k_out < K and where[k_out] == step_done:
                out[:, k_out] = x
                k_out += 1
    return out
