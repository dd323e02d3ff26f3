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
(gyros, tilt rows) or C_s^n (.) (accelerometers, velocity rows). With b_k
held over a step from t0 of length h and the core block A (Omega_a / h of
the Magnus generator),

    int_0^h e^{A (h - s)} b_k e^{j nu (t0 + s)} ds = (j nu I - A)^{-1} (e^{j nu h} I - e^{A h}) b_k e^{j nu t0},

and (j nu I - A)^{-1} = sum_n A^n / (j nu)^{n+1}, which converges fast since
|A| / nu ~ 1e-4. Since C_s^n and fbar turn within a step in manoeuvres, the
propagator uses the general form of the same result, y(t1) - Phi y(t0) with y
the slowly varying particular solution (:func:`slaved_response`; with b_k and
A constant it is the closed form above), and it carries the vibration in the
core's f^n x tilt coupling too (the section below; :func:`fixed_phase_step`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["harmonic_coefficients", "slaved_response", "step_end_derivatives",
           "sculling_couplings",
           "oscillating_parts", "fixed_phase_step"]

_LINEAR_IN_F = ("gyro_g", "accel_scale_factor", "accel_misalignment")


def _vibrated_blocks(model) -> list:
    """The blocks whose columns see the specific force (g-sensitive and
    anisoelastic gyro terms, accelerometer scale factor and misalignment),
    leaving out those whose states never carry variance (sigma and noise zero:
    their columns multiply an exact zero)."""
    return [b for b in model.blocks if b.type.name in _LINEAR_IN_F + ("gyro_g2",)
            and any(s.sigma0 > 0 or s.noise > 0 for s in b.states)]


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


def _unit_probe(drive):
    """A three-sample drive with f_s the unit vectors (other fields of sample 0)."""
    fields = {}
    for f in dataclasses.fields(drive):
        value = getattr(drive, f.name)
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == len(drive):
            fields[f.name] = np.broadcast_to(value[:1], (3,) + value.shape[1:]).copy()
    fields["f_s"] = np.eye(3)
    return dataclasses.replace(drive, **fields)


def slaved_response(nu, t, A, dA, b, db, d2b) -> np.ndarray:
    """y(t) = 2 Re sum_k p_k(t) e^{j nu_k t}, real (N, nc, m): the particular solution
    of x' = A(t) x + 2 Re sum_k b_k(t) e^{j nu_k t} that follows the slow coefficients.

    p_k solves p' = (A - j nu) p + b, i.e. L p = b - p' with L = j nu I - A(t);
    iterating once from p = L^{-1} b, with (L^{-1})' = L^{-1} A' L^{-1},

        p = L^{-1} b - L^{-2} b' - L^{-2} A' L^{-1} b + L^{-3} b'' + ...,

    each term a relative (rate / nu) ~ 1e-3..1e-4 smaller than the one before
    (left out: A' b', A'' b, b''', of relative order (rate / nu)^3),
    L^{-m} = sum_n C(n + m - 1, n) A^n / (j nu)^{n+m} (to (j nu)^-4 in all). Over a step the oscillatory response from rest is
    then exactly y(t1) - Phi(t1, t0) y(t0), whatever b and A do inside it.

    Parameters
    ----------
    nu : ndarray (M,)
    t : ndarray (N,)
    A, dA : ndarray (N, nc, nc)
        The core block and its time derivative at t.
    b, db, d2b : ndarray (N, M, 6, m) complex
        b_k and its first and second time derivatives on the velocity and
        tilt rows (3..8).
    """
    Sb, Sd, S2 = _harmonic_sums(nu, t, (b, db, d2b), A.shape[-1])
    return _slaved_from_sums(A, dA, Sb, Sd, S2)


