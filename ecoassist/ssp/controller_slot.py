"""A Python controller (and optionally our safety filter) in the assistant's slot of an SSP system: it
has the assistant FMU's connectors and its timing (the outputs after do_step(t, h) are the command
for [t, t + h], decided on the inputs at t), so a system can be run and checked before, or beside, an
exported assistant FMU."""

from __future__ import annotations

import math
from collections.abc import Mapping

from ecoassist.ssp.ssd import SspError
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import SafetyFilter, WorldState
from ecoassist.world.controllers import Controller

# the assistant FMU's interface (fixed by the lead; ecoassist/deploy/interface.py on the export branch)
INPUTS = ("radar_gap", "lead_speed", "lead_accel", "lead_visible", "ego_speed", "ego_accel", "a_des", "gear",
          "shifting", "mass", "grade")
OUTPUTS = ("wheel_torque_request", "wheel_torque_proposed", "gear_request", "h", "intervened", "infeasible")


class ControllerSlot:
    """`controller.act` on the world state the assistant's inputs describe; `safety_filter` projects
    its torque as the world does (between the brake limit and the traction of the engaged gear)."""

    feedthrough = False

    def __init__(self, controller: Controller, spec: VehicleSpec, safety_filter: SafetyFilter | None = None) -> None:
        self.controller, self.spec, self.safety_filter = controller, spec, safety_filter
        self._in: dict[str, float | int | bool] = {}
        self._out: dict[str, float | int | bool] = {"wheel_torque_request": 0.0, "wheel_torque_proposed": 0.0,
                                                     "gear_request": 1, "h": math.nan, "intervened": False,
                                                     "infeasible": False}
        self._started = False
        self._last_applied = 0.0

    def initialize(self, parameters: Mapping[str, float | int | bool], start_s: float) -> None:
        unknown = set(parameters) - set(INPUTS)
        if unknown:
            raise SspError(f"the controller slot has no inputs {', '.join(sorted(unknown))}")
        self._in = dict(parameters)
        self._started = False

    def set(self, values: Mapping[str, float | int | bool]) -> None:
        self._in.update(values)

    def get(self) -> dict[str, float | int | bool]:
        return dict(self._out)

    def _state(self, t: float, h: float) -> WorldState:
        i = self._in
        missing = [n for n in INPUTS if n not in i]
        if missing:
            raise SspError(f"the controller slot has no value for {', '.join(missing)} (connect or bind them)")
        return WorldState(
            step=int(round(t / h)), time_s=t, speed=float(i["ego_speed"]), accel=float(i["ego_accel"]),
            gear=int(i["gear"]), shift_in_progress=bool(i["shifting"]), mass=float(i["mass"]),
            grade=float(i["grade"]), lead_visible=bool(i["lead_visible"]), gap=float(i["radar_gap"]),
            lead_speed=float(i["lead_speed"]), lead_accel_est=float(i["lead_accel"]), a_des=float(i["a_des"]),
            last_applied_torque=self._last_applied,
        )

    def do_step(self, t: float, h: float) -> None:
        s = self._state(t, h)
        if not self._started:
            self.controller.reset(s)
            self._started = True
        cmd = self.controller.act(s)
        torque, h_value, intervened, infeasible = cmd.torque_nm, math.nan, False, False
        if self.safety_filter is not None:
            out = self.safety_filter.project(s, cmd.torque_nm, -self.spec.brake_limit_nm(s.mass),
                                             self.spec.max_traction_nm(s.speed, s.gear))
            torque, h_value, intervened, infeasible = out.torque_nm, out.h, out.intervened, out.infeasible
        self._last_applied = torque
        self._out = {"wheel_torque_request": torque, "wheel_torque_proposed": cmd.torque_nm, "gear_request": cmd.gear,
                     "h": h_value, "intervened": intervened, "infeasible": infeasible}

    def close(self) -> None:
        pass
