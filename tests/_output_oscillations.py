"""Reference: the oscillations at the output times under uniform phases, from
the propagator's own carried state (a closure check of that state).

With fixed phases x_c = (I + Y) x_slow + Z s; random phases carry x_slow
(its phase-free part X_0, the random states z_q = s_j p_q(alpha) for the
zero-frequency monomials, the unit responses' transients, the start value's
uncorrelated rest) and the responses' oscillation y, but not, at the output
times, Y x_slow nor the W, V parts of Z (docs/vibration.md). Written per
phase monomial n, the missing covariance is, for independent uniform phases,

    sum_n 2 Re[C_n P E_n^H + E_n P C_n^H + E_n P E_n^H]

with C_n the carried terms on n (the responses J_c amp, the random states'
responses p_q,n R_q, R_q = P_cz / Var z_q, the start rest Phi(t, 0) c_n), E_n
the missing ones (Y_p times the transients and the random states'
responses, V_p, W), plus on the single monomials the terms of Y_p X_0, which
need P_sx = E[s X_0'] (the recursion's P_cs) and Cov(X_0) (P_cc less the
random states' part). It is formed here by brute bookkeeping, one output at a
time, from the state read out of the recursion after every step (chunk = 1),
so that carried state plus these terms must equal the exact phase average of
fixed-phase runs: a check of every carried part at the level of the terms
they leave to the output times, not of a fast method.
"""

from __future__ import annotations

import numpy as np

import covins.covariance.propagate as propagate_module
import covins.vibration.random_phase as random_phase
import covins.vibration.start_value as sv
from covins.models.alignment import alignment_maps
from covins.models.core import core_dynamics


def _canonical_key(m: np.ndarray, x: np.ndarray):
    nz = np.flatnonzero(m)
    if nz.size and m[nz[0]] < 0:
        return tuple((-m).tolist()), np.conj(x)
    return tuple(m.tolist()), x


def _collect(entries, nc: int, n: int) -> dict:
    """(monomial, column, coefficient) entries -> {canonical monomial: (n_c, n)}."""
    out: dict = {}
    for m, c, x in entries:
        key, x = _canonical_key(np.asarray(m), x)
        out.setdefault(key, np.zeros((nc, n), complex))[:, c] += x
    return out


