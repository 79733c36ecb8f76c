"""`ecoassist bound`: the optimal-control bound on one episode (pipelines/bound_episode.py): Tier A
(ecoassist/bound/dp.py) and Tier B in one NLP (ecoassist/bound/ocp.py; the whole cycle by receding windows:
bound_cycle.py).

For one cycle, driver and mass: the reference (baseline_ecbf, the tube's centre and the a_rms to
match) is driven on the FMU; the DP is solved for a sweep of tracking weights λ (the MPG vs a_rms
front) and, by bisection on λ, at the reference's a_rms; each front point's schedule is re-simulated
on the FMU behind the filter (an achievable schedule, measured like every controller). Results are
cached by a hash of the episode (`problem_key`: the model's FMU GUID and parameters, the cycle's data, the
scenario, the filter's design, the DP settings, the episode's code) and each tier's own code, one file per λ
for Tier A, so a rerun or `make run` costs only the re-simulations.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from ecoassist.bound.dp import DpSettings, Rollout, Solution, Stages, build_stages, decide, rollout, solve
from ecoassist.bound.front import place
from ecoassist.bound.problem import PolicyController
from ecoassist.errors import ConfigError
from ecoassist.io import write_text_atomic
from ecoassist.pipelines.bound_episode import (
    REFERENCE,
    BoundProblem,
    build_problem,
    code_digest,
    reference_on_model,
    sha256_hex,
    tier_b_ocp,
)
from ecoassist.pipelines.config import ExperimentConfig

DEFAULT_LAMBDAS: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
TIER_A_CODE = ("ecoassist/bound/dp.py", "pipelines/bound.py")  # with the episode's (bound_episode.EPISODE_CODE)


def tier_a_key(p: BoundProblem) -> str:
    """Tier A's cache key: the episode's and the DP's code."""
    return sha256_hex(json.dumps({"episode": p.key, "code": code_digest(TIER_A_CODE)}, sort_keys=True).encode())[:16]


def dp_stages(p: BoundProblem) -> Stages:
    """The DP's stages of the episode, around the reference."""
    ref = p.reference["trace"]
    n = p.lead.steps_per_stage
    idx = np.minimum(np.arange(p.lead.n_stages + 1) * n, len(ref["speed"]) - 1)
    m = p.reference["metrics"]
    return build_stages(p.settings, p.lead.n_stages, np.diff(p.lead.position_m), ref["speed"][idx], ref["gap"][idx],
                        p.demand, p.torque_limit, m["fuel_g"] / (m["distance_km"] * 1000), p.setup.spec.shift_time_s)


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
        self.p, self.dir, self.progress, self.resim = p, cache_dir / tier_a_key(p), progress, resim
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
            self._stages = dp_stages(self.p)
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
        "key": tier_a_key(p), "cycle": cycle, "driver": driver, "mass_kg": mass_kg,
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
               "ecoassist/bound/receding.py", "ecoassist/world/reward.py", "pipelines/bound.py",
               "pipelines/bound_receding.py", "pipelines/bound_cycle.py")  # with the episode's
# what a receding window reads (bound_receding.chain_setup and its solve, with the episode's case and NLP): the
# rounding and this module only pick the fixed chains' gears (whose windows are kept under a hash of those gears)
# and report, so a change there keeps the windows already solved
WINDOW_CODE = ("ecoassist/bound/ocp.py", "ecoassist/bound/stage_hessian.py", "ecoassist/bound/receding.py",
               "ecoassist/world/reward.py", "pipelines/bound_receding.py")


def resimulate_schedule(p: BoundProblem, gears: np.ndarray, torque: np.ndarray, speed: np.ndarray,
                        gap: np.ndarray) -> dict:
    """A rounded schedule (stage gears, torques, planned speeds and gaps per plant step) on the FMU behind the
    filter, measured like every controller."""
    from ecoassist.bound.problem import ScheduleController
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.episode import run_episode

    plant = p.setup.open("bound-tier-b")
    try:
        world = CarFollowingWorld(plant, p.setup.spec, p.cfg.reward, p.safety_filter)
        ctl = ScheduleController(p.setup.spec, gears, torque, speed, gap, p.lead.steps_per_stage)
        return run_episode(world, ctl, p.scenario).metrics
    finally:
        plant.close()


