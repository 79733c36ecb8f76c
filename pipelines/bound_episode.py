"""The bound's episode, shared by both tiers: the reference (baseline_ecbf) driven on the FMU behind the filter,
the lead on the stage grid and everything the bound's key reads of the episode (`problem_key`); for Tier B the
episode as the NLP's case (`tier_b_case`, with Tier A's tube around the reference), the NLP of a window's shape
(`tier_b_ocp`) and the reference's schedule on the stage grid. What this module does is in every cache key of
the bound (`EPISODE_CODE`), so the tiers' own pipelines (pipelines/bound.py, bound_receding.py, bound_cycle.py)
key only their own code: an edit to Tier A's DP keeps Tier B's hours of solved windows, and back.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecoassist.bound.dp import DpSettings
from ecoassist.bound.powertrain import ArrayPowertrain
from ecoassist.bound.problem import LeadOnStages, demand_function, torque_limit_function
from ecoassist.errors import ConfigError
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.world.scenario import ScenarioConfig, lead_trajectory, scenario

REPO = Path(__file__).resolve().parent.parent

# the code that builds the episode and the NLP's case: in the episode's key (`problem_key`), so in every tier's
# key
EPISODE_CODE = ("pipelines/bound_episode.py", "ecoassist/bound/problem.py", "ecoassist/bound/powertrain.py",
                "models/truck.py", "models/engine.py", "ecoassist/world/driver.py", "ecoassist/safety/qp.py",
                "ecoassist/safety/derivation.py")

REFERENCE = "baseline_ecbf"


@dataclass
class BoundProblem:
    """Everything both tiers need of one episode, assembled once; `key` is the episode's (`problem_key`)."""

    cfg: ExperimentConfig
    scenario: ScenarioConfig
    settings: DpSettings
    pt: ArrayPowertrain
    lead: LeadOnStages
    demand: object
    torque_limit: object
    reference: dict  # the reference episode's metrics and trace
    key: str
    setup: object
    safety_filter: object


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def code_digest(files: tuple[str, ...]) -> str:
    """Hash of what the code does: each module's syntax tree without its docstrings (comments and layout are
    not in it), so that a comment, a docstring or a reformatting keeps hours of cached solves."""
    import ast

    trees = []
    for name in files:
        tree = ast.parse((REPO / name).read_text(), name)
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                    and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
        trees.append(ast.dump(tree))
    return sha256_hex("\n".join(trees).encode())


def problem_key(cfg: ExperimentConfig, sc: ScenarioConfig, settings: DpSettings, guid: str, design_digest: str,
                dwell_s: float) -> str:
    """Hash of what fixes the episode: model (FMU GUID = model + runtime + parameters), parameters, cycle data,
    scenario, filter design, the reference's dwell, the DP settings (Tier B's tube is Tier A's) and the code that
    builds the episode (`EPISODE_CODE`); each tier adds its own code (bound.py `tier_a_key`, `run_tier_b`)."""
    from ecoassist.world.cycles import load_cycle

    cyc = load_cycle(sc.cycle)
    parts = {
        "guid": guid, "params": cfg.plant.model_dump(mode="json"),
        "cycle": sha256_hex(np.ascontiguousarray(np.stack([cyc.time_s, cyc.speed_mps])).tobytes()),
        "scenario": sc.model_dump(mode="json"), "ecbf": design_digest, "dwell_s": dwell_s,
        "settings": settings.model_dump(mode="json"),
        "code": code_digest(EPISODE_CODE),
    }
    return sha256_hex(json.dumps(parts, sort_keys=True).encode())[:16]


def build_problem(cfg: ExperimentConfig, cycle: str, driver: str, mass_kg: float, settings: DpSettings,
                  initial_gap_m: float | None = None, end_s: float | None = None) -> BoundProblem:
    from fmpy import read_model_description

    from ecoassist.models.truck import TruckModel
    from ecoassist.pipelines.assembly import make_filter, plant_setup
    from ecoassist.pipelines.tune_baseline import continuity_dwell
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.controllers import BaselineController
    from ecoassist.world.episode import run_episode

    setup = plant_setup(cfg)
    if setup.params is None:
        raise ConfigError("ecoassist bound needs the built-in truck's symbolic model (plant.fmu is a foreign FMU)")
    if initial_gap_m is None:
        gaps = {d.name: d.initial_gap_m for d in cfg.campaign.drivers}
        initial_gap_m = gaps.get(driver, 20.0)
    sc = scenario(driver, cycle=cycle, step_s=cfg.plant.step_s, mass_kg=mass_kg, initial_gap_m=initial_gap_m,
                  end_s=end_s)
    flt = make_filter(cfg.ecbf.model_copy(update={"enabled": True}), setup.spec, setup.step_s)
    dwell = continuity_dwell(cfg.campaign, setup.spec)
    plant = setup.open("bound-reference")
    try:
        world = CarFollowingWorld(plant, setup.spec, cfg.reward, flt)
        # the reward's normalizers and the power reserve's a_req fit as a fresh world starts with them
        scales = world.reward_scales
        norms = {"fuel_norm_gps": scales.fuel_norm_gps, "torque_norm_nm": scales.torque_norm_nm,
                 "a_req": tuple(world.power_reserve.k)}
        ref = run_episode(world, BaselineController(setup.spec, dwell, cfg.plant.step_s), sc)
    finally:
        plant.close()
    lead = LeadOnStages.of(lead_trajectory(sc), settings.stage_s)
    model = TruckModel.from_parameters(setup.params)
    guid = read_model_description(str(setup.fmu_path)).guid
    eq = flt.equations
    key = problem_key(cfg, sc, settings, guid, eq.digest(), dwell)
    return BoundProblem(cfg, sc, settings, ArrayPowertrain.of(model, mass_kg, sc.grade_rad), lead,
                        demand_function(sc, lead), torque_limit_function(eq.closed_form, setup.spec, sc, lead),
                        {"metrics": ref.metrics, "trace": ref.trace, "dwell_s": dwell, "reward": norms}, key, setup,
                        flt)


