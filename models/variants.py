"""Variant FMUs of the same physics under another face: names, units, FMU capabilities. The
`oem_demo` variant stands in for an OEM's vehicle FMU in the swap-in tests and examples: nothing
of our canonical naming shows through, so it can only be used through a signal map."""

from __future__ import annotations

from dataclasses import dataclass, field
from math import pi


@dataclass(frozen=True)
class Variant:
    params: str  # parameter set in models/params
    model_identifier: str
    model_name: str
    description: str
    can_get_and_set_state: bool = True
    # canonical name -> (FMU name, unit, scale, offset): external = internal_SI * scale + offset
    renames: dict[str, tuple[str, str | None, float, float]] = field(default_factory=dict)


VARIANTS: dict[str, Variant] = {
    "oem_demo": Variant(
        params="oem_demo",
        model_identifier="OemDemoTruck",
        model_name="OEM demo truck (6-speed MT, torque lag)",
        description="Stand-in for an OEM vehicle FMU: other names and units, 6 gears, engine-torque lag",
        can_get_and_set_state=False,
        renames={
            "wheel_torque_request": ("TqWhlReq", "kN.m", 1e-3, 0.0),
            "road_grade": ("RoadSlope", "%", 100.0, 0.0),
            "gear_request": ("GearReq", None, 1.0, 0.0),
            "vehicle_mass": ("VehMass", "t", 1e-3, 0.0),
            "vehicle_speed": ("VehSpd", "km/h", 3.6, 0.0),
            "vehicle_acceleration": ("VehAccel", "m/s2", 1.0, 0.0),
            "distance": ("Odometer", "km", 1e-3, 0.0),
            "engine_speed": ("EngSpd", "rpm", 30.0 / pi, 0.0),
            "engine_torque": ("EngTq", "N.m", 1.0, 0.0),
            "engine_max_torque": ("EngTqMax", "N.m", 1.0, 0.0),
            "fuel_rate": ("FuelFlow", "kg/h", 3.6, 0.0),
            "fuel_mass": ("FuelUsed", "kg", 1e-3, 0.0),
            "wheel_torque": ("TqWhl", "kN.m", 1e-3, 0.0),
            "gear": ("GearAct", None, 1.0, 0.0),
            "shift_in_progress": ("ShiftActv", None, 1.0, 0.0),
            "gear_refused": ("GearReqRej", None, 1.0, 0.0),
        },
    ),
}
