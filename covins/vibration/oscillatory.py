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

from covins.models.blocks import unit_force_columns

__all__ = ["harmonic_coefficients", "slaved_response", "step_end_derivatives",
           "sculling_couplings",
           "oscillating_parts", "end_point_parts", "fixed_phase_step"]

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


def _product_table(vt: np.ndarray, a: int, b: int) -> np.ndarray:
    """T (4, 2K + 1) with P_k = T_0k + sum_c fbar_c T_{c+1, k} the coefficients of
    (fbar_a + v_a)(fbar_b + v_b) at k = 0..2K (k = 0 left out).

    The vibration x vibration part T_0, the same at all times, is a convolution
    (l + m = k) and a correlation (|l - m| = k): with c_d = sum_m v~_a,m+d conj(v~_bm),
    sum_{l-m=k} v~_al conj(v~_bm) = c_k and sum_{m-l=k} conj(v~_al) v~_bm = conj(c_-k);
    fbar_a v~_bk + v~_ak fbar_b puts v~_b in row a + 1 and v~_a in row b + 1."""
    K = vt.shape[1] - 1
    out = np.zeros((4, 2 * K + 1), dtype=complex)
    out[0] = np.convolve(vt[a], vt[b])                     # l + m = k, k = 0..2K
    c = np.correlate(vt[a], vt[b], "full")                 # c_d at d + K, d = -K..K
    out[0, 1:K + 1] += c[K + 1:] + np.conj(c[K - 1::-1])
    out[1 + a, :K + 1] += vt[b]
    out[1 + b, :K + 1] += vt[a]
    out[:, 0] = 0.0
    return out


def _product_coefficients(vt: np.ndarray, fbar: np.ndarray, a: int, b: int) -> np.ndarray:
    """P_k (N, 2K + 1) of (fbar_a + v_a)(fbar_b + v_b) at k = 0..2K (k = 0 left out)."""
    return np.column_stack([np.ones(fbar.shape[0]), fbar]) @ _product_table(vt, a, b)


def _amplitudes(phi, table) -> np.ndarray:
    """a_k = sum_s phi_s T_sk (N, M, R, nb) from phi (N, S) real and T (S, M, R, nb)."""
    S = table.shape[0]
    flat = np.ascontiguousarray(table).reshape(S, -1).view(float)
    return (phi @ flat).view(complex).reshape((phi.shape[0],) + table.shape[1:])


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


def _point_sums(model, terms, w0, phasors, points: int, width: int) -> np.ndarray:
    """S_q (P N, 4, nc, width) of :func:`slaved_response` for the tone coefficients
    ``terms`` (:func:`_tone_terms`) at ``points`` = P N points: P sets of the N
    times of ``phasors``, e^{j k w0 t} (N, 2K + 1). With b_k = sum_r a_kr u_r (real
    basis vectors u_r, complex amplitudes a_kr = sum_s phi_s T_skr, phi real)
    the sums over the harmonics are those of the constant T_s, the same for
    the P sets:

        S_q = sum_r u_r sum_s phi_s 2 Re sum_k e^{j nu_k t} T_skr / (j nu_k)^q."""
    n = phasors.shape[0]
    out = np.zeros((points, 4, model.n_core, width))
    for k, basis, phi, table, row0, cols in terms:
        jn = 1j * w0 * k
        weights = phasors[:, None, k] / jn ** np.arange(1, 5)[:, None]           # (N, 4, M)
        S, M, R, nb = table.shape
        G = 2 * (weights.reshape(4 * n, M) @ np.moveaxis(table, 1, 0).reshape(M, -1)).real
        sums = np.einsum("pns,nqsx->pnqx", phi.reshape(-1, n, S), G.reshape(n, 4, S, R * nb),
                         optimize=True)
        out[:, :, row0:row0 + 3, cols] = _combine(basis[:, None], sums.reshape(-1, 4, R, nb))
    return out


def _combine(basis, amp):
    """sum_r amp[..., r, j] basis[..., r, :, j]: the columns (..., 3, nb) from
    their basis vectors (..., R, 3, nb) and amplitudes (..., R, nb)."""
    out = amp[..., 0, None, :] * basis[..., 0, :, :]
    for r in range(1, amp.shape[-2]):
        out += amp[..., r, None, :] * basis[..., r, :, :]
    return out


