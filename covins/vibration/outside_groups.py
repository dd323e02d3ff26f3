"""Random phases: the output-time oscillations outside the carried groups.

Of the 36,000 groups of :mod:`covins.vibration.output_oscillations` (for
the C-130A's nine tones) some 4,000 are the inside S: those that hold a
carried response or random state, the special ones (phase-free, single
monomials, noise-driven columns), those with both a missing term Y_p rho_m
and another one, and the start rest's largest (all but ``REST_LEFT`` of
its energy in each core component: it sits in a few groups). Outside, a
group's carried term is the start rest C_g = Phi(t, 0) c_g or none, and
its missing one E_Y, the closed-form part Y_p rho_m, or E_o, the rest (Y
times the transients, V, W). What the outside groups add to a core
variance i is

    2 sum_{g not in S} w_g (|E_Y|^2 + 2 Re(C E_Y^*) + |E_o|^2 + 2 Re(C E_o^*)),

w_g = sigma^2 of the group's column. The first two terms have closed forms
over the groups, linear in R_q on both sides (``pairs``: Gamma as in
:func:`covins.vibration.output_oscillations.random_state_terms`, and
``rest_gamma`` = sum_g w_g c_g conj(u_g,aq), so that
sum_g w_g C_g E_Y,g^H = Phi sum_aq rest_gamma[:, a, q] (Y~_a R_q)^H);
the inside groups are formed group by group as before, but over some
17,000 entries instead of 76,000. The rest is bounded (Cauchy-Schwarz over
the groups, then over the entries of a group, then the triangle inequality
over the parts):

    |rho_i| <= 2 (a_i + 2 sqrt(c_i a_i)),
    sqrt(a_i) = sum over the parts of sqrt(sum_e w_g n_g |x_e,i|^2) >= sqrt(sum_g w_g |E_o,g,i|^2),

c_i = sum_g w_g |C_g,i|^2 = (Phi H Phi^T)_ii over the groups with E_o, H =
sum_g w_g Re(c_g c_g^H) (a group with both E_Y and E_o is inside, so there
is no E_Y E_o^* outside; nor are the start rest's largest groups, so that
H keeps REST_LEFT of its energy), n_g a group's
entries of the part. The entries' sums need no entries: for Y times a
transient row T_r, sum_r kappa_pr |Y_p,i . T_r|^2 = Y_p,i M_p Y_p,i^H with
M_p = sum_r kappa_pr T_r T_r^H; W's entries, w_e = c iv [on the velocity
rows] + a1 c iv^2 + a2 c iv^3 with c = f_p x X_r, iv = 1 / (j mu_e) and
a1, a2 the velocity columns of A and A^2, are three parts, one per power
of iv. Per component k, |c_k|^2 <= |f_p,perp k|^2 |X_r,perp k|^2 (Cauchy-
Schwarz on the cross product; perp k: the two other components, and
|f_p,perp k|^2 = (A_p / 2)^2 (1 - C_s^n[k, a]^2) for the tone's axis a),
and |a . c|^2 <= (sum_k |a_k|) sum_k |a_k| |c_k|^2, so that the q-th part's
sum is (sum_k |a_ik|) sum_k |a_ik| S_qk (the first: S_q,i-3 on the velocity
rows), S_qk = sum_r |X_r,perp k|^2 sum_a (1 - C_s^n[k, a]^2) Q_rqa with
Q_rqa = sum_e kappa_e (A_p / 2)^2 |iv_e|^(2 q + 2) over the entries of tone
axis a. So an output
whose bound is below the tolerance takes the inside, the closed forms and
no more, in a few small products (:class:`covins.vibration.output_oscillations.OutputWindow`);
the bound holds whatever the tones' phases at the output.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from covins.vibration.start_value import _tilt_monomials

__all__ = ["OutsideGroups", "outside_groups", "rest_cross_terms", "outside_bound"]

_ATT, _VEL = slice(6, 9), slice(3, 6)

#: The share of the start rest's energy in each core component that the
#: outside groups keep (the rest are inside): the bound's rest against the
#: outside missing terms goes with its square root.
REST_LEFT = 3e-3


@dataclass(frozen=True)
class OutsideGroups:
    """The inside groups' structure and the outside groups' closed forms and
    bound weights (module docstring).

    Attributes
    ----------
    inside : OutputOscillations
        The structure restricted to the inside groups (renumbered; the Y and
        W parts keep their entries, only those inside in their orders).
    inside_groups : ndarray (G,) bool
        Which groups are inside.
    pairs : tuple
        ``random_pairs`` over the outside groups (:func:`covins.vibration.output_oscillations.random_state_terms`).
    rest_columns : ndarray (J,)
        The layout columns of the outside groups with a start rest.
    rest_gamma : ndarray (J, n_c, 2 P, n_q) complex
        sum_g w_g c_g conj(u_g,aq) per column.
    rest_gram : ndarray (n_c, n_c)
        H = sum_g w_g Re(c_g c_g^H).
    y_weights : ndarray (2, P, N_r)
        kappa = w_g n_g of the entries Y_p t_r and conj(Y_p) t_r.
    v_entries : tuple
        All the V entries (:attr:`OutputOscillations.v_entries`).
    v_weights : ndarray (N_v,)
        ... of the V entries.
    w_weights : ndarray (2, R, 3, 3)
        Q_rqa per sign of the W entries.
    """

    inside: object
    inside_groups: np.ndarray
    pairs: tuple
    rest_columns: np.ndarray
    rest_gamma: np.ndarray
    rest_gram: np.ndarray
    y_weights: np.ndarray
    v_entries: tuple
    v_weights: np.ndarray
    w_weights: np.ndarray


def _restricted(osc, keep: np.ndarray):
    """``osc`` on the groups ``keep`` (G,) bool, renumbered in order (the start
    rest's, then the other carried, come first still); the entries of the
    other groups are left out (the carried ones by the group -1). Its
    ``random_pairs`` and ``yrho`` stay those of all the groups
    (:func:`covins.vibration.output_oscillations.output_terms` uses neither)."""
    new = np.full(keep.size, -1, dtype=np.int64)
    new[keep] = np.arange(int(keep.sum()))
    cuts = osc.missing_cuts
    groups, flips, orders = [], [], []
    vp, vc, vx = osc.v_entries
    for i in range(len(cuts) - 1):
        g, f = osc.missing_group[cuts[i]:cuts[i + 1]], osc.missing_flip[cuts[i]:cuts[i + 1]]
        order = osc.missing_order[i]
        if i == 3:                          # V: its entries themselves (summed without an order)
            inside = keep[g]
            g, f = g[inside], f[inside]
            vp, vc, vx = vp[inside], vc[inside], vx[inside]
            order = np.argsort(new[g], kind="stable")
        else:                               # the others: only the order (entries are positional)
            order = order[keep[g[order]]]
        groups.append(new[g])
        flips.append(f)
        orders.append(order)
    sp, sg, sf = osc.single
    s_in = keep[sg]
    return dataclasses.replace(
        osc, v_entries=(vp, vc, vx), rest=osc.rest[keep[:osc.rest.shape[0]]],
        carried_group=new[osc.carried_group],
        missing_group=np.concatenate(groups), missing_flip=np.concatenate(flips),
        missing_cuts=tuple(np.cumsum([0] + [g.size for g in groups]).tolist()),
        carried_groups=int(keep[:osc.carried_groups].sum()), missing_order=tuple(orders),
        monomial=osc.monomial[keep], column=osc.column[keep], zero=osc.zero[keep],
        frequency=osc.frequency[keep], single=(sp[s_in], new[sg[s_in]], sf[s_in]))


def outside_groups(osc, model, noisy_columns) -> OutsideGroups:
    """Split ``osc`` (:func:`covins.vibration.output_oscillations.output_oscillations`)
    into the inside groups (carried responses and random states, phase-free,
    single monomials, the columns ``noisy_columns``, those with both Y_p rho_m
    and another missing entry, the start rest's largest) and the outside ones."""
    from covins.vibration.output_oscillations import _random_pairs

    G, P = osc.column.size, osc.monomial.shape[1]
    keep = np.zeros(G, dtype=bool)
    keep[osc.carried_group] = True
    keep[osc.single[1]] = True
    keep[osc.zero] = True
    keep[np.isin(osc.column, noisy_columns)] = True
    cuts = osc.missing_cuts
    part = [osc.missing_group[cuts[i]:cuts[i + 1]] for i in range(len(cuts) - 1)]
    has_y, has_o = np.zeros(G, dtype=bool), np.zeros(G, dtype=bool)
    has_y[part[2]] = True
    for i in (0, 1, 3, 4, 5):
        has_o[part[i]] = True
    # a group with both Y_p rho_m and other missing entries: inside (outside,
    # every group has one or the other, and their product needs no bound)
    keep |= has_y & has_o
    # the start rest's largest: its energy sum_g w_g |c_g,k|^2 in each core
    # component k sits in a few groups, which would make the bound's rest
    # against E_o loose; inside, by each group's largest share of a
    # component, until the others keep REST_LEFT of every component
    sigma2 = model.layout.initial_variances
    Gr = osc.rest.shape[0]
    energy = np.where((has_o & ~keep)[:Gr, None], sigma2[osc.column[:Gr], None], 0.0) * \
        np.abs(osc.rest) ** 2                                            # (G_r, n_c)
    share = energy / np.maximum(energy.sum(axis=0), np.finfo(float).tiny)
    order = np.argsort(share.max(axis=1))[::-1]           # by each group's largest share
    left = np.cumsum(share[order][::-1], axis=0)[::-1]   # what the groups from each on hold
    keep[order[:np.count_nonzero(np.any(left > REST_LEFT, axis=1))]] = True
    w = np.where(keep, 0.0, sigma2[osc.column])
    kappa = [w[g] * np.bincount(g, minlength=G)[g] for g in part]     # w_g n_g per entry
    # the closed forms: Y_p rho_m against itself and against the start rest
    U = osc.yrho
    pairs = _random_pairs(U, w, P, osc.rho.shape[1]) + (osc.random_pairs[3],)
    Gr, nc = osc.rest.shape
    rest_g = np.nonzero(w[:Gr] > 0)[0]
    columns = np.unique(osc.column[rest_g])
    nq = osc.rho.shape[1]
    gamma = np.zeros((columns.size, nc, 2 * P, nq), dtype=complex)
    for k, j in enumerate(columns):
        g = rest_g[osc.column[rest_g] == j]
        gamma[k] = (np.conj(U[g]).T @ (osc.rest[g] * w[g][:, None])).T.reshape(nc, 2 * P, nq)
    o_g = rest_g[has_o[rest_g]]                        # the rest against E_o: the bound's
    c = osc.rest[o_g]
    gram = ((c.T * w[o_g]) @ np.conj(c)).real
    # the bound's entry weights
    Nr = osc.response[0].size
    yw = np.stack([kappa[0].reshape(P, Nr), kappa[1].reshape(P, Nr)])
    env = model.vibration_random
    famp2 = (np.asarray(env.amplitude, dtype=float).reshape(-1) / 2) ** 2
    nu = np.tile(2 * np.pi * np.asarray(env.frequency, dtype=float), 3)
    xh = osc.tilt[1]
    K = nu.size // 3
    ww = np.zeros((2, xh.size, 3, 3))
    for i, s in enumerate((1, -1)):
        lp, lr = np.nonzero(osc.w_live[i])
        iv2 = 1.0 / (nu[lp] + s * xh[lr]) ** 2
        for q in range(3):
            ww[i, :, q] = np.bincount(lr * 3 + lp // K, kappa[4 + i] * famp2[lp] * iv2 ** (q + 1),
                                      3 * xh.size).reshape(-1, 3)
    return OutsideGroups(_restricted(osc, keep), keep, pairs, columns, gamma, gram, yw,
                         osc.v_entries, kappa[3], ww)


def rest_cross_terms(out: OutsideGroups, phi0, Yt, R, n: int):
    """The start rest against Y_p rho_m over the outside groups,
    2 Re(M + M^H) with M = Phi sum_aq rest_gamma[:, a, q] (Y~_a R_q)^H, at O
    outputs (phi0 (O, n_c, n_c), Yt (O, P, n_c, 3), R (O, n_q, n_c)): dP
    (O, n_c, n_c), each layout column's share (O, n, n_c) and of cov(lat,
    lon) (O, n), and a bound on its diagonal whatever the tones' phases
    (O, n_c): each operator Y~_a turns at one tone's frequency, so
    4 sum_a |M_a,ii|."""
    O, nc = phi0.shape[0], phi0.shape[1]
    dP, per, per_ll = np.zeros((O, nc, nc)), np.zeros((O, n, nc)), np.zeros((O, n))
    bound = np.zeros((O, nc))
    if not out.rest_columns.size:
        return dP, per, per_ll, bound
    Ya = np.concatenate([Yt, np.conj(Yt)], axis=1)                     # (O, 2P, nc, 3)
    YR = np.conj(R[:, None, :, _ATT] @ np.swapaxes(Ya, 2, 3))          # (O, 2P, nq, nc)
    _, _, A2, nq = out.rest_gamma.shape
    for k, j in enumerate(out.rest_columns):
        left = (phi0 @ out.rest_gamma[k].reshape(nc, -1)).reshape(O, nc, A2, nq)  # Phi Gamma
        Ma = np.swapaxes(left, 1, 2) @ YR                               # (O, 2P, nc, nc)
        M = Ma.sum(axis=1)
        part = 2 * (M + np.conj(np.swapaxes(M, 1, 2))).real
        dP += part
        per[:, j] = np.diagonal(part, axis1=1, axis2=2)
        per_ll[:, j] = part[:, 1, 0]
        bound += 4 * np.abs(np.diagonal(Ma, axis1=2, axis2=3)).sum(axis=1)
    return dP, per, per_ll, bound


def outside_bound(out: OutsideGroups, model, points, transient_tilt, phi0):
    """The bound on what the outside groups add beyond the closed forms, at O
    outputs (module docstring): ``points`` (:func:`covins.vibration.output_oscillations._points`),
    the transients' tilt rows times the responses' amplitudes (O, N_r, 3) and
    Phi(t, 0) (O, n_c, n_c). Returns (O, n_c)."""
    drive, A, (f, nu, Y, V) = points
    osc = out.inside
    Yt = Y[..., _ATT]                                                   # (O, P, nc, 3)
    T = transient_tilt
    O, Nr = T.shape[:2]
    TT = (T[:, :, :, None] * np.conj(T)[:, :, None, :]).reshape(O, Nr, 9)   # T_r T_r^H
    M, Mc = ((w @ TT).reshape(O, -1, 3, 3) for w in out.y_weights)
    parts = [np.einsum("opik,opkl,opil->oi", Yt, M, np.conj(Yt)).real,
             np.einsum("opik,opkl,opil->oi", np.conj(Yt), Mc, Yt).real]
    vp, vc, vx = out.v_entries
    if vp.size:
        v = np.swapaxes(V[:, vp, :, vc], 0, 1) * vx[None, :, None]      # (O, N_v, nc)
        parts.append(np.einsum("e,oei->oi", out.v_weights, np.abs(v) ** 2))
    X = _tilt_monomials(model, drive, A, model.vibration_random, osc.tilt)[3]
    x2 = np.abs(X) ** 2
    x_perp = np.sum(x2, axis=2, keepdims=True) - x2                     # (O, R, 3)
    f_perp = 1.0 - drive.c_sn ** 2                         # |f_p,k'|^2 + |f_p,k''|^2 per |f_p|^2
    a_abs = [np.abs(A[:, :, _VEL]), np.abs((A @ A)[:, :, _VEL])]       # (O, nc, 3)
    for ww in out.w_weights:
        S = (np.swapaxes(x_perp, 1, 2) @ ww.reshape(ww.shape[0], 9)).reshape(-1, 3, 3, 3)
        S = np.einsum("okqa,oka->oqk", S, f_perp)                       # (O, 3 q, 3 k)
        parts.append(np.zeros(A.shape[:2]))
        parts[-1][:, _VEL] = S[:, 0]
        for q in (1, 2):
            parts.append(a_abs[q - 1].sum(axis=2) * np.einsum("oik,ok->oi", a_abs[q - 1],
                                                               S[:, q]))
    root_a = sum(np.sqrt(np.maximum(p, 0.0)) for p in parts)
    a = root_a ** 2
    c = np.maximum(np.einsum("oil,lm,oim->oi", phi0, out.rest_gram, phi0), 0.0)
    return 2 * (a + 2 * np.sqrt(c * a))

