"""Units the project knows: SI base-unit exponents and the affine map to the SI unit of the same
dimension (si = factor * value + offset). Used for the FMU's UnitDefinitions and to check that a
signal map's conversion agrees with the units it claims.

Angles are dimensionless, as in SI (rad = 1), so a road grade may be given in % (of a radian:
100·θ, which is the usual percent grade 100·tan θ to within 0.03 % up to 3 % grade)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Unit:
    exponents: tuple[tuple[str, int], ...]  # SI base units, e.g. (("m", 1), ("s", -1))
    factor: float = 1.0
    offset: float = 0.0

    @property
    def dimension(self) -> tuple[tuple[str, int], ...]:
        return tuple(sorted(self.exponents))


_KG, _M, _S = ("kg", 1), ("m", 1), ("s", 1)
UNITS: dict[str, Unit] = {
    "1": Unit(()),
    "%": Unit((), 0.01),
    "kg": Unit((_KG,)),
    "t": Unit((_KG,), 1000.0),
    "g": Unit((_KG,), 1e-3),
    "m": Unit((_M,)),
    "km": Unit((_M,), 1000.0),
    "mi": Unit((_M,), 1609.344),  # international mile, exactly
    "m2": Unit((("m", 2),)),
    "kg/m3": Unit((_KG, ("m", -3))),
    "s": Unit((_S,)),
    "h": Unit((_S,), 3600.0),
    "m/s": Unit((_M, ("s", -1))),
    "km/h": Unit((_M, ("s", -1)), 1 / 3.6),
    "mph": Unit((_M, ("s", -1)), 0.44704),
    "m/s2": Unit((_M, ("s", -2))),
    "N": Unit((_KG, _M, ("s", -2))),
    "N.m": Unit((_KG, ("m", 2), ("s", -2))),
    "kN.m": Unit((_KG, ("m", 2), ("s", -2)), 1000.0),
    "W": Unit((_KG, ("m", 2), ("s", -3))),
    "kW": Unit((_KG, ("m", 2), ("s", -3)), 1000.0),
    "rad": Unit(()),
    "deg": Unit((), math.pi / 180.0),
    "rad/s": Unit((("s", -1),)),
    "rpm": Unit((("s", -1),), math.pi / 30.0),
    "1/min": Unit((("s", -1),), math.pi / 30.0),
    "g/s": Unit((_KG, ("s", -1)), 1e-3),
    "g/h": Unit((_KG, ("s", -1)), 1e-3 / 3600.0),
    "kg/h": Unit((_KG, ("s", -1)), 1 / 3600.0),
    "kg/s": Unit((_KG, ("s", -1))),
}


def lookup(unit: str) -> Unit | None:
    return UNITS.get(unit)


def conversion(from_unit: str, to_unit: str) -> tuple[float, float]:
    """(factor, offset) with value_in_to = factor * value_in_from + offset; raises if incompatible."""
    a, b = UNITS.get(from_unit), UNITS.get(to_unit)
    if a is None or b is None:
        missing = from_unit if a is None else to_unit
        raise KeyError(f"unknown unit {missing!r}")
    if a.dimension != b.dimension:
        raise ValueError(f"units {from_unit!r} and {to_unit!r} have different dimensions")
    factor = a.factor / b.factor
    offset = (a.offset - b.offset) / b.factor
    return factor, offset