def _harmonic_sums(nu, t, arrays, nc: int, row0: int = 3) -> np.ndarray:
    """S_q = 2 Re sum_k e^{j nu_k t} x_k / (j nu_k)^q, q = 1..4, for each x of
    ``arrays`` ((N, M, r, m) complex, core rows row0..row0 + r - 1): real
    (len, N, 4, nc, m)."""
    n, M, r, m = arrays[0].shape
    jn = 1j * np.asarray(nu, dtype=float)[None, :]
    weights = np.exp(jn * t[:, None])[:, None, :] * ((1.0 / jn) ** np.arange(1, 5)[:, None])[None]
    flat = np.concatenate([x.reshape(n, M, r * m) for x in arrays], axis=-1)
    re, im = np.ascontiguousarray(flat.real), np.ascontiguousarray(flat.imag)
    sums = 2 * (np.ascontiguousarray(weights.real) @ re
                - np.ascontiguousarray(weights.imag) @ im)                  # (N, 4, len r m)
    out = np.zeros((len(arrays), n, 4, nc, m))
    out[:, :, :, row0:row0 + r] = np.moveaxis(sums.reshape(n, 4, len(arrays), r, m), 2, 0)
    return out


def _slaved_from_sums(A, dA, Sb, Sd, S2) -> np.ndarray:
    """y of :func:`slaved_response` from the harmonic sums of b, b', b''."""
    y = Sb[:, 3]
    for q in (2, 1, 0):                                   # L^{-1} b: sum_n A^n S_{n+1}
        y = A @ y + Sb[:, q]
    y -= Sd[:, 1] + 2 * (A @ Sd[:, 2]) + 3 * (A @ (A @ Sd[:, 3]))   # L^{-2} b'
    y -= dA @ Sb[:, 2] + dA @ (A @ Sb[:, 3]) + 2 * (A @ (dA @ Sb[:, 3]))   # L^{-2} A' L^{-1} b
    y += S2[:, 2] + 3 * (A @ S2[:, 3])                                       # L^{-3} b''
    return y


def _point_sums(model, blocks, vt, w0, drive, t, width: int) -> np.ndarray:
    """S_q (N, 4, nc, width) of :func:`slaved_response` for b_k of ``drive`` at t,
    block by block (see :func:`_grouped_sums`)."""
    out = np.zeros((t.size, 4, model.n_core, width))

    def add(nu, coeff, row0, cols):
        out[..., cols] += _harmonic_sums(nu, t, (coeff,), model.n_core, row0)[0]

    _grouped_sums(add, model, blocks, vt, w0, drive)
    return out


#: Time step of the central differences for b' and A', s.
_DELTA = 1e-3


def step_end_derivatives(model, flight, t0, h, evaluate):
    """A quantity that follows the trajectory, with its first two time
    derivatives, at both ends of every step, from the step's own flight phase
    (one-sided at phase boundaries: the phase's formulas continued).

    ``evaluate(drive, t)`` gives an array (len(t), ...) from the model's drive
    at the times t; it must be linear in the drive-dependent coefficients (the
    derivatives are central differences of it, step ``_DELTA``, Taylor-continued
    back from inside the flight at its two ends).

    Returns
    -------
    values : tuple of ndarray
        (x, x', x'', A, A') at the unique (phase, time) points.
    inverse : ndarray (2 N,)
        Point of each step's start (first N) and end (last N).
    """
    from covins.models.core import core_dynamics

    points, inverse = _step_end_points(flight, t0, h)
    out = None
    for p in np.unique(points[:, 0]).astype(int):
        sel = np.nonzero(points[:, 0] == p)[0]
        t = points[sel, 1]
        # central differences about c, inside the flight; Taylor back to t (c = t
        # except within _DELTA of the flight's ends)
        c = np.clip(t, _DELTA, flight.duration - _DELTA)
        drives = [model.drive(flight.sample(x, phase=p)) for x in (c - _DELTA, c, c + _DELTA)]
        # linear in the coefficients: differences of the sums are the sums of the differences
        X_lo, X_c, X_hi = (evaluate(d, t) for d in drives)
        A_lo, A_c, A_hi = (core_dynamics(d, model.earth, model.baro) for d in drives)
        dX, d2X = (X_hi - X_lo) / (2 * _DELTA), (X_hi - 2 * X_c + X_lo) / _DELTA**2
        dA, d2A = (A_hi - A_lo) / (2 * _DELTA), (A_hi - 2 * A_c + A_lo) / _DELTA**2
        s = (t - c).reshape((-1,) + (1,) * (X_c.ndim - 1))
        if np.any(s != 0):      # Taylor from c back to t
            s3 = s.reshape(-1, 1, 1)
            A_c, dA = A_c + dA * s3 + d2A * s3**2 / 2, dA + d2A * s3
            X_c, dX = X_c + dX * s + d2X * s**2 / 2, dX + d2X * s
        part = (X_c, dX, d2X, A_c, dA)
        if out is None:
            out = tuple(np.zeros((points.shape[0],) + x.shape[1:]) for x in part)
        for o, x in zip(out, part):
            o[sel] = x
    return out, inverse


