"""The episode runner: one controller in the car-following world, a full trace per plant step (the
schema of ecoassist/world/trace.py), and the metrics computed from it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ecoassist.world.car_following import CarFollowingWorld, FilterOutcome, StepOutcome, WorldState
from ecoassist.world.controllers import Controller
from ecoassist.world.metrics import episode_metrics
from ecoassist.world.reward import RewardTerms
from ecoassist.world.scenario import ScenarioConfig
from ecoassist.world.trace import COLUMNS, Trace, write_trace


@dataclass
class EpisodeResult:
    trace: Trace
    metrics: dict[str, float]
    scenario: ScenarioConfig
    controller: str
    events: list[dict] = field(default_factory=list)  # the world's triggered lead events (cut-ins, stops)

    def write_trace(self, path: Path) -> None:
        write_trace(path, self.trace)


# Where the runner reads each trace column after a step: the world state `s` holds most of them under
# their own name; these come from the step's outcome `o`, its filter outcome `f` (None without a filter)
# and its reward terms `t`.
_FROM_STEP: dict[str, str] = {
    "a_des": "o.a_des_answered",  # the demand the step answered, not the state's next one
    "torque_proposed": "o.proposed_torque",
    "torque_applied": "o.applied_torque",
    "gear_request": "o.gear_request",
    "h": "f.h if f else nan",
    "bound": "f.bound if f else nan",
    "intervened": "f.intervened if f else False",
    "infeasible": "f.infeasible if f else False",
    "reward": "t.total",
    **{f"r_{name}": f"t.{name}" for name in RewardTerms._fields},
}
# Compiled once (as namedtuple compiles its constructor) into the function that returns a step's row in
# the schema's order: the loop builds one tuple per step, as cheap as a hand-written row, and no
# hand-written order can drift from the schema.
_row: Callable[[WorldState, StepOutcome, FilterOutcome | None, RewardTerms], tuple] = eval(
    f"lambda s, o, f, t: ({', '.join(_FROM_STEP.get(c, f's.{c}') for c in COLUMNS)},)", {"nan": math.nan})


def run_episode(world: CarFollowingWorld, controller: Controller, cfg: ScenarioConfig) -> EpisodeResult:
    s = world.reset(cfg)
    controller.reset(s)
    rows = []
    for _ in range(world.n_steps):
        cmd = controller.act(s)
        out = world.step(cmd.torque_nm, cmd.gear)
        rows.append(_row(s, out, out.filter, out.terms))
        if out.collision:
            break
    columns = zip(*rows, strict=True) if rows else [()] * len(COLUMNS)
    trace = {c: np.asarray(col) for c, col in zip(COLUMNS, columns, strict=True)}
    metrics = episode_metrics(trace, cfg.step_s, world.spec.fuel_density_kgpl)
    return EpisodeResult(trace=trace, metrics=metrics, scenario=cfg, controller=controller.name,
                         events=list(world.events))
