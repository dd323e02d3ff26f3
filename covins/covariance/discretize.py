"""Exact discretisation of linear stochastic systems over a step.

Two routes to the same quantities, the transition matrix Phi and the
discrete noise covariance Qd = int_0^h Phi(h, s) Q Phi(h, s)' ds:

- :func:`van_loan`: the dense block-matrix exponential of Van Loan (1978),
  for any (F, Q) held constant over the step. The reference implementation.
- :func:`structured_step`: the same, exploiting the structure of covins
  models, F = [[A, B], [0, diag(d)]] with noise only on the diagonal block,
  and the variation of F within the step through the fourth-order Magnus
  generator. Its cost is that of the 9 core states, not of 50.

References
----------
C. F. Van Loan, Computing integrals involving the matrix exponential,
IEEE Trans. Automatic Control AC-23(3), 395-404, 1978.
W. Magnus, On the exponential solution of differential equations for a
linear operator, Comm. Pure Appl. Math. 7, 649-673, 1954; the two-point
Gauss form of Blanes, Casas, Oteo and Ros, Physics Reports 470 (2009),
Eq. (253): Omega = h/2 (F1 + F2) + sqrt(3) h^2 / 12 [F2, F1], with F1, F2 at
t + h (1/2 -+ sqrt(3)/6); exp(Omega) = Phi(t + h, t) + O(h^5).
M. Hochbruck and A. Ostermann, Exponential integrators, Acta Numerica 19
(2010) 209-286: the phi-functions phi_k(z) = sum_i z^i / (i + k)!.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, matrix_balance

__all__ = ["van_loan", "phi_functions", "GAUSS2", "StepOperators", "structured_step"]

#: Two-point Gauss-Legendre nodes on [0, 1].
GAUSS2 = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
_TAYLOR_TOL = 1e-17


def van_loan(F: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi and Qd of x' = F x + w, E[w w'] = Qc delta, over a step dt (F, Qc constant).

    Van Loan's construction: with

        M = [[-F, Qc], [0, F']] dt,    B = expm(M) = [[B11, B12], [0, B22]],

    Phi = B22' and Qd = Phi B12 = int_0^dt expm(F s) Qc expm(F s)' ds.

    Parameters
    ----------
    F, Qc : array_like, shape (..., n, n)
        Dynamics and white-noise spectral density (G Q G' when a noise matrix
        G is used). Leading dimensions are steps, done at once.
    dt : float

    Returns
    -------
    Phi, Qd : ndarray, shape (..., n, n)

    Examples
    --------
    Brown and Hwang's worked example (4th ed., pp. 126-127): y'' + y = 2 u,

    >>> F = np.array([[0.0, 1.0], [-1.0, 0.0]])
    >>> Phi, Qd = van_loan(F, np.diag([0.0, 4.0]), 0.1)
    >>> np.round(Qd, 8).tolist()
    [[0.00133067, 0.01993342], [0.01993342, 0.39866933]]
    """
    F, Qc = np.asarray(F, dtype=float), np.asarray(Qc, dtype=float)
    n = F.shape[-1]
    M = np.zeros(F.shape[:-2] + (2 * n, 2 * n))
    M[..., :n, :n] = -F * dt
    M[..., :n, n:] = Qc * dt
    M[..., n:, n:] = np.swapaxes(F, -1, -2) * dt
    B = expm(M)
    phi = np.swapaxes(B[..., n:, n:], -1, -2)
    qd = phi @ B[..., :n, n:]
    return phi, 0.5 * (qd + np.swapaxes(qd, -1, -2))


