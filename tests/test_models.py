"""Error-model library: layout, presets, model files, source switches, alignment.

References: the seed's Tables 5-7 and MODEL.md sections 3-6 (state list,
sigmas, noise densities, correlation distances); unit definitions of NIST
SP 811; the levelling and gyrocompassing relations derived in MODEL.md
section 6 (and covins/models/alignment.py).
"""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from covins.errors import InputError
from covins.models import Alignment, load_model
from covins.models.alignment import alignment_map, initial_covariance, rest_drive
from covins.earth import WGS84, normal_gravity
from covins.profile import Mission, Segment, Start, fly

DEG_HR = math.pi / 180 / 3600
MICRO_G = 9.80665e-6
ARCSEC = math.pi / 180 / 3600
FT = 0.3048
NMI = 1852.0


@pytest.fixture(scope="module")
def sign3():
    return load_model("sign3")


def test_sign3_has_the_50_states_of_table_5_in_the_seed_order(sign3):
    names = sign3.layout.names
    assert len(names) == 50
    # seed state numbers (1-based) of a few landmarks
    assert names[0] == "core.lon" and names[1] == "core.lat" and names[8] == "core.tilt_u"
    assert names[9] == "gyro_drift.x"            # x(10)
    assert names[12] == "gyro_g.x_input"         # x(13)
    assert names[18] == "gyro_g2.x"              # x(19)
    assert names[21] == "gyro_scale_factor.x_pos"  # x(22)
    assert names[27] == "gyro_misalignment.x_about_y"  # x(28)
    assert names[33] == "accel_bias.x"           # x(34)
    assert names[36] == "accel_scale_factor.x"   # x(37)
    assert names[39] == "accel_misalignment.x_about_y"  # x(40)
    assert names[45] == "baro.surface" and names[46] == "baro.scale_factor"  # x(46), x(47)
    assert names[47:] == ("gravity.deflection_e", "gravity.deflection_n", "gravity.anomaly")
    assert sign3.layout["gyro_g2"] == slice(18, 21)


@pytest.mark.parametrize("state, sigma", [
    ("core.lat", 5.7735e-2 / 60 * math.pi / 180),
    ("core.alt", 11.45 * FT),
    ("core.vel_u", 0.1 * FT),
    ("gyro_drift.x", 0.025 * DEG_HR),
    ("gyro_drift.y", 0.180 * DEG_HR),
    ("gyro_g.z_spin", 0.2 * DEG_HR / 9.80665),
    ("gyro_g2.y", 0.07 * DEG_HR / 9.80665**2),
    ("gyro_scale_factor.z_neg", 70e-6),
    ("gyro_misalignment.z_about_x", 10 * ARCSEC),
    ("accel_bias.x", 30 * MICRO_G),
    ("accel_bias.z", 20 * MICRO_G),
    ("accel_scale_factor.y", 35e-6),
    ("baro.surface", 500 * FT),
    ("baro.scale_factor", 0.03),
    ("gravity.deflection_e", 26 * MICRO_G),
    ("gravity.anomaly", 35 * MICRO_G),
])
def test_sign3_initial_sigmas_are_table_5(sign3, state, sigma):
    assert sign3.layout.state(state).sigma0 == pytest.approx(sigma, rel=1e-12)


def test_sign3_noise_and_correlation_are_tables_6_and_7(sign3):
    st = sign3.layout.state
    assert st("gyro_drift.x").noise == pytest.approx((0.03 * DEG_HR) ** 2 / 3600, rel=1e-12)
    assert st("gyro_drift.z").noise == pytest.approx((0.02 * DEG_HR) ** 2 / 3600, rel=1e-12)
    assert st("accel_bias.y").noise == pytest.approx((10 * MICRO_G) ** 2 / 3600, rel=1e-12)
    assert st("baro.surface").distance == 250 * NMI
    assert st("gravity.deflection_n").distance == 10 * NMI
    assert st("gravity.anomaly").distance == 60 * NMI
    kinds = {s.name: s.kind for s in sign3.layout.states}
    assert [n for n, k in kinds.items() if k == "random_walk"] == [
        "gyro_drift.x", "gyro_drift.y", "gyro_drift.z",
        "accel_bias.x", "accel_bias.y", "accel_bias.z"]
    assert [n for n, k in kinds.items() if k == "markov"] == [
        "baro.surface", "gravity.deflection_e", "gravity.deflection_n", "gravity.anomaly"]