#: Time step of the central differences for b' and A', s.
_DELTA = 1e-3


def _end_point_groups(model, flight, points):
    """The step-end points (:func:`_step_end_points`) phase by phase: their
    indices, times t, the points c = t clipped to [_DELTA, duration - _DELTA]
    and one drive (3 N samples) at c - _DELTA, c, c + _DELTA from that phase
    (:func:`_thirds` parts it)."""
    for p in np.unique(points[:, 0]).astype(int):
        sel = np.nonzero(points[:, 0] == p)[0]
        t = points[sel, 1]
        c = np.clip(t, _DELTA, flight.duration - _DELTA)
        yield p, sel, t, c, model.drive(flight.sample(np.concatenate([c - _DELTA, c, c + _DELTA]),
                                                      phase=p))


def _thirds(x):
    """An array (3 N, ...) of the three points c - _DELTA, c, c + _DELTA as its parts."""
    return np.split(x, 3)


def _drive_rows(drive, rows):
    """The drive at the samples ``rows``."""
    values = {f.name: getattr(drive, f.name) for f in dataclasses.fields(drive)}
    return dataclasses.replace(drive, **{
        name: x[rows] for name, x in values.items()
        if isinstance(x, np.ndarray) and x.ndim and x.shape[0] == len(drive)})


def _differences(lo, mid, hi, t, c):
    """(x, x', x'') at t from x at c - _DELTA, c, c + _DELTA (arrays (N, ...)):
    central differences about c, Taylor-continued from c back to t."""
    d1, d2 = (hi - lo) / (2 * _DELTA), (hi - 2 * mid + lo) / _DELTA**2
    s = (t - c).reshape((-1,) + (1,) * (mid.ndim - 1))
    if np.any(s != 0):
        return mid + d1 * s + d2 * s**2 / 2, d1 + d2 * s, d2
    return mid, d1, d2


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
    for _, sel, t, c, drive in _end_point_groups(model, flight, points):
        n = t.size
        drives = [_drive_rows(drive, slice(i * n, (i + 1) * n)) for i in range(3)]
        # linear in the coefficients: differences of the sums are the sums of the differences
        X = _differences(*(evaluate(d, t) for d in drives), t, c)
        A = _differences(*_thirds(core_dynamics(drive, model.earth, model.baro)), t, c)
        part = X + A[:2]
        if out is None:
            out = tuple(np.zeros((points.shape[0],) + x.shape[1:]) for x in part)
        for o, x in zip(out, part):
            o[sel] = x
    return out, inverse


def _tone_terms(model, blocks, vt, drive, upto: int | None = None) -> list:
    """The tone coefficients b_k of the vibrated blocks, factored.

    Block by block, b_k (N, M, 3, nb) on the block's three rows (tilt for
    gyros, velocity for accelerometers) at its live harmonics (2K for the
    anisoelastic products, K for the linear columns; none above ``upto``) is

        b_k[:, :, j] = sum_r a_kr[:, j] u_r[:, :, j],    a_kr = sum_s phi_s T_skr,

    u_r real basis vectors (N, R, 3, nb) that turn with C_s^n, the complex
    amplitudes a_kr linear in real phi_s (N, S) with constant T (S, M, R, nb):
    for the anisoelastic products R = 1, u = -C_s^n e_i, a_k = P_ik and
    phi = (1, fbar) (:func:`_product_table`); for the linear columns R = 3 (the
    sensor axes a), u_a = +-C_s^n c(e_a) (the block's columns at f_s = e_a),
    a_ka = v~_ak and phi = 1. Returns (harmonics k (M,), u, phi, T, first row,
    columns) per block with a term."""
    from covins.vibration.rectification import PAIRS

    layout, n = model.layout, len(drive)
    pos, terms = 0, []
    for block in blocks:
        width = layout[block.name].stop - layout[block.name].start
        cols = slice(pos, pos + width)
        pos += width
        if block.type.name == "gyro_g2":
            table = np.stack([_product_table(vt, a, b)[:, 1:] for a, b in PAIRS], -1)  # (4, 2K, 3)
            live = np.any(table != 0, axis=(0, 2))
            if upto is not None:
                live[upto:] = False
            if not live.any():
                continue
            phi = np.column_stack([np.ones(n), drive.f_s])
            terms.append((np.nonzero(live)[0] + 1, -drive.c_sn[:, None], phi,
                          table[:, live, None, :], 6, cols))
        else:
            live = np.any(vt[:, 1:] != 0, axis=0)
            if not live.any():
                continue
            unit = unit_force_columns(block.type)                         # (3 axes, 3, nb)
            row0, sign = (6, -1.0) if block.type.target == "gyro" else (3, 1.0)
            basis = sign * (drive.c_sn[:, None] @ unit[None])            # (N, 3 axes, 3, nb)
            table = np.broadcast_to(vt[:, 1:][:, live].T[None, :, :, None],
                                    (1, int(live.sum()), 3, width))
            terms.append((np.nonzero(live)[0] + 1, basis, np.ones((n, 1)), table, row0, cols))
    return terms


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

