"""Vibration phases for the sinusoidal series: random, coherent across axes, or fixed.

The environment (:class:`covins.vibration.ToneEnvironment`) gives, per pair of
sensor axes (y, z), (x, z), (x, y), a coherence gamma and a relative phase
theta: with random phases the phase difference d = alpha_a - alpha_b of the
pair at every harmonic is wrapped-normal about theta with mean resultant
length gamma, so that (the moments the covariance uses,
:func:`covins.vibration.rectification.mean_square_products`)

    E[e^{j d}] = gamma e^{j theta},    E[e^{2 j d}] = gamma^4 e^{2 j theta}.

Realisation, independently at every harmonic i: the axes are grouped into
clusters joined by pairs with gamma > 0; each cluster has its own uniform
phase u_i, and its axes the phases

    alpha_ai = u_i + beta_a + p_a . w_i,    w_i ~ N(0, I_2),

with beta_a fixed offsets and p_a points in the plane. Then d is normal
(before wrapping) with mean beta_a - beta_b and variance |p_a - p_b|^2, so it
is wrapped-normal with gamma = exp(-|p_a - p_b|^2 / 2): the points sit at
the distances s_ab = sqrt(-2 ln gamma_ab). This is possible exactly when

- the three distances satisfy the triangle inequality (a pair with
  gamma = 0 has an infinite distance, so two coherent pairs sharing an axis
  force the third to be coherent too), and
- in a cluster of three, the relative phases close: theta_xy = theta_xz -
  theta_yz (mod 2 pi), since d_xy = d_xz - d_yz.

Other combinations cannot be realised by jointly Gaussian offsets about a
common phase and are refused with an error naming the pairs. Independent
axes (every gamma = 0, the seed's assumption) draw the 3 x K phases
uniformly, as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from covins.errors import InputError

__all__ = ["PhaseModel", "phase_model"]

#: the pairs of the environment's coherence, (y, z), (x, z), (x, y)
_PAIRS = ((1, 2), (0, 2), (0, 1))
_AXES = "xyz"


@dataclass(frozen=True)
class PhaseModel:
    """How one run draws its phases (3, K), rad.

    Attributes
    ----------
    tones : int
        K, the number of tones per axis.
    fixed : ndarray (3, K) or None
        The phases of every run (fixed phases), else None.
    clusters : tuple of tuples of int
        Axes sharing a common uniform phase per harmonic (random phases).
    offsets : ndarray (3,)
        beta_a, rad.
    points : ndarray (3, 2)
        p_a: the Gaussian offsets are p_a . w with w ~ N(0, I_2).
    """

    tones: int
    fixed: np.ndarray | None = None
    clusters: tuple[tuple[int, ...], ...] = ((0,), (1,), (2,))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(3))
    points: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))

    @property
    def independent(self) -> bool:
        return self.fixed is None and len(self.clusters) == 3

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """The phases (3, K) of one run, from the run's own stream."""
        if self.fixed is not None:
            return self.fixed.copy()
        K = self.tones
        if self.independent:
            return rng.uniform(0.0, 2 * np.pi, (3, K))
        out = np.empty((3, K))
        for cluster in self.clusters:
            u = rng.uniform(0.0, 2 * np.pi, K)
            if len(cluster) == 1:
                out[cluster[0]] = u
                continue
            w = rng.standard_normal((2, K))
            for a in cluster:
                out[a] = u + self.offsets[a] + self.points[a] @ w
        return out


