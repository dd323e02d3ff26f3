"""The suite exercises the installed package, and the layering holds."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import covins
import covins.montecarlo
import covins.reports

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(os.environ.get("COVINS_DEV_EDITABLE") == "1",
                    reason="developer's editable install")
def test_tests_import_the_installed_package_not_the_checkout():
    sources = [REPO / "covins", REPO / "montecarlo", REPO / "reports"]
    for module in (covins, covins.montecarlo, covins.reports):
        path = Path(module.__file__).resolve()
        assert not any(src in path.parents for src in sources), \
            f"{module.__name__} imported from the source tree: {path}"
        assert "site-packages" in path.parts, path


def test_montecarlo_and_reports_install_under_covins():
    assert covins.montecarlo.__name__ == "covins.montecarlo"
    assert covins.reports.__name__ == "covins.reports"


def test_importing_covins_does_not_import_matplotlib_or_the_upper_layers():
    code = ("import sys, covins, covins.profile, covins.units, covins.earth; "
            "bad = [m for m in ('matplotlib', 'covins.reports', 'covins.montecarlo', 'covins.cli')"
            " if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_linter_contracts_hold():
    """The layering contracts in pyproject.toml (STYLE.md habit 1)."""
    lint = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    if lint is None:
        pytest.skip("import-linter not installed")
    package = Path(covins.__file__).parent
    if package not in Path(covins.reports.__file__).parents:
        pytest.skip("editable install: covins.reports is mapped from another folder, "
                    "which import-linter cannot walk")
    result = subprocess.run([lint, str(REPO / "pyproject.toml")],
                            capture_output=True, text=True, cwd=Path(sys.executable).parent)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ci_runs_the_readme_test_command():
    """README keeps two set-up commands; .ci/run runs the second one verbatim."""
    readme = (REPO / "README.md").read_text()
    commands = re.findall(r"```sh\n(.*?)\n```", readme, flags=re.S)
    setup = [c for c in commands if c.startswith("python3 -m venv")]
    assert len(setup) == 2, setup
    ci = (REPO / ".ci" / "run").read_text()
    assert setup[1] in ci


def test_readme_main_command_builds_the_c130a_study_into_its_default_folder():
    """The first set-up command installs and runs `covins study c130a`; the folder the
    README names is the command's default, and the README's command regenerates the
    rendered copy kept in docs/c130a-study/."""
    from covins.cli import build_parser

    readme = (REPO / "README.md").read_text()
    commands = re.findall(r"```sh\n(.*?)\n```", readme, flags=re.S)
    setup = [c for c in commands if c.startswith("python3 -m venv")]
    assert setup[0] == ("python3 -m venv .venv && .venv/bin/pip install -q . && "
                        ".venv/bin/covins study c130a")
    default = build_parser().parse_args(["study", "c130a"]).out
    assert f"`{default}/`" in readme
    assert "covins study c130a --out docs/c130a-study" in commands
    for name in ("report.md", "report.html", "summary.json"):
        assert (REPO / "docs" / "c130a-study" / name).is_file(), name


def test_quickstart_example_runs():
    result = subprocess.run([sys.executable, str(REPO / "examples" / "quickstart.py")],
                            capture_output=True, text=True, cwd=Path(sys.executable).parent)
    assert result.returncode == 0, result.stderr
    assert "CEP after 8.04 h" in result.stdout
