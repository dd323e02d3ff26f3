"""Random vibration from power spectral densities in the exact covariance.

Conventions. v(t) is zero-mean, stationary and Gaussian, with the correlations
R_ab(tau) = E[v_a(t + tau) v_b(t)], the two-sided (cross-)spectral densities
S_ab(f) = int R_ab(tau) e^{-j 2 pi f tau} dtau (S_ab(-f) = conj S_ab(f) = S_ba(f))
and the one-sided ones a file gives, G_ab(f) = 2 S_ab(f) for f > 0, so that

    R_ab(0) = int_0^inf Re G_ab(f) df,   G_ab = gamma_ab sqrt(G_aa G_bb) e^{j theta_ab}.

The anisoelastic gyro error D v_a v_b (X gyro: D_x v_y v_z; Y: D_y v_x v_z;
Z: D_z v_x v_y) splits into

- the mean D R_ab(0): a multiple of D, added to the anisoelastic products like
  the rectified constant of fixed phases (``ErrorModel.vibration_dc``); zero
  for incoherent axes;
- the fluctuation n(t) = D u(t), u = v_a v_b - R_ab(0). By Isserlis' theorem

      E[u(t + tau) u(t)] = R_aa(tau) R_bb(tau) + R_ab(tau) R_ba(tau),

  so u has the two-sided spectrum S_u(f) = int [S_aa(n) S_bb(f - n)
  + S_ab(n) S_ba(f - n)] dn, hundreds of Hz wide. To the navigation
  dynamics (Schuler: 84 min) it is a white noise of intensity (two-sided,
  E[u(t) u(s)] ~ q_u delta(t - s))

      q_u = S_u(0) = int_{-inf}^{inf} [S_aa S_bb + S_ab^2] df
          = 1/2 int_0^inf [G_aa G_bb + Re G_ab^2] df
          = 1/2 int_0^inf G_aa G_bb (1 + gamma^2 cos 2 theta) df

  (Parseval: int R_aa R_bb dtau = int S_aa(f) S_bb(-f) df; with
  R_ba(tau) = R_ab(-tau), int R_ab R_ba dtau = int S_ab(f)^2 df; the one-sided
  G = 2 S on f > 0 gives the factor 2 (1/2)^2 = 1/2). The one-sided zero-frequency
  density of u is 2 q_u. D is a random constant independent of v, so n = D u
  has E[n(t) n(s)] = sigma_D^2 q_u delta(t - s): white, uncorrelated with D
  (E[D^2 u] = sigma_D^2 E[u] = 0) and with every other source. It enters the
  attitude rows as -C_s^n e_i n_i: a white noise of intensity q = sigma_D^2 q_u
  (rad^2/s), carried as a ``white`` state (no memory, no variance of its own;
  :func:`covins.covariance.discretize.structured_step` integrates its noise
  exactly over each step). The three gyros' noises are uncorrelated (their D
  are independent and zero-mean). At rest, in a short time, the tilt about
  gyro i's axis grows as sigma_D^2 (q_u t + R_ab(0)^2 t^2).

Tones alongside the random part (independent of it) add, for the pair (a, b),
the cross products T_a r_b + T_b r_a: zero-mean, uncorrelated with D r and
with u (odd moments), whose time-averaged autocovariance integrates to

    q_tr = 1/4 sum_i [A_ai^2 G_bb(f_i) + A_bi^2 G_aa(f_i)
                      + 2 A_ai A_bi Re(E[e^{j (alpha_ai - alpha_bi)}] G_ab(f_i))]

(int cos(w tau) R(tau) dtau = G(f)/2): nil unless the random part has
density at the tone frequencies. It is added to q_u.

The g-sensitive terms (K v_a, and the static-g x vibration terms D fbar_a v_b
of the anisoelastic error) are linear in v: zero-mean Gaussian noises whose
zero-frequency density is G_aa(0) / 2 x sigma_K^2, nil for a band-limited PSD
(one whose table starts above 0 Hz or at zero density; others are refused).
They are uncorrelated with the product terms (third moments of a Gaussian
vanish) and leave only a bounded attitude jitter, of variance
sigma_K^2 int_0^inf G_aa(f) / (2 pi f)^2 df (:func:`linear_term_jitter`):
for the C-130A PSD (z axis) and 1 deg/hr/g, 6e-10 rad (the SIGN-III's
g-sensitivities: 1.3e-10 rad; its static-g x vibration terms sigma_D g: 4e-11
rad), nothing next to the rectified terms. Left out as well: the colour of
S_u below the PSD's bandwidth (the white equivalent is off by terms of
relative order tau_c / t, tau_c ~ 1 / bandwidth, and (omega_nav tau_c)^2),
and everything beyond second-order statistics (n = D u is not Gaussian).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from covins.errors import InputError
from covins.models.blocks import BLOCK_TYPES, Block
from covins.models.model import ErrorModel
from covins.models.states import ErrorState
from covins.vibration.environment import PsdEnvironment
from covins.vibration.rectification import PAIRS

__all__ = ["quadrature", "zero_lag_covariance", "product_intensity", "product_variance",
           "tone_cross_intensity", "pair_intensities", "linear_term_jitter",
           "with_random_vibration", "random_walk_deg_per_root_hour"]

_NODES = 12


def quadrature(env: PsdEnvironment, nodes: int = _NODES) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (Hz) and weights integrating over the environment's tables.

    On each interval [a, b] between consecutive breakpoints of all tables,
    Gauss-Legendre with ``nodes`` points in u after f = a + (b - a)(3 u^2 - 2 u^3):
    the substitution's zero slope at both ends makes sqrt(G_aa G_bb) (in R_ab,
    a square root of a density that vanishes at a table end) smooth in u, and
    products of two piecewise-linear densities (degree 2 in f, 8 in u) stay
    exact.
    """
    x, w = np.polynomial.legendre.leggauss(nodes)
    u, w = 0.5 * (x + 1), 0.5 * w
    edges = env.breakpoints()
    lo, width = edges[:-1, None], np.diff(edges)[:, None]
    return ((lo + width * (3 * u**2 - 2 * u**3)).ravel(),
            (width * 6 * u * (1 - u) * w).ravel())


