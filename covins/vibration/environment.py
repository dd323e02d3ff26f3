"""Vibration environments: tones per sensor axis (and their phases).

A tone environment is, per sensor axis a in {x, y, z}, a series of
sinusoids v_a(t) = sum_i A_ai cos(w_i t + alpha_ai) at common frequencies
w_i (the spectral peaks), SI units inside (m/s^2, rad/s). Files give
quantities with units (``"51 Hz"``, ``"0.2478 ft/s^2"``, ``"0.01 g"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.inputfiles import read_toml
from covins.units import UnitError, kind_of, parse_quantity

__all__ = ["ToneEnvironment", "load_environment"]


@dataclass(frozen=True)
class ToneEnvironment:
    """Sinusoidal vibration per sensor axis.

    Attributes
    ----------
    name : str
    frequency : ndarray (m,)
        Tone frequencies, Hz, increasing, shared by the three axes.
    amplitude : ndarray (3, m)
        A_ai, m/s^2, per sensor axis (rows x, y, z) and tone.
    phase : ndarray (3, m) or None
        Fixed phases alpha_ai (rad), when given.
    axes : str
        The sensor-axis convention the amplitudes refer to.
    coherence, relative_phase : 3-tuples for the pairs (y, z), (x, z), (x, y)
        Cross-axis correlation with random phases: the phase difference of a
        pair at every harmonic is wrapped-normal about ``relative_phase`` with
        mean resultant length ``coherence`` (0: independent axes, the seed's
        assumption; 1: fully coherent).
    """

    name: str
    frequency: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray | None = None
    axes: str = "down-nose-right"
    description: str = ""
    coherence: tuple[float, float, float] = (0.0, 0.0, 0.0)
    relative_phase: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        f = np.asarray(self.frequency, dtype=float)
        if f.ndim != 1 or f.size == 0 or np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise InputError("tone frequencies must be positive and increasing", key="frequency")
        a = np.asarray(self.amplitude, dtype=float)
        if a.shape != (3, f.size):
            raise InputError(f"amplitudes must be 3 axes x {f.size} tones, got {a.shape}",
                             key="amplitude")
        if np.any(a < 0) or not np.all(np.isfinite(a)):
            raise InputError("tone amplitudes must be finite and >= 0", key="amplitude")
        if self.phase is not None and np.shape(self.phase) != (3, f.size):
            raise InputError(f"phases must be 3 axes x {f.size} tones", key="phase")
        if any(not 0.0 <= c <= 1.0 for c in self.coherence):
            raise InputError(f"coherence must lie in [0, 1] (got {self.coherence})",
                             key="coherence")

    @property
    def omega(self) -> np.ndarray:
        return 2 * math.pi * np.asarray(self.frequency)


def load_environment(name_or_path) -> ToneEnvironment:
    """A built-in environment (``c130a``) or a vibration file."""
    data, source = read_toml(name_or_path, "vibration")
    head = data.get("environment", {})
    tones = data.get("tones")
    if not isinstance(tones, dict):
        raise InputError("missing [tones] table", source=source, key="tones")
    for key in tones:
        if key not in ("frequency", "x", "y", "z", "phase_x", "phase_y", "phase_z"):
            raise InputError("unknown key; expected frequency, x, y, z, phase_x/y/z",
                             source=source, where="[tones]", key=key)

    def read(key, kind, name):
        values = tones.get(key)
        if not isinstance(values, list):
            raise InputError(f"expected a list of {name}", source=source, where="[tones]",
                             key=key)
        out = []
        for i, text in enumerate(values):
            try:
                out.append(parse_quantity(text, kind))
            except UnitError as exc:
                raise InputError(str(exc), source=source, where="[tones]",
                                 key=f"{key}[{i}]") from None
        return np.array(out)

    hz = kind_of("1/s", "a frequency", "'51 Hz'")
    frequency = read("frequency", hz, "frequencies")
    amplitude = np.stack([read(a, "acceleration", "accelerations") for a in "xyz"])
    phase = None
    if any(f"phase_{a}" in tones for a in "xyz"):
        phase = np.stack([read(f"phase_{a}", "angle", "angles") for a in "xyz"])
    coherence, relative = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    corr = data.get("correlation", {})
    for key, table in corr.items():
        pairs = {"yz": 0, "xz": 1, "xy": 2}
        if key not in pairs or not isinstance(table, dict):
            raise InputError("expected tables yz, xz, xy", source=source, where="[correlation]",
                             key=key)
        value = table.get("coherence", 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError("coherence must be a number in [0, 1]", source=source,
                             where=f"[correlation.{key}]", key="coherence")
        coherence[pairs[key]] = float(value)
        try:
            relative[pairs[key]] = parse_quantity(table.get("phase", "0 deg"), "angle")
        except UnitError as exc:
            raise InputError(str(exc), source=source, where=f"[correlation.{key}]",
                             key="phase") from None
    try:
        return ToneEnvironment(str(head.get("name", source)), frequency, amplitude, phase,
                               str(head.get("axes", "down-nose-right")),
                               str(head.get("description", "")), tuple(coherence),
                               tuple(relative))
    except InputError as exc:
        raise exc.located(source=source, where="[tones]") from None
