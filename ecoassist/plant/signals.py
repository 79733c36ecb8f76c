"""Canonical plant signals: the names and SI units everything above the plant sees, which of them a
plant must provide, and the record of outputs a plant returns (`PlantOutputs`, generated from the
table, so the table is the one place their names and order are written).

Required signals must be mapped; a plant without them is refused when it is opened. An optional
output a plant does not map follows one declared rule (`absent`):
- "derived": the plant derives it from required outputs, exactly as the consumers need it
  (acceleration: the speed change over the step; distance and fuel mass: trapezoidal integrals of
  speed and fuel rate from the reset);
- "false": a Boolean flag the plant does not report reads False (no shift, no refusal);
- "none": the value is absent: it reads None, is left out of `as_dict()` and of check-fmu's
  comparisons, and its trace column is empty; a consumer that needs it says so when it starts
  (the power-reserve reward term, `identify`'s engine-speed experiments).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

Absent = Literal["", "derived", "false", "none"]


@dataclass(frozen=True)
class Signal:
    name: str
    kind: Literal["input", "output", "parameter"]
    type: Literal["Real", "Integer", "Boolean"]
    unit: str | None
    required: bool
    uses: str  # what uses it (the README's table)
    absent: Absent = ""  # the rule when an optional signal is not mapped


SIGNALS: tuple[Signal, ...] = (
    Signal("wheel_torque_request", "input", "Real", "N.m", True, "the controller's (filtered) torque"),
    Signal("gear_request", "input", "Integer", None, True, "the controller's gear"),
    Signal("road_grade", "input", "Real", "rad", False, "the scenario's grade profile (unmapped: not sent)"),
    Signal("vehicle_mass", "parameter", "Real", "kg", False,
           "the scenario's mass (unmapped: the FMU keeps its own mass)"),
    Signal("air_density", "parameter", "Real", "kg/m3", False, "identify (C_d·A from the drag force)"),
    Signal("final_drive_ratio", "parameter", "Real", "1", False, "identify (axle ratio apart from the gear ratios)"),
    Signal("vehicle_speed", "output", "Real", "m/s", True, "everything: radar, driver, ECBF, reward, metrics"),
    Signal("vehicle_acceleration", "output", "Real", "m/s2", False, "reward (tracking), observation, identify",
           "derived"),
    Signal("distance", "output", "Real", "m", False, "gap to the lead, grade profile, metrics", "derived"),
    Signal("engine_speed", "output", "Real", "rad/s", False, "power-reserve reward term, identify", "none"),
    Signal("engine_torque", "output", "Real", "N.m", False, "power-reserve reward term, identify", "none"),
    Signal("engine_max_torque", "output", "Real", "N.m", False, "power-reserve reward term, identify", "none"),
    Signal("fuel_rate", "output", "Real", "g/s", True, "reward (fuel), identify (fuel map)"),
    Signal("fuel_mass", "output", "Real", "g", False, "metrics (MPG, L/100 km)", "derived"),
    Signal("wheel_torque", "output", "Real", "N.m", False, "traces, identify (efficiency, brakes)", "none"),
    Signal("gear", "output", "Integer", None, True, "gear logic, observation, metrics (shifts)"),
    Signal("shift_in_progress", "output", "Boolean", None, False, "baseline dwell, observation, identify", "false"),
    Signal("gear_refused", "output", "Boolean", None, False, "traces", "false"),
)
BY_NAME: dict[str, Signal] = {s.name: s for s in SIGNALS}
_OUTPUT_SIGNALS = tuple(s for s in SIGNALS if s.kind == "output")
OUTPUTS: tuple[str, ...] = tuple(s.name for s in _OUTPUT_SIGNALS)
PARAMETERS: tuple[str, ...] = tuple(s.name for s in SIGNALS if s.kind == "parameter")
# the power-reserve reward term (world/car_following.py) needs these three
ENGINE_OUTPUTS: tuple[str, ...] = ("engine_speed", "engine_torque", "engine_max_torque")

_PYTHON_TYPE = {"Real": float, "Integer": int, "Boolean": bool}


def _field_type(s: Signal) -> object:
    t = _PYTHON_TYPE[s.type]
    return t | None if s.absent == "none" else t


_OutputFields = NamedTuple("_OutputFields", [(s.name, _field_type(s)) for s in _OUTPUT_SIGNALS])


class PlantOutputs(_OutputFields):
    """The outputs at the end of a step, canonical SI, one field per output signal in the table's order.
    A tuple, so that building one in the plant's step is cheap; read it by field name."""

    __slots__ = ()

    def as_dict(self) -> dict[str, float | int | bool]:
        """The outputs the plant has (absent ones, None, left out)."""
        return {name: value for name, value in zip(self._fields, self, strict=True) if value is not None}