def phase_model(env, phases: str = "uniform") -> PhaseModel:
    """The phase model of an environment for ``phases`` = fixed, uniform or diffusing.

    Fixed: the environment's phases for every run. Uniform or diffusing: the
    initial phases random with the environment's cross-axis coherence (the
    module docstring); diffusing phases then wander independently per axis.
    """
    K = int(np.size(env.frequency))
    if phases == "fixed":
        if env.phase is None:
            raise InputError("fixed vibration phases need the environment's phases "
                             "(phase_x, phase_y, phase_z, or the study's phase_seed)",
                             key="phases")
        return PhaseModel(K, fixed=np.array(env.phase, dtype=float))
    if phases not in ("uniform", "diffusing"):
        raise InputError(f"vibration phases must be fixed, uniform or diffusing (got {phases!r})",
                         key="phases")
    gamma = np.asarray(env.coherence, dtype=float)
    theta = np.asarray(env.relative_phase, dtype=float)
    if not np.any(gamma > 0):
        return PhaseModel(K)
    dist = np.full((3, 3), np.inf)
    np.fill_diagonal(dist, 0.0)
    rel = np.zeros((3, 3))          # rel[a, b]: the mean of alpha_a - alpha_b
    for k, (a, b) in enumerate(_PAIRS):
        if gamma[k] > 0:
            dist[a, b] = dist[b, a] = math.sqrt(-2.0 * math.log(min(gamma[k], 1.0)))
            rel[a, b], rel[b, a] = theta[k], -theta[k]
    clusters = _clusters(gamma)
    offsets = np.zeros(3)
    points = np.zeros((3, 2))
    for cluster in clusters:
        if len(cluster) == 2:
            a, b = cluster
            offsets[b] = -rel[a, b]
            points[b] = (dist[a, b], 0.0)
        elif len(cluster) == 3:
            _check_triangle(gamma, dist)
            _check_closure(theta)
            offsets = np.array([theta[1], theta[0], 0.0])   # beta_x = theta_xz, beta_y = theta_yz
            points = _triangle(dist)
    return PhaseModel(K, None, tuple(clusters), offsets, points)


def _clusters(gamma) -> list[tuple[int, ...]]:
    """Axes joined by coherent pairs, in axis order."""
    parent = [0, 1, 2]

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    for k, (a, b) in enumerate(_PAIRS):
        if gamma[k] > 0:
            parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for a in range(3):
        groups.setdefault(root(a), []).append(a)
    return sorted((tuple(g) for g in groups.values()), key=lambda g: g[0])


def _pair_name(k: int) -> str:
    a, b = _PAIRS[k]
    return f"({_AXES[a]}, {_AXES[b]})"


def _check_triangle(gamma, dist) -> None:
    s = np.array([dist[a, b] for a, b in _PAIRS])
    k = int(np.argmax(s))
    others = [j for j in range(3) if j != k]
    if not s[k] <= s[others[0]] + s[others[1]] + 1e-12:
        values = ", ".join(f"{_pair_name(j)} = {gamma[j]:g}" for j in range(3))
        raise InputError(
            f"the cross-axis coherences {values} cannot be realised with wrapped-normal phase "
            "differences (a common phase per harmonic plus jointly Gaussian offsets per axis): "
            "the distances sqrt(-2 ln gamma) of the three pairs must satisfy the triangle "
            f"inequality, and {_pair_name(k)} is too weakly coherent for the other two "
            "(two coherent pairs sharing an axis make the third pair coherent too)",
            key="coherence")


def _check_closure(theta) -> None:
    """theta_xy = theta_xz - theta_yz (mod 2 pi) for three coherent axes."""
    miss = (theta[2] - (theta[1] - theta[0]) + math.pi) % (2 * math.pi) - math.pi
    if abs(miss) > 1e-9:
        deg = [math.degrees(t) for t in theta]
        raise InputError(
            "the relative phases of three coherent axes must close: the (x, y) phase must "
            "equal the (x, z) phase minus the (y, z) phase (mod 360 deg), since "
            f"alpha_x - alpha_y = (alpha_x - alpha_z) - (alpha_y - alpha_z); got (y, z) "
            f"{deg[0]:g} deg, (x, z) {deg[1]:g} deg, (x, y) {deg[2]:g} deg "
            f"(expected {math.degrees(theta[1] - theta[0]):g} deg)", key="relative_phase")


def _triangle(dist) -> np.ndarray:
    """Points p_x, p_y, p_z in the plane at the given pairwise distances."""
    pairs = [(0, 1), (0, 2), (1, 2)]
    a, b = max(pairs, key=lambda p: dist[p])
    c = 3 - a - b
    points = np.zeros((3, 2))
    base = dist[a, b]
    if base == 0.0:
        return points
    points[b] = (base, 0.0)
    x = (dist[a, c] ** 2 - dist[b, c] ** 2 + base**2) / (2 * base)
    points[c] = (x, math.sqrt(max(dist[a, c] ** 2 - x**2, 0.0)))
    return points
