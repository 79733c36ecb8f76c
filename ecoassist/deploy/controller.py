"""`FmuController`: an exported assistant FMU as a `Controller` of our world (fmpy underneath).

The FMU filters its own torque with the ECBF inside it, so the world must not filter a second
time: run it with `safety_filter=controller.reported_filter()`, which passes the FMU's torque through
unchanged and reports the FMU's own h, intervened and infeasible for the step's trace (a world
without any filter runs it just the same, with those trace columns empty)."""

from __future__ import annotations

import math
from pathlib import Path

from ecoassist.deploy.runner import AssistantFmu, AssistantOutputs
from ecoassist.world.car_following import FilterOutcome, WorldState
from ecoassist.world.controllers import Command


class FmuController:
    def __init__(self, path: str | Path, name: str | None = None, instance_name: str = "assistant") -> None:
        self.fmu = AssistantFmu(path, instance_name)
        self.name = name or f"fmu:{Path(path).name}"
        self.last: AssistantOutputs | None = None

    def reset(self, state: WorldState) -> None:
        self.fmu.reset()
        self.last = None

    def act(self, s: WorldState) -> Command:
        self.fmu.step_raw((s.gap, s.lead_speed, s.lead_accel_est, s.speed, s.accel, s.a_des, s.mass, s.grade),
                          s.gear, s.lead_visible, s.shift_in_progress)
        self.last = out = self.fmu.outputs()
        return Command(out.wheel_torque_request, out.gear_request)

    def reported_filter(self) -> ReportedFilter:
        return ReportedFilter(self)

    def close(self) -> None:
        self.fmu.close()


class ReportedFilter:
    """The world's SafetyFilter for an FMU that filters itself: the torque unchanged, the FMU's outcome."""

    def __init__(self, controller: FmuController) -> None:
        self._controller = controller

    def project(self, state: WorldState, torque_nm: float, torque_min: float, torque_max: float) -> FilterOutcome:
        out = self._controller.last
        if out is None:
            raise RuntimeError("the assistant FMU has not acted this step")
        return FilterOutcome(torque_nm, out.h, math.nan, out.intervened, out.infeasible)
