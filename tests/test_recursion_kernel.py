"""The compiled covariance recursion equals its numpy twin (STYLE.md habit 7)."""

from __future__ import annotations

import numpy as np
import pytest

from covins.covariance.propagate import propagate
from covins.models import load_model
from covins.profile import fly, load_mission


@pytest.fixture(scope="module")
def both():
    model = load_model("sign3")
    flight = fly(load_mission("c130a"))
    times = np.arange(0.0, 1200.0, 5.0)
    return (propagate(model, flight, times, compiled=False),
            propagate(model, flight, times, compiled=True))


def test_kernel_and_twin_give_the_same_total(both):
    twin, kernel = both
    scale = np.abs(twin.state_var).max(axis=0) + 1e-300
    assert np.max(np.abs(twin.state_var - kernel.state_var) / scale) < 1e-12
    assert np.max(np.abs(twin.core_cov - kernel.core_cov)
                  / (np.abs(twin.core_cov).max(axis=0) + 1e-300)) < 1e-12


def test_kernel_and_twin_give_the_same_budget(both):
    twin, kernel = both
    for name in ("source_core_var", "source_latlon", "source_own_var"):
        a, b = getattr(twin, name), getattr(kernel, name)
        scale = np.abs(a).max(axis=0, keepdims=True) + 1e-300
        assert np.max(np.abs(a - b) / scale) < 1e-12, name
