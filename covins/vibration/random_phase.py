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
are stepped at the same steps as everything else, in the end-point form of
:func:`unit_forcing` (exact also where C_s^n turns within a step). With
diffusing phases the same expression is used: the phase wander over the
response time 1 / nu of a tone changes it by a relative O(s2 / nu) (1e-4 for
the seed's wander at 51 Hz) of a term that is itself ~1e-4 of the vibration
error. The vibration in the core's f^n x tilt coupling: its sculling drift
(zero frequency, so it does not average out) is carried by
:mod:`covins.vibration.sculling`; its non-accumulating oscillations (Y, W, V
of :func:`covins.vibration.oscillatory.fixed_phase_step`) are not, measured
in docs/vibration.md (8.5e-6 of the position sigmas after 1 s, 1.6e-8 after
60 s, at rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.models.blocks import unit_force_columns

try:  # numba compiles the response recursion; without it the Python loop runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None
from covins.vibration.rectification import PAIRS

__all__ = ["RandomPhaseTerms", "random_phase_terms", "unit_forcing", "advance_responses",
           "weight_matrices"]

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

    def column_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Per unit-response column: its frequency (index into ``frequencies``)
        and its forcing column (index into the w of :func:`unit_forcing`)."""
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


def unit_forcing(model, terms: RandomPhaseTerms, flight, t0, h, phi_a):
    """What the recursion needs to form each step's increment of the unit responses.

    Over a step from t0 to t1 = t0 + h, a unit response of frequency nu and
    forcing column b(t) advances exactly as

        J(t1) = e^{A h} J(t0) + y(t1) - e^{A h} y(t0),   y = p(t) e^{j nu t},

    y the slowly varying particular solution, p = sum_q X_q / (j nu)^q
    (:func:`_slaved_terms`), with b, b', b'', A, A' at the step ends from the
    step's own flight phase (:func:`covins.vibration.oscillatory.step_end_derivatives`):
    exact also where C_s^n and fbar turn within the step. With A and b
    constant it is the closed form (j nu I - A)^{-1} (e^{j nu h} I - e^{A h}) b e^{j nu t0}.
    The real X_q serve every frequency sharing b; the compiled recursion
    combines them with the weights (j nu)^-q.

    Returns
    -------
    BC : ndarray (N, 2, 4, n_c, w)
        X_q(t1) and e^{A h} X_q(t0).
    phase0, phase1 : ndarray (N, F) complex
        e^{j nu t0} and e^{j nu t1} for the F distinct frequencies.
    """
    from covins.vibration.oscillatory import step_end_derivatives

    n = t0.size
    (b, db, d2b, A, dA), inverse = step_end_derivatives(
        model, flight, t0, h, lambda d, t: forcing_columns(model, terms, d))
    X = _slaved_terms(A, dA, b, db, d2b)
    BC = np.empty((n, 2) + X.shape[1:])
    BC[:, 0] = X[inverse[n:]]
    BC[:, 1] = phi_a[:, None] @ X[inverse[:n]]
    nus = terms.frequencies
    phase0 = np.exp(1j * nus[None, :] * t0[:, None])
    # e^{j nu t1} as e^{j nu t0} e^{j nu h}: the relative phase stays accurate at large nu t0
    return BC, phase0, phase0 * np.exp(1j * nus[None, :] * h[:, None])


def _advance_loop(J, phi_a, BC, phase0, phase1, coef_re, coef_im, freq_of, col_of, record,
                  g_ptr, g_idx, g_val, state_of, dP, per, latlon):
    """The unit-response recursion, with the quadratic form at the records.

    J (n_c, 2 M) = [Re | Im] of the M complex unit responses. Step s:
    inc_c = phase1[s, f] sum_n c_fn BC[s, 0, n, :, w] - phase0[s, f] sum_n c_fn BC[s, 1, n, :, w]
    (f, w = freq_of[c], col_of[c]; :func:`unit_forcing`), J <- phi_a[s] J + inc.
    After step record[r]: Y = J G (G symmetric, CSR), dP[r] = Y J^T, and per
    state j its columns' share of the diagonal and of element (1, 0).
    """
    n, M2 = J.shape
    M = M2 // 2
    tmp = np.empty_like(J)
    Y = np.empty_like(J)
    r = 0
    for s in range(phi_a.shape[0]):
        for c in range(M):
            f, w = freq_of[c], col_of[c]
            p1r, p1i = phase1[s, f].real, phase1[s, f].imag
            p0r, p0i = phase0[s, f].real, phase0[s, f].imag
            for i in range(n):
                br = bi = cr = ci = 0.0
                for k in range(4):
                    b, d = BC[s, 0, k, i, w], BC[s, 1, k, i, w]
                    br += coef_re[f, k] * b
                    bi += coef_im[f, k] * b
                    cr += coef_re[f, k] * d
                    ci += coef_im[f, k] * d
                tmp[i, c] = p1r * br - p1i * bi - (p0r * cr - p0i * ci)
                tmp[i, M + c] = p1r * bi + p1i * br - (p0r * ci + p0i * cr)
        for i in range(n):
            for k in range(n):
                a = phi_a[s, i, k]
                for c in range(M2):
                    tmp[i, c] += a * J[k, c]
        J[:, :] = tmp
        while r < record.size and record[r] == s:
            for i in range(n):
                for c in range(M2):
                    acc = 0.0
                    for p in range(g_ptr[c], g_ptr[c + 1]):
                        acc += g_val[p] * J[i, g_idx[p]]
                    Y[i, c] = acc
            for i in range(n):
                for l in range(i + 1):
                    acc = 0.0
                    for c in range(M2):
                        acc += Y[i, c] * J[l, c]
                    dP[r, i, l] = acc
                    dP[r, l, i] = acc
            per[r, :, :] = 0.0
            latlon[r, :] = 0.0
            for c in range(M2):
                j = state_of[c]
                for i in range(n):
                    per[r, j, i] += Y[i, c] * J[i, c]
                latlon[r, j] += Y[1, c] * J[0, c]
            r += 1


# reassociation lets LLVM vectorise the row-by-column sums (0.67 of the time,
# the same to 5e-15 of the largest entry)
_advance_compiled = (njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})(_advance_loop)
                     if njit is not None else None)


def advance_responses(J: np.ndarray, terms: RandomPhaseTerms, phi_a: np.ndarray, forcing,
                      record: np.ndarray, G, S: np.ndarray):
    """Step the unit responses J through a chunk in place and return the
    oscillatory terms' expected covariance after the local steps ``record``.

    J is kept real, (n_c, 2 M) = [Re J | Im J]: phi_a is real, so the two
    parts advance alike. The recursion is compiled by numba (a loop is
    unavoidable: each step needs the last); at each record it forms the
    quadratic form X G X^T of :func:`weight_matrices`.

    Returns
    -------
    dP : ndarray (R, n_c, n_c)
    per_state : ndarray (R, m, n_c)
        Each affected state's contribution to the core variances.
    per_state_latlon : ndarray (R, m)
        ... to cov(lat, lon) (core rows 1, 0).
    """
    BC, phase0, phase1 = forcing
    R, nc, m = record.size, J.shape[0], S.shape[1]
    dP, per, latlon = np.empty((R, nc, nc)), np.empty((R, m, nc)), np.empty((R, m))
    coef = 1.0 / (1j * terms.frequencies[:, None]) ** np.arange(1, 5)
    freq_of, col_of = terms.column_maps()
    state_of = np.argmax(S, axis=1).astype(np.int64)
    kernel = _advance_compiled or _advance_loop
    kernel(J, np.ascontiguousarray(phi_a), BC, phase0, phase1, coef.real.copy(),
           coef.imag.copy(), freq_of, col_of, np.asarray(record, dtype=np.int64),
           G.indptr.astype(np.int64), G.indices.astype(np.int64), G.data, state_of,
           dP, per, latlon)
    return dP, per, latlon


def weight_matrices(terms: RandomPhaseTerms, p_affected: np.ndarray):
    """The phase-moment weights as a real quadratic form on [Re J | Im J].

    For complex columns x_c and Hermitian weights H (here 2 p_j times the
    phase moments), Re sum_{c c'} H_cc' x_c x_c'^H = X G X^T with
    X = [Re | Im] and G = [[Re H, Im H], [-Im H, Re H]] (symmetric).

    Returns
    -------
    G : scipy.sparse.csr_matrix (2 M, 2 M)
    S : ndarray (2 M, m)
        Indicator of the state each column multiplies (for the budget).
    """
    from scipy import sparse

    m, K1, K2 = terms.affected.size, terms.linear_omega.size, terms.pair_omega.size
    M = terms.n_columns
    live, gyros = terms.live, terms.gyros
    H = sparse.lil_matrix((M, M), dtype=complex)
    S = np.zeros((2 * M, m))
    index = {aj: i for i, aj in enumerate(live)}
    for k in range(K1):
        for (a, j), c in index.items():
            S[[k * len(live) + c, M + k * len(live) + c], j] = 1.0
            for b in range(3):
                w = terms.linear_weight[k, a, b]
                if w != 0 and (b, j) in index:
                    H[k * len(live) + c, k * len(live) + index[b, j]] = 2 * p_affected[j] * w
    for k in range(K2):
        for n, g in enumerate(gyros):
            c = K1 * len(live) + k * len(gyros) + n
            H[c, c] = 2 * p_affected[terms.g2[g]] * terms.pair_weight[g, k]
            S[[c, M + c], terms.g2[g]] = 1.0
    H = H.tocsr()
    G = sparse.bmat([[H.real, H.imag], [-H.imag, H.real]], format="csr")
    return G, S
