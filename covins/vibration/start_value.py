"""The slow state's start under random phases, carried as initial entries.

With fixed phases the propagator carries the vibration in the core's
f^n x tilt coupling through x_c = (I + Y) x_slow + Z s
(:func:`covins.vibration.oscillatory.fixed_phase_step`), so the slow state
starts at

    x_slow(0) = (I - Y0) (x_c(0) - Z0 s),    Z0 = Z0_lin + WV0,

and the random-phase responses (:mod:`covins.vibration.random_phase`) carry
only its part -Z0_lin s. What is left is the *start value*

    delta(alpha) = G(alpha) x_o,    G = [0 | Y0 (Z0_lin + WV0) - WV0] - Y0 T_c,

(x_o the independent initial values, x_c(0) = T_c x_o from the alignment
map), a trigonometric polynomial in the phases, sum_m e^{j m.alpha} G_m,
whose monomials m then propagate with the slow dynamics. Being a start
value, it is carried exactly by the recursion's initial entries: for
independent uniform phases (two terms correlate only on equal monomials;
with coherent axes they correlate across axes, and the start value is not
carried),

- its phase-free part is a map of x_o, added to the alignment map:
  x_c(0) = (T_c + Gbar) x_o;
- its fluctuation is uncorrelated with x_o; its covariance goes into P_cc(0),
  and its correlation with the random states that stand for phase monomials
  (the ``vibration`` and ``vibration_sculling`` states z_q = s_j p_q(alpha))
  into P_cz(0): E[delta z_q] = sigma_j^2 sum_{m, m'} G_m e_j p_q,m' E[e^{j (m + m').alpha}];
- its monomials that are those of a unit response J_c (a tone on an axis, a
  product of two tones) are folded into that response's start, where they
  also meet its later oscillation (the projection on the response's
  amplitudes; the orthogonal rest is fluctuation).

For the budget, source j keeps its mean and the part of its fluctuation not
explained by its random states z_q (regression), and z_q's source gets
x_c(0) = beta_q z_q, beta_q = E[delta z_q] / Var(z_q).

With diffusing phases the same entries are used: the regression on the
Gauss-Markov z_q is exact (the monomials of a group share its decay), while
the folded terms meet the responses' later oscillation without the
decorrelation of the phase wander, as the responses' own start -Phi y(0)
does (:mod:`covins.vibration.random_phase`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covins.vibration.group_sums import _group_sums, _w_entries, _w_sums, _y_sums
from covins.vibration.sculling import polynomial_arrays

try:  # numba compiles the grouping's keys; without it a numpy form runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["EntryGroups", "StartValue", "StartEntries", "carries_start_value", "start_value",
           "start_entries"]

_ATT, _VEL = slice(6, 9), slice(3, 6)


@dataclass(frozen=True)
class StartValue:
    """The start value's phase polynomial on the sensor states, before the
    alignment map: delta = 2 Re sum_r e^{j m_r.alpha} c_r s_{j_r} - Y0 T_c x_o.

    Attributes
    ----------
    exponents : ndarray (R, P) int
        Monomials m_r (P phases, axis-major: axis a, tone l at a K + l), each
        the first of its pair +-m (by :func:`_keys`), or 0.
    column : ndarray (R,) int
        Layout index of the sensor state j_r it multiplies.
    coefficient : ndarray (R, n_c) complex
        c_r (for m_r = 0, 2 Re c_r is the term).
    tone_y : ndarray (P, n_c, n_c) complex
        Coefficient of e^{j alpha_p} in Y0.
    random_states : dict
        The states that stand for phase monomials (:func:`_random_states`).
    group : ndarray (R,) int, optional
        Each row's group in the :class:`EntryGroups` it was summed into.
    responses : tuple, optional
        The response monomials (:func:`_response_monomials`) it was formed with.
    """

    exponents: np.ndarray
    column: np.ndarray
    coefficient: np.ndarray
    tone_y: np.ndarray
    random_states: dict
    group: np.ndarray | None = None
    responses: tuple | None = None


@dataclass(frozen=True)
class EntryGroups:
    """Groups of the start value's entries formed elsewhere (the output-time
    structure's, :func:`covins.vibration.output_oscillations.start_groups`),
    so that :func:`start_value` sums into them instead of grouping its
    entries itself. The entries, in five parts: Y0 Z0 and its conjugate's
    (P-major over the response monomials of :func:`_response_monomials`),
    V0 (``v_entries``) and W0 per sign (P-major over the tilt monomials of
    :func:`_tilt_spec`, those of ``w_live``).

    Attributes
    ----------
    group, flip : tuple of ndarray
        Per part each entry's group and whether it is its pair's second.
    v_entries : tuple
        (tone p, sensor column c (into s), coefficient) of each V entry.
    w_live : ndarray (2, P, R) bool
        The W entries per sign.
    exponents, columns : ndarray (G, P), (G,)
        Each group's monomial (the first of its pair) and layout column.
    responses, tilt : tuple
        :func:`_response_monomials` and :func:`_tilt_spec`, as formed for them.
    """

    group: tuple
    flip: tuple
    v_entries: tuple
    w_live: np.ndarray
    exponents: np.ndarray
    columns: np.ndarray
    responses: tuple
    tilt: tuple


@dataclass(frozen=True)
class StartEntries:
    """What the start value changes in the recursion's initial state.

    Attributes
    ----------
    shift : ndarray (n_c, n)
        The mean, added to every alignment map's core rows.
    fluctuation : ndarray (n, n_c, n_c)
        Per initial value x_o,i, per unit variance: the covariance of its
        fluctuation that is neither folded into a response nor explained by
        a random state (it is uncorrelated with every other term).
    regression : dict
        Layout index of a random state z_q -> (that of its coefficient, beta_q (n_c,)).
    responses : ndarray (n_c, 2 M)
        The unit responses' start ([Re | Im]).
    rest : tuple
        (exponents, columns, coefficients) of the monomials in the fluctuation
        that meet no carried term, and, where the start value was summed
        into :class:`EntryGroups`, each one's group there (-1: none).
    tbar : ndarray (n_c, n), optional
        The alignment maps' weighted mean (their core rows): the initial
        core errors' P_sx is Phi(t, 0) tbar sigma^2.
    spread : tuple, optional
        The maps' spread where it reaches: the layout columns i, sigma_i^2 S_i
        (S_i = sum_k w_k t_ki t_ki' - tbar_i tbar_i', (R, n_c, n_c)) and Y_p
        at the start (P, n_c, n_c): the start's -Y_p (T_k - tbar) x_o, folded
        into the fluctuation, meets Y_p(t) Phi T_k x_o at the output times
        (:func:`covins.vibration.output_oscillations.output_terms`).
    """

    shift: np.ndarray
    fluctuation: np.ndarray
    regression: dict
    responses: np.ndarray
    rest: tuple = ()
    tbar: np.ndarray | None = None
    spread: tuple = ()


def _unit(P: int, p: int, sign: int = 1) -> np.ndarray:
    e = np.zeros(P, dtype=np.int8)
    e[p] = sign
    return e


def _tone_parts(model, drive, A, env):
    """Per phase p = (axis a, tone l), at the N points of ``drive`` (A (N, n_c, n_c)):
    f_p = C_s^n e_a A_al e^{j nu_l t} / 2 (N, P, 3), its angular frequency (P,),
    and the coefficients of e^{j alpha_p} in Y and V (N, P, ...)
    (:func:`covins.vibration.oscillatory.oscillating_parts` without the 2 Re):

        Y_p = N(f_p / (j nu)^(1..3)),  V_p = -N_(1, 2, 3)(f_p / (j nu)^(2..4), B),

    N the Neumann sum x0 + A x1 + A^2 x2 of [x .] (times B's tilt rows for V)."""
    from covins.vibration.oscillatory import _skew, neumann_sum

    nu = 2 * np.pi * np.asarray(env.frequency, dtype=float)
    K = nu.size
    N, nc, P = A.shape[0], A.shape[-1], 3 * K
    c_sn, a1, a2 = drive.c_sn, A[:, :, _VEL], (A @ A)[:, :, _VEL]
    B = model.evaluate(drive).coupling
    cols = np.nonzero(np.any(B[:, _ATT] != 0, axis=(0, 1)))[0]
    t = np.asarray(drive.time, dtype=float)
    axis, tone = np.repeat(np.arange(3), K), np.tile(np.arange(K), 3)   # p = a K + l
    h = nu[tone]
    jn = 1j * h
    amp = np.asarray(env.amplitude, dtype=float)[axis, tone] / 2
    f = np.swapaxes(c_sn[:, :, axis], 1, 2) * (amp * np.exp(jn * t[:, None]))[..., None]
    x = [_skew(f / jn[:, None] ** q) for q in range(1, 5)]            # (N, P, 3, 3)
    Y = np.zeros((N, P, nc, nc), dtype=complex)
    Y[..., _ATT] = neumann_sum(a1[:, None], a2[:, None], *x[:3])
    V = np.zeros((N, P, nc, B.shape[2]), dtype=complex)
    if cols.size:
        Bt = B[:, None, _ATT][..., cols]                                  # (N, 1, 3, m)
        V[..., cols] = -neumann_sum(a1[:, None], a2[:, None], *(xq @ Bt for xq in x[1:]),
                                    weights=(1, 2, 3))
    return f, h, Y, V


def _tilt_monomials(model, drive, A, env, spec=None):
    """The tilt oscillation X_l = L^{-1} B_l of the vibrated blocks, monomial by
    monomial (:func:`covins.vibration.oscillatory._tilt_terms`: two Neumann
    terms), at the N points of ``drive``: (exponents (R, P), angular frequency
    (R,), layout column (R,), X (N, R, 3)), X e^{j m.alpha} the oscillation of
    that column there. The monomials do not depend on the point
    (:func:`_tilt_spec`, which ``spec`` may hold already)."""
    exps, harm, cols, v, row0, amp, fcomp = _tilt_spec(model, env) if spec is None else spec
    # the force direction u = C_s^n v on rows row0.. (gyro: the tilt rows),
    # amplitude a (times a static force component for the g^2 singles)
    u = np.einsum("nij,rj->nri", drive.c_sn, v)                           # (N, R, 3)
    At = A[:, _ATT]
    Au = np.where((row0 == 6)[None, :, None], u @ np.swapaxes(At[:, :, 6:9], 1, 2),
                  u @ np.swapaxes(At[:, :, 3:6], 1, 2))
    jn = 1j * harm[None, :, None]
    x = Au / jn + np.where((row0 == 6)[None, :, None], u, 0.0)
    a = np.where(fcomp >= 0, drive.f_s[:, np.maximum(fcomp, 0)], 1.0) * amp     # (N, R)
    return exps, harm, cols, a[..., None] * x / jn


def _tilt_spec(model, env):
    """The monomials of :func:`_tilt_monomials` and how each is formed:
    (exponents (R, P), angular frequency (R,), layout column (R,), the force
    direction in the sensor frame v (R, 3), its rows (R,: 6 the tilts, 3 the
    velocities), amplitude (R,), the static force component it takes (R,:
    -1 none))."""
    from covins.models.blocks import unit_force_columns
    from covins.vibration.oscillatory import _vibrated_blocks
    from covins.vibration.rectification import PAIRS

    nu = 2 * np.pi * np.asarray(env.frequency, dtype=float)
    K = nu.size
    P = 3 * K
    tol = 1e-9 * nu.max()
    layout = model.layout
    amp = env.amplitude
    rows: list = []

    def add(m, w, col, v, row0, a, fcomp=-1):
        rows.append((m, w, col, v, row0, a, fcomp))

    for block in _vibrated_blocks(model):
        first = layout[block.name].start
        if block.type.name == "gyro_g2":
            for i in range(3):
                a, b = PAIRS[i]
                v = -np.eye(3)[i]
                for l in range(K):
                    # fbar_a v~_b + v~_a fbar_b
                    add(_unit(P, b * K + l), nu[l], first + i, v, 6, amp[b, l] / 2, a)
                    add(_unit(P, a * K + l), nu[l], first + i, v, 6, amp[a, l] / 2, b)
                    for m in range(K):
                        pr = amp[a, l] * amp[b, m] / 4
                        add(_unit(P, a * K + l) + _unit(P, b * K + m), nu[l] + nu[m],
                            first + i, v, 6, pr)
                        d = nu[l] - nu[m]
                        if d > tol:
                            add(_unit(P, a * K + l) - _unit(P, b * K + m), d, first + i, v, 6, pr)
                        elif d < -tol:
                            add(_unit(P, b * K + m) - _unit(P, a * K + l), -d, first + i, v, 6, pr)
        else:
            unit = unit_force_columns(block.type)                      # (3 axes, 3, nb)
            row0, sign = (6, -1.0) if block.type.target == "gyro" else (3, 1.0)
            for ax in range(3):
                for j in range(unit.shape[2]):
                    if not np.any(unit[ax, :, j]):
                        continue
                    for l in range(K):
                        add(_unit(P, ax * K + l), nu[l], first + j, sign * unit[ax, :, j], row0,
                            amp[ax, l] / 2)
    if not rows:
        return (np.zeros((0, P), dtype=np.int8), np.zeros(0), np.zeros(0, dtype=np.int64),
                np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0),
                np.zeros(0, dtype=np.int64))
    m, w, col, v, row0, a, fcomp = zip(*rows)
    return (np.array(m), np.array(w), np.array(col, dtype=np.int64), np.array(v),
            np.array(row0, dtype=np.int64), np.array(a, dtype=float),
            np.array(fcomp, dtype=np.int64))


