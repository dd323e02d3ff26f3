"""Random phases: the vibration's oscillations at the output times.

With fixed phases the propagator carries the vibration in the core's
f^n x tilt coupling through x_c = (I + Y) x_slow + Z s
(:func:`covins.vibration.oscillatory.fixed_phase_step`). Under random
phases the recursion carries the slow state (its phase-free part X_0, the
random states z_q = s_j p_q(alpha) through their responses R_q z_q,
R_q = P_cz_q / Var z_q, the unit responses' transients and the start value's
rest, :mod:`covins.vibration.start_value`) and the unit responses'
oscillation y (:mod:`covins.vibration.random_phase`); at an output time the
error is x_c, whose oscillations Y x_slow and the W, V parts of Z are not
in that state.

Group every term by its phase monomial e^{j n.alpha} (each pair +-n once)
and sensor state s_j: for independent uniform phases two terms correlate
only on equal monomials, so with C_n the carried and E_n the missing
coefficients (n_c, n) on n and P = diag(sigma^2) the sensor states'
variances, the output-time oscillations add

    dP = sum_{n != 0} 2 Re[(C_n + E_n) P (C_n + E_n)^H - C_n P C_n^H]
         + D_0 P_sx^T + P_sx D_0^T + D_0 P D_0^T,          D_0 = 2 Re E_0,
         + sum_p 2 Re[K_p P_sx^T Y_p^H + Y_p P_sx K_p^H + Y_p P_00 Y_p^H]
         - sum_p 2 Re[Y_p Phi S Y_p(0)^H Phi^T + Phi Y_p(0) S Phi^T Y_p^H],

K_p = C_p + E_p on the single monomial e_p (the second line is Y_p X_0), with
P_sx = E[X_0 x_o^T] (the recursion's P_cs; Phi(t, 0) tbar sigma^2 for the
initial core errors, tbar the alignment maps' mean) and P_00 = Cov(X_0)
(P_cc less R_q R_q^T Var z_q). The last line is Y_p X_0 against the
start's -Y_p(0) (T_k - tbar) x_o, which the start value folds into the
fluctuation: S = sum_i sigma_i^2 (E_k t_ki t_ki' - tbar_i tbar_i') the maps'
spread, Phi = Phi(t, 0).
The carried terms: the responses' J_c amp (oscillation and transient), the
random states' rho_m = sum_q p_q,m R_q, the start rest Phi(t, 0) c; the
missing ones: Y_p (and its conjugate on -e_p) times the transients and
rho_m, V_p (on a random state, times its polynomial), and
W = sum_q A^{q-1} f_p x X^(+-) / (j mu)^q per tone p of f and monomial of
the tilt oscillation X (mu = nu_p +- nu != 0; mu = 0 is the sculling
drift, carried). Every term is linear in one sensor state, so each sensor
state's share is its own (the budget), and Y_p P_00 Y_p^H splits with
P_00 over the sources.

The monomials and their grouping depend on the environment only, so they
are found once (:func:`output_oscillations`) and the coefficients are
formed per output by small products, summed per group and put through the
quadratic form by two compiled passes (:func:`output_terms`); most groups,
those without a carried response or random state, need only closed forms
and a bound (:mod:`covins.vibration.outside_groups`). The part
quadratic in the random states' responses has a closed form over the groups
(:func:`random_state_terms`). These terms do not accumulate: against the
sigmas they fall off as the errors grow, the part that grows with the
random states (that closed form and Y_p P_00 Y_p^H) the slowest, so the
propagator forms every term, then only that part, while they matter
(:class:`OutputWindow`, ``covins.covariance.propagate.OUTPUT_TERMS_TOL``).
Reference: the brute bookkeeping of tests/_output_oscillations.py, and the
exact phase average of fixed-phase runs (tests/test_vibration_sculling.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from covins.covariance.sources import has_noise
from covins.models.core import core_dynamics
from covins.vibration.group_sums import _group_sums, _turned_sums, _w_sums, _y_sums
from covins.vibration.oscillatory import refuse_white_inputs
from covins.vibration.outside_groups import outside_bound, outside_groups, rest_cross_terms
from covins.vibration.start_value import (EntryGroups, _group_monomials, _groups,
                                          _groups_of_keys, _keys, _random_state_arrays,
                                          _response_monomials, _Table, _tilt_monomials,
                                          _tilt_spec, _tone_parts)

try:  # numba compiles the group sums; without it a numpy form runs
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["OutputOscillations", "OutputSkeleton", "OutputWindow", "output_oscillations",
           "output_skeleton", "output_terms", "start_groups"]

_ATT, _VEL = slice(6, 9), slice(3, 6)


@dataclass(frozen=True)
class EntryParts:
    """What the entries of the output-time oscillations are made of, before
    any grouping (:class:`OutputSkeleton` and :class:`OutputOscillations`).

    Attributes
    ----------
    response : tuple
        Column c_r, monomial, amplitude a_r and state of each response
        monomial (:func:`covins.vibration.start_value._response_monomials`).
    rho : ndarray (N_m, n_q) complex
        p_q,m of the random states' distinct (monomial, coefficient) rows.
    random_states : ndarray (n_q,)
        Their layout indices.
    rho_carried : ndarray
        The rows carried once (the first of each pair +-m).
    v_entries : tuple
        (tone p, column of V, coefficient) of each V entry.
    v_columns : ndarray
        The columns of V the structure has (those a generic point reaches).
    tilt : tuple
        The tilt oscillation's monomials (:func:`covins.vibration.start_value._tilt_spec`).
    w_live : ndarray (2, P, R) bool
        The W entries (mu != 0) per sign, tone and tilt monomial.
    """

    response: tuple
    rho: np.ndarray
    random_states: np.ndarray
    rho_carried: np.ndarray
    v_entries: tuple
    v_columns: np.ndarray
    tilt: tuple
    w_live: np.ndarray


@dataclass(frozen=True)
class OutputOscillations(EntryParts):
    """The monomials of the output-time oscillations and their groups.

    Entries come in a fixed order (carried: responses, random states;
    missing: Y times transients, Y times the random states, V, W); each
    entry has its group among the G distinct (+-n, column) and is conjugated
    where it is its pair's second. The start rest Phi(t, 0) c is carried
    too; Phi(t, 0) is real, so its entries are summed per group once.

    Attributes
    ----------
    response, rho, random_states, rho_carried, v_entries, v_columns, tilt, w_live
        As in :class:`EntryParts`.
    rest : ndarray (G_r, n_c) complex
        The start rest's sums of its coefficients c (conjugated where
        flipped) per group: its groups are the first G_r.
    carried_flip, missing_flip : ndarray bool
    carried_group, missing_group : ndarray int
        Each entry's group.
    carried_cuts, missing_cuts : tuple
        Where each part of the entries starts and ends.
    carried_groups : int
        The groups with carried entries are the first ``carried_groups``
        (those of the start rest first).
    missing_order : tuple
        Each missing part's entries in the order of their groups (the sums
        then write memory in order).
    monomial : ndarray (G, P) int8
        Each group's monomial (the first of its pair).
    column : ndarray (G,)
        Each group's layout column.
    zero : ndarray (G,) bool
        The phase-free groups.
    frequency : ndarray (G,)
        Each group's angular frequency n.nu (rad/s): where the drive stands
        still its V and W sums turn as e^{j n.nu t}.
    single : tuple
        (tone p, group, flip) of the groups on the single monomials +-e_p.
    random_pairs : tuple
        The part quadratic in the random states' responses (:func:`random_state_terms`):
        operator pairs (a, a') (a < P: Y_p; a >= P: conj(Y_{a-P})), their
        weights Gamma (B, n_q, n_q) and each random state's coefficient column.
    yrho : scipy.sparse.csr_matrix (G, 2 P n_q)
        The entries Y_p rho_m in their groups (:func:`_yrho_matrix`).
    """

    rest: np.ndarray
    carried_flip: np.ndarray
    missing_flip: np.ndarray
    carried_group: np.ndarray
    missing_group: np.ndarray
    carried_cuts: tuple
    missing_cuts: tuple
    carried_groups: int
    missing_order: tuple
    monomial: np.ndarray
    column: np.ndarray
    zero: np.ndarray
    frequency: np.ndarray
    single: tuple
    random_pairs: tuple
    yrho: object


@dataclass(frozen=True)
class OutputSkeleton(EntryParts):
    """The entries of :class:`OutputOscillations` but the start rest's,
    grouped (:func:`output_skeleton`): all that does not depend on the start
    value, whose entries are then summed into its groups (:func:`start_groups`).

    Attributes
    ----------
    response, rho, random_states, rho_carried, v_entries, v_columns, tilt, w_live
        As in :class:`EntryParts`.
    carried_cuts, missing_cuts : tuple
        Where each part of the entries starts and ends (carried: responses,
        random states; then missing, after the carried).
    group, flip : ndarray (N,)
        Each entry's group and whether it is its pair's second.
    monomial, column : ndarray (G, P), (G,)
        Each group's monomial (the first of its pair) and layout column.
    keys : ndarray (G, k)
        Each group's integer keys (:func:`covins.vibration.start_value._keys`).
    yrho : scipy.sparse.csr_matrix (G, 2 P n_q)
        The entries Y_p rho_m in their groups (:func:`_yrho_matrix`).
    random_pairs : tuple
        As in :class:`OutputOscillations` (the sum over the groups does not
        depend on their order, and the start rest adds no Y_p rho_m).
    """

    carried_cuts: tuple
    missing_cuts: tuple
    group: np.ndarray
    flip: np.ndarray
    monomial: np.ndarray
    column: np.ndarray
    keys: np.ndarray
    yrho: object
    random_pairs: tuple


def output_skeleton(model, terms, v_columns=()) -> OutputSkeleton:
    """The entries of the output-time oscillations of a random-phase model with
    the core coupling but the start rest's, grouped (``terms``:
    :func:`covins.vibration.random_phase.random_phase_terms`; ``v_columns``:
    the sensor columns (into s) on which V has entries)."""
    env = model.vibration_random
    K = np.asarray(env.frequency).size
    P = 3 * K
    eye = np.eye(P, dtype=np.int8)
    rc, rm, ra, rs = _response_monomials(model, terms)       # column, monomial, amplitude, state
    randoms = _random_state_arrays(model)
    rho, me, mj = _random_state_rows(randoms, P)
    rho_carried = np.nonzero(~_keys(me, mj)[1])[0] if mj.size else np.zeros(0, np.int64)
    # V: a plain column on e_p; a random state's on e_p + m of its polynomial
    nc = model.n_core
    vp, vc, vx, v_e, v_j = [], [], [], [], []
    for c in v_columns:
        j, ms, pc = randoms.get(nc + c, (nc + c, np.zeros((1, P), np.int8), np.ones(1, complex)))
        vp.append(np.tile(np.arange(P), len(ms))), vc.append(np.full(P * len(ms), c))
        vx.append(np.repeat(pc, P))
        v_e.append((ms[:, None, :] + eye[None]).reshape(-1, P)), v_j.append(np.full(P * len(ms), j))
    vp, vc, vx, v_e, v_j = (np.concatenate(x) if x else np.zeros(0) for x in (vp, vc, vx, v_e, v_j))
    tilt = _tilt_spec(model, env)
    xe, xh, xc = tilt[:3]
    nu = 2 * np.pi * np.asarray(env.frequency, dtype=float)
    nu_p = np.tile(nu, 3)
    w_live = np.stack([np.abs(nu_p[:, None] + s * xh[None, :]) > 1e-9 * nu.max()
                       for s in (1, -1)])
    carried_e = [rm, me[rho_carried]]
    carried_j = [rs, mj[rho_carried]]
    missing_e = [(s * eye[:, None, :] + rm[None]).reshape(-1, P) for s in (1, -1)]
    missing_j = [np.tile(rs, P)] * 2
    missing_e.append((eye[:, None, :] + me[None]).reshape(-1, P))
    missing_j.append(np.tile(mj, P))
    missing_e.append(np.asarray(v_e, dtype=np.int8).reshape(-1, P))
    missing_j.append(np.asarray(v_j, dtype=np.int64))
    for i, s in enumerate((1, -1)):
        e = (eye[:, None, :] + s * xe[None]).reshape(-1, P)
        missing_e.append(e[w_live[i].reshape(-1)])
        missing_j.append(np.tile(xc, P)[w_live[i].reshape(-1)])
    exps = np.concatenate(carried_e + missing_e)
    cols = np.concatenate(carried_j + missing_j)
    group, flip, first, keys = _groups(exps, cols, with_keys=True)
    carried_cuts = tuple(np.cumsum([0] + [len(c) for c in carried_j]).tolist())
    missing_cuts = tuple(np.cumsum([0] + [len(c) for c in missing_j]).tolist())
    lo, hi = carried_cuts[-1] + missing_cuts[2], carried_cuts[-1] + missing_cuts[3]  # Y_p rho_m
    U = _yrho_matrix(rho, group[lo:hi], flip[lo:hi], first.size, P)
    pa, pb, gamma = _random_pairs(U, model.layout.initial_variances[cols[first]], P,
                                  rho.shape[1])
    q_column = np.array([j for j, _, _ in randoms.values()], dtype=np.int64)
    return OutputSkeleton((rc, rm, ra, rs), rho, np.array(list(randoms), dtype=np.int64),
                          rho_carried, (np.asarray(vp, np.int64), np.asarray(vc, np.int64),
                                        np.asarray(vx, complex)),
                          np.asarray(sorted(v_columns), dtype=np.int64), tilt, w_live,
                          carried_cuts, missing_cuts, group, flip,
                          _group_monomials(exps, flip, first), cols[first], keys[first], U, (pa, pb, gamma, q_column))


def start_groups(skeleton: OutputSkeleton) -> EntryGroups:
    """The skeleton's groups of the start value's entries (its missing parts
    but Y_p rho_m: Y times the responses per sign, V, W per sign), for
    :func:`covins.vibration.start_value.start_value` to sum into."""
    nC, cuts = skeleton.carried_cuts[-1], skeleton.missing_cuts
    at = [slice(nC + cuts[i], nC + cuts[i + 1]) for i in (0, 1, 3, 4, 5)]
    return EntryGroups(tuple(skeleton.group[a] for a in at), tuple(skeleton.flip[a] for a in at),
                       skeleton.v_entries, skeleton.w_live, skeleton.monomial, skeleton.column,
                       skeleton.response, skeleton.tilt)


def _random_state_rows(randoms, P: int):
    """The random states' distinct (monomial, coefficient column) rows, in the
    order they first appear, and each state's coefficient on them: rho
    (N_m, n_q) complex, their exponents (N_m, P) and columns (N_m,)
    (``randoms``: :func:`covins.vibration.start_value._random_state_arrays`)."""
    nq = len(randoms)
    if not nq:
        return np.zeros((0, 0), complex), np.zeros((0, P), np.int8), np.zeros(0, np.int64)
    E = np.concatenate([e for _, e, _ in randoms.values()])
    J = np.concatenate([np.full(e.shape[0], j) for j, e, _ in randoms.values()])
    Q = np.concatenate([np.full(e.shape[0], q) for q, (_, e, _) in enumerate(randoms.values())])
    pc = np.concatenate([c for _, _, c in randoms.values()])
    keys, flip = _keys(E, J)
    keys = np.column_stack([keys, flip])                    # the monomial itself, not its pair
    group, first = _groups_of_keys(keys)
    by_first = np.argsort(first, kind="stable")             # in the order of first appearance
    renumber = np.empty_like(by_first)
    renumber[by_first] = np.arange(by_first.size)
    group, first = renumber[group], first[by_first]
    at = group * nq + Q
    rho = (np.bincount(at, pc.real, first.size * nq)
           + 1j * np.bincount(at, pc.imag, first.size * nq)).reshape(-1, nq)
    return rho, E[first], J[first]


def output_oscillations(model, terms, rest, v_columns=(), skeleton=None) -> OutputOscillations:
    """The structure of the output-time oscillations of a random-phase model
    with the core coupling (``terms``: :func:`covins.vibration.random_phase.random_phase_terms`;
    ``rest``: the start value's (exponents, columns, coefficients),
    :attr:`covins.vibration.start_value.StartEntries.rest`; ``v_columns``: the
    sensor columns (into s) on which V has entries): the start rest's entries
    looked up among the groups of :func:`output_skeleton` (``skeleton``, if
    at hand), new groups for those not there, and the groups renumbered so
    that the start rest's come first, then the other carried ones."""
    sk = output_skeleton(model, terms, v_columns) if skeleton is None else skeleton
    P, nc = sk.monomial.shape[1], model.n_core
    re, rcol, rx = rest[:3] if len(rest) else (np.zeros((0, P), np.int8),
                                                np.zeros(0, np.int64), np.zeros((0, nc), complex))
    # the rest's groups: those of the skeleton with its pair (+-m, column)
    # (known where the start value was summed into them), new ones else
    G0 = sk.monomial.shape[0]
    r_group = rest[3].copy() if len(rest) > 3 else np.full(rcol.size, -1)
    known = r_group >= 0
    if known.any() and not (np.array_equal(sk.monomial[r_group[known]], re[known])
                            and np.array_equal(sk.column[r_group[known]], rcol[known])):
        raise RuntimeError("the start rest was summed into other groups than the skeleton's")
    r_flip = np.zeros(rcol.size, dtype=bool)
    look = ~known
    r_group[look], r_flip[look] = _Table(None, None, keys=sk.keys).rows(re[look], rcol[look])
    new = r_group < 0
    gexp, cols = sk.monomial, sk.column
    if new.any():
        n_group, n_flip, n_first = _groups(re[new], rcol[new])
        r_group[new], r_flip[new] = G0 + n_group, n_flip
        gexp = np.concatenate([gexp, _group_monomials(re[new], n_flip, n_first)])
        cols = np.concatenate([cols, rcol[new][n_first]])
    G = gexp.shape[0]
    nC = sk.carried_cuts[-1]
    rank = np.full(G, 2, dtype=np.int8)            # the rest's groups, other carried, the others
    rank[sk.group[:nC]] = 1
    rank[r_group] = 0
    order = np.argsort(rank, kind="stable")
    renumber = np.empty_like(order)
    renumber[order] = np.arange(G)
    group, r_group = renumber[sk.group], renumber[r_group]
    gexp, cols = gexp[order], cols[order]                   # each group's monomial (canonical)
    Gr = int(np.sum(rank == 0))
    rest_sum = np.zeros((Gr, nc), dtype=complex)
    _group_sums(np.ascontiguousarray(rx, dtype=complex), r_group, r_flip, rest_sum)
    zero = ~np.any(gexp != 0, axis=1)
    nz = np.count_nonzero(gexp, axis=1)
    single_g = np.nonzero((nz == 1) & (np.abs(gexp).sum(axis=1) == 1))[0]
    single_p = np.argmax(np.abs(gexp[single_g]), axis=1)
    single_flip = gexp[single_g, single_p] < 0          # stored as -e_p: conjugate
    U = sk.yrho
    if G > G0:                                          # the new groups have no Y_p rho_m
        U = sparse.vstack([U, sparse.csr_matrix((G - G0, U.shape[1]), dtype=U.dtype)],
                          format="csr")
    U = U[order]
    nu_p = np.tile(2 * np.pi * np.asarray(model.vibration_random.frequency, dtype=float), 3)
    cuts = sk.missing_cuts
    return OutputOscillations(sk.response, sk.rho, sk.random_states, sk.rho_carried,
                              sk.v_entries, sk.v_columns, sk.tilt, sk.w_live, rest_sum,
                              sk.flip[:nC], sk.flip[nC:], group[:nC], group[nC:],
                              sk.carried_cuts, cuts, int(np.sum(rank < 2)),
                              tuple(np.argsort(group[nC + a:nC + b], kind="stable")
                                    for a, b in zip(cuts[:-1], cuts[1:])),
                              gexp, cols, zero, gexp @ nu_p,
                              (single_p, single_g, single_flip), sk.random_pairs, U)


