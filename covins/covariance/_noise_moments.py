"""The noise moments of a step: q_cs and q_cc from the impulse responses at the nodes.

For a noisy state j of :func:`covins.covariance.discretize.structured_step`
the response at the step's end to a unit impulse the fraction s_m of the
step before it is c_j(s_m) = sum_i coef_i(s_m) w_i, w_i = Omega_a^i omega_b[:, j]
(the coefficients shared by the states of one decay), or, where A, b or d
vary within the step, the sub-interval form given directly. With the
quadrature weights u_jm = w_m h q_j(s_m) and v_jm = u_jm e^{E_j(s_m)},

    q_cs[:, j] = sum_m v_jm c_j(s_m),
    q_cc[slot_j] += sum_m u_jm c_j(s_m) c_j(s_m)'      (states of a slot summed).

:func:`noise_moments` is compiled by numba (it keeps each c_j(s_m) in cache
instead of forming the (N, k, n_c, M) array and its transposes: 0.4 of the
time of the numpy form on the diffusing c130a-vibration chunks);
:func:`noise_moments_numpy` is the same in numpy, the reference the tests
compare the kernel with.
"""

from __future__ import annotations

import numpy as np

try:  # numba compiles the kernel; without it the numpy twin runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["noise_moments", "noise_moments_numpy"]


def noise_moments_numpy(w, column, coef, group, override, c_override, u, v, slot, slots):
    """q_cs (N, n_c, k) and q_cc (N, slots, n_c, n_c) of the k noisy states.

    Parameters
    ----------
    w : ndarray (N, K, T + 1, n_c)
        w_i = Omega_a^i omega_b of the K columns kept (the noisy ones among them).
    column, group, slot : ndarray (k,) of int
        Per noisy state: its column in w, its decay group in coef, its q_cc slot.
    coef : ndarray (N, G, T + 1, M)
        coef_i(s_m) per decay group.
    override : ndarray (N,) of int
        -1, or the row of c_override that replaces the step's responses.
    c_override : ndarray (V, k, n_c, M)
        Sub-interval responses of the steps that vary.
    u, v : ndarray (N, k, M)
        The weights of q_cc and q_cs.
    slots : int
    """
    c = np.swapaxes(w[:, column], -1, -2) @ coef[:, group]               # (N, k, nc, M)
    varying = np.nonzero(override >= 0)[0]
    c[varying] = c_override[override[varying]]
    q_cs = np.swapaxes((c @ v[..., None])[..., 0], 1, 2)
    n, k, nc, _ = c.shape
    q_cc = np.zeros((n, slots, nc, nc))
    for j in range(k):
        q_cc[:, slot[j]] += (c[:, j] * u[:, j, None, :]) @ np.swapaxes(c[:, j], -1, -2)
    return q_cs, q_cc


def _moments_loop(w, column, coef, group, override, c_override, u, v, slot, q_cs, q_cc):
    n, k, nc = w.shape[0], column.size, w.shape[3]
    terms, nodes = coef.shape[2], coef.shape[3]
    c = np.empty((nodes, nc))                  # c_j(s_m) as rows: the inner loops run over n_c
    acc = np.empty((nc, nc))
    for s in range(n):
        for j in range(k):
            if override[s] >= 0:
                for a in range(nc):
                    for m in range(nodes):
                        c[m, a] = c_override[override[s], j, a, m]
            else:
                col, g = column[j], group[j]
                for m in range(nodes):
                    x = coef[s, g, 0, m]
                    for a in range(nc):
                        c[m, a] = x * w[s, col, 0, a]
                for i in range(1, terms):
                    for m in range(nodes):
                        x = coef[s, g, i, m]
                        for a in range(nc):
                            c[m, a] += x * w[s, col, i, a]
            for a in range(nc):
                q_cs[s, a, j] = 0.0
            acc[:, :] = 0.0
            for m in range(nodes):
                for a in range(nc):
                    q_cs[s, a, j] += v[s, j, m] * c[m, a]
                    x = u[s, j, m] * c[m, a]
                    for b in range(nc):
                        acc[a, b] += x * c[m, b]
            q = slot[j]
            for a in range(nc):
                for b in range(nc):
                    q_cc[s, q, a, b] += acc[a, b]


# reassociation and contraction let LLVM vectorise over n_c (the same to rounding as the twin)
_compiled = (njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})(_moments_loop)
             if njit is not None else None)


def noise_moments(w, column, coef, group, override, c_override, u, v, slot, slots):
    """:func:`noise_moments_numpy`, compiled (the same arguments and results)."""
    if _compiled is None:  # pragma: no cover
        return noise_moments_numpy(w, column, coef, group, override, c_override, u, v, slot,
                                   slots)
    n, nc = w.shape[0], w.shape[3]
    q_cs = np.empty((n, nc, column.size))
    q_cc = np.zeros((n, slots, nc, nc))
    _compiled(np.ascontiguousarray(w), column.astype(np.int64), np.ascontiguousarray(coef),
              group.astype(np.int64), override.astype(np.int64),
              np.ascontiguousarray(c_override), np.ascontiguousarray(u),
              np.ascontiguousarray(v), slot.astype(np.int64), q_cs, q_cc)
    return q_cs, q_cc
