"""The episode runner: one controller in the car-following world, a full trace per plant step,
and the metrics computed from it."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ecoassist.io import write_text_atomic
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import Controller
from ecoassist.world.metrics import episode_metrics
from ecoassist.world.scenario import ScenarioConfig

COLUMNS = (
    "time_s", "speed", "lead_speed", "gap", "lead_visible", "accel", "a_des", "torque_proposed", "torque_applied",
    "wheel_torque", "gear", "gear_request", "gear_refused", "shift_in_progress", "fuel_rate", "fuel_mass", "distance",
    "engine_speed",
    "engine_torque", "engine_max_torque", "grade", "h", "bound", "intervened", "infeasible", "reward", "r_accel",
    "r_fuel", "r_torque", "r_gear", "r_power_reserve",
)


@dataclass
class EpisodeResult:
    trace: dict[str, np.ndarray]
    metrics: dict[str, float]
    scenario: ScenarioConfig
    controller: str
    events: list[dict] = field(default_factory=list)  # the world's triggered lead events (cut-ins, stops)

    def write_trace(self, path: Path) -> None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(COLUMNS)
        w.writerows(zip(*(self.trace[c] for c in COLUMNS), strict=True))
        write_text_atomic(path, buf.getvalue())


def run_episode(world: CarFollowingWorld, controller: Controller, cfg: ScenarioConfig) -> EpisodeResult:
    s = world.reset(cfg)
    controller.reset(s)
    rows = []
    nan = math.nan
    for _ in range(world.n_steps):
        cmd = controller.act(s)
        out = world.step(cmd.torque_nm, cmd.gear)
        f, t = out.filter, out.terms
        rows.append((
            s.time_s, s.speed, s.lead_speed, s.gap, s.lead_visible, s.accel, out.a_des_answered, out.proposed_torque,
            out.applied_torque, s.wheel_torque, s.gear, cmd.gear, s.gear_refused, s.shift_in_progress, s.fuel_rate,
            s.fuel_mass,
            s.distance, s.engine_speed, s.engine_torque, s.engine_max_torque, s.grade,
            f.h if f else nan, f.bound if f else nan, f.intervened if f else False, f.infeasible if f else False,
            t.total, t.accel, t.fuel, t.torque, t.gear, t.power_reserve,
        ))
        if out.collision:
            break
    arr = list(zip(*rows, strict=True)) if rows else [[] for _ in COLUMNS]
    trace = {c: np.asarray(col) for c, col in zip(COLUMNS, arr, strict=True)}
    metrics = episode_metrics(trace, cfg.step_s, world.spec.fuel_density_kgpl)
    return EpisodeResult(trace=trace, metrics=metrics, scenario=cfg, controller=controller.name,
                         events=list(world.events))
