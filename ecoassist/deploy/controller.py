"""`FmuController`: an exported assistant FMU as a `Controller` of our world (fmpy underneath).

The FMU filters its own torque with the ECBF inside it, so the world must not filter a second time.
On its own, the controller's command is the FMU's filtered torque (safe whoever drives it). With
`safety_filter=controller.reported_filter()` the world's trace reads as the Python rl_ecbf's: the
command is then the FMU's proposal (before its ECBF) and the "filter" puts the FMU's own filtered
torque, h, intervened and infeasible in its place, computing nothing."""

from __future__ import annotations

import math
from pathlib import Path

from ecoassist.deploy.runner import AssistantFmu, AssistantOutputs
from ecoassist.errors import ConfigError
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import FilterOutcome, WorldState
from ecoassist.world.controllers import Command


class FmuController:
    def __init__(self, path: str | Path, name: str | None = None, instance_name: str = "assistant",
                 spec: VehicleSpec | None = None) -> None:
        """`spec`: the world's vehicle, whose gear count the FMU must have been exported for."""
        self.fmu = AssistantFmu(path, instance_name)
        if spec is not None and self.fmu.n_gears != spec.n_gears:
            self.fmu.close()
            raise ConfigError(f"{path}: an assistant for {self.fmu.n_gears} gears, but the plant's vehicle has "
                              f"{spec.n_gears} ('{spec.name}'); export one from a policy of this plant")
        self.name = name or f"fmu:{Path(path).name}"
        self.last: AssistantOutputs | None = None
        self._propose = False

    def reset(self, state: WorldState) -> None:
        self.fmu.reset()
        self.last = None

    def act(self, s: WorldState) -> Command:
        self.fmu.step_raw((s.gap, s.lead_speed, s.lead_accel_est, s.speed, s.accel, s.a_des, s.mass, s.grade),
                          s.gear, s.lead_visible, s.shift_in_progress)
        self.last = out = self.fmu.outputs()
        return Command(out.wheel_torque_proposed if self._propose else out.wheel_torque_request, out.gear_request)

    def reported_filter(self) -> ReportedFilter:
        """The world's filter for this controller (module docstring); from now on act() proposes."""
        self._propose = True
        return ReportedFilter(self)

    def close(self) -> None:
        self.fmu.close()


class ReportedFilter:
    """The world's SafetyFilter for an FMU that filters itself: the FMU's own outcome of this step."""

    def __init__(self, controller: FmuController) -> None:
        self._controller = controller

    def project(self, state: WorldState, torque_nm: float, torque_min: float, torque_max: float) -> FilterOutcome:
        out = self._controller.last
        if out is None or torque_nm != out.wheel_torque_proposed:
            raise RuntimeError("ReportedFilter: the world's proposal is not the assistant FMU's of this step")
        return FilterOutcome(out.wheel_torque_request, out.h, math.nan, out.intervened, out.infeasible)
