"""Studies, the `covins run` command, sensitivities and budget allocation.

References: the linearity of output variances in independent source
variances (exact what-if by re-propagating a rescaled model); the closed-form
optimum of max sum log v subject to one linear constraint (equal variance
shares, Boyd and Vandenberghe, Convex Optimization, 5.2.4 type water-filling
with equal weights); the CEP of a bivariate Gaussian by one-dimensional
quadrature of the conditional probability (scipy.integrate.quad), a different
formula from the polar integral in the code.
"""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np
import pytest
from scipy import integrate, stats

from covins.cli import main
from covins.covariance.outputs import circular_error_probable, output_sigma
from covins.covariance.propagate import propagate
from covins.covariance.sensitivity import Requirement, allocate
from covins.errors import InputError
from covins.study import load_study, run_study, study_from_dict

SHORT = {"study": {"name": "short", "model": "sign3", "mission": "c130a", "step": "60 s",
                   "outputs": ["north_nm", "east_nm", "radial_nm", "cep_nm", "alt_ft",
                               "vel_n_fps", "azimuth_arcmin", "state:gyro_drift.x"]},
         "mission": {"alignment_heading": "315 deg"}}


@pytest.fixture(scope="module")
def short_run():
    return run_study(study_from_dict(SHORT))


def cep_by_quadrature(s1: float, s2: float) -> float:
    """CEP from P(c) = int_{-c}^{c} N(x; s1) [2 Phi(sqrt(c^2 - x^2) / s2) - 1] dx = 1/2."""
    def inside(c):
        f = lambda x: stats.norm.pdf(x, scale=s1) * (2 * stats.norm.cdf(
            math.sqrt(max(c * c - x * x, 0.0)) / s2) - 1)
        return integrate.quad(f, -c, c, epsabs=1e-14, epsrel=1e-13)[0] - 0.5
    from scipy.optimize import brentq
    return brentq(inside, 0.1 * s2, 3 * s1, xtol=1e-14)


@pytest.mark.parametrize("ratio", [1.0, 0.8, 0.5, 0.2, 0.05])
def test_cep_matches_an_independent_quadrature(ratio):
    rot = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    cov = rot @ np.diag([4.0, 4.0 * ratio**2]) @ rot.T
    assert circular_error_probable(cov) == pytest.approx(cep_by_quadrature(2.0, 2.0 * ratio),
                                                         rel=1e-9)


def test_cep_of_a_circular_error_is_1_1774_sigma():
    assert circular_error_probable(np.eye(2) * 9.0) == pytest.approx(3 * math.sqrt(2 * math.log(2)),
                                                                     rel=1e-12)


def test_budget_squares_add_up_to_the_total_sigma(short_run):
    for name in ("north_nm", "east_nm", "radial_nm", "alt_ft", "vel_n_fps", "azimuth_arcmin",
                 "state:gyro_drift.x"):
        parts = np.array([v[name] for v in short_run.budget.values()])
        assert math.sqrt(np.sum(parts**2)) == pytest.approx(short_run.final[name], rel=1e-10)
        groups = np.array([v[name] for v in short_run.group_budget.values()])
        assert math.sqrt(np.sum(groups**2)) == pytest.approx(short_run.final[name], rel=1e-10)


def test_elasticities_are_variance_shares_and_sum_to_one(short_run):
    for name in ("north_nm", "alt_ft"):
        e = np.array([short_run.elasticity[s][name] for s in short_run.budget])
        b = np.array([short_run.budget[s][name] for s in short_run.budget])
        assert e.sum() == pytest.approx(1.0, rel=1e-10)
        assert np.allclose(e, b**2 / short_run.final[name] ** 2, rtol=1e-10, atol=1e-15)
    # CEP is homogeneous of degree 1 in the sigmas: elasticities sum to 1 too
    e = np.array([short_run.elasticity[s]["cep_nm"] for s in short_run.budget])
    assert e.sum() == pytest.approx(1.0, rel=1e-6)