def phi_functions(z, kmax: int) -> np.ndarray:
    """Scalar phi_0..phi_kmax of small z: phi_k(z) = sum_i z^i / (i + k)!.

    phi_0 = e^z, phi_1 = (e^z - 1)/z, ... phi_kmax is summed as a series (to
    rounding for |z| <= 0.5) and the others follow from the exact downward
    recurrence phi_k(z) = 1/k! + z phi_{k+1}(z). Returns an array of shape
    z.shape + (kmax + 1,).
    """
    z = np.asarray(z, dtype=float)
    if np.any(np.abs(z) > 0.5):
        raise ValueError("phi_functions is for |z| <= 0.5 (the decay over one step)")
    out = np.empty(z.shape + (kmax + 1,))
    top = np.zeros_like(z)
    for i in reversed(range(20)):        # Horner: sum_i z^i / (i + kmax)!
        top = top * z + 1.0 / math.factorial(i + kmax)
    out[..., kmax] = top
    for k in range(kmax - 1, -1, -1):
        out[..., k] = 1.0 / math.factorial(k) + z * out[..., k + 1]
    return out


@dataclass(frozen=True)
class StepOperators:
    """Discrete operators of N steps in the block structure of covins models.

    With c the n_c core states and s the n_s others (diagonal dynamics):

        Phi = [[phi_a, phi_b], [0, diag(phi_d)]]

    and, per noise source j (noise on state s_j alone),

        Qd_j = [[q_cc[j], q_cs[j]], [q_cs[j]', q_ss[j]]]   in the (core, s_j) subspace.

    Attributes
    ----------
    phi_a : (N, n_c, n_c)
    phi_b : (N, n_c, n_s)
    phi_d : (N, n_s)
    q_ss : (N, n_s)
    q_cs : (N, n_c, n_s)
    q_cc : (N, k, n_c, n_c)
        Only for the states listed in ``noisy``: q_cc[:, k] belongs to state
        ``noisy[k]``.
    noisy : ndarray of int
        Indices (into s) of the states with noise.
    """

    phi_a: np.ndarray
    phi_b: np.ndarray
    phi_d: np.ndarray
    q_ss: np.ndarray
    q_cs: np.ndarray
    q_cc: np.ndarray
    noisy: np.ndarray


def _taylor_terms(omega_a: np.ndarray) -> int:
    """Number of Taylor terms so that ||Omega_a||^K / K! < 1e-17 in a balanced norm."""
    magnitude = np.abs(omega_a).max(axis=0)
    magnitude = magnitude + 1e-12 * magnitude.max() + 1e-300
    # diagonal (Osborne) balancing of the magnitudes: the states' units differ wildly
    _, (s, _) = matrix_balance(magnitude, permute=False, separate=True)
    balanced = omega_a * (1.0 / s)[:, None] * s[None, :]
    eta = np.abs(balanced).sum(axis=-1).max()
    k, term = 0, 1.0
    while term > _TAYLOR_TOL or k < 4:
        k += 1
        term *= eta / k
        if k > 60:
            raise ValueError(f"step too long for the series (balanced norm {eta:.3g}); "
                             "use shorter internal steps")
    return k


