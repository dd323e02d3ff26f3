"""Random phases: the sums of phase-monomial entries per group, compiled.

The start value (:mod:`covins.vibration.start_value`) and the output-time
oscillations (:mod:`covins.vibration.output_oscillations`) are sums of
entries, each a coefficient on a phase monomial e^{j m.alpha} and a sensor
state; entries of one pair +-m and state form a group (the second of a pair
conjugated). These passes form the entries as they go and add them to
their groups' sums: given values (:func:`_group_sums`), Y_p times tilt rows
(:func:`_y_sums`), the W entries of f_p x X (:func:`_w_sums`), and sums
formed earlier turned by their monomials' phasors (:func:`_turned_sums`).
Each has its numpy twin (tests/test_vibration_output_oscillations.py
checks them against each other); entries of group -1 are left out.
"""

from __future__ import annotations

import numpy as np

from covins.vibration.oscillatory import neumann_sum

try:  # numba compiles the group sums; without it the numpy forms run
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

def _w_entries(cross, inv, a1, a2):
    """The W entries sum_q A^{q-1} c / (j mu)^q, q = 1..3, of the cross
    products c = f_p x X (..., 3) with inv = 1 / (j mu) (...), a1, a2 the
    velocity columns of A and A^2: (..., n_c)."""
    c = (cross * inv[..., None])[..., None]                             # (..., 3, 1)
    return neumann_sum(a1, a2, c, c * inv[..., None, None], c * inv[..., None, None] ** 2)[..., 0]


def _group_sums_loop(values, group, flip, out):
    """out[group[e]] += values[e] (its conjugate where flip[e]): the entries'
    sums per group, a scatter over the entries (those of group -1 left out)."""
    for e in range(values.shape[0]):
        g = group[e]
        if g < 0:
            continue
        if flip[e]:
            for i in range(values.shape[1]):
                out[g, i] += values[e, i].conjugate()
        else:
            for i in range(values.shape[1]):
                out[g, i] += values[e, i]


def _group_sums_numpy(values, group, flip, out):
    values, group, flip = values[group >= 0], group[group >= 0], flip[group >= 0]
    v = np.where(flip[:, None], np.conj(values), values)
    for i in range(values.shape[1]):
        out[:, i] += (np.bincount(group, v[:, i].real, out.shape[0])
                      + 1j * np.bincount(group, v[:, i].imag, out.shape[0]))


_group_sums = (njit(cache=True, nogil=True)(_group_sums_loop) if njit is not None
               else _group_sums_numpy)


def _y_sums_loop(T, Yt, group, flip, order, Z):
    """The entries Y_p t_r (p-major: entry p N_r + r) summed into their groups,
    Z[group[e]] += (Yt[p] t_r) (conjugated where flip[e]), with ``Yt``
    (P, 3, n_c) Y_p on the tilt columns (or their conjugates), transposed,
    and ``T`` (N_r, 3) the tilt rows t_r (the transients' or rho_m's); the
    entries taken in ``order``."""
    Nr, nc = T.shape[0], Yt.shape[2]
    for e in order:
        p, r = e // Nr, e % Nr
        g = group[e]
        t0, t1, t2 = T[r, 0], T[r, 1], T[r, 2]
        for i in range(nc):
            w = t0 * Yt[p, 0, i] + t1 * Yt[p, 1, i] + t2 * Yt[p, 2, i]
            Z[g, i] += w.conjugate() if flip[e] else w


def _y_sums_numpy(T, Yt, group, flip, order, Z):
    _group_sums_numpy((T[None] @ Yt).reshape(-1, Yt.shape[2]), group, flip, Z)


_y_sums = njit(cache=True, nogil=True)(_y_sums_loop) if njit is not None else _y_sums_numpy


def _w_sums_loop(f, X, tone, row, inv, a1, a2, group, flip, order, Z):
    """The W entries summed into their groups, Z[group[l]] += w_l (conjugated
    where flip[l]), with c = f_p x X_r for the entry's tone p and tilt
    monomial r and iv = 1 / (j mu):
    w = A[:, vel] c iv^2 + (A^2)[:, vel] c iv^3, plus c iv on the velocity rows
    (a1, a2: the velocity columns of A and A^2), the entries taken in ``order``."""
    nc = a1.shape[0]
    c2, c3 = np.empty(3, dtype=np.complex128), np.empty(3, dtype=np.complex128)
    for e in order:
        fp, x = f[tone[e]], X[row[e]]
        iv = inv[e]
        iv2 = iv * iv
        iv3 = iv2 * iv
        c0 = fp[1] * x[2] - fp[2] * x[1]
        c1 = fp[2] * x[0] - fp[0] * x[2]
        cz = fp[0] * x[1] - fp[1] * x[0]
        c2[0], c2[1], c2[2] = c0 * iv2, c1 * iv2, cz * iv2
        c3[0], c3[1], c3[2] = c0 * iv3, c1 * iv3, cz * iv3
        g = group[e]
        for i in range(nc):
            w = (a1[i, 0] * c2[0] + a1[i, 1] * c2[1] + a1[i, 2] * c2[2]
                 + a2[i, 0] * c3[0] + a2[i, 1] * c3[1] + a2[i, 2] * c3[2])
            if i == 3:
                w += c0 * iv
            elif i == 4:
                w += c1 * iv
            elif i == 5:
                w += cz * iv
            Z[g, i] += w.conjugate() if flip[e] else w


def _w_sums_numpy(f, X, tone, row, inv, a1, a2, group, flip, order, Z):
    _group_sums_numpy(_w_entries(np.cross(f[tone], X[row]), inv, a1, a2), group, flip, Z)


_w_sums = njit(cache=True, nogil=True)(_w_sums_loop) if njit is not None else _w_sums_numpy


def _turned_sums_loop(sums, groups, frequency, dt, Z):
    """Z[groups[k]] += sums[k] e^{j frequency[k] dt}: group sums formed dt
    earlier, turned by their monomials' phasors."""
    for k in range(groups.size):
        ph = np.exp(1j * frequency[k] * dt)
        g = groups[k]
        for i in range(sums.shape[1]):
            Z[g, i] += sums[k, i] * ph


def _turned_sums_numpy(sums, groups, frequency, dt, Z):
    Z[groups] += sums * np.exp(1j * frequency * dt)[:, None]


_turned_sums = (njit(cache=True, nogil=True)(_turned_sums_loop) if njit is not None
                else _turned_sums_numpy)
