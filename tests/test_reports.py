"""Reports: the document renderer, the error-budget and Monte Carlo reports.

References: the report's numbers against summary.json (the same result
objects, written by covins.study_export and the mc command), parsed back from
both the Markdown and the HTML; the shares against sigma_i^2 / sum sigma^2
recomputed from summary.json, and the root sum of squares of the budget
against the total, which the propagator computes separately; the horizontal
error density against scipy's Rayleigh and half-normal distributions and,
for an elliptic error, its integral up to the CEP of
covins.covariance.outputs.circular_error_probable (a different method: Newton
on the polar integral) against 1/2; the HTML in a real browser (Debian's
Chromium, headless).
"""

from __future__ import annotations

import base64
import html.parser
import io
import json
import re
import shutil
import subprocess
import textwrap

import numpy as np
import pytest
from scipy import integrate, stats

from covins.cli import main
from covins.covariance.outputs import circular_error_probable
from covins.reports.document import Figure, Section, Table, new_figure, write_report

BASE = """
    [study]
    name = "c130a-short"
    description = "SIGN-III along the C-130A flight, coarse output grid"
    model = "sign3"
    mission = "c130a"
    step = "900 s"
    [mission]
    alignment_heading = "315 deg"
"""
STUDY = BASE + """
    [[requirement]]
    output = "radial_nm"
    max = "40 nmi"
"""

REST = """
    [study]
    name = "rest-short"
    description = "SIGN-III at rest for 15 minutes"
    model = "sign3"
    mission = "rest-35n-15min"
    outputs = ["north_ft", "east_ft", "radial_ft", "alt_ft", "vel_n_fps", "azimuth_arcmin"]
    step = "60 s"
"""


