"""Vehicle spec files: the nominal model of a foreign vehicle FMU as YAML (what the ECBF and the
baseline need), with its engine maps in a JSON file beside it. `ecoassist identify` writes both;
users may write them by hand from their vehicle's data sheet.

    name: my_truck
    mass_kg: 7500                 # default; mass_range_kg bounds the randomization
    mass_range_kg: [5000, 10000]
    wheel_radius_m: 0.43
    cda_m2: 4.86                  # drag coefficient x frontal area
    rolling_resistance: 0.0075
    brake_max_deceleration_mps2: 5.0
    gear_ratios: [6.7, 3.8, 2.29, 1.48, 1.0, 0.73]
    final_drive_ratio: 4.18
    efficiency: 0.95
    shift_time_s: 2.0
    launch_gear_max: 2            # highest gear the clutch may slip in to launch (default 1: unknown)
    torque_lag: {time_constant_s: 0.3, release_time_constant_s: 0.0}  # wheel-torque response (default: none)
    idle_speed_rpm: 600
    governor_speed_rpm: 2600
    engine_maps: my_truck_maps.json   # regular grids: full load, motoring, fuel map
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ecoassist.errors import ConfigError
from ecoassist.io import write_all_atomic
from ecoassist.models.config_file import load_model
from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.vehicle.spec import ActuatorLag, Grid1D, Grid2D, VehicleSpec


class TorqueLagFile(BaseModel):
    """The wheel torque's response to its request (spec.ActuatorLag); the fit quality as identified."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    time_constant_s: float = Field(0.0, ge=0, le=5, description="first-order lag of rising torque")
    release_time_constant_s: float = Field(0.0, ge=0, le=5, description="of falling torque (0: the brakes blend)")
    dead_time_s: float = Field(0.0, ge=0, le=2)
    residual_rms: float = Field(0.0, ge=0, description="of the step fits, as a fraction of the step")
    r2: float = Field(1.0, le=1)

    def lag(self) -> ActuatorLag:
        return ActuatorLag(**self.model_dump())


class VehicleSpecFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: str
    mass_kg: float = Field(gt=0)
    mass_range_kg: tuple[float, float]
    wheel_radius_m: float = Field(gt=0, lt=3)
    cda_m2: float = Field(gt=0, lt=30)
    rolling_resistance: float = Field(ge=0, lt=0.1)
    air_density_kgpm3: float = Field(1.225, gt=0)
    gravity_mps2: float = Field(9.81, gt=0)
    brake_max_deceleration_mps2: float = Field(gt=0, le=12)
    gear_ratios: list[float] = Field(min_length=1, max_length=32)
    final_drive_ratio: float = Field(gt=0)
    efficiency: float = Field(gt=0, le=1)
    shift_time_s: float = Field(ge=0, le=10)
    # 1 when unknown: every truck launches in first gear, so the baseline and masks stay feasible
    launch_gear_max: int = Field(1, ge=1, description="highest gear the clutch may slip in to launch")
    idle_speed_rpm: float = Field(gt=0)
    governor_speed_rpm: float = Field(gt=0)
    fuel_density_kgpl: float = Field(0.85, gt=0.7, lt=1.0)
    acceleration_residual_mps2: float = Field(0.0, ge=0, le=5, description="robust ECBF margin (identified)")
    torque_lag: TorqueLagFile = TorqueLagFile()
    engine_maps: str

    @model_validator(mode="after")
    def _consistent(self) -> VehicleSpecFile:
        lo, hi = self.mass_range_kg
        if not 0 < lo <= self.mass_kg <= hi:
            raise ValueError(f"mass_kg={self.mass_kg} is outside mass_range_kg={list(self.mass_range_kg)}")
        if any(a <= b for a, b in zip(self.gear_ratios, self.gear_ratios[1:], strict=False)):
            raise ValueError("gear_ratios must be strictly decreasing (gear 1 first)")
        if self.launch_gear_max > len(self.gear_ratios):
            raise ValueError(f"launch_gear_max={self.launch_gear_max} exceeds the {len(self.gear_ratios)} gears")
        if self.governor_speed_rpm <= self.idle_speed_rpm:
            raise ValueError("governor_speed_rpm must exceed idle_speed_rpm")
        return self


def _grid(maps: dict, key: str, path: Path) -> np.ndarray:
    try:
        arr = np.asarray(maps[key], dtype=float)
    except KeyError:
        raise ConfigError(f"{path}: engine maps lack {key!r}") from None
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: {key!r} is not numeric") from None
    if not np.isfinite(arr).all():
        raise ConfigError(f"{path}: {key!r} has non-finite values")
    return arr


