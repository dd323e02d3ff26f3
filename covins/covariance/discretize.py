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

from covins.covariance._noise_moments import noise_moments

__all__ = ["van_loan", "phi_functions", "GAUSS2", "StepOperators", "structured_step"]

#: Two-point Gauss-Legendre nodes on [0, 1].
GAUSS2 = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
_TAYLOR_TOL = 1e-17
#: Relative change within a step above which the sub-interval forms are used.
_VARYING_TOL = 1e-7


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
    # as many terms as rounding needs: the dropped tail is below 1e-17 of the
    # leading 1 / kmax! (20 terms at |z| = 0.5, 7 at the 0.04 of a 1 s step
    # of a 26 s Markov state)
    zmax = float(np.max(np.abs(z))) if z.size else 0.0
    n = 1
    while n < 20 and zmax**n * math.factorial(kmax) / math.factorial(n + kmax) > 1e-17:
        n += 1
    for i in reversed(range(n)):        # Horner: sum_i z^i / (i + kmax)!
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
        Per noise slot: q_cc[:, k] is the sum over the states ``slots[k]``
        (by default one slot per state of ``noisy``, in its order).
    noisy : ndarray of int
        Indices (into s) of the states with noise.
    slots : tuple of ndarray of int
        The states (into s) of each q_cc slot.
    """

    phi_a: np.ndarray
    phi_b: np.ndarray
    phi_d: np.ndarray
    q_ss: np.ndarray
    q_cs: np.ndarray
    q_cc: np.ndarray
    noisy: np.ndarray
    slots: tuple = ()


def _balancing(omega_a: np.ndarray) -> np.ndarray:
    """Diagonal (Osborne) balancing scale of the magnitudes of a chunk's Omega_a, (n_c,).

    In the units x_i / s_i the core states are comparable (their natural units
    differ wildly: rad of latitude, m of altitude, rad of tilt).
    """
    magnitude = np.abs(omega_a).max(axis=0)
    magnitude = magnitude + 1e-12 * magnitude.max() + 1e-300
    _, (s, _) = matrix_balance(magnitude, permute=False, separate=True)
    return s


def _balanced_norm(omega_a: np.ndarray, scale: np.ndarray) -> float:
    """The largest row-sum norm of a chunk's Omega_a in the balanced units."""
    balanced = omega_a * (1.0 / scale)[:, None] * scale[None, :]
    return float(np.abs(balanced).sum(axis=-1).max())


def _noise_nodes(rho: float) -> int:
    """Gauss-Legendre nodes for the noise integrals of :func:`structured_step`.

    The response c(s) = sum_p s^p gamma_p to an impulse a fraction s before
    the step's end has ||gamma_p|| <= rho^(p - 1) / (p - 1)! ||gamma_1||, rho the
    balanced norm of Omega_a or the decay over the step, whichever is
    larger; so the coefficient of s^P in c c' is below (2 rho)^(P - 2) / (P - 2)!
    of the leading one (one more degree from the density, linear in s). M
    nodes integrate degrees up to 2M - 1 exactly: the least M with
    6 (2 rho)^(2M - 3) / (2M - 3)! < 1e-17 leaves the noise integrals exact to
    rounding (7 nodes at the 0.05 of a 1 s step, instead of the terms + 2 = 11
    that integrate the truncated series exactly).
    """
    m = 2
    while 6 * (2 * rho) ** (2 * m - 3) / math.factorial(2 * m - 3) > _TAYLOR_TOL:
        m += 1
    return m


def _taylor_terms(omega_a: np.ndarray, scale: np.ndarray) -> int:
    """Number of Taylor terms so that ||Omega_a||^K / K! < 1e-17 in the balanced norm."""
    eta = _balanced_norm(omega_a, scale)
    k, term = 0, 1.0
    while term > _TAYLOR_TOL or k < 4:
        k += 1
        term *= eta / k
        if k > 60:
            raise ValueError(f"step too long for the series (balanced norm {eta:.3g}); "
                             "use shorter internal steps")
    return k


