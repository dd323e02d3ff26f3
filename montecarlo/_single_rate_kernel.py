"""Compiled kernel of the single-rate vibration Monte Carlo (private).

:func:`advance` integrates every run of a batch over the whole window at the
high rate; :mod:`covins.montecarlo.single_rate` prepares its arrays and
documents the equations. The kernel is tested against the plain-numpy twin
``covins.montecarlo.single_rate.reference_paths`` (tests/test_montecarlo_single_rate.py).

State of one run in the kernel: ``x`` = the core (nc) then the dynamic
sensor/environment states (random walks, Markov; nd). The random constants
(nk) never change, so their drive of the core is folded, per hold interval,
into ``u0 + sum_f phi_f W_f`` (phi the nine vibration factors).
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*args, **kwargs):
        return (lambda f: f) if not args or not callable(args[0]) else args[0]

__all__ = ["advance"]

#: the vibration factors phi_f(v): v_x, v_y, v_z, v_x^2, v_y^2, v_z^2, v_y v_z, v_x v_z, v_x v_y
FACTORS = 9


@njit(cache=True, nogil=True, inline="always")
def _factors(amp, ph, phi):
    """phi (9,) of v = Re(sum_k amp[a, k] ph[k])."""
    vx = 0.0
    vy = 0.0
    vz = 0.0
    for k in range(ph.shape[0]):
        pr = ph[k].real
        pi = ph[k].imag
        vx += amp[0, k].real * pr - amp[0, k].imag * pi
        vy += amp[1, k].real * pr - amp[1, k].imag * pi
        vz += amp[2, k].real * pr - amp[2, k].imag * pi
    phi[0] = vx
    phi[1] = vy
    phi[2] = vz
    phi[3] = vx * vx
    phi[4] = vy * vy
    phi[5] = vz * vz
    phi[6] = vy * vz
    phi[7] = vx * vz
    phi[8] = vx * vy


@njit(cache=True, nogil=True, inline="always")
def _rates(x, c, k, A, Bd, dd, drive, phi, e_row, e_col, e_fac, e_val, y, out):
    """out = x' at y = x + c k: core A y_c + Bd y_d + drive + vibration terms; y_d' = dd y_d."""
    nc = A.shape[0]
    nd = dd.shape[0]
    for j in range(nc + nd):
        y[j] = x[j] + c * k[j]
    for i in range(nc):
        v = drive[i]
        for j in range(nc):
            v += A[i, j] * y[j]
        for j in range(nd):
            v += Bd[i, j] * y[nc + j]
        out[i] = v
    for j in range(nd):
        out[nc + j] = dd[j] * y[nc + j]
    for e in range(e_row.shape[0]):
        out[e_row[e]] += e_val[e] * phi[e_fac[e]] * y[e_col[e]]


@njit(cache=True, nogil=True)
def advance(h, steps, hold, A0, Bd, dd, Bk, e_row, e_col, e_fac, e_val, k_row, k_col, k_fac,
            k_val, x0, xk, inject, inc, amp_c, rot_half, record, out, wander_every,
            wander_sigma, wander_seed):
    """RK4 at step h over ``steps`` steps for every run.

    Slow arrays per hold interval p (steps [p hold, (p + 1) hold)): A0 (P, nc, nc),
    Bd (P, nc, nd), dd (P, nd), Bk (P, nc, nk); vibration entries on the core and
    dynamic columns (row, col, factor; values e_val (P, E)) and on the constant
    columns (k_*; values k_val (P, Ek)). Runs: x0 (R, nc + nd), xk (R, nk),
    increments inc (R, J, nd) added after step inject[j] - 1, amp_c (R, 3, K)
    complex amplitudes A e^{j alpha}, rot_half (K,) = e^{j w h / 2};
    record (M,) step indices, out (R, M, nc + nd).
    """
    R = x0.shape[0]
    m_all = x0.shape[1]
    nc = A0.shape[1]
    K = rot_half.shape[0]
    P = A0.shape[0]
    x = np.zeros(m_all)
    y = np.zeros(m_all)
    k1 = np.zeros(m_all)
    k2 = np.zeros(m_all)
    k3 = np.zeros(m_all)
    k4 = np.zeros(m_all)
    u0 = np.zeros(nc)
    W = np.zeros((FACTORS, nc))
    drive = np.zeros((3, nc))
    phi = np.zeros((3, FACTORS))
    ph = np.zeros(K, dtype=np.complex128)
    amp = np.zeros((3, K), dtype=np.complex128)
    for r in range(R):
        if wander_every > 0:
            np.random.seed(wander_seed[r])      # numba's generator, as the series kernel
        for j in range(m_all):
            x[j] = x0[r, j]
        for a in range(3):
            for k in range(K):
                amp[a, k] = amp_c[r, a, k]
        for k in range(K):
            ph[k] = 1.0 + 0.0j
        m = 0
        while m < record.shape[0] and record[m] == 0:
            out[r, m, :] = x
            m += 1
        j_inj = 0
        p_now = -1
        for n in range(steps):
            p = min(n // hold, P - 1)
            if p != p_now:                      # the constants' drive over this interval
                p_now = p
                for i in range(nc):
                    v = 0.0
                    for j in range(Bk.shape[2]):
                        v += Bk[p, i, j] * xk[r, j]
                    u0[i] = v
                    for f in range(FACTORS):
                        W[f, i] = 0.0
                for e in range(k_row.shape[0]):
                    W[k_fac[e], k_row[e]] += k_val[p, e] * xk[r, k_col[e]]
            for which in range(3):              # t, t + h/2, t + h
                _factors(amp, ph, phi[which])
                for i in range(nc):
                    v = u0[i]
                    for f in range(FACTORS):
                        v += phi[which, f] * W[f, i]
                    drive[which, i] = v
                if which < 2:
                    for k in range(K):
                        ph[k] *= rot_half[k]
            A = A0[p]
            B = Bd[p]
            d = dd[p]
            ev = e_val[p]
            _rates(x, 0.0, x, A, B, d, drive[0], phi[0], e_row, e_col, e_fac, ev, y, k1)
            _rates(x, 0.5 * h, k1, A, B, d, drive[1], phi[1], e_row, e_col, e_fac, ev, y, k2)
            _rates(x, 0.5 * h, k2, A, B, d, drive[1], phi[1], e_row, e_col, e_fac, ev, y, k3)
            _rates(x, h, k3, A, B, d, drive[2], phi[2], e_row, e_col, e_fac, ev, y, k4)
            for j in range(m_all):
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            while j_inj < inject.shape[0] and inject[j_inj] == n + 1:
                for j in range(m_all - nc):
                    x[nc + j] += inc[r, j_inj, j]
                j_inj += 1
            if wander_every > 0 and n % wander_every == wander_every - 1:
                for a in range(3):               # each phase takes a Gaussian step
                    for k in range(K):
                        dp = np.random.normal(0.0, wander_sigma)
                        amp[a, k] *= np.cos(dp) + 1j * np.sin(dp)
            if n % 1000 == 999:                  # keep the phasors on the unit circle
                for k in range(K):
                    ph[k] /= abs(ph[k])
            while m < record.shape[0] and record[m] == n + 1:
                out[r, m, :] = x
                m += 1
