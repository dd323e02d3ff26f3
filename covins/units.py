"""Quantities with units at the boundary of covins.

Everything inside covins is SI: metres, seconds, radians, m/s^2, rad/s.
Input files write quantities as strings in the units of navigation data sheets
("0.5 g", "280 kt", "3 deg", "10 nmi", "0.07 deg/hr/g^2"); this module turns
them into SI floats with `pint <https://pint.readthedocs.io>`_, and checks that
the unit fits the quantity.

Navigation units differ from a general unit library in a few places; covins
fixes them explicitly:

============  ==============================  ================================
written       covins reads it as              why
============  ==============================  ================================
``g``         standard gravity 9.80665 m/s^2  pint's ``g`` is the gram
``micro-g``   1e-6 standard gravity           pint's ``ug`` is the microgram
``milli-g``   1e-3 standard gravity
``kt``        knot (1852 m/h)                 as pint
``nmi``       nautical mile (1852 m)          as pint
``ug``, ``mg``, ``nm``  refused               microgram, milligram, nanometre
                                              are never navigation units here
============  ==============================  ================================

Angles are dimensionless in pint, so "3 ppm" would pass for an angle and
"3 deg" for a scale factor. :func:`parse_quantity` therefore also counts the
exponent of angular units (radian, degree, arcminute, arcsecond, ...) and
checks it against the quantity's *kind*.

The seed's CONVRT routine uses 1 g = 32.2 ft/s^2; covins uses standard
gravity (32.174 ft/s^2), 0.08 % less.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import pint

__all__ = ["Kind", "KINDS", "UnitError", "kind_of", "parse_quantity", "registry", "to_si", "from_si"]


class UnitError(ValueError):
    """A quantity string that cannot be read, or whose unit does not fit."""


@dataclass(frozen=True)
class Kind:
    """What a quantity must be, given by its SI unit.

    A quantity fits a kind when it has the same pint dimensionality as
    ``si_unit`` and the same net exponent of angular units (so that "3 ppm"
    is not an angle and "3 deg" not a ratio).

    Attributes
    ----------
    name : str
        Name used in messages ("angle", "speed", ...).
    si_unit : str
        The internal unit, e.g. ``"m/s"``, ``"rad*s/m"``; ``""`` for a ratio.
        Any unit of the same dimension serves as the reference (``"nmi/hr"``).
    example : str
        An example string shown in error messages.
    """

    name: str
    si_unit: str
    example: str = ""

    @functools.cached_property
    def _reference(self):
        return registry().Quantity(1.0, _translate(self.si_unit) if self.si_unit else "")

    @property
    def dimensionality(self) -> dict:
        return dict(self._reference.dimensionality)

    @property
    def angle_power(self) -> float:
        return _angle_power(self._reference)


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        Kind("time", "s", "'28.5 s'"),
        Kind("length", "m", "'10 nmi' or '900 ft'"),
        Kind("speed", "m/s", "'280 kt'"),
        Kind("acceleration", "m/s^2", "'0.5 g'"),
        Kind("angle", "rad", "'3 deg'"),
        Kind("angular_rate", "rad/s", "'10 deg/s' or '0.025 deg/hr'"),
        Kind("ratio", "", "'70 ppm' or '0.03'"),
    )
}


def kind_of(si_unit: str, name: str | None = None, example: str = "") -> Kind:
    """A :class:`Kind` for any SI unit, e.g. ``kind_of("rad^2/s^3", "gyro noise density")``."""
    for kind in KINDS.values():
        if kind.si_unit == si_unit:
            return kind
    return _kind_cache(si_unit, name or si_unit, example)


@functools.cache
def _kind_cache(si_unit: str, name: str, example: str) -> Kind:
    return Kind(name, si_unit, example)


# Angular units of pint's default registry; their exponents are summed to
# tell an angle from a plain number.
_ANGLE_UNITS = frozenset(
    {"radian", "degree", "arcminute", "arcsecond", "milliarcsecond", "turn",
     "revolution", "grade", "gon", "cycle", "steradian"}
)

# Tokens a general unit library reads differently from a navigation engineer.
_REFUSED = {
    "ug": "'ug' is the microgram; write 'micro-g' for 1e-6 standard gravity",
    "µg": "'µg' is the microgram; write 'micro-g' for 1e-6 standard gravity",
    "μg": "'μg' is the microgram; write 'micro-g' for 1e-6 standard gravity",
    "mg": "'mg' is the milligram; write 'milli-g' for 1e-3 standard gravity",
    "nm": "'nm' is the nanometre; write 'nmi' for nautical miles",
    "gram": "covins has no mass quantities; 'g' alone means standard gravity",
}

_TOKEN = re.compile(r"(?<![\w.])([A-Za-zµμ_][\w-]*)")


@functools.cache
def registry() -> pint.UnitRegistry:
    """The covins unit registry: pint's defaults plus navigation units."""
    ureg = pint.UnitRegistry()
    ureg.define("nav_g = 9.80665 * meter / second ** 2")
    ureg.define("nav_micro_g = 1e-6 * nav_g")
    ureg.define("nav_milli_g = 1e-3 * nav_g")
    return ureg


