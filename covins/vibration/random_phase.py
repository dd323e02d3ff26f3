"""The oscillatory part of vibration with random phases: its exact expected covariance.

With random tone phases the vibration terms at the tone frequencies (and
their sums and differences) of the specific force multiply sensor
coefficients s that are random constants (g-sensitive gyro drift, g^2
(anisoelastic) drift, accelerometer scale factor and misalignment). Written
as in :mod:`covins.vibration.oscillatory`, the core error is

    x_c = u + sum_c 2 Re(e^{j theta_c} J_c s),    J_c' = F_cc J_c + b_c(t) e^{j nu_c t},  J_c(0) = 0,

where u carries everything else and c runs over the *phase monomials* of
the forcing: e^{j alpha_ak} (axis a, tone k, at nu_k; the terms linear in the
vibration: g-sensitive, scale-factor and misalignment columns, and the
static g x vibration part fbar_a v_b of the anisoelastic product) and, for
the anisoelastic product v_a v_b of gyro i, e^{j (alpha_al + alpha_bm)}
(at nu_l + nu_m) and e^{j (alpha_al - alpha_bm)} (l > m) or
e^{j (alpha_bm - alpha_al)} (m > l) (at |nu_l - nu_m|). Every b_c depends on
the monomial only through a constant amplitude, so one unit response per
(axis, tone) and per (gyro, frequency) suffices.

Taking the expectation over the phases, with s independent of them and the
harmonics' phases independent and uniform:

- E[e^{j theta_c}] = 0 and E[e^{j (theta_c + theta_c')}] = 0 for monomials of
  positive frequency, so the oscillatory part is uncorrelated with u and
  with s, and only E[e^{j (theta_c - theta_c')}] remains:

      E[x_c x_c^T] = E[u u^T] + 2 Re sum_{c, c'} E[e^{j (theta_c - theta_c')}] J_c P_ss J_c'^H;

- linear monomials of one harmonic: E[e^{j (alpha_ak - alpha_bk)}] = C_ab, 1 on
  the diagonal and gamma e^{j phase} for a coherent pair (the environment's
  ``coherence`` and ``relative_phase``, phase of the first axis of the pair
  minus the second's), so

      dP = 2 Re sum_k sum_ab (A_ak A_bk / 4) C_ab U_ak P_ss U_bk^H;

- product monomials of gyro i (pair (a, b)) at harmonic k, amplitude
  A A / 4 each: mutually uncorrelated for independent axes; for a coherent
  pair the sum monomials (l, m) and (m, l) correlate by gamma^2 and the two
  difference monomials with the same (l, m) by gamma^2 e^{2 j phase}, so
  W_ik = E|sum_c amp_c e^{j theta_c}|^2 and

      dP = 2 sum_{i, k} W_ik sigma_{D_i}^2 Re(u_ik u_ik^H);

  products of different gyros do not correlate (independent D_i).

This is exact when the affected sensor coefficients are random constants,
as in the seed's model (a Markov coefficient is refused). The unit responses
follow the end-point form of fixed phases (exact also where C_s^n turns
within a step): J = y + Phi H, y the slowly varying particular solution and
H a homogeneous transient that changes only where a flight phase starts
(:class:`ChunkResponses`); the part of the quadratic form in y alone is
free of the phasors, so no response is stepped one step at a time. With
diffusing phases the same expression is used: the phase wander over the
response time 1 / nu of a tone changes it by a relative O(s2 / nu) (1e-4 for
the seed's wander at 51 Hz) of a term that is itself ~1e-4 of the vibration
error. The vibration in the core's f^n x tilt coupling: its sculling drift
(zero frequency, so it does not average out) is carried by
:mod:`covins.vibration.sculling`; the start of the slow state they imply
(x_slow(0) = (I - Y0)(x_c(0) - Z0 s)) by :mod:`covins.vibration.start_value`,
which also sets the responses' start; the oscillations themselves at the
output times (Y, W, V of :func:`covins.vibration.oscillatory.fixed_phase_step`)
are not, measured in docs/vibration.md (1.6e-5 of the horizontal velocity
sigmas after 1 s, 1.6e-8 after 60 s, at rest).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.models.blocks import unit_force_columns
from covins.vibration.rectification import PAIRS

try:  # numba compiles the running product; without it the Python loop runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["RandomPhaseTerms", "ResponseWeights", "ChunkResponses", "random_phase_terms",
           "slaved_responses", "chunk_responses", "advance_responses", "weight_matrices"]

_LINEAR_IN_F = ("gyro_g", "accel_scale_factor", "accel_misalignment")


@dataclass(frozen=True)
class RandomPhaseTerms:
    """The unit responses' layout and their phase-moment weights.

    Attributes
    ----------
    linear_omega : ndarray (K1,)
        Tone frequencies, rad/s (the linear monomials e^{j alpha_ak}).
    linear_weight : ndarray (K1, 3, 3) complex
        (A_ak A_bk / 4) C_ab.
    pair_omega : ndarray (K2,)
        Sum and difference frequencies of the anisoelastic products, rad/s.
    pair_weight : ndarray (3, K2)
        W_ik, m^4/s^8, per gyro and frequency.
    affected : ndarray (m,)
        Sensor-state indices (from the first sensor state) of the affected columns.
    g2 : ndarray (3,)
        Positions in ``affected`` of the anisoelastic states of the X, Y, Z gyros.
    """

    linear_omega: np.ndarray
    linear_weight: np.ndarray
    pair_omega: np.ndarray
    pair_weight: np.ndarray
    affected: np.ndarray
    g2: np.ndarray

    @property
    def live(self) -> list[tuple[int, int]]:
        """The (axis a, affected state j) forcing columns that can be nonzero:
        every axis for the linear blocks, the pair's two axes for gyro i's D
        (its static g x vibration terms fbar_a v_b + v_a fbar_b)."""
        g2 = {int(j): i for i, j in enumerate(self.g2) if j >= 0}
        return [(a, j) for j in range(self.affected.size) for a in range(3)
                if j not in g2 or a in PAIRS[g2[j]]]

    @property
    def gyros(self) -> list[int]:
        """The gyros whose D is a source (their product monomials)."""
        return [i for i in range(3) if self.g2[i] >= 0]

    @property
    def n_columns(self) -> int:
        """Columns of the unit responses: (K1 tones, live) then (K2 frequencies, gyros)."""
        return self.linear_omega.size * len(self.live) + self.pair_omega.size * len(self.gyros)

    @property
    def frequencies(self) -> np.ndarray:
        """The linear then the product frequencies, rad/s."""
        return np.concatenate([self.linear_omega, self.pair_omega])

    @property
    def column_states(self) -> np.ndarray:
        """The affected state (index into ``affected``) of each column of
        [Re | Im] (2 M,): the j of (a, j), then gyro i's D."""
        live = [j for _, j in self.live]
        states = np.concatenate([np.tile(live, self.linear_omega.size),
                                 np.tile(self.g2[self.gyros], self.pair_omega.size)])
        return np.tile(states, 2).astype(np.int64)

    @functools.cached_property
    def forcing_layout(self) -> tuple[np.ndarray, np.ndarray]:
        """The forcing columns w that drive a response, grouped by state, and
        the bounds: state j's are ``w[bounds[j]:bounds[j + 1]]``."""
        m = self.affected.size
        w = sorted({a * m + j for a, j in self.live} | {3 * m + g for g in self.gyros},
                   key=lambda c: (self._forcing_state(c), c))
        counts = np.bincount([self._forcing_state(c) for c in w], minlength=m)
        return np.array(w, dtype=np.int64), np.concatenate([[0], np.cumsum(counts)])

    def _forcing_state(self, w: int) -> int:
        m = self.affected.size
        return int(self.g2[w - 3 * m]) if w >= 3 * m else w % m

    @functools.cached_property
    def phasor_map(self):
        """U: the responses' slaved parts from the forcing terms, a sparse
        matrix (2 F x 4 n_w, 2 M) of 2 F blocks of 4 n_w rows.

        With X (n_c, 4 n_w) the X_q of :func:`_slaved_terms` at the forcing
        columns of ``forcing_layout`` (column 4 w + q) and
        e(t) = [cos nu_f t | sin nu_f t] over the F ``frequencies``,

            y(t) = X sum_b e_b(t) U_b,

        [Re | Im] of y_c = X_q[:, w_c] e^{j nu_f t} / (j nu_f)^(q+1) summed over
        q, for the column c at (frequency f, forcing column w): eight entries
        per column."""
        from scipy import sparse

        freq, col = self.column_maps()
        M, F = freq.size, self.frequencies.size
        w, _ = self.forcing_layout
        where = {int(x): i for i, x in enumerate(w)}
        pos = np.array([where[int(x)] for x in col], dtype=np.int64)
        coef = 1.0 / (1j * self.frequencies[:, None]) ** np.arange(1, 5)        # (F, 4)
        q, c = np.arange(4)[None, :], np.arange(M)[:, None]
        row_cos = (freq[:, None] * w.size + pos[:, None]) * 4 + q              # (M, 4)
        row_sin = row_cos + F * 4 * w.size
        cf = coef[freq]
        # c e^{j nu t} = (Re c cos - Im c sin) + j (Re c sin + Im c cos)
        rows = np.concatenate([row_cos, row_sin, row_cos, row_sin], axis=None)
        c = np.broadcast_to(c, row_cos.shape)
        cols = np.concatenate([c, c, M + c, M + c], axis=None)
        vals = np.concatenate([cf.real, -cf.imag, cf.imag, cf.real], axis=None)
        return sparse.csr_matrix((vals, (rows, cols)), shape=(2 * F * 4 * w.size, 2 * M))

    @property
    def n_forcing_terms(self) -> int:
        """4 n_w: the columns of X."""
        return 4 * self.forcing_layout[0].size

    def column_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Per unit-response column: its frequency (index into ``frequencies``)
        and its forcing column (index into the w of :func:`forcing_columns`)."""
        m, K1, K2 = self.affected.size, self.linear_omega.size, self.pair_omega.size
        live, gyros = self.live, self.gyros
        freq = np.concatenate([np.repeat(np.arange(K1), len(live)),
                               np.repeat(K1 + np.arange(K2), len(gyros))])
        col = np.concatenate([np.tile([a * m + j for a, j in live], K1),
                              np.tile([3 * m + g for g in gyros], K2)])
        return freq.astype(np.int64), col.astype(np.int64)


def _coherence_matrix(env) -> np.ndarray:
    """C_ab = E[e^{j (alpha_a - alpha_b)}] at any one tone."""
    C = np.eye(3, dtype=complex)
    for k, (a, b) in enumerate(PAIRS):
        C[a, b] = env.coherence[k] * np.exp(1j * env.relative_phase[k])
        C[b, a] = np.conj(C[a, b])
    return C


def _pair_weights(env, a: int, b: int, gamma: float, phase: float) -> dict[float, float]:
    """Frequency (Hz) -> E|sum of the product monomials of v_a v_b there|^2."""
    A, f = env.amplitude, np.asarray(env.frequency)
    W: dict[float, float] = {}

    def add(freq, value):
        key = round(float(freq), 9)
        W[key] = W.get(key, 0.0) + value

    rho_diff = gamma**2 * np.cos(2 * phase)
    for l in range(f.size):
        for m in range(f.size):
            # e^{j (alpha_al + alpha_bm)}; its swap (m, l) correlates by gamma^2
            s = A[a, l] * A[b, m] / 4
            add(f[l] + f[m], s**2 + (gamma**2 * s * A[a, m] * A[b, l] / 4 if l != m else 0.0))
            if l > m:
                # e^{j (alpha_al - alpha_bm)} and e^{j (alpha_bl - alpha_am)} at f_l - f_m
                d1, d2 = A[a, l] * A[b, m] / 4, A[b, l] * A[a, m] / 4
                add(f[l] - f[m], d1**2 + d2**2 + 2 * rho_diff * d1 * d2)
    return W


_last_terms: list = [None, None]          # (model, terms) of the last call


def random_phase_terms(model) -> RandomPhaseTerms | None:
    """The oscillatory terms of a model with random-phase vibration (None without).

    The propagator asks for them once per chunk of steps: the last model's
    terms are kept (models are immutable)."""
    cached, terms = _last_terms
    if cached is model:
        return terms
    terms = _random_phase_terms(model)
    _last_terms[:] = [model, terms]
    return terms


def _random_phase_terms(model) -> RandomPhaseTerms | None:
    env = getattr(model, "vibration_random", None)
    if env is None:
        return None
    layout, nc = model.layout, model.n_core
    names = [b.name for b in model.blocks if b.type.name in _LINEAR_IN_F + ("gyro_g2",)]
    affected = np.concatenate([np.arange(layout[n].start, layout[n].stop) - nc for n in names])
    # coefficients switched off (sigma 0) contribute nothing: leave their columns out
    affected = np.array([i for i in affected if layout.states[nc + i].sigma0 > 0], dtype=int)
    if affected.size == 0:
        return None
    for i in affected:
        state = layout.states[nc + i]
        if state.kind != "constant":
            raise InputError(f"random-phase vibration terms need random-constant sensor "
                             f"coefficients; {state.name} is {state.kind}", key="phases")
    g2_start = layout["gyro_g2"].start - nc if "gyro_g2" in layout else -10
    g2 = np.array([int(np.nonzero(affected == g2_start + i)[0][0]) if g2_start + i in affected
                   else -1 for i in range(3)])
    C = _coherence_matrix(env)
    A = env.amplitude
    lin_w = np.array([np.outer(A[:, k], A[:, k]) / 4 * C for k in range(A.shape[1])])
    weights = [_pair_weights(env, a, b, env.coherence[i], env.relative_phase[i])
               for i, (a, b) in enumerate(PAIRS)]
    freqs = sorted({f for w in weights for f, v in w.items() if v > 0})
    pair_w = np.array([[w.get(f, 0.0) for f in freqs] for w in weights]).reshape(3, len(freqs))
    return RandomPhaseTerms(2 * np.pi * np.asarray(env.frequency, dtype=float), lin_w,
                            2 * np.pi * np.array(freqs), pair_w, affected, g2)


def forcing_columns(model, terms: RandomPhaseTerms, drive) -> np.ndarray:
    """The real forcing columns b (N, n_c, w) of the unit responses: per unit
    vibration along sensor axis a, for each live (a, j) (the columns linear in
    f, and the static g x vibration part of the anisoelastic products), then
    -C_s^n e_i on the tilt rows for the product monomials of gyro i."""
    layout, nc = model.layout, model.n_core
    n, m = len(drive), terms.affected.size
    where = {int(c): i for i, c in enumerate(terms.affected)}
    att, vel = slice(6, 9), slice(3, 6)
    b = np.zeros((n, 3, nc, m))                   # (N, axis a, n_c, affected j)
    for block in model.blocks:
        name = block.type.name
        first = layout[block.name].start - nc
        mine = [(j, where[first + j]) for j in range(len(block.states)) if first + j in where]
        if not mine:
            continue
        own, cols = (np.array(x) for x in zip(*mine))
        if name in _LINEAR_IN_F:
            rows = att if block.type.target == "gyro" else vel
            sign = -1.0 if block.type.target == "gyro" else 1.0
            unit = unit_force_columns(block.type)[:, :, own]               # (3 axes, 3, k)
            b[:, :, rows, cols] = sign * np.einsum("nij,ajk->naik", drive.c_sn, unit)
        elif name == "gyro_g2":
            # static g x vibration: fbar_a v_b + v_a fbar_b of gyro i's pair (a, b)
            for i, c in zip(own, cols):
                pa, pb = PAIRS[i]
                b[:, pb, att, c] += -drive.c_sn[:, :, i] * drive.f_s[:, pa, None]
                b[:, pa, att, c] += -drive.c_sn[:, :, i] * drive.f_s[:, pb, None]
    bp = np.zeros((n, nc, 3))                   # gyro i's drift on the tilt rows: -C_s^n e_i
    bp[:, att, :] = -drive.c_sn
    return np.concatenate([b.transpose(0, 2, 1, 3).reshape(n, nc, 3 * m), bp], axis=2)


def _slaved_terms(A, dA, b, db, d2b) -> np.ndarray:
    """X_q (N, 4, n_c, w), q = 1..4: the slowly varying particular solution of
    J' = A(t) J + b(t) e^{j nu t} is p e^{j nu t}, p = sum_q X_q / (j nu)^q
    (:func:`covins.vibration.oscillatory.slaved_response`: L^{-1} b - L^{-2} b'
    - L^{-2} A' L^{-1} b + L^{-3} b'', L = j nu I - A, to (j nu)^-4)."""
    Ab, Adb, Ad2b = A @ b, A @ db, A @ d2b
    AAb = A @ Ab
    return np.stack([
        b,
        Ab - db,
        AAb - 2 * Adb - dA @ b + d2b,
        A @ AAb - 3 * (A @ Adb) - dA @ Ab - 2 * (A @ (dA @ b)) + 3 * Ad2b,
    ], axis=1)


def _slaved_points(model, terms: RandomPhaseTerms, flight, t0, h):
    """X (P, n_c, 4 n_w) of :attr:`RandomPhaseTerms.phasor_map` at the
    distinct (flight phase, time) points of the step ends, their times and,
    for each step's start (first N) and end (last N), its point.

    X_q (:func:`_slaved_terms`) from b, b', b'', A, A' at the step ends from
    the step's own flight phase
    (:func:`covins.vibration.oscillatory.step_end_derivatives`)."""
    from covins.vibration.oscillatory import step_end_derivatives

    (b, db, d2b, A, dA), inverse = step_end_derivatives(
        model, flight, t0, h, lambda d, t: forcing_columns(model, terms, d))
    w, _ = terms.forcing_layout                # X is linear in b column by column
    X = _slaved_terms(A, dA, b[..., w], db[..., w], d2b[..., w])      # (P, 4, nc, n_w)
    t = np.empty(X.shape[0])
    t[inverse] = np.concatenate([t0, t0 + h])
    return np.transpose(X, (0, 2, 3, 1)).reshape(X.shape[0], X.shape[2], -1), t, inverse


def _phasors(terms: RandomPhaseTerms, t: np.ndarray) -> np.ndarray:
    """e(t) = [cos nu_f t | sin nu_f t] (len(t), 2 F)."""
    x = terms.frequencies[None, :] * t[:, None]
    return np.concatenate([np.cos(x), np.sin(x)], axis=1)


def slaved_responses(model, terms: RandomPhaseTerms, flight, t0, h):
    """The slowly varying particular solution y = p(t) e^{j nu t} of every unit
    response at the step ends.

    p = sum_q X_q / (j nu)^q (:func:`_slaved_terms`): the real X_q serve every
    frequency sharing a forcing column (:attr:`RandomPhaseTerms.phasor_map`).

    Returns
    -------
    y : ndarray (P, n_c, 2 M)
        [Re | Im] of y at the P distinct (flight phase, time) points.
    inverse : ndarray (2 N,)
        Point of each step's start (first N) and end (last N).
    """
    X, t, inverse = _slaved_points(model, terms, flight, t0, h)
    return _responses_at(terms, X, t), inverse


def _responses_at(terms: RandomPhaseTerms, X: np.ndarray, t: np.ndarray) -> np.ndarray:
    """y = X sum_b e_b(t) U_b at a few points: (P, n_c, 2 M)."""
    return _responses_from(terms, X, _phasors(terms, t))


def _responses_from(terms: RandomPhaseTerms, X: np.ndarray, e: np.ndarray) -> np.ndarray:
    """y = X sum_b e_b U_b for the phasors e (P, 2 F) at the points: (P, n_c, 2 M)."""
    P, nc, width = X.shape
    if P == 0:
        return np.zeros((0, nc, terms.phasor_map.shape[1]))
    Xe = e[:, None, :, None] * X[:, :, None, :]                          # (P, nc, 2F, 4 n_w)
    return np.asarray(Xe.reshape(P * nc, -1) @ terms.phasor_map).reshape(P, nc, -1)


@dataclass(frozen=True)
class ChunkResponses:
    """The unit responses over a chunk of steps, ready for the quadratic form.

    Within a flight phase y (:func:`slaved_responses`) is one function of
    time, the same at the end of a step as at the start of the next, so the
    step recursion J(t1) = Phi J(t0) + y(t1) - Phi y(t0) (exact for the
    step's forcing, :func:`covins.vibration.oscillatory.slaved_response`)
    telescopes: from the start t_e of a *segment* (the chunk's first step,
    and every step that starts a new flight phase, where the one-sided y jumps)

        J(t) = y(t) + Phi(t, t_e) H_e,    H_e = J(t_e) - y(t_e+).

    With y = X U(t), U(t) = sum_b e_b(t) U_b (:attr:`RandomPhaseTerms.phasor_map`),
    the part of the quadratic form in y alone is phase-free: the weights G
    couple only columns of one frequency, whose phasors e^{j nu t} cancel, so

        y G y^T = X Omega X^T,    Omega = U(0) G U(0)^T (constant),

    one small product per record and state. Only H_e needs the previous
    chunk; everything here is formed for all records at once.

    Attributes
    ----------
    starts : ndarray (S,)
        First step of each segment.
    y_first, y_last : ndarray (S, n_c, 2 M)
        y at each segment's start and end.
    transition : ndarray (S, n_c, n_c)
        Phi over each segment.
    segment : ndarray (R,)
        The segment of each record.
    phi : ndarray (R, n_c, n_c)
        Phi(t_r, t_e) from the record's segment start.
    X : ndarray (R, n_c, 4 n_w)
        The slaved terms at the records.
    phasors : ndarray (R, 2 F)
        e(t) at the records.
    yy : ndarray (R, n_c, n_c)
        y G y^T.
    yy_diag : ndarray (R, m, n_c)
        Each affected state's share of its diagonal.
    yy_latlon : ndarray (R, m)
        ... of its element (1, 0).
    """

    starts: np.ndarray
    y_first: np.ndarray
    y_last: np.ndarray
    transition: np.ndarray
    segment: np.ndarray
    phi: np.ndarray
    X: np.ndarray
    phasors: np.ndarray
    yy: np.ndarray
    yy_diag: np.ndarray
    yy_latlon: np.ndarray


def _running_products_loop(phi, first):
    """Phi from each segment's start: out[k] = phi[k] ... phi[e] (e the last
    step with first[e] at or before k); a recursion, 9 x 9 per step."""
    n, nc = phi.shape[0], phi.shape[1]
    out = np.empty_like(phi)
    for k in range(n):
        if first[k]:
            out[k] = phi[k]
            continue
        for i in range(nc):
            for j in range(nc):
                acc = 0.0
                for m in range(nc):
                    acc += phi[k, i, m] * out[k - 1, m, j]
                out[k, i, j] = acc
    return out


_running_products = (njit(cache=True, nogil=True)(_running_products_loop) if njit is not None
                     else _running_products_loop)


def chunk_responses(model, terms: RandomPhaseTerms, flight, t0, h, phi_a, record,
                    weights: ResponseWeights) -> ChunkResponses:
    """The :class:`ChunkResponses` of the steps t0, h (transitions phi_a) with
    outputs after the local steps ``record`` (increasing)."""
    X, t, inverse = _slaved_points(model, terms, flight, t0, h)
    n = t0.size
    start_pt, end_pt = inverse[:n], inverse[n:]
    starts = np.concatenate([[0], 1 + np.nonzero(start_pt[1:] != end_pt[:-1])[0]])
    ends = np.concatenate([starts[1:] - 1, [n - 1]])
    first = np.zeros(n, dtype=bool)
    first[starts] = True
    cumulative = _running_products(np.ascontiguousarray(phi_a), first)
    record = np.asarray(record, dtype=int)
    X_rec = X[end_pt[record]]                                          # (R, nc, 4 n_w)
    R, nc = X_rec.shape[:2]
    m = len(weights.omega)
    yy = np.zeros((R, nc, nc))
    yy_diag, yy_latlon = np.empty((R, m, nc)), np.empty((R, m))
    for j, (cols, omega) in enumerate(zip(weights.forcing, weights.omega)):
        x = X_rec[:, :, cols]
        q = (x.reshape(-1, x.shape[-1]) @ omega).reshape(x.shape)
        yy += q @ np.swapaxes(x, 1, 2)
        yy_diag[:, j] = np.einsum("rik,rik->ri", q, x)
        yy_latlon[:, j] = np.einsum("rk,rk->r", q[:, 1], x[:, 0])
    points = np.concatenate([start_pt[starts], end_pt[ends]])
    y = _responses_at(terms, X[points], t[points])
    return ChunkResponses(starts, y[:starts.size], y[starts.size:], cumulative[ends],
                          np.searchsorted(starts, record, side="right") - 1, cumulative[record],
                          X_rec, _phasors(terms, t[end_pt[record]]), yy, yy_diag, yy_latlon)


def _segment_heads(J: np.ndarray, chunk: ChunkResponses) -> tuple[np.ndarray, np.ndarray]:
    """H = J(t_s) - y(t_s) at each segment start of a chunk (S, n_c, 2 M), J
    carried from its value at the chunk's start by J(t_e) = y_last + Phi H,
    and J at the chunk's end."""
    heads = np.empty((chunk.starts.size,) + J.shape)
    for s in range(chunk.starts.size):
        heads[s] = J - chunk.y_first[s]
        J = chunk.y_last[s] + chunk.transition[s] @ heads[s]
    return heads, J


def responses_at_records(J: np.ndarray, terms: RandomPhaseTerms, chunk: ChunkResponses,
                         rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unit responses at records ``rows`` of a chunk, J = y + Phi H, from J
    (n_c, 2 M) at its start: their slaved part y and their transient Phi H,
    each (len(rows), n_c, 2 M) in [Re | Im]."""
    rows = np.asarray(rows, dtype=int)
    heads, _ = _segment_heads(J, chunk)
    return (_responses_from(terms, chunk.X[rows], chunk.phasors[rows]),
            chunk.phi[rows] @ heads[chunk.segment[rows]])


def advance_responses(J: np.ndarray, terms: RandomPhaseTerms, chunk: ChunkResponses,
                      weights: ResponseWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Carry the unit responses J (n_c, 2 M) through a chunk in place and return
    the oscillatory terms' expected covariance at its records.

    Per affected state j (columns c_j, weights G_j), with J = y + Phi H
    (:class:`ChunkResponses`),

        J_j G_j J_j^T = y_j G_j y_j^T + B_j Phi^T + Phi B_j^T,
        B_j = y_j G_j H_j^T + Phi (H_j G_j H_j^T) / 2,

    and y G H^T = X sum_b e_b(t) (U_b Z), Z = G H^T: a few small products per record;
    the responses themselves are formed only at the segment ends.

    Returns
    -------
    dP : ndarray (R, n_c, n_c)
    per_state : ndarray (R, m, n_c)
        Each affected state's contribution to the core variances.
    per_state_latlon : ndarray (R, m)
        ... to cov(lat, lon) (core rows 1, 0).
    """
    dP, per, latlon = chunk.yy.copy(), chunk.yy_diag.copy(), chunk.yy_latlon.copy()
    nc = J.shape[0]
    U, width = terms.phasor_map, terms.n_forcing_terms
    heads, J_end = _segment_heads(J, chunk)
    for s, H in enumerate(heads):
        rows = np.nonzero(chunk.segment == s)[0]
        if rows.size:
            span = slice(rows[0], rows[-1] + 1)                  # records are in time order
            phi, X = chunk.phi[span], chunk.X[span]
            Z = weights.G @ H.T                                              # (2M, nc)
            T = np.asarray(U @ Z).reshape(-1, width * nc)                    # (2F, 4 n_w nc)
            K = (chunk.phasors[span] @ T).reshape(-1, width, nc)             # (R, 4 n_w, nc)
            B_total = np.zeros_like(phi)
            for j, (cols, block, G_j) in enumerate(zip(weights.forcing, weights.columns,
                                                       weights.blocks)):
                H_j = H[:, block]
                B = (X[:, :, cols] @ K[:, cols]
                     + 0.5 * (phi.reshape(-1, nc) @ (H_j @ G_j @ H_j.T)).reshape(phi.shape))
                per[span, j] += 2 * np.einsum("rik,rik->ri", B, phi)
                latlon[span, j] += (np.einsum("rk,rk->r", B[:, 1], phi[:, 0])
                                    + np.einsum("rk,rk->r", phi[:, 1], B[:, 0]))
                B_total += B
            BP = B_total @ np.swapaxes(phi, 1, 2)
            dP[span] += BP + np.swapaxes(BP, 1, 2)
    J[:] = J_end
    return dP, per, latlon


@dataclass(frozen=True)
class ResponseWeights:
    """The phase-moment weights of the responses, state by state.

    Attributes
    ----------
    G : scipy.sparse.csr_matrix (2 M, 2 M)
        The real quadratic form on [Re J | Im J] (:func:`weight_matrices`).
    columns : list of ndarray
        Each affected state's columns of J.
    blocks : list of ndarray
        G on them (dense; G couples no two states: they are independent).
    forcing : list of slice
        Each state's columns of the slaved terms X (:attr:`RandomPhaseTerms.phasor_map`;
        ``forcing_layout`` groups them by state).
    omega : list of ndarray
        Omega = U(0) G U(0)^T on them (:class:`ChunkResponses`).
    """

    G: object
    columns: list
    blocks: list
    forcing: list
    omega: list


def weight_matrices(terms: RandomPhaseTerms, p_affected: np.ndarray):
    """The phase-moment weights as a real quadratic form on [Re J | Im J].

    For complex columns x_c and Hermitian weights H (here 2 p_j times the
    phase moments), Re sum_{c c'} H_cc' x_c x_c'^H = X G X^T with
    X = [Re | Im] and G = [[Re H, Im H], [-Im H, Re H]] (symmetric).

    Returns
    -------
    ResponseWeights
    """
    from scipy import sparse

    m, K1, K2 = terms.affected.size, terms.linear_omega.size, terms.pair_omega.size
    M = terms.n_columns
    live, gyros = terms.live, terms.gyros
    H = sparse.lil_matrix((M, M), dtype=complex)
    index = {aj: i for i, aj in enumerate(live)}
    for k in range(K1):
        for (a, j), c in index.items():
            for b in range(3):
                w = terms.linear_weight[k, a, b]
                if w != 0 and (b, j) in index:
                    H[k * len(live) + c, k * len(live) + index[b, j]] = 2 * p_affected[j] * w
    for k in range(K2):
        for n, g in enumerate(gyros):
            c = K1 * len(live) + k * len(gyros) + n
            H[c, c] = 2 * p_affected[terms.g2[g]] * terms.pair_weight[g, k]
    H = H.tocsr()
    G = sparse.bmat([[H.real, H.imag], [-H.imag, H.real]], format="csr")
    states = terms.column_states
    columns = [np.nonzero(states == j)[0] for j in range(m)]
    # U0 = sum_b e_b(0) U_b: the cos blocks (4 n_w, 2M)
    e0 = _phasors(terms, np.zeros(1))[0]
    U0 = np.asarray((sparse.kron(e0[None, :], sparse.identity(terms.n_forcing_terms))
                     @ terms.phasor_map).todense())
    omega = U0 @ (G @ U0.T)
    _, bounds = terms.forcing_layout
    forcing = [slice(4 * a, 4 * b) for a, b in zip(bounds[:-1], bounds[1:])]
    return ResponseWeights(G, columns, [G[c][:, c].toarray() for c in columns], forcing,
                           [omega[f, f] for f in forcing])