def with_output_oscillations(model, flight, times, terms_only: bool = False, **kw) -> np.ndarray:
    """Core covariances (len(times), n_c, n_c) of a uniform-phase model at the
    whole-second ``times``: the propagator's carried state (its own output-time
    terms left out) plus the output-time oscillations formed here (only
    those with ``terms_only``)."""
    model = propagate_module._live_blocks(model)
    nc, n = model.n_core, model.layout.size
    env = model.vibration_random
    terms = random_phase.random_phase_terms(model)
    states, responses, transitions = [], [], []
    advance, advance_responses = propagate_module.advance, random_phase.advance_responses

    def spy(*args):
        advance(*args)
        if args[7] is not None:                   # the total's recursion (with the sources)
            states.append((args[6][0].copy(), args[6][1].copy()))
            transitions.append(args[0][0].copy())

    def spy_responses(J, *args):
        out = advance_responses(J, *args)
        responses.append(J.copy())
        return out

    every = np.arange(1.0, float(np.max(times)) + 0.5)
    tol = propagate_module.OUTPUT_TERMS_TOL
    propagate_module.advance, random_phase.advance_responses = spy, spy_responses
    propagate_module.OUTPUT_TERMS_TOL = None
    try:
        result = propagate_module.propagate(model, flight, every, chunk=1, max_step=1.0, **kw)
    finally:
        propagate_module.advance, random_phase.advance_responses = advance, advance_responses
        propagate_module.OUTPUT_TERMS_TOL = tol
    grid = propagate_module.internal_grid(flight, every, 1.0, kw.get("max_angle", 0.05))
    phi0 = [np.eye(nc)]
    for phi in transitions:
        phi0.append(phi @ phi0[-1])

    T, weights = alignment_maps(model, flight.sample(np.array([0.0])))
    tbar = np.einsum("k,kij->ij", weights, T[:, :nc])
    start = sv.start_value(model, flight, terms)
    rest = (sv.start_entries(model, start, terms, T, weights).rest if start is not None
            else ((), (), ()))
    K = np.asarray(env.frequency).size
    P, M = 3 * K, terms.n_columns
    sigma2 = np.array([s.sigma0 ** 2 for s in model.layout.states])
    randoms = sv._random_states(model)
    monomials = list(zip(*sv._response_monomials(model, terms)))   # (column, monomial, amp, state)
    Pss = np.diag(sigma2)
    plain = np.array([c for c in range(nc, n) if c not in randoms])
    out = []
    for t_out in times:
        k = int(np.searchsorted(grid, t_out - 1e-9)) - 1          # the step that ends there
        p_cc, p_cs = states[k]
        J = responses[k][:, :M] + 1j * responses[k][:, M:]
        t = np.array([t_out])
        drive = model.drive(flight.sample(t))
        A = core_dynamics(drive, model.earth, model.baro)
        f, nu, Y, V = sv._tone_parts(model, drive, A, env)
        f, Y, V = f[0], Y[0], V[0]
        a1, a2 = A[0][:, 3:6], (A[0] @ A[0])[:, 3:6]
        y, inverse = random_phase.slaved_responses(model, terms, flight, t - 1.0, np.array([1.0]))
        transient = J - (y[inverse[1]][:, :M] + 1j * y[inverse[1]][:, M:])
        R = {q: p_cs[:, q - nc] / sigma2[q] for q in randoms}
        carried, missing = [], []
        for c, m, amp, state in monomials:
            carried.append((m, state, amp * J[:, c]))
            for sign in (1, -1):                          # Y times the transients
                Ys = Y if sign > 0 else np.conj(Y)
                for p in range(P):
                    missing.append((sign * sv._unit(P, p) + m, state,
                                    Ys[p][:, 6:9] @ (amp * transient[6:9, c])))
        for q, (j, poly) in randoms.items():
            for m, pc in poly.items():
                m = np.array(m)
                nz = np.flatnonzero(m)
                if nz.size and m[nz[0]] > 0:              # each pair +-m once
                    carried.append((m, j, pc * R[q]))
                for p in range(P):                        # Y times the random states' responses
                    missing.append((sv._unit(P, p) + m, j, Y[p][:, 6:9] @ (pc * R[q])[6:9]))
        for c in np.nonzero(np.any(V != 0, axis=(0, 1)))[0]:          # V
            if nc + c in randoms:
                j, poly = randoms[nc + c]
                for m, pc in poly.items():
                    for p in range(P):
                        missing.append((sv._unit(P, p) + np.array(m), j, V[p][:, c] * pc))
            else:
                for p in range(P):
                    missing.append((sv._unit(P, p), nc + c, V[p][:, c]))
        xe, xh, xc, X = sv._tilt_monomials(model, drive, A, env)              # W
        X = X[0]
        phasor = np.exp(1j * xh * t_out)
        for sign in (1, -1):
            Xs = X * phasor[:, None] if sign > 0 else np.conj(X * phasor[:, None])
            for p in range(P):
                for r in range(xe.shape[0]):
                    mu = nu[p] + sign * xh[r]
                    if abs(mu) < 1e-9 * nu.max():
                        continue
                    jm = 1j * mu
                    cr = np.cross(f[p], Xs[r])
                    w = a1 @ (cr / jm**2) + a2 @ (cr / jm**3)
                    w[3:6] += cr / jm
                    missing.append((sv._unit(P, p) + sign * xe[r], xc[r], w))
        start_rest = [(m, c, phi0[k + 1] @ x) for m, c, x in zip(*rest)]
        Cd, Ed, Rd = (_collect(e, nc, n) for e in (carried, missing, start_rest))
        Pxs = np.zeros((nc, n))                              # E[X_0 x_o']
        Pxs[:, plain] = p_cs[:, plain - nc]
        Pxs[:, :nc] = phi0[k + 1] @ tbar[:, :nc] * sigma2[:nc]   # the initial core errors
        P00 = p_cc - sum(np.outer(R[q], R[q]) * sigma2[q] for q in randoms)
        zero = tuple([0] * P)
        dP = np.zeros((nc, nc))
        none = np.zeros((nc, n), complex)
        for key in set(Cd) | set(Ed):
            C, E = Cd.get(key, none) + Rd.get(key, none), Ed.get(key, none)
            if key == zero:
                D0 = 2 * E.real
                dP += D0 @ Pxs.T + Pxs @ D0.T + D0 @ Pss @ D0.T
                continue
            dP += 2 * (C @ Pss @ E.conj().T + E @ Pss @ C.conj().T + E @ Pss @ E.conj().T).real
        for p in range(P):                                   # Y_p X_0 on e_p
            key = tuple(sv._unit(P, p).tolist())
            C, E = Cd.get(key, none) + Rd.get(key, none), Ed.get(key, none)
            Yp = Y[p]
            dP += 2 * (C @ Pxs.T @ Yp.conj().T + E @ Pxs.T @ Yp.conj().T).real
            dP += 2 * (Yp @ Pxs @ C.conj().T + Yp @ Pxs @ E.conj().T).real
            dP += 2 * (Yp @ P00 @ Yp.conj().T).real
        out.append(dP if terms_only else result.core_cov[int(round(t_out)) - 1] + dP)
    return np.array(out)