# -- Tier B: the episode as the NLP's case (ecoassist/bound/ocp.py) ------------------------------------------


def tier_b_case(p: BoundProblem):
    """The bound's episode on the stage grid (the lead on the plant step, the start)."""
    from ecoassist.bound.ocp import OcpCase

    sc = p.scenario
    lead = lead_trajectory(sc)
    if np.max(p.reference["trace"]["gap"]) > 0.8 * sc.radar_range_m:
        raise ConfigError("Tier B takes the lead in radar range throughout; the reference loses it")
    case = OcpCase.of(lead.position_m, lead.speed_mps, sc.step_s, p.lead.steps_per_stage, sc.initial_gap_m,
                      sc.mass_kg, sc.grade_rad)
    return replace(case, gap_max_m=sc.radar_range_m, tube=reference_tube(p, case.n_stages))


def reference_tube(p: BoundProblem, n_stages: int) -> np.ndarray:
    """(K + 1, 4): per node the lowest and highest speed and gap of Tier A's tube around the reference (speed
    ± the DP's half-width, ln(gap + c) ± its half-width), so both tiers search the same neighbourhood."""
    s = p.settings
    v = reference_schedule(p, n_stages)[0][::p.lead.steps_per_stage]  # the reference's speed at the nodes
    z = reference_gaps(p, n_stages)[::p.lead.steps_per_stage] + s.gap_offset_m
    return np.stack([v - s.speed_halfwidth_mps, v + s.speed_halfwidth_mps,
                     z * np.exp(-s.gap_log_halfwidth) - s.gap_offset_m, z * np.exp(s.gap_log_halfwidth)
                     - s.gap_offset_m], axis=1)


def reference_gaps(p: BoundProblem, n_stages: int) -> np.ndarray:
    """(K·n + 1,): the reference's gap per plant step (trace row i is the state after plant step i + 1)."""
    return np.r_[p.scenario.initial_gap_m, p.reference["trace"]["gap"][: n_stages * p.lead.steps_per_stage]]


def tier_b_ocp(p: BoundProblem, ipopt: dict | None = None, build=None, stages: int | None = None,
               library_dir: Path | None = None):
    """The NLP of the bound's episode (or of its first `stages` stages: a receding window's shape): the
    truck, the world's reward scales and the filter's ECBF rows. Built as one SX graph with the Lagrangian's
    Hessian assembled from the stage's, compiled (kept under `library_dir`), unless `build` says otherwise."""
    from ecoassist.bound.ocp import Build, Ocp, OcpReward, Truck, ecbf_rows
    from ecoassist.bound.receding import window_case
    from ecoassist.models.truck import TruckModel
    from ecoassist.world.reward import RewardScales

    sc, spec = p.scenario, p.setup.spec
    case = tier_b_case(p)
    if stages is not None:
        case = window_case(case, 0, stages, None, 0)
    truck = Truck(TruckModel.from_parameters(p.setup.params), spec.brake_limit_nm(sc.mass_kg),
                  int(round(spec.shift_time_s / p.settings.stage_s)))
    r = p.reference["reward"]
    reward = OcpReward(RewardScales(p.cfg.reward, r["fuel_norm_gps"], r["torque_norm_nm"]), tuple(r["a_req"]))
    build = build or Build(expand=True, stage_hessian=True, library_dir=None if library_dir is None
                           else str(library_dir))
    return Ocp(truck, case, sc.driver, reward, ecbf_rows(p.safety_filter.equations), ipopt, build)


def reference_schedule(p: BoundProblem, n_stages: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference episode on the stage grid: (speeds per plant step (K·n + 1), stage gears, torques per
    plant step (K, n)). Trace row i is the state after plant step i + 1; a stage's gear is the one engaged
    over most of its steps, held where the FMU would refuse the change at the stage's start (the reference
    shifted inside a stage, where its speed allowed it) and while a shift is in progress."""
    from ecoassist.bound.rounding import held_where_refused

    tr, n = p.reference["trace"], p.lead.steps_per_stage
    rows = np.arange(n_stages * n).reshape(n_stages, n)
    speed = np.r_[tr["speed"][0] - tr["accel"][0] * p.scenario.step_s, tr["speed"][: n_stages * n]]
    majority = np.array([np.bincount(g).argmax() for g in tr["gear"][rows].astype(int)])
    spec = p.setup.spec
    gears = held_where_refused(majority, speed[::n], 1, spec.gear_allowed,
                               int(round(spec.shift_time_s / p.settings.stage_s)))
    return speed, gears, tr["torque_applied"][rows]


def reference_on_model(p: BoundProblem, ocp):
    """The reference's schedule driven through the NLP's model (`Ocp.follow`, its speeds and gaps): a
    consistent, feasible point
    of the NLP with the reference's gears, the first initial point and the floor of the fixed-gear solve."""
    speed, gears, torque = reference_schedule(p, ocp.case.n_stages)
    sol, _ = ocp.rollout(ocp.follow(speed, gears, torque, reference_gaps(p, ocp.case.n_stages)), gears)
    return sol, gears
