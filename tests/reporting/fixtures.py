"""A synthetic but realistic run directory for the report tests: short car-following traces from a
kinematic model (IDM-like drivers, an ECBF-like clamp for the filtered controllers), metrics computed
by the library's own `episode_metrics`, and the JSON/CSV/YAML side files the pipelines write."""

from __future__ import annotations

import io
import json
import math
import zlib
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from ecoassist.world.metrics import episode_metrics
from ecoassist.world.trace import COLUMNS, EpisodeId, write_trace

STEP_S = 0.1
FUEL_DENSITY = 0.832  # kg/L
MASS_KG = 7500.0
R_W = 0.498
DRIVERS = {"conscientious": 20.0, "distracted": 350.0}
CONTROLLERS = ("baseline", "baseline_dwell", "baseline_ecbf", "baseline_tuned_ecbf", "rl_ecbf", "rl")
SEEDS = (0, 1)
WARM_EPISODES = 5  # training episodes logged as the warm start's
# tracking-error level and fuel factor per controller: the agent tracks better and uses higher gears
_NOISE = {"baseline": 0.35, "baseline_dwell": 0.3, "baseline_ecbf": 0.3, "baseline_tuned_ecbf": 0.27, "rl_ecbf": 0.15,
          "rl": 0.15}
_FUEL = {"baseline": 1.0, "baseline_dwell": 0.98, "baseline_ecbf": 0.98, "baseline_tuned_ecbf": 0.97, "rl_ecbf": 0.94,
         "rl": 0.94}


def episode_id(driver: str, controller: str, seed: int) -> EpisodeId:
    return EpisodeId("artemis_urban", MASS_KG, 0.0, driver, DRIVERS[driver], controller, seed)


def simulate(driver: str, controller: str, seed: int, n: int = 300, force_collision: bool = False) -> dict:
    """One episode; stops at a collision (gap <= 0) like the real episode loop."""
    rng = np.random.default_rng(zlib.crc32(f"{driver}{controller}{seed}".encode()))
    filtered = controller in ("baseline_ecbf", "baseline_tuned_ecbf", "rl_ecbf") and not force_collision
    gap = DRIVERS[driver]
    v = 8.0 if driver == "conscientious" else 16.0
    vl0 = 8.0 if driver == "conscientious" else 5.0
    dist = fuel = 0.0
    a_prev, gear = 0.0, 3
    rows = []
    for k in range(n):
        t = (k + 1) * STEP_S
        vl = vl0 + 2.0 * math.sin(t / 4.0)
        if driver == "conscientious":  # IDM with the approach term
            s_star = 2.0 + v * 1.5 + v * (v - vl) / (2 * math.sqrt(1.0 * 1.5))
            a_des = 1.0 * (1 - (v / 20.0) ** 4 - (max(s_star, 0.0) / max(gap, 0.1)) ** 2)
        else:  # distracted: free-road term only, brakes far too late
            a_des = 1.0 * (1 - (v / 22.0) ** 4) if gap > 12.0 else -1.0
        a_des = float(np.clip(a_des, -3.0, 1.5))
        h = gap - 2.0
        bound = 0.8 * h + 2.0 * (vl - v)  # ECBF: h'' + 2 h' + 0.8 h >= 0 with the lead not accelerating
        applied = min(a_des, bound) if filtered else a_des
        intervened = filtered and a_des > bound
        infeasible = filtered and bound < -6.5  # beyond the braking limit
        applied = float(np.clip(applied, -5.0, 1.5))
        accel = 0.7 * a_prev + 0.3 * applied + rng.normal(0, _NOISE[controller] * 0.3)
        a_prev = accel
        v = max(0.0, v + accel * STEP_S)
        gap += (vl - v) * STEP_S
        dist += v * STEP_S
        f_res = 0.015 * MASS_KG * 9.81 + 0.5 * 1.2 * 7.71 * 0.08 * v**2
        tq_prop = R_W * (MASS_KG * a_des + f_res)
        tq_app = R_W * (MASS_KG * applied + f_res)
        power_kw = max(0.0, (MASS_KG * accel + f_res) * v) / 1000.0
        rate = (0.6 + 0.065 * power_kw) * _FUEL[controller]
        fuel += rate * STEP_S
        want = int(np.clip(1 + v / 2.4, 1, 10))
        if controller == "baseline" and k % 7 == 0:  # the literal per-step optimum chatters
            want = int(np.clip(want + rng.choice([-1, 1]), 1, 10))
        gear = want if controller != "rl_ecbf" and controller != "rl" else min(10, want + 1)
        eng = v / R_W * 4.0 * max(1.0, 11 - gear)
        r_acc = -abs(accel - a_des)
        rows.append({
            "time_s": t, "speed": v, "lead_speed": vl, "gap": gap, "lead_visible": True, "accel": accel,
            "a_des": a_des, "torque_proposed": tq_prop, "torque_applied": tq_app, "wheel_torque": tq_app,
            "gear": gear, "gear_request": gear, "gear_refused": False, "shift_in_progress": False,
            "fuel_rate": rate, "fuel_mass": fuel, "distance": dist, "engine_speed": eng,
            "engine_torque": tq_app / 40.0, "engine_max_torque": 2000.0, "grade": 0.0,
            "h": h if filtered else math.nan, "bound": bound if filtered else math.nan, "intervened": intervened,
            "infeasible": infeasible, "reward": 0.65 * r_acc - 0.2 * rate / 5, "r_accel": r_acc,
            "r_fuel": -rate / 5, "r_torque": -0.01, "r_gear": 0.0, "r_power_reserve": 0.0,
        })
        if gap <= 0.0:
            break
    return {c: np.asarray([r[c] for r in rows]) for c in COLUMNS}  # the runner's schema, by name


