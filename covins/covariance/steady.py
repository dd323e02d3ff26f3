"""Stationary covariances: the algebraic Lyapunov equation, where it belongs.

For a time-invariant, asymptotically stable x' = F x + w with E[w w'] = Q delta,
the covariance tends to the solution X of

    F X + X F' + Q = 0.

scipy's ``solve_continuous_lyapunov(A, B)`` solves A X + X A^H = B (the
Bartels-Stewart algorithm), so it is called with B = -Q (as python-control's
``lyap`` does). Where F has eigenvalues on or right of the imaginary axis (the
free-inertial core: Schuler, Foucault, earth-rate pairs and a zero) no steady
state exists, and a Lyapunov solver would return garbage instead of failing;
:func:`stationary_covariance` checks the spectrum first and refuses.

Uses in covins: the stationary covariance of Markov blocks (first order: the
closed form sigma^2 = q tau / 2; second-order shaping filters of vibration
PSDs), and the steady state of time-invariant pieces such as the baro-damped
vertical channel at rest (the seed assumed it reached at alignment).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

__all__ = ["NoSteadyState", "stationary_covariance"]


class NoSteadyState(ValueError):
    """The system is not asymptotically stable: no stationary covariance exists."""


def stationary_covariance(F, Q, margin: float = 0.0) -> np.ndarray:
    """X with F X + X F' + Q = 0, for an asymptotically stable F.

    Parameters
    ----------
    F : array_like (n, n)
    Q : array_like (n, n)
        White-noise spectral density (G Q G' if a noise matrix is used),
        symmetric positive semidefinite.
    margin : float
        Required stability margin: every eigenvalue must have real part
        below -margin (default 0), in 1/s.

    Raises
    ------
    NoSteadyState
        If some eigenvalue has real part >= -margin; the message lists them.
    """
    F, Q = np.asarray(F, dtype=float), np.asarray(Q, dtype=float)
    eig = np.linalg.eigvals(F)
    # tolerance relative to the spectrum's scale: marginal eigenvalues computed
    # as +-1e-20 are marginal, not stable
    tol = 1e-12 * max(1.0, np.abs(eig).max())
    bad = eig[eig.real >= -margin - tol]
    if bad.size:
        shown = ", ".join(f"{z.real:.3g}{z.imag:+.3g}j" for z in bad[:6])
        raise NoSteadyState(
            f"no steady-state covariance: {bad.size} eigenvalue(s) of F with real part "
            f">= {-margin:g} 1/s ({shown}); a free-inertial channel never settles")
    X = solve_continuous_lyapunov(F, -Q)
    return 0.5 * (X + X.T)