def _affected(model, blocks) -> np.ndarray:
    """The columns (into the sensor states) of the vibrated blocks, in order."""
    layout, nc = model.layout, model.n_core
    return np.concatenate([np.arange(layout[b.name].start, layout[b.name].stop) - nc
                           for b in blocks] + [np.zeros(0, dtype=int)]).astype(int)


def _tone_forces(drive, vt) -> np.ndarray:
    """f_k = C_s^n v~_k at the tones, harmonic first (K + 1, N, 3) complex."""
    n = len(drive)
    f = drive.c_sn.reshape(3 * n, 3) @ vt                                  # (3 N, K + 1)
    return f.T.reshape(-1, n, 3)


def _skew(v):
    out = np.zeros(v.shape[:-1] + (3, 3), dtype=v.dtype)
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


_ATT, _VEL = slice(6, 9), slice(3, 6)


def neumann_sum(a1, a2, x0, x1, x2, weights=(1, 1, 1)):
    """The Neumann sum of L^{-1} on the velocity rows, x0 + A x1 + A^2 x2
    (each x on the velocity rows, (..., 3, m); a1, a2 the velocity columns of
    A and A^2, (..., n_c, 3)), with ``weights`` on the three terms: (..., n_c, m)."""
    out = weights[1] * (a1 @ x1) + weights[2] * (a2 @ x2)
    out[..., _VEL, :] += weights[0] * x0
    return out


def _tilt_terms(terms, A, w0):
    """X_k = L_k^{-1} b_k on the tilt rows, two Neumann terms:
    b_k / (j nu_k) + A b_k / (j nu_k)^2, b_k on its block's rows. The second
    matters where the first cancels in the sculling (a tone against itself: the
    constant part of conj(A_k) B_k / (j nu) is then zero); the third is a
    further |A| / nu ~ 1e-7 smaller.

    With b_k = sum_r a_kr u_r (:func:`_tone_terms`) it is a sum over the
    basis vectors, X_k = sum_r a_kr / (j nu_k) (u_r + (A u_r) / (j nu_k)), u_r
    itself on the tilt rows only for the gyro blocks. Per block: harmonics k,
    the amplitudes harmonic first (M, N, R, nb), u_r on the tilt rows
    (None for the accelerometers), A u_r there, and the columns."""
    out = []
    for k, basis, phi, table, row0, cols in terms:
        Au = A[:, None, _ATT, row0:row0 + 3] @ basis                      # (N, R, 3, nb)
        out.append((k, np.moveaxis(_amplitudes(phi, table), 1, 0),
                    basis if row0 == 6 else None, Au, cols))
    return out


def _force_sums(c_sn, v, phi, table, weights):
    """sum_k w_k a_kr f_k (N, R, 3, nb) with f_k = C_s^n v_k (``v`` (3, M) at the
    term's harmonics) and a_kr = sum_s phi_s T_skr (:func:`_tone_terms`):
    C_s^n sum_s phi_s Q_s with the constant Q_s = sum_k w_k v_k T_skr."""
    S, M, R, nb = table.shape
    Q = np.einsum("im,smx->six", v * weights, table.reshape(S, M, R * nb))   # (S, 3, R nb)
    X = (phi @ Q.reshape(S, -1)).reshape(-1, 3, R * nb)
    out = (c_sn @ X.real + 1j * (c_sn @ X.imag)).reshape(-1, 3, R, nb)
    return np.moveaxis(out, 1, 2)