def load_vehicle_spec(path: str | Path) -> VehicleSpec:
    path = Path(path)
    f = load_model(VehicleSpecFile, path, "vehicle spec", ConfigError)
    maps_path = (path.parent / f.engine_maps).resolve()
    try:
        maps = json.loads(maps_path.read_text())
    except (OSError, ValueError) as exc:  # ValueError: not JSON, or not UTF-8
        raise ConfigError(f"{path}: engine maps {maps_path}: {exc}") from None
    speed = _grid(maps, "speed_radps", maps_path)
    torque = _grid(maps, "torque_nm", maps_path)
    fuel = _grid(maps, "fuel_gps", maps_path)
    full, drag = _grid(maps, "full_load_nm", maps_path), _grid(maps, "motoring_nm", maps_path)
    if fuel.shape != (speed.size, torque.size) or full.shape != speed.shape or drag.shape != speed.shape:
        raise ConfigError(f"{maps_path}: grid shapes disagree (fuel {fuel.shape}, speed {speed.size}, torque "
                          f"{torque.size})")
    for name, g in (("speed_radps", speed), ("torque_nm", torque)):
        if g.size < 2 or not np.allclose(np.diff(g), g[1] - g[0]) or g[1] <= g[0]:
            raise ConfigError(f"{maps_path}: {name} must be a regular increasing grid")
    return VehicleSpec(
        name=f.name, mass_kg=f.mass_kg, mass_min_kg=f.mass_range_kg[0], mass_max_kg=f.mass_range_kg[1],
        wheel_radius_m=f.wheel_radius_m, frontal_area_m2=f.cda_m2, drag_coefficient=1.0,
        rolling_resistance=f.rolling_resistance, air_density_kgpm3=f.air_density_kgpm3, gravity_mps2=f.gravity_mps2,
        gear_ratios=tuple(f.gear_ratios), final_drive_ratio=f.final_drive_ratio, efficiency=f.efficiency,
        brake_max_deceleration_mps2=f.brake_max_deceleration_mps2, shift_time_s=f.shift_time_s,
        idle_speed_radps=f.idle_speed_rpm * RPM_TO_RADPS, governor_speed_radps=f.governor_speed_rpm * RPM_TO_RADPS,
        fuel_density_kgpl=f.fuel_density_kgpl, full_load=Grid1D.of(speed, full), motoring=Grid1D.of(speed, drag),
        fuel_map=Grid2D.of(speed, torque, fuel),
        max_fuel_rate_gps=max(float(np.interp(full[i], torque, fuel[i])) for i in range(speed.size)),
        acceleration_residual_mps2=f.acceleration_residual_mps2, launch_gear_max=f.launch_gear_max,
        torque_lag=f.torque_lag.lag(),
    )


def save_vehicle_spec(spec: VehicleSpec, path: Path, grids: dict[str, np.ndarray], extra: dict | None = None) -> None:
    """Write a spec YAML and its maps JSON (`grids`: speed_radps, torque_nm, fuel_gps, full_load_nm,
    motoring_nm), both or neither; `extra` (fit residuals, provenance) goes into the YAML as comments."""
    write_all_atomic(vehicle_spec_files(spec, path, grids, extra))


def vehicle_spec_files(spec: VehicleSpec, path: Path, grids: dict[str, np.ndarray], extra: dict | None = None
                       ) -> dict[Path, str]:
    """The contents of `save_vehicle_spec`'s two files, by path."""
    maps_name = path.stem + "_maps.json"
    maps = json.dumps({k: np.asarray(v).tolist() for k, v in grids.items()}, indent=2) + "\n"
    body = {
        "name": spec.name,
        "mass_kg": spec.mass_kg,
        "mass_range_kg": [spec.mass_min_kg, spec.mass_max_kg],
        "wheel_radius_m": spec.wheel_radius_m,
        "cda_m2": spec.frontal_area_m2 * spec.drag_coefficient,
        "rolling_resistance": spec.rolling_resistance,
        "air_density_kgpm3": spec.air_density_kgpm3,
        "gravity_mps2": spec.gravity_mps2,
        "brake_max_deceleration_mps2": spec.brake_max_deceleration_mps2,
        "gear_ratios": list(spec.gear_ratios),
        "final_drive_ratio": spec.final_drive_ratio,
        "efficiency": spec.efficiency,
        "shift_time_s": spec.shift_time_s,
        "launch_gear_max": spec.launch_gear_max,
        "idle_speed_rpm": spec.idle_speed_radps / RPM_TO_RADPS,
        "governor_speed_rpm": spec.governor_speed_radps / RPM_TO_RADPS,
        "fuel_density_kgpl": spec.fuel_density_kgpl,
        "acceleration_residual_mps2": spec.acceleration_residual_mps2,
        "torque_lag": {k: float(getattr(spec.torque_lag, k)) for k in TorqueLagFile.model_fields},
        "engine_maps": maps_name,
    }
    body = {k: (float(v) if isinstance(v, float | np.floating) else [float(x) for x in v] if isinstance(v, list) else v)
            for k, v in body.items()}
    header = "".join(f"# {line}\n" for line in yaml.safe_dump(extra or {}, sort_keys=False).splitlines())
    return {path.parent / maps_name: maps, path: header + yaml.safe_dump(body, sort_keys=False)}