def structured_step(h, a1, a2, b1, b2, d1, d2, q1, q2, noisy, white=()) -> StepOperators:
    """Phi and Qd over N steps of lengths h from F at the two Gauss points.

    Parameters
    ----------
    h : ndarray (N,)
        Step lengths, s.
    a1, a2 : ndarray (N, n_c, n_c)
        Core block A of F at t + h (1/2 - sqrt(3)/6) and t + h (1/2 + sqrt(3)/6).
    b1, b2 : ndarray (N, n_c, n_s)
        Coupling block B at the same points.
    d1, d2 : ndarray (N, n_s)
        Diagonal block (decay rates, <= 0).
    q1, q2 : ndarray (N, n_s)
        Noise spectral densities of the non-core states.
    noisy : ndarray of int
        Which non-core states have noise.
    white : ndarray of int
        Which non-core states are white noises entering the core (kind
        ``white``: x_j = w_j itself, through the coupling column b_j); they
        have no memory (phi_b[:, j] = 0, q_ss = q_cs = 0) and only a q_cc.

    Notes
    -----
    The Magnus generator Omega = h/2 (M1 + M2) + sqrt(3) h^2/12 [M2, M1] of
    M = [[A, B], [0, D]] keeps the block structure: with D diagonal,

        Omega_a = h/2 (A1 + A2) + c (A2 A1 - A1 A2)
        Omega_b = h/2 (B1 + B2) + c (A2 B1 - A1 B2 + B2 D1 - B1 D2),   c = sqrt(3) h^2 / 12
        delta   = h/2 (d1 + d2).

    exp(Omega) then has the closed blocks phi_a = sum_i Omega_a^i / i! and, column
    by column, phi_b[:, j] = sum_i Omega_a^i omega_b[:, j] phi_{i+1}(delta_j)
    (the integral int_0^1 e^{Omega_a (1 - s)} omega_b e^{delta s} ds expanded).
    With the noise density q(s) linear through its Gauss-point values, a unit
    impulse into state j at the fraction 1 - s of the step reaches the end as
    (c_j(s), e^{delta_j s}), c_j(s) = s sum_i (s Omega_a)^i omega_b[:, j] phi_{i+1}(s delta_j),
    so that

        q_ss = h int_0^1 q(s) e^{2 delta s} ds,
        q_cs = h int_0^1 q(s) c_j(s) e^{delta s} ds,
        q_cc = h int_0^1 q(s) c_j(s) c_j(s)' ds.

    c_j(s) is a polynomial in s (times phi-functions of s delta, themselves
    rapidly convergent series), so both integrals are computed by
    Gauss-Legendre quadrature with terms + 2 nodes, exact for the truncated
    series.
    The Taylor sums stop when the balanced norm of Omega_a makes the next
    term smaller than 1e-17.

    A white input j (x' = F x + b_j(t) w_j, E[w_j(t) w_j(u)] = q_j delta(t - u))
    adds the noise integral int_t^{t+h} Phi(t + h, u) b_j q_j b_j' Phi(t + h, u)' du:
    with the coupling column b_j(s) and q_j(s) linear through their Gauss-point
    values, and the transition from the fraction 1 - s of the step to its end
    e^{s Omega_a} (as for the noise above), the response is
    g_j(s) = sum_i s^i / i! Omega_a^i b_j(s), a polynomial of degree terms + 1,
    and

        q_cc = h int_0^1 q_j(s) g_j(s) g_j(s)' ds,

    a polynomial of degree 2 terms + 3: exact with the same terms + 2 Gauss-Legendre
    nodes. With F constant over the step this is the exact integral (Van Loan's
    Qd restricted to the core). Where A varies within the step the transition
    of the last fraction s is the fourth-order Magnus exponential of that
    sub-interval instead (A linear through its Gauss-point values; see
    ``_white_noise_integral``): a white input on the tilts reaches the velocity
    through f^n x phi within the step, and e^{s Omega_a} would leave a
    second-order error there (1.7e-4 in the altitude variance of a turn at
    5 s steps, 3e-8 with the sub-interval exponentials). tests/test_vibration_random.py
    checks both against fine-step integrations of the Lyapunov ODE.
    """
    h = np.asarray(h, dtype=float)
    c = (math.sqrt(3) / 12) * h**2
    hh = 0.5 * h
    omega_a = hh[:, None, None] * (a1 + a2) + c[:, None, None] * (a2 @ a1 - a1 @ a2)
    omega_b = (hh[:, None, None] * (b1 + b2)
               + c[:, None, None] * (a2 @ b1 - a1 @ b2 + b2 * d1[:, None, :] - b1 * d2[:, None, :]))
    delta = hh[:, None] * (d1 + d2)
    terms = _taylor_terms(omega_a)

    n, nc = omega_a.shape[:2]
    listed = np.asarray(noisy, dtype=int)          # every noise, in the order of q_cc
    white = np.intersect1d(np.asarray(white, dtype=int), listed)
    noisy = np.setdiff1d(listed, white)             # the states their noise drives
    # columns that decay within this chunk (Markov states in motion) take the
    # delta-weighted sums; all others have phi_{i+1}(0) = 1/(i+1)!: phi_1(Omega_a) omega_b.
    decaying = np.nonzero(np.any(delta != 0, axis=0))[0]
    special = np.union1d(decaying, noisy)            # columns whose Omega_a^i omega_b we keep

    # powers Omega_a^i, i = 0..terms: e^X = sum X^i / i!, phi_1(X) = sum X^i / (i+1)!
    powers = np.empty((n, terms + 1, nc, nc))
    powers[:, 0] = np.eye(nc)
    for i in range(1, terms + 1):
        powers[:, i] = powers[:, i - 1] @ omega_a
    inv_fact = np.array([1.0 / math.factorial(i) for i in range(terms + 2)])
    phi_a = np.einsum("i,nijk->njk", inv_fact[:terms + 1], powers)
    phi_1 = np.einsum("i,nijk->njk", inv_fact[1:terms + 2], powers)
    phi_b = phi_1 @ omega_b       # exact for the still columns; decaying ones follow
    w_all = powers @ omega_b[:, None, :, special]    # (N, terms + 1, nc, k): Omega_a^i omega_b
    pos = np.searchsorted(special, decaying)
    if decaying.size:
        phis = phi_functions(delta[:, decaying], terms + 1)          # (N, m, terms + 2)
        phi_b[:, :, decaying] = np.einsum("nijm,nmi->njm", w_all[..., pos],
                                          phis[..., 1:terms + 2])
    phi_d = np.exp(delta)

    dn = delta[:, noisy]                                            # (N, k)
    # q linear in time through its Gauss-point values: at the node s (the
    # fraction of the step still to go), t = h (1 - s)
    nodes, weights = np.polynomial.legendre.leggauss(terms + 2)
    nodes, weights = 0.5 * (nodes + 1), 0.5 * weights
    g1, g2 = GAUSS2
    frac = ((1 - nodes) - g1) / (g2 - g1)                           # (M,)
    qa, qb = q1[:, noisy], q2[:, noisy]
    q_nodes = (qa[..., None] + (qb - qa)[..., None] * frac) * h[:, None, None]  # (N, k, M)
    wq = weights * q_nodes
    # the decay rate is linear in time too: int_t^h d = delta s + eps (s - s^2),
    # eps = d' h^2 / 2, so that a Markov state with q = -2 sigma^2 d stays
    # exactly stationary (the integral of q e^(2 E) is sigma^2 (1 - e^(2 delta)))
    eps = ((d2 - d1)[:, noisy] * h[:, None] / (2 * (g2 - g1)))[..., None]
    decay_s = np.exp(nodes * dn[..., None] + eps * (nodes - nodes**2))   # (N, k, M)
    q_ss = np.zeros_like(q1)
    q_ss[:, noisy] = (wq * decay_s**2).sum(-1)
    # the response c(s) to an impulse a fraction 1 - s before the step's end,
    # c(s) = sum_i s^(i+1) phi_{i+1}(s delta) Omega_a^i omega_b; q_cs and q_cc are
    # polynomial integrals in s, exact with terms + 2 Gauss-Legendre nodes
    pos = np.searchsorted(special, noisy)
    w_noisy = w_all[..., pos]                                       # (N, T+1, nc, k)
    # coef[n, k, i, m] = s_m^(i+1) phi_{i+1}(s_m delta_k): 1/(i+1)! where delta = 0
    powers_s = nodes[None, :] ** np.arange(1, terms + 2)[:, None]   # (T+1, M)
    coef = np.broadcast_to(powers_s * inv_fact[1:terms + 2, None],
                           dn.shape + powers_s.shape).copy()      # (N, k, T+1, M)
    moving = np.any(dn != 0, axis=0)
    if moving.any():
        phi_s = phi_functions(nodes[None, None, :] * dn[:, moving, None], terms + 1)
        coef[:, moving] = powers_s * np.moveaxis(phi_s[..., 1:], -1, -2)
    c_s = np.transpose(w_noisy, (0, 3, 2, 1)) @ coef                # (N, k, nc, M)
    q_cs = np.zeros_like(phi_b)
    q_cs[:, :, noisy] = np.swapaxes((c_s * (wq * decay_s)[:, :, None, :]).sum(-1), 1, 2)
    if not white.size:
        q_cc = (c_s * wq[:, :, None, :]) @ np.swapaxes(c_s, -1, -2)
        return StepOperators(phi_a, phi_b, phi_d, q_ss, q_cs, q_cc, listed)
    q_cc = np.empty((n, listed.size, nc, nc))
    q_cc[:, np.searchsorted(listed, noisy)] = (c_s * wq[:, :, None, :]) @ np.swapaxes(c_s, -1, -2)
    qa, qb = q1[:, white], q2[:, white]
    wq_white = weights * (qa[..., None] + (qb - qa)[..., None] * frac) * h[:, None, None]
    q_cc[:, np.searchsorted(listed, white)] = _white_noise_integral(
        powers, inv_fact, b1[:, :, white], b2[:, :, white], nodes, frac, wq_white, h, a1, a2)
    phi_b[:, :, white] = 0.0           # a white input has no memory (q_ss, q_cs stay 0)
    return StepOperators(phi_a, phi_b, phi_d, q_ss, q_cs, q_cc, listed)


