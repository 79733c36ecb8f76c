"""`ecoassist bound`: the optimal-control bound on one episode (Tier A, ecoassist/bound/dp.py).

For one cycle, driver and mass: the reference (baseline_ecbf, the tube's centre and the a_rms to
match) is driven on the FMU; the DP is solved for a sweep of tracking weights λ (the MPG vs a_rms
front) and, by bisection on λ, at the reference's a_rms; each front point's schedule is re-simulated
on the FMU behind the filter (an achievable schedule, measured like every controller). Results are
cached by a hash of the model (FMU GUID, parameters), the cycle's data, the scenario, the filter's
design, the DP settings and the bound's code, one file per λ, so a rerun or `make run` costs only
the re-simulations.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecoassist.bound.dp import DpSettings, Rollout, Solution, Stages, build_stages, decide, rollout, solve
from ecoassist.bound.front import place
from ecoassist.bound.powertrain import ArrayPowertrain
from ecoassist.bound.problem import LeadOnStages, PolicyController, demand_function, torque_limit_function
from ecoassist.errors import ConfigError
from ecoassist.io import write_text_atomic
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.world.scenario import ScenarioConfig, lead_trajectory, scenario

REPO = Path(__file__).resolve().parent.parent
DEFAULT_LAMBDAS: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
CODE_FILES = ("ecoassist/bound/dp.py", "ecoassist/bound/powertrain.py", "ecoassist/bound/problem.py",
              "pipelines/bound.py", "models/truck.py", "models/engine.py", "ecoassist/world/driver.py",
              "ecoassist/safety/qp.py", "ecoassist/safety/derivation.py")
REFERENCE = "baseline_ecbf"


@dataclass
class BoundProblem:
    """Everything the DP needs for one episode, assembled once."""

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

    def stages(self):
        ref = self.reference["trace"]
        n = self.lead.steps_per_stage
        idx = np.minimum(np.arange(self.lead.n_stages + 1) * n, len(ref["speed"]) - 1)
        m = self.reference["metrics"]
        return build_stages(self.settings, self.lead.n_stages, np.diff(self.lead.position_m), ref["speed"][idx],
                            ref["gap"][idx], self.demand, self.torque_limit, m["fuel_g"] / (m["distance_km"] * 1000),
                            self.setup.spec.shift_time_s)


def _sha(data: bytes) -> str:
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
    return _sha("\n".join(trees).encode())


def problem_key(cfg: ExperimentConfig, sc: ScenarioConfig, settings: DpSettings, guid: str, design_digest: str,
                dwell_s: float) -> str:
    """Hash of what fixes the bound: model (FMU GUID = model + runtime + parameters), parameters,
    cycle data, scenario, filter design, the reference's dwell, DP settings and the bound's code."""
    from ecoassist.world.cycles import load_cycle

    cyc = load_cycle(sc.cycle)
    parts = {
        "guid": guid, "params": cfg.plant.model_dump(mode="json"),
        "cycle": _sha(np.ascontiguousarray(np.stack([cyc.time_s, cyc.speed_mps])).tobytes()),
        "scenario": sc.model_dump(mode="json"), "ecbf": design_digest, "dwell_s": dwell_s,
        "settings": settings.model_dump(mode="json"),
        "code": code_digest(CODE_FILES),
    }
    return _sha(json.dumps(parts, sort_keys=True).encode())[:16]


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


def resimulate(p: BoundProblem, st: Stages, sol: Solution, which: int) -> dict:
    """The DP's policy for λ = sol.lams[which] on the FMU behind the filter: metrics measured like
    every controller's (the same world, filter, driver and episode runner)."""
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.episode import run_episode

    lam, last = float(sol.lams[which]), st.n_stages - 1

    def policy(k: int, v: float, z: float, gear: int, phase: int, a_des: float) -> tuple[int, float]:
        k = min(k, last)
        t_hi = float(p.torque_limit(k, np.array([v]), np.array([z]))[0])
        d = decide(p.pt, st, p.settings, lam, sol.values[k + 1, ..., which], k, v, z, gear, phase, a_des, t_hi)
        return d.gear, d.offset

    plant = p.setup.open("bound-resim")
    try:
        world = CarFollowingWorld(plant, p.setup.spec, p.cfg.reward, p.safety_filter)
        return run_episode(world, PolicyController(p.setup.spec, policy, p.lead.steps_per_stage), p.scenario).metrics
    finally:
        plant.close()


