"""Random vibration from PSDs: the product spectrum, the white core noise, files.

References: Gaussian vibration synthesised by FFT from the cross-spectral
matrix (a sample of the definition of G_ab, not the formulas under test);
the Wiener-Khinchin correlations R(tau) by inverse FFT and the Isserlis
autocovariance R_aa R_bb + R_ab R_ba integrated over tau; hand closed forms
of piecewise-linear spectra; the tilt of a pure integrator driven by white
noise (variance q t) and a constant drift (m^2 t^2); a fine-step integration
of the Lyapunov ODE P' = A P + P A' + Q (scipy, DOP853).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from covins.cli import main
from covins.covariance.discretize import structured_step
from covins.covariance.propagate import propagate
from covins.errors import InputError
from covins.models import Alignment, load_model
from covins.models.core import SphericalEarth
from covins.profile import fly, load_mission
from covins.vibration import load_environment
from covins.vibration.environment import CrossSpectrum, PsdEnvironment
from covins.vibration.psd import equivalent_tones
from covins.vibration.random_vibration import (linear_term_jitter, pair_intensities,
                                               product_intensity, random_walk_deg_per_root_hour,
                                               with_random_vibration, zero_lag_covariance)

G0 = 9.80665
X, Y, Z = 0, 1, 2


def _band(lo, hi, level, edge=1.0):
    """A trapezoid: 0 at lo - edge, level on [lo, hi], 0 at hi + edge."""
    return np.array([lo - edge, lo, hi, hi + edge]), np.array([0.0, level, level, 0.0])


def _environment(coherence=0.0, phase=0.0, tabulated=False):
    fx, sx = _band(20.0, 300.0, 0.02)
    fz, sz = np.array([30.0, 120.0, 250.0]), np.array([0.0, 0.05, 0.0])
    cross = None
    if coherence or tabulated:
        cross = (CrossSpectrum(np.array([0.2, 0.9]), np.array([0.0, 1.2]), np.array([50.0, 200.0]))
                 if tabulated else CrossSpectrum(np.array([coherence]), np.array([phase])))
    return PsdEnvironment("test", (fx, np.zeros(0), fz), (sx, np.zeros(0), sz),
                          (None, cross, None))


def _spectral_root(env, fs, n):
    """Per FFT frequency a square root L of 2 G df (L L^H = 2 G df), (m, 3, 3)."""
    f = np.fft.rfftfreq(n, 1 / fs)
    G = np.moveaxis(env.spectral_matrix(f), -1, 0)
    lam, vec = np.linalg.eigh(2 * G * f[1])            # G may be singular
    return vec * np.sqrt(np.clip(lam, 0, None))[:, None, :]


def _synthesise(root, rng, n):
    """One record of Gaussian vibration with the one-sided cross-spectra G, (3, n).

    v_a(t) = sum_k Re(Z_ak e^{j 2 pi f_k t}) with E[Z_k Z_k^H] = 2 G(f_k) df: then
    E[v_a(t + tau) v_b(t)] = sum_k Re(G_ab(f_k) e^{j 2 pi f_k tau}) df.
    """
    m = root.shape[0]
    xi = (rng.standard_normal((m, 3)) + 1j * rng.standard_normal((m, 3))) / math.sqrt(2)
    Zk = np.einsum("mab,mb->ma", root, xi)
    Zk[0] = Zk[-1] = 0.0
    return np.fft.irfft(Zk.T * n / 2, n)


def test_product_intensity_matches_synthesised_gaussian_vibration():
    """q_u of v_x v_z and its mean R_xz(0) against FFT-synthesised vibration.

    Reference: 120 records of 64 s at 1024 Hz; the two-sided periodogram of
    u = v_x v_z - R_xz averaged over the bins below 0.5 Hz (3840 estimates,
    relative standard error 1.6 %: tolerance 4 sigma; aliasing folds the
    product's content above 512 Hz to above 423 Hz, far from the bins used), and the time-averaged
    product against R_xz(0) within 4 sigma of the average, sqrt(q_u / T).
    Coherence 0.8 at 20 deg makes the cross term 1 + gamma^2 cos 2 theta = 1.49.
    """
    env = _environment(0.8, math.radians(20))
    q = product_intensity(env, X, Z)
    r = zero_lag_covariance(env)[X, Z]
    rng = np.random.default_rng(np.random.SeedSequence(20261212))
    fs, n, records = 1024.0, 65536, 120
    bins = np.arange(1, int(0.5 * n / fs) + 1)
    estimates, means = [], []
    root = _spectral_root(env, fs, n)
    for _ in range(records):
        v = _synthesise(root, rng, n)
        u = v[X] * v[Z] - r
        spectrum = np.abs(np.fft.rfft(u)[bins] / fs) ** 2 / (n / fs)     # two-sided density
        estimates.append(spectrum)
        means.append(np.mean(v[X] * v[Z]))
    estimates = np.concatenate(estimates)
    assert np.mean(estimates) == pytest.approx(q, rel=4 / math.sqrt(estimates.size))
    total = records * n / fs
    assert abs(np.mean(means) - r) < 4 * math.sqrt(q / total)
    assert q / product_intensity(_environment(), X, Z) == pytest.approx(
        1 + 0.64 * math.cos(math.radians(40)), rel=1e-12)


def test_tones_alongside_add_the_tone_times_random_intensity():
    """Fixed tones at 51 Hz on x and z (2 and 3 m/s^2, phases 0.3 and 1.4 rad)
    with the coherent random part: the low-frequency density of v_x v_z is
    q_u + q_tr, q_tr = 1/4 [A_x^2 G_zz + A_z^2 G_xx + 2 A_x A_z Re(e^{j (a_x - a_z)} G_xz)]
    at 51 Hz.

    Reference: synthesised records (as above) plus the deterministic tones,
    the periodogram of the total product below 0.5 Hz (3840 estimates, 4 sigma).
    Here the tones double q_u, and the phase term alone (fixed against
    independent phases) is 20 % of it, five times the tolerance.
    """
    from covins.vibration.environment import ToneEnvironment

    tones = ToneEnvironment("tone", np.array([51.0]), np.array([[2.0], [0.0], [3.0]]),
                            phase=np.array([[0.3], [0.0], [1.4]]))
    env = dataclasses.replace(_environment(0.8, math.radians(20)), tones=tones)
    q = pair_intensities(env, "fixed")[1]                  # the Y gyro's pair (x, z)
    assert q / product_intensity(env, X, Z) > 1.9
    assert q / pair_intensities(env, "uniform")[1] > 1.15
    rng = np.random.default_rng(np.random.SeedSequence(5))
    fs, n, records = 1024.0, 65536, 120
    t = np.arange(n) / fs
    T = tones.amplitude[:, :1] * np.cos(2 * np.pi * 51.0 * t + tones.phase[:, :1])
    root = _spectral_root(env, fs, n)
    bins = np.arange(1, int(0.5 * n / fs) + 1)
    estimates = []
    for _ in range(records):
        v = _synthesise(root, rng, n) + T
        u = v[X] * v[Z]
        estimates.append(np.abs(np.fft.rfft(u - u.mean())[bins] / fs) ** 2 / (n / fs))
    estimates = np.concatenate(estimates)
    assert np.mean(estimates) == pytest.approx(q, rel=4 / math.sqrt(estimates.size))


@pytest.mark.parametrize("tabulated", [False, True])
def test_product_intensity_is_the_integral_of_the_isserlis_autocovariance(tabulated):
    """q_u = int [R_xx R_zz + R_xz R_zx] dtau with R from the two-sided spectra by
    inverse FFT (Wiener-Khinchin), including a tabulated coherence and phase.

    Reference: the time-domain integral on a 0.005 Hz grid; the spectra are
    piecewise linear, so the correlations decay as 1/tau^2 and the 200 s
    window leaves < 1e-9. Tolerances 1e-8 for q_u and 1e-6 for R_xz(0), whose
    sqrt(G_xx G_zz) has square-root ends the FFT grid samples to O(df^1.5).
    """
    env = _environment(0.7, math.radians(35), tabulated=tabulated)
    fs, n = 1024.0, 204800
    f = np.fft.rfftfreq(n, 1 / fs)
    G = env.spectral_matrix(f)
    # R_ab(tau) = int_{-inf}^{inf} S_ab e^{j 2 pi f tau} df, S = G / 2 on f > 0, S(-f) = conj S(f)
    full = np.zeros((3, 3, n), dtype=complex)
    full[:, :, :f.size] = G / 2
    full[:, :, f.size:] = np.conj(G[:, :, 1:n - f.size + 1][:, :, ::-1]) / 2
    R = np.fft.ifft(full, axis=-1).real * n * f[1]                    # R(tau_k), tau_k = k / fs
    R_zx = np.roll(R[X, Z][::-1], 1)                                  # R_zx(tau) = R_xz(-tau)
    reference = np.sum(R[X, X] * R[Z, Z] + R[X, Z] * R_zx) / fs
    assert product_intensity(env, X, Z) == pytest.approx(reference, rel=1e-8)
    assert zero_lag_covariance(env)[X, Z] == pytest.approx(R[X, Z, 0], rel=1e-6)


def test_piecewise_linear_spectra_give_the_hand_closed_forms():
    """Trapezoid x band (20-300 Hz, 1 Hz edges, level S) with itself, coherent:
    R(0) = 281 S cos theta and q = 1/2 int G^2 (1 + gamma^2 cos 2 theta)
    = S^2 (280 + 2/3) (1 + cos 2 theta) / 2."""
    S = 0.02
    f, s = _band(20.0, 300.0, S)
    for theta in (0.0, 0.6, math.pi / 2):
        env = PsdEnvironment("same", (f, f, np.zeros(0)), (s, s, np.zeros(0)),
                             (None, None, CrossSpectrum(np.array([1.0]), np.array([theta]))))
        assert zero_lag_covariance(env)[X, Y] == pytest.approx(281 * S * math.cos(theta),
                                                               abs=1e-14)
        assert product_intensity(env, X, Y) == pytest.approx(
            S * S * (280 + 2 / 3) * (1 + math.cos(2 * theta)) / 2, rel=1e-12, abs=1e-16)


def test_c130a_psd_peaks_carry_the_c130a_tone_powers():
    """A = sqrt(2 P) of each 2 Hz peak of c130a-psd gives back the amplitudes of
    c130a (tables to 7 digits: 1e-6), and the narrow-band closed form
    q = sum_i A_ai^2 A_bi^2 / (12 w) (triangles of half-width w = 1 Hz) holds."""
    psd, tones = load_environment("c130a-psd"), load_environment("c130a")
    for a in range(3):
        got = equivalent_tones(psd.frequency[a], psd.density[a], tones.frequency, 1.0)
        assert np.allclose(got, tones.amplitude[a], rtol=1e-6, atol=1e-9)
    A = tones.amplitude
    closed = [np.sum(A[a] ** 2 * A[b] ** 2) / 12 for a, b in ((1, 2), (0, 2), (0, 1))]
    assert np.allclose(pair_intensities(psd), closed, rtol=2e-6)


def _rest_model(env, earth=None):
    model = load_model("sign3").only(["gyro g^2-sensitivity"])
    model = dataclasses.replace(model, alignment=Alignment("none"))
    if earth is not None:
        model = dataclasses.replace(model, earth=earth)
    return with_random_vibration(model, env)


@pytest.mark.parametrize("coherence, phase", [(0.0, 0.0), (1.0, 0.0), (0.6, 0.7),
                                              (1.0, math.pi / 2)])
def test_tilt_variance_at_rest_is_the_random_walk_plus_the_mean_term(coherence, phase):
    """Tilt variance at rest, Earth rate off and radius 1e18 m (the tilt a pure
    integral of the gyro errors): sum_i c_i^2 sigma_Di^2 (q_i t + m_i^2 t^2),
    c_i the east component of gyro i's axis, q and m the hand closed forms of
    the trapezoid spectra on x and z (the Y gyro's pair) with coherence and phase.
    Coherence 1 in phase doubles q and adds the mean term; in quadrature
    (pi/2) the product has no low-frequency content at all.
    Tolerance 1e-9 (neglected: g t^2 / R ~ 1e-11).
    """
    S = 0.02
    f, s = _band(20.0, 300.0, S)
    env = PsdEnvironment("pair", (f, np.zeros(0), f), (s, np.zeros(0), s),
                         (None, CrossSpectrum(np.array([coherence]), np.array([phase])), None))
    earth = SphericalEarth(radius=1e18, earth_rate=0.0)
    model = _rest_model(env, earth)
    flight = fly(load_mission("rest-35n-15min"))
    times = np.array([60.0, 300.0, 900.0])
    result = propagate(model, flight, times, budget=False)
    q = S * S * (280 + 2 / 3) * (1 + coherence**2 * math.cos(2 * phase)) / 2
    m = 281 * S * coherence * math.cos(phase)
    sigma_y = model.layout.state("gyro_g2.y").sigma0
    c_sn = model.drive(flight.sample(times[:1])).c_sn[0]
    for row, name in ((0, "core.tilt_e"), (1, "core.tilt_n"), (2, "core.tilt_u")):
        expected = c_sn[row, 1] ** 2 * sigma_y**2 * (q * times + m**2 * times**2)
        got = result.state_var[:, model.layout.index(name)]
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-30)


def test_white_core_noise_step_matches_the_lyapunov_ode():
    """structured_step's white-input q_cc over one 5 s step, and propagate over
    15 min in 5 s steps, against the Lyapunov ODE P' = A P + P A' + b q b' at
    rest at 35 N (F constant; sign3 core with its baro loop) integrated by
    DOP853 (rtol 1e-13): 1e-9 relative on every core variance."""
    env = load_environment("c130a-psd")
    model = _rest_model(env)
    flight = fly(load_mission("rest-35n-15min"))
    m = model.evaluate(flight.sample(np.array([0.0])))
    nc = model.n_core
    cols = np.arange(model.layout["random_vibration"].start, model.layout["random_vibration"].stop)
    A = m.core[0]
    b = m.coupling[0][:, cols - nc]
    Qc = b @ np.diag(m.noise[0, cols]) @ b.T

    def lyapunov(t, p):
        P = p.reshape(nc, nc)
        return (A @ P + P @ A.T + Qc).ravel()

    def ode(t_end):
        sol = solve_ivp(lyapunov, (0.0, t_end), np.zeros(nc * nc), method="DOP853",
                        rtol=1e-13, atol=1e-40)
        return sol.y[:, -1].reshape(nc, nc)

    h = np.array([5.0])
    white = cols - nc
    ops = structured_step(h, m.core, m.core, m.coupling, m.coupling, m.decay, m.decay,
                          m.noise[:, nc:], m.noise[:, nc:], white, white=white)
    step = ops.q_cc[0].sum(axis=0)
    reference = ode(5.0)
    assert np.allclose(np.diag(step), np.diag(reference), rtol=1e-9, atol=0)
    assert np.abs(step - reference).max() < 1e-9 * np.abs(reference).max()
    assert np.all(ops.phi_b[0][:, white] == 0)         # a white input has no memory

    result = propagate(model, flight, np.array([900.0]))
    reference = ode(900.0)
    assert np.allclose(np.diag(result.core_cov[0]), np.diag(reference), rtol=1e-9, atol=0)
    # the budget of the three white sources adds up to the total
    own = np.array([s.group == "vibration" for s in result.sources])
    assert np.allclose(result.source_core_var[0][own].sum(axis=0), np.diag(reference),
                       rtol=1e-9)


def test_g_sensitive_terms_leave_only_a_nanoradian_jitter():
    """Closed form int G / (2 pi f)^2 df of a triangle peak (half-width w, height H
    at f0): H w / (2 pi f0)^2 to O((w/f0)^2), i.e. sum_i A_i^2 / 2 / (2 pi f_i)^2
    of the c130a tones (1e-3: the peaks' width); for the z axis, 1 deg/hr/g
    leaves sigma_K sqrt(...) = 6.3e-10 rad, below 1e-9."""
    env = load_environment("c130a-psd")
    tones = load_environment("c130a")
    closed = np.sum(tones.amplitude**2 / 2 / (2 * np.pi * tones.frequency) ** 2, axis=1)
    assert np.allclose(linear_term_jitter(env), closed, rtol=1e-3)
    sigma_k = math.radians(1.0) / 3600 / G0
    assert sigma_k * math.sqrt(linear_term_jitter(env)[Z]) < 1e-9     # the documented bound


def _write(tmp_path, text):
    path = tmp_path / "env.toml"
    path.write_text(text)
    return str(path)


_GOOD = """
[psd.x]
frequency = ["10 Hz", "20 Hz", "30 Hz"]
density = ["0 g^2/Hz", "0.01 g^2/Hz", "0 g^2/Hz"]
"""


@pytest.mark.parametrize("text, where, key, message", [
    (_GOOD.replace('"0.01 g^2/Hz"', '"-0.01 g^2/Hz"'), "[psd.x]", "density[1]",
     "cannot be negative"),
    (_GOOD.replace('"30 Hz"', '"15 Hz"'), "[psd.x]", "frequency[2]", "must increase"),
    (_GOOD.replace('"30 Hz"]', '"30 Hz", "40 Hz"]'), "[psd.x]", "density",
     "same length"),
    (_GOOD + '[psd.z]\nfrequency = ["10 Hz", "20 Hz"]\ndensity = ["1 g^2/Hz", "1 g^2/Hz"]\n'
     '[cross.xz]\ncoherence = 1.2\n', "[cross.xz]", "coherence", "must lie in [0, 1]"),
    (_GOOD + '[psd.z]\nfrequency = ["10 Hz", "20 Hz"]\ndensity = ["1 g^2/Hz", "1 g^2/Hz"]\n'
     '[cross.xz]\nfrequency = ["10 Hz", "20 Hz"]\ncoherence = [0.5, -0.1]\n'
     'phase = ["0 deg", "10 deg"]\n', "[cross.xz]", "coherence[1]", "must lie in [0, 1]"),
    (_GOOD + '[psd.z]\nfrequency = ["10 Hz", "20 Hz"]\ndensity = ["1 g^2/Hz", "1 g^2/Hz"]\n'
     '[cross.xz]\nfrequency = ["10 Hz", "20 Hz"]\ncoherence = [0.5, 0.4, 0.2]\n',
     "[cross.xz]", "coherence", "same length"),
    (_GOOD + '[shaping]\nbandwidth = "300 Hz"\n[tones]\nfrequency = ["51 Hz", "459 Hz"]\n'
     'x = ["1 ft/s^2", "1 ft/s^2"]\ny = ["0 ft/s^2", "0 ft/s^2"]\n'
     'z = ["0 ft/s^2", "0 ft/s^2"]\n', "[tones]", "frequency[1]", "above the stated bandwidth"),
    (_GOOD.replace('"0.01 g^2/Hz"', '"0.01 g"'), "[psd.x]", "density[1]", ""),
])
def test_bad_psd_environments_name_file_table_and_key(tmp_path, text, where, key, message):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_environment(path)
    err = info.value
    assert (err.source, err.where, err.key) == (path, where, key)
    assert message in err.detail


def test_density_at_zero_hertz_is_refused():
    """The g-sensitive terms would be white noises too: refused, naming the table."""
    f, s = np.array([0.0, 10.0]), np.array([1.0, 0.0])
    env = PsdEnvironment("dc", (f, np.zeros(0), np.zeros(0)), (s, np.zeros(0), np.zeros(0)))
    with pytest.raises(InputError, match="density at 0 Hz") as info:
        with_random_vibration(load_model("sign3"), env)
    assert (info.value.where, info.value.key) == ("[psd.x]", "density")


def test_study_runs_with_the_c130a_psd(tmp_path):
    """``covins run vibration-15min --set vibration.model=c130a-psd``: the vibration
    group is the whole budget and equals a model built by hand with the
    narrow-band closed form q_i = sigma_Di^2 sum A_a^2 A_b^2 / (12 w) from the
    c130a tone amplitudes (1e-5: the 7-digit tables); the random walk per gyro
    is reported in deg/sqrt(hr)."""
    out = tmp_path / "run"
    assert main(["run", "vibration-15min", "--set", "vibration.model=c130a-psd",
                 "--out", str(out), "--json"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    group = summary["group_budget"]["vibration"]
    assert group["radial_ft"] == pytest.approx(summary["outputs"]["radial_ft"], rel=1e-10)

    tones = load_environment("c130a")
    A = tones.amplitude
    model = _rest_model(load_environment("c130a-psd"))
    closed = [np.sum(A[a] ** 2 * A[b] ** 2) / 12 for a, b in ((1, 2), (0, 2), (0, 1))]
    blocks = []
    for blk in model.blocks:
        if blk.name == "random_vibration":
            states = tuple(dataclasses.replace(
                s, noise=model.layout.state(f"gyro_g2.{s.name[-1]}").sigma0 ** 2 * closed[k])
                for k, s in enumerate(blk.states))
            blk = dataclasses.replace(blk, states=states)
        blocks.append(blk)
    hand = dataclasses.replace(model, blocks=tuple(blocks))
    flight = fly(load_mission("rest-35n-15min"))
    result = propagate(hand, flight, np.array([900.0]), budget=False)
    ft = 0.3048
    lat = result.lat[0]
    radius = hand.earth.radius
    north = math.sqrt(result.core_cov[0, 1, 1]) * radius / ft
    east = math.sqrt(result.core_cov[0, 0, 0]) * radius * math.cos(lat) / ft
    assert summary["outputs"]["north_ft"] == pytest.approx(north, rel=1e-5)
    assert summary["outputs"]["east_ft"] == pytest.approx(east, rel=1e-5)
    assert summary["vibration_drift_dph"] == {"x gyro": 0.0, "y gyro": 0.0, "z gyro": 0.0}
    walk = summary["vibration_random_walk_dprh"]
    assert walk == pytest.approx(random_walk_deg_per_root_hour(model), rel=1e-12)
    assert walk["z gyro"] == pytest.approx(
        math.degrees(math.sqrt(model.layout.state("gyro_g2.z").sigma0 ** 2 * closed[2])) * 60,
        rel=2e-6)


_TURN = """
[mission]
name = "turn"
[start]
latitude = "35 deg"
longitude = "-90 deg"
altitude = "10000 ft"
heading = "0 deg"
speed = "250 kt"
[[segment]]
duration = "60 s"
maneuver = "turn"
angle = "60 deg"
normal_acceleration = "0.5 g"
"""


def test_white_core_noise_in_a_turn_matches_the_lyapunov_ode(tmp_path):
    """In a 60 s coordinated turn (roll-in, 60 deg at 0.5 g, roll-out) the white
    inputs' axes turn with the aircraft: propagate (Magnus steps of <= 1 s and
    0.01 rad, the noise columns linear through their Gauss-point values, the
    partial transitions by sub-interval Magnus) against classical Runge-Kutta
    on P' = A(t) P + P A(t)' + B(t) diag(q) B(t)' at <= 0.005 s ending on the
    phase boundaries (unchanged to 1e-9 at 0.01 and 0.02 s), F and B sampled
    from the model. Tolerance 1e-8 relative on every core variance. (At the
    default 5 s / 0.05 rad steps the error is 2.5e-7, in lat and lon.)"""
    path = tmp_path / "turn.toml"
    path.write_text(_TURN)
    flight = fly(load_mission(str(path)))
    model = _rest_model(load_environment("c130a-psd"))
    nc = model.n_core
    cols = np.arange(model.layout["random_vibration"].start,
                     model.layout["random_vibration"].stop) - nc
    result = propagate(model.only(["vibration"]), flight, np.array([30.0, 60.0]), budget=False,
                       max_step=1.0, max_angle=0.01)

    # RK4 steps of <= 0.005 s ending on every phase boundary (F has kinks there)
    edges = sorted({0.0, 30.0, 60.0} | {p.t0 for p in flight.phases}
                   | {p.t1 for p in flight.phases})
    grid = np.unique(np.concatenate([np.linspace(a, b, int(np.ceil((b - a) / 0.005)) + 1)
                                     for a, b in zip(edges[:-1], edges[1:]) if b > a]))
    t, h = grid[:-1], np.diff(grid)
    steps = t.size
    m = model.evaluate(flight.sample(np.concatenate([t, t + h / 2, t + h])))
    A = m.core.reshape(3, steps, nc, nc)
    B = m.coupling[:, :, cols]
    Q = np.einsum("nik,nk,njk->nij", B, m.noise[:, nc + cols], B).reshape(3, steps, nc, nc)

    def rate(k, s, P):
        a = A[s, k]
        return a @ P + P @ a.T + Q[s, k]

    P = np.zeros((nc, nc))
    out = {}
    for k in range(steps):
        dt = h[k]
        k1 = rate(k, 0, P)
        k2 = rate(k, 1, P + dt / 2 * k1)
        k3 = rate(k, 1, P + dt / 2 * k2)
        k4 = rate(k, 2, P + dt * k3)
        P = P + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if abs(grid[k + 1] - 30.0) < 1e-9 or abs(grid[k + 1] - 60.0) < 1e-9:
            out[round(grid[k + 1])] = P.copy()
    for i, k in enumerate((30, 60)):
        assert np.allclose(np.diag(result.core_cov[i]), np.diag(out[k]), rtol=1e-8, atol=0)


def test_the_documented_example_file_loads(tmp_path):
    """The annotated example of docs/vibration.md loads as written: R_xx(0) =
    int G_xx = 0.002 g^2/Hz x (30 / 2 + 250 + 1 / 2) Hz (trapezoid table), the
    cross-spectrum and the bandwidth as stated."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "vibration.md").read_text()
    section = text[text.index("### File format"):]
    path = tmp_path / "example.toml"
    path.write_text(re.search(r"```toml\n(.*?)```", section, re.S).group(1))
    env = load_environment(str(path))
    assert zero_lag_covariance(env)[X, X] == pytest.approx(0.002 * G0**2 * 265.5, rel=1e-12)
    assert (env.bandwidth, env.cross[1].coherence[0]) == (500.0, 0.6)
    assert env.cross[1].phase[0] == pytest.approx(math.radians(30), rel=1e-12)