def _yrho_matrix(rho, group, flip, G: int, P: int):
    """The entries Y_p rho_m (p-major, m over the random states' rows of
    rho) in their groups: U (G, 2 P n_q) sparse, U[g, a n_q + q] the
    coefficient of Y~_a R_q in group g (a = p, or P + p where the entry is
    conjugated)."""
    Nm, nq = rho.shape
    m_of = np.tile(np.arange(Nm), P)
    a_of = np.repeat(np.arange(P), Nm) + P * flip
    coef = np.where(flip[:, None], np.conj(rho[m_of]), rho[m_of])
    rows, cols = np.repeat(group, nq), (a_of[:, None] * nq + np.arange(nq)).ravel()
    live = coef.ravel() != 0                        # each row of rho has few random states
    return sparse.csr_matrix((coef.ravel()[live], (rows[live], cols[live])), shape=(G, 2 * P * nq))


def _random_pairs(U, weight, P: int, nq: int):
    """Gamma for :func:`random_state_terms` from the entries' matrix U
    (:func:`_yrho_matrix`) and the groups' weights: Gamma_aa'qq' =
    sum_g w_g u_g[a, q] conj(u_g[a', q']). Returns the nonzero operator
    pairs (a, a') and their blocks (B, n_q, n_q)."""
    gram = (U.T @ sparse.diags(weight) @ U.conj()).toarray()           # sum_g w u u^H
    gram = gram.reshape(2 * P, nq, 2 * P, nq).transpose(0, 2, 1, 3)
    pa, pb = np.nonzero(np.any(gram != 0, axis=(2, 3)))
    return pa, pb, gram[pa, pb]