def _point(p: BoundProblem, r: Rollout, wall_s: float) -> dict:
    return {"lam": r.lam, "mpg": r.mpg(p.setup.spec.fuel_density_kgpl), "a_rms": r.a_rms, "fuel_g": r.fuel_g,
            "distance_m": r.distance_m, "shifts": r.shifts, "z_min": r.z_min, "solve_wall_s": wall_s,
            "gear": r.gear.tolist(), "offset": r.offset.tolist()}


class Solver:
    """Solves λ values in batches (one backward pass for all) and caches each
    (<cache_dir>/<key>/lam_<λ>.json)."""

    def __init__(self, p: BoundProblem, cache_dir: Path, progress: bool = True, resim: bool = True) -> None:
        self.p, self.dir, self.progress, self.resim = p, cache_dir / p.key, progress, resim
        self._stages = None
        self.seen: dict[float, dict] = {}  # every point returned: the front

    def _path(self, lam: float) -> Path:
        return self.dir / f"lam_{lam:.6g}.json"

    def points(self, lams) -> list[dict]:
        lams = [float(f"{lam:.6g}") for lam in lams]
        todo = [lam for lam in lams if not self._path(lam).exists()]
        if todo:
            self._solve(todo)
        out = [json.loads(self._path(lam).read_text()) for lam in lams]
        if self.resim and any(q.get("resim") is None for q in out):  # cached without: solve again
            self._solve([q["lam"] for q in out if q.get("resim") is None])
            out = [json.loads(self._path(lam).read_text()) for lam in lams]
        self.seen.update((q["lam"], q) for q in out)
        return out

    def _solve(self, lams: list[float]) -> None:
        if self._stages is None:
            self._stages = self.p.stages()
        st, p = self._stages, self.p
        t0 = time.perf_counter()
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=st.n_stages, desc=f"bound DP, λ = {', '.join(f'{x:.3g}' for x in lams)}", unit="stage",
                       leave=False)
        sol = solve(p.pt, st, p.settings, lams, None if bar is None else bar.update)
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - t0
        for i, lam in enumerate(lams):
            r = rollout(p.pt, st, p.settings, sol, i, 0.0, p.scenario.initial_gap_m, 1, p.demand, p.torque_limit)
            rec = _point(p, r, wall)
            rec["resim"] = resimulate(p, st, sol, i) if self.resim else None
            write_text_atomic(self._path(lam), json.dumps(rec))


def at_target(solver: Solver, target_a_rms: float, points: list[dict], rounds: int = 2, per_round: int = 3) -> dict:
    """The largest-MPG point with a_rms ≤ target: the sweep's bracket refined on log λ, `per_round`
    λ at a time (a_rms falls as λ grows)."""
    pts = sorted(points, key=lambda q: q["lam"])
    ok = [q for q in pts if q["a_rms"] <= target_a_rms]
    if not ok:
        raise ConfigError(f"no λ of the sweep reaches a_rms ≤ {target_a_rms:.3f}; add larger λ (--lambdas)")
    hi = ok[0]
    lower = [q for q in pts if q["lam"] < hi["lam"]]
    if not lower:
        return hi
    lo = lower[-1]  # a_rms above the target
    for _ in range(rounds):
        grid = np.geomspace(lo["lam"], hi["lam"], per_round + 2)[1:-1]
        for q in solver.points(grid):
            if q["a_rms"] <= target_a_rms and q["lam"] < hi["lam"]:
                hi = q
            elif q["a_rms"] > target_a_rms and q["lam"] > lo["lam"]:
                lo = q
    return hi


