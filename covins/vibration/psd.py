"""Power spectral densities: equivalent tones and shaping filters.

- :func:`equivalent_tones`: the tone that carries a spectral peak's power,
  A = sqrt(2 P), P = int of the one-sided PSD over the peak's band (the seed's
  A = sqrt(2 x peak power); a tone A cos(w t + a) has mean square A^2 / 2).
- :func:`fit_shaping_filters`: second-order Gauss-Markov shaping filters
  (seed Eqs. 18-20), G_k(s) = (a_k s + b_k) / (s^2 + 2 zeta_k w_k s + w_k^2)
  driven by unit white noise, whose one-sided PSD in f (Hz) is
  2 (a^2 w^2 + b^2) / ((w_k^2 - w^2)^2 + (2 zeta_k w_k w)^2), w = 2 pi f.
  For fixed (w_k, zeta_k) on a grid the PSD is linear in (a_k^2, b_k^2) >= 0,
  so the fit is a nonnegative least-squares problem (cvxpy), in the relative
  (log-like) sense: the residual is weighted by 1 / PSD. The filters are
  returned as python-control state-space systems with the fit error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError

__all__ = ["check_psd", "equivalent_tones", "ShapingFit", "fit_shaping_filters",
           "filter_psd", "fit_environment"]


def check_psd(frequency, psd, coherence=None) -> None:
    """Refuse a negative PSD, non-increasing frequencies, a coherence outside [0, 1]."""
    f, s = np.asarray(frequency, dtype=float), np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != s.shape[-1:] or f.size < 2:
        raise InputError("a PSD needs matching frequency and density arrays of two or more "
                         "points", key="psd")
    if np.any(np.diff(f) <= 0) or f[0] < 0:
        raise InputError("PSD frequencies must be non-negative and increasing", key="frequency")
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise InputError("a power spectral density cannot be negative", key="psd")
    if coherence is not None:
        c = np.asarray(coherence, dtype=float)
        if np.any(c < 0) or np.any(c > 1):
            raise InputError("coherence must lie in [0, 1]", key="coherence")


def equivalent_tones(frequency, psd, peaks, half_width):
    """Tone amplitudes A = sqrt(2 P) of the peaks of a one-sided PSD.

    Parameters
    ----------
    frequency, psd : array_like (m,)
        Hz and units^2/Hz.
    peaks : array_like (p,)
        Peak centres, Hz.
    half_width : float
        Half the band over which each peak's power is integrated, Hz
        (trapezoidal rule on the tabulated PSD, interpolated at the band edges).
    """
    check_psd(frequency, psd)
    f, s = np.asarray(frequency, dtype=float), np.asarray(psd, dtype=float)
    out = []
    for c in np.atleast_1d(peaks):
        lo, hi = c - half_width, c + half_width
        if lo < f[0] or hi > f[-1]:
            raise InputError(f"the band {lo:g}-{hi:g} Hz of the peak at {c:g} Hz lies outside "
                             "the PSD table", key="peaks")
        inside = (f > lo) & (f < hi)
        ff = np.concatenate([[lo], f[inside], [hi]])
        ss = np.concatenate([[np.interp(lo, f, s)], s[inside], [np.interp(hi, f, s)]])
        out.append(math.sqrt(2 * np.trapezoid(ss, ff)))
    return np.array(out)


def filter_psd(frequency, a, b, wn, zeta) -> np.ndarray:
    """One-sided PSD (per Hz) of G(s) = (a s + b)/(s^2 + 2 zeta wn s + wn^2) on unit white noise."""
    w = 2 * np.pi * np.asarray(frequency, dtype=float)
    return 2 * (a * a * w * w + b * b) / ((wn * wn - w * w) ** 2 + (2 * zeta * wn * w) ** 2)


@dataclass(frozen=True)
class ShapingFit:
    """Shaping filters fitted to a PSD.

    Attributes
    ----------
    systems : list of control.StateSpace
        One per retained filter, unit white-noise input, the vibration output.
    params : ndarray (k, 4)
        (a, b, wn, zeta) per filter.
    rms_log_error : float
        RMS of log(fit / PSD) over the table (where the PSD is positive).
    bandwidth : float
        Highest frequency the fit is valid to, Hz (the table's end).
    """

    systems: list
    params: np.ndarray
    rms_log_error: float
    bandwidth: float

    def psd(self, frequency) -> np.ndarray:
        return sum(filter_psd(frequency, *p) for p in self.params)

    def check_tone(self, frequency: float) -> None:
        if frequency > self.bandwidth:
            raise InputError(f"a tone at {frequency:g} Hz lies above the fitted filters' "
                             f"bandwidth ({self.bandwidth:g} Hz)", key="frequency")


def fit_shaping_filters(frequency, psd, centres, zetas=(0.005, 0.01, 0.02, 0.05, 0.1, 0.3)
                        ) -> ShapingFit:
    """Nonnegative fit of second-order shaping filters to a PSD (see module docstring)."""
    import control
    import cvxpy as cp

    check_psd(frequency, psd)
    f, s = np.asarray(frequency, dtype=float), np.asarray(psd, dtype=float)
    grid = [(2 * np.pi * c, z) for c in np.atleast_1d(centres) for z in zetas]
    basis = []
    for wn, z in grid:
        basis.append(filter_psd(f, 1.0, 0.0, wn, z))      # a^2 term
        basis.append(filter_psd(f, 0.0, 1.0, wn, z))      # b^2 term
    M = np.array(basis).T                                  # (m, 2 k)
    weight = 1.0 / np.maximum(s, 1e-12 * s.max())
    x = cp.Variable(M.shape[1], nonneg=True)
    scale = np.abs(M * weight[:, None]).max(axis=0)
    scale[scale == 0] = 1.0
    problem = cp.Problem(cp.Minimize(cp.sum_squares(cp.multiply(weight, (M / scale) @ x) - 1.0)))
    problem.solve(solver=cp.CLARABEL)
    coef = np.maximum(x.value, 0.0) / scale
    params, systems = [], []
    for k, (wn, z) in enumerate(grid):
        a2, b2 = coef[2 * k], coef[2 * k + 1]
        share = np.max((a2 * M[:, 2 * k] + b2 * M[:, 2 * k + 1]) * weight)
        if share < 1e-6:          # contributes nowhere more than 1e-6 of the PSD
            continue
        a, b = math.sqrt(a2), math.sqrt(b2)
        params.append((a, b, wn, z))
        systems.append(control.ss([[0.0, 1.0], [-wn * wn, -2 * z * wn]], [[0.0], [1.0]],
                                  [[b, a]], [[0.0]]))
    params = np.array(params)
    fit = sum(filter_psd(f, *p) for p in params)
    positive = s > 0
    error = float(np.sqrt(np.mean(np.log(fit[positive] / s[positive]) ** 2)))
    return ShapingFit(systems, params, error, float(f[-1]))


def fit_environment(env, axis: int, centres, zetas=(0.005, 0.01, 0.02, 0.05, 0.1, 0.3)
                    ) -> ShapingFit:
    """Shaping filters for one sensor axis of a PSD environment.

    Fits the axis's table up to the environment's stated bandwidth
    (``[shaping] bandwidth``; the whole table without one), which the returned
    fit keeps as its ``bandwidth`` (so :meth:`ShapingFit.check_tone` refuses
    tones above it).

    Parameters
    ----------
    env : covins.vibration.environment.PsdEnvironment
    axis : int
        0, 1, 2 for the sensor axes x, y, z.
    centres : array_like
        Candidate filter centres, Hz.
    """
    f = np.asarray(env.frequency[axis], dtype=float)
    s = np.asarray(env.density[axis], dtype=float)
    if f.size == 0:
        raise InputError(f"axis {'xyz'[axis]} has no PSD table to fit", key="psd")
    top = env.bandwidth if env.bandwidth is not None else float(f[-1])
    keep = f <= top
    fit = fit_shaping_filters(f[keep], s[keep], centres, zetas)
    return ShapingFit(fit.systems, fit.params, fit.rms_log_error, float(top))
