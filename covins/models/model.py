"""An error model: the core plus blocks, evaluated along a trajectory.

The model is x' = F(t) x + w, E[w(t) w(s)'] = diag(q(t)) delta(t - s) (G = I:
every noise drives its own state). Its structure is what the propagator
exploits: with c the core states and s all the others,

    F = [[F_cc(t), F_cs(t)],
         [0,       diag(d(t))]]

since sensor and environment states do not depend on the navigation errors:
d = 0 for constants and random walks, d = -v/D (or -1/tau) for Markov states.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from covins.errors import InputError
from covins.models.blocks import Block
from covins.models.core import (BaroLoop, Drive, SphericalEarth, core_dynamics, core_states)
from covins.models.states import ErrorState, StateLayout

__all__ = ["ErrorModel", "ModelMatrices", "SENSOR_AXES", "Alignment"]

#: Sensor-axis conventions: C_s^b, the sensor axes as columns in body (FRD) axes.
SENSOR_AXES = {
    "nose-right-down": np.eye(3),
    # SIGN-III: x down, y nose, z right wing
    "down-nose-right": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}


@dataclass(frozen=True)
class Alignment:
    """How the initial attitude errors arise.

    Attributes
    ----------
    mode : str
        ``"ground"``: levelling and gyrocompassing at rest (MODEL.md section 6);
        ``"none"``: the tilts are independent states with the core's sigmas.
    heading : float or str
        Alignment heading, rad; ``"mission"`` for the trajectory's heading at
        t = 0; ``"uniform"`` for a heading uniform on [0, 2 pi) (an exact
        expectation, not a sample).
    """

    mode: str = "ground"
    heading: float | str = "mission"

    def __post_init__(self) -> None:
        if self.mode not in ("ground", "none"):
            raise InputError(f"alignment must be 'ground' or 'none' (got {self.mode!r})",
                             key="alignment")
        if isinstance(self.heading, str) and self.heading not in ("mission", "uniform"):
            raise InputError("alignment heading must be an angle, 'mission' or 'uniform' "
                             f"(got {self.heading!r})", key="alignment_heading")


@dataclass(frozen=True)
class ModelMatrices:
    """F, q of a model at N times, in the block structure of the module docstring.

    Attributes
    ----------
    layout : StateLayout
    time : ndarray (N,)
    core : ndarray (N, n_c, n_c)
        F_cc.
    coupling : ndarray (N, n_c, n_s)
        F_cs: how each sensor/environment state drives the core.
    decay : ndarray (N, n_s)
        Diagonal of F_ss (<= 0).
    noise : ndarray (N, n)
        Spectral densities q (diagonal of Q, G = I), SI units^2 / s; for a
        ``white`` state its intensity, the noise entering the core through its
        coupling column (G = that column).
    """

    layout: StateLayout
    time: np.ndarray
    core: np.ndarray
    coupling: np.ndarray
    decay: np.ndarray
    noise: np.ndarray

    @property
    def n_core(self) -> int:
        return self.core.shape[1]

    def dense(self) -> np.ndarray:
        """F as a dense (N, n, n) stack."""
        n, nc = self.layout.size, self.n_core
        F = np.zeros((self.time.size, n, n))
        F[:, :nc, :nc] = self.core
        F[:, :nc, nc:] = self.coupling
        idx = np.arange(nc, n)
        F[:, idx, idx] = self.decay
        return F


@dataclass(frozen=True)
class ErrorModel:
    """A linear INS error model: core, blocks, constants, alignment.

    Attributes
    ----------
    name : str
    core : tuple of ErrorState
        The core states (their ``sigma0`` are the initial sigmas of position,
        velocity and, with ``alignment.mode == "none"``, attitude).
    blocks : tuple of Block
    earth : SphericalEarth
    baro : BaroLoop
    sensor_axes : str
        A key of :data:`SENSOR_AXES`.
    vibration_dc : tuple of 3 floats
        Rectified vibration added to the anisoelastic products (f_y f_z,
        f_x f_z, f_x f_y), m^2/s^4 (fixed phases; see covins.vibration).
    vibration_tones : ToneEnvironment or None
        With fixed phases, the tones whose oscillatory terms the propagator
        integrates exactly over each step (covins.vibration.oscillatory).
    vibration_core : bool
        With fixed phases, also carry the vibration in the core's f^n x tilt
        coupling (the sculling drift and its oscillations; covins.vibration.oscillatory).
    vibration_random : ToneEnvironment or None
        With random (uniform or diffusing) phases, the tones whose oscillatory
        terms the propagator adds in expectation (covins.vibration.random_phase).
    vibration_sculling : ScullingTerms or None
        With random phases, the velocity-row columns of the sculling drift
        (its fluctuation as states, covins.vibration.sculling), added by the
        propagator.
    alignment : Alignment
    groups_order : tuple of str
        Source groups in the order reports show them.
    description : str
    source : str
        The file the model came from.
    """

    name: str
    core: tuple[ErrorState, ...]
    blocks: tuple[Block, ...] = ()
    earth: SphericalEarth = SphericalEarth()
    baro: BaroLoop = BaroLoop()
    sensor_axes: str = "down-nose-right"
    alignment: Alignment = Alignment()
    description: str = ""
    source: str = field(default="", compare=False)
    vibration_dc: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_tones: object = field(default=None, compare=False)
    vibration_random: object = field(default=None, compare=False)
    vibration_core: bool = field(default=True, compare=False)
    vibration_sculling: object = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.sensor_axes not in SENSOR_AXES:
            raise InputError(f"unknown sensor axes {self.sensor_axes!r}; expected one of "
                             f"{', '.join(SENSOR_AXES)}", key="sensor_axes")
        expected = tuple(s.name for s in core_states(self.baro))
        if tuple(s.name for s in self.core) != expected:
            raise InputError(f"core states must be {', '.join(expected)}", key="core")
        if self.baro.order == 0 and any(b.type.target == "baro" for b in self.blocks):
            raise InputError("a baro altimeter block needs a baro loop (order 2 or 3)",
                             key="baro_loop")
        _ = self.layout  # builds the layout, which validates the state names

    @functools.cached_property
    def layout(self) -> StateLayout:
        return StateLayout.of([("core", self.core)] + [(b.name, b.states) for b in self.blocks])

    @property
    def c_sb(self) -> np.ndarray:
        return SENSOR_AXES[self.sensor_axes]

    @property
    def n_core(self) -> int:
        return len(self.core)

    def groups(self) -> dict[str, tuple[str, ...]]:
        """Source groups -> state names (core states grouped as initial conditions)."""
        out: dict[str, list[str]] = {}
        for s in self.core:
            label = {"lon": "initial position", "lat": "initial position",
                     "alt": "initial position"}.get(s.name.split(".")[1], "initial velocity")
            if s.name.split(".")[1].startswith("tilt"):
                label = "initial attitude"
            if s.name.endswith("baro_accel"):
                label = "baro"
            out.setdefault(label, []).append(s.name)
        for b in self.blocks:
            out.setdefault(b.group, []).extend(s.name for s in b.states)
        return {k: tuple(v) for k, v in out.items()}

    def drive(self, traj) -> Drive:
        """The model's view of a trajectory (sensor axes, with any rectified vibration)."""
        return Drive.from_trajectory(traj, self.c_sb, self.vibration_dc)

    def evaluate(self, traj_or_drive) -> ModelMatrices:
        """F and q at every sample of a trajectory (vectorised over time)."""
        drive = traj_or_drive if isinstance(traj_or_drive, Drive) else self.drive(traj_or_drive)
        n, nc = len(drive), self.n_core
        layout = self.layout
        ns = layout.size - nc
        core = core_dynamics(drive, self.earth, self.baro)
        coupling = np.zeros((n, nc, ns))
        decay = np.zeros((n, ns))
        noise = np.zeros((n, layout.size))
        vel, att = slice(3, 6), slice(6, 9)
        for block in self.blocks:
            cols = slice(layout[block.name].start - nc, layout[block.name].stop - nc)
            kind = block.type.target
            if kind == "gyro":
                coupling[:, att, cols] = -drive.c_sn @ block.type.columns(drive)
            elif kind == "accel":
                coupling[:, vel, cols] = drive.c_sn @ block.type.columns(drive)
            elif kind == "gravity":
                coupling[:, vel, cols] = block.type.columns(drive)
            elif kind == "baro":
                # dh_baro = surface + scale_factor * h, fed back through the loop
                dh_b = np.stack([np.ones(n), drive.alt], -1)
                coupling[:, 2, cols] = self.baro.k1 * dh_b
                coupling[:, 5, cols] = self.baro.k2 * dh_b
                if self.baro.order == 3:
                    coupling[:, 9, cols] = -self.baro.k3 * dh_b
        speed = drive.ground_speed
        for k, state in enumerate(layout.states):
            if state.kind in ("random_walk", "white"):
                noise[:, k] = state.noise
            elif state.kind == "markov":
                rate = speed / state.distance if state.distance else \
                    np.full(n, 1.0 / state.time_constant)
                decay[:, k - nc] = -rate
                noise[:, k] = 2 * state.sigma0**2 * rate   # stationary sigma = sigma0
        return ModelMatrices(layout, drive.time, core, coupling, decay, noise)

    # -- switching and rescaling sources ------------------------------------------------
    def scaled(self, scale: dict[str, float]) -> ErrorModel:
        """Scale the sigma (and noise sigma) of sources by name.

        Keys are state names (``gyro_drift.x``), block names (``gyro_g2``) or
        group names (``gyro drift``); a factor 0 switches a source off. The
        layout is unchanged, so results stay comparable state by state.
        """
        factors = self._factors(scale)

        def rescale(state: ErrorState) -> ErrorState:
            f = factors.get(state.name, 1.0)
            return state if f == 1.0 else replace(state, sigma0=state.sigma0 * f,
                                                  noise=state.noise * f * f)
        return replace(self, core=tuple(rescale(s) for s in self.core),
                       blocks=tuple(replace(b, states=tuple(rescale(s) for s in b.states))
                                    for b in self.blocks))

    def only(self, names) -> ErrorModel:
        """Keep only the named sources (states, blocks or groups); all others off."""
        keep = set(self._factors({n: 1.0 for n in names}))
        return self.scaled({s: 0.0 for s in self.layout.names if s not in keep})

    def _factors(self, scale: dict[str, float]) -> dict[str, float]:
        groups = self.groups()
        blocks = {name: [s.name for s in states] for name, states in self.layout.blocks}
        out: dict[str, float] = {}
        for key, factor in scale.items():
            if not (factor >= 0 and np.isfinite(factor)):
                raise InputError(f"a scale factor must be finite and >= 0 (got {factor!r})",
                                 key=key)
            if key in groups:
                names = groups[key]
            elif key in blocks:
                names = blocks[key]
            elif key in self.layout.names:
                names = [key]
            else:
                raise InputError(f"no source, block or group named {key!r} in model "
                                 f"{self.name!r}", key=key)
            for n in names:
                out[n] = out.get(n, 1.0) * factor
        return out
