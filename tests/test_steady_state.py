"""Stationary covariances by the algebraic Lyapunov equation.

References: Gelb, Applied Optimal Estimation, table 3.8-1 (first- and
second-order Gauss-Markov variances); the damped oscillator
var x = q / (4 zeta w0^3), var x' = q / (4 zeta w0) (REFERENCES.md);
MODEL.md section 5 (the free-inertial core has no steady state).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covins.covariance.steady import NoSteadyState, stationary_covariance
from covins.models import load_model
from covins.models.alignment import rest_drive
from covins.earth import WGS84


def test_first_order_markov_reaches_q_tau_over_2():
    tau, q = 300.0, 2.5e-9
    X = stationary_covariance([[-1 / tau]], [[q]])
    assert X[0, 0] == pytest.approx(q * tau / 2, rel=1e-14)


def test_critically_damped_second_order_markov_has_sigma_squared():
    b, sigma = 0.7, 3.0          # x'' + 2 b x' + b^2 x = w, q = 4 sigma^2 b^3
    F = [[0, 1], [-b * b, -2 * b]]
    X = stationary_covariance(F, [[0, 0], [0, 4 * sigma**2 * b**3]])
    assert X[0, 0] == pytest.approx(sigma**2, rel=1e-13)
    assert X[1, 1] == pytest.approx(sigma**2 * b**2, rel=1e-13)
    assert X[0, 1] == pytest.approx(0.0, abs=1e-13)


@pytest.mark.parametrize("zeta, w0", [(0.05, 2 * math.pi * 51), (0.3, 10.0), (1.5, 0.1)])
def test_damped_oscillator_variances(zeta, w0):
    q = 1.7
    F = [[0, 1], [-w0 * w0, -2 * zeta * w0]]
    X = stationary_covariance(F, [[0, 0], [0, q]])
    assert X[0, 0] == pytest.approx(q / (4 * zeta * w0**3), rel=1e-12)
    assert X[1, 1] == pytest.approx(q / (4 * zeta * w0), rel=1e-12)


def test_the_free_inertial_core_is_refused_with_its_marginal_eigenvalues():
    model = load_model("pinson9")
    F = model.evaluate(rest_drive(model, WGS84, math.radians(35), 0.0, [0.0])).dense()[0]
    with pytest.raises(NoSteadyState, match="no steady-state covariance"):
        stationary_covariance(F, np.eye(9) * 1e-12)


def test_baro_damped_vertical_channel_settles():
    """The (alt, vel_u) block of pinson9-baro at rest, driven by white noise on
    vel_u: F = [[-k1, 1], [2g/R - k2, 0]]. Closed form of the 2 x 2 Lyapunov
    equation with a = k1, c = k2 - 2g/R (elementwise: y = a x, z = a y + c x,
    2 c y = q): var h = q / (2 a c), cov = q / (2 c), var v = q (a^2 + c) / (2 a c)."""
    model = load_model("pinson9-baro")
    F = model.evaluate(rest_drive(model, WGS84, math.radians(35), 0.0, [0.0])).dense()[0]
    block = F[np.ix_([2, 5], [2, 5])]
    q = 1e-6
    X = stationary_covariance(block, np.diag([0.0, q]))
    a, c = -block[0, 0], -block[1, 0]
    assert X[0, 0] == pytest.approx(q / (2 * a * c), rel=1e-12)
    assert X[0, 1] == pytest.approx(q / (2 * c), rel=1e-12)
    assert X[1, 1] == pytest.approx(q * (a * a + c) / (2 * a * c), rel=1e-12)
