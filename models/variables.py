"""The truck's variable table: the one list from which the FMU's C data layout and its
modelDescription.xml are generated.

Each variable has an FMI name and unit, and a `key`: the internal SI quantity of the runtime it
shows. `scale` and `offset` convert internal SI values to the variable's unit
(external = internal * scale + offset), so a variant FMU can show the same physics under other
names and units (km/h, rpm, kg/h) without touching the runtime.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from ecoassist.models.parameters import TruckParameters
from ecoassist.models.truck import PARAM_NAMES, TruckModel, param_values

VarType = Literal["Real", "Integer", "Boolean"]
Causality = Literal["parameter", "input", "output", "local"]
Variability = Literal["fixed", "tunable", "discrete", "continuous"]


@dataclass(frozen=True)
class Variable:
    name: str
    type: VarType
    causality: Causality
    variability: Variability
    unit: str | None
    description: str
    start: float | int | bool | None = None
    min: float | None = None
    max: float | None = None
    key: str = ""  # internal quantity; defaults to the name
    scale: float = 1.0
    offset: float = 0.0

    @property
    def internal_key(self) -> str:
        return self.key or self.name


# Units of the internal quantities; `models/units.py` knows their SI base-unit exponents.
_PARAM_META: dict[str, tuple[str, str, float | None, float | None]] = {
    "vehicle_mass": ("kg", "Vehicle mass (tunable between episodes)", 1000.0, 60000.0),
    "frontal_area": ("m2", "Frontal area A", 0.1, 30.0),
    "drag_coefficient": ("1", "Aerodynamic drag coefficient c_d", 0.0, 3.0),
    "air_density": ("kg/m3", "Air density rho", 0.5, 2.0),
    "rolling_resistance": ("1", "Rolling resistance coefficient f", 0.0, 0.1),
    "wheel_radius": ("m", "Dynamic wheel radius r_w", 0.1, 2.0),
    "gravity": ("m/s2", "Gravitational acceleration g", 9.0, 10.5),
    "driveline_efficiency": ("1", "Gearbox and axle efficiency eta", 0.5, 1.0),
    "brake_max_deceleration": ("m/s2", "Service-brake deceleration limit", 0.5, 12.0),
}


def truck_variables(params: TruckParameters) -> list[Variable]:
    """The built-in truck's variables with FMI names = canonical names (docs/ARCHITECTURE.md), SI units."""
    n = params.n_gears
    pv = param_values(params)
    out: list[Variable] = []
    for name, value in zip(PARAM_NAMES, pv, strict=True):
        unit, desc, lo, hi = _PARAM_META[name]
        variability: Variability = "tunable" if name == "vehicle_mass" else "fixed"
        out.append(Variable(name, "Real", "parameter", variability, unit, desc, float(value), lo, hi))
    t = params.transmission
    out += [
        Variable("final_drive_ratio", "Real", "parameter", "fixed", "1", "Final drive ratio", t.final_drive_ratio,
                 0.5, 20.0),
        Variable("shift_time", "Real", "parameter", "fixed", "s", "AMT traction interruption per shift",
                 t.shift_time_s, 0.0, 10.0),
        Variable("initial_speed", "Real", "parameter", "fixed", "m/s", "Vehicle speed at initialization", 0.0,
                 0.0, 60.0),
        Variable("initial_gear", "Integer", "parameter", "fixed", None, "Gear at initialization", 1, 1, n),
        # derived from the transmission and engine data (models/truck.py launch_gear_max), not typed in
        Variable("launch_gear_max", "Integer", "parameter", "fixed", None,
                 "Highest gear in which the clutch may slip to launch (VECTO start-gear rule)",
                 TruckModel.from_parameters(params).launch_gear_max, 1, n),
    ]
    out += [
        Variable(f"gear_ratio_{i + 1}", "Real", "parameter", "fixed", "1", f"Gearbox ratio of gear {i + 1}",
                 r, 0.1, 50.0)
        for i, r in enumerate(t.gear_ratios)
    ]
    out += [
        Variable("wheel_torque_request", "Real", "input", "continuous", "N.m",
                 "Requested wheel torque (traction > 0, braking < 0)", 0.0),
        Variable("road_grade", "Real", "input", "continuous", "rad", "Road grade angle (uphill > 0)", 0.0,
                 -0.3, 0.3),
        Variable("gear_request", "Integer", "input", "discrete", None, "Requested gear 1..N", 1, 1, n),
        Variable("vehicle_speed", "Real", "output", "continuous", "m/s", "Vehicle speed"),
        Variable("vehicle_acceleration", "Real", "output", "continuous", "m/s2",
                 "Mean acceleration over the last communication step"),
        Variable("distance", "Real", "output", "continuous", "m", "Distance travelled"),
        Variable("engine_speed", "Real", "output", "continuous", "rad/s", "Engine speed"),
        Variable("engine_torque", "Real", "output", "continuous", "N.m", "Engine torque (motoring < 0)"),
        Variable("engine_max_torque", "Real", "output", "continuous", "N.m",
                 "Full-load torque at the current engine speed"),
        Variable("fuel_rate", "Real", "output", "continuous", "g/s", "Fuel mass flow"),
        Variable("fuel_mass", "Real", "output", "continuous", "g", "Fuel used since initialization"),
        Variable("wheel_torque", "Real", "output", "continuous", "N.m",
                 "Delivered wheel torque (engine and service brakes)"),
        Variable("gear", "Integer", "output", "discrete", None, "Engaged gear (target gear while shifting)"),
        Variable("shift_in_progress", "Boolean", "output", "discrete", None,
                 "True while a shift interrupts traction"),
        Variable("gear_refused", "Boolean", "output", "discrete", None,
                 "True when the last gear request was refused (over-speed or lugging)"),
    ]
    return out


def rename(variables: list[Variable], renames: dict[str, tuple[str, str | None, float, float]]) -> list[Variable]:
    """A variant table: {canonical name: (new name, new unit, scale, offset)}; the key stays canonical."""
    result = []
    for v in variables:
        if v.name in renames:
            new_name, unit, scale, offset = renames[v.name]

            def conv(x, scale=scale, offset=offset, real=v.type == "Real"):
                return x * scale + offset if real else x

            result.append(
                replace(
                    v,
                    name=new_name,
                    unit=unit,
                    key=v.internal_key,
                    scale=scale,
                    offset=offset,
                    start=None if v.start is None else conv(v.start),
                    min=None if v.min is None else conv(v.min),
                    max=None if v.max is None else conv(v.max),
                )
            )
        else:
            result.append(v)
    return result
