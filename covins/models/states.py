"""Named error states and the layout that owns their positions.

No code in covins indexes a state vector by a number it made up: a model's
:class:`StateLayout` gives every state a name (``"gyro_drift.x"``), every
block a slice (``layout["gyro_g2"]``), and the report unit of each state.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError

__all__ = ["STATE_KINDS", "ErrorState", "StateLayout"]

#: constant: x' = 0;  random_walk: x' = w;  markov: x' = -x / tau + w, with
#: tau = d / v (a correlation distance d over the ground speed v) or a fixed time;
#: white: x = w itself, a white noise of intensity ``noise`` entering the core
#: through the state's coupling column (no memory, no variance of its own).
STATE_KINDS = ("constant", "random_walk", "markov", "dynamic", "white")


@dataclass(frozen=True)
class ErrorState:
    """One error state.

    Attributes
    ----------
    name : str
        Unique name, ``block.state`` (e.g. ``"gyro_drift.x"``).
    unit : str
        The unit reports show it in (e.g. ``"deg/hr"``); values are SI inside.
    sigma0 : float
        Initial standard deviation, SI. For a Markov state it is also the
        stationary sigma.
    kind : str
        One of :data:`STATE_KINDS`; ``dynamic`` for the navigation core.
    noise : float
        White-noise spectral density of a random walk, SI units^2 / s; for a
        ``white`` state the intensity q of E[x(t) x(s)] = q delta(t - s), SI units^2 s.
    distance : float
        Correlation distance of a Markov state over ground, m (0: not used).
    time_constant : float
        Correlation time of a Markov state fixed in time, s (0: not used).
    """

    name: str
    unit: str
    sigma0: float
    kind: str = "constant"
    noise: float = 0.0
    distance: float = 0.0
    time_constant: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in STATE_KINDS:
            raise InputError(f"unknown state kind {self.kind!r}; expected one of "
                             f"{', '.join(STATE_KINDS)}", key=self.name)
        for label, value in (("sigma", self.sigma0), ("noise", self.noise),
                             ("correlation distance", self.distance),
                             ("correlation time", self.time_constant)):
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"{label} must be finite and >= 0 (got {value:g})",
                                 key=self.name)
        if self.kind == "markov" and (self.distance > 0) == (self.time_constant > 0):
            raise InputError("a markov state needs exactly one of a correlation distance "
                             "or a correlation time", key=self.name)
        if self.kind == "constant" and self.noise:
            raise InputError("a constant state has no driving noise", key=self.name)
        if self.kind == "white" and self.sigma0:
            raise InputError("a white-noise state has no initial value (sigma must be 0)",
                             key=self.name)


@dataclass(frozen=True)
class StateLayout:
    """Ordered states of a model, grouped in named blocks.

    ``layout["gyro_drift"]`` is the slice of a block, ``layout.index("gyro_drift.x")``
    the position of one state, ``layout.names`` all names in order.
    """

    blocks: tuple[tuple[str, tuple[ErrorState, ...]], ...]

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for block, _ in self.blocks:
            if block in seen:
                raise InputError(f"duplicated block name {block!r}", key=block)
            seen.add(block)
        names = [s.name for s in self.states]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise InputError(f"duplicated state names: {', '.join(dupes)}", key=dupes[0])

    @classmethod
    def of(cls, blocks: Iterable[tuple[str, Iterable[ErrorState]]]) -> StateLayout:
        return cls(tuple((name, tuple(states)) for name, states in blocks))

    @property
    def states(self) -> tuple[ErrorState, ...]:
        return tuple(s for _, states in self.blocks for s in states)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def size(self) -> int:
        return sum(len(states) for _, states in self.blocks)

    @property
    def initial_variances(self) -> np.ndarray:
        """sigma0^2 of every state, in layout order (SI)."""
        return np.array([s.sigma0 ** 2 for s in self.states])

    def __len__(self) -> int:
        return self.size

    def __contains__(self, name: str) -> bool:
        return name in self.names or any(b == name for b, _ in self.blocks)

    def __getitem__(self, block: str) -> slice:
        start = 0
        for name, states in self.blocks:
            if name == block:
                return slice(start, start + len(states))
            start += len(states)
        raise KeyError(f"no block {block!r}; blocks are {', '.join(b for b, _ in self.blocks)}")

    def index(self, name: str) -> int:
        """Position of a state by its full name."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no state {name!r}") from None

    def state(self, name: str) -> ErrorState:
        return self.states[self.index(name)]
