"""Vibration at rest against an exact closed form that keeps every oscillatory term.

Reference (independent of the propagator): at rest F is constant, and with
fixed phases the anisoelastic error of gyro i is D_i P_i(t), P_i the product
of the total specific forces of its pair, a trigonometric polynomial in the
harmonics of 51 Hz: P_i(t) = sum_k p_ik e^{j k w0 t} (computed exactly by an
FFT over one period). The core response to D_i = 1 is then, exactly,

    x_i(t) = sum_k (j k w0 I - A)^{-1} (e^{j k w0 t} I - e^{A t}) b p_ik,

(with phi_1(A t) t b p_i0 for k = 0), b = -C_s^n e_i, A the core block. The
covariance is sum_i sigma_Di^2 x_i x_i'.

covins carries the rectified part (k = 0) as a constant and the oscillatory
terms (static g x vibration at k w0, vibration x vibration at (k +/- l) w0)
by their exact integrals over each step (covins.vibration.oscillatory). The
closed form leaves out the vibration in the core's f^n x tilt coupling, which
makes F time-varying; the model is built without it here (``core=False``),
and tests/test_vibration_bruteforce.py checks it against a brute force.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from covins.covariance.propagate import propagate
from covins.models import Alignment, load_model
from covins.profile import Mission, Segment, Start, fly
from covins.vibration import load_environment, with_vibration
from covins.vibration.rectification import PAIRS

W0 = 2 * math.pi * 51.0


def setup(duration: float):
    env = load_environment("c130a")
    rng = np.random.default_rng(np.random.SeedSequence(7))
    env = dataclasses.replace(env, phase=rng.uniform(0, 2 * np.pi, env.amplitude.shape))
    model = load_model("sign3").only(["gyro_g2"])
    model = dataclasses.replace(model, alignment=Alignment("none"))
    # the closed form is that of the sensor columns' forcing (F constant); the
    # vibration in f^n x tilt is checked against the brute force instead
    # (tests/test_vibration_bruteforce.py)
    model = with_vibration(model, env, "fixed", core=False)
    flight = fly(Mission("rest", Start(math.radians(35), math.radians(-90), 0.0, 0.0, 0.0),
                         (Segment(duration, "straight"),)))
    return env, model, flight


def exact_core_variance(env, model, flight, times) -> np.ndarray:
    """sum_i sigma_Di^2 x_i(t)^2 for the core states, by the closed form above."""
    traj = flight.sample(np.array([0.0]))
    drive = model.drive(traj)
    A = model.evaluate(drive).core[0]
    c_sn = drive.c_sn[0]
    f_static = drive.f_s[0]
    n = 4096
    t = np.arange(n) / n / 51.0
    v = np.einsum("am,tam->ta", env.amplitude,
                  np.cos(env.omega[None, None, :] * t[:, None, None] + env.phase[None]))
    f = f_static[None, :] + v
    nc = A.shape[0]
    var = np.zeros((times.size, nc))
    for i, (a, b_axis) in enumerate(PAIRS):
        product = f[:, a] * f[:, b_axis]
        coeff = np.fft.fft(product) / n                  # p_k for k = 0..n-1 (negative above n/2)
        k = np.fft.fftfreq(n, d=1.0 / n)                 # harmonic numbers
        keep = np.abs(coeff) > 1e-14 * np.abs(coeff).max()
        b = -c_sn[:, i]                                  # tilt rows receive -C_s^n dw
        bvec = np.zeros(nc)
        bvec[6:9] = b
        x = np.zeros((times.size, nc), dtype=complex)
        for kk, p in zip(k[keep], coeff[keep]):
            if kk == 0:
                for m, tt in enumerate(times):
                    big = np.zeros((2 * nc, 2 * nc))
                    big[:nc, :nc] = A * tt
                    big[:nc, nc:] = np.eye(nc) * tt
                    x[m] += (expm(big)[:nc, nc:] @ bvec) * p.real
                continue
            nu = kk * W0
            inv = np.linalg.inv(1j * nu * np.eye(nc) - A)
            for m, tt in enumerate(times):
                x[m] += inv @ ((np.exp(1j * nu * tt) * np.eye(nc) - expm(A * tt)) @ bvec) * p
        x = x.real
        sigma = model.layout.state(f"gyro_g2.{'xyz'[i]}").sigma0
        var += sigma**2 * x**2
    return var


def compare(duration: float, oscillatory: bool = True):
    env, model, flight = setup(duration)
    times = np.linspace(duration / 12, duration, 12)
    exact = exact_core_variance(env, model, flight, times)
    if not oscillatory:
        model = dataclasses.replace(model, vibration_tones=None)
    ours = propagate(model, flight, times, max_step=1.0).state_var[:, :9]
    return np.abs(np.sqrt(ours) - np.sqrt(exact)) / np.sqrt(exact)


@pytest.mark.parametrize("duration", [60.0, 900.0])
def test_fixed_phase_covariance_matches_the_exact_closed_form(duration):
    """Every navigation sigma within 1e-10 of the closed form (measured about 1e-13)."""
    rel = compare(duration)
    assert rel.max() < 1e-10, rel.max(axis=0)


def test_the_oscillatory_terms_are_small():
    """What the oscillatory terms add, the seed dropped them: against the exact
    result, the rectified constant alone is off by below 2e-2 in the east
    position sigma after one minute and 2e-3 after 15 minutes, and by less
    than 2e-3 in the tilts. Part of it is the start-up transient: an
    oscillatory drift switched on at t = 0 leaves a tilt offset of order
    D c / w0 that evolves through the Schuler and earth-rate modes."""
    one_minute, fifteen = compare(60.0, False), compare(900.0, False)
    east, east_tilt, north_tilt = 0, 6, 7
    assert 1e-4 < one_minute[-1, east] < 2e-2
    assert one_minute[:, [east_tilt, north_tilt]].max() < 2e-4
    assert fifteen[-1, east] < 2e-3
    assert fifteen[:, [east_tilt, north_tilt]].max() < 2e-3
