"""Vibration in the covariance: the rectified anisoelastic drift, exactly.

With tones v_a(t) = sum_i A_ai cos(w_i t + alpha_ai) per sensor axis, the
g^2-sensitive (anisoelastic) gyro error D f_a f_b of the pair (a, b) gets
(docs/vibration.md; VIBRATION.md):

    f_a f_b = fbar_a fbar_b + (fbar_a v_b + v_a fbar_b) + v_a v_b,

whose constant part over whole periods is r_ab = sum_i A_ai A_bi cos(alpha_ai - alpha_bi) / 2
(equal harmonics only). With fixed phases the tones at i w0 and (i +/- j) w0
(hundreds of Hz) are integrated exactly over each step as well
(:mod:`covins.vibration.oscillatory`); against an exact closed form at rest
(tests/test_vibration_exact.py) they change the east position sigma by
2e-2 after one minute and 1e-3 after 15 minutes, the tilts by less than 2e-3.
With random phases they are uncorrelated with the rectified part and add
only in variance, in expectation over the phases
(:mod:`covins.vibration.random_phase`). The rectified drift
D r_ab, for the X gyro D_x r_yz, Y: D_y r_xz, Z: D_z r_xy:

- fixed phases: r_ab is a constant added to the products (statistics
  conditional on the phases);
- independent uniform phases: D r_ab is a product of independent zero-mean
  variables, uncorrelated with D, with variance sigma_D^2 E[r_ab^2],
  E[r_ab^2] = sum_i (A_ai A_bi)^2 / 8: exactly, for second-order statistics,
  a random-constant state;
- diffusing phases (each phase a Brownian motion, the difference with rate
  s2 rad^2/s): E[cos D(t) cos D(u)] = exp(-s2 |t - u| / 2) / 2, so D r_ab is a
  first-order Gauss-Markov state with the same variance and correlation time
  2 / s2.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from covins.errors import InputError
from covins.models.blocks import BLOCK_TYPES, Block
from covins.models.model import ErrorModel
from covins.models.states import ErrorState
from covins.vibration.environment import ToneEnvironment

__all__ = ["PAIRS", "rectified_products", "mean_products", "mean_square_products",
           "phase_difference_rate", "with_vibration", "drift_deg_per_hour"]

#: The anisoelastic pair of each gyro (sensor axes): X: (y, z), Y: (x, z), Z: (x, y).
PAIRS = ((1, 2), (0, 2), (0, 1))


def rectified_products(env: ToneEnvironment, phase=None) -> np.ndarray:
    """r_ab = sum_i A_ai A_bi cos(alpha_ai - alpha_bi) / 2 for the three pairs, m^2/s^4."""
    phase = env.phase if phase is None else np.asarray(phase, dtype=float)
    if phase is None:
        raise InputError("fixed phases need phases (phase_x, phase_y, phase_z in the "
                         "environment)", key="phases")
    A = env.amplitude
    return np.array([np.sum(A[a] * A[b] * np.cos(phase[a] - phase[b])) / 2 for a, b in PAIRS])


def mean_square_products(env: ToneEnvironment) -> np.ndarray:
    """E[r_ab^2] over random phases, m^4/s^8.

    Independent uniform phases: sum_i (A_ai A_bi)^2 / 8. With cross-axis
    coherence gamma and relative phase theta (the phase difference
    wrapped-normal: E[e^{j d}] = gamma e^{j theta}, E[e^{2 j d}] = gamma^4 e^{2 j theta}),
    with c_i = A_ai A_bi, independent harmonics:

        E[r^2] = 1/4 [ sum_i c_i^2 (1 + gamma^4 cos 2 theta) / 2
                       + (sum_i c_i)^2 gamma^2 cos^2 theta - sum_i c_i^2 gamma^2 cos^2 theta ].
    """
    A = env.amplitude
    out = []
    for k, (a, b) in enumerate(PAIRS):
        c = A[a] * A[b]
        g, th = env.coherence[k], env.relative_phase[k]
        m1 = g * math.cos(th)
        second = np.sum(c**2) * (1 + g**4 * math.cos(2 * th)) / 2
        cross = np.sum(c) ** 2 * m1**2 - np.sum(c**2) * m1**2
        out.append((second + cross) / 4)
    return np.array(out)


def mean_products(env: ToneEnvironment) -> np.ndarray:
    """E[r_ab] over random phases: sum_i A_ai A_bi gamma cos(theta) / 2 (zero for
    independent axes), m^2/s^4."""
    A = env.amplitude
    return np.array([np.sum(A[a] * A[b]) * env.coherence[k] * math.cos(env.relative_phase[k]) / 2
                     for k, (a, b) in enumerate(PAIRS)])


def phase_difference_rate(step: float, interval: float) -> float:
    """s2 for phases taking independent Gaussian steps of sigma ``step`` (rad)
    every ``interval`` seconds: each phase diffuses at step^2 / interval, their
    difference twice as fast."""
    if not (step > 0 and interval > 0):
        raise InputError("phase diffusion needs a positive step and interval", key="phases")
    return 2 * step**2 / interval


def refuse_coherent_diffusion(env: ToneEnvironment, phases: str) -> None:
    """Independently diffusing phases wipe out any cross-axis coherence over
    time, so a coherent environment with diffusing phases is not stationary:
    refused (whatever the relative phase; at 90 deg the mean drift is zero
    but the coherence still shapes E[r^2])."""
    if phases == "diffusing" and any(c > 0 for c in env.coherence):
        raise InputError("diffusing phases lose any cross-axis coherence; give coherent axes "
                         "with uniform or fixed phases", key="phases")


def with_vibration(model: ErrorModel, env: ToneEnvironment, phases: str = "uniform",
                   diffusion_rate: float | None = None, oscillatory: bool = True,
                   core: bool = True) -> ErrorModel:
    """The model with the rectified vibration drift of ``env`` (see module docstring).

    Parameters
    ----------
    phases : str
        ``"fixed"``, ``"uniform"`` or ``"diffusing"``.
    diffusion_rate : float
        s2, rad^2/s, for ``"diffusing"``.
    oscillatory : bool
        With random phases, also carry the oscillatory terms in expectation
        (:mod:`covins.vibration.random_phase`); False keeps the rectified
        drift alone (the seed's model).
    core : bool
        Also carry the vibration in the core's f^n x tilt coupling: with fixed
        phases every term (:func:`covins.vibration.oscillatory.fixed_phase_step`),
        with random phases (and ``oscillatory``) the sculling drift's mean and
        fluctuation (:mod:`covins.vibration.sculling`).
    """
    # a model that already has vibration gets this environment instead
    model = dataclasses.replace(
        model, blocks=tuple(b for b in model.blocks
                            if b.name not in ("vibration", "vibration_sculling")),
        vibration_dc=(0.0, 0.0, 0.0), vibration_tones=None, vibration_random=None,
        vibration_sculling=None)
    if env.axes != model.sensor_axes:
        raise InputError(f"the environment's axes ({env.axes}) differ from the model's sensor "
                         f"axes ({model.sensor_axes})", key="axes")
    if "gyro_g2" not in [b.name for b in model.blocks]:
        raise InputError("vibration enters through the anisoelastic gyro terms: the model "
                         "has no gyro_g2 block", key="vibration")
    g2 = {s.name: s for s in next(b for b in model.blocks if b.name == "gyro_g2").states}
    if phases == "fixed":
        if env.phase is None:
            rectified_products(env)          # raises the clear error
        return dataclasses.replace(model, vibration_dc=tuple(rectified_products(env)),
                                   vibration_tones=env, vibration_core=core)
    if phases not in ("uniform", "diffusing"):
        raise InputError(f"vibration phases must be fixed, uniform or diffusing (got {phases!r})",
                         key="phases")
    # with coherent axes r has a mean: D rbar is a multiple of D (added to the
    # products like a fixed rectified constant) and only the fluctuation D (r - rbar),
    # uncorrelated with D, becomes the vibration state
    rbar = mean_products(env)
    rms = np.sqrt(np.maximum(mean_square_products(env) - rbar**2, 0.0))
    refuse_coherent_diffusion(env, phases)
    kind, tau = "constant", 0.0
    if phases == "diffusing":
        if not (diffusion_rate and diffusion_rate > 0):
            raise InputError("diffusing phases need a positive diffusion rate", key="phases")
        kind, tau = "markov", 2.0 / diffusion_rate
    states = tuple(
        ErrorState(f"vibration.{axis}", "deg/hr", g2[f"gyro_g2.{axis}"].sigma0 * rms[k], kind,
                   time_constant=tau)
        for k, axis in enumerate("xyz"))
    block = Block(BLOCK_TYPES["vibration"], "vibration", "vibration", states)
    out = dataclasses.replace(model, blocks=model.blocks + (block,),
                              vibration_dc=tuple(float(x) for x in rbar),
                              vibration_random=env if oscillatory else None)
    if oscillatory and core:      # the sculling drift's fluctuation (covins.vibration.sculling)
        from covins.vibration.sculling import with_sculling

        out = with_sculling(out, env, phases, diffusion_rate)
    return out


def drift_deg_per_hour(model: ErrorModel) -> dict[str, float]:
    """Sigma of the rectified vibration drift per gyro, deg/hr.

    Random or diffusing phases: the vibration states' sigmas,
    sigma_D sqrt(E[r^2]); fixed phases: sigma_D |r| (the drift is D r);
    random vibration from a PSD alone: sigma_D |R_ab(0)|, its mean (zero for
    incoherent axes; the white fluctuation is reported by
    covins.vibration.random_vibration.random_walk_deg_per_root_hour).
    Empty without vibration.
    """
    to_dph = 180 / math.pi * 3600
    out = {}
    for b in model.blocks:
        if b.name == "vibration":
            for s in b.states:
                out[f"{s.name.split('.')[1]} gyro"] = s.sigma0 * to_dph
    if not out and (any(model.vibration_dc) or "random_vibration" in model.layout):
        for k, axis in enumerate("xyz"):
            sigma = model.layout.state(f"gyro_g2.{axis}").sigma0
            out[f"{axis} gyro"] = sigma * abs(model.vibration_dc[k]) * to_dph
    return out