def zero_lag_covariance(env: PsdEnvironment) -> np.ndarray:
    """R(0) = int_0^inf Re G(f) df, (3, 3), (m/s^2)^2."""
    f, w = quadrature(env)
    return np.einsum("abm,m->ab", env.spectral_matrix(f).real, w)


def product_intensity(env: PsdEnvironment, a: int, b: int) -> float:
    """q_u = 1/2 int_0^inf [G_aa G_bb + Re G_ab^2] df, (m/s^2)^4 s.

    The two-sided zero-frequency density of v_a v_b - R_ab(0) (module docstring).
    """
    f, w = quadrature(env)
    G = env.spectral_matrix(f)
    return float(0.5 * w @ (G[a, a].real * G[b, b].real + (G[a, b] ** 2).real))


def product_variance(env: PsdEnvironment, a: int, b: int) -> float:
    """Var(v_a v_b) = R_aa(0) R_bb(0) + R_ab(0)^2 (Isserlis), (m/s^2)^4."""
    R = zero_lag_covariance(env)
    return float(R[a, a] * R[b, b] + R[a, b] ** 2)


def tone_cross_intensity(env: PsdEnvironment, a: int, b: int, phases: str = "uniform") -> float:
    """q_tr of the tones x random cross products of the pair (a, b) (module docstring).

    ``phases``: ``"fixed"`` uses the tones' phases, ``"uniform"`` their
    cross-axis coherence (E[e^{j d}] = gamma e^{j theta}), ``"diffusing"`` none.
    """
    tones = env.tones
    if tones is None:
        return 0.0
    G = env.spectral_matrix(tones.frequency)
    A = tones.amplitude
    if phases == "fixed":
        mean_phase = np.exp(1j * (tones.phase[a] - tones.phase[b]))
    elif phases == "uniform":
        k = PAIRS.index((a, b))
        mean_phase = np.full(tones.frequency.size,
                             tones.coherence[k] * np.exp(1j * tones.relative_phase[k]))
    else:
        mean_phase = np.zeros(tones.frequency.size)
    q = (A[a] ** 2 * G[b, b].real + A[b] ** 2 * G[a, a].real
         + 2 * A[a] * A[b] * (mean_phase * G[a, b]).real)
    return float(np.sum(q) / 4)