def _end_point_responses(model, blocks, vt, w0, flight, t0, h) -> tuple[np.ndarray, np.ndarray]:
    """y(t0) and y(t1) per step (see :func:`slaved_response`), with y at each
    step end from the step's own flight phase (:func:`step_end_derivatives`)."""
    n = t0.size
    width = sum(model.layout[b.name].stop - model.layout[b.name].start for b in blocks)
    (S, dS, d2S, A, dA), inverse = step_end_derivatives(
        model, flight, t0, h, lambda d, t: _point_sums(model, blocks, vt, w0, d, t, width))
    y = _slaved_from_sums(A, dA, S, dS, d2S)
    return y[inverse[:n]], y[inverse[n:]]


def _grouped_sums(add, model, blocks, vt, w0, drive, upto: int | None = None) -> bool:
    """The tone coefficients b_k block by block, each with only
    its three rows (tilt for gyros, velocity for accelerometers) and its live
    harmonics (2K for the anisoelastic products, K for the linear columns;
    none above ``upto``), passed as add(nu, b_k (N, M, 3, nb), first row,
    columns); False when no harmonic has a term."""
    from covins.vibration.rectification import PAIRS

    layout = model.layout
    probe, pos, any_term = None, 0, False
    for block in blocks:
        width = layout[block.name].stop - layout[block.name].start
        cols = slice(pos, pos + width)
        pos += width
        if block.type.name == "gyro_g2":
            g2 = np.stack([_product_coefficients(vt, drive.f_s, a, b)[:, 1:] for a, b in PAIRS],
                          -1)                                              # (N, 2K, 3)
            live = np.any(g2 != 0, axis=(0, 2))
            if upto is not None:
                live[upto:] = False
            if not live.any():
                continue
            coeff = -drive.c_sn[:, None, :, :] * g2[:, live, None, :]      # (N, M, 3 rows, 3)
            add((np.nonzero(live)[0] + 1) * w0, coeff, 6, cols)
        else:
            live = np.any(vt[:, 1:] != 0, axis=0)
            if not live.any():
                continue
            probe = _unit_probe(drive) if probe is None else probe
            unit = block.type.columns(probe)                              # (3 axes, 3, nb)
            c = np.einsum("ak,asj->ksj", vt[:, 1:][:, live], unit)          # (M, 3, nb)
            row0, sign = (6, -1.0) if block.type.target == "gyro" else (3, 1.0)
            c_sn = sign * drive.c_sn[:, None]
            coeff = c_sn @ c.real + 1j * (c_sn @ c.imag)                    # (N, M, 3, nb)
            add((np.nonzero(live)[0] + 1) * w0, coeff, row0, cols)
        any_term = True
    return any_term


# -- the vibration in the core's f^n x tilt coupling (fixed phases) -----------------------
#
# The core also sees the vibration through f^n x tilt: 2 Re sum_k A_k e^{j nu_k t}
# with A_k = [f_k x] in the velocity-from-tilt block, f_k = C_s^n v~_k. With the
# near-identity change of variables x_c = (I + Y) x_slow + Z s, where
#   Y = 2 Re sum_k e^{j nu_k t} L_k^{-1} A_k            (the velocity oscillation of the tilt),
#   Z = the slaved response to the sensor columns' forcing (slaved_response)
#       + W (the tones nu_k +- nu_l of A_k times the tilt oscillation)
#       + V (the slaved response to -Y B, B the slow coupling),
# the slow system keeps the constant part of A_k times the tilt oscillation,
# the sculling drift 2 Re sum_k conj(A_k) L_k^{-1} B_k s (sculling_couplings), and
# what is left is of third order in the vibration or of relative order
# (rate / nu)^2. Against a 40.8 kHz brute-force integration at rest every output
# sigma agrees to 2e-7 (tests/test_vibration_bruteforce.py). L^{-1} throughout by
# its Neumann series, three terms. A_k A_l = 0 (tilt to velocity twice), so the
# core-core part of the averaged product vanishes.