def _form_loop(Z, Cg, Z2, weight, column, dP, per, per_ll, envelope):
    """Over the groups, sum_g w_g Re(Z_g Z_g^H - C_g C_g^H) into dP (lower
    triangle), per layout column the diagonal (per) and the (1, 0) element
    (per_ll); and into ``envelope`` a bound, whatever the tones' phases at
    the output, on what sum_g w_g (|Z_g|^2 - |C_g|^2 - |Z2_g|^2) adds to each
    core variance: with E = Z - C and E' = E - Z2 it is
    |E'|^2 + 2 Re(Z2 E'^*) + 2 Re(C E^*), at most |E'|^2 + 2 |Z2| |E'| + 2 |C| |E|
    (the cross terms turn with the phasors of the parts at the tones'
    frequencies). C is zero beyond its rows (the carried groups come first)."""
    G, nc = Z.shape
    Gc = Cg.shape[0]
    for g in range(G):
        w = weight[g]
        if w == 0.0:
            continue
        j = column[g]
        carried = g < Gc
        for i in range(nc):
            zr, zi = Z[g, i].real, Z[g, i].imag
            cr, ci = (Cg[g, i].real, Cg[g, i].imag) if carried else (0.0, 0.0)
            if carried:
                for k in range(i + 1):
                    dP[i, k] += w * ((zr * Z[g, k].real + zi * Z[g, k].imag)
                                     - (cr * Cg[g, k].real + ci * Cg[g, k].imag))
            else:
                for k in range(i + 1):
                    dP[i, k] += w * (zr * Z[g, k].real + zi * Z[g, k].imag)
            c2 = cr * cr + ci * ci
            per[j, i] += w * ((zr * zr + zi * zi) - c2)
            er, ei = zr - cr, zi - ci
            dr, di = er - Z2[g, i].real, ei - Z2[g, i].imag
            d2 = dr * dr + di * di
            v = d2
            z2 = Z2[g, i].real ** 2 + Z2[g, i].imag ** 2
            if z2 > 0.0:
                v += 2 * np.sqrt(z2 * d2)
            if c2 > 0.0:
                v += 2 * np.sqrt(c2 * (er * er + ei * ei))
            envelope[i] += w * v
        cl = (Cg[g, 1].real * Cg[g, 0].real + Cg[g, 1].imag * Cg[g, 0].imag) if carried else 0.0
        per_ll[j] += w * ((Z[g, 1].real * Z[g, 0].real + Z[g, 1].imag * Z[g, 0].imag) - cl)