def record(driver: str, controller: str, seed: int, metrics: dict | None, error: str | None = None) -> dict:
    ep = episode_id(driver, controller, seed)
    return {"key": ep.key, **asdict(ep), "status": "error" if error else "ok", "error": error, "metrics": metrics,
            "trace": None if error else f"traces/{ep.key}.csv", "wall_s": 1.23}


def episode_plan() -> Iterable[tuple[str, str, int]]:
    for driver in DRIVERS:
        for c in CONTROLLERS:
            for s in (SEEDS if c.startswith("rl") else SEEDS[:1]):
                yield driver, c, s


def write_eval(run: Path, *, collide: set[tuple[str, str, int]] = frozenset(),
               errors: dict[tuple[str, str, int], str] | None = None, torn: bool = True) -> None:
    """All five controllers for both drivers; `collide` forces a collision (filter off) for an episode,
    `errors` records episodes as failed. Also writes a stale record that a later one supersedes."""
    errors = {("conscientious", "rl", 1): "RuntimeError: fmi2DoStep failed at t = 12.3 s"} if errors is None \
        else errors
    lines = [json.dumps(record("conscientious", "baseline", 0, None, "stale: superseded by the rerun below"))]
    for d, c, s in episode_plan():
        if (d, c, s) in errors:
            lines.append(json.dumps(record(d, c, s, None, errors[(d, c, s)])))
            continue
        tr = simulate(d, c, s, force_collision=(d, c, s) in collide)
        write_trace(run / "eval" / "traces" / f"{episode_id(d, c, s).key}.csv", tr)
        lines.append(json.dumps(record(d, c, s, episode_metrics(tr, STEP_S, FUEL_DENSITY))))
    text = "\n".join(lines) + "\n"
    if torn:
        text += '{"key": "artemis_urban_m7500_g0_distracted_gap350_rl_s2", "cycle": "artem'
    (run / "eval").mkdir(parents=True, exist_ok=True)
    (run / "eval" / "episodes.jsonl").write_text(text)


