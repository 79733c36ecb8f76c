"""A CasADi reference simulation of the symbolic truck: the same `ode` the FMU's C is generated
from, integrated by CVODES (variable step, tight tolerances) between communication points, with the
AMT state machine mirrored in Python. It is the yardstick for "the FMU matches the model"."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ecoassist.models.parameters import TruckParameters
from ecoassist.models.truck import INPUT_NAMES, OUTPUT_NAMES, PARAM_NAMES, STATE_NAMES, TruckModel, param_values
from ecoassist.plant.base import PlantInfo
from ecoassist.plant.signals import PlantOutputs


class ReferencePlant:
    """`Plant` over the symbolic model (slow: one CVODES call per step; for tests and reports)."""

    def __init__(self, params: TruckParameters, step_size: float = 0.1, rtol: float = 1e-10) -> None:
        self.model = TruckModel.from_parameters(params)
        self.params = params
        self.step_size = step_size
        h_int = params.simulation.integration_step_s
        self._shift_steps = int(math.floor(params.transmission.shift_time_s / h_int + 0.5))
        self._h_int = h_int
        self._rtol = rtol
        self._integrators: dict[float, ca.Function] = {}
        self._ratios = self.model.total_ratios()
        self._launch_gear_max = self.model.launch_gear_max
        self.info = PlantInfo(name="CasADi reference", n_gears=params.n_gears, step_size_s=step_size)
        self.outputs: PlantOutputs
        self.reset()

    @property
    def time(self) -> float:
        return self._steps * self.step_size

    def reset(self, *, vehicle_mass: float | None = None, road_grade: float = 0.0) -> PlantOutputs:
        self._p = param_values(self.params, vehicle_mass)
        self._x = np.zeros(len(self.model.state_names))
        self._gear = 1
        self._shift_left = 0  # in integration steps, as in the FMU runtime
        self._refused = False
        self._steps = 0
        self.outputs = self._outputs(0.0, road_grade, 0.0)
        return self.outputs

    def _handle_gear_request(self, request: int) -> None:
        if self._shift_left > 0:
            return
        if request == self._gear:
            self._refused = False
            return
        over, lug = self.model.gear_check(
            self._x[0], self._ratios[self._gear - 1], self._ratios[request - 1], self._p[5]
        )
        if float(over) or float(lug):
            self._refused = True
            return
        self._refused = False
        self._gear = request
        self._shift_left = self._shift_steps

    def step(self, wheel_torque_request: float, gear_request: int, road_grade: float = 0.0) -> PlantOutputs:
        self._handle_gear_request(gear_request)
        n = int(round(self.step_size / self._h_int))
        v0 = self._x[0]
        # shifts start at a communication point and last a whole number of integration steps;
        # integrate piecewise where `engaged` changes inside the communication step
        remaining = n
        while remaining > 0:
            engaged = 0.0 if self._shift_left > 0 else 1.0
            chunk = min(remaining, self._shift_left) if self._shift_left > 0 else remaining
            u = self._inputs(wheel_torque_request, road_grade, engaged)
            self._x = self._integrate(u, chunk * self._h_int)
            self._x[0] = max(self._x[0], 0.0)
            self._shift_left = max(0, self._shift_left - chunk)
            remaining -= chunk
        self._steps += 1
        self.outputs = self._outputs(wheel_torque_request, road_grade, (self._x[0] - v0) / self.step_size)
        return self.outputs

    def _inputs(self, torque: float, grade: float, engaged: float) -> list[float]:
        """The model's inputs (INPUT_NAMES), as the FMU runtime's current_inputs sets them."""
        launch_gear = 1.0 if self._gear <= self._launch_gear_max else 0.0
        return [torque, grade, self._ratios[self._gear - 1], engaged, launch_gear]

    def _integrate(self, u: list[float], duration: float) -> np.ndarray:
        """CVODES over `duration` with the inputs held (one integrator per distinct duration)."""
        key = round(duration, 12)
        if key not in self._integrators:
            x = ca.MX.sym("x", len(self.model.state_names))
            n_u = len(INPUT_NAMES)
            up = ca.MX.sym("up", n_u + len(PARAM_NAMES))
            dae = {"x": x, "p": up, "ode": self.model.ode(x, up[:n_u], up[n_u:])}
            opts = {"abstol": 1e-12, "reltol": self._rtol, "max_num_steps": 100000}
            self._integrators[key] = ca.integrator("reference", "cvodes", dae, 0.0, duration, opts)
        p = np.concatenate([u, self._p])
        return np.array(self._integrators[key](x0=self._x, p=p)["xf"]).ravel()

    def _outputs(self, torque: float, grade: float, accel: float) -> PlantOutputs:
        """The record, by name: the model's states and algebraic outputs carry the canonical names; the
        acceleration is the speed change over the step (`accel`), as the FMU reports it."""
        u = self._inputs(torque, grade, 0.0 if self._shift_left > 0 else 1.0)
        y = np.array(self.model.outputs(self._x, u, self._p)).ravel()
        named = dict(zip(OUTPUT_NAMES, map(float, y), strict=True))
        named.update(zip(STATE_NAMES, map(float, self._x[: len(STATE_NAMES)]), strict=True))
        named["vehicle_acceleration"] = float(accel)
        return PlantOutputs(**named, gear=self._gear, shift_in_progress=self._shift_left > 0,
                            gear_refused=self._refused)

    def close(self) -> None:
        pass