def _form_numpy(Z, Cg, Z2, weight, column, dP, per, per_ll, envelope):
    Cg = np.concatenate([Cg, np.zeros((Z.shape[0] - Cg.shape[0], Z.shape[1]), dtype=complex)])
    w = weight[:, None]
    dP += np.tril((Z.T @ np.conj(w * Z) - Cg.T @ np.conj(w * Cg)).real)
    np.add.at(per, column, w * (np.abs(Z) ** 2 - np.abs(Cg) ** 2))
    np.add.at(per_ll, column, weight * (Z[:, 1] * np.conj(Z[:, 0])
                                        - Cg[:, 1] * np.conj(Cg[:, 0])).real)
    E = Z - Cg
    d = E - Z2
    envelope += weight @ (np.abs(d) ** 2 + 2 * np.abs(Z2) * np.abs(d) + 2 * np.abs(Cg) * np.abs(E))


_form = njit(cache=True, nogil=True)(_form_loop) if njit is not None else _form_numpy


def v_columns(model, drive) -> np.ndarray:
    """The sensor columns (into s) whose coupling reaches the tilt rows at
    the points of ``drive``: those V has entries on."""
    B = model.evaluate(drive).coupling
    return np.nonzero(np.any(B[:, _ATT] != 0, axis=(0, 1)))[0]