def write_training(run: Path, seeds: Iterable[int] = SEEDS, collisions: int = 0, n: int = 40) -> None:
    header = ("episode,agent_steps,plant_steps,sim_time_s,return,reward_mean,collision,distance_km,fuel_g,mpg,"
              "interventions,infeasible,driver,mass_kg,initial_gap_m,wall_s,phase")
    for seed in seeds:
        rng = np.random.default_rng(seed)
        rows = [header]
        for e in range(1, n + 1):
            ret = -400 + 300 * (1 - math.exp(-e / 12)) + rng.normal(0, 15)
            mpg = 6.2 + 1.0 * (1 - math.exp(-e / 15)) + rng.normal(0, 0.1)
            coll = int(collisions > 0 and e == n // 2)
            rows.append(f"{e},{e * 1000},{e * 1000},{e * 100.0},{ret},{ret / 1000},{coll},1.2,{300 / mpg},{mpg},"
                        f"{rng.integers(0, 40)},0,{'conscientious' if e % 2 else 'distracted'},{MASS_KG},20.0,3.5,"
                        f"{'clone' if e <= WARM_EPISODES else 'mpo'}")
        d = run / "train" / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        (d / "episodes.csv").write_text("\n".join(rows) + "\n")
        (d / "summary.json").write_text(json.dumps({
            "seed": seed, "total_steps": n * 1000, "agent_period": 1, "wall_time_s": 140.0, "episodes": n,
            "collisions": collisions, "policy": f"{run}/policies/seed{seed}.pt",
            "policy_sha256": f"{seed:02d}" + "ab" * 31,
            # seed 1 validates best (0.8 at step 6000); the later, worse checks are not kept
            "validation": [{"env_steps": 5000, "reward_mean": 0.5, "kept": True},
                           {"env_steps": 6000, "reward_mean": 0.6 + 0.2 * seed, "kept": True},
                           {"env_steps": 7000, "reward_mean": 0.3}]}))


CONFIG = {
    "name": "paper",
    "plant": {"params": "paper", "step_s": 0.1},
    "reward": {"w_a": 0.65, "w_f": 0.2, "w_T": 0.05, "w_g": 0.05, "w_pr": 0.05},
    "ecbf": {"enabled": True, "gains": [0.8, 2.0], "z0_m": 2.0},
    "agent": {},
    "training": {"cycle": "ftp75", "total_steps": 40000, "agent_period": 1},
    "campaign": {"cycles": ["artemis_urban"], "masses_kg": [MASS_KG], "grades_rad": [0.0],
                 "drivers": [{"name": d, "initial_gap_m": g} for d, g in DRIVERS.items()],
                 "controllers": list(CONTROLLERS), "seeds": list(SEEDS), "baseline_dwell_s": 2.0},
}


def fmu_check(passed: bool = True) -> dict:
    return {
        "fmu": "/work/main/fmu/build/truck_paper.fmu", "signal_map": "<canonical names>",
        "guid": "{30366777-801b-76ec-c9b7-c25686d0d7f0}", "sha256": "28edba1adbe0022dbd1f82bcec5f5900"
        "39715ba3c00ce26af56f1e752fd7161f", "model_name": "EcoAssist truck",
        "generation_tool": "EcoAssist 0.1.0 (CasADi 3.8.2)", "reset_strategy": "state", "n_gears": 10,
        "static_problems": [],
        "checks": [
            {"name": "reset equivalence", "passed": True, "detail": "trajectory after reset is bitwise identical",
             "value": None},
            {"name": "finite outputs", "passed": True, "detail": "no NaN or Inf in any output", "value": None},
            {"name": "step-size convergence", "passed": passed,
             "detail": "max |speed(0.1 s) - speed(0.05 s)| over the 60 s manoeuvre (limit 0.05)",
             "value": 0.0 if passed else 0.31},
            {"name": "time per step", "passed": True, "detail": "5.65 µs per 0.1 s step", "value": 5.645},
        ],
        "passed": passed,
    }


def manifest(run: Path) -> dict:
    return {
        "created": "2025-05-01T10:00:00+00:00", "git_commit": "0123456789abcdef0123456789abcdef01234567",
        "versions": {"python": "3.11.2", "ecoassist": "0.1.0", "casadi": "3.8.2", "fmpy": "0.3.22",
                     "numpy": "2.4.6", "gymnasium": "1.1.1", "torch": "2.13.0"},
        "config_name": "paper", "config_sha256": "c" * 64, "parameter_set": "paper",
        "fmu": {"path": "fmu/build/truck_paper.fmu", "guid": "{30366777-801b-76ec-c9b7-c25686d0d7f0}",
                "sha256": "f" * 64, "model_name": "EcoAssist truck", "generation_tool": "EcoAssist 0.1.0",
                "signal_map": None},
        "ecbf": {"code_sha256": "e" * 64, "gains": [0.8, 2.0], "z0_m": 2.0},
        "checkpoints": {f"seed{s}": {"path": f"checkpoints/seed{s}.pt", "sha256": f"{s}" * 64} for s in SEEDS},
        "run": run.name,
    }


def feasibility_png() -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), dpi=80)
    ax = fig.add_subplot()
    v, z = np.meshgrid(np.linspace(0, 30, 60), np.linspace(0, 100, 60))
    ax.contourf(v, z, np.tanh((z - 0.06 * v**2) / 10), levels=12, cmap="RdYlGn")
    ax.set_xlabel("ego speed (m/s)")
    ax.set_ylabel("gap (m)")
    ax.set_title("ECBF feasible with the braking limit")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# the dwell sweep of `ecoassist tune-baseline` (pipelines/tune_baseline.py): 3 s validates best
