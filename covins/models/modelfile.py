"""Error-model files (TOML) and the built-in presets (``sign3``, ``pinson9``, ...).

A model file states the quantities as unit strings, as the seed's Tables 5-7
do::

    [model]
    name = "SIGN-III"
    sensor_axes = "down-nose-right"      # x down, y nose, z right wing

    [earth]                              # the error model's spherical Earth
    radius = "20925640 ft"
    gravity = "32.12698510 ft/s^2"
    rate = "7.2921151e-5 rad/s"

    [baro_loop]
    order = 2                            # 0 (none), 2, or 3
    k1 = "3e-2 1/s"
    k2 = "3e-4 1/s^2"

    [initial]                            # core sigmas
    lat = "5.7735e-2 arcmin"
    vel_e = "1 ft/s"

    [alignment]
    mode = "ground"                      # or "none" (tilts from [initial])
    heading = "uniform"                  # "mission", "uniform" or an angle

    [[block]]
    name = "gyro_drift"                  # unique; states are gyro_drift.x, ...
    type = "gyro_drift"                  # see covins.models.blocks.BLOCK_TYPES
    group = "gyro drift"                 # budget group
    sigma = { x = "0.025 deg/hr", y = "0.180 deg/hr", z = "0.180 deg/hr" }
    noise = { x = "(0.03 deg/hr)^2/hr", y = "(0.02 deg/hr)^2/hr", z = "(0.02 deg/hr)^2/hr" }

Markov states take ``correlation_distance`` (over ground, tau = d / v) or
``correlation_time``; their noise follows from the sigma (q = 2 sigma^2 / tau)
and may not be given. ``kind`` overrides a state's kind.
"""

from __future__ import annotations

from pathlib import Path

from covins.errors import InputError
from covins.inputfiles import builtin_files, read_toml
from covins.models.blocks import BARO_UNITS, BLOCK_TYPES, Block
from covins.models.core import CORE_STATES, BaroLoop, SphericalEarth, core_states
from covins.models.model import SENSOR_AXES, Alignment, ErrorModel
from covins.models.states import STATE_KINDS, ErrorState
from covins.units import UnitError, kind_of, parse_quantity

__all__ = ["builtin_models", "load_model", "model_from_dict"]

_CORE_UNITS = {"lon": "rad", "lat": "rad", "alt": "m", "vel_e": "m/s", "vel_n": "m/s",
               "vel_u": "m/s", "tilt_e": "rad", "tilt_n": "rad", "tilt_u": "rad",
               "baro_accel": "m/s^2"}


def builtin_models() -> dict[str, Path]:
    """Built-in model names and the shipped files that define them."""
    return builtin_files("models")


def load_model(name_or_path: str | Path) -> ErrorModel:
    """Load a built-in model by name (``sign3``, ``pinson9``) or a model file by path."""
    data, source = read_toml(name_or_path, "models")
    return model_from_dict(data, source=source)


class _Reader:
    """Reads one table, naming the file and place in every error."""

    def __init__(self, source: str, where: str, table) -> None:
        self.source, self.where = source, where
        if not isinstance(table, dict):
            self.fail(f"expected a table, got {type(table).__name__}")
        self.table = table

    def fail(self, detail: str, key: str | None = None):
        raise InputError(detail, source=self.source, where=self.where, key=key)

    def allow(self, keys) -> None:
        for key in self.table:
            if key not in keys:
                self.fail(f"unknown key; expected one of {', '.join(sorted(keys))}", key)

    def quantity(self, key: str, si_unit: str, name: str, default=None) -> float:
        if key not in self.table:
            if default is None:
                self.fail(f"missing; expected {name}", key)
            return default
        try:
            return parse_quantity(self.table[key], kind_of(si_unit, name))
        except UnitError as exc:
            self.fail(str(exc), key)

    def sub(self, key: str) -> _Reader:
        return _Reader(self.source, f"{self.where}.{key}", self.table.get(key, {}))


def model_from_dict(data: dict, source: str = "<model>") -> ErrorModel:
    """Build an :class:`ErrorModel` from parsed TOML, validating every key."""
    top = _Reader(source, "top level", data)
    top.allow({"model", "earth", "baro_loop", "initial", "alignment", "block"})
    head = _Reader(source, "[model]", data.get("model", {}))
    head.allow({"name", "description", "sensor_axes"})
    axes = head.table.get("sensor_axes", "down-nose-right")
    if axes not in SENSOR_AXES:
        head.fail(f"unknown sensor axes {axes!r}; expected one of {', '.join(SENSOR_AXES)}",
                  "sensor_axes")
    earth = _earth(_Reader(source, "[earth]", data.get("earth", {})))
    baro = _baro(_Reader(source, "[baro_loop]", data.get("baro_loop", {"order": 0})))
    core = _core(_Reader(source, "[initial]", data.get("initial", {})), baro)
    alignment = _alignment(_Reader(source, "[alignment]", data.get("alignment", {})))
    blocks_data = data.get("block", [])
    if not isinstance(blocks_data, list):
        top.fail("expected [[block]] tables", "block")
    blocks = [_block(_Reader(source, f"block {i + 1}", b)) for i, b in enumerate(blocks_data)]
    try:
        return ErrorModel(name=str(head.table.get("name", Path(source).stem)), core=core,
                          blocks=tuple(blocks), earth=earth, baro=baro, sensor_axes=axes,
                          alignment=alignment, description=str(head.table.get("description", "")),
                          source=source)
    except InputError as exc:
        raise exc.located(source=source) from None