def test_elasticity_of_an_output_no_source_reaches_is_nan_without_a_warning():
    """At rest without vibration, from zero errors, the g^2 terms see only the
    vertical g (their products need two axes): every output is zero and its
    logarithm has no derivative."""
    import warnings

    study = load_study("vibration-15min", ['vibration.model="none"'])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = run_study(study)
    assert all(math.isnan(result.elasticity[s][name]) and result.final[name] == 0.0
               for s in result.elasticity for name in study.outputs)


@pytest.mark.parametrize("source, scale", [("gyro_drift.z", 2.0), ("accel_bias", 0.5),
                                           ("gravity", 2.0)])
def test_what_if_equals_re_propagating_a_rescaled_model(short_run, source, scale):
    """Exact by linearity; the reference re-runs the propagation with the model rescaled."""
    study = short_run.study
    rescaled = study.model.scaled({source: scale})
    again = propagate(rescaled, study.flight, study.times, max_step=study.max_step,
                      max_angle=study.max_angle, budget=False)
    res = short_run.result
    members = [j for j, s in enumerate(res.sources)
               if s.state == source or s.group == source or s.state.startswith(source + ".")]
    v = np.ones(len(res.sources))
    v[members] = scale**2
    from covins.covariance.sensitivity import _output_from
    for name in ("north_nm", "cep_nm", "alt_ft"):
        predicted = _output_from(res, name, -1, v)
        assert predicted == pytest.approx(output_sigma(again, name)[-1], rel=1e-9)


def test_allocation_with_one_linear_requirement_is_the_water_filling_closed_form(short_run):
    """max sum log v s.t. sum_j v_j a_j <= L^2, lo <= v_j <= hi: by the KKT
    conditions v_j = clip(1 / (lambda a_j), lo, hi), lambda set by the budget
    (a one-dimensional root, solved here independently of cvxpy)."""
    from scipy.optimize import brentq

    from covins.covariance.outputs import output_budget

    res = short_run.result
    total = output_sigma(res, "alt_ft")[-1]
    limit = 0.5 * total
    lo, hi = 1e-2**2, 1e2**2
    alloc = allocate(res, [Requirement("alt_ft", limit)])
    a = output_budget(res, "alt_ft") ** 2

    def v_of(lam):
        with np.errstate(divide="ignore", over="ignore"):
            return np.clip(1.0 / (lam * a), lo, hi)       # a_j = 0: at the upper bound

    lam = math.exp(brentq(lambda x: v_of(math.exp(x)) @ a - limit**2, -200, 200, xtol=1e-14))
    v = v_of(lam)
    assert alloc.outputs["alt_ft"] == pytest.approx(limit, rel=1e-6)
    # sources that matter (not at a bound) get equal variance shares 1 / lambda
    free = (v > lo * 1.01) & (v < hi * 0.99)
    assert free.sum() >= 2
    assert np.allclose(alloc.scale[free] ** 2, v[free], rtol=1e-4)
    assert np.allclose(alloc.scale[~free] ** 2, v[~free], rtol=1e-3)


def test_allocation_meets_a_cep_rate_requirement_conservatively(short_run):
    res = short_run.result
    limit = 1852.0 / 3600.0  # 1 nmi/hr in m/s
    alloc = allocate(res, [Requirement("cep_rate_nmph", limit), Requirement("alt_ft", 30.48)])
    assert alloc.conservative
    assert alloc.outputs["cep_rate_nmph"] <= limit * (1 + 1e-6)
    assert alloc.outputs["alt_ft"] <= 30.48 * (1 + 1e-6)


def test_an_impossible_requirement_is_a_clear_error(short_run):
    res = short_run.result
    with pytest.raises(InputError, match="no allocation meets the requirements"):
        allocate(res, [Requirement("alt_ft", 1e-3)], fixed=("baro",))


# -- the command ----------------------------------------------------------------------