def output_terms(osc: OutputOscillations, model, flight, times, J, transient, p_x, R,
                 sigma2, phi0, points=None, spread=(), noisy=None, standing=None):
    """The output-time oscillations' covariance at a batch of O outputs.

    Parameters
    ----------
    osc : OutputOscillations
    model, flight
    times : ndarray (O,)
    J, transient : ndarray (O, n_c, M) complex
        The unit responses and their transients (J - y) there.
    p_x : ndarray (O, n_c, n)
        P_sx = E[X_0 x_o^T] per layout column (zero on the random states).
    R : ndarray (O, n_q, n_c)
        Each random state's response R_q = P_cz_q / Var z_q.
    sigma2 : ndarray (n,)
        The sensor states' (and initial errors') variances.
    phi0 : ndarray (O, n_c, n_c)
        The core transition Phi(t, 0) (the start rest's propagation).
    points : tuple, optional
        (drive, A, _tone_parts(...)) at ``times``, if at hand (:func:`_points`).
    spread : tuple, optional
        The alignment maps' spread, :attr:`covins.vibration.start_value.StartEntries.spread`:
        the start's -Y_p(0) (T_k - tbar) x_o on e_p meets Y_p(t) Phi(t, 0) T_k x_o,
        which adds M + M^T, M = -2 Re sum_p Y_p(t) Phi(t, 0) sum_i sigma_i^2 S_i
        Y_p(0)^H Phi(t, 0)^T (each column i its own share).
    noisy : tuple, optional
        The sensor states driven by noise, s_j(t) = d s_j(0) + n_j(t): their
        layout columns (k,), Var s_j(t) and d (O, k), and E[X_0 s_j(0)]
        (O, n_c, k). The carried terms are in s_j(0), the missing ones in
        s_j(t), so on their groups w (|Z|^2 - |C|^2) becomes
        Var s_j(t) |E|^2 + d sigma_j^2 2 Re(C E^*), and Y_p X_0 meets the
        carried single terms through E[X_0 s_j(0)], the missing ones through
        P_sx = E[X_0 s_j(t)]; what n_j adds, (Var s_j(t) - d^2 sigma_j^2) |E|^2
        and E against P_sx - d E[X_0 s_j(0)], is the noise's share.
    standing : dict, optional
        Kept between calls: the V and W group sums at the last point where they
        were formed, and its drive. At an output where the drive is the same
        (at rest) they are those sums turned by e^{j n.nu (t - t')}: f_p, X, A
        and the coupling are then the same but for the tones' phasors, and
        every entry of a group turns with the group's monomial.

    Returns
    -------
    dP : ndarray (O, n_c, n_c)
        Without the Y_p P_00 Y_p^H terms (:func:`tilt_terms`).
    per_column : ndarray (O, n, n_c)
        Each layout column's share of the core variances.
    per_column_latlon : ndarray (O, n)
        ... of cov(lat, lon).
    Y : ndarray (O, P, n_c, 3) complex
        Y_p on the tilt columns (for :func:`tilt_terms`).
    envelope : ndarray (O, n_c)
        A bound on what all but :func:`random_state_terms` add to each core
        variance, whatever the tones' phases at the output (parts of the
        terms turn at the tones' frequencies, so a record may fall where they
        nearly cancel).
    per_noise, per_noise_latlon : ndarray (O, n, n_c), (O, n)
        The noise's shares of the noise-driven columns.
    """
    env = model.vibration_random
    nc, O, n = model.n_core, times.size, sigma2.size
    drive, A, (f, nu, Y, V) = _points(model, flight, times) if points is None else points
    if np.any(np.delete(V, osc.v_columns, axis=3) != 0):
        raise RuntimeError("V reaches a column the output-time structure left out")
    Yt = np.ascontiguousarray(Y[..., _ATT])                            # (O, P, nc, 3)
    YtT = np.ascontiguousarray(np.swapaxes(Yt, 2, 3))                  # (O, P, 3, nc)
    _, xh, _, X = _tilt_monomials(model, drive, A, env, osc.tilt)
    a1, a2 = (np.ascontiguousarray(a[:, :, _VEL]) for a in (A, A @ A))
    rc, _, ra, _ = osc.response
    vp, vc, vx = osc.v_entries
    weight = np.where(osc.zero, 0.0, sigma2[osc.column])                 # phase-free apart
    # Var s_j(t), Cov(s_j(0), s_j(t)) and the initial value's part d^2 sigma^2 (all sigma^2
    # but for the noise-driven states)
    if noisy is None:
        noisy = (np.zeros(0, np.int64), np.zeros((O, 0)), np.zeros((O, 0)), np.zeros((O, nc, 0)))
    noisy_cols, var_s, decay_s, c0_s = noisy
    var_now = np.broadcast_to(sigma2, (O, n)).copy()
    cov_0t = var_now.copy()
    var_now[:, noisy_cols], cov_0t[:, noisy_cols] = var_s, decay_s * sigma2[noisy_cols]
    var_0 = np.where(sigma2 > 0, cov_0t**2 / np.where(sigma2 > 0, sigma2, 1.0), 0.0)
    ng = np.nonzero(np.isin(osc.column, noisy_cols) & ~osc.zero)[0]  # apart from the pass
    weight[ng] = 0.0
    per_noise, ll_noise = np.zeros((O, n, nc)), np.zeros((O, n))
    zg = np.nonzero(osc.zero)[0]
    sp, sg, sf = osc.single
    G = osc.column.size
    cut_c, cut_e = osc.carried_cuts, osc.missing_cuts
    C = np.zeros((cut_c[-1], nc), dtype=complex)
    live_p = [np.nonzero(live)[0] for live in osc.w_live]       # the live (tone, monomial) pairs
    live_r = [np.nonzero(live)[1] for live in osc.w_live]
    inv = [1.0 / (1j * (nu[lp] + s * xh[lr])) for lp, lr, s in zip(live_p, live_r, (1, -1))]
    at = [slice(cut_e[i], cut_e[i + 1]) for i in range(6)]
    group = [osc.missing_group[a] for a in at]
    flip = [osc.missing_flip[a] for a in at]
    order = osc.missing_order
    Gr, Gc = osc.rest.shape[0], osc.carried_groups

    def carried(Cg, groups):                  # C on those groups (zero beyond the carried)
        return np.where((groups < Gc)[:, None], Cg[np.minimum(groups, Gc - 1)], 0.0)

    def initial_part(o, col):
        """E[X_0 s_j(0)] and d on the columns ``col`` (P_sx and 1 but for the
        noise-driven states), (len(col), n_c) and (len(col),)."""
        px0, d = p_x[o][:, col].T.copy(), np.ones(col.size)
        if noisy_cols.size:
            slot = np.minimum(np.searchsorted(noisy_cols, col), noisy_cols.size - 1)
            hit = noisy_cols[slot] == col
            px0[hit], d[hit] = c0_s[o][:, slot[hit]].T, decay_s[o][slot[hit]]
        return px0, d
    dP, envelope = np.zeros((O, nc, nc)), np.zeros((O, nc))
    per, per_ll = np.zeros((O, n, nc)), np.zeros((O, n))
    for o in range(O):
        # carried: the responses, the random states' rho_m, the start rest
        rho = osc.rho @ R[o]                                            # (Nm, nc)
        C[cut_c[0]:cut_c[1]] = (J[o][:, rc] * ra).T
        C[cut_c[1]:cut_c[2]] = rho[osc.rho_carried]
        Cg = np.empty((Gc, nc), dtype=complex)
        np.matmul(osc.rest, phi0[o].T, out=Cg[:Gr])
        Cg[Gr:] = 0.0
        _group_sums(C, osc.carried_group, osc.carried_flip, Cg)
        # missing: the Y_p rho_m part (random_state_terms) apart, for the bound below
        Z2 = np.zeros((G, nc), dtype=complex)
        _y_sums(np.ascontiguousarray(rho[:, _ATT]), YtT[o], group[2], flip[2], order[2], Z2)
        Z = Z2.copy()
        Z[:Gc] += Cg
        # Y (its conjugate on -e_p) times the transients; V
        Ta = np.ascontiguousarray((transient[o][_ATT][:, rc] * ra).T)  # (Nr, 3)
        _y_sums(Ta, YtT[o], group[0], flip[0], order[0], Z)
        _y_sums(Ta, np.conj(YtT[o]), group[1], flip[1], order[1], Z)
        # V; W: f_p x X^(+-) / (j mu)^q, Neumann sum in A (where the drive stands
        # still, the sums of the last point they were formed at, turned)
        here = _drive_at(drive, o)
        if standing and all(np.array_equal(a, b) for a, b in zip(here, standing["drive"])):
            _turned_sums(standing["sums"], standing["groups"], standing["frequency"],
                         times[o] - standing["time"], Z)
        else:
            ZVW = np.zeros((G, nc), dtype=complex)
            _group_sums(V[o][vp, :, vc] * vx[:, None], group[3], flip[3], ZVW)
            Xo = X[o] * np.exp(1j * xh * times[o])[:, None]
            for i, Xs in enumerate((Xo, np.conj(Xo))):
                _w_sums(np.ascontiguousarray(f[o]), np.ascontiguousarray(Xs), live_p[i],
                        live_r[i], inv[i], a1[o], a2[o], group[4 + i], flip[4 + i],
                        order[4 + i], ZVW)
            Z += ZVW
            if standing is not None:
                at_vw = np.unique(np.concatenate([group[3]] + [group[i][order[i]]
                                                               for i in (4, 5)]))
                standing.update(drive=here, time=times[o], groups=at_vw,
                                sums=ZVW[at_vw], frequency=osc.frequency[at_vw])
        # sum over the other groups of 2 Re[Z P Z^H - C P C^H], and the bound
        # on all but the Y_p rho_m part at any phase
        low = np.zeros((nc, nc))
        _form(Z, Cg, Z2, weight, osc.column, low, per[o], per_ll[o], envelope[o])
        dP[o] = 2 * (low + np.tril(low, -1).T)
        per[o] *= 2
        per_ll[o] *= 2
        envelope[o] *= 2
        # the noise-driven columns' groups: Var s(t) |E|^2 + Cov(s(0), s(t)) 2 Re(C E^*)
        if ng.size:
            Cn = carried(Cg, ng)
            En = Z[ng] - Cn
            col = osc.column[ng]
            wE, wC, w0 = (w[o][col][:, None] for w in (var_now, cov_0t, var_0))
            cross = Cn.T @ np.conj(wC * En)
            dP[o] += 2 * (En.T @ np.conj(wE * En) + cross + cross.conj().T).real
            e2, ce = np.abs(En)**2, (Cn * np.conj(En)).real
            np.add.at(per[o], col, 2 * (w0 * e2 + 2 * wC * ce))
            np.add.at(per_noise[o], col, 2 * (wE - w0) * e2)
            e10 = (En[:, 1] * np.conj(En[:, 0])).real
            c10 = (Cn[:, 1] * np.conj(En[:, 0]) + En[:, 1] * np.conj(Cn[:, 0])).real
            np.add.at(per_ll[o], col, 2 * (w0[:, 0] * e10 + wC[:, 0] * c10))
            np.add.at(ll_noise[o], col, 2 * (wE - w0)[:, 0] * e10)
            envelope[o] += 2 * np.sum(wE * e2 + 2 * wC * np.abs(Cn) * np.abs(En), axis=0)
        # the phase-free groups: D_0 = 2 Re E_0 against X_0 and itself
        if zg.size:
            E0 = Z[zg] - carried(Cg, zg)
            D = 2 * E0.real                                             # (Gz, nc)
            col = osc.column[zg]
            px = p_x[o][:, col].T
            wz, w0 = var_now[o][col][:, None], var_0[o][col][:, None]   # Var s_j(t), d^2 sigma^2
            cross = D.T @ px
            dP[o] += cross + cross.T + D.T @ (wz * D)
            px0, d = initial_part(o, col)
            px0 *= d[:, None]                                           # the initial value's part
            np.add.at(per[o], col, 2 * D * px0 + w0 * D**2)
            np.add.at(per_noise[o], col, 2 * D * (px - px0) + (wz - w0) * D**2)
            np.add.at(per_ll[o], col, D[:, 1] * px0[:, 0] + D[:, 0] * px0[:, 1]
                      + w0[:, 0] * D[:, 1] * D[:, 0])
            np.add.at(ll_noise[o], col, D[:, 1] * (px - px0)[:, 0] + D[:, 0] * (px - px0)[:, 1]
                      + (wz - w0)[:, 0] * D[:, 1] * D[:, 0])
            E0 = np.abs(E0)                                             # |D| <= 2 |E_0|
            envelope[o] += np.sum(4 * E0 * np.abs(px) + 4 * wz * E0**2, axis=0)
        # Y_p X_0 against K_p = C_p + E_p on e_p: 2 Re(K v^T + v K^T), v = conj(Y_p) P_sx
        if sg.size:
            col = osc.column[sg]
            Ks = carried(Cg, sg)
            Ks = np.stack([Ks, Z[sg] - Ks])                                # (carried, missing)
            Ks = np.where(sf[None, :, None], np.conj(Ks), Ks)
            # v = conj(Y_p) P_sx; the carried part against E[X_0 s(0)] (noise-driven states)
            cY = np.conj(Y[o][sp])
            px0, d = initial_part(o, col)
            v = np.einsum("sik,ks->si", cY, p_x[o][:, col])
            v0 = np.einsum("sik,ks->si", cY, np.ascontiguousarray(px0.T))
            vn = v - d[:, None] * v0                                    # the noise's part
            cross = Ks[0].T @ v0 + Ks[1].T @ v
            dP[o] += 2 * (cross + cross.T).real
            np.add.at(per[o], col, 4 * (Ks[0] * v0 + Ks[1] * (v - vn)).real)
            np.add.at(per_noise[o], col, 4 * (Ks[1] * vn).real)
            vo = v - vn
            np.add.at(per_ll[o], col, 2 * (Ks[0][:, 1] * v0[:, 0] + Ks[0][:, 0] * v0[:, 1]
                                           + Ks[1][:, 1] * vo[:, 0] + Ks[1][:, 0] * vo[:, 1]).real)
            np.add.at(ll_noise[o], col, 2 * (Ks[1][:, 1] * vn[:, 0]
                                             + Ks[1][:, 0] * vn[:, 1]).real)
            envelope[o] += np.sum(4 * (np.abs(Ks[0]) * np.abs(v0) + np.abs(Ks[1]) * np.abs(v)),
                                  axis=0)
    # the maps' spread: Y_p(t) Phi T_k x_o against the start's -Phi Y_p(0) (T_k - tbar) x_o,
    # inner_i = sum_p Y_p H_i Y_p(0)^H with H_i = Phi[att] S_i[:, att], over the outputs at once
    if len(spread) and spread[0].size:
        cols, S, Y0 = spread
        P = Y0.shape[0]
        H = phi0[:, None, _ATT] @ S[None, :, :, _ATT]                         # (O, R, 3, 3)
        YH = Yt[:, None] @ H[:, :, None]                                     # (O, R, P, nc, 3)
        YH = YH.transpose(0, 1, 3, 2, 4).reshape(O, -1, nc, 3 * P)
        Y0H = np.conj(Y0[:, :, _ATT]).transpose(0, 2, 1).reshape(3 * P, nc)
        M = -2 * ((YH @ Y0H) @ np.swapaxes(phi0, 1, 2)[:, None]).real       # (O, R, nc, nc)
        M = M + np.swapaxes(M, 2, 3)
        dP += M.sum(axis=1)
        per[:, cols] += np.diagonal(M, axis1=2, axis2=3)
        per_ll[:, cols] += M[:, :, 1, 0]
        envelope += np.abs(np.diagonal(M, axis1=2, axis2=3)).sum(axis=1)
    return dP, per, per_ll, Yt, envelope, per_noise, ll_noise


