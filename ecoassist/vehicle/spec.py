"""The nominal vehicle model that sits above the plant seam: what the baseline, the ECBF and the
env's normalizers know about the truck. For the built-in truck it comes from the same parameter set
and engine data as the FMU; for a foreign FMU from its vehicle spec (or identification).

The functions are plain-Python scalar evaluations on regular grids (they run inside the env's
step, where numpy's per-call overhead would dominate); tests hold them to the CasADi model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecoassist.models.engine import EngineMaps
from ecoassist.models.parameters import TruckParameters
from ecoassist.models.truck import TruckModel, brake_limit_nm


@dataclass(frozen=True)
class Grid1D:
    x0: float
    dx: float
    values: tuple[float, ...]

    @classmethod
    def of(cls, x: np.ndarray, y: np.ndarray) -> Grid1D:
        dx = float(x[1] - x[0])
        if not np.allclose(np.diff(x), dx):
            raise ValueError("grid must be regular")
        return cls(float(x[0]), dx, tuple(float(v) for v in y))

    def __call__(self, x: float) -> float:
        n = len(self.values)
        s = (x - self.x0) / self.dx
        if s <= 0.0:
            return self.values[0]
        if s >= n - 1:
            return self.values[-1]
        i = int(s)
        f = s - i
        return self.values[i] + f * (self.values[i + 1] - self.values[i])


@dataclass(frozen=True)
class Grid2D:
    x0: float
    dx: float
    nx: int
    y0: float
    dy: float
    ny: int
    values: tuple[float, ...]  # row-major: values[i * ny + j] at (x_i, y_j)

    @classmethod
    def of(cls, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> Grid2D:
        return cls(float(x[0]), float(x[1] - x[0]), len(x), float(y[0]), float(y[1] - y[0]), len(y),
                   tuple(float(v) for v in z.ravel()))

    def __call__(self, x: float, y: float) -> float:
        sx = min(max((x - self.x0) / self.dx, 0.0), self.nx - 1.0)
        sy = min(max((y - self.y0) / self.dy, 0.0), self.ny - 1.0)
        i = min(int(sx), self.nx - 2)
        j = min(int(sy), self.ny - 2)
        fx, fy = sx - i, sy - j
        v, ny = self.values, self.ny
        a, b = v[i * ny + j], v[i * ny + j + 1]
        c, d = v[(i + 1) * ny + j], v[(i + 1) * ny + j + 1]
        return (1 - fx) * ((1 - fy) * a + fy * b) + fx * ((1 - fy) * c + fy * d)


@dataclass(frozen=True)
class ActuatorLag:
    """How the wheel torque follows its request: a first-order lag after a dead time, on the way up (the
    engine building torque) and on the way down (released torque: the brakes may blend it away at once).
    0 is no lag. The fit quality is that of the step experiments: the residual RMS as a fraction of the
    step, and R²."""

    time_constant_s: float = 0.0
    release_time_constant_s: float = 0.0
    dead_time_s: float = 0.0
    residual_rms: float = 0.0
    r2: float = 1.0

    @classmethod
    def of_engine(cls, engine) -> ActuatorLag:
        """A parameter set's engine: its torque follows with its lag; released torque is blended away by the
        brakes at once unless the parameter set turns blending off (then it falls with the same lag)."""
        return cls(time_constant_s=engine.torque_lag_s,
                   release_time_constant_s=0.0 if engine.brake_blending else engine.torque_lag_s)

    @property
    def lagged(self) -> bool:
        return self.time_constant_s > 0.0 or self.release_time_constant_s > 0.0

    @property
    def safety_relevant(self) -> ActuatorLag:
        """The lag the ECBF must model. Every row bounds the torque from above, so what matters is how fast
        the delivered torque falls to a lower request; a torque that rises late only makes the truck
        slower than its model, which no row fears. Without a release lag (the brakes blend away what the
        engine still delivers) the filter's model is lag-free; with one, both directions are modelled
        (the rows' first-order lag is symmetric, and the observer follows the identified one)."""
        return self if self.release_time_constant_s > 0.0 else NO_LAG

    def follow(self, actual: float, request: float, dt: float) -> float:
        """The delivered torque one step of dt later, the request held over the step (the exact sampled lag;
        the dead time is not modelled here: where one is identified it is reported, not filtered)."""
        tau = self.time_constant_s if request > actual else self.release_time_constant_s
        if tau <= 0.0:
            return request
        return actual + (1.0 - math.exp(-dt / tau)) * (request - actual)

    def mean_over(self, actual: float, request: float, dt: float) -> float:
        """The delivered torque's mean over that step (what acts on the speed change the step reports)."""
        tau = self.time_constant_s if request > actual else self.release_time_constant_s
        if tau <= 0.0:
            return request
        return request - (request - actual) * tau / dt * (1.0 - math.exp(-dt / tau))


NO_LAG = ActuatorLag()


@dataclass(frozen=True)
class VehicleSpec:
    """Nominal longitudinal model and powertrain of a truck (SI units)."""

    name: str
    mass_kg: float
    mass_min_kg: float
    mass_max_kg: float
    wheel_radius_m: float
    frontal_area_m2: float
    drag_coefficient: float
    rolling_resistance: float
    air_density_kgpm3: float
    gravity_mps2: float
    gear_ratios: tuple[float, ...]
    final_drive_ratio: float
    efficiency: float
    brake_max_deceleration_mps2: float
    shift_time_s: float
    idle_speed_radps: float
    governor_speed_radps: float
    fuel_density_kgpl: float
    full_load: Grid1D
    motoring: Grid1D
    fuel_map: Grid2D  # g/s over (engine speed rad/s, engine torque N·m)
    max_fuel_rate_gps: float
    # bound on |a_plant - a_nominal| (0 for the built-in truck, whose plant is this model; from
    # identification for a foreign FMU): the robust ECBF margin
    acceleration_residual_mps2: float = 0.0
    # highest gear in which the clutch may slip to launch; above it, below the lock speed, the clutch
    # is open (no traction). 1 when unknown: every truck launches in first gear.
    launch_gear_max: int = 1
    # the wheel torque's response to its request (NO_LAG for the built-in truck)
    torque_lag: ActuatorLag = NO_LAG

    @classmethod
    def from_parameters(cls, params: TruckParameters, maps: EngineMaps | None = None) -> VehicleSpec:
        model = TruckModel.from_parameters(params) if maps is None else TruckModel(params, maps)
        maps = model.maps
        v, t = params.vehicle, params.transmission
        full = maps.full_load_nm
        return cls(
            name=params.name,
            mass_kg=v.mass_kg,
            mass_min_kg=v.mass_min_kg,
            mass_max_kg=v.mass_max_kg,
            wheel_radius_m=v.wheel_radius_m,
            frontal_area_m2=v.frontal_area_m2,
            drag_coefficient=v.drag_coefficient,
            rolling_resistance=v.rolling_resistance,
            air_density_kgpm3=v.air_density_kgpm3,
            gravity_mps2=v.gravity_mps2,
            gear_ratios=tuple(t.gear_ratios),
            final_drive_ratio=t.final_drive_ratio,
            efficiency=t.efficiency,
            brake_max_deceleration_mps2=params.brakes.max_deceleration_mps2,
            shift_time_s=t.shift_time_s,
            idle_speed_radps=maps.idle_speed_radps,
            governor_speed_radps=maps.governor_speed_radps,
            fuel_density_kgpl=params.fuel.diesel_density_kgpl,
            full_load=Grid1D.of(maps.grid_speed_radps, full),
            motoring=Grid1D.of(maps.grid_speed_radps, maps.motoring_nm),
            fuel_map=Grid2D.of(maps.grid_speed_radps, maps.grid_torque_nm, maps.fuel_gps),
            max_fuel_rate_gps=max(
                float(np.interp(full[i], maps.grid_torque_nm, maps.fuel_gps[i])) for i in range(len(full))
            ),
            launch_gear_max=model.launch_gear_max,
            torque_lag=ActuatorLag.of_engine(params.engine),
        )

    # -- longitudinal ---------------------------------------------------------------------------

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)

    def resistance(self, v: float, mass: float, grade: float) -> float:
        """F_r (paper eq. 9) in N."""
        aero = 0.5 * self.air_density_kgpm3 * self.frontal_area_m2 * self.drag_coefficient * v * v
        return aero + mass * self.gravity_mps2 * (self.rolling_resistance * math.cos(grade) + math.sin(grade))

    def wheel_torque_for(self, accel: float, v: float, mass: float, grade: float) -> float:
        """Inverse model: the wheel torque that gives `accel` (paper eq. 8 solved for T_w)."""
        return self.wheel_radius_m * (mass * accel + self.resistance(v, mass, grade))

    def brake_limit_nm(self, mass: float) -> float:
        """Most negative wheel torque the service brakes can apply at this mass (a positive number)."""
        return brake_limit_nm(mass, self.brake_max_deceleration_mps2, self.wheel_radius_m)

    # -- powertrain ------------------------------------------------------------------------------

    def total_ratio(self, gear: int) -> float:
        return self.gear_ratios[gear - 1] * self.final_drive_ratio

    def engine_speed(self, v: float, gear: int) -> float:
        return max(v / self.wheel_radius_m * self.total_ratio(gear), self.idle_speed_radps)

    def drives(self, v: float, gear: int) -> bool:
        """Whether the gear passes engine torque at speed v: the clutch is locked, or it may slip
        because the gear is a launch gear (the FMU's launch-gear rule)."""
        omega_sync = v / self.wheel_radius_m * self.total_ratio(gear)
        return gear <= self.launch_gear_max or omega_sync >= self.idle_speed_radps

    def gear_allowed(self, v: float, gear_from: int, gear_to: int) -> bool:
        """The FMU's acceptance rule: no over-speed; no upshift that pulls the engine below idle.

        This also keeps every request out of a slipping gear above launch_gear_max except
        downshifts, which are allowed so that one-gear steps reach a launch gear."""
        if not 1 <= gear_to <= self.n_gears:
            return False
        omega = v / self.wheel_radius_m * self.total_ratio(gear_to)
        if omega > self.governor_speed_radps:
            return False
        return not (gear_to > gear_from and omega < self.idle_speed_radps)

    def max_traction_nm(self, v: float, gear: int) -> float:
        if not self.drives(v, gear):
            return 0.0
        omega = self.engine_speed(v, gear)
        return self.full_load(omega) * self.total_ratio(gear) * self.efficiency

    def engine_operating_point(self, v: float, gear: int, wheel_torque: float) -> tuple[float, float]:
        """(engine speed, engine torque) for a wheel torque in a gear, as the FMU computes them."""
        omega_sync = v / self.wheel_radius_m * self.total_ratio(gear)
        locked = omega_sync >= self.idle_speed_radps
        omega = max(omega_sync, self.idle_speed_radps)
        ratio = self.total_ratio(gear)
        if wheel_torque >= 0:
            t_cmd = wheel_torque / (ratio * self.efficiency)
        else:
            t_cmd = wheel_torque * self.efficiency / ratio
        if not self.drives(v, gear):
            return omega, 0.0  # clutch open
        low = self.motoring(omega) if locked else 0.0
        return omega, min(max(t_cmd, low), self.full_load(omega))

    def fuel_rate(self, omega: float, engine_torque: float, locked: bool = True) -> float:
        """Fuel rate in g/s, with fuel cut when motored at the drag curve."""
        if locked and engine_torque <= self.motoring(omega):
            return 0.0
        return max(self.fuel_map(omega, engine_torque), 0.0)

    def traction_limits(self, v: float, gear: int, mass: float) -> tuple[float, float]:
        """(min, max) wheel torque in a gear: braking limit (with engine drag) and full load."""
        return -self.brake_limit_nm(mass), self.max_traction_nm(v, gear)