def write_study(folder, text, name):
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.fixture(scope="module")
def budget_run(tmp_path_factory):
    """`covins run --report` on a short C-130A study: (folder, summary.json)."""
    folder = tmp_path_factory.mktemp("budget")
    out = folder / "out"
    assert main(["run", write_study(folder, STUDY, "study"), "--out", str(out),
                 "--report"]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def mc_run(tmp_path_factory):
    """`covins mc --report` on 15 minutes at rest: (folder, summary.json)."""
    folder = tmp_path_factory.mktemp("mc")
    out = folder / "out"
    assert main(["mc", write_study(folder, REST, "rest"), "--runs", "60", "--seed", "4",
                 "--out", str(out), "--executor", "local:1", "--report"]) == 0
    return out, json.loads((out / "summary.json").read_text())


# --- parsing the report back ------------------------------------------------------------

def markdown_tables(text: str) -> dict[str, list[list[str]]]:
    """Table title -> rows of cell texts (the first row the headings)."""
    lines = text.splitlines()
    tables = {}
    for i, line in enumerate(lines):
        m = re.fullmatch(r"\*\*Table \d+: (.*)\*\*", line)
        if not m:
            continue
        assert re.fullmatch(r"\|(-{3}:?\|)+", lines[i + 3]), lines[i + 3]
        rows, j = [], i + 2
        while j < len(lines) and lines[j].startswith("|"):
            if j != i + 3:
                cells = re.split(r"(?<!\\)\|", lines[j].strip())[1:-1]
                rows.append([c.strip().replace("\\|", "|").replace("\\\\", "\\")
                             for c in cells])
            j += 1
        assert m[1] not in tables, f"two tables titled {m[1]!r}"
        tables[m[1]] = rows
    return tables


class _HtmlTables(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.caption, self.rows, self.cell, self.where = {}, None, [], None, None

    def handle_starttag(self, tag, attrs):
        if tag == "caption":
            self.where, self.caption = "caption", ""
        elif tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self.cell = ""

    def handle_endtag(self, tag):
        if tag == "caption":
            self.where = None
        elif tag in ("td", "th"):
            self.rows[-1].append(self.cell.strip())
            self.cell = None
        elif tag == "table":
            title = re.fullmatch(r"Table \d+: (.*)", self.caption)[1]
            assert title not in self.tables
            self.tables[title], self.rows = self.rows, []

    def handle_data(self, data):
        if self.where == "caption":
            self.caption += data
        elif self.cell is not None:
            self.cell += data


def html_tables(text: str) -> dict[str, list[list[str]]]:
    parser = _HtmlTables()
    parser.feed(text)
    return parser.tables


def close(cell: str, value: float, digits: int = 4) -> bool:
    """A cell printed to ``digits`` significant figures represents ``value``."""
    return float(cell) == pytest.approx(value, rel=0.6 * 10.0 ** (1 - digits), abs=1e-300)


def as_dict(rows, key=0):
    head, body = rows[0], rows[1:]
    return {r[key]: dict(zip(head, r)) for r in body}


# --- the error-budget report ---------------------------------------------------------------

def test_report_tables_carry_the_numbers_of_summary_json(budget_run):
    out, info = budget_run
    md = markdown_tables((out / "report" / "report.md").read_text())
    assert html_tables((out / "report" / "report.html").read_text()) == md
    finals = as_dict(md["1-sigma navigation errors"])
    assert set(finals) == set(info["outputs"])
    for name, value in info["outputs"].items():
        assert finals[name]["unit"] == info["units"][name]
        assert close(finals[name][next(c for c in finals[name] if c.startswith("at the end"))],
                     value), name
    when = next(t for t in md if t.startswith("Elasticities at"))[len("Elasticities at "):]
    for name in info["outputs"]:
        for group, members in _members(info).items():
            rows = as_dict(md[f"{name}: sources of {group}"])
            assert set(rows) == set(members)
            for source, row in rows.items():
                assert close(row[md[f"{name}: sources of {group}"][0][1]],
                             info["budget"][source][name]), (name, source)
        title = next(t for t in md if t.endswith(f"({name}) at {when}"))
        groups = as_dict(md[title])
        for group, values in info["group_budget"].items():
            assert close(groups[group][md[title][0][1]], values[name]), (name, group)
        scaled = as_dict(md[f"{name} with one source scaled ({info['units'][name]})"])
        for source, factors in info["what_if"].items():
            unit = info["units"][name]
            assert close(scaled[source][f"x0.5 ({unit})"], factors["x0.5"][name])
            assert close(scaled[source][f"x2 ({unit})"], factors["x2"][name])
    elastic = as_dict(md[f"Elasticities at {when}"])
    elastic |= as_dict(next(md[t] for t in md if t.startswith("Elasticities below")))
    for source, values in info["elasticity"].items():
        for name, value in values.items():
            assert abs(float(elastic[source][name]) - value) <= 6e-4 * abs(value) + 1e-300
    factors = as_dict(md["Allowed factor on each source's sigma"])
    for source, value in info["allocation"]["scale"].items():
        assert close(factors[source]["factor"], value)
    required = as_dict(md["Requirements"])
    assert close(required["radial_nm"]["with the allocation"],
                 info["allocation"]["outputs"]["radial_nm"])
    assert close(required["radial_nm"]["now"], info["outputs"]["radial_nm"])


def _members(info) -> dict[str, list[str]]:
    members = {}
    for source, group in info["groups"].items():
        members.setdefault(group, []).append(source)
    return members


def test_budget_shares_add_up_to_100_percent_and_match_the_budget(budget_run):
    out, info = budget_run
    md = markdown_tables((out / "report" / "report.md").read_text())
    when = next(t for t in md if t.startswith("Elasticities at"))[len("Elasticities at "):]
    checked = 0
    for name, total in info["outputs"].items():
        if name.startswith("cep"):
            continue          # CEP is not additive; its shares are the radial ones
        sigma = {s: v[name] for s, v in info["budget"].items()}
        var = sum(v * v for v in sigma.values())
        # the propagator computes the total apart from the budget: a real check
        assert np.sqrt(var) == pytest.approx(total, rel=1e-6)
        title = next(t for t in md if t.endswith(f"({name}) at {when}"))
        groups = as_dict(md[title])
        shares = {g: float(r["share of variance (%)"]) for g, r in groups.items()
                  if not g.startswith("total")}
        assert sum(shares.values()) == pytest.approx(100.0, abs=0.01)
        for group, members in _members(info).items():
            rows = as_dict(md[f"{name}: sources of {group}"])
            for source in members:
                share = float(rows[source]["share of variance (%)"])
                assert share == pytest.approx(100 * sigma[source] ** 2 / var, rel=6e-4,
                                              abs=1e-12)
            order = [float(rows[s]["share of variance (%)"]) for s in rows]
            assert order == sorted(order, reverse=True)
            assert sum(float(rows[s]["share of variance (%)"]) for s in members) == \
                pytest.approx(shares[group], rel=1e-3, abs=1e-9)
        assert list(shares.values()) == sorted(shares.values(), reverse=True)
        checked += 1
    assert checked >= 8


def test_budget_at_another_time_equals_the_budget_of_a_study_taken_there(tmp_path):
    from covins.reports.budget_report import budget_sections
    from covins.study import load_study, run_study
    from covins.study_export import summary

    path = write_study(tmp_path, BASE, "study")
    at = 5.5 * 3600
    run = run_study(load_study(path))
    there = summary(run_study(load_study(path, [f'study.budget_at="{at} s"'])))
    assert there["budget_time_s"] == at != run.budget_time
    folder = write_report("t", budget_sections(run, ["north_nm", "alt_ft"], budget_times=[at]),
                          tmp_path / "report")
    md = markdown_tables((folder / "report.md").read_text())
    rows = as_dict(md["north_nm: sources of gyro drift"])
    for source, row in rows.items():
        assert close(row["1 sigma (nmi)"], there["budget"][source]["north_nm"])
    title = next(t for t in md if t.startswith("altitude error (alt_ft) at 5.5 h"))
    for group, row in as_dict(md[title]).items():
        if not group.startswith("total"):
            assert close(row["1 sigma (ft)"], there["group_budget"][group]["alt_ft"])


def test_every_figure_has_a_title_axis_labels_with_units_and_a_legend(tmp_path):
    from covins.reports.budget_report import budget_sections
    from covins.study import load_study, run_study

    run = run_study(load_study(write_study(tmp_path, REST, "rest")))
    figures = [b for b in _walk(budget_sections(run)) if isinstance(b, Figure)]
    assert {f.name for f in figures} >= {"sigma_horizontal_position", "variance_shares"}
    for fig in figures:
        _check_figure(fig)
    position = next(f for f in figures if f.name == "sigma_horizontal_position")
    labels = position.figure.axes[0].get_legend_handles_labels()[1]
    assert "circular error probable (CEP)" in labels     # added beside the position errors


def test_state_outputs_are_reported_in_their_units_at_any_budget_time(tmp_path):
    from covins.covariance.outputs import output_sigma
    from covins.reports.budget_report import write_budget_report
    from covins.study import run_study, study_from_dict
    from covins.units import from_si

    run = run_study(study_from_dict({"study": {
        "name": "states", "model": "sign3", "mission": "rest-35n-15min", "step": "60 s",
        "outputs": ["north_ft", "state:gyro_drift.x", "state:accel_bias.x"]}}))
    folder = write_budget_report(run, tmp_path / "report", budget_times=[300.0])
    md = markdown_tables((folder / "report.md").read_text())
    # only gyro drift sources drive the drift state: their root sum of squares at 300 s
    # is the state's total sigma, which the propagator computes apart from the budget
    rows = as_dict(md["state:gyro_drift.x: sources of gyro drift"])
    rss = np.sqrt(sum(float(r["1 sigma (deg/hr)"]) ** 2 for r in rows.values()))
    k = int(np.argmin(np.abs(run.result.time - 300.0)))
    assert rss == pytest.approx(
        from_si(output_sigma(run.result, "state:gyro_drift.x")[k], "deg/hr"), rel=1e-3)
    assert {"sigma_state_gyro_drift.x.png", "sigma_state_accel_bias.x.png"} <= {
        p.name for p in (folder / "figures").iterdir()}


def _walk(blocks):
    for block in blocks:
        yield block
        if isinstance(block, Section):
            yield from _walk(block.blocks)


def _check_figure(fig: Figure) -> None:
    mpl = fig.figure
    axes = [ax for ax in mpl.axes if ax.get_visible()]
    assert axes, fig.name
    assert mpl.get_suptitle() or all(ax.get_title() for ax in axes), fig.name
    legends = [ax.get_legend() for ax in axes if ax.get_legend()] + list(mpl.legends)
    assert legends, f"{fig.name}: no legend"
    for ax in axes:
        assert re.search(r"\(.+\)", ax.get_ylabel()), (fig.name, ax.get_ylabel())
    assert any(re.search(r"\((h|min|s|ft|nmi|ft/s|arcsec|arcmin)\)", ax.get_xlabel())
               for ax in axes), fig.name


# --- the document ---------------------------------------------------------------------------

def _small_report(folder, text="first"):
    fig = new_figure(4, 3)
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [0, 1, 4], label="x^2")
    ax.set(title="t", xlabel="time (s)", ylabel="error (ft)")
    ax.legend()
    sections = [Section("One", [text, Table("numbers", ["a", "b (ft)"], [["p|q", 1.5]]),
                                Figure("square", "a square", fig)]),
                Section("Two", ["<script>alert(1)</script> & **bold**",
                                Section("inner", ["hidden"], folded=True)], seed_ref="Fig. 26")]
    return write_report("Report <test>", sections, folder)


def test_html_escapes_text_folds_sections_and_names_the_seed(tmp_path):
    text = (_small_report(tmp_path / "r") / "report.html").read_text()
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; " \
        "<strong>bold</strong>" in text
    assert re.search(r"<details[^>]*><summary>inner</summary>\s*<p>hidden</p>", text)
    assert "Seed: Fig. 26" in text
    md = (tmp_path / "r" / "report.md").read_text()
    assert markdown_tables(md)["numbers"] == [["a", "b (ft)"], ["p|q", "1.5"]]
    assert "*Seed: Fig. 26*" in md


def test_figures_of_the_same_name_from_combined_sections_get_their_own_files(tmp_path):
    def figure(colour):
        fig = new_figure(3, 2)
        fig.add_subplot().plot([0, 1], [1, 0], color=colour)
        return Figure("curve", f"a {colour} curve", fig)

    folder = write_report("combined", [Section("a", [figure("red")]),
                                       Section("b", [figure("blue")])], tmp_path / "r")
    files = {p.name: p.read_bytes() for p in (folder / "figures").iterdir()}
    assert sorted(files) == ["curve-2.png", "curve.png"] and len(set(files.values())) == 2
    md = (folder / "report.md").read_text()
    assert "](figures/curve.png)" in md and "](figures/curve-2.png)" in md
    text = (folder / "report.html").read_text()
    inlined = dict(zip(re.findall(r'data-name="([^"]+)"', text), _decode_pngs(text)))
    assert {f"{k}.png": v for k, v in inlined.items()} == files


def test_a_table_row_of_the_wrong_length_is_refused_with_its_name():
    with pytest.raises(ValueError, match=r"table 'budget': row 1 has 1 cells, expected 2"):
        Table("budget", ["source", "sigma"], [["a", 1.0], ["b"]])
    with pytest.raises(ValueError, match="figure name 'a b'"):
        Figure("a b", "caption", new_figure())


def test_an_interrupted_write_leaves_the_previous_report_and_no_staging(tmp_path, monkeypatch):
    folder = _small_report(tmp_path / "report")
    before = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}

    def broken(self, *args, **kwargs):
        raise OSError("disk full")

    from matplotlib.figure import Figure as MplFigure

    monkeypatch.setattr(MplFigure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        _small_report(tmp_path / "report", text="second")
    after = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_failed_report_leaves_the_previous_run_folder_as_it_was(budget_run, tmp_path,
                                                                  monkeypatch):
    out, _ = budget_run
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    before = {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    from matplotlib.figure import Figure as MplFigure

    def broken(self, *args, **kwargs):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(MplFigure, "savefig", broken)
    study = write_study(tmp_path, STUDY.replace('"900 s"', '"1800 s"'), "study")
    with pytest.raises(RuntimeError, match="interrupted"):
        main(["run", study, "--out", str(copy), "--report"])
    after = {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "study.toml"]


def test_a_report_replaces_the_old_one_whole(tmp_path):
    folder = _small_report(tmp_path / "report")
    (folder / "figures" / "stale.png").write_bytes(b"old")
    write_report("again", [Section("only", ["text"])], folder)
    assert sorted(p.name for p in folder.rglob("*")) == ["figures", "report.html", "report.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_the_html_is_self_contained(budget_run):
    out, _ = budget_run
    text = (out / "report" / "report.html").read_text()
    assert not re.search(r"https?://", text)
    assert not re.search(r"<(script|link|iframe|object|embed)\b", text)
    assert "url(" not in text and "@import" not in text
    sources = re.findall(r'\bsrc="([^"]*)"', text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    assert len(re.findall(r"\bsrc=", text)) == len(sources)
    files = {p.name: p.read_bytes() for p in (out / "report" / "figures").iterdir()}
    inlined = dict(zip(re.findall(r'data-name="([^"]+)"', text),
                       (base64.b64decode(s.split(",", 1)[1]) for s in sources)))
    assert {f"{k}.png": v for k, v in inlined.items()} == files


def _decode_pngs(text: str) -> list[bytes]:
    return [base64.b64decode(s) for s in re.findall(r'src="data:image/png;base64,([^"]+)"',
                                                    text)]


def _check_png(data: bytes, name: str):
    from PIL import Image

    assert data.startswith(b"\x89PNG\r\n\x1a\n"), name
    Image.open(io.BytesIO(data)).verify()
    image = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    assert image.shape[0] > 100 and image.shape[1] > 100, name
    not_white = np.any(image < 245, axis=-1).mean()
    assert 0.01 < not_white < 0.99, f"{name}: {not_white:.3f} of the pixels drawn"
    return image


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="chromium not found (.ci/run installs Debian's chromium)")
def test_the_html_renders_in_headless_chromium_with_its_figures(budget_run, mc_run, tmp_path):
    for out, _ in (budget_run, mc_run):
        page = out / "report" / "report.html"
        text = page.read_text()
        pngs = _decode_pngs(text)
        assert len(pngs) == len(list((out / "report" / "figures").iterdir())) >= 2
        for k, data in enumerate(pngs):
            _check_png(data, f"{page} image {k}")
        shot = tmp_path / f"{out.parent.name}.png"
        done = subprocess.run(
            ["chromium", "--headless", "--no-sandbox", "--disable-gpu",
             "--enable-logging=stderr", "--v=0", f"--screenshot={shot}",
             "--window-size=1200,3000", page.as_uri()],
            capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, done.stderr[-2000:]
        page_errors = [ln for ln in done.stderr.splitlines()
                       if re.search(r"CONSOLE|Uncaught|net::ERR|Not allowed to load", ln)]
        assert not page_errors, page_errors
        image = _check_png(shot.read_bytes(), str(shot))
        # matplotlib's first colour, tab:blue (31, 119, 180), is only in the figures
        blue = np.all(np.abs(image.astype(int) - (31, 119, 180)) <= 12, axis=-1).sum()
        assert blue > 200, f"{shot}: the figures are not in the rendered page"
        dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                              "--dump-dom", page.as_uri()], capture_output=True, text=True,
                             timeout=180)
        assert dom.returncode == 0
        assert len(re.findall(r"<img\b", dom.stdout)) == len(pngs)


# --- the Monte Carlo report -------------------------------------------------------------------

def test_mc_report_table_carries_the_numbers_of_summary_json(mc_run):
    out, info = mc_run
    md = markdown_tables((out / "report" / "report.md").read_text())
    assert html_tables((out / "report" / "report.html").read_text()) == md
    rows = as_dict(md[f"Covariance against {info['runs']} Monte Carlo runs at the final time"])
    assert set(rows) == set(info["compare"])
    for name, comp in info["compare"].items():
        row, stats_ = rows[name], info["outputs"][name]
        assert row["unit"] == info["units"][name]
        assert close(row["ratio"], comp["ratio"])
        assert close(row["ratio lower"], comp["ratio_ci"][0])
        assert close(row["ratio upper"], comp["ratio_ci"][1])
        assert close(row["sample sigma"], stats_["std"])
        assert close(row["sample mean"], stats_["mean"])
        assert close(row["covariance sigma"], stats_["std"] / comp["ratio"])
        assert row["result"] == ("pass" if comp["pass"] else "FAIL")


def test_mc_figures_show_the_runs_final_values_and_the_table_sigmas(tmp_path):
    from covins.covariance.outputs import output_sigma, resolve
    from covins.covariance.propagate import propagate
    from covins.montecarlo.compare import cross_check, merge
    from covins.montecarlo.runner import McSpec, _prepared, mc_outputs, run_batches
    from covins.reports.mc_report import mc_sections
    from covins.units import from_si

    spec = McSpec(write_study(tmp_path, REST, "rest"), (), 30, 8, 2.0, 60.0, 10)
    study, times = _prepared(spec.study, spec.overrides, spec.step, spec.output_step)
    batches = run_batches(spec, tmp_path / "mc", "local:1")
    names = mc_outputs(study)
    cov = propagate(study.model, study.flight, times, budget=False)
    sigma = np.stack([output_sigma(cov, n) for n in names], -1)
    check = cross_check(merge(batches), names, [resolve(n, study.model).kind for n in names],
                        sigma)
    sections = mc_sections(study, cov, batches, check)
    figures = {b.name: b for b in _walk(sections) if isinstance(b, Figure)}
    for fig in figures.values():
        _check_figure(fig)
    finals = np.concatenate([b.final for b in batches])
    hist_axes = [ax for ax in figures["mc_final_histograms"].figure.axes if ax.get_visible()]
    env_axes = [ax for ax in figures["mc_envelopes"].figure.axes if ax.get_visible()]
    for k, name in enumerate(names):
        unit = resolve(name, study.model).unit
        counts = sum(p.get_height() * p.get_width() for p in hist_axes[k].patches)
        assert counts == pytest.approx(1.0)                   # a density over all runs
        lo, hi = hist_axes[k].patches[0].get_x(), hist_axes[k].patches[-1].get_x() + \
            hist_axes[k].patches[-1].get_width()
        values = from_si(finals[:, k], unit)
        assert lo == pytest.approx(values.min()) and hi == pytest.approx(values.max())
        lines = {ln.get_label(): ln for ln in env_axes[k].lines}
        assert lines["sample sigma"].get_ydata()[-1] == pytest.approx(
            from_si(check[name]["std"], unit))
        assert lines["covariance sigma"].get_ydata()[-1] == pytest.approx(
            from_si(check[name]["cov_sigma"], unit))


def test_horizontal_error_density_is_rayleigh_half_normal_and_holds_half_inside_the_cep():
    from covins.reports.mc_report import horizontal_error_density

    r = np.linspace(0, 40, 201)
    circle = horizontal_error_density(r, np.diag([25.0, 25.0]))
    assert circle == pytest.approx(stats.rayleigh.pdf(r, scale=5.0), rel=1e-12, abs=1e-15)
    line = horizontal_error_density(r[1:], np.diag([25.0, 1e-10]))
    assert line == pytest.approx(stats.halfnorm.pdf(r[1:], scale=5.0), rel=1e-4)
    cov2 = np.array([[36.0, 8.0], [8.0, 9.0]])
    cep = float(circular_error_probable(cov2))
    inside, _ = integrate.quad(lambda x: horizontal_error_density(np.array(x), cov2), 0, cep)
    total, _ = integrate.quad(lambda x: horizontal_error_density(np.array(x), cov2), 0, np.inf)
    assert inside == pytest.approx(0.5, abs=1e-9)
    assert total == pytest.approx(1.0, abs=1e-9)