def _earth(r: _Reader) -> SphericalEarth:
    r.allow({"radius", "gravity", "rate"})
    d = SphericalEarth()
    return SphericalEarth(radius=r.quantity("radius", "m", "a length", d.radius),
                          gravity=r.quantity("gravity", "m/s^2", "an acceleration", d.gravity),
                          earth_rate=r.quantity("rate", "rad/s", "an angular rate", d.earth_rate))


def _baro(r: _Reader) -> BaroLoop:
    r.allow({"order", "k1", "k2", "k3"})
    order = r.table.get("order", 2)
    if order not in (0, 2, 3) or isinstance(order, bool):
        r.fail(f"expected 0, 2 or 3, got {order!r}", "order")
    if order == 0:
        return BaroLoop(order=0, k1=0.0, k2=0.0)
    try:
        return BaroLoop(order=order, k1=r.quantity("k1", "1/s", "a gain in 1/s"),
                        k2=r.quantity("k2", "1/s^2", "a gain in 1/s^2"),
                        k3=r.quantity("k3", "1/s^3", "a gain in 1/s^3", 0.0))
    except InputError as exc:
        raise exc.located(source=r.source, where=r.where) from None


def _core(r: _Reader, baro: BaroLoop) -> tuple[ErrorState, ...]:
    names = CORE_STATES + (("baro_accel",) if baro.order == 3 else ())
    r.allow(set(names))
    sigma = {n: r.quantity(n, _CORE_UNITS[n], f"a sigma in {_CORE_UNITS[n]}", 0.0) for n in names}
    for n, value in sigma.items():
        if value < 0:
            r.fail(f"sigma must be >= 0 (got {r.table[n]!r})", n)
    return core_states(baro, sigma)


def _alignment(r: _Reader) -> Alignment:
    r.allow({"mode", "heading"})
    heading = r.table.get("heading", "mission")
    if heading not in ("mission", "uniform"):
        heading = r.quantity("heading", "rad", "an angle, 'mission' or 'uniform'")
    try:
        return Alignment(mode=str(r.table.get("mode", "ground")), heading=heading)
    except InputError as exc:
        raise exc.located(source=r.source, where=r.where) from None


def _block(r: _Reader) -> Block:
    r.allow({"name", "type", "group", "sigma", "noise", "correlation_distance",
             "correlation_time", "kind"})
    type_name = r.table.get("type")
    if type_name not in BLOCK_TYPES:
        r.fail(f"unknown block type {type_name!r}; expected one of "
               f"{', '.join(BLOCK_TYPES)}", "type")
    btype = BLOCK_TYPES[type_name]
    name = str(r.table.get("name", type_name))
    r.where = f"{r.where} ({name})"
    tables = {k: r.sub(k) for k in ("sigma", "noise", "correlation_distance",
                                    "correlation_time", "kind")}
    for sub in tables.values():
        sub.allow(set(btype.suffixes))  # a key naming no state of this block is an error
    states = []
    for suffix in btype.suffixes:
        si, unit, kind = btype.si_unit, btype.unit, btype.kind
        if btype.target == "baro":
            si, unit, kind = BARO_UNITS[suffix]
        kind = tables["kind"].table.get(suffix, kind)
        if kind not in STATE_KINDS[:3]:
            tables["kind"].fail(f"unknown state kind {kind!r}; expected one of "
                                f"{', '.join(STATE_KINDS[:3])}", suffix)
        sigma = tables["sigma"].quantity(suffix, si, f"a sigma in {unit or 'units of 1'}")
        if sigma < 0:
            tables["sigma"].fail(f"sigma must be >= 0 (got {tables['sigma'].table[suffix]!r})",
                                 suffix)
        noise_unit = f"({si})^2/s" if si else "1/s"
        noise = tables["noise"].quantity(suffix, noise_unit, f"a spectral density in {noise_unit}",
                                         0.0)
        if noise < 0:
            tables["noise"].fail("a spectral density must be >= 0", suffix)
        distance = tables["correlation_distance"].quantity(suffix, "m", "a length", 0.0)
        tau = tables["correlation_time"].quantity(suffix, "s", "a time", 0.0)
        if kind == "markov" and suffix in tables["noise"].table:
            tables["noise"].fail("the noise of a markov state follows from its sigma and "
                                 "correlation (q = 2 sigma^2 / tau); do not give it", suffix)
        if kind != "markov" and (distance or tau):
            tables["correlation_distance"].fail(f"a {kind} state has no correlation", suffix)
        try:
            states.append(ErrorState(f"{name}.{suffix}", unit, sigma, kind, noise, distance, tau))
        except InputError as exc:
            raise exc.located(source=r.source, where=r.where) from None
    return Block(btype, name, str(r.table.get("group", btype.description)), tuple(states))
