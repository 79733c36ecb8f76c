"""The bound's episode: the lead on the stage grid, the driver's demand and the filter's torque limit
as array functions of (stage, speed, gap), and the schedule controller that drives a DP schedule on
the plant (the re-simulation).

The demand is the project's IDM (ecoassist/world/driver.py), evaluated point by point; the torque limit
is the filter's own closed-form function (ecoassist/safety/qp.py) with the proposal set to +inf, so
its answer is the largest torque the ECBF rows allow (the braking limit where they are infeasible,
as the filter commands).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from ecoassist.safety.qp import evaluate
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import WorldState
from ecoassist.world.controllers import Command
from ecoassist.world.driver import idm_acceleration
from ecoassist.world.scenario import LeadTrajectory, ScenarioConfig

HUGE_TORQUE_NM = 1e12


@dataclass(frozen=True)
class LeadOnStages:
    """The lead at the nodes t_k = k Δt of the stage grid (K stages)."""

    position_m: np.ndarray  # (K+1,)
    speed_mps: np.ndarray  # (K+1,)
    accel_mps2: np.ndarray  # (K+1,) mean over stage k (0 after the last)
    steps_per_stage: int

    @classmethod
    def of(cls, lead: LeadTrajectory, stage_s: float) -> LeadOnStages:
        n = int(round(stage_s / lead.step_s))
        if abs(n * lead.step_s - stage_s) > 1e-9:
            raise ValueError(f"stage {stage_s} s is not a multiple of the plant step {lead.step_s} s")
        k = np.arange(0, lead.n_steps + 1, n)
        pos, v = lead.position_m[k], lead.speed_mps[k]
        acc = np.append(np.diff(v) / stage_s, 0.0)
        return cls(pos, v, acc, n)

    @property
    def n_stages(self) -> int:
        return len(self.position_m) - 1


def demand_function(sc: ScenarioConfig, lead: LeadOnStages):
    """(k, v, z) -> a_des of the scenario's driver at node k, with the radar's range."""
    idm = np.frompyfunc(partial(idm_acceleration, sc.driver), 4, 1)

    def demand(k: int, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        vl = lead.speed_mps[k]
        return idm(v, vl - v, z, z <= sc.radar_range_m).astype(float)

    return demand


def torque_limit_function(filter_function, spec: VehicleSpec, sc: ScenarioConfig, lead: LeadOnStages):
    """(k, v, z) -> the largest wheel torque the filter's ECBF rows allow at node k (+inf when the
    lead is out of radar range, where the filter passes every torque)."""
    brake = spec.brake_limit_nm(sc.mass_kg)

    def limit(k: int, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        v, z = np.broadcast_arrays(np.asarray(v, float), np.asarray(z, float))
        flat_v, flat_z = v.ravel(), z.ravel()
        n = flat_v.size
        inp = np.column_stack([
            flat_z, flat_v, np.full(n, lead.speed_mps[k]), np.full(n, lead.accel_mps2[k]), np.full(n, sc.mass_kg),
            np.full(n, sc.grade_rad), np.full(n, HUGE_TORQUE_NM), np.full(n, -brake), np.full(n, HUGE_TORQUE_NM),
        ])
        t = evaluate(filter_function, inp)[:, 0]
        return np.where(flat_z <= sc.radar_range_m, t, np.inf).reshape(v.shape)

    return limit


class PolicyController:
    """The DP's policy driven on the plant (the re-simulation): at each stage boundary the decision at
    the plant's exact state (`decide(k, v, z, gear, phase, a_des)` -> (gear, offset)); each plant step
    in between the torque of the driver's current demand plus the stage's offset, within the gear's
    limits. The world's ECBF filter acts on it like on any controller."""

    def __init__(self, spec: VehicleSpec, decide, steps_per_stage: int, name: str = "bound_policy") -> None:
        self.spec, self.decide, self.n, self.name = spec, decide, steps_per_stage, name
        self.gear, self.offset = 1, 0.0
        self.gears: list[int] = []
        self.offsets: list[float] = []

    def reset(self, state: WorldState) -> None:
        self.gear, self.offset = state.gear, 0.0
        self.gears, self.offsets = [], []

    def act(self, s: WorldState) -> Command:
        if s.step % self.n == 0:
            self.gear, self.offset = self.decide(s.step // self.n, s.speed, s.gap, s.gear, int(s.shift_in_progress),
                                                 s.a_des)
            self.gears.append(self.gear)
            self.offsets.append(self.offset)
        spec = self.spec
        torque = spec.wheel_torque_for(s.a_des + self.offset, s.speed, s.mass, s.grade)
        return Command(min(max(torque, -spec.brake_limit_nm(s.mass)), spec.max_traction_nm(s.speed, s.gear)), self.gear)


class ScheduleController:
    """A Tier B schedule driven on the plant (the re-simulation): in stage k the gear `gears[k]`, at its plant
    step j the torque `torque[k, j]`, plus a feedback towards the plan's speed and gap at that step (`speed`,
    `gap`, K·n + 1 each) that keeps the FMU on the plan despite the model's small differences: a speed
    feedback alone (towards the node speeds, linear between them, fought the plan inside the stages: 0.72
    against 0.75 open loop on the first 15 s) left every speed lost for good in position, and the IDM's demand
    of that gap is not the plan's. The gains make the gap error's response critically damped (ω = 0.5 rad/s).
    The world's ECBF filter acts on it like on any controller."""

    def __init__(self, spec: VehicleSpec, gears: np.ndarray, torque: np.ndarray, speed: np.ndarray,
                 gap: np.ndarray, steps_per_stage: int, speed_gain_per_s: float = 1.0,
                 gap_gain_per_s2: float = 0.25, name: str = "bound_schedule") -> None:
        self.spec, self.gears, self.torque = spec, np.asarray(gears), np.asarray(torque)
        self.speed, self.gap = np.asarray(speed), np.asarray(gap)
        self.n, self.k_v, self.k_z, self.name = steps_per_stage, speed_gain_per_s, gap_gain_per_s2, name

    def reset(self, state: WorldState) -> None:
        pass

    def act(self, s: WorldState) -> Command:
        k, j = divmod(s.step, self.n)
        k = min(k, len(self.torque) - 1)
        i = min(s.step, len(self.speed) - 1)
        accel = self.k_v * (self.speed[i] - s.speed) + self.k_z * (s.gap - self.gap[i])
        torque = self.torque[k, j] + s.mass * self.spec.wheel_radius_m * accel
        limit = self.spec.max_traction_nm(s.speed, s.gear)
        return Command(min(max(torque, -self.spec.brake_limit_nm(s.mass)), limit), int(self.gears[k]))
