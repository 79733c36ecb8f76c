"""Variant FMUs of the same physics under another face: names, units, FMU capabilities. The
`oem_demo` and `box_demo` variants stand in for OEM vehicle FMUs in the swap-in tests and examples:
nothing of our canonical naming shows through, so they can only be used through a signal map. They
differ from each other in every number (parameter sets), naming convention and unit, and in what
they declare (box_demo declares its air density and axle ratio, oem_demo neither), and in their
actuator (oem_demo's brakes blend the lagging engine's excess away, box_demo's do not)."""

from __future__ import annotations

from dataclasses import dataclass, field
from math import pi

MPH = 0.44704  # m/s, exactly
MILE = 1609.344  # m, exactly


@dataclass(frozen=True)
class Variant:
    params: str  # parameter set in models/params
    model_identifier: str
    model_name: str
    description: str
    can_get_and_set_state: bool = True
    declares_mass_range: bool = True  # vehicle_mass min/max = the parameter set's mass range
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
    "box_demo": Variant(
        params="box_demo",
        model_identifier="BoxDemoTruck",
        model_name="Box truck demo (10-speed direct, torque lag)",
        description="Second OEM stand-in: dotted names, US units, 10 gears, 0.45 s engine-torque lag "
                    "both ways (no brake blending)",
        can_get_and_set_state=False,
        renames={
            "wheel_torque_request": ("Ctrl.WheelTorqueDemand", "N.m", 1.0, 0.0),
            "road_grade": ("Env.RoadGradeAngle", "deg", 180.0 / pi, 0.0),
            "gear_request": ("Ctrl.GearDemand", None, 1.0, 0.0),
            "vehicle_mass": ("Chassis.GrossMass", "kg", 1.0, 0.0),
            "air_density": ("Env.AirDensity", "kg/m3", 1.0, 0.0),
            "final_drive_ratio": ("Axle.Ratio", "1", 1.0, 0.0),
            "vehicle_speed": ("Chassis.Speed", "mph", 1.0 / MPH, 0.0),
            "vehicle_acceleration": ("Chassis.Accel", "m/s2", 1.0, 0.0),
            "distance": ("Chassis.Odometer", "mi", 1.0 / MILE, 0.0),
            "engine_speed": ("Engine.Speed", "1/min", 30.0 / pi, 0.0),
            "engine_torque": ("Engine.Torque", "N.m", 1.0, 0.0),
            "engine_max_torque": ("Engine.TorqueLimit", "N.m", 1.0, 0.0),
            "fuel_rate": ("Engine.FuelFlow", "g/h", 3600.0, 0.0),
            "fuel_mass": ("Engine.FuelConsumed", "kg", 1e-3, 0.0),
            "wheel_torque": ("Driveline.WheelTorque", "N.m", 1.0, 0.0),
            "gear": ("Gearbox.Gear", None, 1.0, 0.0),
            "shift_in_progress": ("Gearbox.Shifting", None, 1.0, 0.0),
            "gear_refused": ("Gearbox.DemandRejected", None, 1.0, 0.0),
        },
    ),
}
