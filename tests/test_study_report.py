"""`covins study c130a`: the seed's chapter IV as one report (reports/c130a_study.py).

A quick variant (shortened C-130A flight, 4 runs per Monte Carlo, one
process) runs end to end once for the module; the full default run is timed
by hand, never asserted here.
"""

from __future__ import annotations

import io
import json
import math
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from covins.cli import main
from covins.reports.c130a_study import (Sizing, StudyProgress, run_c130a_study,
                                        write_c130a_study)
from covins.reports.document import format_cell

#: The seed's chapter IV, part by part: section title -> what its seed reference names.
EXPECTED_SECTIONS = {
    "Core validation: responses to single initial errors": "Figs. 10-15",
    "Vibration only, 15 minutes at rest": "Table 11",
    "The whole flight: all sources against vibration alone": "Figs. 26-37",
    "Error budget at the end of the cruise leg and of the flight": "Figs. 26-37",
    "Monte Carlo cross-check of the total": "Figs. 26-37",
}
#: The seed's Table 11, as printed (ft).
SEED_TABLE_11 = {"Fontana": 0.2286, "sinusoidal series": 0.0996, "integrated effect": 0.0350}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The quick study, computed once, and its report folder."""
    stream = io.StringIO()
    progress = StudyProgress(stream)
    study = run_c130a_study(Sizing(runs=4, seed=3, executor="local:1", quick=True), progress)
    folder = write_c130a_study(study, tmp_path_factory.mktemp("study") / "c130a", progress)
    return study, folder, stream.getvalue()


def _tables(markdown: str) -> dict[str, list[dict[str, str]]]:
    """Markdown tables of the report: title -> rows as {column: cell}."""
    tables, lines = {}, markdown.splitlines()
    for k, line in enumerate(lines):
        m = re.match(r"\*\*Table \d+: (.*)\*\*$", line)
        if not m:
            continue
        header = _cells(lines[k + 2])
        rows, j = [], k + 4
        while j < len(lines) and lines[j].startswith("|"):
            rows.append(dict(zip(header, _cells(lines[j]))))
            j += 1
        tables[m.group(1)] = rows
    return tables


def _cells(line: str) -> list[str]:
    parts = re.split(r"(?<!\\)\|", line.strip())[1:-1]
    return [p.strip().replace("\\|", "|").replace("\\\\", "\\") for p in parts]


def _table(tables, prefix: str) -> list[dict[str, str]]:
    found = [rows for title, rows in tables.items() if title.startswith(prefix)]
    assert len(found) == 1, (prefix, list(tables))
    return found[0]


def test_quick_study_report_has_every_seed_part_with_its_seed_reference(quick):
    _, folder, _ = quick
    md = (folder / "report.md").read_text()
    html = (folder / "report.html").read_text()
    for title, ref in EXPECTED_SECTIONS.items():
        m = re.search(rf"^## {re.escape(title)}\n\n\*Seed: (.*)\*$", md, flags=re.M)
        assert m, f"section {title!r} missing or without its seed reference"
        assert ref in m.group(1), (title, m.group(1))
        assert f"<h2>{title}</h2>" in html
    for seed_figure in ("Figs. 10, 11", "Fig. 12", "Fig. 13", "Figs. 14, 15"):
        assert re.search(rf"^\*Figure \d+: Seed {re.escape(seed_figure)}:", md, flags=re.M), \
            seed_figure
    for fig in re.findall(r"\(figures/([^)]+\.png)\)", md):
        png = folder / "figures" / fig
        assert png.is_file() and png.stat().st_size > 5000, png
        assert f'data-name="{fig[:-4]}"' in html
    assert {"report.md", "report.html", "summary.json", "figures"} <= {
        p.name for p in folder.iterdir()}


def test_report_numbers_equal_the_summary_json_numbers(quick):
    _, folder, _ = quick
    numbers = json.loads((folder / "summary.json").read_text())
    tables = _tables((folder / "report.md").read_text())

    vib = numbers["vibration_15min"]
    table = _table(tables, "RSS (drms) position error after 15 min")
    rss = {r["method"]: r["RSS position error (ft)"] for r in table if r["by"] == "covins"}
    for phases in ("fixed", "uniform", "diffusing"):
        assert rss[f"exact covariance, {phases} phases"] == format_cell(
            vib["exact"][phases]["radial_ft"])
    series = [v for k, v in rss.items() if k.startswith("sinusoidal-series Monte Carlo")]
    assert series == [format_cell(vib["monte_carlo"]["outputs"]["radial_ft"]["std"])]
    assert any(k.startswith("integrated effect") for k in vib["integrated_effect"])
    for method, value in vib["integrated_effect"].items():
        assert rss[method] == format_cell(value)
    seed = {r["method"]: r["RSS position error (ft)"] for r in table
            if r["by"].startswith("seed")}
    for key, printed in SEED_TABLE_11.items():
        assert [v for k, v in seed.items() if key in k] == [format_cell(printed)], key
    assert len(seed) == len(SEED_TABLE_11)

    flight = numbers["whole_flight"]["outputs"]
    rows = _table(tables, "1-sigma navigation errors at the end of the flight")
    assert [r["output"] for r in rows] == list(flight)
    for r in rows:
        v = flight[r["output"]]
        assert r["all sources"] == format_cell(v["all_sources"])
        assert r["g^2 terms with vibration"] == format_cell(v["g2_with_vibration"])
        assert r["vibration alone"] == format_cell(v["vibration_alone"])
        assert r["orders of magnitude, all / vibration"] == format_cell(
            v["orders_all_vs_vibration"])

    budget = numbers["budget"]
    rows = tables["1-sigma navigation errors"]   # the budget report's summary
    end = next(c for c in rows[0] if c.startswith("at the end"))
    assert {r["output"] for r in rows} == set(budget["outputs"])
    for r in rows:
        assert r[end] == format_cell(budget["outputs"][r["output"]])
    for r in _table(tables, "Budget outputs at the two budget times"):
        assert r["end of the cruise leg"] == format_cell(budget["at_cruise_end"][r["output"]])
        assert r["end of the flight"] == format_cell(budget["outputs"][r["output"]])

    mc = numbers["monte_carlo"]
    rows = _table(tables, f"Covariance against {mc['runs']} Monte Carlo runs")
    for r in rows:
        assert r["sample sigma"] == format_cell(mc["outputs"][r["output"]]["std"])
        assert r["covariance sigma"] == format_cell(mc["outputs"][r["output"]]["cov_sigma"])


def test_budget_is_taken_at_the_end_of_the_cruise_leg_and_of_the_flight(quick):
    """The quick flight: the seed's Table 8 segments 1-10 with the cruise (6) cut to 600 s."""
    _, folder, _ = quick
    budget = json.loads((folder / "summary.json").read_text())["budget"]
    durations = [28.5, 202, 605, 875, 260, 600, 400, 60, 660, 60]
    assert budget["cruise_end_s"] == pytest.approx(sum(durations[:6]))
    assert budget["end_s"] == pytest.approx(sum(durations))
    headings = re.findall(r"^### Error budget at .*$", (folder / "report.md").read_text(),
                          flags=re.M)
    assert len(headings) == 2
    assert f"({budget['cruise_end_s']:.0f} s)" in headings[0]
    assert f"({budget['end_s']:.0f} s)" in headings[1]