def run_bound(cfg: ExperimentConfig, cycle: str, driver: str, mass_kg: float, settings: DpSettings,
              lambdas: tuple[float, ...], cache_dir: Path, out: Path | None, progress: bool = True,
              resim: bool = True, rounds: int = 2, end_s: float | None = None) -> dict:
    t0 = time.perf_counter()
    p = build_problem(cfg, cycle, driver, mass_kg, settings, end_s=end_s)
    solver = Solver(p, cache_dir, progress, resim)
    front = solver.points(lambdas)
    target = float(p.reference["metrics"]["a_rms"])
    best = at_target(solver, target, front, rounds=rounds)
    del front
    points = sorted(solver.seen.values(), key=lambda q: q["lam"])
    ref = p.reference["metrics"]
    result = {
        "key": p.key, "cycle": cycle, "driver": driver, "mass_kg": mass_kg,
        "initial_gap_m": p.scenario.initial_gap_m, "settings": settings.model_dump(mode="json"),
        "reference": {"controller": REFERENCE, "dwell_s": p.reference["dwell_s"],
                      **{k: ref[k] for k in ("mpg", "a_rms", "z_min", "shifts", "fuel_g", "distance_km")}},
        "target_a_rms": target, "at_target": _strip(best), "front": [_strip(q) for q in points],
        "wall_s": time.perf_counter() - t0,
    }
    if out is not None:
        write_text_atomic(out, json.dumps(result, indent=1))
    return result


def _strip(q: dict) -> dict:
    return {k: v for k, v in q.items() if k not in ("gear", "offset")}


# -- placing a run's controllers ------------------------------------------------------------------------


def place_controllers(result: dict, run_dir: Path) -> list[dict]:
    """Every controller of an evaluated run on the bound's episode (ecoassist/bound/front.py `place`)."""
    from ecoassist.pipelines.evaluate import load_records

    return place(result, load_records(run_dir))


# -- Tier B: the full objective (ecoassist/bound/ocp.py) ------------------------------------------------

TIER_B_CODE = ("ecoassist/bound/ocp.py", "ecoassist/bound/stage_hessian.py", "ecoassist/bound/rounding.py",
               "ecoassist/bound/problem.py", "ecoassist/bound/receding.py", "ecoassist/world/reward.py",
               "pipelines/bound.py", "pipelines/bound_receding.py", "pipelines/bound_cycle.py")
# what a receding window reads (bound_receding.chain_setup and its solve): the rounding and the cycle's pipeline
# only pick the fixed chains' gears, whose windows are kept under a hash of those gears, so a change there keeps
# the windows already solved
WINDOW_CODE = tuple(f for f in TIER_B_CODE if f not in ("ecoassist/bound/rounding.py", "pipelines/bound_cycle.py"))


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
    z = reference_gaps(p, n_stages) + s.gap_offset_m
    return np.stack([v - s.speed_halfwidth_mps, v + s.speed_halfwidth_mps,
                     z * np.exp(-s.gap_log_halfwidth) - s.gap_offset_m, z * np.exp(s.gap_log_halfwidth)
                     - s.gap_offset_m], axis=1)


def reference_gaps(p: BoundProblem, n_stages: int) -> np.ndarray:
    """(K + 1,): the reference's gap at the nodes (trace row i is the state after plant step i + 1)."""
    tr, n = p.reference["trace"], p.lead.steps_per_stage
    return np.r_[p.scenario.initial_gap_m, tr["gap"][np.arange(1, n_stages + 1) * n - 1]]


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
    """The reference's schedule driven through the NLP's model (`Ocp.follow`): a consistent, feasible point
    of the NLP with the reference's gears, the first initial point and the floor of the fixed-gear solve."""
    speed, gears, torque = reference_schedule(p, ocp.case.n_stages)
    sol, _ = ocp.rollout(ocp.follow(speed, gears, torque), gears)
    return sol, gears