def _drive_at(drive, o: int) -> tuple:
    """The drive's values at its point o, every field but the time (the
    constant ``f2_dc`` whole), so that a field the drive gains is compared too."""
    return tuple(getattr(drive, f.name) if f.name == "f2_dc" else getattr(drive, f.name)[o]
                 for f in dataclasses.fields(drive) if f.name != "time")


def _points(model, flight, times):
    """The drive, the core dynamics and the tones' parts (f, nu, Y, V,
    :func:`covins.vibration.start_value._tone_parts`) at ``times``."""
    drive = model.drive(flight.sample(times))
    A = core_dynamics(drive, model.earth, model.baro)
    return drive, A, _tone_parts(model, drive, A, model.vibration_random)


def _points_at(points, at):
    """:func:`_points` at a subset ``at`` (index or mask) of its points."""
    drive, A, (f, nu, Y, V) = points
    drive = dataclasses.replace(drive, **{fl.name: getattr(drive, fl.name)[at]
                                          for fl in dataclasses.fields(drive)
                                          if fl.name != "f2_dc"})
    return drive, A[at], (f[at], nu, Y[at], V[at])


def random_state_terms(osc: OutputOscillations, Yt: np.ndarray, R: np.ndarray, n: int,
                       pairs=None):
    """The part of :func:`output_terms` quadratic in the random states'
    responses, Y_p rho_m against itself (rho_m = sum_q p_q,m R_q on the tilt
    rows), in closed form over the groups: with the operators Y~_a (Y_p and its
    conjugate on the tilt columns) and Gamma_aa' = sum_g sigma^2 u_g,a u_g,a'^H,

        dP = 2 Re sum_(a, a') Y~_a M_aa' Y~_a'^H,   M_aa' = sum_qq' Gamma_aa'qq' R_q R_q'^T,

    a few small products per output (the terms that keep growing with the
    random states' responses). Returns dP (O, n_c, n_c) and each layout
    column's share of the core variances (O, n, n_c) and of cov(lat, lon) (O, n).
    ``pairs``: Gamma over other groups than all (:mod:`covins.vibration.outside_groups`)."""
    pa, pb, gamma, q_column = osc.random_pairs if pairs is None else pairs
    O, nc = Yt.shape[0], Yt.shape[2]
    dP, per, per_ll = np.zeros((O, nc, nc)), np.zeros((O, n, nc)), np.zeros((O, n))
    if not pa.size:
        return dP, per, per_ll
    Ya = np.concatenate([Yt, np.conj(Yt)], axis=1)                     # (O, 2P, nc, 3)
    u = Ya @ np.swapaxes(R[:, :, _ATT], 1, 2)[:, None]                 # (O, 2P, nc, nq): Y~_a R_q
    B = pa.size
    for j in np.unique(q_column):          # Gamma couples the random states of one column
        q = np.nonzero(q_column == j)[0]
        uj = u[..., q]
        # sum over (a, a') of (Y~_a R) Gamma_aa' (Y~_a' R)^H, as one product per output
        left = np.swapaxes(uj[:, pa], 0, 1).reshape(B, O * nc, q.size) @ gamma[:, q][:, :, q]
        left = left.reshape(B, O, nc, q.size).transpose(1, 2, 0, 3).reshape(O, nc, B * q.size)
        right = np.conj(uj[:, pb]).transpose(0, 1, 3, 2).reshape(O, B * q.size, nc)
        part = 2 * (left @ right).real
        part = 0.5 * (part + np.swapaxes(part, 1, 2))
        dP += part
        per[:, j] = np.diagonal(part, axis1=1, axis2=2)
        per_ll[:, j] = part[:, 1, 0]
    return dP, per, per_ll