def test_orders_of_magnitude_are_log10_of_the_sigma_ratio_and_vibration_is_a_part_of_g2(quick):
    """Vibration alone is a subset of the g^2 run's sources: its variance cannot exceed
    the run's total; the orders are log10(all sources / vibration alone)."""
    _, folder, _ = quick
    flight = json.loads((folder / "summary.json").read_text())["whole_flight"]["outputs"]
    for name, v in flight.items():
        assert 0 < v["vibration_alone"] <= v["g2_with_vibration"] * (1 + 1e-9), name
        assert v["orders_all_vs_vibration"] == pytest.approx(
            math.log10(v["all_sources"] / v["vibration_alone"]), rel=1e-12)
        assert v["orders_all_vs_vibration"] > 2, name   # vibration is negligible in flight


def test_exact_15_minute_vibration_equals_an_independent_run_of_the_study(quick):
    from covins.study import load_study, run_study

    study, _, _ = quick
    for phases in ("uniform", "diffusing"):
        run = run_study(load_study("vibration-15min", [f'vibration.phases="{phases}"']))
        assert study.vibration[phases].final["radial_ft"] == pytest.approx(
            run.final["radial_ft"], rel=1e-12)
    # docs/vibration.md quotes the exact uniform-phase value: 0.248 ft
    assert study.vibration["uniform"].final["radial_ft"] == pytest.approx(0.248, abs=5e-4)


