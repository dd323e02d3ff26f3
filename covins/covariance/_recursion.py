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

A source without noise (an initial uncertainty) has no Qd: its joint
covariance with its state, P_j = [[P_cc, p_cs], [p_cs', p_ss]], evolves as
M P_j M' with M = [[a, b], [0, d]], so from a factor P_j(0) = L L' (rank r,
:func:`source_factors`; 1 to 3 for the sources of the SIGN-III model after a
ground alignment over a uniform heading) it stays L L' with L+ = M L: r
products of a 9 x 9 matrix and a vector per step instead of the two
9 x 9 x 9 products of a P a'. The compiled kernel carries those sources so; the numpy twin
carries every source in full, and the tests compare the two.
"""

from __future__ import annotations

import numpy as np

try:  # numba compiles the kernel; without it the numpy twin runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["advance", "advance_numpy", "source_factors", "source_core_covariances"]

#: A factor must give every variance of a source's initial covariance to this relative accuracy.
_FACTOR_TOL = 1e-13
#: Sources of higher rank than this take the full recursion.
_MAX_RANK = 4


def source_factors(roots, noisy):
    """Compact factors L (S, n_c + 1, r) of the single-state sources' initial
    joint covariances and their ranks (S,): 0 for a source that takes the
    full recursion (a noise, or one no factor of rank <= ``_MAX_RANK`` gives).

    ``roots`` (S, n_c + 1, K) are exact square roots, P_j(0) = R R' (for an
    alignment over K headings, sigma sqrt(w_k) [t_k; 1], t_k the source's
    column of the k-th alignment map; the state row zero for a core source).
    With R = U s V' (SVD), L = R V_r on the r leading right singular vectors:
    a zero row of R stays exactly zero and every row keeps its own relative
    accuracy (U_r s_r would smear the rounding of the largest rows into the
    small ones: an initial error of 1e-17 of the sculling states' sigma in
    the core rows, 1e-11 of their longitude variance after 30 s). r is the
    least rank, from the singular values above 1e-13 of the largest up, for
    which every diagonal element of L L' is that of R R' to ``_FACTOR_TOL``
    (a small row that lives in a dropped direction would fail it).
    """
    S, n, _ = roots.shape
    factor = np.zeros((S, n, _MAX_RANK))
    rank = np.zeros(S, dtype=np.int64)
    for i in np.nonzero(~np.asarray(noisy, bool))[0]:
        R = roots[i]
        _, sv, vt = np.linalg.svd(R, full_matrices=False)
        if not sv.size or sv[0] <= 0:
            continue
        want = np.einsum("ij,ij->i", R, R)
        for r in range(max(1, int(np.sum(sv > 1e-13 * sv[0]))), min(_MAX_RANK, sv.size) + 1):
            L = R @ vt[:r].T
            if np.all(np.abs(np.einsum("ij,ij->i", L, L) - want) <= _FACTOR_TOL * want):
                factor[i, :, :r], rank[i] = L, r
                break
    return factor[:, :, :max(1, int(rank.max(initial=0)))].copy(), rank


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
        the core index of a core source, factor (S, nc + 1, r) and rank (S,) of
        :func:`source_factors`), updated in place. The twin propagates every
        source in full and leaves the factors alone.
    record : tuple
        (steps (R,) local step indices after which to record, out_cc (R, nc, nc),
        out_ss (R, ns), out_diag (R, S, nc), out_latlon (R, S), out_own (R, S)).
    """
    p_cc, p_cs, p_ss = state
    steps, out_cc, out_ss, out_diag, out_latlon, out_own = record
    r = 0
    if sources is not None:
        src_cc, src_cs, src_ss, src_state, noise_src, noise_j, noise_k, own_core = sources[:8]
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
                    factor, rank, steps, out_cc, out_ss, out_diag, out_latlon, out_own):
    """Loop form of :func:`advance_numpy` for numba (explicit small-matrix products;
    the sources of nonzero ``rank`` as their factors, L+ = M L)."""
    T, nc, ns = phi_b.shape
    S = src_cc.shape[0]
    tmp = np.empty((nc, nc))
    acs = np.empty(nc)
    col = np.empty(nc)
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
                if rank[s] > 0:           # noise-free: L+ = [[a, b_j], [0, d_j]] L
                    for q in range(rank[s]):
                        for x in range(nc):
                            col[x] = factor[s, x, q]
                        for x in range(nc):
                            v = 0.0
                            for y in range(nc):
                                v += a[x, y] * col[y]
                            if j < ns:
                                v += b[x, j] * factor[s, nc, q]
                            factor[s, x, q] = v
                        if j < ns:
                            factor[s, nc, q] *= d[j]
                    continue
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
                    if rank[s] > 0:
                        own = nc if src_state[s] < ns else own_core[s]
                        for x in range(nc):
                            out_diag[r, s, x] = 0.0
                        out_latlon[r, s] = 0.0
                        out_own[r, s] = 0.0
                        for k in range(rank[s]):
                            for x in range(nc):
                                out_diag[r, s, x] += factor[s, x, k] ** 2
                            out_latlon[r, s] += factor[s, 1, k] * factor[s, 0, k]
                            out_own[r, s] += factor[s, own, k] ** 2
                        continue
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
        factor, rank = np.zeros((0, nc + 1, 1)), np.zeros(0, np.int64)
        out_diag = np.zeros((steps.size, 0, nc))
        out_latlon = out_own = np.zeros((steps.size, 0))
    else:
        src_cc, src_cs, src_ss, src_state, noise_src, noise_j, noise_k, own_core = sources[:8]
        factor, rank = sources[8:10]
        noise_of_source = np.full(src_cc.shape[0], -1, dtype=np.int64)
        noise_of_source[noise_src] = noise_k
    _compiled(np.ascontiguousarray(phi_a), np.ascontiguousarray(phi_b),
              np.ascontiguousarray(phi_d), np.ascontiguousarray(q_cc),
              np.ascontiguousarray(q_cs), np.ascontiguousarray(q_ss), p_cc, p_cs, p_ss,
              sources is not None, src_cc, src_cs, src_ss, src_state.astype(np.int64),
              noise_of_source, own_core.astype(np.int64), factor, rank.astype(np.int64),
              steps.astype(np.int64),
              out_cc, out_ss, out_diag, out_latlon, out_own)


def source_core_covariances(sources, compiled: bool) -> np.ndarray:
    """Each single-state source's core covariance (S, nc, nc) from the state
    :func:`advance` (``compiled``) or :func:`advance_numpy` left in ``sources``:
    L L' on the core rows of the factored ones (the compiled kernel carries
    those as factors only), P_cc for the others."""
    src_cc = sources[0].copy()
    if compiled:
        factor, rank = sources[8], sources[9]
        nc = src_cc.shape[1]
        f = np.nonzero(rank > 0)[0]
        src_cc[f] = np.einsum("sik,sjk->sij", factor[f, :nc], factor[f, :nc])
    return src_cc
