"""Ensemble statistics in streaming form (SOFEPL), with confidence intervals.

Batches are summarised by count, mean and sum of squared deviations, and
merged by the pairwise update of Chan, Golub and LeVeque (1979), so memory
is bounded whatever the number of runs, and the result does not depend on how
runs are split into batches beyond rounding.

Confidence intervals, for N Gaussian samples:

- of the mean: mean +/- t_{N-1, 1-a/2} s / sqrt(N) (Student);
- of the standard deviation: s sqrt((N-1) / chi2_{N-1, 1-a/2}) to
  s sqrt((N-1) / chi2_{N-1, a/2}) (chi-square).

The chi-square interval assumes Gaussian samples. For other distributions
(vibration errors with random phases are not Gaussian) the interval widens
with the sample kurtosis: the large-sample variance of s^2 is
sigma^4 (kappa - 1) / N, kappa the kurtosis (3 for a Gaussian); the
``kurtosis`` method uses that normal approximation on log s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Moments", "sigma_interval", "mean_interval"]


@dataclass
class Moments:
    """Running count, mean, M2 (and M4 for the kurtosis) of arrays of one shape."""

    count: int
    mean: np.ndarray
    m2: np.ndarray
    m4_sum: np.ndarray    # sum of (x - 0)^4, for the kurtosis of zero-mean errors

    @classmethod
    def of(cls, samples: np.ndarray) -> Moments:
        """Moments of samples along axis 0."""
        samples = np.asarray(samples, dtype=float)
        mean = samples.mean(axis=0)
        return cls(samples.shape[0], mean, ((samples - mean) ** 2).sum(axis=0),
                   (samples**4).sum(axis=0))

    def merge(self, other: Moments) -> Moments:
        """Chan et al.'s pairwise update."""
        if self.count == 0:
            return other
        if other.count == 0:
            return self
        n = self.count + other.count
        delta = other.mean - self.mean
        mean = self.mean + delta * other.count / n
        m2 = self.m2 + other.m2 + delta**2 * self.count * other.count / n
        return Moments(n, mean, m2, self.m4_sum + other.m4_sum)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.m2 / max(self.count - 1, 1))

    @property
    def kurtosis(self) -> np.ndarray:
        """E[x^4] / E[x^2]^2 about zero (the errors are zero-mean by model)."""
        second = (self.m2 + self.count * self.mean**2) / self.count
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(second > 0, self.m4_sum / self.count / second**2, 3.0)


def sigma_interval(std, count: int, level: float = 0.95, kurtosis=None):
    """Confidence interval of a standard deviation from ``count`` samples.

    Chi-square for Gaussian samples (``kurtosis`` None); otherwise the normal
    approximation of log s with variance (kappa - 1) / (4 N).
    """
    std = np.asarray(std, dtype=float)
    a = 1 - level
    if kurtosis is None:
        lo = std * np.sqrt((count - 1) / stats.chi2.ppf(1 - a / 2, count - 1))
        hi = std * np.sqrt((count - 1) / stats.chi2.ppf(a / 2, count - 1))
        return lo, hi
    z = stats.norm.ppf(1 - a / 2)
    half = z * np.sqrt(np.maximum(np.asarray(kurtosis) - 1, 0) / (4 * count))
    return std * np.exp(-half), std * np.exp(half)


def mean_interval(mean, std, count: int, level: float = 0.95):
    """Student-t confidence interval of a mean."""
    half = stats.t.ppf(1 - (1 - level) / 2, count - 1) * np.asarray(std) / np.sqrt(count)
    return np.asarray(mean) - half, np.asarray(mean) + half
