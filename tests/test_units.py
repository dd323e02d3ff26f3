"""Quantity strings at the boundary (covins.units).

References: unit definitions of NIST SP 811 (2008): 1 kt = 1852/3600 m/s,
1 ft = 0.3048 m, 1 nmi = 1852 m, standard gravity 9.80665 m/s^2; the seed's
unit table (MODEL.md section 2) for the navigation units.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from covins.units import UnitError, from_si, parse_quantity, to_si


@pytest.mark.parametrize("text, kind, si", [
    ("0.5 g", "acceleration", 0.5 * 9.80665),
    ("280 kt", "speed", 280 * 1852 / 3600),
    ("3 deg", "angle", 3 * math.pi / 180),
    ("10 nmi", "length", 18520.0),
    ("900 ft", "length", 900 * 0.3048),
    ("30 micro-g", "acceleration", 30e-6 * 9.80665),
    ("2 milli-g", "acceleration", 2e-3 * 9.80665),
    ("0.025 deg/hr", "angular_rate", 0.025 * math.pi / 180 / 3600),
    ("10 arcsec", "angle", 10 * math.pi / 180 / 3600),
    ("5.7735e-2 arcmin", "angle", 5.7735e-2 * math.pi / 180 / 60),
    ("70 ppm", "ratio", 70e-6),
    ("28.5 s", "time", 28.5),
    ("8 hr", "time", 28800.0),
    ("-90 deg", "angle", -math.pi / 2),
    ("1.8 ft/s^2", "acceleration", 1.8 * 0.3048),
])
def test_navigation_units_convert_to_si(text, kind, si):
    assert parse_quantity(text, kind) == pytest.approx(si, rel=1e-14)


@pytest.mark.parametrize("text, kind, message", [
    ("3 kt", "angle", "expected angle (e.g. '3 deg'), got '3 kt', which is a speed"),
    ("3 ppm", "angle", "which is a ratio"),
    ("3 deg", "ratio", "which is an angle"),
    ("20 ug", "acceleration", "'ug' is the microgram; write 'micro-g'"),
    ("5 mg", "acceleration", "'mg' is the milligram"),
    ("250 nm", "length", "'nm' is the nanometre; write 'nmi'"),
    ("0.5 gram", "acceleration", "no mass quantities"),
    ("fast", "speed", "cannot read 'fast'"),
    ("0.5", "acceleration", "which is a ratio"),
    ("1e999 ft", "length", "not a finite number"),
])
def test_units_that_do_not_fit_are_refused_with_a_clear_message(text, kind, message):
    with pytest.raises(UnitError) as info:
        parse_quantity(text, kind)
    assert message in str(info.value)


def test_bare_numbers_are_accepted_only_as_ratios():
    assert parse_quantity(0.03, "ratio") == 0.03
    with pytest.raises(UnitError, match="bare number"):
        parse_quantity(3, "angle")
    with pytest.raises(UnitError, match="as a string"):
        parse_quantity(True, "ratio")


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
@example(1.0)
@example(0.0)
def test_report_units_round_trip(value):
    for unit in ("ft", "kt", "deg", "deg/hr", "nmi", "ft/s", "micro-g", "ppm", "arcsec"):
        assert to_si(from_si(value, unit), unit) == pytest.approx(value, rel=1e-12, abs=1e-300)


def test_report_unit_factors():
    assert from_si(0.3048, "ft") == pytest.approx(1.0, rel=1e-15)
    assert from_si(1852 / 3600, "kt") == pytest.approx(1.0, rel=1e-15)
    assert from_si(math.pi, "deg") == pytest.approx(180.0, rel=1e-15)
    assert from_si(9.80665e-6, "micro-g") == pytest.approx(1.0, rel=1e-15)