def tilt_terms(Yt: np.ndarray, P00: np.ndarray) -> np.ndarray:
    """sum_p 2 Re(Y_p P_00 Y_p^H) for Y_p on the tilt columns (O, P, n_c, 3)
    and tilt covariances P00 (O, 3, 3) or (O, S, 3, 3): (O, [S,] n_c, n_c)."""
    O, P, nc, _ = Yt.shape
    many = P00.ndim == 4
    P00 = P00 if many else P00[:, None]
    left = (Yt.reshape(O, 1, P * nc, 3) @ P00).reshape(O, -1, P, nc, 3)      # Y_p P_00
    left = left.transpose(0, 1, 3, 2, 4).reshape(O, -1, nc, 3 * P)
    right = np.conj(Yt).transpose(0, 2, 1, 3).reshape(O, 1, nc, 3 * P)
    out = 2 * (left @ np.swapaxes(right, 2, 3)).real
    return out if many else out[:, 0]


def _generic_drive(model):
    """A drive at two points of no special attitude, rate or specific force,
    the second with the rates and forces reversed, where every coupling that
    can reach the tilt rows does (for :func:`v_columns`; the asymmetric
    scale factors act on one sign of the rate each)."""
    from covins.models.blocks import Drive
    from scipy.spatial.transform import Rotation

    one = np.ones(2)
    sign = np.array([[1.0], [-1.0]])
    return Drive(time=0 * one, lat=0.6 * one, alt=1000 * one, ground_speed=100 * one,
                 vel=np.array([[60.0, 80.0, -3.0]] * 2), f_n=sign * [0.7, -1.1, -9.6],
                 c_sn=np.repeat(Rotation.from_euler("zyx", [0.7, 0.2, -0.3]).as_matrix()[None],
                                2, axis=0),
                 f_s=sign * [0.9, -1.3, -9.5], w_s=sign * [1e-3, -2e-3, 3e-3])


def window_skeleton(model, terms) -> OutputSkeleton:
    """:func:`output_skeleton` on the sensor columns V reaches at a generic
    point (:func:`v_columns`): what :class:`OutputWindow` takes, and whose
    groups ``covins.covariance.propagate`` sums the start value into."""
    return output_skeleton(model, terms, v_columns(model, _generic_drive(model)))


