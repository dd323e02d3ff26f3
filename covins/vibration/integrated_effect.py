"""The seed's integrated-effect vibration model, as an option, in the covariance.

The seed (its chapter II, "Experimental Integrated Effect Vibration Model",
Eqs. 27-34, and its Appendix E code) does not generate the vibration. It
integrates the g^2-sensitive gyro term over an injection interval T and adds
the result to the attitude states once per interval. For the east attitude
error X and two tones (Eq. 29),

    dX/dt = -C_ex D_x (A_1 cos(w_1 t + a_1) + A_2 cos(w_2 t + a_2))
                      (B_1 cos(w_1 t + b_1) + B_2 cos(w_2 t + b_2)),     (29)

and over a T that is a whole number of fundamental periods every product of
different harmonics and every 2 w t term integrates to zero, leaving

    X(T) = (-C_ex D_x T / 2) sum_i A_i B_i (cos a_i cos b_i + sin a_i sin b_i)   (32)
         = -C_ex D_x T sum_i A_i B_i cos(a_i - b_i)      (34, as printed)

Eq. 32 is right; Eq. 33 expands cos a cos b and sin a sin b by the product-to-sum
identities without their factor 1/2, so the printed Eq. 34 is twice the
integral. The code (Appendix E, ``V1 = V1 + (... * COS(PHI(I)-THETA(I)) ...)/2``
then ``XS(7) = XS(7) + V1*DT``) has the 1/2: per interval it adds

    dX = -C_ex D_x T k sum_i A_yi A_zi cos(phi_i - theta_i) + (Y, Z gyro terms),

k = 1/2 (``seed_factor=True``, the code, which is the exact time average
r_ab = sum_i A_ai A_bi cos(alpha_ai - alpha_bi) / 2 of
:mod:`covins.vibration.rectification`) or k = 1 (``seed_factor=False``,
Eq. 34 as printed).

What the injection is. Given a run's draws (the anisoelastic coefficients
D, random constants, and the phases) the increment is deterministic, the same
every interval: not a noise but a drift D k sum A B cos(dphase), applied
in steps of T. It is random only through D and the phases, so its
second-order statistics are those of a random-constant drift: zero mean,
uncorrelated with D, variance sigma_D^2 k^2 E[(sum_i c_i cos d_i)^2]
(= sigma_D^2 k^2 sum_i c_i^2 / 2 for independent uniform phases). The code
also steps every phase by a Gaussian of sigma ``PHASE`` once per call, i.e.
once per injection; the phase difference of a pair then gains variance
2 step^2 per interval and E[cos d_k cos d_m] = exp(-|k - m| step^2) / 2: the
drift is a first-order Markov sequence with correlation exp(-step^2) per
interval, which a Markov state of time constant T / step^2 matches at every
lag kT (for small steps also in white-noise intensity; the held sequence's is
(step^2 / 2) coth(step^2 / 2) times the Markov state's: 1 + 8e-9 at 1 deg, 1.08
at 1 rad). Both are carried here as the ``vibration`` states of the model, the
equivalent drift of the injections, through the existing propagator.

What is left out, and why it is small: (1) the seed injects into the attitude
only, at the end of each interval, holding the transition matrix constant over
it; against the same drift applied through the dynamics this lags by T/2,
which for t much shorter than the Schuler period changes a position sigma by
the factor (1 - 1/N)(1 - 1/(2N)), N = t / T (3e-3 at T = 2 s and 15 min);
(2) the oscillatory terms (static g x vibration, products of different
harmonics) that the interval integral drops; tests/test_vibration_exact.py
bounds them by 2e-3 of the east position sigma after 15 minutes.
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
from covins.vibration.rectification import (mean_products, mean_square_products,
                                           rectified_products, refuse_coherent_diffusion)

__all__ = ["SEED_TABLE_11", "interval_effect", "injection_correlation",
           "equivalent_time_constant", "injection_lag_factor", "with_integrated_effect",
           "seed_method_comparison"]

#: The seed's Table 11: 15-minute RSS position error at rest, ft (20 runs each).
SEED_TABLE_11 = {
    "seed: sinusoidal series (published, 20 runs)": 0.0996,
    "seed: integrated effect (published, 20 runs)": 0.0350,
    "seed: Fontana 1972 scaled (published)": 0.2286,
}


def _factor(seed_factor: bool) -> float:
    """k of the module docstring: 1/2 (the code) or 1 (Eq. 34 as printed)."""
    return 0.5 if seed_factor else 1.0


def interval_effect(env: ToneEnvironment, interval: float, phase=None,
                    seed_factor: bool = True) -> np.ndarray:
    """The integrated effect per unit anisoelastic coefficient over one interval.

    Eq. 34 with the factor k: for the pairs (y, z), (x, z), (x, y) of the
    X, Y and Z gyros,

        I_ab(T) = k T sum_i A_ai A_bi cos(alpha_ai - alpha_bi),

    k = 1/2 with ``seed_factor`` (the seed's code; the exact time average) and
    1 without (Eq. 34 as printed). The gyro error integrated over the interval
    is D I_ab; the tilt rows receive -C_s^n times it. Exact for a T that is a
    whole number of periods of the fundamental; otherwise the mean part of the
    integral.

    Parameters
    ----------
    env : ToneEnvironment
        Amplitudes A_ai, m/s^2.
    interval : float
        T, s, positive.
    phase : ndarray (3, m), optional
        Phases alpha_ai, rad (default: the environment's).
    seed_factor : bool

    Returns
    -------
    ndarray (3,)
        I_ab, m^2 s / s^4 (= (m/s^2)^2 s).
    """
    if not interval > 0:
        raise InputError(f"the injection interval must be positive (got {interval!r} s)",
                         key="injection_interval")
    return 2 * _factor(seed_factor) * interval * rectified_products(env, phase)


def injection_correlation(phase_step: float) -> float:
    """Correlation of the drift from one interval to the next, exp(-step^2).

    Each phase takes a Gaussian step of sigma ``phase_step`` (rad) once per
    injection, so a pair's phase difference gains variance 2 step^2 and
    E[cos d_k cos d_(k+1)] / E[cos^2 d_k] = exp(-step^2).
    """
    return math.exp(-phase_step**2)


def equivalent_time_constant(interval: float, phase_step: float) -> float:
    """T / step^2, s: the Markov state with the drift's correlation at every lag kT
    (infinite for ``phase_step`` 0: a random constant)."""
    if not interval > 0:
        raise InputError(f"the injection interval must be positive (got {interval!r} s)",
                         key="injection_interval")
    if phase_step < 0:
        raise InputError("the phase step must be >= 0", key="phase_step")
    return math.inf if phase_step == 0 else interval / phase_step**2


def injection_lag_factor(duration: float, interval: float) -> float:
    """(1 - 1/N)(1 - 1/(2N)), N = duration / interval: the seed's attitude-only
    injection against the same constant drift through the dynamics, for a
    position sigma at ``duration`` much shorter than the Schuler period.

    A tilt increment e at time s gives the position error g e (t - s)^2 / 2
    (t << 84 min); the seed adds T u at the end of each interval, kT, so the
    position is g u T sum_{k=1}^{N} (t - kT)^2 / 2 = g u T^3 (N - 1) N (2N - 1) / 12
    against g u t^3 / 6 for the drift u applied continuously.
    """
    n = duration / interval
    if not (interval > 0 and n >= 1):
        raise InputError(f"need 0 < interval <= duration (got {interval!r} s, {duration!r} s)",
                         key="injection_interval")
    return (1 - 1 / n) * (1 - 1 / (2 * n))


def with_integrated_effect(model: ErrorModel, env: ToneEnvironment, interval: float,
                           phases: str = "uniform", phase_step: float = 0.0,
                           seed_factor: bool = True) -> ErrorModel:
    """The model with the seed's integrated-effect injections as their equivalent drift.

    The increment D I_ab(T) of :func:`interval_effect`, added every T, is the
    drift u = D I_ab(T) / T = 2 k D r_ab held over each interval (module
    docstring). It enters as the ``vibration`` states (gyro group: the tilt
    rows receive -C_s^n u), or, with fixed phases, as the constant
    2 k r_ab added to the anisoelastic products. The oscillatory terms are
    dropped, as the seed's interval integral drops them.

    Parameters
    ----------
    model : ErrorModel
        With its ``gyro_g2`` block (the drift follows its sigmas).
    env : ToneEnvironment
    interval : float
        The injection interval T, s (the seed: its 2 s sampling period).
    phases : str
        ``"fixed"`` (the environment's phases), ``"uniform"`` (independent
        random phases, constant over the run: a random-constant drift, sigma
        sigma_D 2 k sqrt(E[r^2])) or ``"diffusing"`` (the seed's code: every
        phase steps by a Gaussian of sigma ``phase_step`` once per injection:
        a Markov drift of the same sigma, time constant T / step^2).
    phase_step : float
        rad, for ``"diffusing"``.
    seed_factor : bool
        k = 1/2 (True, the seed's code) or 1 (False, Eq. 34 as printed).

    Returns
    -------
    ErrorModel
    """
    if env.axes != model.sensor_axes:
        raise InputError(f"the environment's axes ({env.axes}) differ from the model's sensor "
                         f"axes ({model.sensor_axes})", key="axes")
    names = [b.name for b in model.blocks]
    if "gyro_g2" not in names:
        raise InputError("the integrated effect enters through the anisoelastic gyro terms: "
                         "the model has no gyro_g2 block", key="vibration")
    if "vibration" in names or any(model.vibration_dc):
        raise InputError("the model already carries vibration", key="vibration")
    if not interval > 0:
        raise InputError(f"the injection interval must be positive (got {interval!r} s)",
                         key="injection_interval")
    scale = 2 * _factor(seed_factor)          # relative to the exact rectified drift
    if phases == "fixed":
        if env.phase is None:
            raise InputError("fixed phases need phases (phase_x, phase_y, phase_z in the "
                             "environment)", key="phases")
        return dataclasses.replace(
            model, vibration_dc=tuple(float(x) for x in scale * rectified_products(env)))
    if phases not in ("uniform", "diffusing"):
        raise InputError(f"vibration phases must be fixed, uniform or diffusing (got {phases!r})",
                         key="phases")
    refuse_coherent_diffusion(env, phases)
    rbar = mean_products(env)
    rms = np.sqrt(np.maximum(mean_square_products(env) - rbar**2, 0.0))
    kind, tau = "constant", 0.0
    if phases == "diffusing":
        if not phase_step > 0:
            raise InputError("diffusing phases need a positive phase step", key="phase_step")
        kind, tau = "markov", equivalent_time_constant(interval, phase_step)
    g2 = {s.name: s for s in next(b for b in model.blocks if b.name == "gyro_g2").states}
    states = tuple(
        ErrorState(f"vibration.{axis}", "deg/hr", g2[f"gyro_g2.{axis}"].sigma0 * scale * rms[k],
                   kind, time_constant=tau)
        for k, axis in enumerate("xyz"))
    block = Block(BLOCK_TYPES["vibration"], "vibration", "vibration", states)
    return dataclasses.replace(model, blocks=model.blocks + (block,),
                               vibration_dc=tuple(float(x) for x in scale * rbar))


def _radial_ft(overrides: list[str], model=None, at: float | None = None) -> float:
    """RSS horizontal position sigma of ``vibration-15min`` at its end (or ``at``), ft;
    ``model`` replaces the study's."""
    from covins.covariance.outputs import output_sigma
    from covins.covariance.propagate import propagate
    from covins.study import load_study
    from covins.units import from_si

    study = load_study("vibration-15min", overrides)
    times = study.times[-1:] if at is None else np.array([at])
    result = propagate(study.model if model is None else model, study.flight, times,
                       max_step=study.max_step, max_angle=study.max_angle, budget=False)
    return float(from_si(output_sigma(result, "radial_ft"), "ft")[-1])


def _coherent_radial_ft(env: ToneEnvironment, at: float) -> float:
    """Exact, every pair of axes fully coherent and in phase: the geometry of a single
    sinusoid along one direction (Fontana's), whose rectified drift is D sum_i A B / 2."""
    from covins.study import load_study
    from covins.vibration.rectification import with_vibration

    bare = load_study("vibration-15min", ['vibration.model="none"']).model
    coherent = dataclasses.replace(env, phase=None, coherence=(1.0, 1.0, 1.0),
                                   relative_phase=(0.0, 0.0, 0.0))
    return _radial_ft([], with_vibration(bare, coherent, "uniform"), at)


def seed_method_comparison(environment: str | None = None, injection_interval: str = "2 s",
                           phase_step: str = "1 deg") -> dict[str, float]:
    """The seed's 15-minute question, every method side by side (covariance only).

    The built-in study ``vibration-15min`` (at rest at 35 N, the g^2 gyro
    terms the only source, no alignment), RSS horizontal position sigma at
    15 minutes, ft, for: the exact covariance with uniform, fixed (only when
    the environment has phases) and diffusing phases (1 deg every 0.02 s, the
    seed's sinusoidal-series rate); the integrated effect at
    ``injection_interval`` with the code's factor 1/2 and with Eq. 34 as
    printed, each with constant random phases and with the code's phase step
    per injection; the exact result with every pair of axes coherent and in
    phase (a single sinusoid along one direction, Fontana's geometry) at 10
    and 15 minutes; and the seed's Table 11, labelled as published.

    Parameters
    ----------
    environment : str, optional
        A vibration environment name or file (default the study's ``c130a``).
    injection_interval, phase_step : str
        Quantities with units.

    Returns
    -------
    dict
        Method name -> ft.
    """
    base = [] if environment is None else [f'vibration.model="{environment}"']
    ie = base + ["vibration.method=\"integrated-effect\"",
                 f'vibration.injection_interval="{injection_interval}"']
    walk = ["vibration.phases=\"diffusing\"", f'vibration.phase_step="{phase_step}"']
    out = {"exact, uniform phases": _radial_ft(base)}
    from covins.vibration.environment import load_environment

    env = load_environment(environment or "c130a")
    if env.phase is not None:
        out["exact, fixed phases (the environment's)"] = _radial_ft(
            base + ["vibration.phases=\"fixed\""])
    out["exact, diffusing phases (1 deg every 0.02 s)"] = _radial_ft(
        base + walk[:1] + ['vibration.phase_step="1 deg"', 'vibration.phase_interval="0.02 s"'])
    for factor, label in ((True, "seed code, factor 1/2"), (False, "Eq. 34 as printed, no 1/2")):
        key = ["vibration.seed_factor=" + ("true" if factor else "false")]
        out[f"integrated effect ({label}), T = {injection_interval}, constant phases"] = \
            _radial_ft(ie + key)
        out[f"integrated effect ({label}), T = {injection_interval}, phase step "
            f"{phase_step} per injection"] = _radial_ft(ie + key + walk)
    for minutes in (10, 15):
        out[f"exact, coherent in-phase axes (Fontana's single sinusoid), {minutes} min"] = \
            _coherent_radial_ft(env, 60.0 * minutes)
    out.update(SEED_TABLE_11)
    return out

