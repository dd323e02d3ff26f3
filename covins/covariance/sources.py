"""Independent error sources of a model: initial conditions and noises.

Every source is independent of every other, so each contributes its own
covariance and the total is their sum (error budget by linearity):

- an *initial* source is one state's initial value (sigma0 > 0). With a
  ground alignment it also sets the initial tilts through the alignment map T
  (x0 = T x_o), so its initial covariance is sigma0^2 t t' with t = T e_j;
- a *noise* source is the white noise driving one random-walk or Markov state,
  or a ``white`` state (a white noise entering the core through its column).

The initial tilts themselves are not sources when the model is aligned.

A block marked ``one_source`` (the sculling eigenstates) is one *block*
source instead: all its states' initial values and noises together. Its
states are driven by nothing else, so its share of their variances is their
whole variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covins.models.model import ErrorModel

__all__ = ["Source", "model_sources", "has_noise"]


@dataclass(frozen=True)
class Source:
    """One independent source.

    Attributes
    ----------
    name : str
        ``"<state> initial"``, ``"<state> noise"`` or, for a block source,
        the block's name.
    state : str
        The state it belongs to (a block source: its block's first state).
    kind : str
        ``"initial"``, ``"noise"`` or ``"block"``.
    group : str
        The budget group (from the model file).
    index : int
        Position of the state in the layout (a block source: of its first state).
    size : int
        Number of states it drives: 1, or the block's states, which follow
        ``index`` in the layout.
    """

    name: str
    state: str
    kind: str
    group: str
    index: int
    size: int = 1

    def drives(self, k: int) -> bool:
        """Whether layout state k is this source's own."""
        return self.index <= k < self.index + self.size


def model_sources(model: ErrorModel, tilts_are_sources: bool) -> tuple[Source, ...]:
    """All sources of a model with nonzero strength, in layout order."""
    group_of = {name: group for group, names in model.groups().items() for name in names}
    whole = {b.states[0].name: b for b in model.blocks if b.one_source}
    inside = {s.name for b in whole.values() for s in b.states}
    out = []
    for k, state in enumerate(model.layout.states):
        if state.name in whole:
            block = whole[state.name]
            out.append(Source(block.name, state.name, "block", block.group, k,
                              len(block.states)))
        if state.name in inside:
            continue
        is_tilt = state.name.startswith("core.tilt_")
        if state.sigma0 > 0 and (tilts_are_sources or not is_tilt):
            out.append(Source(f"{state.name} initial", state.name, "initial",
                              group_of[state.name], k))
        if has_noise(state):
            out.append(Source(f"{state.name} noise", state.name, "noise",
                              group_of[state.name], k))
    return tuple(out)


def has_noise(state) -> bool:
    """Whether a state is driven by a white noise (a random walk or white state
    with a noise density, a Markov state with a sigma)."""
    return (state.kind in ("random_walk", "white") and state.noise > 0
            or state.kind == "markov" and state.sigma0 > 0)


def source_groups(sources) -> dict[str, np.ndarray]:
    """Group name -> indices of its sources, in first-seen order."""
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(sources):
        groups.setdefault(s.group, []).append(i)
    return {g: np.array(v) for g, v in groups.items()}
