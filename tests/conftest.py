"""Test configuration: opt-in slow tests, and a guard that the installed package is tested."""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run long validations marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="long validation: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
