"""The oscillatory part of vibration, integrated exactly over each step (fixed phases).

With fixed phases every specific-force term of the model oscillates with the
vibration. Writing v_a(t) = sum_l (v~_al e^{j w_l t} + c.c.), v~_al = A_al e^{j alpha_al} / 2,
w_l = l w0, a block column linear in f (g-sensitive gyro terms, accelerometer
scale factor and misalignment) gets, at harmonic k, its value at v~_k; the
anisoelastic product f_a f_b of gyro i gets

    P_ik = fbar_a v~_bk + v~_ak fbar_b + sum_{l+m=k} v~_al v~_bm
           + sum_{l-m=k} v~_al conj(v~_bm) + sum_{m-l=k} conj(v~_al) v~_bm

(k = 1..18 for nine harmonics; k = 0 is the rectified constant carried by
:mod:`covins.vibration.rectification`). The core then receives, per unit
value of the state, 2 Re sum_k b_k e^{j k w0 t} with b_k = -C_s^n P_ik e_i
(gyros, tilt rows) or C_s^n (.) (accelerometers, velocity rows), b_k held at
its value at the middle of the step. Over a step from t0 of length h with
the core block A (Omega_a / h of the Magnus generator),

    int_0^h e^{A (h - s)} b_k e^{j nu (t0 + s)} ds = (j nu I - A)^{-1} (e^{j nu h} I - e^{A h}) b_k e^{j nu t0},

and (j nu I - A)^{-1} = sum_n A^n / (j nu)^{n+1}, which converges fast since
|A| / nu ~ 1e-4. The sum over k is added to phi_b.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["harmonic_coefficients", "harmonic_step_integral", "summed_step_integral",
           "oscillatory_phi_b"]

_LINEAR_IN_F = ("gyro_g", "accel_scale_factor", "accel_misalignment")


def harmonic_coefficients(env) -> tuple[np.ndarray, np.ndarray]:
    """Complex amplitudes v~ (3, K) of the vibration at harmonics k = 1..K of w0,
    and the harmonic numbers of the environment's tones (frequencies / f0)."""
    f0 = env.frequency[0]
    harmonics = np.rint(env.frequency / f0).astype(int)
    if np.any(np.abs(env.frequency - harmonics * f0) > 1e-9 * f0):
        raise ValueError("the oscillatory terms need tones at harmonics of the first frequency")
    K = int(harmonics.max())
    vt = np.zeros((3, K + 1), dtype=complex)
    vt[:, harmonics] = env.amplitude * np.exp(1j * env.phase) / 2
    return vt, 2 * np.pi * f0


def _product_coefficients(vt: np.ndarray, fbar: np.ndarray, a: int, b: int) -> np.ndarray:
    """P_k (N, 2K + 1) of (fbar_a + v_a)(fbar_b + v_b) at k = 0..2K (k = 0 left out)."""
    K = vt.shape[1] - 1
    vv = np.zeros(2 * K + 1, dtype=complex)      # vibration x vibration: the same at all times
    for l in range(1, K + 1):
        for m in range(1, K + 1):
            vv[l + m] += vt[a, l] * vt[b, m]
            if l > m:
                vv[l - m] += vt[a, l] * np.conj(vt[b, m])
            elif m > l:
                vv[m - l] += np.conj(vt[a, l]) * vt[b, m]
    out = np.broadcast_to(vv, (fbar.shape[0], 2 * K + 1)).copy()
    out[:, :K + 1] += fbar[:, a, None] * vt[b][None, :] + vt[a][None, :] * fbar[:, b, None]
    out[:, 0] = 0.0
    return out


def harmonic_step_integral(nu, t0, h, A, phi_a, b) -> np.ndarray:
    """int_0^h e^{A (h - s)} b e^{j nu (t0 + s)} ds for each step, complex (N, nc, m).

    Closed form (j nu I - A)^{-1} (e^{j nu h} I - e^{A h}) b e^{j nu t0}, with
    e^{A h} = ``phi_a`` and the inverse by its Neumann series
    sum_n A^n / (j nu)^{n+1}: |A| / nu ~ 1e-4 for vibration, so four terms
    reach 1e-12 relative.
    """
    jn = 1j * nu
    rhs = np.exp(jn * h)[:, None, None] * b - (phi_a @ b.real + 1j * (phi_a @ b.imag))
    term = rhs / jn
    acc = term.copy()
    for _ in range(3):
        term = (A @ term.real + 1j * (A @ term.imag)) / jn
        acc += term
    return acc * np.exp(jn * t0)[:, None, None]