def _translate(text: str) -> str:
    """Rewrite navigation unit tokens into the registry's names."""

    def swap(match: re.Match[str]) -> str:
        token = match.group(1)
        if token in _REFUSED:
            raise UnitError(_REFUSED[token])
        if token == "g":
            return "nav_g"
        if token in ("micro-g", "micro_g", "ug_"):
            return "nav_micro_g"
        if token in ("milli-g", "milli_g"):
            return "nav_milli_g"
        if "-" in token:
            raise UnitError(f"unknown unit {token!r}")
        return token

    return _TOKEN.sub(swap, text)


def _angle_power(quantity: pint.Quantity) -> float:
    return sum(exp for name, exp in quantity.unit_items() if name in _ANGLE_UNITS)


def _describe(quantity: pint.Quantity) -> str:
    """Name the kind a parsed quantity actually is, for error messages."""
    for kind in KINDS.values():
        if _fits(quantity, kind):
            name = kind.name.replace("_", " ")
            return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"
    dim = str(quantity.dimensionality)
    return f"of dimension {dim if dim != 'dimensionless' else 'none'}"


def _fits(quantity: pint.Quantity, kind: Kind) -> bool:
    return dict(quantity.dimensionality) == kind.dimensionality and math.isclose(
        _angle_power(quantity), kind.angle_power
    )


def parse_quantity(text: str | float | int, kind: str | Kind) -> float:
    """Read a quantity string and return its value in SI units.

    Parameters
    ----------
    text : str or number
        A magnitude followed by a unit, e.g. ``"0.5 g"``. A bare number is
        accepted only for the dimensionless ``ratio`` kind.
    kind : str or Kind
        One of :data:`KINDS` ("time", "length", "speed", "acceleration",
        "angle", "angular_rate", "ratio"), or any :func:`kind_of`.

    Returns
    -------
    float
        The magnitude in the SI unit of the kind (rad for angles).

    Raises
    ------
    UnitError
        If the text does not parse, or its unit does not fit the kind. The
        message says what was expected and what was found.
    """
    spec = KINDS[kind] if isinstance(kind, str) else kind
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise UnitError(f"expected {spec.name.replace('_', ' ')} as a string such as "
                        f"{spec.example}, got {text!r}")
    if not isinstance(text, str):
        if not spec.dimensionality and not spec.angle_power:
            return float(text)
        raise UnitError(f"expected {spec.name.replace('_', ' ')} with a unit, such as "
                        f"{spec.example}, got the bare number {text!r}")
    try:
        quantity = registry().Quantity(_translate(text.strip()))
    except UnitError as exc:
        raise UnitError(f"{exc} (in {text!r})") from None
    except (pint.errors.PintError, ValueError, TypeError, SyntaxError, AttributeError) as exc:
        raise UnitError(f"cannot read {text!r} as a quantity: {exc}") from None
    if not isinstance(quantity, pint.Quantity):  # a bare number in a string
        quantity = registry().Quantity(float(quantity))
    if not _fits(quantity, spec):
        example = f" (e.g. {spec.example})" if spec.example else f" (in {spec.si_unit or '1'})"
        raise UnitError(
            f"expected {spec.name.replace('_', ' ')}{example}, "
            f"got {text!r}, which is {_describe(quantity)}"
        )
    # pint's base units are SI, with the radian as the base of angles.
    value = float(quantity.to_base_units().magnitude)
    if not math.isfinite(value):
        raise UnitError(f"{text!r} is not a finite number")
    return value


def to_si(value: float, unit: str) -> float:
    """Convert a number in a navigation unit (e.g. ``"ft"``) to SI."""
    return float(registry().Quantity(value, _translate(unit)).to_base_units().magnitude)


def from_si(value, unit: str):
    """Convert SI value(s) to a navigation unit for reports (e.g. ``"kt"``).

    Works on numbers and numpy arrays; angles are taken to be in radians.
    """
    return value * _si_factor(unit)


@functools.cache
def _si_factor(unit: str) -> float:
    """How many ``unit`` make one SI unit of the same dimension."""
    quantity = registry().Quantity(1.0, _translate(unit))
    return 1.0 / float(quantity.to_base_units().magnitude)
