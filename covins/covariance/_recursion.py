"""The covariance recursion over time: a compiled kernel and its numpy twin.

The recursion P+ = Phi P Phi' + Qd is sequential in time; everything else
in the propagator is vectorised over steps. Per step, in the block structure
of :mod:`covins.covariance.propagate` (total) and per source (budget):

    P_cc+ = a P_cc a' + a P_cs b' + b P_sc a' + b diag(P_ss) b' + q_cc
    P_cs+ = (a P_cs + b diag(P_ss)) diag(d) + q_cs
    P_ss+ = d^2 P_ss + q_ss

(per source j: b is column j of phi_b, d its decay, and the noise terms only
for the noise source of state j). :func:`advance` is compiled by numba;
:func:`advance_numpy` is the same in numpy, kept as the reference the tests
compare the kernel with.
"""

from __future__ import annotations

import numpy as np

try:  # numba compiles the kernel; without it the numpy twin runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["advance", "advance_numpy"]


def advance_numpy(phi_a, phi_b, phi_d, q_cc, q_cs, q_ss, state, sources, record):
    """Advance the total and per-source covariances over the steps of one chunk.

    Parameters
    ----------
    phi_a (T, nc, nc), phi_b (T, nc, ns), phi_d (T, ns), q_cc (T, k, nc, nc),
    q_cs (T, nc, ns), q_ss (T, ns)
        Step operators of T steps (q_cc per noisy state, in ``noise_slot`` order).
    state : tuple
        (p_cc (nc, nc), p_cs (nc, ns), p_ss (ns,)) total, updated in place.
    sources : tuple or None
        (src_cc (S, nc, nc), src_cs (S, nc), src_ss (S,), src_state (S,) index into s
        or ns for none, noise_src (m,), noise_j (m,), noise_k (m,), own_core (S,)
        the core index of a core source), updated in place.
    record : tuple
        (steps (R,) local step indices after which to record, out_cc (R, nc, nc),
        out_ss (R, ns), out_diag (R, S, nc), out_latlon (R, S), out_own (R, S)).
    """
    p_cc, p_cs, p_ss = state
    steps, out_cc, out_ss, out_diag, out_latlon, out_own = record
    r = 0
    if sources is not None:
        src_cc, src_cs, src_ss, src_state, noise_src, noise_j, noise_k, own_core = sources
        is_core = src_state == phi_b.shape[2]
    for i in range(phi_a.shape[0]):
        a, b, d = phi_a[i], phi_b[i], phi_d[i]
        ab = a @ p_cs @ b.T
        new_cc = a @ p_cc @ a.T + ab + ab.T + (b * p_ss) @ b.T + q_cc[i].sum(axis=0)
        p_cc[:] = 0.5 * (new_cc + new_cc.T)
        p_cs[:] = (a @ p_cs + b * p_ss) * d + q_cs[i]
        p_ss[:] = d * d * p_ss + q_ss[i]
        if sources is not None:
            b_ext = np.concatenate([b, np.zeros((b.shape[0], 1))], axis=1)
            d_ext = np.append(d, 1.0)
            bj = b_ext[:, src_state].T
            dj = d_ext[src_state]
            acs = src_cs @ a.T
            cross = acs[:, :, None] * bj[:, None, :]
            new = (a @ src_cc @ a.T + cross + np.swapaxes(cross, 1, 2)
                   + src_ss[:, None, None] * bj[:, :, None] * bj[:, None, :])
            new[noise_src] += q_cc[i, noise_k]
            src_cc[:] = 0.5 * (new + np.swapaxes(new, 1, 2))
            src_cs[:] = (acs + bj * src_ss[:, None]) * dj[:, None]
            src_cs[noise_src] += q_cs[i][:, noise_j].T
            src_ss[:] = dj * dj * src_ss
            src_ss[noise_src] += q_ss[i, noise_j]
        while r < steps.size and steps[r] == i:
            out_cc[r] = p_cc
            out_ss[r] = p_ss
            if sources is not None:
                out_diag[r] = np.diagonal(src_cc, axis1=1, axis2=2)
                out_latlon[r] = src_cc[:, 1, 0]
                out_own[r] = np.where(is_core, src_cc[np.arange(src_ss.size), own_core, own_core],
                                      src_ss)
            r += 1