class OutputWindow:
    """The propagator's side of the output-time oscillations: the state it
    keeps at each record while the terms matter, and their covariance and
    budget per batch of records (:func:`output_terms`, :func:`tilt_terms`).

    Parameters
    ----------
    model, flight, terms
        The random-phase model (with the core coupling), its flight and
        :func:`covins.vibration.random_phase.random_phase_terms`.
    entries : covins.vibration.start_value.StartEntries
        With the alignment maps' mean ``tbar`` (P_sx of the initial core errors).
    sources : tuple of Source
        The budget's sources (None without a budget).
    single : ndarray
        The sources carried by the per-source kernel, in its order.
    tol : float
        The relative change of a core variance below which terms are left out.
    rows : sequence of int
        The core variances judged against ``tol``.
    p_cs : ndarray (n_c, n_s)
        The recursion's initial P_cs (E[X_0 s(0)] of the noise-driven states).
    skeleton : OutputSkeleton, optional
        :func:`window_skeleton`, if at hand.
    """

    #: Records in a row below the tolerance that end a stage.
    RUN = 8
    #: Records formed at once in stage 1 and in stage 2 (the decision is per
    #: record either way): no more than a run, which may end the stage (on
    #: both vibration studies stage 2 ends after its first 8 records, so that
    #: a batch of 32 formed 24 the stage then left out).
    BATCH = (8, 8)

    def __init__(self, model, flight, terms, entries, sources, single, tol, rows, p_cs,
                 skeleton=None):
        self.model, self.flight, self.phase_terms = model, flight, terms
        self.osc = output_oscillations(model, terms, entries.rest, skeleton=(
            window_skeleton(model, terms) if skeleton is None else skeleton))
        nc, n = model.n_core, model.layout.size
        self.M = terms.n_columns
        self.phi0 = np.eye(nc)
        self.tbar, self.spread = entries.tbar, entries.spread
        self.sigma2 = model.layout.initial_variances
        self.randoms = self.osc.random_states
        self.plain = np.setdiff1d(np.arange(nc, n), self.randoms)
        self.decay = np.ones(n - nc)
        # the sensor states driven by noise: s_j(t) = d s_j(0) + n_j(t)
        self.noisy = np.array([j for j in self.plain if has_noise(model.layout.states[j])],
                              dtype=np.int64)
        self.c0 = p_cs[:, self.noisy - nc].copy()          # E[X_0(t) s(0)] of those states
        refuse_white_inputs(model, self.osc.v_columns, "random-phase")
        self.outside = outside_groups(self.osc, model, self.noisy)
        self.snaps: dict = {}
        self.standing: dict = {}               # output_terms' V and W sums where at rest
        self.standing_inside: dict = {}
        self.responses = None                  # (J at the chunk's start, ChunkResponses)
        self.stage, self.run, self.tol = 1, 0, tol
        self.rows = np.asarray(rows, dtype=np.int64)
        if self.rows.size and (self.rows.min() < 0 or self.rows.max() >= nc):
            raise ValueError(f"judge_rows must be core state indices in [0, {nc}), got {rows}")
        self.single = single
        # each layout column's budget source (-1: none), and the random states'
        self.owner = None
        if sources is not None:
            self.owner, self.noise_owner = np.full(n, -1), np.full(n, -1)
            for i, src in enumerate(sources):
                if src.kind == "initial":
                    self.owner[src.index] = i
                elif src.kind == "block":
                    self.owner[src.index:src.index + src.size] = i
                elif src.kind == "noise":
                    self.noise_owner[src.index] = i
            # a noise-driven state without an initial sigma: every share its noise's
            alone = (self.owner < 0) & (self.noise_owner >= 0)
            self.owner[alone] = self.noise_owner[alone]
            self.n_sources = len(sources)
            self.blocks = [i for i, src in enumerate(sources) if src.kind == "block"]
            self.onehot, self.onehot_noise = np.zeros((2, self.n_sources, n))  # columns -> sources
            for onehot, owner in ((self.onehot, self.owner), (self.onehot_noise, self.noise_owner)):
                has = owner >= 0
                onehot[owner[has], np.nonzero(has)[0]] = 1.0

    def batch_size(self) -> int:
        """The records to form next: ``BATCH``, or within a run below the
        tolerance only those that would end it (a record past the end of a
        stage would be formed with terms that stage no longer takes)."""
        return self.BATCH[self.stage - 1] if self.run == 0 else self.RUN - self.run

    def advance_to(self, ops, a: int, b: int):
        """Phi(t, 0) and the sensor states' decay d(t, 0) over the chunk's local
        steps a..b-1 (``ops``: their StepOperators)."""
        s = self.noisy - self.model.n_core
        for k in range(a, b):      # E[x+ s(0)] = a E[x s(0)] + b E[s s(0)], E[s s(0)] = d sigma^2
            self.c0 = ops.phi_a[k] @ self.c0 + ops.phi_b[k][:, s] * (self.decay[s]
                                                                      * self.sigma2[self.noisy])
            self.phi0 = ops.phi_a[k] @ self.phi0
            self.decay = self.decay * ops.phi_d[k]

    def snapshot(self, r: int, p_cc, p_cs, p_ss, src, block_state, compiled: bool):
        """The recursion's state after record r (and each source's core covariance)."""
        from covins.covariance._recursion import source_core_covariances

        own = None
        if src is not None and self.owner is not None:
            nc = p_cc.shape[0]
            own = np.zeros((self.n_sources, nc, nc))
            own[self.single] = source_core_covariances(src, compiled)
            for i, state in zip(self.blocks, block_state):
                own[i] = state[0]
        self.snaps[r] = (p_cc.copy(), p_cs.copy(), p_ss.copy(), self.phi0.copy(), own,
                         self.decay.copy(), self.c0.copy())

    def terms(self, times, batch, total):
        """The terms at the records ``batch`` (output ``times``; ``total`` (B, n_c)
        the core variances there without them): dP (B, n_c, n_c), each source's
        share of the core variances (B, S, n_c) and of cov(lat, lon) (B, S)
        (no sources without a budget).

        Record by record, in ``stage`` 1 every term: the inside groups one by
        one, the outside ones in closed form (:mod:`covins.vibration.outside_groups`)
        and, where the bound on what that leaves is not below ``tol`` of a judged
        core variance, every group one by one; once ``RUN`` records in a
        row would leave out less than ``tol`` of every judged core variance with only
        the terms that keep growing with the random states
        (:func:`random_state_terms`, :func:`tilt_terms`), by a bound valid at
        any phase of the tones (the rest turns at their frequencies, so a
        record may sample it where it nearly cancels), stage 2 takes only
        those, which do not turn; once they are below it for as many records,
        none (stage 3: done). The decision is per record in time order, so it does not
        depend on how the records fall into batches or chunks."""
        from covins.vibration.random_phase import responses_at_records

        nc, M, n = self.model.n_core, self.M, self.sigma2.size
        rows = np.array(list(batch))
        snaps = [self.snaps.pop(r) for r in batch]
        p_cc, p_cs, p_ss, phi0 = (np.array([s[i] for s in snaps]) for i in range(4))
        decay, c0 = np.array([s[5] for s in snaps]), np.array([s[6] for s in snaps])
        q = self.randoms - nc
        var = p_ss[:, q]
        R = np.swapaxes(p_cs[:, :, q], 1, 2) / np.where(var > 0, var, np.inf)[..., None]
        # the part that keeps growing with the random states, in closed form,
        # and Y_p P_00 Y_p^H (P_00: X_0's covariance, without the random states')
        points = _points(self.model, self.flight, times)
        Yt = np.ascontiguousarray(points[2][2][..., _ATT])
        kept, per_k, ll_k = random_state_terms(self.osc, Yt, R, n)
        tilt = tilt_terms(Yt, (p_cc - np.einsum("bqi,bq,bqk->bik", R, var, R))[:, _ATT, _ATT])
        kept = kept + tilt
        full, per_f, ll_f = kept, per_k, ll_k
        per_n, ll_n = np.zeros_like(per_k), np.zeros_like(ll_k)
        if self.stage == 1:                    # and every other term
            J0, chunk = self.responses
            y, transient = responses_at_records(J0, self.phase_terms, chunk, rows)
            J = y + transient
            J, tr = J[:, :, :M] + 1j * J[:, :, M:], transient[:, :, :M] + 1j * transient[:, :, M:]
            p_x = np.zeros((rows.size, nc, n))
            p_x[:, :, self.plain] = p_cs[:, :, self.plain - nc]
            p_x[:, :, :nc] = phi0 @ self.tbar[:, :nc] * self.sigma2[:nc]
            s = self.noisy - nc
            noisy = (self.noisy, p_ss[:, s], decay[:, s], c0)
            # the inside groups one by one, the outside ones in closed form and
            # by a bound (covins.vibration.outside_groups)
            out = self.outside
            og, og_per, og_ll = random_state_terms(self.osc, Yt, R, n, out.pairs)
            rx, rx_per, rx_ll, rx_bound = rest_cross_terms(out, phi0, Yt, R, n)
            rc, _, ra, _ = self.osc.response
            Ta = np.swapaxes(tr[:, _ATT][:, :, rc] * ra, 1, 2)                # (B, N_r, 3)
            bound = outside_bound(out, self.model, points, Ta, phi0)
            over = np.any(bound[:, self.rows] > self.tol * np.abs(total[:, self.rows]), axis=1)
            full, per_f, ll_f = np.zeros_like(kept), np.zeros_like(per_k), np.zeros_like(ll_k)
            envelope = np.zeros((rows.size, nc))
            for at, osc, standing in ((~over, out.inside, self.standing_inside),
                                      (over, self.osc, self.standing)):
                if not at.any():
                    continue
                # the inside groups one by one, the outside ones in closed form;
                # where the bound on what that leaves is not below the
                # tolerance, every group one by one
                part = output_terms(
                    osc, self.model, self.flight, times[at], J[at], tr[at], p_x[at], R[at],
                    self.sigma2, phi0[at], points if at.all() else _points_at(points, at),
                    self.spread,
                    tuple(x[at] if i else x for i, x in enumerate(noisy)), standing)
                full[at], per_f[at], ll_f[at], envelope[at] = part[0], part[1], part[2], part[4]
                per_n[at], ll_n[at] = part[5], part[6]
            inside = ~over
            full[inside] += og[inside] + rx[inside]
            per_f[inside] += og_per[inside] + rx_per[inside]
            ll_f[inside] += og_ll[inside] + rx_ll[inside]
            envelope[inside] += rx_bound[inside] + bound[inside]
            full = full + tilt
        take = np.zeros(rows.size, dtype=int)  # 1: every term, 2: the growing ones, 0: none
        for b in range(rows.size):
            take[b] = self.stage if self.stage < 3 else 0
            limit = self.tol * np.abs(total[b, self.rows])
            left = envelope[b] if self.stage == 1 else np.abs(np.diagonal(kept[b]))
            self.run = self.run + 1 if np.all(left[self.rows] <= limit) else 0
            if self.stage < 3 and self.run == self.RUN:
                self.stage, self.run = self.stage + 1, 0
        one, two = take == 1, take == 2
        dP = np.where(one[:, None, None], full, 0.0) + np.where(two[:, None, None], kept, 0.0)
        if self.owner is None or snaps[0][4] is None:
            return dP, np.zeros((rows.size, 0, nc)), np.zeros((rows.size, 0))
        per = np.where(one[:, None, None], per_f, 0.0) + np.where(two[:, None, None], per_k, 0.0)
        per_ll = np.where(one[:, None], ll_f, 0.0) + np.where(two[:, None], ll_k, 0.0)
        per_n, ll_n = per_n * one[:, None, None], ll_n * one[:, None]
        diag = (np.einsum("sn,bni->bsi", self.onehot, per)
                + np.einsum("sn,bni->bsi", self.onehot_noise, per_n))
        latlon = per_ll @ self.onehot.T + ll_n @ self.onehot_noise.T
        own = np.array([s[4] for s in snaps])                            # (B, S, nc, nc)
        for k, src in enumerate(self.owner[self.randoms]):               # their sources
            if src >= 0:
                own[:, src] -= np.einsum("bi,b,bk->bik", R[:, k], var[:, k], R[:, k])
        tilt = tilt_terms(Yt, own[:, :, _ATT, _ATT]) * (one | two)[:, None, None, None]
        diag += np.diagonal(tilt, axis1=2, axis2=3)
        latlon += tilt[:, :, 1, 0]
        return dP, diag, latlon