def _vibration_terms(model, drive, tones_only: bool = False):
    """The sensor columns' coefficients on the velocity and tilt rows (3..8),
    B_l (N, 2K + 1, 6, m) complex at every harmonic (m affected columns; with
    ``tones_only`` the harmonics above K are left zero),
    f_k = C_s^n v~_k (N, K + 1, 3) at the tones, the harmonics' frequencies
    (2K + 1,) and the affected columns."""
    vt, w0 = harmonic_coefficients(model.vibration_tones)
    K = vt.shape[1] - 1
    layout, nc = model.layout, model.n_core
    blocks = _vibrated_blocks(model)
    affected = np.concatenate([np.arange(layout[b.name].start, layout[b.name].stop) - nc
                               for b in blocks] + [np.zeros(0, dtype=int)]).astype(int)
    B = np.zeros((len(drive), 2 * K + 1, 6, affected.size), dtype=complex)

    def add(nu, coeff, row0, cols):
        rows = slice(row0 - 3, row0 - 3 + coeff.shape[2])
        k = np.rint(np.asarray(nu) / w0).astype(int)                  # distinct harmonics
        if np.all(np.diff(k) == 1):        # consecutive: a slice, written in place
            k = slice(k[0], k[-1] + 1)
        B[:, k, rows, cols] += coeff

    _grouped_sums(add, model, blocks, vt, w0, drive, upto=K if tones_only else None)
    f = np.einsum("nij,jk->nki", drive.c_sn, vt)                     # (N, K + 1, 3)
    return B, f, w0 * np.arange(2 * K + 1), affected


def _skew(v):
    out = np.zeros(v.shape[:-1] + (3, 3), dtype=v.dtype)
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


_ATT, _VEL = slice(6, 9), slice(3, 6)


def _tilt_amplitudes(B, nu, A):
    """X_l = L_l^{-1} B_l on the tilt rows (N, H, 3, m), two Neumann terms:
    B_l / (j nu_l) + A B_l / (j nu_l)^2 (B on rows 3..8). The second matters
    where the first cancels in the sculling (a tone against itself: the
    constant part of conj(A_k) B_k / (j nu) is then zero); the third is a
    further |A| / nu ~ 1e-7 smaller."""
    n, H, _, m = B.shape
    # A real, B complex: A B as one real product on B's (re, im) pairs
    Bl = np.ascontiguousarray(B[:, 1:]).view(float)                        # (N, H - 1, 6, 2 m)
    AB = (np.ascontiguousarray(A[:, None, _ATT, 3:9]) @ Bl).view(complex)  # (N, H - 1, 3, m)
    jn = 1j * nu[1:, None, None]
    X = np.zeros((n, H, 3, m), dtype=complex)
    X[:, 1:] = (B[:, 1:, 3:6] + AB / jn) / jn
    return X


def sculling_couplings(model, drives, cores, dt) -> tuple[np.ndarray, np.ndarray]:
    """The sculling drift 2 Re sum_k conj(A_k) L_k^{-1} B_k as a constant coupling
    (N, n_c, n_s) from the sensor coefficients to the velocity rows (see above),
    at the two Gauss points of each step (their ``drives``, core blocks
    ``cores``, ``dt`` = the time between them).

    The tilt oscillation takes its slowly varying correction,
    X_k = L^{-1} B_k - L^{-2} B_k', with B_k' the slope between the two points:
    in a turn the correction is a relative rate / nu ~ 5e-4 of the drift, 2e-5
    of the sigmas, and the slope's own error a few per cent of that."""
    terms = [_vibration_terms(model, d, tones_only=True) for d in drives]
    f_k = terms[0][1].shape[1] - 1
    nu, affected = terms[0][2][:f_k + 1], terms[0][3]
    slope = (terms[1][0] - terms[0][0])[:, 1:f_k + 1, 3:6] / dt[:, None, None, None]
    out = []
    for (B, f, _, _), A in zip(terms, cores):
        X = _tilt_amplitudes(B[:, :f_k + 1], nu, A)
        X[:, 1:] -= slope / (1j * nu[1:, None, None]) ** 2
        c = np.zeros((len(f), model.n_core, model.layout.size - model.n_core))
        c[:, _VEL, affected] = 2 * _cross_sum(np.conj(np.moveaxis(f, 1, 0)),
                                              np.moveaxis(X, 1, 0)).real
        out.append(c)
    return out[0], out[1]


