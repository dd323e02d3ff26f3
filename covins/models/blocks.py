"""Error blocks: sensor and environment error states and their couplings.

Each block type says which states it has, their SI unit and report unit,
their default kind, and how a unit value of each state perturbs what the
navigation system uses:

- gyro blocks give the gyro error dw in sensor axes (the tilt rows receive
  -C_s^n dw, see :mod:`covins.models.core`);
- accelerometer blocks give df in sensor axes (the velocity rows receive C_s^n df);
- gravity gives the gravity-model error dg in ENU (velocity rows);
- the baro altimeter gives the baro altitude error dh_baro = surface + k h,
  which the baro loop feeds into the altitude and vertical-velocity rows.

Sensor axes are those of the model (the SIGN-III's x down, y nose, z right
wing). For gyro i with input axis e_i: the g-sensitive terms use the
input- and spin-axis specific force (X: f_x, f_z; Y: f_y, f_z; Z: f_z, f_y),
the g^2 (anisoelastic) terms the product of the spin- and output-axis specific
force (X: f_y f_z; Y: f_x f_z; Z: f_x f_y), the scale factors split the rate
into its positive and negative parts w+ = max(w_i, 0), w- = min(w_i, 0), and
a misalignment of the input axis by a small angle m about axis j senses
m w . (e_j x e_i) (so X about y senses -m w_z, X about z +m w_y, and so on).
Accelerometer misalignments are the same with f for w.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.models.core import Drive
from covins.models.states import ErrorState

__all__ = ["BlockType", "Block", "BLOCK_TYPES", "unit_force_columns"]

_AXES = "xyz"
_E = np.eye(3)


def _per_axis(values: Callable[[Drive], np.ndarray]) -> Callable[[Drive], np.ndarray]:
    """Columns e_i * values[:, i] for the three axes: (N, 3) -> (N, 3, 3)."""
    def columns(drive: Drive) -> np.ndarray:
        v = values(drive)
        return v[:, None, :] * _E[None, :, :]
    return columns


def _constant(drive: Drive) -> np.ndarray:
    return np.broadcast_to(_E, (len(drive), 3, 3)).copy()


def _g_sensitive(drive: Drive) -> np.ndarray:
    f = drive.f_s
    out = np.zeros((len(drive), 3, 6))
    # (gyro axis, specific-force axis) for x_input, x_spin, y_input, y_spin, z_input, z_spin
    for k, (gyro, axis) in enumerate(((0, 0), (0, 2), (1, 1), (1, 2), (2, 2), (2, 1))):
        out[:, gyro, k] = f[:, axis]
    return out


def _anisoelastic(drive: Drive) -> np.ndarray:
    f = drive.f_s
    products = np.stack([f[:, 1] * f[:, 2], f[:, 0] * f[:, 2], f[:, 0] * f[:, 1]], -1)
    products = products + drive.f2_dc       # rectified vibration with fixed phases
    return products[:, None, :] * _E[None, :, :]


def _signed_scale(rate_of: Callable[[Drive], np.ndarray]) -> Callable[[Drive], np.ndarray]:
    def columns(drive: Drive) -> np.ndarray:
        w = rate_of(drive)
        out = np.zeros((len(drive), 3, 6))
        for i in range(3):
            out[:, i, 2 * i] = np.maximum(w[:, i], 0.0)
            out[:, i, 2 * i + 1] = np.minimum(w[:, i], 0.0)
        return out
    return columns


#: (input axis i, rotation axis j) of the six misalignments, in suffix order
_MISALIGN = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))


def _misalignment(vector_of: Callable[[Drive], np.ndarray]) -> Callable[[Drive], np.ndarray]:
    def columns(drive: Drive) -> np.ndarray:
        u = vector_of(drive)
        out = np.zeros((len(drive), 3, 6))
        for k, (i, j) in enumerate(_MISALIGN):
            axis = np.cross(_E[j], _E[i])       # e_j x e_i
            out[:, i, k] = u @ axis
        return out
    return columns


@dataclass(frozen=True)
class BlockType:
    """A kind of error block.

    Attributes
    ----------
    name : str
        Type name used in model files (``gyro_g2``).
    target : str
        ``gyro``, ``accel``, ``gravity`` or ``baro``.
    suffixes : tuple of str
        State names within the block.
    si_unit, unit : str
        Internal and report unit of the states.
    kind : str
        Default state kind.
    columns : callable
        Drive -> (N, 3, k): the error (sensor axes for gyro/accel, ENU for
        gravity) per unit value of each state. Unused for ``baro``.
    description : str
    """

    name: str
    target: str
    suffixes: tuple[str, ...]
    si_unit: str
    unit: str
    kind: str
    columns: Callable[[Drive], np.ndarray] | None
    description: str


_MIS = ("x_about_y", "x_about_z", "y_about_x", "y_about_z", "z_about_x", "z_about_y")

BLOCK_TYPES: dict[str, BlockType] = {t.name: t for t in (
    BlockType("gyro_drift", "gyro", ("x", "y", "z"), "rad/s", "deg/hr", "random_walk",
              _constant, "g-insensitive gyro drift (random walk)"),
    BlockType("gyro_g", "gyro", ("x_input", "x_spin", "y_input", "y_spin", "z_input", "z_spin"),
              "rad*s/m", "deg/hr/g", "constant", _g_sensitive,
              "g-sensitive gyro drift, input- and spin-axis"),
    BlockType("gyro_g2", "gyro", ("x", "y", "z"), "rad*s^3/m^2", "deg/hr/g^2", "constant",
              _anisoelastic, "g^2-sensitive (anisoelastic) gyro drift"),
    BlockType("gyro_scale_factor", "gyro", ("x_pos", "x_neg", "y_pos", "y_neg", "z_pos", "z_neg"),
              "", "ppm", "constant", _signed_scale(lambda d: d.w_s),
              "gyro scale factor on positive and negative rates"),
    BlockType("gyro_misalignment", "gyro", _MIS, "rad", "arcsec", "constant",
              _misalignment(lambda d: d.w_s), "gyro input-axis misalignments"),
    BlockType("accel_bias", "accel", ("x", "y", "z"), "m/s^2", "micro-g", "random_walk",
              _constant, "accelerometer bias (random walk)"),
    BlockType("accel_scale_factor", "accel", ("x", "y", "z"), "", "ppm", "constant",
              _per_axis(lambda d: d.f_s), "accelerometer scale factor"),
    BlockType("accel_misalignment", "accel", _MIS, "rad", "arcsec", "constant",
              _misalignment(lambda d: d.f_s), "accelerometer input-axis misalignments"),
    BlockType("gravity", "gravity", ("deflection_e", "deflection_n", "anomaly"), "m/s^2",
              "micro-g", "markov", _constant,
              "gravity-model error: deflections of the vertical and anomaly (Markov over distance)"),
    BlockType("vibration", "gyro", ("x", "y", "z"), "rad/s", "deg/hr", "constant", _constant,
              "rectified vibration drift D r of the anisoelastic gyro terms "
              "(covins.vibration: random or diffusing phases)"),
    BlockType("random_vibration", "gyro", ("x", "y", "z"), "rad/s", "deg/hr", "white",
              _constant, "fluctuation D (v_a v_b - R_ab) of the anisoelastic terms under "
              "random (PSD) vibration: white noise (covins.vibration.random_vibration)"),
    BlockType("baro", "baro", ("surface", "scale_factor"), "", "", "markov", None,
              "barometric altimeter: constant-pressure-surface error (Markov, m) and "
              "scale factor (random constant)"),
)}

#: The baro block's states have different units; these override BlockType.si_unit/unit.
BARO_UNITS = {"surface": ("m", "ft", "markov"), "scale_factor": ("", "", "constant")}


@dataclass(frozen=True)
class Block:
    """An instance of a block type in a model, with its states.

    Attributes
    ----------
    type : BlockType
    name : str
        Unique in the model; states are named ``name.suffix``.
    group : str
        The source group budgets fold it into ("gyro drift", ...).
    states : tuple of ErrorState
    one_source : bool
        Budget the block as one source (its states' initial values and
        noises together) instead of two per state: for states that mean
        nothing one by one, such as the eigenstates of the sculling
        fluctuation (:mod:`covins.vibration.sculling`).
    """

    type: BlockType
    name: str
    group: str
    states: tuple[ErrorState, ...]
    one_source: bool = False

    def __post_init__(self) -> None:
        want = tuple(f"{self.name}.{s}" for s in self.type.suffixes)
        if tuple(s.name for s in self.states) != want:
            raise InputError(f"block {self.name!r} of type {self.type.name!r} must have the "
                             f"states {', '.join(want)}", key=self.name)


def unit_force_columns(block_type: BlockType) -> np.ndarray:
    """The columns of a block linear in the specific force per unit specific
    force along each sensor axis, (3 axes a, 3, k): column j of entry a is
    the error per unit state j when f_s = e_a (the g-sensitive gyro terms,
    accelerometer scale factors and misalignments depend on the drive only
    through f_s)."""
    z, z3 = np.zeros(3), np.zeros((3, 3))
    probe = Drive(time=z, lat=z, alt=z, ground_speed=z, vel=z3, f_n=z3,
                  c_sn=np.broadcast_to(np.eye(3), (3, 3, 3)).copy(), f_s=np.eye(3), w_s=z3)
    return block_type.columns(probe)
