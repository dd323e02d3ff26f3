"""Covariance propagation along a flight, with the budget of every source.

For x' = F(t) x + w the covariance obeys P' = F P + P F' + Q. Over each
internal step it is advanced exactly for the step's Magnus generator
(:func:`~covins.covariance.discretize.structured_step`), P+ = Phi P Phi' + Qd,
in the block structure of covins models (core c, other states s with
diagonal dynamics; P_ss stays diagonal because those states are independent):

    P_ss+ = phi_d^2 P_ss + q_ss
    P_cs+ = (phi_a P_cs + phi_b P_ss) phi_d + q_cs
    P_cc+ = phi_a P_cc phi_a' + phi_a P_cs phi_b' + phi_b P_sc phi_a' + phi_b P_ss phi_b' + q_cc

Every independent source (:mod:`covins.covariance.sources`) lives in the
subspace of the core and its own state, so its contribution follows the same
recursion with a 9 x 9 P_cc, a 9-vector P_cs and a scalar P_ss; all sources
go in one batch, from one pass over time. The total is propagated separately
(the full recursion above), so that the sum of the budget against the total
is a real check.

Internal steps: the output times, the flight's phase boundaries (where F has
kinks), and no step longer than ``max_step`` nor sweeping more than
``max_angle`` of heading, pitch or roll. The recursion is symmetrised after
each step, so P stays symmetric to rounding; it stays positive semidefinite
because each step adds Phi P Phi' (congruence) and Qd (a Gram integral,
positive semidefinite by construction).

Random-phase vibration adds, beside the recursion, the unit responses'
oscillatory terms (:mod:`covins.vibration.random_phase`), the slow state's
start value (:mod:`covins.vibration.start_value`) and, at the first records,
the oscillations at the output times (:mod:`covins.vibration.output_oscillations`:
there the recursion runs record by record, so that its state at each is at
hand, until those terms fall below ``OUTPUT_TERMS_TOL`` of the core
variances the caller reads, ``judge_rows``).
"""

from __future__ import annotations

import time as _time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from threadpoolctl import threadpool_limits

from covins.covariance._recursion import advance, advance_numpy, source_factors
from covins.covariance.discretize import GAUSS2, structured_step
from covins.covariance.sources import Source, has_noise, model_sources
from covins.models.alignment import alignment_maps, covariance_from_maps
from covins.models.model import ErrorModel

__all__ = ["CovarianceResult", "propagate", "internal_grid", "OUTPUT_TERMS_TOL"]

#: Random phases: the oscillations at the output times (covins.vibration.output_oscillations)
#: are formed until, for eight records in a row, none changes a core variance by more than
#: this relative amount (1e-6: 5e-7 of a sigma; of the variances in ``judge_rows``, by
#: default all); they do not accumulate, and fall off as the errors grow. None leaves them out.
OUTPUT_TERMS_TOL = 1e-6


@dataclass(frozen=True)
class CovarianceResult:
    """Covariance of a model along a flight at K output times (SI units).

    Attributes
    ----------
    time : ndarray (K,)
    model : ErrorModel
    lat, alt : ndarray (K,)
        Trajectory latitude and altitude (to turn angle errors into distances).
    core_cov : ndarray (K, n_c, n_c)
        Total covariance of the core states.
    state_var : ndarray (K, n)
        Total variance of every state.
    sources : tuple of Source
    source_core_var : ndarray (K, S, n_c)
        Each source's contribution to the variance of each core state.
    source_latlon : ndarray (K, S)
        Each source's contribution to cov(lat, lon).
    source_own_var : ndarray (K, S)
        Each source's contribution to the variance of its own state.
    elapsed_s : float
    steps : int
        Internal steps taken.
    """

    time: np.ndarray
    model: ErrorModel
    lat: np.ndarray
    alt: np.ndarray
    core_cov: np.ndarray
    state_var: np.ndarray
    sources: tuple[Source, ...]
    source_core_var: np.ndarray | None
    source_latlon: np.ndarray | None
    source_own_var: np.ndarray | None
    elapsed_s: float
    steps: int