def test_run_command_writes_sigma_budget_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "c130a-total", "--out", str(out), "--json",
                 "--set", 'study.step="600 s"', "--set", 'mission.alignment_heading="315 deg"']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["final_time_s"] == 28950.5
    assert set(summary) >= {"final_time_s", "outputs", "budget", "elapsed_s"}
    header = (out / "sigma.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time_s" and "cep_nm" in header
    rows = (out / "budget.csv").read_text().splitlines()
    assert rows[0].startswith("source,group,north_nm")
    assert rows[-1].startswith("total,")
    assert len(rows) == 2 + len(summary["budget"])
    total = dict(zip(rows[0].split(","), rows[-1].split(",")))
    assert float(total["alt_ft"]) == pytest.approx(summary["outputs"]["alt_ft"], rel=1e-9)


def test_budget_total_row_is_the_sigma_at_the_budget_time(tmp_path, capsys):
    """With budget_at before the end, budget.csv's total row is the sigma at
    that time: the root sum of squares of the rows above it (independent
    sources add in variance), not the end-of-flight sigma."""
    out = tmp_path / "early"
    assert main(["run", "c130a-total", "--out", str(out), "--json", "--set", 'study.step="600 s"',
                 "--set", 'study.budget_at="3600 s"']) == 0
    summary = json.loads(capsys.readouterr().out)
    rows = [r.split(",") for r in (out / "budget.csv").read_text().splitlines()]
    col = rows[0].index("alt_ft")
    rss = math.sqrt(sum(float(r[col]) ** 2 for r in rows[1:-1]))
    assert float(rows[-1][col]) == pytest.approx(rss, rel=1e-9)
    assert float(rows[-1][col]) == pytest.approx(summary["budget_total"]["alt_ft"], rel=1e-9)
    assert abs(summary["budget_total"]["alt_ft"] / summary["outputs"]["alt_ft"] - 1) > 0.1


def test_set_overrides_any_key():
    study = load_study("c130a-total", ['study.step="300 s"', 'sources.off=["gravity"]',
                                      'mission.alignment_heading="45 deg"'])
    assert np.all(np.diff(study.times) <= 300 + 1e-9)
    assert study.model.layout.state("gravity.anomaly").sigma0 == 0
    assert study.model.alignment.heading == pytest.approx(math.radians(45))


BAD_STUDIES = {
    "unknown output": ('outputs = ["cep_km"]', "[study]", "outputs", "unknown output 'cep_km'"),
    "unknown model": ('model = "sign4"', "[study]", "model", "cannot load model"),
    "unknown source": ('[sources]\noff = ["gyro_dirft"]', "[sources]", "gyro_dirft",
                       "no source, block or group named 'gyro_dirft'"),
    "non-increasing times": ('at = ["600 s", "300 s"]', "[study]", "at", "must be increasing"),
    "unit that does not fit": ('step = "1 ft"', "[study]", "step", "expected time"),
    "unknown table": ("[plots]\nx = 1", None, "plots", "unknown table"),
}


@pytest.mark.parametrize("case", BAD_STUDIES)
def test_bad_studies_name_file_and_key_and_write_nothing(tmp_path, capsys, case):
    line, where, key, detail = BAD_STUDIES[case]
    head = {"model": 'model = "sign3"', "mission": 'mission = "c130a"'}
    body = ["[study]", 'name = "bad"'] + ([] if line.startswith("step") else ['step = "600 s"'])
    if line.startswith("model"):
        body.append(line)
        body.append(head["mission"])
    elif line.startswith("["):
        body += [head["model"], head["mission"], "", line]
    else:
        body += [head["model"], head["mission"], line]
    path = tmp_path / "study.toml"
    path.write_text("\n".join(body) + "\n")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and detail in err and f"key {key!r}" in err
    if where:
        assert where in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.toml"]


def test_impossible_requirement_in_a_study_writes_nothing(tmp_path, capsys):
    path = tmp_path / "req.toml"
    path.write_text(textwrap.dedent("""
        [study]
        name = "req"
        model = "sign3"
        mission = "c130a"
        step = "600 s"
        outputs = ["alt_ft"]

        [[requirement]]
        output = "alt_ft"
        max = "0.001 ft"

        [allocation]
        fixed = ["baro"]
    """))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "no allocation meets the requirements" in capsys.readouterr().err
    assert not out.exists()


def test_pinson_validation_runs_as_a_study(tmp_path):
    out = tmp_path / "pv"
    assert main(["run", "pinson-validation", "--out", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == ["responses_baro-damped_vertical.csv", "responses_free_inertial.csv"]
