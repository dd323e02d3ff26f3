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

from dataclasses import replace

import numpy as np

__all__ = ["harmonic_coefficients", "harmonic_step_integral", "oscillatory_phi_b"]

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


def oscillatory_phi_b(model, drive, t0, h, omega_a, phi_a) -> np.ndarray:
    """Additions to phi_b (N, n_c, n_s) from the oscillatory vibration terms."""
    from covins.vibration.rectification import PAIRS

    env = model.vibration_tones
    vt, w0 = harmonic_coefficients(env)
    K = vt.shape[1] - 1
    layout, nc = model.layout, model.n_core
    n, ns = len(drive), layout.size - nc
    extra = np.zeros((n, nc, ns))
    A = omega_a / h[:, None, None]
    # only the columns of blocks that see the specific force are affected
    affected = np.concatenate([np.arange(layout[b.name].start, layout[b.name].stop) - nc
                               for b in model.blocks
                               if b.type.name in _LINEAR_IN_F + ("gyro_g2",)])
    where = {int(c): i for i, c in enumerate(affected)}
    columns: dict[int, np.ndarray] = {}        # harmonic -> (N, nc, affected) complex b_k
    att, vel = slice(6, 9), slice(3, 6)

    def add(k, rows, cols, value):
        if k not in columns:
            columns[k] = np.zeros((n, nc, affected.size), dtype=complex)
        local = slice(where[cols.start], where[cols.start] + (cols.stop - cols.start))
        columns[k][:, rows, local] += value

    for block in model.blocks:
        cols = slice(layout[block.name].start - nc, layout[block.name].stop - nc)
        name = block.type.name
        if name == "gyro_g2":
            for i, (a, b) in enumerate(PAIRS):
                coef = _product_coefficients(vt, drive.f_s, a, b)          # (N, 2K + 1)
                for k in range(1, 2 * K + 1):
                    if np.all(coef[:, k] == 0):
                        continue
                    value = -drive.c_sn[:, :, i] * coef[:, k, None]          # (N, 3)
                    add(k, att, slice(cols.start + i, cols.start + i + 1), value[:, :, None])
        elif name in _LINEAR_IN_F:
            for k in range(1, K + 1):
                if np.all(vt[:, k] == 0):
                    continue
                parts = []
                for part in (vt[:, k].real, vt[:, k].imag):
                    probe = replace(drive, f_s=np.broadcast_to(part, drive.f_s.shape).copy())
                    parts.append(block.type.columns(probe))
                c = parts[0] + 1j * parts[1]                                   # (N, 3, nb)
                rows = att if block.type.target == "gyro" else vel
                sign = -1.0 if block.type.target == "gyro" else 1.0
                add(k, rows, cols, sign * (drive.c_sn @ c))
    local = np.zeros((n, nc, affected.size))
    for k, bk in columns.items():
        local += 2 * harmonic_step_integral(k * w0, t0, h, A, phi_a, bk).real
    extra[:, :, affected] = local
    return extra
