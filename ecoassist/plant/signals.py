"""Canonical plant signals (DESIGN.md): the names and SI units everything above the plant sees."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Signal:
    name: str
    kind: Literal["input", "output", "parameter"]
    type: Literal["Real", "Integer", "Boolean"]
    unit: str | None
    required: bool


SIGNALS: tuple[Signal, ...] = (
    Signal("wheel_torque_request", "input", "Real", "N.m", True),
    Signal("gear_request", "input", "Integer", None, True),
    Signal("road_grade", "input", "Real", "rad", False),
    Signal("vehicle_mass", "parameter", "Real", "kg", False),
    Signal("vehicle_speed", "output", "Real", "m/s", True),
    Signal("vehicle_acceleration", "output", "Real", "m/s2", False),
    Signal("distance", "output", "Real", "m", False),
    Signal("engine_speed", "output", "Real", "rad/s", False),
    Signal("engine_torque", "output", "Real", "N.m", False),
    Signal("engine_max_torque", "output", "Real", "N.m", False),
    Signal("fuel_rate", "output", "Real", "g/s", True),
    Signal("fuel_mass", "output", "Real", "g", False),
    Signal("wheel_torque", "output", "Real", "N.m", False),
    Signal("gear", "output", "Integer", None, True),
    Signal("shift_in_progress", "output", "Boolean", None, False),
    Signal("gear_refused", "output", "Boolean", None, False),
)
BY_NAME: dict[str, Signal] = {s.name: s for s in SIGNALS}
OUTPUTS: tuple[str, ...] = tuple(s.name for s in SIGNALS if s.kind == "output")