def resimulate_schedule(p: BoundProblem, gears: np.ndarray, torque: np.ndarray, speed: np.ndarray) -> dict:
    """A rounded schedule (stage gears, torques and planned speeds per plant step) on the FMU behind the
    filter, measured like every controller."""
    from ecoassist.bound.problem import ScheduleController
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.episode import run_episode

    plant = p.setup.open("bound-tier-b")
    try:
        world = CarFollowingWorld(plant, p.setup.spec, p.cfg.reward, p.safety_filter)
        ctl = ScheduleController(p.setup.spec, gears, torque, speed, p.lead.steps_per_stage)
        return run_episode(world, ctl, p.scenario).metrics
    finally:
        plant.close()


def solve_tier_b(p: BoundProblem, say=print, library_dir: Path | None = None) -> dict:
    """The reference driven through the model (a feasible point); the NLP with the reference's gears fixed
    from it; the relaxed NLP from it (through the ε continuation); sum-up rounding and the NLP with the
    rounded gears fixed; the better fixed-gear solve is the schedule, and the relaxed NLP again from it.
    The bound is the best relaxed solve IPOPT reports solved (none: no bound); the schedule goes on the FMU."""
    from ecoassist.bound.ocp import SOLVED, as_guess
    from ecoassist.bound.rounding import sum_up_rounding

    t0 = time.perf_counter()
    spec = p.setup.spec
    rho = spec.fuel_density_kgpl
    ocp = tier_b_ocp(p, library_dir=library_dir)
    K, G = ocp.case.n_stages, ocp.truck.n_gears
    say(f"  Tier B NLP: {K} stages x {G} gears, built in {time.perf_counter() - t0:.0f} s")

    def solve(name: str, start, gears=None, warm: bool = True):  # warm: from a feasible point
        sol = ocp.solve(as_guess(start), gears, warm)
        say(f"  {name}: {sol.status}, {sol.iterations} iterations, {sol.wall_s:.0f} s, reward {sol.reward_mean:.4f}")
        return sol

    ref_model, ref_gears = reference_on_model(p, ocp)
    say(f"  the reference on the model: reward {ref_model.reward_mean:.4f}, largest violation "
        f"{ocp.constraint_violation(ref_model):.1e}")
    fixed_ref = solve("gears fixed (the reference's)", ref_model, ref_gears)
    relaxed = solve("relaxed NLP from the reference", ref_model, warm=False)
    sur = sum_up_rounding(relaxed.weights, relaxed.speed, ocp.case.gear0, spec.gear_allowed, ocp.truck.shift_stages)
    # cold, through the continuation: the relaxed optimum with its gears rounded is no feasible point, and a
    # warm start (small barrier) from it ends in a poor local optimum
    fixed_sur = solve("gears fixed (sum-up rounding)", relaxed, sur, warm=False)
    candidates = [(s, name, g) for s, name, g in ((fixed_sur, "sum-up rounding", sur),
                                                  (fixed_ref, "reference's gears", ref_gears)) if s.status in SOLVED]
    if not candidates:
        raise RuntimeError("Tier B: neither fixed-gear NLP solved; no schedule to re-simulate")
    rounded, rounding, gears = max(candidates, key=lambda c: c[0].reward)
    again = solve("relaxed NLP from the schedule", rounded)
    relaxed_solved = [s for s in (relaxed, again) if s.status in SOLVED]
    best = max(relaxed_solved, key=lambda s: s.reward) if relaxed_solved else None
    t1 = time.perf_counter()
    fmu = resimulate_schedule(p, gears, rounded.torque, rounded.step_speed)
    say(f"  the schedule on the FMU behind the filter: reward {fmu['reward_mean']:.4f}, "
        f"{fmu['mpg']:.3f} MPG ({time.perf_counter() - t1:.0f} s)")
    return {
        "relaxed": best.as_dict(rho) if best else None,
        "relaxed_runs": {"from the reference": relaxed.as_dict(rho), "from the schedule": again.as_dict(rho)},
        "relaxed_violation": ocp.violation_by_group(best) if best else None,
        "reference_model": ref_model.as_dict(rho), "fixed_reference_gears": fixed_ref.as_dict(rho),
        "rounded_model": rounded.as_dict(rho), "rounding": rounding,
        "rounded_fmu": {k: fmu[k] for k in ("reward_mean", "mpg", "a_rms", "z_min", "collisions", "shifts",
                                            "interventions", "fuel_g", "distance_km")},
        "gap_model_pct": 100.0 * (1.0 - rounded.reward / best.reward) if best else None,
        "gap_fmu_pct": 100.0 * (1.0 - fmu["reward_mean"] / best.reward_mean) if best else None,
        "constraint_violation_rounded": ocp.constraint_violation(rounded),
        "gears": gears.tolist(), "torque": rounded.torque.tolist(), "speed": rounded.speed.tolist(),
        "step_speed": rounded.step_speed.tolist(),
        "fuel_fit_rms_gps": ocp.truck.maps.fuel_rms_gps, "full_load_fit_rms_nm": ocp.truck.maps.full_load_rms_nm,
        "n_stages": K, "wall_s": time.perf_counter() - t0, "load_average": os.getloadavg()[0],
    }