def _advance_kernel(phi_a, phi_b, phi_d, q_cc, q_cs, q_ss, p_cc, p_cs, p_ss,
                    with_sources, src_cc, src_cs, src_ss, src_state, noise_of_source, own_core,
                    steps, out_cc, out_ss, out_diag, out_latlon, out_own):
    """Loop form of :func:`advance_numpy` for numba (explicit small-matrix products)."""
    T, nc, ns = phi_b.shape
    S = src_cc.shape[0]
    tmp = np.empty((nc, nc))
    acs = np.empty(nc)
    r = 0
    for i in range(T):
        a = phi_a[i]
        b = phi_b[i]
        d = phi_d[i]
        # total: m = a p_cc a' + a p_cs b' + b p_sc a' + b diag(p_ss) b' + sum q_cc
        apc = a @ p_cc
        m = apc @ a.T
        apcs = a @ p_cs
        ab = apcs @ b.T
        bs = b * p_ss
        m += ab + ab.T + bs @ b.T
        for k in range(q_cc.shape[1]):
            m += q_cc[i, k]
        for x in range(nc):
            for y in range(nc):
                tmp[x, y] = 0.5 * (m[x, y] + m[y, x])
        p_cc[:, :] = tmp
        for x in range(nc):
            for j in range(ns):
                p_cs[x, j] = (apcs[x, j] + bs[x, j]) * d[j] + q_cs[i, x, j]
        for j in range(ns):
            p_ss[j] = d[j] * d[j] * p_ss[j] + q_ss[i, j]
        if with_sources:
            for s in range(S):
                j = src_state[s]
                c = src_cc[s]
                g = a @ c @ a.T
                for x in range(nc):
                    v = 0.0
                    for y in range(nc):
                        v += a[x, y] * src_cs[s, y]
                    acs[x] = v
                if j < ns:
                    pss = src_ss[s]
                    for x in range(nc):
                        for y in range(nc):
                            g[x, y] += acs[x] * b[y, j] + b[x, j] * acs[y] + pss * b[x, j] * b[y, j]
                    dj = d[j]
                else:
                    dj = 1.0
                k = noise_of_source[s]
                if k >= 0:
                    g += q_cc[i, k]
                for x in range(nc):
                    for y in range(nc):
                        c[x, y] = 0.5 * (g[x, y] + g[y, x])
                if j < ns:
                    for x in range(nc):
                        src_cs[s, x] = (acs[x] + b[x, j] * src_ss[s]) * dj
                        if k >= 0:
                            src_cs[s, x] += q_cs[i, x, j]
                    src_ss[s] = dj * dj * src_ss[s]
                    if k >= 0:
                        src_ss[s] += q_ss[i, j]
                else:
                    for x in range(nc):
                        src_cs[s, x] = acs[x]
        while r < steps.size and steps[r] == i:
            out_cc[r] = p_cc
            out_ss[r] = p_ss
            if with_sources:
                for s in range(S):
                    for x in range(nc):
                        out_diag[r, s, x] = src_cc[s, x, x]
                    out_latlon[r, s] = src_cc[s, 1, 0]
                    if src_state[s] < ns:
                        out_own[r, s] = src_ss[s]
                    else:
                        out_own[r, s] = src_cc[s, own_core[s], own_core[s]]
            r += 1


_compiled = njit(cache=True, nogil=True)(_advance_kernel) if njit is not None else None


def advance(phi_a, phi_b, phi_d, q_cc, q_cs, q_ss, state, sources, record):
    """Same as :func:`advance_numpy`, compiled (falls back to numpy without numba)."""
    if _compiled is None:  # pragma: no cover
        return advance_numpy(phi_a, phi_b, phi_d, q_cc, q_cs, q_ss, state, sources, record)
    p_cc, p_cs, p_ss = state
    steps, out_cc, out_ss, out_diag, out_latlon, out_own = record
    nc = p_cc.shape[0]
    if sources is None:
        src_cc, src_cs, src_ss = np.zeros((0, nc, nc)), np.zeros((0, nc)), np.zeros(0)
        src_state = noise_of_source = own_core = np.zeros(0, np.int64)
        out_diag = np.zeros((steps.size, 0, nc))
        out_latlon = out_own = np.zeros((steps.size, 0))
    else:
        src_cc, src_cs, src_ss, src_state, noise_src, noise_j, noise_k, own_core = sources
        noise_of_source = np.full(src_cc.shape[0], -1, dtype=np.int64)
        noise_of_source[noise_src] = noise_k
    _compiled(np.ascontiguousarray(phi_a), np.ascontiguousarray(phi_b),
              np.ascontiguousarray(phi_d), np.ascontiguousarray(q_cc),
              np.ascontiguousarray(q_cs), np.ascontiguousarray(q_ss), p_cc, p_cs, p_ss,
              sources is not None, src_cc, src_cs, src_ss, src_state.astype(np.int64),
              noise_of_source, own_core.astype(np.int64), steps.astype(np.int64),
              out_cc, out_ss, out_diag, out_latlon, out_own)