def test_progress_names_every_stage_on_the_stream(quick):
    from covins.reports.c130a_study import STAGES

    _, _, text = quick
    for k, stage in enumerate(STAGES):
        assert f"[{k + 1}/{len(STAGES)}] {stage}" in text
    assert "100 %" in text


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_study_failing_while_writing_leaves_the_previous_report_whole(quick, tmp_path,
                                                                         monkeypatch):
    from matplotlib.figure import Figure

    study, good, _ = quick
    out = tmp_path / "c130a"
    shutil.copytree(good, out)
    before = _snapshot(out)
    saved = Figure.savefig
    calls = []

    def savefig(self, *args, **kwargs):   # interrupted after two figures are on disk
        calls.append(1)
        if len(calls) > 2:
            raise KeyboardInterrupt("interrupted while writing figures")
        return saved(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    with pytest.raises(KeyboardInterrupt):
        write_c130a_study(study, out, StudyProgress(io.StringIO()))
    assert _snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["c130a"]   # no staging left behind


def test_what_a_killed_run_left_is_tidied_and_a_report_moved_aside_is_put_back(quick,
                                                                             tmp_path):
    """SIGKILL cannot be cleaned up after: the next run removes the staging folders of
    dead processes and, if the kill fell between the two renames of the swap, puts the
    previous report back."""
    from covins.reports.c130a_study import recover

    _, good, _ = quick
    dead = 2 ** 22 + 12345          # above Linux's pid_max: no such process
    out = tmp_path / "c130a"
    aside = tmp_path / f".c130a.old-{dead}-0a1b2c3d"
    shutil.copytree(good, aside)    # killed after moving the old report aside
    staging = tmp_path / f".c130a.study-{dead}-x1y2"
    (staging / "report" / "figures").mkdir(parents=True)
    (staging / "report" / "report.md").write_text("half written")
    recover(out)
    assert _snapshot(out) == _snapshot(good)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c130a"]
    shutil.copytree(good, aside)    # killed after the new report was in place
    recover(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c130a"]


def test_a_study_interrupted_while_computing_writes_nothing_and_cleans_up(tmp_path):
    class Interrupt(StudyProgress):
        def stage(self, name):
            super().stage(name)
            if self.stage_index == 2:
                raise KeyboardInterrupt("interrupted")

    before = set(Path(tempfile.gettempdir()).glob("covins-c130a-*"))
    with pytest.raises(KeyboardInterrupt):
        run_c130a_study(Sizing(runs=2, quick=True, executor="local:1"), Interrupt(io.StringIO()))
    assert set(Path(tempfile.gettempdir()).glob("covins-c130a-*")) <= before


@pytest.mark.parametrize("argv, message", [
    (["--runs", "1"], "--runs must be at least 2"),
    (["--seed", "-1"], "--seed must be >= 0"),
])
def test_study_command_refuses_bad_sizes_with_a_clear_error(argv, message, tmp_path, capsys):
    assert main(["study", "c130a", "--out", str(tmp_path / "x")] + argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_study_command_refuses_to_replace_a_folder_holding_other_files(tmp_path, capsys):
    """The report folder is replaced whole: a folder with anything else in it is refused
    before any computing, and left as it was."""
    out = tmp_path / "project"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["study", "c130a", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds files that are not a study report (notes.txt)" in err
    assert (out / "notes.txt").read_text() == "keep me"
    (tmp_path / "file").write_text("x")
    assert main(["study", "c130a", "--out", str(tmp_path / "file")]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="chromium not found (.ci/run installs Debian's chromium)")
def test_study_html_opens_in_headless_chromium_with_every_figure(quick, tmp_path):
    from PIL import Image

    _, folder, _ = quick
    page = folder / "report.html"
    figures = sorted(p.stem for p in (folder / "figures").iterdir())
    base = ["chromium", "--headless", "--no-sandbox", "--disable-gpu"]
    dom = subprocess.run(base + ["--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=180)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert sorted(re.findall(r'<img [^>]*data-name="([^"]+)"', dom.stdout)) == figures
    assert not re.search(r'<img [^>]*src="(?!data:image/png;base64,)', dom.stdout)
    shot = tmp_path / "study.png"
    done = subprocess.run(base + ["--enable-logging=stderr", "--v=0", f"--screenshot={shot}",
                                  "--window-size=1200,2400", page.as_uri()],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    errors = [ln for ln in done.stderr.splitlines()
              if re.search(r"CONSOLE|Uncaught|net::ERR|Not allowed to load", ln)]
    assert not errors, errors
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=int)
    # matplotlib's first colour, tab:blue (31, 119, 180), is only in the figures
    assert (np.abs(pixels - (31, 119, 180)).max(axis=-1) <= 12).sum() > 200
