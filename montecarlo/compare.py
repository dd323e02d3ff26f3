"""Monte Carlo statistics against the covariance: the cross-check.

For every output at every output time: the sample mean with its Student-t
interval, the sample standard deviation (the RMS for the radial error, which
is not zero-mean) with its chi-square interval (or the kurtosis-corrected
one), and, at the final time, the ratio of the sample sigma to the
covariance sigma with its bounds: the check passes when the covariance sigma
lies inside the interval and zero inside the mean's interval.
"""

from __future__ import annotations

import numpy as np

from covins.montecarlo.statistics import Moments, mean_interval, sigma_interval

__all__ = ["merge", "cross_check"]


def merge(batches) -> Moments:
    """Moments of all batches, merged in batch order."""
    total = Moments(0, None, None, None)
    for b in batches:
        total = total.merge(b.moments)
    return total


def cross_check(moments: Moments, names, kinds, cov_sigma: np.ndarray, level: float = 0.95,
                kurtosis_corrected: bool = False) -> dict:
    """Per output (final time): MC mean/std, intervals, ratio to covariance, pass."""
    n = moments.count
    mean, std = moments.mean, moments.std
    rms = np.sqrt((moments.m2 + n * mean**2) / n)
    kurt = moments.kurtosis if kurtosis_corrected else None
    out = {}
    for o, name in enumerate(names):
        radial = kinds[o] == "radial"
        s = rms[-1, o] if radial else std[-1, o]
        k = None if kurt is None else kurt[-1, o]
        lo, hi = sigma_interval(s, n, level, k)
        m_lo, m_hi = mean_interval(mean[-1, o], std[-1, o], n, level)
        c = float(cov_sigma[-1, o])
        sigma_ok = bool(lo <= c <= hi)
        mean_ok = True if radial else bool(m_lo <= 0.0 <= m_hi)
        out[name] = {
            "mean": float(mean[-1, o]), "mean_ci": [float(m_lo), float(m_hi)],
            "std": float(s), "std_ci": [float(lo), float(hi)], "cov_sigma": c,
            "ratio": float(s / c) if c > 0 else float("nan"),
            "ratio_ci": [float(lo / c), float(hi / c)] if c > 0 else [float("nan")] * 2,
            "pass": sigma_ok and mean_ok,
        }
    return out