def test_markov_noise_keeps_the_stationary_sigma(sign3):
    """Table 6: q = 2 sigma^2 v / d, so the stationary variance q tau / 2 is sigma^2."""
    traj = fly(_cruise()).sample(np.array([100.0]))
    m = sign3.evaluate(traj)
    v = traj.ground_speed[0]
    k = sign3.layout.index("gravity.anomaly")
    assert m.noise[0, k] == pytest.approx(2 * (35 * MICRO_G) ** 2 * v / (60 * NMI), rel=1e-12)
    assert m.decay[0, k - m.n_core] == pytest.approx(-v / (60 * NMI), rel=1e-12)
    tau = -1 / m.decay[0, k - m.n_core]
    assert m.noise[0, k] * tau / 2 == pytest.approx((35 * MICRO_G) ** 2, rel=1e-12)


def test_presets_pinson9_with_and_without_baro():
    free, baro = load_model("pinson9"), load_model("pinson9-baro")
    assert free.layout.size == baro.layout.size == 9
    assert free.baro.order == 0 and baro.baro.order == 2
    assert (baro.baro.k1, baro.baro.k2) == (3e-2, 3e-4)


def test_switching_and_rescaling_sources_by_name(sign3):
    half = sign3.scaled({"gyro drift": 0.5, "accel_bias.x": 0.0, "gravity": 2.0})
    st = half.layout.state
    assert st("gyro_drift.y").sigma0 == pytest.approx(0.5 * 0.180 * DEG_HR)
    assert st("gyro_drift.y").noise == pytest.approx(0.25 * (0.02 * DEG_HR) ** 2 / 3600)
    assert st("accel_bias.x").sigma0 == 0 and st("accel_bias.x").noise == 0
    assert st("gravity.anomaly").sigma0 == pytest.approx(70 * MICRO_G)
    assert half.layout.names == sign3.layout.names
    only = sign3.only(["gyro g^2-sensitivity"])
    on = [s.name for s in only.layout.states if s.sigma0 > 0 or s.noise > 0]
    assert on == ["gyro_g2.x", "gyro_g2.y", "gyro_g2.z"]
    with pytest.raises(InputError, match="no source, block or group named 'gyro_dirft'"):
        sign3.scaled({"gyro_dirft": 2.0})


# -- alignment ------------------------------------------------------------------------

def _cruise():
    return Mission("cruise", Start(math.radians(35), math.radians(-90), 8000.0,
                                   math.radians(90), 140.0),
                   (Segment(600.0, "straight"),))


def _at_rest(heading_deg: float):
    return Mission("rest", Start(math.radians(35), math.radians(-90), 0.0,
                                 math.radians(heading_deg), 0.0),
                   (Segment(60.0, "straight"),))


@pytest.mark.parametrize("heading", [0.0, 45.0, 315.0])
def test_alignment_nulls_horizontal_velocity_rates_and_east_tilt_rate(sign3, heading):
    """At t = 0 at rest: dv_E', dv_N', phi_E' have zero mean square (MODEL.md section 6)."""
    model = dataclasses.replace(sign3, alignment=Alignment("ground", "mission"))
    traj = fly(_at_rest(heading)).sample(np.array([0.0]))
    P0 = initial_covariance(model, traj)
    F0 = model.evaluate(traj).dense()[0]
    rates = F0 @ P0 @ F0.T
    names = model.layout.names
    scale = np.sqrt(np.abs(np.diag(rates)))
    for name in ("core.vel_e", "core.vel_n", "core.tilt_e"):
        k = names.index(name)
        # relative to what the same rate would be with independent tilts of equal sigma
        assert math.sqrt(abs(rates[k, k])) < 1e-9 * scale.max()
    # the vertical velocity rate and the north/up tilt rates are not nulled
    assert rates[names.index("core.tilt_n"), names.index("core.tilt_n")] > 0


