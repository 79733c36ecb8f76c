"""Parameter sets of the built-in truck: a validated schema and the YAML loader.

A parameter set names its data files relative to `models/data/`; `load_parameters` accepts a set's
name (`paper`, `realistic`) or a path to a YAML file of the same schema. Unknown keys and values out
of range are errors that name the key and the file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ecoassist.models.config_file import load_model

MODELS_DIR = Path(__file__).resolve().parent
DATA_DIR = MODELS_DIR / "data"
PARAMS_DIR = MODELS_DIR / "params"

Positive = Annotated[float, Field(gt=0)]

# The vehicle mass wherever none is given: a parameter set's, a scenario's, the paper's evaluation
# episode's (within the paper's 5-10 t).
DEFAULT_MASS_KG = 7500.0


class ParameterError(ValueError):
    """A parameter file that cannot be used; the message names the file and the key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class VehicleParams(_Strict):
    mass_kg: float = Field(DEFAULT_MASS_KG, gt=0, description="default vehicle mass")
    mass_min_kg: Positive = 5000.0
    mass_max_kg: Positive = 10000.0
    frontal_area_m2: Positive
    drag_coefficient: Positive
    wheel_radius_m: Positive
    rolling_resistance: float = Field(ge=0, lt=0.1)
    air_density_kgpm3: Positive = 1.2
    gravity_mps2: Positive = 9.81

    @model_validator(mode="after")
    def _mass_in_range(self) -> VehicleParams:
        if not self.mass_min_kg <= self.mass_kg <= self.mass_max_kg:
            raise ValueError(
                f"mass_kg={self.mass_kg} is outside [mass_min_kg, mass_max_kg] = "
                f"[{self.mass_min_kg}, {self.mass_max_kg}]"
            )
        return self


class EngineParams(_Strict):
    full_load_csv: str
    fuel_map_csv: str
    idle_speed_rpm: Positive = 600.0
    governor_speed_rpm: Positive = 2600.0
    grid_speed_step_rpm: Positive = 100.0
    grid_torque_step_nm: Positive = 20.0
    torque_lag_s: float = Field(0.0, ge=0, le=5, description="first-order engine-torque lag (0: none)")
    # true: the service brakes blend away what the lagging engine still delivers above the request, so a
    # falling request is met at once (the lag only slows rising torque); false: the brakes act on the
    # request only and the engine's torque falls with the lag too (the ECBF's relative-degree-3 case)
    brake_blending: bool = Field(True, description="brakes blend away the lagging engine's excess torque")


class TransmissionParams(_Strict):
    gear_ratios: list[Positive] = Field(min_length=1, max_length=32)
    final_drive_ratio: Positive
    efficiency: float = Field(gt=0, le=1)
    shift_time_s: float = Field(ge=0, le=10)
    # The load case that sets `launch_gear_max` (models/truck.py): VECTO's start-gear parameters, with
    # the defaults of its generic gearbox file (data/transmission/vecto_generic_MT_6.json: StartSpeed,
    # StartAcc, StartTqReserve).
    start_speed_mps: float = Field(2.0, gt=0, le=10, description="reference speed of the start-gear load case")
    start_acceleration_mps2: float = Field(0.6, gt=0, le=5, description="reference acceleration of that case")
    start_torque_reserve: float = Field(0.2, ge=0, lt=1, description="engine torque reserve required at start")

    @model_validator(mode="after")
    def _descending(self) -> TransmissionParams:
        r = self.gear_ratios
        if any(a <= b for a, b in zip(r, r[1:], strict=False)):
            raise ValueError(f"gear_ratios must be strictly decreasing (gear 1 first), got {r}")
        return self


class BrakeParams(_Strict):
    max_deceleration_mps2: float = Field(gt=0, le=12)


class FuelParams(_Strict):
    diesel_density_kgpl: float = Field(gt=0.7, lt=1.0)


class SimulationParams(_Strict):
    integration_step_s: float = Field(gt=0, le=0.1)


class SensorParams(_Strict):
    radar_range_m: Positive = 350.0


class TruckParameters(_Strict):
    name: str
    description: str = ""
    vehicle: VehicleParams
    engine: EngineParams
    transmission: TransmissionParams
    brakes: BrakeParams
    fuel: FuelParams
    simulation: SimulationParams
    sensor: SensorParams = SensorParams()

    @property
    def n_gears(self) -> int:
        return len(self.transmission.gear_ratios)

    def data_path(self, relative: str) -> Path:
        return DATA_DIR / relative

    def digest(self) -> str:
        """Hash of the values and of the data files they name: part of the FMU's GUID."""
        h = hashlib.sha256(json.dumps(self.model_dump(), sort_keys=True).encode())
        for rel in (self.engine.full_load_csv, self.engine.fuel_map_csv):
            h.update(self.data_path(rel).read_bytes())
        return h.hexdigest()


def available_parameter_sets() -> list[str]:
    return sorted(p.stem for p in PARAMS_DIR.glob("*.yaml"))


def load_parameters(name_or_path: str | Path = "paper") -> TruckParameters:
    """Load a named parameter set (`paper`, `realistic`) or a YAML file of the same schema."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PARAMS_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise ParameterError(
                f"unknown parameter set {name_or_path!r}; available: {', '.join(available_parameter_sets())}"
            )
    params = load_model(TruckParameters, path, "parameter", ParameterError)
    for rel in (params.engine.full_load_csv, params.engine.fuel_map_csv):
        if not params.data_path(rel).exists():
            raise ParameterError(f"{path}: engine data file {rel!r} not found under {DATA_DIR}")
    return params