def _cross_sum(f, U):
    """sum_k f_k x U_k, f (K, N, 3), U (K, N, 3, m) complex: (N, 3, m)."""
    out = np.empty(U.shape[1:], dtype=complex)
    for i, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        out[:, i] = (f[..., a, None] * U[:, :, b] - f[..., b, None] * U[:, :, a]).sum(axis=0)
    return out


def oscillating_parts(model, drive, t, A) -> tuple[np.ndarray, np.ndarray]:
    """Y (N, n_c, n_c) and W + V (N, n_c, n_s) at the times t (see above).

    With weights over the tones, F_q = sum_k e^{j nu_k t} f_k / (j nu_k)^q,

        Y = 2 Re [A(F_1) + A_bar A(F_2) + A_bar^2 A(F_3)],
        V = -2 Re [A(F_2) B + 2 A_bar A(F_3) B + 3 A_bar^2 A(F_4) B]     (L^{-2}),
        W = 2 Re sum_q A_bar^{q-1} sum_{k, l, +-} e^{j mu t} f_k x X_l^(+-) / (j mu)^q,

    mu = nu_k +- nu_l != 0, A(F) the matrix with [F x] in the velocity-from-tilt
    block, X_l^(+) = X_l (:func:`_tilt_amplitudes`, tilt rows), X_l^(-) = conj(X_l).
    The A_bar terms matter through the altitude row (A_bar takes the vertical
    velocity oscillation into altitude). With phasors e_k = e^{j nu_k t} the
    pair sums factor, e^{j mu t} = e_k e_l^(+-): W's sums are
    sum_k (e_k f_k) x (R_q^(+-) (e_l^(+-) X_l^(+-)))_k, R_q^(+-) the constant
    matrices (j (nu_k +- nu_l))^-q, one matrix product each. B enters V only
    through its columns that reach the tilt rows.
    """
    B, f, nu, affected = _vibration_terms(model, drive)
    n, nc = len(drive), model.n_core
    K = f.shape[1] - 1
    tone = nu[1:K + 1]
    ph = np.exp(1j * nu[None, 1:] * t[:, None])                            # e_l, l = 1..2K
    fp = ph[:, :K, None] * f[:, 1:]                                        # e_k f_k (N, K, 3)
    Fq = [np.einsum("nki,k->ni", fp, (1.0 / (1j * tone)) ** q) for q in range(1, 5)]

    def pad(x):                   # velocity rows into the core
        out = np.zeros((n, nc) + x.shape[2:], dtype=x.dtype)
        out[:, _VEL] = x
        return out

    def neumann(x0, x1, x2, weights=(1, 1, 1)):   # 2 Re [x0 + A x1 + A^2 x2] (x on velocity rows)
        a1, a2 = np.ascontiguousarray(A[:, :, _VEL]), np.ascontiguousarray((A @ A)[:, :, _VEL])
        out = weights[0] * pad(x0)
        out += weights[1] * (a1 @ x1.real + 1j * (a1 @ x1.imag))
        out += weights[2] * (a2 @ x2.real + 1j * (a2 @ x2.imag))
        return 2 * out.real

    Y = np.zeros((n, nc, nc))
    Y[:, :, _ATT] = neumann(*(_skew(F) for F in Fq[:3]))
    Bbar = model.evaluate(drive).coupling
    V = np.zeros((n, nc, Bbar.shape[2]))
    cols = np.nonzero(np.any(Bbar[:, _ATT] != 0, axis=(0, 1)))[0]   # B's columns on the tilt rows
    if cols.size:
        Bt = Bbar[:, _ATT][:, :, cols]
        V[:, :, cols] = -neumann(*(_skew(F) @ Bt for F in Fq[1:]), weights=(1, 2, 3))
    # harmonics first, so that each R_q product is one matrix product over (N, 3, m)
    Xt = np.moveaxis(_tilt_amplitudes(B, nu, A)[:, 1:], 1, 0)             # (2K, N, 3, m)
    m = Xt.shape[-1]
    fpt = np.ascontiguousarray(np.moveaxis(fp, 1, 0))                      # (K, N, 3)
    S = [np.zeros((n, 3, m), dtype=complex) for _ in range(3)]
    for sign in (1.0, -1.0):
        mu = tone[:, None] + sign * nu[None, 1:]                           # (K, 2K)
        live = mu != 0
        inv = np.where(live, 1.0 / (1j * np.where(live, mu, 1.0)), 0.0)
        Xp = ph.T[:, :, None, None] * Xt
        Xp = (Xp if sign > 0 else np.conj(Xp)).reshape(2 * K, -1)
        for q in range(3):
            S[q] += _cross_sum(fpt, (inv ** (q + 1) @ Xp).reshape(K, n, 3, m))
    V[:, :, affected] += neumann(*S)
    return Y, V


