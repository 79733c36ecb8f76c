"""The truck's powertrain (models/truck.py `TruckModel.powertrain`) evaluated on numpy arrays.

The dynamic program evaluates the fuel rate at some 10^5 operating points per stage; a CasADi call
per point would dominate its run time, so the same equations are written here over arrays, on the
same engine data (models/engine.py's regular grids, the same bilinear interpolation and clamping).
tests/bound/test_powertrain.py holds this to the CasADi model at random operating points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ecoassist.models.truck import TruckModel, brake_limit_nm, resistance_force


@dataclass(frozen=True)
class ArrayPowertrain:
    """The truck for one mass and grade, with array functions of (speed, gear index, torque)."""

    ratios: np.ndarray  # total ratio per gear (index 0 = gear 1)
    launch_gear_max: int
    eta: float
    wheel_radius_m: float
    mass_kg: float
    grade_rad: float
    brake_limit_nm: float  # most negative wheel torque of the service brakes (positive number)
    idle_radps: float
    governor_radps: float
    grid_speed: np.ndarray
    full_load: np.ndarray
    motoring: np.ndarray
    grid_torque: np.ndarray
    fuel_gps: np.ndarray
    vehicle: dict  # the longitudinal constants of models.truck.resistance_force

    @classmethod
    def of(cls, model: TruckModel, mass_kg: float, grade_rad: float = 0.0) -> ArrayPowertrain:
        p, m = model.params, model.maps
        v = p.vehicle
        return cls(
            ratios=model.total_ratios(), launch_gear_max=model.launch_gear_max, eta=p.transmission.efficiency,
            wheel_radius_m=v.wheel_radius_m, mass_kg=mass_kg, grade_rad=grade_rad,
            brake_limit_nm=brake_limit_nm(mass_kg, p.brakes.max_deceleration_mps2, v.wheel_radius_m),
            idle_radps=m.idle_speed_radps, governor_radps=m.governor_speed_radps, grid_speed=m.grid_speed_radps,
            full_load=m.full_load_nm, motoring=m.motoring_nm, grid_torque=m.grid_torque_nm, fuel_gps=m.fuel_gps,
            vehicle=dict(frontal_area=v.frontal_area_m2, drag_coefficient=v.drag_coefficient,
                         air_density=v.air_density_kgpm3, rolling_resistance=v.rolling_resistance,
                         gravity=v.gravity_mps2),
        )

    @property
    def n_gears(self) -> int:
        return len(self.ratios)

    # -- longitudinal ----------------------------------------------------------------------------

    def resistance(self, v: np.ndarray) -> np.ndarray:
        c = self.vehicle
        return resistance_force(v, self.mass_kg, self.grade_rad, c["frontal_area"], c["drag_coefficient"],
                                c["air_density"], c["rolling_resistance"], c["gravity"])

    def accel_of_torque(self, v: np.ndarray, wheel_torque: np.ndarray) -> np.ndarray:
        return (wheel_torque / self.wheel_radius_m - self.resistance(v)) / self.mass_kg

    def torque_of_accel(self, v: np.ndarray, accel: np.ndarray) -> np.ndarray:
        return self.wheel_radius_m * (self.mass_kg * accel + self.resistance(v))

    # -- engine lookups (models/truck.py: speed clamped to the grid, torque clamped to the map) ----

    def _clamp_speed(self, omega: np.ndarray) -> np.ndarray:
        return np.clip(omega, self.grid_speed[0], self.grid_speed[-1])

    def full_load_torque(self, omega: np.ndarray) -> np.ndarray:
        return np.interp(self._clamp_speed(omega), self.grid_speed, self.full_load)

    def motoring_torque(self, omega: np.ndarray) -> np.ndarray:
        return np.interp(self._clamp_speed(omega), self.grid_speed, self.motoring)

    def fuel_map(self, omega: np.ndarray, torque: np.ndarray) -> np.ndarray:
        gs, gt = self.grid_speed, self.grid_torque
        x = (self._clamp_speed(omega) - gs[0]) / (gs[1] - gs[0])
        y = (np.clip(torque, gt[0], gt[-1]) - gt[0]) / (gt[1] - gt[0])
        i = np.minimum(x.astype(np.intp), len(gs) - 2)
        j = np.minimum(y.astype(np.intp), len(gt) - 2)
        fx, fy = x - i, y - j
        f, nt = self.fuel_gps.ravel(), len(gt)
        base = i * nt + j  # flat indexing: several times faster than 2-D fancy indexing
        out = ((1 - fx) * ((1 - fy) * f.take(base) + fy * f.take(base + 1))
               + fx * ((1 - fy) * f.take(base + nt) + fy * f.take(base + nt + 1)))
        return np.maximum(out, 0.0)

    def idle_fuel(self, omega: np.ndarray) -> np.ndarray:
        """fuel_map(ω, 0): at a fixed torque the bilinear map is linear in ω between grid speeds,
        so this 1-D interpolation is exact (and cheap)."""
        row = self.fuel_map(self.grid_speed, np.zeros_like(self.grid_speed))
        return np.interp(self._clamp_speed(omega), self.grid_speed, row)

    # -- powertrain ----------------------------------------------------------------------------------

    def max_traction(self, v: np.ndarray, gear_idx: np.ndarray) -> np.ndarray:
        """Largest wheel torque in a gear at speed v (0 where the launch-gear rule opens the clutch)."""
        ratio = self.ratios[gear_idx]
        omega_sync = v / self.wheel_radius_m * ratio
        drives = (omega_sync >= self.idle_radps) | (gear_idx + 1 <= self.launch_gear_max)
        return np.where(drives, self.full_load_torque(np.maximum(omega_sync, self.idle_radps)) * ratio * self.eta, 0.0)

    def fuel_rate(self, v: np.ndarray, gear_idx: np.ndarray, wheel_torque: np.ndarray, engaged: bool) -> np.ndarray:
        """Fuel rate [g/s] for a requested wheel torque, as `TruckModel.powertrain` computes it."""
        ratio = self.ratios[gear_idx]
        omega_sync = v / self.wheel_radius_m * ratio
        locked = omega_sync >= self.idle_radps
        omega = np.maximum(omega_sync, self.idle_radps)
        t_drag = self.motoring_torque(omega)
        shape = np.broadcast(v, gear_idx, wheel_torque).shape
        if not engaged:  # a shift: no engine torque at the wheels, the engine at zero torque
            return np.broadcast_to(np.where(locked & (t_drag >= 0.0), 0.0, self.idle_fuel(omega)), shape)
        t_max = self.full_load_torque(omega)
        t_cmd = np.where(wheel_torque >= 0, wheel_torque / (ratio * self.eta), wheel_torque * self.eta / ratio)
        t_low = np.where(locked, t_drag, 0.0)
        drive = np.where(locked, 1.0, (gear_idx + 1 <= self.launch_gear_max).astype(float))
        t_engine = drive * np.minimum(np.maximum(t_cmd, t_low), t_max)
        fuel_cut = locked & (t_engine <= t_drag)
        return np.where(fuel_cut, 0.0, self.fuel_map(omega, t_engine))

    def shift_allowed(self, v: np.ndarray, gear_from_idx: int, gear_to_idx: np.ndarray) -> np.ndarray:
        """The FMU's acceptance rule (models/truck.py gear_check): no over-speed, no lugging upshift."""
        omega_to = v / self.wheel_radius_m * self.ratios[gear_to_idx]
        over = omega_to > self.governor_radps
        lug = (gear_to_idx > gear_from_idx) & (omega_to < self.idle_radps)
        return ~over & ~lug & (gear_to_idx != gear_from_idx)