def reference_terms(p: BoundProblem) -> dict[str, float]:
    """Eq. 1's terms of the reference on the FMU, each its mean per plant step (as `OcpSolution.terms_mean`)."""
    from ecoassist.world.reward import RewardTerms

    tr = p.reference["trace"]
    return {name: float(np.mean(tr[f"r_{name}"])) for name in RewardTerms._fields}


def run_tier_b(cfg: ExperimentConfig, cycle: str, driver: str, mass_kg: float, end_s: float | None,
               cache_dir: Path, progress: bool = True, window: tuple[float, float] | None = None) -> dict:
    """Tier B on one episode (optionally its first end_s seconds), in one NLP or (window = (W, C) seconds)
    by receding windows, cached by the Tier A key of the episode, the reward's weights and the code of Tier B
    (<cache_dir>/<key>/tier_b[_w<W>_c<C>].json; the receding chain's windows under the key of the code a
    window's solve reads, `WINDOW_CODE`)."""
    from ecoassist.bound.receding import Windows

    say = print if progress else (lambda *_: None)
    p = build_problem(cfg, cycle, driver, mass_kg, DpSettings(), end_s=end_s)

    def key_of(code: tuple[str, ...]) -> str:  # the reward's weights too: Tier B maximises eq. 1
        return _sha(json.dumps({"episode": p.key, "reward": cfg.reward.model_dump(mode="json"),
                                "code": code_digest(code)}, sort_keys=True).encode())[:16]

    key = key_of(TIER_B_CODE)
    windows = None
    if window is not None:
        stage = p.settings.stage_s
        windows = Windows(int(round(window[0] / stage)), int(round(window[1] / stage)))
    tag = "" if windows is None else f"_w{windows.stages}_c{windows.commit}"
    path = cache_dir / key / f"tier_b{tag}.json"
    if path.exists():
        say(f"  Tier B from the cache ({path})")
        return json.loads(path.read_text())
    ref = p.reference["metrics"]
    if windows is None:
        body = solve_tier_b(p, say, cache_dir / "nlp_lib")
    else:
        from ecoassist.pipelines.bound_cycle import solve_tier_b_cycle

        body = solve_tier_b_cycle(p, windows, cache_dir / key_of(WINDOW_CODE) / tag.lstrip("_"),
                                  cache_dir / "nlp_lib", say)
    result = {"key": key, "cycle": cycle, "driver": driver, "mass_kg": mass_kg, "end_s": end_s,
              "reference": {"controller": REFERENCE, **{k: ref[k] for k in ("reward_mean", "mpg", "a_rms", "z_min")},
                            "terms": reference_terms(p)},
              **body}
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(result, indent=1))
    return result