def test_initial_covariance_is_symmetric_psd_and_correlated_as_alignment_implies(sign3):
    model = dataclasses.replace(sign3, alignment=Alignment("ground", 0.0))
    traj = fly(_at_rest(0.0)).sample(np.array([0.0]))
    P0 = initial_covariance(model, traj)
    assert np.array_equal(P0, P0.T)
    evals = np.linalg.eigvalsh(P0)
    assert evals.min() > -1e-12 * evals.max()
    idx = model.layout.index
    g = normal_gravity(WGS84, math.radians(35), 0.0)
    # heading north, level: sensor z (right wing) points east, y (nose) north,
    # x down. Levelling phi_N = (C df)_E / g + ... -> cov(phi_N, bias_z) = s_z^2 / g
    s_z, s_y = 20 * MICRO_G, 20 * MICRO_G
    assert P0[idx("core.tilt_n"), idx("accel_bias.z")] == pytest.approx(s_z**2 / g, rel=1e-9)
    # phi_E = -(C df)_N / g + ... -> cov(phi_E, bias_y) = -s_y^2 / g
    assert P0[idx("core.tilt_e"), idx("accel_bias.y")] == pytest.approx(-s_y**2 / g, rel=1e-9)
    # gyrocompassing: phi_U = (Omega sin L phi_N - dv_N / r - (C dw)_E) / (Omega cos L),
    # and the gyro error enters the tilts as -C dw: (C dw)_E = dw_z (right wing east)
    om, lat = model.earth.earth_rate, math.radians(35)
    s_dz = 0.180 * DEG_HR
    assert P0[idx("core.tilt_u"), idx("gyro_drift.z")] == pytest.approx(
        -s_dz**2 / (om * math.cos(lat)), rel=1e-9)
    # the east deflection of the vertical tilts the platform north: phi_N = dg_E / g
    assert P0[idx("core.tilt_n"), idx("gravity.deflection_e")] == pytest.approx(
        (26 * MICRO_G) ** 2 / g, rel=1e-9)
    # attitude states carry no independent variance: P0 = T S T' has rank n - 3
    assert np.sum(evals > 1e-14 * evals.max()) <= model.layout.size - 3


def test_uniform_heading_is_the_exact_average_over_headings(sign3):
    """P0 for a uniform heading equals a brute-force average over many headings."""
    model = dataclasses.replace(sign3, alignment=Alignment("ground", "uniform"))
    traj = fly(_at_rest(0.0)).sample(np.array([0.0]))
    exact = initial_covariance(model, traj)
    headings = (np.arange(7200) + 0.5) * 2 * np.pi / 7200     # midpoint rule
    T = alignment_map(model, rest_drive(model, WGS84, math.radians(35), 0.0, headings))
    s = np.array([st.sigma0**2 for st in model.layout.states])
    brute = np.einsum("kij,j,klj->il", T, s, T) / headings.size
    # the midpoint rule converges as h^2 across the kinks of max(w, 0): h = 8.7e-4 rad
    assert np.allclose(exact, brute, rtol=1e-5, atol=1e-8 * np.abs(exact).max())
    # by symmetry the random heading decorrelates the horizontal tilts from the z bias
    k = model.layout.index
    assert abs(exact[k("core.tilt_n"), k("accel_bias.z")]) < 1e-6 * (20 * MICRO_G) ** 2


def test_alignment_none_gives_independent_initial_errors():
    model = load_model("pinson9")
    traj = fly(_at_rest(0.0)).sample(np.array([0.0]))
    P0 = initial_covariance(model, traj)
    assert np.array_equal(P0, np.diag(np.diag(P0)))
    assert P0[6, 6] == pytest.approx((math.pi / 180 / 60) ** 2, rel=1e-12)


