"""The trajectory is self-consistent: navigating its own IMU data reproduces it.

Reference: the strapdown navigation equations in ENU over the same ellipsoid
(covins.navigation, a different formulation from the generator's closed
forms), integrated phase by phase by classical RK4. If the specific force or
the body rate missed any term (Coriolis, transport rate, roll rates, gravity),
the navigated state would drift from the trajectory by an amount that does
not shrink with the step. With every term right, the error is RK4's
truncation error, which falls as dt^4: halving the step divides it by 16.
The vertical channel is closed by a baro loop fed with the true altitude
(exact aiding; the free-inertial channel would amplify rounding by e^(t/570 s)).
"""

from __future__ import annotations

import numpy as np
import pytest

from covins.models.core import BaroLoop
from covins.navigation import NavState, navigate
from covins.profile import fly, load_mission


def navigate_phases(flight, t_end: float, step: float):
    """Max errors (position m, velocity m/s, attitude) navigating phase by phase."""
    x, worst = None, np.zeros(3)
    for k, phase in enumerate(flight.phases):
        if phase.t0 >= t_end:
            break
        n = max(1, int(np.ceil((phase.t1 - phase.t0) / step)))
        dt = (phase.t1 - phase.t0) / n
        traj = flight.sample(phase.t0 + np.arange(2 * n + 1) * dt / 2, phase=k)
        if x is None:
            x = NavState.from_trajectory(traj, 0)
        nav = navigate(x, dt, traj.f_b, traj.omega_ib_b, traj.earth, BaroLoop(), traj.alt)
        x = NavState(*(getattr(nav, f)[-1] for f in ("lon", "lat", "alt", "vel", "c_bn",
                                                     "baro_accel")))
        truth = slice(None, None, 2)
        pos = np.max(np.abs(np.stack([(nav.lat - traj.lat[truth]) * 6.4e6,
                                      (nav.lon - traj.lon[truth]) * 6.4e6 * np.cos(traj.lat[truth]),
                                      nav.alt - traj.alt[truth]])))
        vel = np.max(np.abs(nav.vel - traj.vel_enu[truth]))
        att = np.max(np.abs(nav.c_bn - traj.c_bn[truth]))
        worst = np.maximum(worst, [pos, vel, att])
    return worst


@pytest.fixture(scope="module")
def departure():
    """Takeoff roll, rotation, climb and both departure turns (first 900 s)."""
    return fly(load_mission("c130a"))


def test_navigating_the_imu_data_converges_to_the_trajectory_at_fourth_order(departure):
    coarse = navigate_phases(departure, 900.0, 1.0)
    fine = navigate_phases(departure, 900.0, 0.5)
    ratio = coarse / fine
    # RK4: 2^4 = 16; allow for the mix of error sources (not yet asymptotic)
    assert np.all((ratio > 10) & (ratio < 24)), (coarse, fine)


@pytest.mark.slow
def test_navigating_the_whole_c130a_flight_converges_at_fourth_order(departure):
    coarse = navigate_phases(departure, departure.duration, 0.5)
    fine = navigate_phases(departure, departure.duration, 0.25)
    ratio = coarse / fine
    assert np.all((ratio > 10) & (ratio < 24)), (coarse, fine)
