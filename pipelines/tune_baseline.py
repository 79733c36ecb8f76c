"""`ecoassist tune-baseline`: the anti-chatter baseline's dwell chosen on the validation episodes, as
sincerely as the agent's policy is selected there (never on an evaluation cycle).

Each dwell of the sweep drives every validation episode (pipelines/validation.py) behind the same ECBF
filter as `baseline_ecbf`; the dwell with the best mean validation reward is the one `baseline_tuned_ecbf`
evaluates with. The sweep is written to <run>/baseline_tuning.json and reused while what it depends on
(plant, reward, ECBF, validation episodes, FMU, dwells) is unchanged; anything else in the config (the
agent, the campaign) may change without a recomputation."""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ecoassist.errors import ConfigError
from ecoassist.io import read_json_or_none, write_json_atomic
from ecoassist.pipelines.assembly import PlantSetup, make_filter
from ecoassist.pipelines.config import CampaignSection, ExperimentConfig
from ecoassist.pipelines.provenance import sha256_file
from ecoassist.pipelines.validation import validation_scenarios
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.controllers import anti_chatter_dwell_s

DWELLS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0)
TUNING_FILE = "baseline_tuning.json"
METRICS = ("reward_mean", "mpg", "a_rms", "collisions")


def continuity_dwell(campaign: CampaignSection, spec: VehicleSpec) -> float:
    """The dwell of `baseline_dwell` / `baseline_ecbf`: campaign.baseline_dwell_s, default the anti-chatter
    rule's, kept for continuity with earlier results."""
    d = campaign.baseline_dwell_s
    return anti_chatter_dwell_s(spec) if d is None else float(d)


def _episode(plant, setup: PlantSetup, cfg: ExperimentConfig, safety_filter, dwell: float, sc) -> dict:
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.controllers import BaselineController
    from ecoassist.world.episode import run_episode

    world = CarFollowingWorld(plant, setup.spec, cfg.reward, safety_filter)
    m = run_episode(world, BaselineController(setup.spec, dwell, cfg.plant.step_s), sc).metrics
    return {"mass_kg": sc.mass_kg, **{k: float(m[k]) for k in METRICS}}


def dwell_sweep(cfg: ExperimentConfig, setup: PlantSetup, dwells: Sequence[float] = DWELLS) -> list[dict]:
    """One row per dwell: the mean over the validation episodes of reward, MPG and a_rms (collisions
    summed), and the per-episode values. The ECBF is on, as for baseline_ecbf."""
    if not dwells:
        raise ConfigError("the dwell sweep needs at least one dwell")
    scenarios = validation_scenarios(cfg)
    safety_filter = make_filter(cfg.ecbf.model_copy(update={"enabled": True}), setup.spec, setup.step_s)
    plant = setup.open(instance_name="tune-baseline")
    rows = []
    try:
        for d in dwells:
            eps = [_episode(plant, setup, cfg, safety_filter, float(d), sc) for sc in scenarios]
            row = {"dwell_s": float(d)}
            row.update({k: float(np.mean([e[k] for e in eps])) for k in ("reward_mean", "mpg", "a_rms")})
            row["collisions"] = float(sum(e["collisions"] for e in eps))
            row["episodes"] = eps
            rows.append(row)
            print(f"  dwell {d:g} s: validation reward {row['reward_mean']:.4f}, MPG {row['mpg']:.2f}, "
                  f"a_rms {row['a_rms']:.3f}", flush=True)
    finally:
        plant.close()
    return rows


def choose_dwell(rows: Sequence[dict]) -> float:
    """The dwell with the best mean validation reward among those without a collision (the first of
    equal ones)."""
    ok = [r for r in rows if not r.get("collisions") and math.isfinite(r.get("reward_mean", math.nan))]
    if not ok:
        raise ConfigError("every dwell of the sweep collided or gave no reward: no dwell to choose")
    return float(max(ok, key=lambda r: r["reward_mean"])["dwell_s"])


def tuning_key(cfg: ExperimentConfig, setup: PlantSetup, dwells: Sequence[float] = DWELLS) -> dict:
    """What the sweep depends on; a stored sweep with the same key is reused."""
    from fmpy import read_model_description

    t = cfg.training
    inputs = {"plant": cfg.plant.model_dump(mode="json"), "reward": cfg.reward.model_dump(mode="json"),
              "ecbf": cfg.ecbf.model_dump(mode="json"), "cycle": t.cycle, "initial_gap_m": t.initial_gap_m,
              "randomization": t.randomization.model_dump(mode="json"),
              "validation": t.validation.model_dump(mode="json"),
              "vehicle_sha256": sha256_file(Path(cfg.plant.vehicle)) if cfg.plant.vehicle else None,
              "map_sha256": sha256_file(setup.map_path) if setup.map_path else None}
    return {
        "inputs_sha256": hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest(),
        "fmu_guid": read_model_description(str(setup.fmu_path)).guid,
        "fmu_sha256": sha256_file(setup.fmu_path),
        "dwells_s": [float(d) for d in dwells],
    }


def tune_baseline(cfg: ExperimentConfig, setup: PlantSetup, run_dir: Path, dwells: Sequence[float] = DWELLS,
                  force: bool = False) -> dict:
    """The stored sweep of the run if its key matches, else a new sweep written (atomically) in its place."""
    path = Path(run_dir) / TUNING_FILE
    key = tuning_key(cfg, setup, dwells)
    old = read_json_or_none(path)
    if not force and isinstance(old, dict) and old.get("key") == key and "chosen_dwell_s" in old:
        print(f"baseline dwell: {old['chosen_dwell_s']:g} s (reusing {path})")
        return old
    why = "forced" if force and old else ("the config or FMU changed" if old else "no sweep yet")
    print(f"baseline dwell sweep on {len(cfg.training.validation.masses_kg)} validation episode(s) ({why})",
          flush=True)
    t0 = time.perf_counter()
    rows = dwell_sweep(cfg, setup, dwells)
    chosen = choose_dwell(rows)
    v = cfg.training.validation
    rec = {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "key": key,
        "config_name": cfg.name,
        "config_sha256": cfg.digest(),
        "validation": {"cycle": cfg.training.cycle, "masses_kg": list(v.masses_kg), "seed": v.seed,
                       "driver": v.driver, "ecbf": True},
        "continuity_dwell_s": continuity_dwell(cfg.campaign, setup.spec),
        "chosen_dwell_s": chosen,
        "rows": rows,
        "wall_s": time.perf_counter() - t0,
    }
    write_json_atomic(path, rec)
    print(f"baseline dwell: {chosen:g} s chosen (best mean validation reward); wrote {path}")
    return rec