def _cross_columns(g, basis):
    """sum_r g_r x u_r, column by column: g (..., N, R, 3, nb), u the basis
    vectors (N, R, 3, nb): (..., N, 3, nb)."""
    out = np.empty(g.shape[:-3] + g.shape[-2:], dtype=g.dtype)
    for i, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        out[..., i, :] = (g[..., a, :] * basis[..., b, :]
                          - g[..., b, :] * basis[..., a, :]).sum(axis=-2)
    return out


def sculling_couplings(model, drives, cores, dt) -> tuple[np.ndarray, np.ndarray]:
    """The sculling drift 2 Re sum_k conj(A_k) L_k^{-1} B_k as a constant coupling
    (N, n_c, n_s) from the sensor coefficients to the velocity rows (see above),
    at the two Gauss points of each step (their ``drives``, core blocks
    ``cores``, ``dt`` = the time between them).

    The tilt oscillation takes its slowly varying correction,
    X_k = L^{-1} B_k - L^{-2} B_k', with B_k' the slope between the two points:
    in a turn the correction is a relative rate / nu ~ 5e-4 of the drift, 2e-5
    of the sigmas, and the slope's own error a few per cent of that.

    conj(A_k) X_k is conj(f_k) x X_k on the velocity rows; with
    X_k = sum_r a_kr / (j nu_k) (u_r + A u_r / (j nu_k)) (:func:`_tilt_terms`)
    and B_k = sum_r a_kr u_r at the two points (1, 2) the sum over the tones
    comes first, g_r^(p) = sum_k conj(f_k) a_kr / (j nu_k)^p, and

        sum_k conj(f_k) x X_k = sum_r g_r^(1) x u_r + g_r^(2) x A u_r
                                - (g2_r^(2) x u2_r - g1_r^(2) x u1_r) / dt,

    g2, g1 with the amplitudes of the two points (f_k at the point's own)."""
    vt, w0 = harmonic_coefficients(model.vibration_tones)
    K = vt.shape[1] - 1
    blocks = _vibrated_blocks(model)
    affected = _affected(model, blocks)
    n, m = len(drives[0]), affected.size
    terms = [_tone_terms(model, blocks, vt, d, upto=K) for d in drives]
    out = []
    for i, (d, A) in enumerate(zip(drives, cores)):
        total = np.zeros((n, 3, m))                     # Re sum_k conj(f_k) x X_k (u real)
        for k, u, phi, table, row0, cols in terms[i]:
            v, jn = np.conj(vt[:, k]), 1j * w0 * k
            Au = A[:, None, _ATT, row0:row0 + 3] @ u
            total[..., cols] += _cross_columns(_force_sums(d.c_sn, v, phi, table,
                                                           1 / jn**2).real, Au)
            if row0 == 6:
                total[..., cols] += _cross_columns(_force_sums(d.c_sn, v, phi, table,
                                                               1 / jn).real, u)
        for sign, other in ((1.0, terms[1]), (-1.0, terms[0])):       # - L^{-2} B_k'
            for k, u, phi, table, row0, cols in other:
                if row0 == 6:
                    g = _force_sums(d.c_sn, np.conj(vt[:, k]), phi, table,
                                    1 / (1j * w0 * k) ** 2).real
                    total[..., cols] -= sign * _cross_columns(g, u) / dt[:, None, None]
        c = np.zeros((n, model.n_core, model.layout.size - model.n_core))
        c[:, _VEL, affected] = 2 * total
        out.append(c)
    return out[0], out[1]


#: Points per block (at most) in W's pair sums (its temporaries, ~0.5 MB at 128, stay small).
_POINTS = 128


