"""The compiled covariance recursion and noise moments equal their numpy twins (STYLE.md habit 7)."""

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
    """The kernel carries the noise-free sources as factors (L+ = M L), the
    twin in full (P+ = M P M'): the same budget to rounding. Each entry is
    taken relative to the total it is a share of (the state's variance, or
    sqrt(var_lat var_lon)): an entry at 1e-20 of its own source's largest
    (the tilt from an initial north velocity error) is the difference of much
    larger terms and differs at 1e-9 of itself between the two forms, as
    each does from the same recursion in extended precision."""
    twin, kernel = both
    n = twin.core_cov.shape[1]
    total = np.abs(twin.state_var).max(axis=0)
    latlon = np.sqrt(total[0] * total[1])
    scales = {"source_core_var": total[None, None, :n], "source_latlon": latlon,
              "source_own_var": np.abs(twin.source_own_var).max(axis=0, keepdims=True)}
    for name, scale in scales.items():
        a, b = getattr(twin, name), getattr(kernel, name)
        assert np.max(np.abs(a - b) / (scale + 1e-300)) < 1e-12, name


def test_factored_sources_match_the_full_recursion_in_their_own_scale(both):
    """The factored sources against the twin in each entry's own scale
    (its largest over time): within 1e-8 where the twin and an extended-precision
    recursion agree to 1e-9 (measured: 3e-10 kernel, 1e-9 twin, on the
    tilt variance of an initial north velocity error; cov(lat, lon) 9e-12
    apart, each within 1.2e-14 of the extended recursion)."""
    twin, kernel = both
    for name in ("source_core_var", "source_latlon"):
        a, b = getattr(twin, name), getattr(kernel, name)
        scale = np.abs(a).max(axis=0, keepdims=True) + 1e-300
        assert np.max(np.abs(a - b) / scale) < 1e-8, name


def test_compiled_noise_moments_equal_their_numpy_twin():
    """covins.covariance._noise_moments: the kernel (fastmath reassociation)
    and the numpy form give the same q_cs and q_cc to 1e-13 of each array's
    largest entry, with steps whose responses are given (the sub-interval
    forms) and states summed into one slot."""
    from covins.covariance._noise_moments import noise_moments, noise_moments_numpy

    rng = np.random.default_rng(3)
    n, kept, terms, nc, nodes = 40, 8, 10, 9, 7
    w = rng.normal(size=(n, kept, terms, nc))
    coef = rng.normal(size=(n, 3, terms, nodes))
    column = np.array([0, 2, 3, 5, 6, 7])
    group = np.array([0, 1, 1, 2, 0, 2])
    override = np.full(n, -1)
    override[[4, 17, 30]] = np.arange(3)
    c_override = rng.normal(size=(3, column.size, nc, nodes))
    u, v = rng.uniform(size=(2, n, column.size, nodes))
    slot = np.array([0, 1, 2, 2, 2, 3])
    ours = noise_moments(w, column, coef, group, override, c_override, u, v, slot, 4)
    twin = noise_moments_numpy(w, column, coef, group, override, c_override, u, v, slot, 4)
    for a, b in zip(ours, twin):
        assert a.shape == b.shape
        assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max()


def test_source_factors_reproduce_the_initial_covariances_they_factor():
    """covins.covariance._recursion.source_factors: L L' = R R' to rounding for
    roots of rank 1 to 4 (an alignment over 96 headings has such roots), a
    zero row stays exactly zero (a state the source does not reach), and a
    noise, a root of rank above 4 and a zero root take the full recursion
    (rank 0)."""
    from covins.covariance._recursion import source_factors

    rng = np.random.default_rng(5)
    n, K = 10, 96
    roots = np.zeros((7, n, K))
    for i, r in enumerate((1, 2, 3, 4, 6)):
        roots[i] = rng.normal(size=(n, r)) @ rng.normal(size=(r, K))
    roots[1, 4] = 0.0                                  # a row the source does not reach
    roots[2, 7] *= 1e-9                                # a small row in its own directions
    noisy = np.array([False] * 5 + [True, False])
    roots[5] = roots[0]                                # a noise: full recursion
    factor, rank = source_factors(roots, noisy)        # roots[6] = 0: full recursion
    assert rank.tolist() == [1, 2, 3, 4, 0, 0, 0]
    for i in range(4):
        L = factor[i, :, :rank[i]]
        want = roots[i] @ roots[i].T
        scale = np.sqrt(np.outer(np.diag(want), np.diag(want))) + 1e-300
        assert np.max(np.abs(L @ L.T - want) / scale) < 1e-12
    assert np.all(factor[1, 4] == 0.0)