# -- model files ----------------------------------------------------------------------

GOOD_BLOCK = """
[[block]]
name = "gyro_drift"
type = "gyro_drift"
sigma = { x = "0.025 deg/hr", y = "0.18 deg/hr", z = "0.18 deg/hr" }
"""

HEAD = """
[model]
name = "test"

[baro_loop]
order = 2
k1 = "3e-2 1/s"
k2 = "3e-4 1/s^2"
"""

BAD = {
    "unknown state kind": (GOOD_BLOCK + 'kind = { x = "brownian" }\n', "block 1 (gyro_drift).kind",
                           "x", "unknown state kind 'brownian'"),
    "unit mismatch": (GOOD_BLOCK.replace('"0.025 deg/hr"', '"0.025 deg/hr/g"'),
                      "block 1 (gyro_drift).sigma", "x",
                      "expected angular rate (e.g. '10 deg/s' or '0.025 deg/hr'), "
                      "got '0.025 deg/hr/g'"),
    "negative sigma": (GOOD_BLOCK.replace('"0.025 deg/hr"', '"-0.025 deg/hr"'),
                       "block 1 (gyro_drift).sigma", "x", "sigma must be >= 0"),
    "coupling to a state that does not exist": (
        GOOD_BLOCK.replace('z = "0.18 deg/hr" }', 'z = "0.18 deg/hr", w = "1 deg/hr" }'),
        "block 1 (gyro_drift).sigma", "w", "unknown key; expected one of x, y, z"),
    "duplicated names": (GOOD_BLOCK + GOOD_BLOCK, None, "gyro_drift", "duplicated block name"),
    "unknown block type": (GOOD_BLOCK.replace('type = "gyro_drift"', 'type = "gyro_drfit"'),
                           "block 1", "type", "unknown block type 'gyro_drfit'"),
    "missing sigma": (GOOD_BLOCK.replace(', z = "0.18 deg/hr"', ""),
                      "block 1 (gyro_drift).sigma", "z", "missing"),
    "noise for a markov state": ("""
[[block]]
name = "gravity"
type = "gravity"
sigma = { deflection_e = "26 micro-g", deflection_n = "17 micro-g", anomaly = "35 micro-g" }
correlation_distance = { deflection_e = "10 nmi", deflection_n = "10 nmi", anomaly = "60 nmi" }
noise = { anomaly = "1 micro-g^2/s" }
""", "block 1 (gravity).noise", "anomaly", "follows from its sigma"),
    "markov without correlation": ("""
[[block]]
name = "gravity"
type = "gravity"
sigma = { deflection_e = "26 micro-g", deflection_n = "17 micro-g", anomaly = "35 micro-g" }
""", "block 1 (gravity)", "gravity.deflection_e", "exactly one of a correlation distance"),
    "micrograms": (GOOD_BLOCK + """
[[block]]
name = "accel_bias"
type = "accel_bias"
sigma = { x = "30 ug", y = "20 micro-g", z = "20 micro-g" }
""", "block 2 (accel_bias).sigma", "x", "'ug' is the microgram"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_model_files_name_file_and_key(tmp_path, case):
    text, where, key, detail = BAD[case]
    path = tmp_path / "model.toml"
    path.write_text(HEAD + textwrap.dedent(text))
    with pytest.raises(InputError) as info:
        load_model(path)
    message = str(info.value)
    assert str(path) in message
    if where:
        assert where in message
    assert f"key {key!r}" in message
    assert detail in message


def test_a_good_small_model_file_loads(tmp_path):
    path = tmp_path / "model.toml"
    path.write_text(HEAD + GOOD_BLOCK)
    model = load_model(path)
    assert model.layout.names[9:] == ("gyro_drift.x", "gyro_drift.y", "gyro_drift.z")
    assert model.groups()["g-insensitive gyro drift (random walk)"] == model.layout.names[9:]
