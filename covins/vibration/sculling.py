"""The sculling drift under random phases: its fluctuation as extra random states.

The vibration enters the core's f^n x tilt coupling as well as the sensor
columns. With fixed phases the propagator carries it through a near-identity
change of variables (:mod:`covins.vibration.oscillatory`): the 51 Hz tilt
oscillation X_k = -C_s^n u_k / (j nu_k) of a gyro error, u_k its drift at
tone k per unit sensor coefficient s_j (sensor axes), times the vibration
f_k = C_s^n v~_k itself rectifies into a velocity drift, the *sculling drift*

    2 Re sum_k conj(f_k) x X_k = -C_s^n Q(alpha, t) s_j,
    Q = 2 Re sum_k [conj(v~_k) x u_k] / (j nu_k),       v~_ak = A_ak e^{j alpha_ak} / 2,

a constant coupling from s_j to the velocity rows (first term of
L^{-1} = (j nu - A)^-1; the next is a relative |A| / nu smaller, 7e-6 in the
C-130A's turn at 51 Hz, tests/test_vibration_sculling.py).
u_k is linear in the tones and in the mean specific force fbar_s(t), so
Q = sum_p fhat_p(t) Q_p(alpha) with fhat = (1, fbar_s / g0): for the
anisoelastic term D_i f_a f_b, u_k = e_i (fbar_a v~_bk + v~_ak fbar_b + P^vv_ik)
(P^vv the tone products at nu_k, as in ``oscillatory._product_coefficients``),
for the g-sensitive terms u_k = U_j v~_k.

With random phases each Q_p is a trigonometric polynomial in the phases,
of monomials e^{j (alpha_bk - alpha_ck)} (from the static-g x vibration and
g-sensitive terms) and e^{j (alpha_al +- alpha_bm - alpha_ck)} with
nu_l +- nu_m = nu_k (from P^vv), at zero frequency: it does not average out.
For independent uniform phases its mean is zero (a tone against itself gives
|v~|^2 / (j nu), purely imaginary) and it is a random coupling, correlated
with the rectified drift fluctuation D_i (r_i - rbar_i) (the ``vibration``
states of :mod:`covins.vibration.rectification`), which is a polynomial in
the same monomials e^{j (alpha_bk - alpha_ak)}, and uncorrelated with every
oscillatory term (their monomials have other phase content).

For second-order statistics the random coupling is exactly a set of extra
states: with xi = (r_i - rbar_i, g0^{p>0} Q_p components) for each s_j, and
E[xi xi'] = Sigma from the phase moments (:func:`phase_moment`), the
products xi s_j are uncorrelated with s_j, with every other state and with
the oscillatory terms. Projecting xi on the rectified part (the existing
``vibration.<gyro>`` state D_i (r_i - rbar_i), whose column gains the
regression beta = Cov(Q, r) / Var(r)) and eigen-decomposing the rest,
Sigma_res = V Lambda V', gives uncorrelated random-constant states
``vibration_sculling.<state>_<n>`` of variance lambda_n sigma_j^2 (m/s^2,
reported in micro-g) with the velocity-row columns -C_s^n sum_p fhat_p
(V e_n)_p. The mean of the sculling (zero at first order for independent
axes, not with coherent axes) is a deterministic coupling of s_j itself
(:func:`mean_sculling_couplings`).

Diffusing phases (each phase a Brownian motion of rate s2 / 2):
E[e^{j n.alpha(t)} e^{-j n.alpha(u)}] = exp(-|n|^2 s2 |t - u| / 4), so the
monomials of each |n|^2 (2 for e^{j (alpha_b - alpha_c)}, 3 or 5 for the
triple products) form a group whose states are first-order Gauss-Markov
with time constant 4 / (|n|^2 s2), uncorrelated with the other groups
(the rectified state's 2 / s2 is the |n|^2 = 2 case).

Not carried: the fluctuation's second Neumann term and slope correction (a
relative |A| / nu or rate / nu of it: 1e-11 of the sigmas at rest, 1.6e-7 in
a turn, tests/test_vibration_sculling.py), and, outside this module, the
non-accumulating oscillations Y, W, V of the fixed-phase form at the output
times under random phases (docs/vibration.md measures that gap; the start
of the slow state they imply is :mod:`covins.vibration.start_value`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from covins.models.blocks import unit_force_columns
from covins.vibration.rectification import PAIRS

#: Scale of the specific force in fhat (standard gravity; any constant would do:
#: it only makes every sculling state an acceleration).
G0 = 9.80665

__all__ = ["ScullingTerms", "phase_moment", "sculling_variables", "sculling_states",
           "sculling_columns", "mean_sculling_couplings", "polynomial_arrays", "with_sculling"]

#: Levi-Civita symbol eps[m, c, d]
_EPS = np.zeros((3, 3, 3))
for _m, _c, _d in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS[_m, _c, _d], _EPS[_m, _d, _c] = 1.0, -1.0


@dataclass(frozen=True)
class ScullingTerms:
    """The velocity-row columns the sculling adds, per target state.

    The column of target t is -C_s^n(t) w_t(t), w_t = sum_p fhat_p(t) weights[t, p]
    (sensor axes), fhat = (1, f_s / g0).

    Attributes
    ----------
    targets : tuple of str
        State names: the sculling states and the ``vibration.<gyro>`` states
        (their regression on the rectified drift).
    weights : ndarray (T, 4, 3)
    polynomials : dict
        Each sculling state's and ``vibration.<gyro>`` state's name -> (the
        sensor coefficient s_j it multiplies, the trigonometric polynomial
        p(alpha) with state = s_j p; for ``vibration.<gyro>`` r_i - E r_i):
        what the start value under random phases correlates with
        (:mod:`covins.vibration.start_value`).
    polynomial_arrays : dict
        The same polynomials as arrays: name -> (exponents (k, 3 K) int8,
        coefficients (k,) complex), in the dicts' order.
    """

    targets: tuple[str, ...]
    weights: np.ndarray
    polynomials: dict = dataclasses.field(default_factory=dict, compare=False)
    polynomial_arrays: dict = dataclasses.field(default_factory=dict, compare=False)


# -- trigonometric polynomials in the phases: {exponents (3 K,): coefficient} -----------

def _tone(a: int, l: int, amp: float, K: int, conj: bool = False) -> dict:
    n = np.zeros(3 * K, dtype=int)
    n[a * K + l] = -1 if conj else 1
    return {tuple(n): amp / 2}


def _mul(p: dict, q: dict) -> dict:
    out: dict = {}
    for n1, c1 in p.items():
        for n2, c2 in q.items():
            n = tuple(x + y for x, y in zip(n1, n2))
            out[n] = out.get(n, 0.0) + c1 * c2
    return out


def _add(p: dict, q: dict, scale: complex = 1.0) -> dict:
    out = dict(p)
    for n, c in q.items():
        out[n] = out.get(n, 0.0) + scale * c
    return out


def _two_re(p: dict) -> dict:
    """2 Re p = p + conj(p)."""
    out = dict(p)
    for n, c in p.items():
        m = tuple(-x for x in n)
        out[m] = out.get(m, 0.0) + np.conj(c)
    return out


def phase_moment(env, n: np.ndarray) -> np.ndarray:
    """E[e^{j n . alpha}] for exponent vectors n (..., 3 K) (axis-major).

    Independent uniform phases: 1 if n = 0, else 0. Coherent axes (the
    realisation of ``montecarlo.phases``: per tone a common uniform phase for
    each cluster of coherent axes, plus jointly Gaussian offsets whose
    differences are normal about theta_ab with variance s_ab^2 = -2 ln gamma_ab):
    per tone, zero unless the exponents of every cluster sum to zero, else
    exp(j sum_a n_a beta_a - |sum_a n_a p_a|^2 / 2), beta_a the offset of axis a
    from its cluster's first axis, and |sum_a n_a p_a|^2 = -1/2 sum_{a, b}
    n_a n_b s_ab^2 (the cluster sums being zero). Tones are independent.
    """
    n = np.asarray(n)
    K = n.shape[-1] // 3
    nk = n.reshape(n.shape[:-1] + (3, K))
    gamma = np.asarray(env.coherence, dtype=float)
    if not np.any(gamma > 0):
        return np.all(n == 0, axis=-1).astype(complex)
    # clusters of axes joined by coherent pairs; offsets beta_a within each
    s2 = np.zeros((3, 3))
    beta = np.zeros(3)
    root = list(range(3))
    for k, (a, b) in enumerate(PAIRS):
        if gamma[k] > 0:
            ra, rb = root[a], root[b]
            for i in range(3):
                if root[i] == rb:
                    root[i] = ra
    for k, (a, b) in enumerate(PAIRS):
        s2[a, b] = s2[b, a] = -2 * math.log(gamma[k]) if gamma[k] > 0 else np.inf
    theta = np.zeros((3, 3))
    for k, (a, b) in enumerate(PAIRS):
        theta[a, b], theta[b, a] = env.relative_phase[k], -env.relative_phase[k]
    for a in range(3):
        beta[a] = theta[a, root[a]] if a != root[a] else 0.0
    ok = np.ones(n.shape[:-1] + (K,), dtype=bool)
    for r in set(root):
        members = [a for a in range(3) if root[a] == r]
        ok &= nk[..., members, :].sum(axis=-2) == 0
    finite = np.where(np.isfinite(s2), s2, 0.0)
    var = -0.5 * np.einsum("...ak,ab,...bk->...k", nk, finite, nk)
    phase = np.einsum("...ak,a->...k", nk, beta)
    per_tone = np.where(ok, np.exp(1j * phase - 0.5 * var), 0.0)
    return np.prod(per_tone, axis=-1)


def sculling_variables(model, env) -> dict[str, list[tuple[object, dict]]]:
    """The random variables xi of each affected gyro state (name -> [(label, polynomial)]):
    ``"rectified"`` r_i (anisoelastic states) and (p, m), the component m of
    Q_p (times g0 for p > 0, so that xi s_j is an acceleration, m/s^2)."""
    A, f = env.amplitude, np.asarray(env.frequency, dtype=float)
    K = f.size
    nu = 2 * np.pi * f
    vt = [[_tone(a, l, A[a, l], K) for l in range(K)] for a in range(3)]
    vc = [[_tone(a, l, A[a, l], K, conj=True) for l in range(K)] for a in range(3)]

    def q_poly(m: int, drift_of_tone) -> dict:
        """2 Re sum_k sum_{c, d} eps_mcd conj(v~_ck) u_dk / (j nu_k), u_dk a polynomial."""
        acc: dict = {}
        for k in range(K):
            for c in range(3):
                for d in range(3):
                    u = drift_of_tone(k, d)
                    if _EPS[m, c, d] != 0 and u:
                        acc = _add(acc, _mul(vc[c][k], u), _EPS[m, c, d] / (1j * nu[k]))
        return _two_re(acc)

    out: dict[str, list[tuple[object, dict]]] = {}
    for block in model.blocks:
        if block.type.name == "gyro_g2":
            for i, state in enumerate(block.states):
                if state.sigma0 <= 0:
                    continue
                a, b = PAIRS[i]
                rect: dict = {}
                for k in range(K):
                    rect = _add(rect, _mul(vc[a][k], vt[b][k]))
                items = [("rectified", _two_re(rect))]
                # P^vv_ik: the tone products at nu_k (oscillatory._product_coefficients)
                vv = [{} for _ in range(K)]
                for l in range(K):
                    for mm in range(K):
                        for k in range(K):
                            if abs(f[l] + f[mm] - f[k]) < 1e-9 * f[k]:
                                vv[k] = _add(vv[k], _mul(vt[a][l], vt[b][mm]))
                            if abs(f[l] - f[mm] - f[k]) < 1e-9 * f[k]:
                                vv[k] = _add(vv[k], _mul(vt[a][l], vc[b][mm]))
                            if abs(f[mm] - f[l] - f[k]) < 1e-9 * f[k]:
                                vv[k] = _add(vv[k], _mul(vc[a][l], vt[b][mm]))
                for m in range(3):
                    items.append(((0, m), q_poly(m, lambda k, d: vv[k] if d == i else {})))
                    # fbar_a v~_b (p = a) and v~_a fbar_b (p = b), per g0
                    for p, other in ((a, b), (b, a)):
                        poly = q_poly(m, lambda k, d: vt[other][k] if d == i else {})
                        items.append(((p + 1, m), {n: G0 * c for n, c in poly.items()}))
                out[state.name] = items
        elif block.type.name == "gyro_g":
            unit = unit_force_columns(block.type)             # (axis b, drift d, state)
            for j, state in enumerate(block.states):
                if state.sigma0 <= 0:
                    continue
                U = unit[:, :, j].T                          # U[d, b]
                items = []
                for m in range(3):
                    def drift(k, d, U=U):
                        acc: dict = {}
                        for b in range(3):
                            if U[d, b] != 0:
                                acc = _add(acc, vt[b][k], U[d, b])
                        return acc
                    items.append(((0, m), q_poly(m, drift)))
                out[state.name] = items
    return out


def _moments(env, polys: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """E[xi] (V,) and E[xi xi'] (V, V) of real polynomials."""
    keys = sorted({n for p in polys for n in p})
    index = {n: t for t, n in enumerate(keys)}
    C = np.zeros((len(polys), len(keys)), dtype=complex)
    for q, p in enumerate(polys):
        for n, c in p.items():
            C[q, index[n]] = c
    N = np.array(keys, dtype=int).reshape(len(keys), -1)
    mean = (C @ phase_moment(env, N)).real
    if not np.any(np.asarray(env.coherence) > 0):      # E[e^{j (n + n') alpha}] = [n' = -n]
        M = np.zeros((len(keys), len(keys)))
        for t, n in enumerate(keys):
            partner = index.get(tuple(-x for x in n))
            if partner is not None:
                M[t, partner] = 1.0
    else:
        M = phase_moment(env, N[:, None, :] + N[None, :, :])
    return mean, (C @ M @ C.T).real


def _group_of(n: tuple, diffusing: bool) -> int:
    """The diffusion group of a monomial: |n|^2 (all one group unless diffusing)."""
    return int(sum(x * x for x in n)) if diffusing else 0


def sculling_states(model, env, phases: str, diffusion_rate: float | None):
    """The sculling states and the rectified states' regressions of a model
    with random-phase vibration (see the module docstring).

    Returns
    -------
    states : list of ErrorState
        ``vibration_sculling.<state>_<n>``, m/s^2 (micro-g), random constants
        (uniform phases) or Gauss-Markov (diffusing).
    terms : ScullingTerms
    rectified_sigma : dict
        Gyro axis -> sigma of D_i (r_i - rbar_i) from the same moments (a
        cross-check of :func:`covins.vibration.rectification.mean_square_products`).
    """
    from covins.models.states import ErrorState

    diffusing = phases == "diffusing"
    targets, weights, states, rect_sigma, polynomials = [], [], [], {}, {}
    for name, items in sculling_variables(model, env).items():
        sigma = model.layout.state(name).sigma0
        groups = sorted({_group_of(n, diffusing) for _, p in items
                         for n, c in p.items() if c != 0} - {0}) or [0]
        for g in groups:
            polys = [{n: c for n, c in p.items() if _group_of(n, diffusing) == g}
                     for _, p in items]
            labels = [lab for lab, _ in items]
            mean, second = _moments(env, polys)
            cov = second - np.outer(mean, mean)
            qs = [k for k, lab in enumerate(labels) if lab != "rectified"]
            r = labels.index("rectified") if "rectified" in labels else None
            beta = np.zeros(len(qs))
            if r is not None and cov[r, r] > 0:
                axis = name.split(".")[1]
                rect_sigma[axis] = sigma * math.sqrt(cov[r, r])
                polynomials[f"vibration.{axis}"] = (name, _centred(polys[r], mean[r]))
                beta = cov[qs, r] / cov[r, r]
                targets.append(f"vibration.{axis}")
                weights.append(_weights([labels[k] for k in qs], beta))
                cov = cov[np.ix_(qs, qs)] - np.outer(beta, beta) * cov[r, r]
            else:
                cov = cov[np.ix_(qs, qs)]
            # uncorrelated combinations: eigenvectors of the correlation matrix
            scale = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            live = scale > 0
            if not live.any():
                continue
            corr = cov[np.ix_(live, live)] / np.outer(scale[live], scale[live])
            lam, vec = np.linalg.eigh(0.5 * (corr + corr.T))
            keep = lam > 1e-12 * lam.max()
            live_labels = [labels[qs[k]] for k in np.nonzero(live)[0]]
            tau = 4.0 / (g * diffusion_rate) if diffusing else 0.0
            ref = scale.max()                    # the states in units of xi s_j (m/s^2)
            for n_, (lv, v) in enumerate(zip(lam[keep], vec[:, keep].T)):
                label = f"vibration_sculling.{name.replace('.', '_')}_{n_ + 1}"
                if diffusing:
                    label += f"_n{g}"
                states.append(ErrorState(label, "micro-g", sigma * ref * math.sqrt(lv),
                                         "markov" if diffusing else "constant",
                                         time_constant=tau))
                targets.append(label)
                weights.append(_weights(live_labels, v * scale[live] / ref))
                # the state is s_j ref v' diag(1 / scale) (xi - E xi - beta (r - E r))
                poly: dict = {}
                for x, k in zip(v / scale[live], np.array(qs)[live]):
                    poly = _add(poly, _centred(polys[k], mean[k]), ref * x)
                    j = qs.index(k)
                    if r is not None and beta[j] != 0:
                        poly = _add(poly, _centred(polys[r], mean[r]), -ref * x * beta[j])
                polynomials[label] = (name, poly)
    P = 3 * np.asarray(env.frequency).size
    arrays = {name: polynomial_arrays(poly, P) for name, (_, poly) in polynomials.items()}
    terms = ScullingTerms(tuple(targets), np.array(weights).reshape(len(targets), 4, 3),
                          polynomials, arrays)
    return states, terms, rect_sigma


def polynomial_arrays(poly: dict, P: int) -> tuple[np.ndarray, np.ndarray]:
    """A trigonometric polynomial {exponents: coefficient} as arrays, in its
    order: exponents (k, P) int8 and coefficients (k,) complex."""
    return (np.array(list(poly), dtype=np.int8).reshape(-1, P),
            np.array(list(poly.values()), dtype=complex))


def _centred(p: dict, mean: float) -> dict:
    """p - mean."""
    return _add(p, {tuple(0 for _ in next(iter(p))): -mean}) if p else p


def _weights(labels, values) -> np.ndarray:
    """weights[p, m] from values per (p, m) label."""
    w = np.zeros((4, 3))
    for (p, m), x in zip(labels, values):
        w[p, m] += x
    return w


def sculling_columns(model, drive) -> np.ndarray:
    """The coupling the sculling terms add, (N, n_c, n_s): -C_s^n w_t on the
    velocity rows of each target's column (see :class:`ScullingTerms`)."""
    terms = model.vibration_sculling
    layout, nc = model.layout, model.n_core
    out = np.zeros((len(drive), nc, layout.size - nc))
    where = {name: i for i, name in enumerate(layout.names)}
    present = [k for k, t in enumerate(terms.targets) if t in where]
    if not present:
        return out
    cols = np.array([where[terms.targets[k]] - nc for k in present])
    fhat = np.concatenate([np.ones((len(drive), 1)), drive.f_s / G0], axis=1)   # (N, 4)
    weights = terms.weights[present]                                            # (T, 4, 3)
    w = (fhat @ np.swapaxes(weights, 0, 1).reshape(4, -1)).reshape(len(drive), -1, 3)
    contribution = -(drive.c_sn @ np.swapaxes(w, 1, 2))                         # (N, 3, T)
    # a target can appear once per diffusion group: sum its terms
    targets, which = np.unique(cols, return_inverse=True)
    out[:, 3:6, targets] = contribution @ (which.reshape(-1)[:, None] == np.arange(targets.size))
    return out


def with_sculling(model, env, phases: str, diffusion_rate: float | None):
    """The model with the sculling states (a ``vibration_sculling`` block,
    group ``vibration``) and their columns (``model.vibration_sculling``)."""
    from covins.models.blocks import Block, BlockType

    states, terms, _ = sculling_states(model, env, phases, diffusion_rate)
    blocks = model.blocks
    if states:
        suffixes = tuple(s.name.split(".", 1)[1] for s in states)
        kind = "markov" if phases == "diffusing" else "constant"
        btype = BlockType("vibration_sculling", "gyro", suffixes, "m/s^2", "micro-g", kind,
                          lambda drive: np.zeros((len(drive), 3, len(suffixes))),
                          "fluctuation of the sculling drift under random phases "
                          "(covins.vibration.sculling)")
        blocks = blocks + (Block(btype, "vibration_sculling", "vibration", tuple(states),
                                  one_source=True),)
    return dataclasses.replace(model, blocks=blocks, vibration_sculling=terms)


def mean_sculling_couplings(model, drives, cores, dt) -> tuple[np.ndarray, np.ndarray]:
    """The mean sculling drift E[2 Re sum_k conj(f_k) x X_k] at the two Gauss
    points, X_k to the second Neumann term with its slope correction
    (:func:`covins.vibration.oscillatory.sculling_couplings`).

    It is a Hermitian form in the tone amplitudes v~_k (the part of the
    sculling quadratic in the vibration), so its mean is
    sum_k sum_cb M_k[c, b] (...), M_k = E[conj(v~_k) v~_k'] =
    (A_ck A_bk / 4) E[e^{j (alpha_bk - alpha_ck)}]; with M_k = sum_r w_rk w_rk^H
    (eigenvectors) it is the sum over r of the fixed-phase sculling of the
    amplitudes w_r. For independent axes M_k is diagonal, the w_r single
    axes, and the first Neumann term vanishes (purely imaginary): what is
    left, a relative |A| / nu or rate / nu of the fluctuation, is the only
    sculling with a mean and at rest the only vertical one (f_b x tilt about
    another horizontal axis). With coherent axes the w_r mix axes and the
    fixed-phase sculling of w_r also has cubic terms (the tone products of
    the anisoelastic pairs); the quadratic part is taken as
    (8 S(w) - S(2 w)) / 4, exact for a cubic polynomial.
    """
    from covins.vibration.oscillatory import sculling_couplings

    env = model.vibration_random
    if not np.any(np.asarray(env.coherence) > 0):
        return _independent_mean_sculling(model, drives, cores, dt)
    A, K = env.amplitude, env.amplitude.shape[1]
    M = np.zeros((K, 3, 3), dtype=complex)
    for k in range(K):
        n = np.zeros((3, 3, 3 * K), dtype=int)
        for c in range(3):
            for b in range(3):
                n[c, b, b * K + k] += 1
                n[c, b, c * K + k] -= 1
        M[k] = np.outer(A[:, k], A[:, k]) / 4 * phase_moment(env, n)
    lam, vec = np.linalg.eigh(M)                                 # (K, 3), (K, 3, 3)
    coherent = np.any(np.asarray(env.coherence) > 0)
    out = [0.0, 0.0]
    for r in range(3):
        w = vec[:, :, r].T * np.sqrt(np.clip(lam[:, r], 0.0, None))[None, :]   # (3, K)
        if not np.any(np.abs(w) > 0):
            continue
        for scale, weight in (((1.0, 2.0), (2.0, -0.25)) if coherent else ((1.0, 1.0),)):
            # v~ = conj(w): E[conj(v~_c) v~_b] = sum_r w_rc conj(w_rb) = M[c, b]
            one = dataclasses.replace(env, amplitude=2 * scale * np.abs(w), phase=-np.angle(w),
                                      coherence=(0.0, 0.0, 0.0),
                                      relative_phase=(0.0, 0.0, 0.0))
            s1, s2 = sculling_couplings(dataclasses.replace(model, vibration_tones=one),
                                        drives, cores, dt)
            out = [out[0] + weight * s1, out[1] + weight * s2]
    return out[0], out[1]


def _independent_mean_sculling(model, drives, cores, dt) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mean_sculling_couplings` for independent axes, in closed form.

    With v~ = (A_bk / 2) e_b on one axis, B_k = (A_bk / 2) B_b (B_b the real
    column per unit vibration along b, the same at every tone) and the
    first term of X_k imaginary, 2 Re [conj(f_k) x X_k] is
    -2 (A_bk / 2)^2 [C_s^n e_b x] (A B_b - B_b')_tilt / nu_k^2, so

        mean = -2 sum_b w_b [C_s^n e_b x] (A B_b - B_b')_tilt,   w_b = sum_k A_bk^2 / (4 nu_k^2),

    with A the core's tilt rows and B_b' the slope between the Gauss points:
    one evaluation of the unit columns instead of one sculling per axis and tone.
    """
    from covins.vibration.oscillatory import _skew
    from covins.vibration.random_phase import forcing_columns, random_phase_terms

    env, nc = model.vibration_random, model.n_core
    terms = random_phase_terms(model)
    out = [np.zeros((len(d), nc, model.layout.size - nc)) for d in drives]
    if terms is None:
        return out[0], out[1]
    m = terms.affected.size
    w = (env.amplitude**2 / (4 * (2 * np.pi * np.asarray(env.frequency)) ** 2)).sum(axis=1)
    B = [forcing_columns(model, terms, d)[:, :, :3 * m].reshape(len(d), nc, 3, m)
         for d in drives]
    slope = (B[1] - B[0])[:, 6:9] / dt[:, None, None, None]                 # (N, 3, 3, m)
    for o, d, A, Bb in zip(out, drives, cores, B):
        n = len(d)
        X = (A[:, 6:9, 3:9] @ Bb[:, 3:9].reshape(n, 6, 3 * m)).reshape(n, 3, 3, m) - slope
        skew = _skew(np.moveaxis(d.c_sn, 2, 1))                               # [C e_b x] (N, b, 3, 3)
        o[:, 3:6, terms.affected] = -2 * sum(w[b] * (skew[:, b] @ X[:, :, b]) for b in range(3))
    return out[0], out[1]