def _white_noise_integral(powers, inv_fact, b1, b2, nodes, frac, wq, h, a1, a2) -> np.ndarray:
    """q_cc of white inputs through the columns b (see :func:`structured_step`).

    powers (N, T+1, nc, nc): Omega_a^i; b1, b2 (N, nc, k) the columns at the
    Gauss points; nodes, frac (M,) the quadrature nodes (fraction of the step
    still to go) and their position between the Gauss points; wq (N, k, M) the
    weights times h q at the nodes; h, a1, a2 the steps and core blocks at the
    Gauss points. Returns (N, k, nc, nc).

    Where A varies within the step, the transition over the last fraction s
    is not e^{s Omega_a} but, with A linear through its Gauss-point values,
    the fourth-order Magnus exponential of that sub-interval,
    e^{sigma A_m + sigma^3 / 12 [A', A_m]} (sigma = s h, A_m = A at its centre,
    A' the slope): the white input reaches the velocity rows through f^n x phi
    within the step, and the whole-step generator would make the noise
    integral only second-order accurate in turns.
    """
    terms = powers.shape[1] - 1
    # e^{s Omega_a} b(s) = sum_i s^i / i! (Omega_a^i b1 + frac(s) Omega_a^i (b2 - b1))
    taylor = nodes[None, :] ** np.arange(terms + 1)[:, None] * inv_fact[:terms + 1, None]
    w = powers @ np.concatenate([b1, b2 - b1], axis=-1)[:, None]        # (N, T+1, nc, 2k)
    w = np.transpose(w, (0, 3, 2, 1)) @ taylor                           # (N, 2k, nc, M)
    k = b1.shape[-1]
    g = w[:, :k] + w[:, k:] * frac                                       # (N, k, nc, M)
    moving = np.nonzero(np.any(a1 != a2, axis=(1, 2)))[0]
    if moving.size:
        g[moving] = _moving_responses(h[moving], a1[moving], a2[moving], b1[moving],
                                      b2[moving], nodes, frac, terms + 2)
    return (g * wq[:, :, None, :]) @ np.swapaxes(g, -1, -2)


def _moving_responses(h, a1, a2, b1, b2, nodes, frac, terms) -> np.ndarray:
    """Phi(t + h, t + h (1 - s)) b(s) at the nodes s, A linear in time; (N, k, nc, M)."""
    g1, g2 = GAUSS2
    slope = (a2 - a1) / ((g2 - g1) * h)[:, None, None]                 # dA/dt
    centre = ((1 - nodes / 2) - g1) / (g2 - g1)                         # (M,)
    a_mid = a1[:, None] + (a2 - a1)[:, None] * centre[None, :, None, None]   # (N, M, nc, nc)
    sigma = (nodes[None, :] * h[:, None])[..., None, None]
    omega = sigma * a_mid + sigma**3 / 12 * (slope[:, None] @ a_mid - a_mid @ slope[:, None])
    b = b1[:, None] + (b2 - b1)[:, None] * frac[None, :, None, None]     # (N, M, nc, k)
    g = b.copy()
    for i in range(terms, 0, -1):             # Horner: e^X b = b + X (b + X (b + ...) / 2) / 1
        g = b + omega @ g / i
    return np.moveaxis(g, (1, 3), (3, 1))
