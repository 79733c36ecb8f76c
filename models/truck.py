"""The built-in truck, written once in CasADi: longitudinal dynamics (paper eq. 8-9) and powertrain.

Everything that needs the truck's equations takes them from here: the FMU builder generates C from
these functions, the ECBF derives its Lie derivatives from `vehicle_acceleration`, the reference
simulation integrates `ode`, and the report prints the equations. The discrete parts (gear state
machine, shift timer) live in the FMU runtime; their tests are in tests/fmu.

Conventions: SI units; wheel torque > 0 is traction, < 0 braking; `ratio` is the total ratio
i_gear * i_final of the gear the driveline is in (during a shift: the target gear); `engaged` is 0
while a shift interrupts traction; `launch_gear` is 1 when that gear is one the clutch may slip in
to launch the truck (gear <= launch_gear_max), else 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ecoassist.models.engine import EngineMaps, load_engine_maps
from ecoassist.models.parameters import TruckParameters

# Runtime parameters of the symbolic functions, in this order (the FMU exposes each as a parameter).
PARAM_NAMES: tuple[str, ...] = (
    "vehicle_mass",
    "frontal_area",
    "drag_coefficient",
    "air_density",
    "rolling_resistance",
    "wheel_radius",
    "gravity",
    "driveline_efficiency",
    "brake_max_deceleration",
)
STATE_NAMES: tuple[str, ...] = ("vehicle_speed", "distance", "fuel_mass")
LAG_STATE = "engine_torque_lagged"  # a fourth state when the engine torque has a first-order lag
INPUT_NAMES: tuple[str, ...] = ("wheel_torque_request", "road_grade", "ratio", "engaged", "launch_gear")
OUTPUT_NAMES: tuple[str, ...] = (
    "vehicle_acceleration",
    "engine_speed",
    "engine_torque",
    "engine_max_torque",
    "fuel_rate",
    "wheel_torque",
)


def param_values(params: TruckParameters, mass_kg: float | None = None) -> np.ndarray:
    """The runtime parameter vector (PARAM_NAMES order) of a parameter set."""
    v = params.vehicle
    return np.array(
        [
            v.mass_kg if mass_kg is None else mass_kg,
            v.frontal_area_m2,
            v.drag_coefficient,
            v.air_density_kgpm3,
            v.rolling_resistance,
            v.wheel_radius_m,
            v.gravity_mps2,
            params.transmission.efficiency,
            params.brakes.max_deceleration_mps2,
        ]
    )


def launch_gear_max(params: TruckParameters, maps: EngineMaps) -> int:
    """The highest gear in which the clutch may slip to launch the truck (an AMT's start gear).

    VECTO's start-gear rule (VECTO user manual, gearbox "Start Gear"; parameters StartSpeed,
    StartAcc, StartTqReserve of its gearbox files): the highest gear in which, at the reference
    speed and acceleration, (1) the engine turns at or above idle (the clutch is locked by then) and
    (2) the engine torque needed leaves at least the stated reserve below full load. Load case here:
    the heaviest truck of the set (mass_max_kg) on a level road. Gear 1 if no gear qualifies.
    """
    v, t = params.vehicle, params.transmission
    speed, accel = t.start_speed_mps, t.start_acceleration_mps2
    force = v.mass_max_kg * (accel + v.gravity_mps2 * v.rolling_resistance) + 0.5 * v.air_density_kgpm3 * (
        v.frontal_area_m2 * v.drag_coefficient * speed**2
    )
    best = 1
    for gear, ratio in enumerate(np.asarray(t.gear_ratios) * t.final_drive_ratio, start=1):
        omega = speed / v.wheel_radius_m * ratio
        if omega < maps.idle_speed_radps:
            break  # higher gears turn the engine even slower
        needed = force * v.wheel_radius_m / (ratio * t.efficiency)
        full = float(np.interp(omega, maps.grid_speed_radps, maps.full_load_nm))
        if needed <= (1.0 - t.start_torque_reserve) * full:
            best = gear
    return best


# --- Pure symbolic equations (work on SX or MX, or on floats through casadi) -------------------------


def resistance_force(v, mass, grade, frontal_area, drag_coefficient, air_density, rolling_resistance, gravity):
    """F_r = ½ρ A c_d v² + m g f cos θ + m g sin θ (paper eq. 9)."""
    aero = 0.5 * air_density * frontal_area * drag_coefficient * v**2
    return aero + mass * gravity * rolling_resistance * ca.cos(grade) + mass * gravity * ca.sin(grade)


def brake_limit_nm(mass, brake_max_deceleration, wheel_radius):
    """Most negative wheel torque the service brakes can apply, m a_brake,max r_w (a positive number)."""
    return mass * brake_max_deceleration * wheel_radius


def vehicle_acceleration(v, wheel_torque, mass, grade, p: dict):
    """m dv/dt = T_w / r_w − F_r (paper eq. 8): control-affine in the wheel torque."""
    f_r = resistance_force(
        v,
        mass,
        grade,
        p["frontal_area"],
        p["drag_coefficient"],
        p["air_density"],
        p["rolling_resistance"],
        p["gravity"],
    )
    return wheel_torque / (p["wheel_radius"] * mass) - f_r / mass


@dataclass(frozen=True)
class TruckModel:
    """The symbolic truck for one parameter set: CasADi functions plus the data they embed."""

    params: TruckParameters
    maps: EngineMaps

    @classmethod
    def from_parameters(cls, params: TruckParameters) -> TruckModel:
        e = params.engine
        maps = load_engine_maps(
            params.data_path(e.full_load_csv),
            params.data_path(e.fuel_map_csv),
            e.idle_speed_rpm,
            e.governor_speed_rpm,
            e.grid_speed_step_rpm,
            e.grid_torque_step_nm,
        )
        return cls(params=params, maps=maps)

    # -- lookups -------------------------------------------------------------------------------------

    @cached_property
    def _lookups(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        m = self.maps
        exact = {"lookup_mode": ["exact"]}  # regular grids: index by arithmetic, no search
        full = ca.interpolant("full_load", "linear", [m.grid_speed_radps], m.full_load_nm, exact)
        drag = ca.interpolant("motoring", "linear", [m.grid_speed_radps], m.motoring_nm, exact)
        # casadi expects the 2-D values in Fortran order (first grid axis fastest)
        fuel = ca.interpolant(
            "fuel_map",
            "linear",
            [m.grid_speed_radps, m.grid_torque_nm],
            m.fuel_gps.ravel(order="F"),
            {"lookup_mode": ["exact", "exact"]},
        )
        return full, drag, fuel

    def _clamp_speed(self, omega):
        g = self.maps.grid_speed_radps
        return ca.fmin(ca.fmax(omega, g[0]), g[-1])

    def full_load_torque(self, omega):
        """Full-load torque at engine speed ω, zero beyond the governor speed."""
        return self._lookups[0](self._clamp_speed(omega))

    def motoring_torque(self, omega):
        return self._lookups[1](self._clamp_speed(omega))

    def fuel_map(self, omega, torque):
        g = self.maps.grid_torque_nm
        t = ca.fmin(ca.fmax(torque, g[0]), g[-1])
        return ca.fmax(self._lookups[2](ca.vertcat(self._clamp_speed(omega), t)), 0.0)

    # -- powertrain ----------------------------------------------------------------------------------

    @property
    def torque_lag_s(self) -> float:
        return self.params.engine.torque_lag_s

    @property
    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES + ((LAG_STATE,) if self.torque_lag_s > 0 else ())

    @cached_property
    def launch_gear_max(self) -> int:
        return launch_gear_max(self.params, self.maps)

    def powertrain(self, v, torque_request, ratio, engaged, p: dict, lagged_torque=None, launch_gear=1.0) -> dict:
        """Engine operating point, delivered wheel torque and fuel rate for a held torque request.

        Traction: engine torque = request / (ratio·η), bounded by full load at the engine speed.
        Braking: the engine motors down to its drag curve (fuel cut) when the clutch is locked; the
        service brakes supply the rest, up to m·a_brake,max·r_w. Below the clutch-lock speed the
        engine is held at idle (slipping clutch) and does not brake. During a shift (engaged = 0)
        there is no engine torque at the wheels; the brakes still act. Launch-gear rule: the clutch
        slips only in a launch gear (`launch_gear` = 1); in a higher gear below its lock speed it is
        open (the AMT would not launch there), so no engine torque reaches the wheels until a launch
        gear is engaged or the speed locks the clutch; the brakes still act. With a torque lag the engine
        delivers `lagged_torque` (bounded by the same curves) and `engine_torque_command` is what
        the lag state follows; `engine.brake_blending` says whether the brakes blend its lagging excess
        away (a falling request met at once) or act on the request only (the torque falls with the lag).
        """
        idle = self.maps.idle_speed_radps
        eta = p["driveline_efficiency"]
        omega_sync = v / p["wheel_radius"] * ratio
        locked = omega_sync >= idle
        omega = ca.fmax(omega_sync, idle)
        t_max = self.full_load_torque(omega)
        t_drag = self.motoring_torque(omega)
        t_cmd = ca.if_else(torque_request >= 0, torque_request / (ratio * eta), torque_request * eta / ratio)
        t_low = ca.if_else(locked, t_drag, 0.0)
        drive = engaged * ca.if_else(locked, 1.0, launch_gear)  # 0: no engine torque at the wheels
        t_command = drive * ca.fmin(ca.fmax(t_cmd, t_low), t_max)
        t_engine = t_command if lagged_torque is None else drive * ca.fmin(ca.fmax(lagged_torque, t_low), t_max)
        t_from_engine = ca.if_else(t_engine >= 0, t_engine * ratio * eta, t_engine * ratio / eta)
        brake_limit = brake_limit_nm(p["vehicle_mass"], p["brake_max_deceleration"], p["wheel_radius"])
        # blending: the brakes take what the (lagging) engine delivers into account, so a falling request
        # is met at once; without it they answer the request less what the engine is commanded to give,
        # and the engine's lagging excess reaches the wheels (the torque falls with the lag too)
        if lagged_torque is not None and not self.params.engine.brake_blending:
            t_from_engine_cmd = ca.if_else(t_command >= 0, t_command * ratio * eta, t_command * ratio / eta)
            t_brake = ca.fmax(ca.fmin(torque_request - t_from_engine_cmd, 0.0), -brake_limit)
        else:
            t_brake = ca.fmax(ca.fmin(torque_request - t_from_engine, 0.0), -brake_limit)
        fuel_cut = ca.logic_and(locked, t_engine <= t_drag)
        fuel = ca.if_else(fuel_cut, 0.0, self.fuel_map(omega, t_engine))
        return {
            "engine_speed": omega,
            "engine_torque": t_engine,
            "engine_max_torque": t_max,
            "wheel_torque": t_from_engine + t_brake,
            "fuel_rate": fuel,
            "engine_torque_command": t_command,
        }

    def _symbols(self):
        x = ca.SX.sym("x", len(self.state_names))
        u = ca.SX.sym("u", len(INPUT_NAMES))
        pv = ca.SX.sym("p", len(PARAM_NAMES))
        p = {name: pv[i] for i, name in enumerate(PARAM_NAMES)}
        return x, u, pv, p

    def _rates(self, x, u, p):
        v = x[0]
        torque_request, grade, ratio, engaged, launch_gear = u[0], u[1], u[2], u[3], u[4]
        lag = self.torque_lag_s
        pt = self.powertrain(v, torque_request, ratio, engaged, p, x[3] if lag > 0 else None, launch_gear)
        a = vehicle_acceleration(v, pt["wheel_torque"], p["vehicle_mass"], grade, p)
        a = ca.if_else(v <= 0, ca.fmax(a, 0.0), a)  # no rolling backwards at standstill
        rates = [a, v, pt["fuel_rate"]]
        if lag > 0:
            rates.append((pt["engine_torque_command"] - x[3]) / lag)
        return ca.vertcat(*rates), pt, a

    @cached_property
    def ode(self) -> ca.Function:
        """dx/dt = ode(x, u, p), x = (v, distance, fuel mass[, lagged engine torque])."""
        x, u, pv, p = self._symbols()
        rates, _, _ = self._rates(x, u, p)
        return ca.Function("truck_ode", [x, u, pv], [rates], ["x", "u", "p"], ["xdot"])

    @cached_property
    def outputs(self) -> ca.Function:
        """Algebraic outputs at (x, u): acceleration, engine speed, torques, fuel rate, wheel torque."""
        x, u, pv, p = self._symbols()
        _, pt, a = self._rates(x, u, p)
        y = ca.vertcat(a, *(pt[n] for n in OUTPUT_NAMES[1:]))
        return ca.Function("truck_outputs", [x, u, pv], [y], ["x", "u", "p"], ["y"])

    @cached_property
    def rk4_step(self) -> ca.Function:
        """One classical RK4 step of the integration step size; speed clamped at zero."""
        h = self.params.simulation.integration_step_s
        x, u, pv, p = self._symbols()

        def f(xx):
            return self._rates(xx, u, p)[0]

        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        xn = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xn = ca.cse(ca.vertcat(ca.fmax(xn[0], 0.0), xn[1:]))
        return ca.Function("truck_rk4", [x, u, pv], [xn], ["x", "u", "p"], ["x_next"])

    @cached_property
    def gear_check(self) -> ca.Function:
        """(v, ratio of current gear, ratio of requested gear, wheel radius) -> (over-speed, lug).

        A gear is refused when its engine speed would exceed the governor speed, or when it is an
        upshift that would pull the engine below idle speed (lugging); downshifts never lug.
        """
        v, r_from, r_to, rw = (ca.SX.sym(n) for n in ("v", "ratio_from", "ratio_to", "r_w"))
        omega_to = v / rw * r_to
        over = omega_to > self.maps.governor_speed_radps
        lug = ca.logic_and(r_to < r_from, omega_to < self.maps.idle_speed_radps)
        return ca.Function("truck_gear_check", [v, r_from, r_to, rw], [over, lug])

    def total_ratios(self) -> np.ndarray:
        t = self.params.transmission
        return np.asarray(t.gear_ratios) * t.final_drive_ratio