def internal_grid(flight, times: np.ndarray, max_step: float, max_angle: float) -> np.ndarray:
    """Internal step times: outputs, phase boundaries, bounded steps."""
    edges = {0.0, float(flight.duration)}
    edges.update(float(t) for t in times)
    limits = []
    for phase in flight.phases:
        edges.add(phase.t0)
        edges.add(phase.t1)
        tau = np.linspace(0.0, phase.t1 - phase.t0, 5)
        kin = phase.kinematics(tau)
        rate = np.max(np.abs(kin.heading_rate) + np.abs(kin.pitch_rate) + np.abs(kin.roll_rate))
        limits.append((phase.t0, phase.t1, min(max_step, max_angle / rate) if rate > 0
                       else max_step))
    grid = np.array(sorted(edges))
    grid = grid[np.concatenate([[True], np.diff(grid) > 1e-9])]
    starts = np.array([lim[0] for lim in limits])
    step_limit = np.array([lim[2] for lim in limits])
    mids = 0.5 * (grid[:-1] + grid[1:])
    phase = np.clip(np.searchsorted(starts, mids, side="right") - 1, 0, len(limits) - 1)
    length = np.diff(grid)
    pieces = np.maximum(1, np.ceil(length / step_limit[phase] - 1e-9).astype(int))
    # interval k contributes grid[k] + length_k * (1..pieces_k) / pieces_k
    owner = np.repeat(np.arange(length.size), pieces)
    within = np.arange(owner.size) - np.repeat(np.cumsum(pieces) - pieces, pieces) + 1
    full = np.concatenate([grid[:1], grid[owner] + length[owner] * within / pieces[owner]])
    full[-1] = grid[-1]
    return full


def _initial_state(model: ErrorModel, maps, sources, start=None):
    """P0 (n x n), each single-state source's initial (P_cc, p_cs, p_ss) and
    a square root R (nc + 1, K) of its joint covariance [[P_cc, p_cs],
    [p_cs', p_ss]] = R R' (:func:`covins.covariance._recursion.source_factors`),
    each block source's (P_cc (nc, nc), P_cs (nc, m), p_ss (m,)), the
    random-phase unit responses' start (None without), and which sources
    have no such root (a start-value fluctuation: they take the full recursion).

    A source j starts with sigma_j^2 sum_k w_k t_k t_k' (t_k = T_k e_j) over the
    alignment maps ``maps`` = (T, w) (:func:`covins.models.alignment.alignment_maps`
    at the flight's start), so the sources add up to P0 also for a random heading; a
    block source with the sum of that over its states. With random-phase
    vibration in the core coupling, ``start`` (:class:`covins.vibration.start_value.StartValue`)
    adds the slow state's start value: its mean and its regression on the
    random states to the maps, its fluctuation sigma_j^2 C_j to P_cc
    (:func:`covins.vibration.start_value.start_entries`); a root of C_j from
    its eigenvectors would smear the rounding of its largest entries into the
    small ones, so those sources are not factored. Last, the start entries
    themselves (None without a start value).
    """
    T, weights = maps                               # P0 and the sources share them
    nc, n = model.n_core, model.layout.size
    sigma2_all = model.layout.initial_variances
    fluct, responses, entries = np.zeros((n, nc, nc)), None, None
    if start is not None:
        from covins.vibration.random_phase import random_phase_terms
        from covins.vibration.start_value import start_entries

        entries = start_entries(model, start, random_phase_terms(model), T, weights)
        T = T.copy()
        T[:, :nc] += entries.shift
        for q, (_, beta) in entries.regression.items():
            T[:, :nc, q] += beta
        fluct, responses = entries.fluctuation, entries.responses
    P0 = covariance_from_maps(model, T, weights)
    P0[:nc, :nc] += np.einsum("i,ijk->jk", sigma2_all, fluct)
    S = len(sources)
    p_cc = np.zeros((S, nc, nc))
    p_cs = np.zeros((S, nc))
    p_ss = np.zeros(S)
    roots = np.zeros((S, nc + 1, weights.size))
    unfactored = np.zeros(S, dtype=bool)
    blocks = []
    for i, src in enumerate(sources):
        if src.kind == "block":
            k = np.arange(src.index, src.index + src.size)
            sigma2 = sigma2_all[k]
            t = T[:, :nc, k]                                       # (K, nc, m)
            blocks.append((np.einsum("m,k,kim,kjm->ij", sigma2, weights, t, t)
                           + np.einsum("m,mij->ij", sigma2, fluct[k]),
                           sigma2 * np.einsum("k,kim->im", weights, t), sigma2))
        if src.kind != "initial":
            continue
        sigma2 = sigma2_all[src.index]
        t = T[:, :nc, src.index]                                   # (K, nc)
        c = sigma2 * fluct[src.index]
        p_cc[i] = sigma2 * np.einsum("k,ki,kj->ij", weights, t, t) + c
        roots[i, :nc] = np.sqrt(sigma2 * weights) * t.T
        unfactored[i] = np.any(c != 0)
        if src.index >= nc:
            p_cs[i] = sigma2 * weights @ t
            p_ss[i] = sigma2
            roots[i, nc] = np.sqrt(sigma2 * weights)
    return P0, p_cc, p_cs, p_ss, roots, blocks, responses, unfactored, entries