def structured_step(h, a1, a2, b1, b2, d1, d2, q1, q2, noisy, white=(),
                    together=()) -> StepOperators:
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
    together : sequence of arrays of int
        Groups of noisy, non-white states whose q_cc is wanted only summed
        (a block budgeted as one source): one slot each, after the slots of
        the other states (one per state, in ``noisy`` order).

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
    (c_j(s), e^{E_j(s)}), E_j(s) the integral of the decay over the rest of the
    step (exact for d linear through its Gauss-point values), so that

        q_ss = h int_0^1 q(s) e^{2 E(s)} ds,
        q_cs = h int_0^1 q(s) c_j(s) e^{E(s)} ds,
        q_cc = h int_0^1 q(s) c_j(s) c_j(s)' ds.

    c_j(s) is the phi_b column of the block exponential of the rest of the
    step: the impulse decays in state j and drives the core through b_j(t)
    meanwhile. Where A, b_j and d_j do not vary within the step it is
    c_j(s) = s sum_i (s Omega_a)^i omega_b[:, j] phi_{i+1}(s delta_j), a
    polynomial in s (times phi-functions of s delta, themselves rapidly
    convergent series), and both integrals are computed by Gauss-Legendre
    quadrature, with as many nodes as make them exact to rounding
    (``_noise_nodes``: the integrands' terms fall as (2 rho)^k / k!, so 7
    nodes at 1 s steps where terms + 2 = 11 would be exact for the truncated
    series; with F constant: Van Loan's Qd). Where they vary (turns, pitch manoeuvres,
    roll-ins, changes of speed; ``_varying_steps``), c_j(s) is the phi_b
    column of the fourth-order Magnus exponential of that sub-interval
    instead, A, b_j and d_j linear through their Gauss-point values
    (``_partial_responses``, the same code as for the white inputs below);
    with the whole step's generator there (transition e^{s Omega_a} and
    coupling s omega_b over the last fraction s) the noise integrals would be
    only second-order accurate where the gyro and accelerometer columns turn
    with the aircraft. Measured
    against RK4 on the Lyapunov ODE (tests/test_noise_in_turns.py, sign3,
    default 5 s / 0.05 rad steps): after 60 s of a C-130A turn and of a pitch
    manoeuvre every noise source's contribution to a core variance within
    4.5e-8 of itself where it carries at least 1e-3 of that variance's noise
    part (5.0e-4 and 9.4e-6 with the whole-step form), within 3e-11 of that
    part otherwise; 20 s into the windows up to 5.8e-7: the curvature within a
    step of the rotating columns and of the ground speed in the Markov
    densities and decays, which two samples of F per step cannot resolve
    (fourth order: /16 per halving of max_angle).
    The Taylor sums stop when the balanced norm of Omega_a makes the next
    term smaller than 1e-17 (two more terms in the sub-interval forms).

    A white input j (x' = F x + b_j(t) w_j, E[w_j(t) w_j(u)] = q_j delta(t - u))
    adds the noise integral int_t^{t+h} Phi(t + h, u) b_j q_j b_j' Phi(t + h, u)' du:
    with the coupling column b_j(s) and q_j(s) linear through their Gauss-point
    values, and the transition from the fraction 1 - s of the step to its end
    e^{s Omega_a} (as for the noise above), the response is
    g_j(s) = sum_i s^i / i! Omega_a^i b_j(s), a polynomial of degree terms + 1,
    and

        q_cc = h int_0^1 q_j(s) g_j(s) g_j(s)' ds,

    a polynomial of degree 2 terms + 3 whose terms fall as for the noise
    above: exact to rounding with the same nodes. With F constant over the step this is the exact integral (Van Loan's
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
    scale = _balancing(omega_a)
    terms = _taylor_terms(omega_a, scale)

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
    phi_d = np.exp(delta)

    dn = delta[:, noisy]                                            # (N, k)
    # q linear in time through its Gauss-point values: at the node s (the
    # fraction of the step still to go), t = h (1 - s)
    g1, g2 = GAUSS2
    eps = ((d2 - d1)[:, noisy] * h[:, None] / (2 * (g2 - g1)))[..., None]
    # the integrands are series in s whose terms fall as (2 rho)^k / k!: nodes to rounding
    rho = max([_balanced_norm(omega_a, scale), _balanced_norm((a2 - a1) * h[:, None, None], scale)]
              + [float(np.abs(x).max()) for x in (dn, eps) if x.size])
    nodes, weights = np.polynomial.legendre.leggauss(min(_noise_nodes(rho), terms + 2))
    nodes, weights = 0.5 * (nodes + 1), 0.5 * weights
    frac = ((1 - nodes) - g1) / (g2 - g1)                           # (M,)
    qa, qb = q1[:, noisy], q2[:, noisy]
    q_nodes = (qa[..., None] + (qb - qa)[..., None] * frac) * h[:, None, None]  # (N, k, M)
    wq = weights * q_nodes
    # the decay rate is linear in time too: int_t^h d = delta s + eps (s - s^2),
    # eps = d' h^2 / 2, so that a Markov state with q = -2 sigma^2 d stays
    # exactly stationary (the integral of q e^(2 E) is sigma^2 (1 - e^(2 delta)))
    decay_s = np.exp(nodes * dn[..., None] + eps * (nodes - nodes**2))   # (N, k, M)
    q_ss = np.zeros_like(q1)
    q_ss[:, noisy] = (wq * decay_s**2).sum(-1)
    # the response c(s) to an impulse a fraction 1 - s before the step's end,
    # c(s) = sum_i s^(i+1) phi_{i+1}(s delta) Omega_a^i omega_b; q_cs and q_cc are
    # polynomial integrals in s, exact with terms + 2 Gauss-Legendre nodes
    # coef[n, i, m] = s_m^(i+1) phi_{i+1}(s_m delta): 1/(i+1)! where delta = 0
    powers_s = nodes[None, :] ** np.arange(1, terms + 2)[:, None]   # (T+1, M)
    still = powers_s * inv_fact[1:terms + 2, None]
    # per distinct decay (the Markov states of one time constant share it):
    # w_i = Omega_a^i omega_b of its columns, the decaying ones' phi_b
    # sum_i w_i phi_{i+1}(delta) and the noisy ones' c(s) = sum_i coef_i(s) w_i
    # (w_i[:, j])' = omega_b[:, j]' (Omega_a^i)': one product for all the columns
    powers_t = np.transpose(powers, (0, 3, 1, 2)).reshape(n, nc, -1)       # (N, nc, (T+1) nc)
    w_all = (np.swapaxes(omega_b[:, :, special], 1, 2) @ powers_t).reshape(
        n, special.size, terms + 1, nc)                                      # (N, K, T+1, nc)
    groups = _shared_columns(delta[:, special])
    coef = np.empty((n, len(groups), terms + 1, nodes.size))                 # (N, G, T+1, M)
    phis = np.empty((n, len(groups), terms + 1))                             # phi_{i+1}(delta)
    group = np.empty(special.size, dtype=int)
    moving_cols = []
    for g, (cols, z) in enumerate(groups):
        idx = special[cols]
        group[cols] = g
        moving = bool(np.any(z != 0))
        if moving:
            phis[:, g] = phi_functions(z, terms + 1)[:, 1:terms + 2]
            moving_cols.append(cols)
        if not np.isin(idx, noisy).any():
            continue
        if moving:
            phi_s = phi_functions(nodes[None, :] * z[:, None], terms + 1)    # (N, M, T+2)
            coef[:, g] = powers_s * np.swapaxes(phi_s[..., 1:], -1, -2)     # (N, T+1, M)
        else:
            coef[:, g] = still
    if moving_cols:                   # the decaying columns' phi_b, all in one product
        cols = np.sort(np.concatenate(moving_cols))
        w = w_all if cols.size == special.size else w_all[:, cols]
        phi_b[:, :, special[cols]] = np.swapaxes(
            (phis[:, group[cols], None, :] @ w)[:, :, 0], 1, 2)
    # where A, b or d vary within the step: the sub-interval's own block exponential
    varying = _varying_steps(h, scale, a1, a2, b1[..., noisy], b2[..., noisy], d1[:, noisy],
                             d2[:, noisy], np.sqrt(np.maximum(qa, qb)))
    override = np.full(n, -1)
    override[varying] = np.arange(varying.size)
    c_varying = np.zeros((0, noisy.size, nc, nodes.size))
    if varying.size:
        c_varying = _partial_responses(
            h[varying], a1[varying], a2[varying], b1[varying][..., noisy],
            b2[varying][..., noisy], nodes, terms + 2,
            decay=(d1[varying][:, noisy], d2[varying][:, noisy]))
    together = [np.asarray(g, dtype=int) for g in together]
    alone = np.setdiff1d(listed, np.concatenate([np.zeros(0, int)] + together))
    slot = np.searchsorted(alone, noisy)
    for g, states in enumerate(together):        # sum_j int q_j c_j c_j': one slot
        slot[np.searchsorted(noisy, states)] = alone.size + g
    column = np.searchsorted(special, noisy)
    q_cs_noisy, q_cc = noise_moments(w_all, column, coef, group[column], override, c_varying,
                                     wq, wq * decay_s, slot, alone.size + len(together))
    q_cs = np.zeros_like(phi_b)
    q_cs[:, :, noisy] = q_cs_noisy
    slots = tuple(np.array([j]) for j in alone) + tuple(together)
    if not white.size:
        return StepOperators(phi_a, phi_b, phi_d, q_ss, q_cs, q_cc, listed, slots)
    qa, qb = q1[:, white], q2[:, white]
    wq_white = weights * (qa[..., None] + (qb - qa)[..., None] * frac) * h[:, None, None]
    q_cc[:, np.searchsorted(alone, white)] = _white_noise_integral(
        powers, inv_fact, b1[:, :, white], b2[:, :, white], nodes, frac, wq_white, h, a1, a2,
        _varying_steps(h, scale, a1, a2))
    phi_b[:, :, white] = 0.0           # a white input has no memory (q_ss, q_cs stay 0)
    return StepOperators(phi_a, phi_b, phi_d, q_ss, q_cs, q_cc, listed, slots)


def _shared_columns(x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The distinct columns of x (N, k) and where each occurs: [(indices, column)].

    Work that depends on a state's decay only (the phi-functions of its
    noise integral) is done once per distinct decay: Markov states of one
    time constant share it.
    """
    groups: list[list[int]] = []
    for j in range(x.shape[1]):       # a few distinct decays among a few tens of columns
        for g in groups:
            if np.array_equal(x[:, g[0]], x[:, j]):
                g.append(j)
                break
        else:
            groups.append([j])
    return [(np.array(g), x[:, g[0]]) for g in groups]


def _varying_steps(h, scale, a1, a2, b1=None, b2=None, d1=None, d2=None,
                   strength=None) -> np.ndarray:
    """Indices of the steps along which A (and the columns b, the decays d, if given) vary.

    The whole-step forms of :func:`structured_step` take the transition over
    the last fraction s of a step as e^{s Omega_a}; their error is of the
    order of the change of the exponent between the Gauss points relative to
    the exponent, h ||A2 - A1|| in the balanced norm (``scale``, see
    :func:`_balancing`), ||b2 - b1|| / ||b1|| per column (rows balanced) and
    h |d2 - d1|; with ``strength`` (sqrt(q) per column) a column's change is
    taken relative to the largest |b| sqrt(q) of the step, so that a column
    that drives next to nothing (a sculling state's, multiplied by a
    level-flight horizontal specific force) does not make every step vary:
    on the diffusing c130a-vibration flight that leaves 1348 instead of 8357
    sub-interval steps, with every output sigma the same to 2e-16 and every
    budget entry to 1e-7. Steps where any of these exceeds ``_VARYING_TOL`` (1e-7)
    take the sub-interval forms (:func:`_partial_responses`). Along the
    C-130A mission (sign3, default steps) the largest of them is 5e-3 to 0.5
    in turns and pitch manoeuvres (the sensor columns turn), 1.4e-6 to 6e-5
    where the speed changes in straight flight (the Markov decays follow it),
    and at most 2.5e-8 in straight flight at constant speed (Earth rate and
    transport rate change slowly with latitude) and 0 at rest: 1350 of the
    29,249 steps take the sub-interval forms.
    """
    inv = 1.0 / scale
    change = h * np.abs((a2 - a1) * inv[:, None] * scale[None, :]).max(axis=(1, 2))
    if b1 is not None and b1.shape[-1]:
        col = np.abs(b1 * inv[:, None]).max(axis=1)                       # (N, k)
        dcol = np.abs((b2 - b1) * inv[:, None]).max(axis=1)
        if strength is not None:
            # a column's change relative to the largest noise-driven column of
            # the step (|b| sqrt(q)): a column that only passes near zero (one
            # multiplied by a level-flight specific-force component) and drives
            # next to nothing does not make its step vary
            w = strength.reshape(strength.shape[0], -1)                  # (N, k)
            col = np.broadcast_to((col * w).max(axis=1, keepdims=True), col.shape)
            dcol = dcol * w
        rel = np.divide(dcol, col, out=np.where(dcol > 0, np.inf, 0.0), where=col > 0)
        change = np.maximum(change, rel.max(axis=1))
        change = np.maximum(change, h * np.abs(d2 - d1).max(axis=1))
    return np.nonzero(change > _VARYING_TOL)[0]


def _white_noise_integral(powers, inv_fact, b1, b2, nodes, frac, wq, h, a1, a2,
                          varying) -> np.ndarray:
    """q_cc of white inputs through the columns b (see :func:`structured_step`).

    powers (N, T+1, nc, nc): Omega_a^i; b1, b2 (N, nc, k) the columns at the
    Gauss points; nodes, frac (M,) the quadrature nodes (fraction of the step
    still to go) and their position between the Gauss points; wq (N, k, M) the
    weights times h q at the nodes; h, a1, a2 the steps and core blocks at the
    Gauss points; varying the steps whose A varies (:func:`_varying_steps`).
    Returns (N, k, nc, nc).

    Where A varies within the step, the transition over the last fraction s
    is not e^{s Omega_a} but the fourth-order Magnus exponential of that
    sub-interval (:func:`_partial_responses`): the white input reaches the
    velocity rows through f^n x phi within the step, and the whole-step
    generator would make the noise integral only second-order accurate in turns.
    """
    terms = powers.shape[1] - 1
    # e^{s Omega_a} b(s) = sum_i s^i / i! (Omega_a^i b1 + frac(s) Omega_a^i (b2 - b1))
    taylor = nodes[None, :] ** np.arange(terms + 1)[:, None] * inv_fact[:terms + 1, None]
    w = powers @ np.concatenate([b1, b2 - b1], axis=-1)[:, None]        # (N, T+1, nc, 2k)
    w = np.transpose(w, (0, 3, 2, 1)) @ taylor                           # (N, 2k, nc, M)
    k = b1.shape[-1]
    g = w[:, :k] + w[:, k:] * frac                                       # (N, k, nc, M)
    if varying.size:
        g[varying] = _partial_responses(h[varying], a1[varying], a2[varying], b1[varying],
                                        b2[varying], nodes, terms + 2)
    return (g * wq[:, :, None, :]) @ np.swapaxes(g, -1, -2)


def _partial_responses(h, a1, a2, b1, b2, nodes, terms, decay=None) -> np.ndarray:
    """Responses at a step's end to unit impulses the fractions ``nodes`` before it.

    A, the columns b and the decays d are linear in time through their
    Gauss-point values: a1, a2 (N, nc, nc); b1, b2 (N, nc, k); ``decay`` None
    or (d1, d2), each (N, k). Over the last fraction s of the step (length
    sigma = s h; X_m the value of X at the sub-interval's centre, X' its slope)
    the fourth-order Magnus generator of M = [[A, b], [0, d]] is, block by
    block (the two-point Gauss form is the same for M linear),

        Omega   = sigma A_m + sigma^3 / 12 [A', A_m],
        omega_b = sigma b_m + sigma^3 / 12 (A' b_m - A_m b' + b' d_m - b_m d'),
        delta   = sigma d_m   (exact: the integral of d over the sub-interval).

    For M linear the commutator [M', M_m] = [M', M_1] does not depend on the
    sub-interval: with tau the time between the Gauss points it is
    (A2 A1 - A1 A2) / tau and (A2 b1 - A1 b2 + b2 d1 - b1 d2) / tau, the
    whole-step commutators of :func:`structured_step`.

    ``decay`` None: white inputs, the impulse enters the core through b at the
    fraction 1 - s and is carried by the transition, e^Omega b(1 - s) =
    sum_i Omega^i b / i!. Otherwise: an impulse into a random-walk or Markov
    state, which decays and drives the core through b for the rest of the
    step: the phi_b column of exp([[Omega, omega_b], [0, delta]]),
    sum_i Omega^i omega_b phi_{i+1}(delta). With A, b and d constant both are
    the whole-step forms of :func:`structured_step` at sigma. Sums to Omega^terms.

    Returns (N, k, nc, M).
    """
    g1, g2 = GAUSS2
    tau = ((g2 - g1) * h)[:, None, None]                                # between the points
    centre = ((1 - nodes / 2) - g1) / (g2 - g1)                         # (M,)
    sigma = nodes[None, :] * h[:, None]                                 # (N, M)
    sig = sigma[..., None, None]
    omega = (sig * (a1[:, None] + (a2 - a1)[:, None] * centre[None, :, None, None])
             + sig**3 / 12 * ((a2 @ a1 - a1 @ a2) / tau)[:, None])     # (N, M, nc, nc)
    if decay is None:
        frac = ((1 - nodes) - g1) / (g2 - g1)
        u = b1[:, None] + (b2 - b1)[:, None] * frac[None, :, None, None]     # (N, M, nc, k)
        coef = [1.0 / math.factorial(i) for i in range(terms + 1)]
    else:
        d1, d2 = decay
        d_mid = d1[:, None] + (d2 - d1)[:, None] * centre[None, :, None]     # (N, M, k)
        commutator = (a2 @ b1 - a1 @ b2 + b2 * d1[:, None] - b1 * d2[:, None]) / tau
        u = (sig * (b1[:, None] + (b2 - b1)[:, None] * centre[None, :, None, None])
             + sig**3 / 12 * commutator[:, None])
        # phi_{i+1}(delta): 1 / (i + 1)! for the columns that do not decay (random walks)
        coef = np.empty((terms + 1,) + d_mid.shape)                      # (T+1, N, M, k)
        coef[:] = np.array([1.0 / math.factorial(i + 1)
                            for i in range(terms + 1)])[:, None, None, None]
        decaying = np.nonzero(np.any(d_mid != 0, axis=(0, 1)))[0]
        if decaying.size:
            phis = phi_functions(sigma[..., None] * d_mid[..., decaying], terms + 1)
            coef[:, :, :, decaying] = np.moveaxis(phis[..., 1:], -1, 0)
        coef = coef[:, :, :, None]                                       # (T+1, N, M, 1, k)
    n, m, nc, k = u.shape
    omega = omega.reshape(n * m, nc, nc)
    w = u.reshape(n * m, nc, k)
    g = u * coef[0]
    for i in range(1, terms + 1):
        w = omega @ w
        g += w.reshape(u.shape) * coef[i]
    return np.moveaxis(g, (1, 3), (3, 1))
