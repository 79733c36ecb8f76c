"""The episode runner: one controller in the car-following world, a full trace per plant step (the
schema of ecoassist/world/trace.py), and the metrics computed from it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path

import numpy as np

from ecoassist.world.car_following import CarFollowingWorld, FilterOutcome, StepOutcome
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


# The trace columns a step's outcome gives, in `_step_values`' order; every other column is the world
# state's attribute of the same name. The runner gathers the two parts per step and puts the columns in
# the schema's order once, at the end, so no hand-written row order can drift from the schema.
_STEP_COLUMNS = ("a_des", "torque_proposed", "torque_applied", "gear_request", "h", "bound", "intervened",
                 "infeasible", "reward", *(f"r_{name}" for name in RewardTerms._fields))
_STATE_COLUMNS = tuple(c for c in COLUMNS if c not in _STEP_COLUMNS)
_state_values = attrgetter(*_STATE_COLUMNS)
_NO_FILTER = (math.nan, math.nan, False, False)


def _step_values(o: StepOutcome, f: FilterOutcome | None, t: RewardTerms) -> tuple:
    filtered = (f.h, f.bound, f.intervened, f.infeasible) if f else _NO_FILTER
    # a_des: the demand the step answered, not the state's next one
    return (o.a_des_answered, o.proposed_torque, o.applied_torque, o.gear_request, *filtered, t.total, *t)


def _columns(names: tuple[str, ...], rows: list[tuple]) -> dict[str, np.ndarray]:
    columns = zip(*rows, strict=True) if rows else [()] * len(names)
    return {c: np.asarray(col) for c, col in zip(names, columns, strict=True)}


def run_episode(world: CarFollowingWorld, controller: Controller, cfg: ScenarioConfig) -> EpisodeResult:
    s = world.reset(cfg)
    controller.reset(s)
    state_rows, step_rows = [], []
    for _ in range(world.n_steps):
        cmd = controller.act(s)
        out = world.step(cmd.torque_nm, cmd.gear)
        state_rows.append(_state_values(s))
        step_rows.append(_step_values(out, out.filter, out.terms))
        if out.collision:
            break
    by_name = {**_columns(_STATE_COLUMNS, state_rows), **_columns(_STEP_COLUMNS, step_rows)}
    trace = {c: by_name[c] for c in COLUMNS}
    metrics = episode_metrics(trace, cfg.step_s, world.spec.fuel_density_kgpl)
    return EpisodeResult(trace=trace, metrics=metrics, scenario=cfg, controller=controller.name,
                         events=list(world.events))