def solve_tier_b(p: BoundProblem, say=print, library_dir: Path | None = None) -> dict:
    """The reference driven through the model (a feasible point); the NLP with the reference's gears fixed
    from it; the relaxed NLP from it (through the ε continuation); sum-up rounding and the NLP with the
    rounded gears fixed; the better fixed-gear solve is the schedule, and the relaxed NLP again from it.
    The bound is the best relaxed solve IPOPT reports solved (none: no bound); the schedule goes on the FMU."""
    from ecoassist.bound.ocp import SOLVED, as_guess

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
        f"{ocp.constraint_violation(ref_model, strict=True):.1e}")
    fixed_ref = solve("gears fixed (the reference's)", ref_model, ref_gears)
    relaxed = solve("relaxed NLP from the reference", ref_model, warm=False)
    # cold, through the continuation: the relaxed optimum with its gears rounded is no feasible point, and a
    # warm start (small barrier) from it ends in a poor local optimum
    fixed = {name: (solve(f"gears fixed ({name})", relaxed, g, warm=False), g)
             for name, g in roundings(relaxed, ocp, spec, p.settings.stage_s).items()}
    fixed["reference's gears"] = (fixed_ref, ref_gears)
    candidates = [(s, name, g) for name, (s, g) in fixed.items() if s.status in SOLVED]
    if not candidates:
        raise RuntimeError("Tier B: neither fixed-gear NLP solved; no schedule to re-simulate")
    rounded, rounding, gears = max(candidates, key=lambda c: c[0].reward)
    again = solve("relaxed NLP from the schedule", rounded)
    relaxed_solved = [s for s in (relaxed, again) if s.status in SOLVED]
    best = max(relaxed_solved, key=lambda s: s.reward) if relaxed_solved else None
    return {"relaxed_runs": {"from the reference": relaxed.as_dict(rho), "from the schedule": again.as_dict(rho)},
            "fixed_solves": {name: {"status": s.status, "iterations": s.iterations, "reward_mean": s.reward_mean,
                                    "mpg": s.mpg(rho), "shifts": int(np.count_nonzero(np.diff(g)))}
                             for name, (s, g) in fixed.items()},
            "relaxed_violation": ocp.violation_by_group(best, strict=False) if best else None,
            **schedule_fields(p, ocp, best, ref_model, fixed_ref, rounded, rounding, gears,
                              ocp.constraint_violation(rounded, strict=True), t0, say)}


# the roundings of the relaxed gear weights tried (each then the NLP with its gears fixed; the best schedule
# is kept, the reference's gears one more candidate): sum-up rounding, plain and with a dwell. Plain, it
# chatters where the relaxation spreads its weight over two or three gears (each change a 1 s traction
# interruption); a dwell of 0, 2, 3, 4 and 6 s on the first 15 s of ARTEMIS Urban: 0.634, 0.709, 0.796,
# 0.793 and 0.770 on the model (the reference's gears 0.767, the bound 0.826)
ROUNDING_DWELLS_S = (0.0, 3.0)


def roundings(relaxed, ocp, spec, stage_s: float) -> dict[str, np.ndarray]:
    """The integer gear schedules sum-up rounding makes of a relaxed solution (its weights and node speeds),
    by name: plain, and with each dwell of ROUNDING_DWELLS_S."""
    from ecoassist.bound.rounding import sum_up_rounding

    return {"sum-up rounding" + (f", {d:g} s dwell" if d else ""):
            sum_up_rounding(relaxed.weights, relaxed.speed, ocp.case.gear0, spec.gear_allowed, ocp.truck.shift_stages,
                            int(round(d / stage_s)))
            for d in ROUNDING_DWELLS_S}


def schedule_fields(p: BoundProblem, ocp, best, ref_model, fixed_ref, schedule, rounding: str, gears: np.ndarray,
                    violation: float, t0: float, say=print) -> dict:
    """The schedule (`schedule`, an OcpSolution of the whole episode with these integer gears, the rounding's
    name) re-simulated on the FMU behind the filter, and the result's fields every Tier B solve shares: the bound
    (`best`, None if no relaxed solve converged), the reference on the model (`ref_model`) and with its gears and
    the torques re-optimised (`fixed_ref`), the schedule on the model and on the FMU, their gaps to the bound."""
    from ecoassist.bound.ocp import step_gaps

    rho = p.setup.spec.fuel_density_kgpl
    t1 = time.perf_counter()
    fmu = resimulate_schedule(p, gears, schedule.torque, schedule.step_speed,
                              step_gaps(ocp.case, schedule.step_speed))
    say(f"  the schedule ({rounding}) on the FMU behind the filter: reward {fmu['reward_mean']:.4f}, "
        f"{fmu['mpg']:.3f} MPG ({time.perf_counter() - t1:.0f} s)")
    return {
        "relaxed": best.as_dict(rho) if best else None,
        "reference_model": ref_model.as_dict(rho), "fixed_reference_gears": fixed_ref.as_dict(rho),
        "rounded_model": schedule.as_dict(rho), "rounding": rounding,
        "rounded_fmu": {k: fmu[k] for k in ("reward_mean", "mpg", "a_rms", "z_min", "collisions", "shifts",
                                            "interventions", "fuel_g", "distance_km")},
        "gap_model_pct": 100.0 * (1.0 - schedule.reward / best.reward) if best else None,
        "gap_fmu_pct": 100.0 * (1.0 - fmu["reward_mean"] / best.reward_mean) if best else None,
        "constraint_violation_rounded": violation,
        "gears": np.asarray(gears).tolist(), "torque": schedule.torque.tolist(), "speed": schedule.speed.tolist(),
        "step_speed": schedule.step_speed.tolist(),
        "fuel_fit_rms_gps": ocp.truck.maps.fuel_rms_gps, "full_load_fit_rms_nm": ocp.truck.maps.full_load_rms_nm,
        "n_stages": ocp.case.n_stages, "wall_s": time.perf_counter() - t0, "load_average": os.getloadavg()[0],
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
        return sha256_hex(json.dumps({"episode": p.key, "reward": cfg.reward.model_dump(mode="json"),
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
