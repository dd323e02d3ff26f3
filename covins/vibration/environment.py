"""Vibration environments: tones per sensor axis, or power spectral densities.

A tone environment is, per sensor axis a in {x, y, z}, a series of
sinusoids v_a(t) = sum_i A_ai cos(w_i t + alpha_ai) at common frequencies
w_i (the spectral peaks), SI units inside (m/s^2, rad/s). Files give
quantities with units (``"51 Hz"``, ``"0.2478 ft/s^2"``, ``"0.01 g"``).

A PSD environment (:class:`PsdEnvironment`) is zero-mean stationary Gaussian
vibration given by its one-sided auto-spectra G_aa(f) (per axis, a table of
Hz and g^2/Hz, linear between the points and zero outside the table) and
optional cross-spectra G_ab(f) = gamma_ab(f) sqrt(G_aa G_bb) e^{j theta_ab(f)}
(coherence gamma in [0, 1] and phase theta, constant or tabulated), with
optional tones alongside. Its maths is in :mod:`covins.vibration.random_vibration`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covins.errors import InputError
from covins.inputfiles import read_quantity, read_toml
from covins.units import UnitError, kind_of, parse_quantity

__all__ = ["ToneEnvironment", "CrossSpectrum", "PsdEnvironment", "load_environment"]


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


def load_environment(name_or_path) -> ToneEnvironment | PsdEnvironment:
    """A built-in environment (``c130a``, ``c130a-psd``) or a vibration file.

    A file with ``[psd.<axis>]`` tables is a :class:`PsdEnvironment` (its
    ``[tones]``, if any, become its ``tones``); otherwise a :class:`ToneEnvironment`.
    """
    data, source = read_toml(name_or_path, "vibration")
    if "psd" in data:
        return _psd_environment(data, source)
    return _tone_environment(data, source)


def _tone_environment(data: dict, source: str) -> ToneEnvironment:
    """The [tones] (and [correlation]) tables of a vibration file."""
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


#: The cross-spectral pairs, in the order of the anisoelastic gyros (X: yz, Y: xz, Z: xy).
PAIR_NAMES = ("yz", "xz", "xy")
_PAIR_AXES = ((1, 2), (0, 2), (0, 1))


@dataclass(frozen=True)
class CrossSpectrum:
    """Coherence and phase of a pair of axes (a, b), constant or against frequency.

    G_ab(f) = coherence(f) sqrt(G_aa(f) G_bb(f)) exp(j phase(f)), with
    G_ab the one-sided cross-spectral density of R_ab(tau) = E[v_a(t + tau) v_b(t)]
    (so that R_ab(0) = int_0^inf Re G_ab df). Tabulated values are linear in f
    between the points and held at the end values beyond them.

    Attributes
    ----------
    coherence : ndarray (m,)
        In [0, 1] (m = 1: constant).
    phase : ndarray (m,)
        rad.
    frequency : ndarray (m,) or None
        Hz, increasing; None for a constant coherence and phase.
    """

    coherence: np.ndarray
    phase: np.ndarray
    frequency: np.ndarray | None = None

    def __post_init__(self) -> None:
        c, p = np.atleast_1d(self.coherence), np.atleast_1d(self.phase)
        if c.ndim != 1 or c.shape != p.shape:
            raise InputError(f"coherence ({c.size}) and phase ({p.size}) must have the same "
                             "length", key="phase")
        if not np.all(np.isfinite(c)) or np.any(c < 0) or np.any(c > 1):
            raise InputError(f"coherence must lie in [0, 1] (got {c.tolist()})",
                             key="coherence")
        if self.frequency is not None:
            f = np.asarray(self.frequency, dtype=float)
            if f.shape != c.shape:
                raise InputError(f"{f.size} frequencies for {c.size} coherences: the lists "
                                 "must have the same length", key="frequency")
            if f[0] < 0 or np.any(np.diff(f) <= 0):
                raise InputError("cross-spectrum frequencies must be non-negative and "
                                 "increasing", key="frequency")
        elif c.size != 1:
            raise InputError("a tabulated coherence needs its frequencies", key="frequency")

    def at(self, frequency) -> tuple[np.ndarray, np.ndarray]:
        """(coherence, phase) at the given frequencies (Hz)."""
        f = np.asarray(frequency, dtype=float)
        c, p = np.atleast_1d(self.coherence), np.atleast_1d(self.phase)
        if self.frequency is None:
            return np.full(f.shape, c[0]), np.full(f.shape, p[0])
        return np.interp(f, self.frequency, c), np.interp(f, self.frequency, p)


@dataclass(frozen=True)
class PsdEnvironment:
    """Stationary Gaussian random vibration per sensor axis, with optional tones.

    Attributes
    ----------
    name : str
    frequency : tuple of 3 ndarrays
        Per axis (x, y, z) the table's frequencies, Hz, increasing (an empty
        array: no random vibration on that axis).
    density : tuple of 3 ndarrays
        One-sided PSD G_aa at those frequencies, (m/s^2)^2/Hz, >= 0; linear
        in f between points, zero outside the table.
    cross : tuple of 3 (CrossSpectrum or None)
        For the pairs yz, xz, xy (:data:`PAIR_NAMES`); None: incoherent.
    tones : ToneEnvironment or None
        Tones alongside the random part.
    axes : str
    bandwidth : float or None
        The stated bandwidth of the shaping filters fitted to the PSD, Hz:
        no tone may lie above it.
    description : str
    """

    name: str
    frequency: tuple
    density: tuple
    cross: tuple = (None, None, None)
    tones: ToneEnvironment | None = None
    axes: str = "down-nose-right"
    bandwidth: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        from covins.vibration.psd import check_psd

        if len(self.frequency) != 3 or len(self.density) != 3 or len(self.cross) != 3:
            raise InputError("a PSD environment needs 3 axes and 3 pairs", key="psd")
        for a, (f, s) in enumerate(zip(self.frequency, self.density)):
            if np.size(f) == 0 and np.size(s) == 0:
                continue
            try:
                check_psd(f, s)
            except InputError as exc:
                raise InputError(exc.detail, key=exc.key, where=f"[psd.{'xyz'[a]}]") from None
        if self.bandwidth is not None and self.tones is not None:
            above = self.tones.frequency[self.tones.frequency > self.bandwidth]
            if above.size:
                raise InputError(f"a tone at {above[0]:g} Hz lies above the stated bandwidth "
                                 f"of the fitted shaping filters ({self.bandwidth:g} Hz)",
                                 where="[tones]", key="frequency")
        if self.tones is not None and self.tones.axes != self.axes:
            raise InputError("the tones and the PSD must use the same axes", key="axes")

    def breakpoints(self) -> np.ndarray:
        """All table frequencies (auto- and cross-spectra), sorted and unique, Hz."""
        parts = [np.asarray(f, dtype=float) for f in self.frequency]
        parts += [c.frequency for c in self.cross if c is not None and c.frequency is not None]
        return np.unique(np.concatenate(parts))

    def auto(self, axis: int, frequency) -> np.ndarray:
        """G_aa at the given frequencies, (m/s^2)^2/Hz (zero outside the table)."""
        f = np.asarray(self.frequency[axis], dtype=float)
        if f.size == 0:
            return np.zeros(np.shape(frequency))
        return np.interp(frequency, f, np.asarray(self.density[axis], dtype=float),
                         left=0.0, right=0.0)

    def spectral_matrix(self, frequency) -> np.ndarray:
        """The one-sided cross-spectral matrix G (3, 3, m), complex, G_ba = conj(G_ab)."""
        f = np.asarray(frequency, dtype=float)
        autos = np.array([self.auto(a, f) for a in range(3)])
        G = np.zeros((3, 3) + f.shape, dtype=complex)
        for a in range(3):
            G[a, a] = autos[a]
        for k, (a, b) in enumerate(_PAIR_AXES):
            if self.cross[k] is None:
                continue
            gamma, theta = self.cross[k].at(f)
            G[a, b] = gamma * np.sqrt(autos[a] * autos[b]) * np.exp(1j * theta)
            G[b, a] = np.conj(G[a, b])
        return G


def _psd_environment(data: dict, source: str) -> PsdEnvironment:
    """A vibration file with [psd.<axis>] tables (see docs/vibration.md)."""
    for key in data:
        if key not in ("environment", "psd", "cross", "tones", "correlation", "shaping"):
            raise InputError("unknown table; expected environment, psd, cross, tones, "
                             "correlation, shaping", source=source, key=key)
    head = data.get("environment", {})
    hz = kind_of("1/s", "a frequency", "'51 Hz'")
    density_kind = kind_of("m^2/s^3", "a power spectral density", "'0.01 g^2/Hz'")

    def quantities(table, key, kind, where):
        values = table.get(key)
        if not isinstance(values, list) or not values:
            raise InputError("expected a non-empty list of quantities with units",
                             source=source, where=where, key=key)
        out = []
        for i, text in enumerate(values):
            try:
                out.append(parse_quantity(text, kind))
            except UnitError as exc:
                raise InputError(str(exc), source=source, where=where,
                                 key=f"{key}[{i}]") from None
        return np.array(out)

    def check_table(f, s, where):
        if f.size != s.size:
            raise InputError(f"{f.size} frequencies but {s.size} densities: the lists must "
                             "have the same length", source=source, where=where, key="density")
        for i in range(1, f.size):
            if f[i] <= f[i - 1]:
                raise InputError(f"frequencies must increase ({f[i]:g} Hz follows "
                                 f"{f[i - 1]:g} Hz)", source=source, where=where,
                                 key=f"frequency[{i}]")
        for i, v in enumerate(s):
            if v < 0:
                raise InputError(f"a power spectral density cannot be negative "
                                 f"(got {v:g} (m/s^2)^2/Hz)", source=source, where=where,
                                 key=f"density[{i}]")

    psd = data["psd"]
    if not isinstance(psd, dict) or not psd:
        raise InputError("expected tables [psd.x], [psd.y], [psd.z]", source=source, key="psd")
    freqs, dens = [np.zeros(0)] * 3, [np.zeros(0)] * 3
    for axis, table in psd.items():
        where = f"[psd.{axis}]"
        if axis not in ("x", "y", "z") or not isinstance(table, dict):
            raise InputError("expected tables [psd.x], [psd.y], [psd.z]", source=source,
                             where="[psd]", key=axis)
        for key in table:
            if key not in ("frequency", "density"):
                raise InputError("unknown key; expected frequency, density", source=source,
                                 where=where, key=key)
        f = quantities(table, "frequency", hz, where)
        s = quantities(table, "density", density_kind, where)
        check_table(f, s, where)
        if f.size < 2:
            raise InputError("a PSD table needs two or more points", source=source,
                             where=where, key="frequency")
        freqs["xyz".index(axis)], dens["xyz".index(axis)] = f, s

    cross = [None, None, None]
    for pair, table in data.get("cross", {}).items():
        where = f"[cross.{pair}]"
        if pair not in PAIR_NAMES or not isinstance(table, dict):
            raise InputError("expected tables [cross.yz], [cross.xz], [cross.xy]",
                             source=source, where="[cross]", key=pair)
        for key in table:
            if key not in ("frequency", "coherence", "phase"):
                raise InputError("unknown key; expected frequency, coherence, phase",
                                 source=source, where=where, key=key)
        coherence = table.get("coherence", 0.0)
        values = coherence if isinstance(coherence, list) else [coherence]
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError("coherence must be a number in [0, 1] or a list of them",
                                 source=source, where=where, key="coherence")
            if not 0.0 <= v <= 1.0:
                raise InputError(f"coherence must lie in [0, 1] (got {v:g})", source=source,
                                 where=where,
                                 key=f"coherence[{i}]" if isinstance(coherence, list)
                                 else "coherence")
        phase = table.get("phase", "0 deg")
        if isinstance(phase, list):
            phases = quantities(table, "phase", "angle", where)
        else:
            phases = [read_quantity(table, "phase", "angle", source, where, 0.0)]
        frequency = None
        if isinstance(coherence, list) or isinstance(phase, list) or "frequency" in table:
            frequency = quantities(table, "frequency", hz, where)
            n = frequency.size
            if len(values) == 1 and not isinstance(coherence, list):
                values = values * n
            if len(phases) == 1 and not isinstance(phase, list):
                phases = list(phases) * n
            for key, got in (("coherence", len(values)), ("phase", len(phases))):
                if got != n:
                    raise InputError(f"{n} frequencies but {got} values: the lists must have "
                                     "the same length", source=source, where=where, key=key)
        try:
            cross[PAIR_NAMES.index(pair)] = CrossSpectrum(np.array(values, dtype=float),
                                                          np.array(phases, dtype=float),
                                                          frequency)
        except InputError as exc:
            raise exc.located(source=source, where=where) from None

    bandwidth = None
    shaping = data.get("shaping", {})
    for key in shaping:
        if key != "bandwidth":
            raise InputError("unknown key; expected bandwidth", source=source,
                             where="[shaping]", key=key)
    if "bandwidth" in shaping:
        bandwidth = read_quantity(shaping, "bandwidth", hz, source, "[shaping]")
    tones = _tone_environment(data, source) if "tones" in data else None
    if bandwidth is not None and tones is not None:
        for i, f in enumerate(tones.frequency):
            if f > bandwidth:
                raise InputError(f"a tone at {f:g} Hz lies above the stated bandwidth of the "
                                 f"fitted shaping filters ({bandwidth:g} Hz, [shaping])",
                                 source=source, where="[tones]", key=f"frequency[{i}]")
    try:
        return PsdEnvironment(str(head.get("name", source)), tuple(freqs), tuple(dens),
                              tuple(cross), tones, str(head.get("axes", "down-nose-right")),
                              bandwidth, str(head.get("description", "")))
    except InputError as exc:
        raise exc.located(source=source) from None