def _pair_sums(tilt, fpt, ph, R, w0, m: int) -> np.ndarray:
    """Re of W's pair sums S_q (3, N, 3, m), q = 1..3 (:func:`oscillating_parts`),
    from the tilt terms (:func:`_tilt_terms`), e_k f_k (K, N, 3), the phasors
    e_l (2K, N) and the stacked R_q (3K, 4K).

    With e_l X_l^(+-) = sum_r alpha_lr^(+-) (u_r / (j nu_l)^(+-) + A u_r / (j nu_l)^(+-)2),
    alpha^(+) = e_l a_lr and alpha^(-) its conjugate (u real; (j nu)^(-) = -j nu), the
    R_q products, with the powers of 1 / (j nu_l) on their columns, act on the
    amplitudes (one matrix product for all q, both Neumann terms and +-), the sums
    over k on e_k f_k, and one cross product per basis vector is left."""
    K, n = fpt.shape[:2]
    S = np.zeros((3, n, 3, m))
    for k, amp, u, Au, cols in tilt:
        M = k.size
        alpha = np.empty((2 * M, n) + amp.shape[2:], dtype=complex)       # (+-, N, R, nb)
        alpha[:M] = amp * ph[k - 1][:, :, None, None]
        alpha[M:] = np.conj(alpha[:M])
        jn = np.concatenate([1j * w0 * k, -1j * w0 * k])
        Rk = R[:, np.concatenate([k - 1, 2 * K + k - 1])]
        Rk = np.concatenate([Rk / jn, Rk / jn**2])                        # (2 3K, 2M)
        beta = (Rk @ alpha.reshape(2 * M, -1)).reshape((2, 3, K) + alpha.shape[1:])
        g = np.einsum("kni,pqknrj->qpnrij", fpt, beta, optimize=True).real
        S[..., cols] += _cross_columns(g[:, 1], Au)
        if u is not None:
            S[..., cols] += _cross_columns(g[:, 0], u)
    return S