def _step_end_points(flight, t0, h):
    """The unique (flight phase, time) points of the step ends (each step in its own
    phase) and, for each step's start (first N) and end (last N), its point."""
    starts = np.array([p.t0 for p in flight.phases])
    ph = np.clip(np.searchsorted(starts, t0 + 0.5 * h, side="right") - 1, 0, len(starts) - 1)
    phase, t = np.concatenate([ph, ph]), np.concatenate([t0, t0 + h])
    order = np.lexsort((t, phase))                   # by phase, then time
    new = np.ones(order.size, dtype=bool)
    new[1:] = (np.diff(phase[order]) != 0) | (np.diff(t[order]) != 0)
    inverse = np.empty(order.size, dtype=int)
    inverse[order] = np.cumsum(new) - 1
    first = order[new]
    return np.column_stack([phase[first], t[first]]).astype(float), inverse


def fixed_phase_step(model, flight, t0, h, phi_a, phi_b) -> tuple[np.ndarray, np.ndarray]:
    """The step operators with every oscillatory term of fixed-phase vibration.

    ``phi_a``, ``phi_b`` are those of the slow system (the rectified constant
    and the sculling drift in its coupling, :func:`sculling_couplings`). With
    x_c = (I + Y) x_slow + Z s (see above; Y, Z at the step ends from the step's
    own flight phase) a step from t0 to t1 is

        phi_a' = (I + Y1) phi_a (I - Y0),
        phi_b' = (I + Y1) (phi_b - phi_a (I - Y0) Z0) + Z1.

    Without the core coupling (Y = W = V = 0) this is the end-point form
    phi_b + Z1 - phi_a Z0 of the sensor columns.
    """
    from covins.models.core import core_dynamics

    vt, w0 = harmonic_coefficients(model.vibration_tones)
    layout, nc = model.layout, model.n_core
    n = t0.size
    blocks = _vibrated_blocks(model)
    affected = np.concatenate([np.arange(layout[b.name].start, layout[b.name].stop) - nc
                               for b in blocks] + [np.zeros(0, dtype=int)]).astype(int)
    Z0, Z1 = np.zeros(phi_b.shape), np.zeros(phi_b.shape)
    Z0[:, :, affected], Z1[:, :, affected] = _end_point_responses(model, blocks, vt, w0,
                                                                 flight, t0, h)
    if not model.vibration_core:
        return phi_a, phi_b + Z1 - phi_a @ Z0
    points, inverse = _step_end_points(flight, t0, h)
    Y = np.zeros((points.shape[0], nc, nc))
    WV = np.zeros((points.shape[0],) + phi_b.shape[1:])
    for p in np.unique(points[:, 0]).astype(int):
        sel = np.nonzero(points[:, 0] == p)[0]
        drive = model.drive(flight.sample(points[sel, 1], phase=p))
        Y[sel], WV[sel] = oscillating_parts(model, drive, points[sel, 1],
                                            core_dynamics(drive, model.earth, model.baro))
    Z0 += WV[inverse[:n]]
    Z1 += WV[inverse[n:]]
    eye = np.eye(nc)
    right = phi_a @ (eye - Y[inverse[:n]])
    left = eye + Y[inverse[n:]]
    return left @ right, left @ (phi_b - right @ Z0) + Z1