def _pair_monomials(env, a: int, b: int, K: int) -> dict[float, list[tuple[np.ndarray, float]]]:
    """Frequency (Hz, rounded) -> the product monomials of v_a v_b there and their
    amplitudes (those of :func:`covins.vibration.random_phase._pair_weights`)."""
    A, f = env.amplitude, np.asarray(env.frequency, dtype=float)
    P = 3 * K
    out: dict[float, list] = {}
    for l in range(K):
        for m in range(K):
            out.setdefault(round(float(f[l] + f[m]), 9), []).append(
                (_unit(P, a * K + l) + _unit(P, b * K + m), A[a, l] * A[b, m] / 4))
            if l > m:
                out.setdefault(round(float(f[l] - f[m]), 9), []).extend([
                    (_unit(P, a * K + l) - _unit(P, b * K + m), A[a, l] * A[b, m] / 4),
                    (_unit(P, b * K + l) - _unit(P, a * K + m), A[b, l] * A[a, m] / 4)])
    return out


def _response_monomials(model, terms):
    """The phase monomials of the unit responses (:mod:`covins.vibration.random_phase`):
    per monomial its response column, exponents, amplitude and the layout
    index of the state it multiplies. A tone's column (axis a, tone l, state
    j) has the one monomial e^{j alpha_al}, amplitude A_al / 2; gyro i's
    product column at a frequency every product monomial of its pair there
    (:func:`_pair_monomials`)."""
    from covins.vibration.rectification import PAIRS

    env, nc = model.vibration_random, model.n_core
    K = np.asarray(env.frequency).size
    P = 3 * K
    cols, exps, amps, states = [], [], [], []
    live = terms.live
    for l in range(terms.linear_omega.size):
        for c, (a, j) in enumerate(live):
            cols.append(l * len(live) + c)
            exps.append(_unit(P, a * K + l))
            amps.append(env.amplitude[a, l] / 2)
            states.append(nc + int(terms.affected[j]))
    freqs = np.round(terms.pair_omega / (2 * np.pi), 9)
    for i in terms.gyros:
        monomials = _pair_monomials(env, *PAIRS[i], K)
        for f, fr in enumerate(freqs):
            column = terms.linear_omega.size * len(live) + f * len(terms.gyros) + \
                terms.gyros.index(i)
            for m, amp in monomials.get(round(float(fr), 9), []):
                cols.append(column)
                exps.append(m)
                amps.append(amp)
                states.append(nc + int(terms.affected[terms.g2[i]]))
    return (np.array(cols, dtype=np.int64), np.array(exps, dtype=np.int8).reshape(-1, P),
            np.array(amps, dtype=float), np.array(states, dtype=np.int64))