def _live_blocks(model: ErrorModel) -> ErrorModel:
    """The model without the blocks none of whose states can carry variance
    (every sigma0 and noise zero): sensor states are driven by their own noise
    only, so such states stay exactly zero and add nothing to any other state."""
    blocks = tuple(b for b in model.blocks if any(s.sigma0 > 0 or s.noise > 0 for s in b.states))
    return model if len(blocks) == len(model.blocks) else replace(model, blocks=blocks)


def _in_full_layout(result: CovarianceResult, model: ErrorModel) -> CovarianceResult:
    """A result of :func:`_live_blocks`'s model put back into ``model``'s layout
    (the dropped states' variances zero, the sources indexed in the full layout)."""
    keep = np.array([model.layout.index(name) for name in result.model.layout.names])
    state_var = np.zeros((result.time.size, model.layout.size))
    state_var[:, keep] = result.state_var
    sources = tuple(replace(s, index=model.layout.index(s.state)) for s in result.sources)
    return replace(result, model=model, state_var=state_var, sources=sources)


def propagate(model: ErrorModel, flight, times, *, max_step: float = 5.0,
              max_angle: float = 0.05, budget: bool = True, chunk: int = 1024,
              progress=None, compiled: bool = True, judge_rows=None) -> CovarianceResult:
    """Propagate the covariance of ``model`` along ``flight``, reporting at ``times``.

    Parameters
    ----------
    model : ErrorModel
    flight : covins.profile.Flight
    times : array_like
        Increasing output times in [0, flight.duration], s.
    max_step : float
        Longest internal step, s (shortened so that no Markov state decays by
        more than exp(-0.25) in one step). Blocks whose states all have zero
        sigma and noise are left out of the propagation (they stay zero; their
        variances are reported as zeros) and do not shorten it.
    max_angle : float
        Largest heading + pitch + roll change in one step, rad (keeps the
        Magnus error small where the sensor axes turn).
    budget : bool
        Also propagate every source separately.
    chunk : int
        Steps discretised at once (memory vs speed: each numpy call has a
        fixed cost, so fewer, longer chunks are faster until the arrays leave
        the cache; on the vibration studies 1024 against 512 takes 0.8 of
        the time, on c130a-total the same within noise).
    progress : callable, optional
        Called as progress(done_steps, total_steps).
    compiled : bool
        Use the numba kernel for the time recursion (False: its numpy twin).
    judge_rows : sequence of int, optional
        Random phases: the core states on whose variances the oscillations
        at the output times are judged against ``OUTPUT_TERMS_TOL``
        (:func:`covins.covariance.outputs.core_rows` of the outputs read;
        default every core state). The other core variances and covariances
        may then leave out more: at rest from zero errors, with the vertical
        velocity left out, the terms stop after 17 s instead of 96 s.

    Returns
    -------
    CovarianceResult
    """
    live = _live_blocks(model)
    if live is not model:          # blocks that stay zero: left out, put back as zeros
        result = propagate(live, flight, times, max_step=max_step, max_angle=max_angle,
                           budget=budget, chunk=chunk, progress=progress, compiled=compiled,
                           judge_rows=judge_rows)
        return _in_full_layout(result, model)
    start_clock = _time.perf_counter()
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size == 0 or np.any(np.diff(times) <= 0):
        raise ValueError("output times must be a non-empty increasing 1-D array")
    if times[0] < 0 or times[-1] > flight.duration + 1e-9:
        raise ValueError(f"output times must lie in [0, {flight.duration:g}] s")
    # the phi-function series of structured_step want |decay x step| <= 0.5
    speed = flight.sample(np.linspace(0.0, flight.duration, 2001)).ground_speed.max()
    rates = [1.0 / s.time_constant for s in model.layout.states
             if s.kind == "markov" and s.time_constant > 0]
    rates += [speed / s.distance for s in model.layout.states
              if s.kind == "markov" and s.distance > 0]
    if rates and max(rates) > 0:
        max_step = min(max_step, 0.25 / max(rates))
    grid = internal_grid(flight, times, max_step, max_angle)
    record = np.searchsorted(grid, times - 1e-9)
    nc, n = model.n_core, model.layout.size
    ns = n - nc
    sources = model_sources(model, tilts_are_sources=model.alignment.mode == "none")
    # random-phase vibration: the expected covariance of the oscillatory terms,
    # carried by unit responses beside the recursion (covins.vibration.random_phase),
    # and the slow state's start value (covins.vibration.start_value)
    from covins.vibration.random_phase import (advance_responses, chunk_responses,
                                               random_phase_terms, weight_matrices)
    from covins.vibration.start_value import carries_start_value, start_value

    terms = random_phase_terms(model)
    # single-state sources go through the per-source kernel; a block source
    # (kind "block") through the total's recursion on its block's slice of the
    # step operators
    single = np.array([i for i, s in enumerate(sources) if s.kind != "block"], dtype=int)
    whole = [s for s in sources if s.kind == "block"]
    whole_at = np.array([i for i, s in enumerate(sources) if s.kind == "block"], dtype=int)
    one = [sources[i] for i in single]
    src_state = np.array([s.index - nc if s.index >= nc else ns for s in one], dtype=int)
    src_noise = np.array([s.kind == "noise" for s in one], dtype=bool)
    K, S = times.size, len(sources)
    out_cc = np.empty((K, nc, nc))
    out_ss = np.empty((K, ns))
    b_core = np.empty((K, S, nc))
    b_latlon = np.empty((K, S))
    b_own = np.empty((K, S))
    block_noisy = [np.array([k - nc for k in range(b.index, b.index + b.size)
                             if has_noise(model.layout.states[k])], dtype=int) for b in whole]
    noise_states = np.array(sorted({s.index - nc for s in one if s.kind == "noise"}
                                   .union(*(set(j.tolist()) for j in block_noisy))), dtype=int)
    noise_src = np.nonzero(src_noise)[0]                  # sources that are noises
    noise_j = src_state[noise_src]                        # their states (into s)
    # q_cc slots: one per noisy state outside the blocks, then one per block with noise
    together = [j for j in block_noisy if j.size]
    alone = np.setdiff1d(noise_states, np.concatenate([np.zeros(0, int)] + together))
    noise_k = np.searchsorted(alone, noise_j)             # their slots in q_cc
    block_slots, k = [], alone.size
    for j in block_noisy:
        block_slots.append(np.arange(k, k + (j.size > 0)))
        k += j.size > 0
    block_cols = [slice(b.index - nc, b.index - nc + b.size) for b in whole]
    white_states = np.array([k - nc for k, s in enumerate(model.layout.states)
                             if s.kind == "white" and k - nc in noise_states], dtype=int)
    own_core = np.array([min(s.index, nc - 1) for s in one], dtype=int)
    kernel = advance if compiled else advance_numpy
    steps = grid.size - 1

    def outputs_in(lo: int, hi: int) -> np.ndarray:
        """The outputs recorded within steps lo..hi - 1 (after local step record - lo - 1;
        an output at t = 0 is the initial state, recorded above)."""
        return np.nonzero((record >= lo + 1) & (record <= hi))[0]

    def discretise(lo: int):
        hi = min(steps, lo + chunk)
        t0, h = grid[lo:hi], np.diff(grid[lo:hi + 1])
        d1 = model.drive(flight.sample(t0 + GAUSS2[0] * h))
        d2 = model.drive(flight.sample(t0 + GAUSS2[1] * h))
        m1, m2 = model.evaluate(d1), model.evaluate(d2)
        if model.vibration_tones is not None and model.vibration_core:   # f^n x tilt sculling
            from covins.vibration.oscillatory import sculling_couplings

            s1, s2 = sculling_couplings(model, (d1, d2), (m1.core, m2.core),
                                        (GAUSS2[1] - GAUSS2[0]) * h)
            m1, m2 = replace(m1, coupling=m1.coupling + s1), replace(m2, coupling=m2.coupling + s2)
        if model.vibration_sculling is not None and model.vibration_random is not None:
            # random phases: the mean sculling drift and the sculling states
            from covins.vibration.sculling import mean_sculling_couplings, sculling_columns

            s1, s2 = mean_sculling_couplings(model, (d1, d2), (m1.core, m2.core),
                                             (GAUSS2[1] - GAUSS2[0]) * h)
            m1 = replace(m1, coupling=m1.coupling + s1 + sculling_columns(model, d1))
            m2 = replace(m2, coupling=m2.coupling + s2 + sculling_columns(model, d2))
        ops = structured_step(h, m1.core, m2.core, m1.coupling, m2.coupling, m1.decay,
                              m2.decay, m1.noise[:, nc:], m2.noise[:, nc:], noise_states,
                              white=white_states, together=together)
        if model.vibration_tones is not None:   # fixed phases: the oscillatory terms
            from covins.vibration.oscillatory import fixed_phase_step

            ops = fixed_phase_step(model, flight, t0, h, ops, white_states)
        responses = None
        if terms is not None:
            responses = chunk_responses(model, terms, flight, t0, h, ops.phi_a,
                                        record[outputs_in(lo, hi)] - lo - 1, weights)
        return hi, ops, responses

    # discretisation (numpy, vectorised) of the next chunk runs in a worker thread
    # while the recursion of this one runs here: numpy and the kernel release the GIL
    # (one BLAS thread: the products are small and batched, and two threads of
    # our own already share the cores); while the first chunks are discretised,
    # the random-phase start value and the recursion's initial state from it
    # are formed here, after the structure of the output-time oscillations
    # (whose groups the start value's entries are summed into)
    maps = alignment_maps(model, flight.sample(np.array([0.0])))
    with threadpool_limits(limits=1, user_api="blas"), ThreadPoolExecutor(max_workers=2) as pool:
        base = _initial_state(model, maps, sources)          # the state at t = 0
        if terms is not None:
            weights = weight_matrices(terms, np.diag(base[0])[nc:][terms.affected])
            src_of = {int(j): i for i, j in enumerate(src_state) if not src_noise[i]}
            aff_src = np.array([src_of.get(int(j), -1) for j in terms.affected])
        pending = [pool.submit(discretise, lo) for lo in range(0, steps, chunk)[:2]]
        skeleton, initial = None, base
        if terms is not None and model.vibration_sculling is not None:   # the core coupling too
            if OUTPUT_TERMS_TOL is not None and carries_start_value(model):
                from covins.vibration.output_oscillations import start_groups, window_skeleton

                skeleton = window_skeleton(model, terms)
            # the recursion's initial state: the slow state's start
            start = start_value(model, flight, terms,
                                None if skeleton is None else start_groups(skeleton))
            if start is not None:
                initial = _initial_state(model, maps, sources, start)
        P0, src_cc, src_cs, src_ss, roots, block_state, J0, unfactored, entries = initial
        src_cc, src_cs, src_ss, roots = (src_cc[single], src_cs[single], src_ss[single],
                                         roots[single])
        p_cc, p_cs, p_ss = P0[:nc, :nc].copy(), P0[:nc, nc:].copy(), np.diag(P0)[nc:].copy()
        src = (src_cc, src_cs, src_ss, src_state, noise_src, noise_j, noise_k, own_core,
               *source_factors(roots, src_noise | unfactored[single]))
        if terms is not None:
            J = np.zeros((nc, 2 * terms.n_columns)) if J0 is None else J0.copy()
        window = None           # random phases, the core coupling: the output-time oscillations
        if entries is not None and OUTPUT_TERMS_TOL is not None:
            from covins.vibration.output_oscillations import OutputWindow

            window = OutputWindow(model, flight, terms, entries,
                                  sources if budget else None, single, OUTPUT_TERMS_TOL,
                                  np.arange(nc) if judge_rows is None else judge_rows, p_cs,
                                  skeleton)
        if record[0] == 0:          # output at t = 0: the initial state
            P00, at0_cc, _, at0_ss, _, at0_blocks, _, _, _ = base
            at0_cc, at0_ss = at0_cc[single], at0_ss[single]
            out_cc[0], out_ss[0] = P00[:nc, :nc], np.diag(P00)[nc:]
            b_core[0, single] = np.diagonal(at0_cc, axis1=1, axis2=2)
            b_latlon[0, single] = at0_cc[:, 1, 0]
            b_own[0, single] = np.where(src_state == ns,
                                        at0_cc[np.arange(single.size), own_core, own_core],
                                        at0_ss)
            for i, (b_cc, _, b_ss) in zip(whole_at, at0_blocks):
                b_core[0, i], b_latlon[0, i] = np.diagonal(b_cc), b_cc[1, 0]
                b_own[0, i] = b_ss.sum()
        for lo in range(0, steps, chunk):
            hi, ops, responses = pending.pop(0).result()
            ahead = lo + 2 * chunk
            if ahead < steps:
                pending.append(pool.submit(discretise, ahead))
            sel = outputs_in(lo, hi)
            local = record[sel] - lo - 1                  # the local step of each record
            rec_cc, rec_ss = np.empty((sel.size, nc, nc)), np.empty((sel.size, ns))
            S1 = single.size
            rec_diag, rec_ll, rec_own = (np.empty((sel.size, S1, nc)), np.empty((sel.size, S1)),
                                         np.empty((sel.size, S1)))
            block_rec = [(np.empty((sel.size, nc, nc)), np.empty((sel.size, c.stop - c.start)))
                         for c in (block_cols if budget else ())]
            extra_diag, extra_ll = np.zeros((sel.size, S, nc)), np.zeros((sel.size, S))
            if terms is not None:
                if window is not None:                    # for the responses at the records
                    window.responses = (J.copy(), responses)
                dP, d_diag, d_ll = advance_responses(J, terms, responses, weights)

            def run(a: int, b: int, r0: int, r1: int):
                """The recursion over local steps a..b-1, recording r0..r1-1."""
                if b <= a:
                    return
                steps_ab = local[r0:r1] - a
                kernel(ops.phi_a[a:b], ops.phi_b[a:b], ops.phi_d[a:b], ops.q_cc[a:b],
                       ops.q_cs[a:b], ops.q_ss[a:b], (p_cc, p_cs, p_ss), src if budget else None,
                       (steps_ab, rec_cc[r0:r1], rec_ss[r0:r1], rec_diag[r0:r1], rec_ll[r0:r1],
                        rec_own[r0:r1]))
                for state, cols, slots, (b_cc, b_ss) in zip(block_state if budget else (),
                                                            block_cols, block_slots, block_rec):
                    # a block source: the total's recursion with only its states
                    kernel(ops.phi_a[a:b], ops.phi_b[a:b, :, cols], ops.phi_d[a:b, cols],
                           ops.q_cc[a:b, slots], ops.q_cs[a:b, :, cols], ops.q_ss[a:b, cols],
                           state, None, (steps_ab, b_cc[r0:r1], b_ss[r0:r1], None, None, None))

            done, at = 0, 0                               # records and steps done
            while window is not None and done < sel.size:
                # random phases: the oscillations at the outputs while they matter
                batch = range(done, min(sel.size, done + window.batch_size()))
                for r in batch:
                    window.advance_to(ops, at, local[r] + 1)
                    run(at, local[r] + 1, r, r + 1)
                    at = local[r] + 1
                    window.snapshot(r, p_cc, p_cs, p_ss, src if budget else None,
                                    block_state if budget else (), compiled)
                part = slice(batch[0], batch[-1] + 1)
                w_cc, w_diag, w_ll = window.terms(
                    times[sel[part]], batch,
                    np.diagonal(rec_cc[part] + dP[part], axis1=1, axis2=2))
                rec_cc[part] += w_cc
                if budget:
                    extra_diag[part] += w_diag
                    extra_ll[part] += w_ll
                done = batch[-1] + 1
                if window.stage == 3:
                    window = None                         # below the tolerance: done
            if window is not None:
                window.advance_to(ops, at, hi - lo)
            run(at, hi - lo, done, sel.size)
            if terms is not None:
                rec_cc += dP
                if budget:
                    has = aff_src >= 0
                    rec_diag[:, aff_src[has]] += d_diag[:, has]
                    rec_ll[:, aff_src[has]] += d_ll[:, has]
            if sel.size:
                span = slice(sel[0], sel[-1] + 1)         # outputs are in time order
                out_cc[span], out_ss[span] = rec_cc, rec_ss
                if budget:
                    b_core[span, single], b_latlon[span, single] = rec_diag, rec_ll
                    b_own[span, single] = rec_own
                    for i, (b_cc, b_ss) in zip(whole_at, block_rec):
                        b_core[span, i] = np.diagonal(b_cc, axis1=1, axis2=2)
                        b_latlon[span, i], b_own[span, i] = b_cc[:, 1, 0], b_ss.sum(axis=1)
                    b_core[span] += extra_diag
                    b_latlon[span] += extra_ll
            if progress is not None:
                progress(hi, steps)
    out_var = np.concatenate([np.diagonal(out_cc, axis1=1, axis2=2), out_ss], axis=1)
    if not budget:
        b_core = b_latlon = b_own = None
    at = flight.sample(times)
    return CovarianceResult(times, model, at.lat, at.alt, out_cc, out_var, sources,
                            b_core, b_latlon, b_own, _time.perf_counter() - start_clock, steps)