def pair_intensities(env: PsdEnvironment, phases: str = "uniform") -> np.ndarray:
    """q_u + q_tr for the anisoelastic pairs of the X, Y, Z gyros, (m/s^2)^4 s."""
    return np.array([product_intensity(env, a, b) + tone_cross_intensity(env, a, b, phases)
                     for a, b in PAIRS])


def linear_term_jitter(env: PsdEnvironment) -> np.ndarray:
    """int_0^inf G_aa(f) / (2 pi f)^2 df per axis, (m/s)^2.

    Times sigma_K^2 (rad s/m)^2: the variance of the bounded attitude jitter
    int K v_a dt that a g-sensitive coefficient K leaves (module docstring).
    """
    f, w = quadrature(env)
    positive = f > 0
    return np.array([np.sum(w[positive] * env.auto(a, f[positive])
                            / (2 * math.pi * f[positive]) ** 2) for a in range(3)])


def with_random_vibration(model: ErrorModel, env: PsdEnvironment,
                          phases: str = "uniform") -> ErrorModel:
    """The model with the random part of ``env`` (module docstring).

    Adds R_ab(0) of the three anisoelastic pairs to ``model.vibration_dc``
    (the mean rectified drift D R_ab(0)) and a block ``random_vibration``
    (group ``vibration``) of three white states, the fluctuations D_i u_i with
    intensities sigma_Di^2 (q_u + q_tr), rad^2/s. The tones of ``env``, if
    any, are added separately (:func:`covins.vibration.with_vibration`, first):
    ``phases`` only says how they correlate with the random part.
    """
    if env.axes != model.sensor_axes:
        raise InputError(f"the environment's axes ({env.axes}) differ from the model's sensor "
                         f"axes ({model.sensor_axes})", key="axes")
    if "gyro_g2" not in [b.name for b in model.blocks]:
        raise InputError("vibration enters through the anisoelastic gyro terms: the model "
                         "has no gyro_g2 block", key="vibration")
    if "random_vibration" in model.layout:
        raise InputError("the model already has random vibration", key="vibration")
    at_zero = [env.auto(a, 0.0) for a in range(3)]
    if any(v > 0 for v in at_zero):
        axis = "xyz"[int(np.argmax(at_zero))]
        raise InputError(f"the PSD of axis {axis} has density at 0 Hz: the g-sensitive terms "
                         "would be white noises too, which are not carried; start the table "
                         "above 0 Hz or at zero density", where=f"[psd.{axis}]", key="density")
    R = zero_lag_covariance(env)
    mean = np.array([R[a, b] for a, b in PAIRS])
    q = pair_intensities(env, phases)
    g2 = model.layout
    states = tuple(
        ErrorState(f"random_vibration.{axis}", "deg/hr", 0.0, "white",
                   noise=g2.state(f"gyro_g2.{axis}").sigma0 ** 2 * q[k])
        for k, axis in enumerate("xyz"))
    block = Block(BLOCK_TYPES["random_vibration"], "random_vibration", "vibration", states)
    dc = np.asarray(model.vibration_dc, dtype=float) + mean
    return dataclasses.replace(model, blocks=model.blocks + (block,),
                               vibration_dc=tuple(float(x) for x in dc))


def random_walk_deg_per_root_hour(model: ErrorModel) -> dict[str, float]:
    """The random vibration drift per gyro as an angle random walk, deg/sqrt(hr).

    sqrt(q) of the ``random_vibration`` states (the tilt about the gyro's axis
    grows as q t); empty without random vibration.
    """
    if "random_vibration" not in model.layout:
        return {}
    to_deg = 180 / math.pi * math.sqrt(3600.0)      # rad/sqrt(s) -> deg/sqrt(hr)
    return {f"{axis} gyro": math.sqrt(model.layout.state(f"random_vibration.{axis}").noise)
            * to_deg for axis in "xyz"}