TUNING_CHOSEN_S = 3.0


def baseline_tuning() -> dict:
    rows = []
    for d in (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0):
        r = 0.84 - 0.004 * (d - TUNING_CHOSEN_S) ** 2
        rows.append({"dwell_s": d, "reward_mean": r, "mpg": 13.2 + 0.1 * d - 0.02 * d**2, "a_rms": 0.40 - 0.01 * d,
                     "collisions": 0.0, "episodes": []})
    return {"created": "2025-05-01T09:00:00+00:00", "key": {"inputs_sha256": "d" * 64, "fmu_guid": "{g}"},
            "config_name": "paper", "config_sha256": "c" * 64,
            "validation": {"cycle": "ftp75", "masses_kg": [5000.0, 7500.0, 10000.0], "seed": 1000003,
                           "driver": "conscientious", "ecbf": True},
            "continuity_dwell_s": 2.0, "chosen_dwell_s": TUNING_CHOSEN_S, "rows": rows, "wall_s": 20.0}


def write_bound(run: Path) -> None:
    """An `ecoassist bound` result for the conscientious episode, its front well above every controller."""
    recs = [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()
            if line.endswith("}")]
    ok = [r for r in recs if r["status"] == "ok" and r["driver"] == "conscientious"]
    ref = next(r["metrics"] for r in ok if r["controller"] == "baseline_ecbf")
    top = 2.0 * max(r["metrics"]["mpg"] for r in ok)
    front = [{"lam": lam, "mpg": top * f, "a_rms": a, "resim": None}
             for lam, a, f in ((100.0, 0.001, 1.0), (1.0, ref["a_rms"], 1.2), (0.01, 10.0, 1.3))]
    (run / "bound").mkdir(exist_ok=True)
    (run / "bound" / "artemis_urban_conscientious_m7500.json").write_text(json.dumps({
        "key": "fixture", "cycle": "artemis_urban", "driver": "conscientious", "mass_kg": MASS_KG,
        "reference": {"controller": "baseline_ecbf", "dwell_s": 2.0, "mpg": ref["mpg"], "a_rms": ref["a_rms"]},
        "target_a_rms": ref["a_rms"], "at_target": front[1], "front": front, "wall_s": 1.0}))


def build_run(root: Path, *, train: bool = True, evaluate: bool = True, ecbf: bool = True, fmu_ok: bool = True,
              tuning: bool = True, collide: set[tuple[str, str, int]] = frozenset(), train_collisions: int = 0,
              errors: dict[tuple[str, str, int], str] | None = None) -> Path:
    run = root / "run-20250501"
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.yaml").write_text(yaml.safe_dump(CONFIG, sort_keys=False))
    (run / "manifest.json").write_text(json.dumps(manifest(run), indent=2))
    (run / "fmu_check.json").write_text(json.dumps(fmu_check(fmu_ok), indent=2))
    if ecbf:
        (run / "ecbf").mkdir(exist_ok=True)
        (run / "ecbf" / "backtoback.json").write_text(json.dumps({
            "n_states": 10000, "max_rel_err_c_vs_casadi": 3.1e-15, "max_rel_err_c_vs_hand": 8.8e-16,
            "tolerance": 1e-9, "passed": True, "compiler": "cc -O2"}))
        (run / "ecbf" / "feasibility.json").write_text(json.dumps({
            "speed_range_mps": [0, 30], "gap_range_m": [0, 350], "grid": [120, 120], "feasible_share": 0.874,
            "min_gap_feasible_at_20mps_m": 24.6, "braking_limit_mps2": 5.0}))
        (run / "ecbf" / "feasibility.png").write_bytes(feasibility_png())
    if tuning:
        (run / "baseline_tuning.json").write_text(json.dumps(baseline_tuning(), indent=2))
    if train:
        write_training(run, collisions=train_collisions)
    if evaluate:
        write_eval(run, collide=collide, errors=errors)
        write_bound(run)
    return run