#: Octal digits per integer key: 8^17 = 2^51, exact in a float product.
_DIGITS = 17


def _keys_numpy(exps: np.ndarray, cols) -> tuple[np.ndarray, np.ndarray]:
    """Integer keys (N, k) of each (monomial pair +-m, column) and whether m
    is its pair's second (the one with the larger keys): the exponents + 3 as
    octal digits, ``_DIGITS`` to a key (so -m has the keys S - k, S those of
    the digits 6), the column as the last key."""
    digits = np.atleast_2d(exps).astype(float) + 3.0
    P = digits.shape[1]
    scale = np.zeros((P, max(1, -(-P // _DIGITS))))      # the chunks' place values
    for i in range(0, P, _DIGITS):
        scale[i:i + _DIGITS, i // _DIGITS] = 8.0 ** np.arange(min(_DIGITS, P - i))
    keys = digits @ scale
    full = 6.0 * scale.sum(axis=0)
    turned = full - keys
    differ = turned != keys
    first = np.argmax(differ, axis=1)
    rows = np.arange(keys.shape[0])
    flip = differ[rows, first] & (turned[rows, first] < keys[rows, first])
    keys = np.where(flip[:, None], turned, keys).astype(np.int64)
    return np.column_stack([keys, np.broadcast_to(np.asarray(cols, np.int64), flip.shape)]), flip


def _keys_loop(exps, cols, keys, turned, flip):
    """:func:`_keys_numpy` row by row in integers: keys (N, k + 1) and flip
    (N,) filled, ``turned`` (N, k) scratch for -m's keys."""
    N, P = exps.shape
    k = turned.shape[1]
    for r in range(N):
        for c in range(k):
            a, b = 0, 0
            for i in range(min(P, (c + 1) * _DIGITS) - 1, c * _DIGITS - 1, -1):
                d = exps[r, i]
                a = a * 8 + (d + 3)
                b = b * 8 + (3 - d)
            keys[r, c], turned[r, c] = a, b
        f = False
        for c in range(k):
            if turned[r, c] != keys[r, c]:
                f = turned[r, c] < keys[r, c]
                break
        flip[r] = f
        if f:
            for c in range(k):
                keys[r, c] = turned[r, c]
        keys[r, k] = cols[r]


_keys_kernel = njit(cache=True, nogil=True)(_keys_loop) if njit is not None else None


def _keys(exps: np.ndarray, cols) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_keys_numpy`, compiled where numba is at hand."""
    if _keys_kernel is None:
        return _keys_numpy(exps, cols)
    exps = np.ascontiguousarray(np.atleast_2d(exps), dtype=np.int8)
    N, P = exps.shape
    k = max(1, -(-P // _DIGITS))
    cols = np.ascontiguousarray(np.broadcast_to(np.asarray(cols, np.int64), (N,)))
    keys, flip = np.empty((N, k + 1), dtype=np.int64), np.empty(N, dtype=bool)
    _keys_kernel(exps, cols, keys, np.empty((N, k), dtype=np.int64), flip)
    return keys, flip


def _mix(keys: np.ndarray) -> np.ndarray:
    """One integer per key row (wrapping int64 arithmetic): equal rows give
    equal mixes; unequal ones almost never do, and every use checks."""
    out = np.zeros(keys.shape[0], dtype=np.int64)
    with np.errstate(over="ignore"):
        for k in keys.T:
            out = out * np.int64(0x9E3779B1) + k
    return out


def _groups(exps: np.ndarray, cols: np.ndarray, with_keys: bool = False):
    """Each row's group among the distinct pairs (+-m, column), whether the
    row is its pair's second (its term is conj(c) at the first), and one row
    of each group (and, ``with_keys``, each row's keys): grouped by integer
    keys (three bits per exponent, |m_i| <= 3) rather than a sort of the rows
    themselves."""
    if exps.size and max(exps.max(), -exps.min()) > 3:
        raise ValueError("phase monomials beyond the third power of a tone")
    keys, flip = _keys(exps, cols)
    group, first = _groups_of_keys(keys)
    return (group, flip, first) + ((keys,) if with_keys else ())


def _group_monomials(exps: np.ndarray, flip: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Each group's monomial, the first of its pair +-m, from its row ``first``
    (:func:`_groups`): that row's exponents, negated where it is the second."""
    return exps[first] * np.where(flip[first], -1, 1).astype(np.int8)[:, None]


def _groups_of_keys(keys: np.ndarray):
    """Each row's group among the distinct rows of ``keys`` (N, k) int64 and
    the first row of each (the lowest index): one sort on the mix of the
    keys, then a check that equal mixes are equal keys (else the exact sort
    on all of them)."""
    mix = _mix(keys)
    order = np.argsort(mix, kind="stable")
    group, new = np.empty(order.size, dtype=np.int64), np.empty(order.size, dtype=bool)
    if not _runs(order, mix, keys, group, new):
        order = np.lexsort(keys.T[::-1])
        same = np.all(np.diff(keys[order], axis=0) == 0, axis=1)
        new = np.concatenate([[True], ~same])
        group[order] = np.cumsum(new) - 1
    return group, order[new]


def _runs_numpy(order, mix, keys, group, new) -> bool:
    """The groups of rows sorted by their keys' mix (``order``): each row's
    group and whether it starts one (in sorted order); False where two rows
    of equal mix differ in their keys (nothing filled then)."""
    same = np.diff(mix[order]) == 0
    if np.any(same & np.any(np.diff(keys[order], axis=0) != 0, axis=1)):
        return False
    new[:] = np.concatenate([[True], ~same])
    group[order] = np.cumsum(new) - 1
    return True


def _runs_loop(order, mix, keys, group, new) -> bool:
    g = -1
    for r in range(order.size):
        i = order[r]
        if r > 0 and mix[i] == mix[order[r - 1]]:
            j = order[r - 1]
            for c in range(keys.shape[1]):
                if keys[i, c] != keys[j, c]:
                    return False
            new[r] = False
        else:
            g += 1
            new[r] = True
        group[i] = g
    return True


_runs = njit(cache=True, nogil=True)(_runs_loop) if njit is not None else _runs_numpy


def _summed(exps: np.ndarray, cols: np.ndarray, coef: np.ndarray):
    """The distinct pairs (+-m, column) (:func:`_groups`), each as the first of
    its pair with the summed coefficients of both (a term at -m is conj(c)
    at m). Returns exponents, columns and coefficients."""
    group, flip, first = _groups(exps, cols)
    coef = np.where(flip[:, None], np.conj(coef), coef)
    summed = np.empty((first.size,) + coef.shape[1:], dtype=complex)
    for i in range(coef.shape[1]):                          # sums per group
        summed[:, i] = (np.bincount(group, coef[:, i].real, first.size)
                        + 1j * np.bincount(group, coef[:, i].imag, first.size))
    return _group_monomials(exps, flip, first), cols[first], summed


class _Table:
    """Row lookup of (monomial, column) entries, each pair +-m under its first
    (by :func:`_keys`): the sorted mixes of their keys, checked on the keys
    (``keys``, if at hand, instead of ``exps`` and ``cols``)."""

    def __init__(self, exps: np.ndarray, cols: np.ndarray, keys: np.ndarray | None = None):
        self.keys = _keys(exps, cols)[0] if keys is None else keys
        mix = _mix(self.keys)
        self.order = np.argsort(mix, kind="stable")
        self.sorted = mix[self.order]
        self.exact = None                  # two mixes alike: look the keys up instead
        if np.any(np.diff(self.sorted) == 0):
            self.exact = {tuple(k): r for r, k in enumerate(self.keys.tolist())}

    def rows(self, exps, cols) -> tuple[np.ndarray, np.ndarray]:
        """Entry rows (-1: none) of monomials exps (L, P) on columns cols, and
        whether each is its pair's second (the entry holds the conjugate)."""
        exps = np.atleast_2d(np.asarray(exps, dtype=np.int8))
        if not exps.size or not self.sorted.size:
            return np.full(exps.shape[0], -1, dtype=np.int64), np.zeros(exps.shape[0], bool)
        keys, flip = _keys(exps, np.broadcast_to(cols, exps.shape[:1]))
        if self.exact is not None:
            return np.array([self.exact.get(tuple(k), -1) for k in keys.tolist()],
                            dtype=np.int64), flip
        at = np.minimum(np.searchsorted(self.sorted, _mix(keys)), self.sorted.size - 1)
        row = self.order[at]
        hit = np.all(self.keys[row] == keys, axis=1)
        return np.where(hit, row, -1), flip


def carries_start_value(model) -> bool:
    """Whether the recursion carries the start value (:func:`start_value`):
    for independent axes; with coherent ones its monomials correlate across
    axes, and it is not."""
    return not np.any(np.asarray(model.vibration_random.coherence) > 0)


def start_value(model, flight, terms, groups: EntryGroups | None = None) -> StartValue | None:
    """The start value at t = 0 (module docstring), monomial by monomial;
    None for coherent axes (not carried: its monomials then correlate
    across axes). Its entries are summed per pair (+-m, column) by
    :func:`_summed`, or into ``groups`` where those are at hand.

    delta = Y0 (Z0_lin + WV0) - WV0 - Y0 T_c x_o with, at the flight's first
    point (its first phase),

    - Y0 = 2 Re sum_p e^{j alpha_p} Y_p and V0 likewise (:func:`_tone_parts`);
    - Z0_lin from the random-phase unit responses' slaved part y(0)
      (:func:`covins.vibration.random_phase.slaved_responses`): a tone's
      column at amplitude A_al / 2, a product column at each monomial's;
    - W0 = 2 Re sum_q A^{q-1} sum f_p x X^(+-) / (j mu)^q per pair of a tone
      p of f and a monomial of the tilt oscillation (:func:`_tilt_monomials`),
      mu = nu_p +- nu != 0.

    Y0 times WV0 is left out: WV0 lives on the velocity rows, and Y0 takes
    tilts (its tilt rows are those of A's transport terms, 1e-7 of it).
    """
    from covins.models.core import core_dynamics
    from covins.vibration.random_phase import slaved_responses

    env = model.vibration_random
    if not carries_start_value(model):
        return None
    K = np.asarray(env.frequency).size
    P = 3 * K
    t = np.array([0.0])
    drive = model.drive(flight.sample(t, phase=0))
    A = core_dynamics(drive, model.earth, model.baro)
    f, nu_p, Yp, Vp = _tone_parts(model, drive, A, env)
    f, Yp, Vp = f[0], Yp[0], Vp[0]                      # the one point
    a1, a2 = A[0][:, _VEL], (A[0] @ A[0])[:, _VEL]
    # Z0_lin per monomial, from the unit responses' y at t = 0
    y, inverse = slaved_responses(model, terms, flight, t, np.array([1.0]))
    M = terms.n_columns
    y0 = y[inverse[0]][:, :M] + 1j * y[inverse[0]][:, M:]                   # (nc, M)
    responses = _response_monomials(model, terms) if groups is None else groups.responses
    zcol, ze, zamp, zc = responses
    zx = zamp[:, None] * y0[:, zcol].T
    randoms = _random_states(model)
    xe, xh, xc, X = _tilt_monomials(model, drive, A, env, None if groups is None else groups.tilt)
    Xs = [X[0], np.conj(X[0])]                          # X^(+-) at t = 0
    group = None
    if groups is not None:
        exps, cols, coef, group = _summed_into(groups, zx, Yp, Vp, f, Xs, nu_p, xh, a1, a2)
    else:
        exps, cols, coef = _own_sums(model, P, zx, ze, zc, Yp, Vp, randoms, f, Xs, nu_p,
                                     xe, xh, xc, a1, a2)
    coef[~np.any(exps != 0, axis=1)] = coef[~np.any(exps != 0, axis=1)].real   # 2 Re c
    return StartValue(exps, cols, coef, Yp, randoms, group, responses)


def _summed_into(groups: EntryGroups, zx, Yp, Vp, f, Xs, nu_p, xh, a1, a2):
    """The start value's entries summed into ``groups`` by the compiled passes
    of :mod:`covins.vibration.group_sums` as they form them: Y0 Z0 per sign
    (Y_p or its conjugate on the responses' tilt rows ``zx`` (R_z, n_c)),
    -V0 on the groups' V entries, -W0 per sign (f_p x X^(+-) at the live
    pairs, ``Xs`` X^(+-) at the start). Returns the groups' (exponents,
    columns, summed coefficients, index) of those with a term."""
    nc = Yp.shape[1]
    vp, vc, vx = groups.v_entries
    if np.any(np.delete(Vp, vc, axis=2) != 0):
        raise RuntimeError("V reaches a column the start value's groups left out")
    sums = np.zeros((groups.columns.size, nc), dtype=complex)
    T = np.ascontiguousarray(zx[:, _ATT])
    for i, Ys in enumerate((Yp, np.conj(Yp))):
        YtT = np.ascontiguousarray(np.swapaxes(Ys[:, :, _ATT], 1, 2))            # (P, 3, nc)
        _y_sums(T, YtT, groups.group[i], groups.flip[i], np.arange(groups.group[i].size), sums)
    _group_sums(np.ascontiguousarray(-Vp[vp, :, vc] * vx[:, None]), groups.group[2],
                groups.flip[2], sums)
    for i, sign in enumerate((1, -1)):
        lp, lr = np.nonzero(groups.w_live[i])
        inv = 1.0 / (1j * (nu_p[lp] + sign * xh[lr]))
        _w_sums(np.ascontiguousarray(-f), np.ascontiguousarray(Xs[i]), lp, lr, inv,
                np.ascontiguousarray(a1), np.ascontiguousarray(a2), groups.group[3 + i],
                groups.flip[3 + i], np.arange(lp.size), sums)
    rows = np.nonzero(np.any(sums != 0, axis=1))[0]
    return groups.exponents[rows], groups.columns[rows], sums[rows], rows


def _own_sums(model, P, zx, ze, zc, Yp, Vp, randoms, f, Xs, nu_p, xe, xh, xc, a1, a2):
    """The start value's entries (as :func:`_summed_into` forms them), each
    pair (+-m, column) summed by :func:`_summed`: exponents, columns and
    coefficients."""
    nc = model.n_core
    parts_e, parts_c, parts_x = [], [], []               # exponents, columns, coefficients
    # Y0 Z0: (+-) e_p + theta, Y_p (or its conjugate) on Z's tilt rows
    for sign, Ys in ((1, Yp), (-1, np.conj(Yp))):
        parts_e.append((sign * np.eye(P, dtype=np.int8)[:, None, :] + ze[None]).reshape(-1, P))
        parts_c.append(np.broadcast_to(zc, (P, zc.size)).reshape(-1))
        parts_x.append(np.swapaxes(Ys[:, :, _ATT] @ zx[:, _ATT].T, 1, 2).reshape(-1, nc))
    # -V0: single monomials; on a random state z_q = s_j p_q(alpha) the
    # products e_p + m of V_p with p_q's monomials, on s_j
    vcols = np.nonzero(np.any(Vp != 0, axis=(0, 1)))[0]
    plain = np.array([c for c in vcols if nc + c not in randoms], dtype=np.int64)
    if plain.size:
        parts_e.append(np.repeat(np.eye(P, dtype=np.int8), plain.size, axis=0))
        parts_c.append(np.tile(nc + plain, P))
        parts_x.append(-np.moveaxis(Vp[:, :, plain], 2, 1).reshape(-1, nc))
    for c in vcols:
        if nc + c not in randoms:
            continue
        j, poly = randoms[nc + c]
        ms, pc = polynomial_arrays(poly, P)
        parts_e.append((np.eye(P, dtype=np.int8)[:, None, :] + ms[None]).reshape(-1, P))
        parts_c.append(np.full(P * ms.shape[0], j))
        parts_x.append(-(Vp[:, None, :, c] * pc[None, :, None]).reshape(-1, nc))
    # -W0: f_p x X^(+-) / (j mu)^q, Neumann sum in A
    for sign, X in zip((1, -1), Xs if xe.shape[0] else ()):
        mu = nu_p[:, None] + sign * xh[None, :]                          # (P, R)
        ok = np.abs(mu) > 1e-9 * nu_p.max()         # mu = 0: the sculling drift
        inv = np.where(ok, 1.0 / (1j * np.where(ok, mu, 1.0)), 0.0)
        w = _w_entries(np.cross(f[:, None, :], X[None, :, :]), inv, a1, a2)   # (P, R, nc)
        parts_e.append((np.eye(P, dtype=np.int8)[:, None, :] + sign * xe[None]).reshape(-1, P))
        parts_c.append(np.broadcast_to(xc, (P, xc.size)).reshape(-1))
        parts_x.append(-w.reshape(-1, nc))
    if not parts_e:
        return (np.zeros((0, P), dtype=np.int8), np.zeros(0, dtype=np.int64),
                np.zeros((0, nc), dtype=complex))
    exps, coef, cols = np.concatenate(parts_e), np.concatenate(parts_x), np.concatenate(parts_c)
    keep = np.any(coef != 0, axis=1)
    return _summed(exps[keep], cols[keep], coef[keep])


def _random_states(model) -> dict[int, tuple[int, dict]]:
    """The states that stand for phase monomials: layout index -> (layout index
    of the coefficient s_j, polynomial p with state = s_j p): ``vibration.<gyro>``
    = D_i (r_i - E r_i) and the sculling states
    (:attr:`covins.vibration.sculling.ScullingTerms.polynomials`)."""
    layout, terms = model.layout, model.vibration_sculling
    names = set(layout.names)
    return {layout.index(name): (layout.index(coefficient), poly)
            for name, (coefficient, poly) in (terms.polynomials if terms else {}).items()
            if name in names and coefficient in names}


def _random_state_arrays(model) -> dict[int, tuple[int, np.ndarray, np.ndarray]]:
    """:func:`_random_states` with each polynomial as arrays: layout index ->
    (layout index of s_j, exponents (k, P) int8, coefficients (k,) complex)
    (:attr:`covins.vibration.sculling.ScullingTerms.polynomial_arrays`)."""
    arrays = model.vibration_sculling.polynomial_arrays if model.vibration_sculling else {}
    P = 3 * np.asarray(model.vibration_random.frequency).size
    out = {}
    for q, (j, poly) in _random_states(model).items():
        name = model.layout.names[q]
        out[q] = (j,) + (arrays[name] if name in arrays else polynomial_arrays(poly, P))
    return out


def start_entries(model, start: StartValue, terms, T: np.ndarray,
                  weights: np.ndarray) -> StartEntries:
    """The recursion's initial entries of the start value (module docstring)
    for the alignment maps T (K, n, n) with weights w (K,), independent
    uniform phases: E[e^{j m.alpha}] is 1 for m = 0 and 0 otherwise, so each
    pair of monomials +-m with its coefficient c (per initial value) adds
    2 Re(c c^H) to the covariance and correlates only with terms of the same
    monomials.
    """
    env = model.vibration_random
    nc, n = model.n_core, model.layout.size
    K = np.asarray(env.frequency).size
    P = 3 * K
    w = np.asarray(weights, dtype=float)
    # the maps enter through -Y_p T_k (single monomials): their mean over the
    # maps is an entry like the others, their spread over the maps, per
    # column i, V_i = sum_k w_k t_ki t_ki' - tbar_i tbar_i', adds
    # 2 Re(Y_p V_i Y_p^H) to the fluctuation whatever else the monomial meets
    Tc = T[:, :nc]
    tbar = np.einsum("k,kij->ij", w, Tc)
    spread = np.einsum("k,kai,kbi->iab", w, Tc, Tc) - np.einsum("ai,bi->iab", tbar, tbar)
    reach = np.nonzero(np.any(tbar != 0, axis=0) | np.any(spread != 0, axis=(1, 2)))[0]
    table = _Table(start.exponents, start.column)
    C = start.coefficient.copy()
    exps, cols = start.exponents, start.column
    group = start.group
    # -Y_p tbar on the reached columns: added to the entries of the same
    # monomial and column, new entries for the others
    ye = np.repeat(np.eye(P, dtype=np.int8), reach.size, axis=0)
    yc = np.tile(reach, P)
    yx = -np.einsum("pij,jr->pri", start.tone_y, tbar[:, reach]).reshape(-1, nc)
    rows, flips = table.rows(ye, yc)
    yx = np.where(flips[:, None], np.conj(yx), yx)
    found = rows >= 0
    np.add.at(C, rows[found], yx[found])
    if not found.all():
        sign = np.where(flips[~found], -1, 1).astype(np.int8)[:, None]
        exps = np.concatenate([exps, ye[~found] * sign])
        cols = np.concatenate([cols, yc[~found]])
        C = np.concatenate([C, yx[~found]])
        if group is not None:                        # not in the groups: looked up later
            group = np.concatenate([group, np.full(int(np.sum(~found)), -1)])
        table = _Table(exps, cols)

    fluct = np.zeros((n, nc, nc))
    Yv = start.tone_y[None] @ spread[reach][:, None]                        # (i, P, nc, nc)
    fluct[reach] += 2 * np.einsum("ipab,pcb->iac", Yv, np.conj(start.tone_y)).real
    shift = np.zeros((nc, n))
    zero = ~np.any(exps != 0, axis=1)
    np.add.at(shift.T, cols[zero], 2 * C[zero].real)
    C[zero] = 0.0

    # the unit responses' monomials: (response column, monomial, amplitude, state)
    fcol, fold_m, famp, fstate = (_response_monomials(model, terms) if start.responses is None
                                  else start.responses)
    J = np.zeros((nc, terms.n_columns), dtype=complex)
    if fcol.size:
        # J_c += sum_theta amp_theta c_theta / W_c (W_c = sum amp^2 over the
        # column's monomials); what J_c does not carry stays fluctuation
        W = np.zeros(terms.n_columns)          # over all of a column's monomials
        np.add.at(W, fcol, famp**2)
        rows, flips = table.rows(fold_m, fstate)
        ok = (rows >= 0) & (famp != 0)
        fcol, famp, fstate, rows, flips = fcol[ok], famp[ok], fstate[ok], rows[ok], flips[ok]
        c = C[rows]
        c = np.where(flips[:, None], np.conj(c), c)
        hsum = np.zeros((terms.n_columns, nc), dtype=complex)
        np.add.at(hsum, fcol, famp[:, None] * c)
        used = np.unique(fcol)
        h = hsum[used] / W[used, None]
        J[:, used] = h.T
        col_state = np.zeros(terms.n_columns, dtype=np.int64)
        col_state[fcol] = fstate
        np.add.at(fluct, fstate, 2 * np.einsum("ri,rj->rij", c, np.conj(c)).real)
        np.add.at(fluct, col_state[used],
                  -2 * W[used, None, None] * np.einsum("ri,rj->rij", h, np.conj(h)).real)
        C[rows] = 0.0

    regression = {}
    sigma2 = model.layout.initial_variances
    if np.any(np.isin(list(start.random_states), reach)):
        # -Y0 T z_q would need z_q's polynomial too (as V0 has): the maps never
        # reach them (the vibration acts in flight only), so it is not built
        raise ValueError("an alignment map reaches a random vibration state")
    arrays = _random_state_arrays(model)
    live = [(q, j) for q, (j, _) in start.random_states.items()
            if sigma2[q] > 0 and sigma2[j] > 0]
    if live:                                             # every polynomial's rows at once
        ms = np.concatenate([arrays[q][1] for q, _ in live])
        js = np.concatenate([np.full(arrays[q][1].shape[0], j) for q, j in live])
        all_rows, all_flips = table.rows(-ms, js)
        cut = np.cumsum([0] + [arrays[q][1].shape[0] for q, _ in live])
    for k, (q, j) in enumerate(live):
        # E[delta z_q] / sigma_j^2 = 2 Re sum c_m p_-m, each pair once (at its first)
        pcs = arrays[q][2]
        rows, flips = all_rows[cut[k]:cut[k + 1]], all_flips[cut[k]:cut[k + 1]]
        ok = (rows >= 0) & ~flips
        cross = 2 * (pcs[ok] @ C[rows[ok]]).real
        beta = cross * sigma2[j] / sigma2[q]        # E[delta z_q] / Var z_q
        regression[q] = (j, beta)
        fluct[j] -= np.outer(beta, beta) * sigma2[q] / sigma2[j]
    # the rest: each pair +-m uncorrelated with all but itself
    for col in np.unique(cols):
        c = C[cols == col]
        fluct[col] += 2 * (c.T @ np.conj(c)).real
    responses = np.concatenate([J.real, J.imag], axis=1)
    live_rows = np.any(C != 0, axis=1)
    rest = (exps[live_rows], cols[live_rows], C[live_rows])
    return StartEntries(shift, fluct, regression, responses,
                        rest + (() if group is None else (group[live_rows],)), tbar,
                        (reach, sigma2[reach, None, None] * spread[reach], start.tone_y))