def oscillating_parts(model, drive, t, A, terms=None,
                      phasors=None) -> tuple[np.ndarray, np.ndarray]:
    """Y (N, n_c, n_c) and W + V (N, n_c, n_s) at the times t (see above).

    With weights over the tones, F_q = sum_k e^{j nu_k t} f_k / (j nu_k)^q,

        Y = 2 Re [A(F_1) + A_bar A(F_2) + A_bar^2 A(F_3)],
        V = -2 Re [A(F_2) B + 2 A_bar A(F_3) B + 3 A_bar^2 A(F_4) B]     (L^{-2}),
        W = 2 Re sum_q A_bar^{q-1} sum_{k, l, +-} e^{j mu t} f_k x X_l^(+-) / (j mu)^q,

    mu = nu_k +- nu_l != 0, A(F) the matrix with [F x] in the velocity-from-tilt
    block, X_l^(+) = X_l (:func:`_tilt_terms`, tilt rows), X_l^(-) = conj(X_l).
    The A_bar terms matter through the altitude row (A_bar takes the vertical
    velocity oscillation into altitude). With phasors e_k = e^{j nu_k t} the
    pair sums factor, e^{j mu t} = e_k e_l^(+-): W's sums are
    sum_k (e_k f_k) x (R_q^(+-) (e_l^(+-) X_l^(+-)))_k, R_q^(+-) the constant
    matrices (j (nu_k +- nu_l))^-q; with X_l factored into its basis vectors
    (:func:`_tilt_terms`) the products act on the amplitudes and the sums over k
    on e_k f_k before the cross products. B enters V only through its columns
    that reach the tilt rows.

    ``terms`` are the tone coefficients of ``drive`` (:func:`_tone_terms`),
    ``phasors`` e^{j k w0 t} (N, 2K + 1), when the caller has them already.
    """
    vt, w0 = harmonic_coefficients(model.vibration_tones)
    blocks = _vibrated_blocks(model)
    if terms is None:
        terms = _tone_terms(model, blocks, vt, drive)
    n, nc, K = len(drive), model.n_core, vt.shape[1] - 1
    nu = w0 * np.arange(2 * K + 1)
    tone = nu[1:K + 1]
    if phasors is None:
        phasors = np.exp(1j * nu[None, :] * t[:, None])
    ph = phasors[:, 1:].T                                                  # e_l (2K, N), l = 1..2K
    fpt = ph[:K, :, None] * _tone_forces(drive, vt)[1:]                    # e_k f_k (K, N, 3)
    # only real parts reach the core, and A is real: 2 Re [x0 + A x1 + A^2 x2] is
    # 2 (Re x0 + A Re x1 + A^2 Re x2), so F_q, the pair sums and the products are real
    Fq = [np.einsum("kni,k->ni", fpt, (1.0 / (1j * tone)) ** q).real for q in range(1, 5)]
    a1, a2 = np.ascontiguousarray(A[:, :, _VEL]), np.ascontiguousarray((A @ A)[:, :, _VEL])

    def neumann(x0, x1, x2, weights=(1, 1, 1)):   # 2 [x0 + A x1 + A^2 x2], x real
        return 2 * neumann_sum(a1, a2, x0, x1, x2, weights)

    Y = np.zeros((n, nc, nc))
    Y[:, :, _ATT] = neumann(*(_skew(F) for F in Fq[:3]))
    Bbar = model.evaluate(drive).coupling
    V = np.zeros((n, nc, Bbar.shape[2]))
    cols = np.nonzero(np.any(Bbar[:, _ATT] != 0, axis=(0, 1)))[0]   # B's columns on the tilt rows
    if cols.size:
        Bt = Bbar[:, _ATT][:, :, cols]
        V[:, :, cols] = -neumann(*(_skew(F) @ Bt for F in Fq[1:]), weights=(1, 2, 3))
    mu = tone[:, None] + np.concatenate([nu[1:], -nu[1:]])[None, :]        # (K, 4K)
    live = mu != 0
    inv = np.where(live, 1.0 / (1j * np.where(live, mu, 1.0)), 0.0)
    R = np.concatenate([inv ** q for q in (1, 2, 3)])                      # (3K, 4K)
    affected = _affected(model, blocks)
    tilt = _tilt_terms(terms, A, w0)
    S = np.empty((3, n, 3, affected.size))
    edges = np.linspace(0, n, -(-n // _POINTS) + 1).astype(int)
    for lo, hi in zip(edges[:-1], edges[1:]):   # in blocks of points: small temporaries
        p = slice(lo, hi)
        S[:, p] = _pair_sums([(k, a[:, p], None if u is None else u[p], Au[p], cols)
                              for k, a, u, Au, cols in tilt], fpt[:, p], ph[:, p], R, w0,
                             affected.size)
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


def end_point_parts(model, flight, t0, h):
    """Z (the sensor columns' slaved response, on ``affected``), Y and W + V
    (:func:`oscillating_parts`; zero without the core coupling) at the unique
    (flight phase, time) points of the step ends, each from the step's own
    flight phase, with the point of each step's start (first N) and end
    (last N) and the affected columns.

    Returns
    -------
    Z : ndarray (P, n_c, len(affected))
    Y : ndarray (P, n_c, n_c)
    WV : ndarray (P, n_c, n_s)
    inverse : ndarray (2 N,)
    affected : ndarray
    """
    from covins.models.core import core_dynamics

    vt, w0 = harmonic_coefficients(model.vibration_tones)
    nc, K = model.n_core, vt.shape[1] - 1
    ns = model.layout.size - nc
    blocks = _vibrated_blocks(model)
    affected = _affected(model, blocks)
    points, inverse = _step_end_points(flight, t0, h)
    Z = np.zeros((points.shape[0], nc, affected.size))      # the sensor columns' y
    Y = np.zeros((points.shape[0], nc, nc))
    WV = np.zeros((points.shape[0], nc, ns))
    for p, sel, t, c, drive in _end_point_groups(model, flight, points):
        phasors = np.exp(1j * (w0 * np.arange(2 * K + 1))[None, :] * t[:, None])
        terms = _tone_terms(model, blocks, vt, drive)          # at c - _DELTA, c, c + _DELTA
        cores = _thirds(core_dynamics(drive, model.earth, model.baro))
        # linear in the coefficients: differences of the sums are the sums of the differences
        sums = _point_sums(model, terms, w0, phasors, len(drive), affected.size)
        A, dA, _ = _differences(*cores, t, c)
        Z[sel] = _slaved_from_sums(A, dA, *_differences(*_thirds(sums), t, c))
        if not model.vibration_core:
            continue
        if np.all(c == t):              # the middle points are those at t
            mid = slice(t.size, 2 * t.size)
            drive, A = _drive_rows(drive, mid), cores[1]
            tm = [(k, u[mid], phi[mid], table, row0, cols)
                  for k, u, phi, table, row0, cols in terms]
        else:
            drive = model.drive(flight.sample(t, phase=p))
            A, tm = core_dynamics(drive, model.earth, model.baro), None
        Y[sel], WV[sel] = oscillating_parts(model, drive, t, A, tm, phasors)
    return Z, Y, WV, inverse, affected


def refuse_white_inputs(model, columns, phases: str) -> None:
    """Raise if the vibration's oscillation reaches a white input among the
    sensor columns ``columns`` (into s): it needs the input's value at an
    instant, which a white input has not."""
    states = [model.layout.states[model.n_core + int(c)] for c in columns]
    white = [s.name for s in states if s.kind == "white"]
    if white:
        raise ValueError(f"{phases} vibration reaches the white input {white[0]!r}; its "
                         "oscillation needs the input's value, which a white input has not")


def fixed_phase_step(model, flight, t0, h, ops, white=()):
    """The step operators with every oscillatory term of fixed-phase vibration.

    ``ops`` (:class:`covins.covariance.discretize.StepOperators`) are those of
    the slow system (the rectified constant and the sculling drift in its
    coupling, :func:`sculling_couplings`). With x_c = (I + Y) x_slow + Z s (see
    above; Y, Z at the step ends from the step's own flight phase,
    :func:`end_point_parts`) and over a step from t0 to t1 x_slow+ = a x_slow
    + b s + w, s+ = d s + w_s (the slow system's noises w, w_s), a step is

        x_c+ = (I + Y1) [a (I - Y0) (x_c - Z0 s) + b s + w] + Z1 (d s + w_s):

        phi_a' = (I + Y1) a (I - Y0),
        phi_b' = (I + Y1) (b - a (I - Y0) Z0) + Z1 diag(d),
        q_cs'  = (I + Y1) q_cs + Z1 diag(q_ss),
        q_cc'  = (I + Y1) q_cc (I + Y1)^T
                 + sum_j [(I + Y1) q_cs,j z_j^T + z_j q_cs,j^T (I + Y1)^T + q_ss,j z_j z_j^T]

    (z_j the column j of Z1, summed over each noise slot's states). Without
    the core coupling (Y = W = V = 0) this is the end-point form
    b + Z1 d - a Z0 of the sensor columns, and the noise gains only the Z1 w_s
    terms. A white input (``white``, into s) has no value at t1, so Z may not
    reach one.
    """
    n = t0.size
    Z, Y, WV, inverse, affected = end_point_parts(model, flight, t0, h)
    Z0, Z1 = np.zeros(ops.phi_b.shape), np.zeros(ops.phi_b.shape)
    Z0[:, :, affected], Z1[:, :, affected] = Z[inverse[:n]], Z[inverse[n:]]
    if model.vibration_core:
        Z0 += WV[inverse[:n]]
        Z1 += WV[inverse[n:]]
        right = ops.phi_a @ (np.eye(ops.phi_a.shape[1]) - Y[inverse[:n]])
        left = np.eye(ops.phi_a.shape[1]) + Y[inverse[n:]]
        phi_a, phi_b = left @ right, left @ (ops.phi_b - right @ Z0)
        q_cs = left @ ops.q_cs
        q_cc = left[:, None] @ ops.q_cc @ np.swapaxes(left, 1, 2)[:, None]
    else:
        phi_a, phi_b = ops.phi_a, ops.phi_b - ops.phi_a @ Z0
        q_cs, q_cc = ops.q_cs, ops.q_cc.copy()
    white = np.asarray(white, dtype=int)
    refuse_white_inputs(model, white[np.any(Z1[:, :, white] != 0, axis=(0, 1))], "fixed-phase")
    slots = ops.slots or tuple(np.array([j]) for j in ops.noisy)
    for k, states in enumerate(slots):           # the noise w_s through Z1
        for j in states:
            z, c = Z1[:, :, j], q_cs[:, :, j]
            if not np.any(z):
                continue
            zc = z[:, :, None] * c[:, None, :]
            q_cc[:, k] += zc + np.swapaxes(zc, 1, 2) + ops.q_ss[:, j, None, None] * (
                z[:, :, None] * z[:, None, :])
    q_cs = q_cs + Z1 * ops.q_ss[:, None, :]
    return dataclasses.replace(ops, phi_a=phi_a, phi_b=phi_b + Z1 * ops.phi_d[:, None, :],
                               q_cs=q_cs, q_cc=q_cc)