def summed_step_integral(nu, t0, h, A, phi_a, coeff) -> np.ndarray:
    """2 Re sum_k harmonic_step_integral(nu_k, t0, h, A, phi_a, coeff[:, :, k]), real (N, nc, m).

    The same closed form summed over the harmonics first: with the Neumann
    series, and A, e^{A h} real,

        2 Re sum_k I_k = sum_{n=0}^{3} A^n (u_n - e^{A h} w_n),
        u_n = 2 Re sum_k e^{j nu_k (t0 + h)} b_k / (j nu_k)^{n+1},
        w_n = 2 Re sum_k e^{j nu_k t0} b_k / (j nu_k)^{n+1},

    so the matrix products act on real (N, nc, m) arrays once, not per harmonic.

    Parameters
    ----------
    nu : ndarray (M,)
        Angular frequencies, rad/s.
    t0, h : ndarray (N,)
    A, phi_a : ndarray (N, nc, nc)
    coeff : ndarray (N, M, r, m) complex
        b_k on the core's velocity and tilt rows (3..8; r = 6), where the
        vibration enters; the other rows of b_k are zero.
    """
    nu = np.asarray(nu, dtype=float)
    n, M, r, m = coeff.shape
    nc = A.shape[-1]
    jn = 1j * nu[None, :]
    power = (1.0 / jn) ** np.arange(1, 5)[:, None]                 # (4, M)
    start = np.exp(jn * t0[:, None])
    # e^{j nu (t0 + h)} as e^{j nu t0} e^{j nu h}: their relative phase stays accurate
    # when nu t0 is large (u_n - e^{A h} w_n cancels to O(A h))
    phase = np.stack([start * np.exp(jn * h[:, None]), start], 1)     # (N, 2, M)
    weights = (phase[:, :, None, :] * power[None, None]).reshape(n, 8, M)  # (N, [u0..u3, w0..w3], M)
    flat = coeff.reshape(n, M, r * m)
    sums = 2 * (weights.real @ flat.real - weights.imag @ flat.imag)  # 2 Re sum_k
    full = np.zeros((n, 2, 4, nc, m))
    full[:, :, :, 3:3 + r] = sums.reshape(n, 2, 4, r, m)
    u, w = full[:, 0], full[:, 1]
    acc = u[:, 3] - phi_a @ w[:, 3]
    for k in (2, 1, 0):                 # Horner in A
        acc = A @ acc + (u[:, k] - phi_a @ w[:, k])
    return acc


def _unit_probe(drive):
    """A three-sample drive with f_s the unit vectors (other fields of sample 0)."""
    fields = {}
    for f in dataclasses.fields(drive):
        value = getattr(drive, f.name)
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == len(drive):
            fields[f.name] = np.broadcast_to(value[:1], (3,) + value.shape[1:]).copy()
    fields["f_s"] = np.eye(3)
    return dataclasses.replace(drive, **fields)


def oscillatory_phi_b(model, drive, t0, h, omega_a, phi_a) -> np.ndarray:
    """Additions to phi_b (N, n_c, n_s) from the oscillatory vibration terms.

    The tone coefficients b_k of every affected column (module docstring) are
    gathered as one (N, harmonics, rows, columns) array, harmonics without a
    term left out, and integrated over the step at once. The columns linear in
    f depend on f alone, so they are the columns at the three unit vectors
    (one probe) combined with v~_k.
    """
    from covins.vibration.rectification import PAIRS

    env = model.vibration_tones
    vt, w0 = harmonic_coefficients(env)
    K = vt.shape[1] - 1
    layout, nc = model.layout, model.n_core
    n, ns = len(drive), layout.size - nc
    A = omega_a / h[:, None, None]
    # only the columns of blocks that see the specific force are affected
    blocks = [b for b in model.blocks if b.type.name in _LINEAR_IN_F + ("gyro_g2",)]
    affected = np.concatenate([np.arange(layout[b.name].start, layout[b.name].stop) - nc
                               for b in blocks]).astype(int)
    g2 = [_product_coefficients(vt, drive.f_s, a, b)[:, 1:] for a, b in PAIRS]  # (N, 2K) each
    live = np.zeros(2 * K, dtype=bool)           # harmonics with a term (k at index k - 1)
    for block in blocks:
        if block.type.name == "gyro_g2":
            live |= np.any(np.stack(g2) != 0, axis=(0, 1))
        else:
            live[:K] |= np.any(vt[:, 1:] != 0, axis=0)
    index = np.cumsum(live) - 1                   # position of each live harmonic
    M = int(live.sum())
    coeff = np.zeros((n, M, 6, affected.size), dtype=complex)    # rows 3..8 of b_k
    att, vel = slice(3, 6), slice(0, 3)                           # tilt, velocity rows in coeff
    low = index[:K][live[:K]]                                     # live harmonics k <= K
    probe = None
    pos = 0
    for block in blocks:
        width = layout[block.name].stop - layout[block.name].start
        if block.type.name == "gyro_g2":
            for i, coef in enumerate(g2):
                coeff[:, :, att, pos + i] = -coef[:, live, None] * drive.c_sn[:, None, :, i]
        elif low.size:
            probe = _unit_probe(drive) if probe is None else probe
            unit = block.type.columns(probe)                              # (3 axes, 3, nb)
            c = np.einsum("ak,asj->ksj", vt[:, 1:][:, live[:K]], unit)      # (k live, 3, nb)
            rows, sign = (att, -1.0) if block.type.target == "gyro" else (vel, 1.0)
            c_sn = sign * drive.c_sn[:, None]
            coeff[:, low, rows, pos:pos + width] = c_sn @ c.real + 1j * (c_sn @ c.imag)
        pos += width
    extra = np.zeros((n, nc, ns))
    if M:
        harmonics = np.nonzero(live)[0] + 1
        extra[:, :, affected] = summed_step_integral(harmonics * w0, t0, h, A, phi_a, coeff)
    return extra
