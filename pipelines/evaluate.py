"""`ecoassist evaluate`: a campaign (cycles x masses x grades x drivers x controllers x seeds) run
episode by episode. Each finished episode appends one JSON line (metrics, or the error it raised)
and writes its trace, so an interrupted campaign resumes where it stopped. Local process pool by
default, one FMU instance per worker."""

from __future__ import annotations

import itertools
import json
import math
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from ecoassist.errors import ConfigError
from pipelines.config import CampaignSection, ExperimentConfig

RL_CONTROLLERS = ("rl_ecbf", "rl")
TUNED = "baseline_tuned_ecbf"  # the dwell chosen on the validation episodes (pipelines/tune_baseline.py)


@dataclass(frozen=True)
class EpisodeSpec:
    cycle: str
    mass_kg: float
    grade_rad: float
    driver: str
    initial_gap_m: float
    controller: str
    seed: int

    @property
    def key(self) -> str:
        return (f"{Path(self.cycle).stem}_m{self.mass_kg:g}_g{self.grade_rad:g}_{self.driver}_gap{self.initial_gap_m:g}"
                f"_{self.controller}_s{self.seed}")


def expand(campaign: CampaignSection) -> list[EpisodeSpec]:
    """All episodes of a campaign; deterministic controllers (the baselines) run once, not per seed."""
    out = []
    for cyc, m, g, d, c in itertools.product(campaign.cycles, campaign.masses_kg, campaign.grades_rad,
                                             campaign.drivers, campaign.controllers):
        seeds = campaign.seeds if c in RL_CONTROLLERS else campaign.seeds[:1]
        out += [EpisodeSpec(cyc, m, g, d.name, d.initial_gap_m, c, s) for s in seeds]
    if not out:
        raise ConfigError("the campaign has no episodes")
    return out


def policy_path(run_dir: Path, seed: int) -> Path:
    return run_dir / "policies" / f"seed{seed}.pt"


def done_keys(jsonl: Path) -> set[str]:
    if not jsonl.exists():
        return set()
    keys = set()
    for line in jsonl.read_text().splitlines():
        try:
            keys.add(json.loads(line)["key"])
        except (json.JSONDecodeError, KeyError):
            continue  # a torn last line from an interrupted run is simply redone
    return keys


# -- worker ---------------------------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(cfg_json: str, run_dir: str, campaign_json: str, tuned_dwell_s: float | None = None) -> None:
    import torch

    from pipelines.setup import make_filter, plant_setup

    torch.set_num_threads(1)
    cfg = ExperimentConfig.model_validate_json(cfg_json)
    setup = plant_setup(cfg)
    plant = setup.open(instance_name=f"eval-{os.getpid()}")
    _WORKER.update(cfg=cfg, setup=setup, plant=plant, run_dir=Path(run_dir), policies={},
                   campaign=CampaignSection.model_validate_json(campaign_json), tuned_dwell_s=tuned_dwell_s,
                   filter=make_filter(cfg.ecbf.model_copy(update={"enabled": True}), setup.spec))


def _baseline_dwell(controller: str) -> float | None:
    """The dwell a baseline controller runs with; None for the RL controllers."""
    from pipelines.tune_baseline import continuity_dwell

    if controller == "baseline":
        return 0.0
    if controller in ("baseline_dwell", "baseline_ecbf"):
        return continuity_dwell(_WORKER["campaign"], _WORKER["setup"].spec)
    if controller == TUNED:
        if _WORKER.get("tuned_dwell_s") is None:
            raise ConfigError(f"{TUNED}: no tuned dwell (run `ecoassist tune-baseline`)")
        return float(_WORKER["tuned_dwell_s"])
    return None


def _controller(ep: EpisodeSpec):
    from ecoassist.controllers import BaselineController, PolicyController
    from pipelines.setup import load_policy, make_adapter

    cfg, spec = _WORKER["cfg"], _WORKER["setup"].spec
    dwell = _baseline_dwell(ep.controller)
    if dwell is not None:
        return BaselineController(spec, dwell, cfg.plant.step_s), ep.controller in ("baseline_ecbf", TUNED)
    path = policy_path(_WORKER["run_dir"], ep.seed)
    if path not in _WORKER["policies"]:
        if not path.exists():
            raise ConfigError(f"{path}: trained policy not found (train with `ecoassist train`)")
        _WORKER["policies"][path] = load_policy(path, cfg, spec)

    ctl = PolicyController(_WORKER["policies"][path], make_adapter(cfg, spec), name=ep.controller)
    return ctl, ep.controller == "rl_ecbf"


def run_one(ep: EpisodeSpec) -> dict:
    from ecoassist.episode import run_episode
    from ecoassist.scenario import scenario
    from ecoassist.world import CarFollowingWorld

    t0 = time.perf_counter()
    rec = {"key": ep.key, **asdict(ep), "status": "ok", "error": None, "metrics": None, "trace": None}
    try:
        cfg = _WORKER["cfg"]
        ctl, filtered = _controller(ep)
        rec["dwell_s"] = _baseline_dwell(ep.controller)
        world = CarFollowingWorld(_WORKER["plant"], _WORKER["setup"].spec, cfg.reward,
                                  _WORKER["filter"] if filtered else None)
        sc = scenario(ep.driver, cycle=ep.cycle, step_s=cfg.plant.step_s, mass_kg=ep.mass_kg, grade_rad=ep.grade_rad,
                      initial_gap_m=ep.initial_gap_m, seed=ep.seed)
        result = run_episode(world, ctl, sc)
        trace_rel = f"traces/{ep.key}.csv"
        result.write_trace(_WORKER["run_dir"] / "eval" / trace_rel)
        rec.update(metrics=result.metrics, trace=trace_rel)
    except Exception as exc:  # recorded, not lost: the campaign goes on
        rec.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=3))
    rec["wall_s"] = time.perf_counter() - t0
    return rec


# -- driver ---------------------------------------------------------------------------------------------


def evaluate(cfg: ExperimentConfig, run_dir: Path, campaign: CampaignSection | None = None,
             workers: int | None = None, progress: bool = True) -> list[dict]:
    campaign = campaign or cfg.campaign
    episodes = expand(campaign)
    setup = None
    if any(e.controller in RL_CONTROLLERS + (TUNED,) for e in episodes):
        from pipelines.setup import plant_setup

        setup = plant_setup(cfg)
    if any(e.controller in RL_CONTROLLERS for e in episodes):
        from pipelines.setup import with_tuned_baseline

        cfg = with_tuned_baseline(cfg, setup, run_dir)  # the policies' adapter, as in training
    out_dir = run_dir / "eval"
    jsonl = out_dir / "episodes.jsonl"
    done = done_keys(jsonl)
    tuned = None
    if any(e.controller == TUNED for e in episodes):
        from pipelines.tune_baseline import tune_baseline

        tuned = tune_baseline(cfg, setup, run_dir)["chosen_dwell_s"]
        # a tuned-baseline episode driven with another dwell (the sweep was redone since) is driven again
        done -= {r["key"] for r in load_records(run_dir) if r.get("controller") == TUNED
                 and r.get("dwell_s") is not None and not math.isclose(r["dwell_s"], tuned)}
    todo = [e for e in episodes if e.key not in done]
    if any(e.controller in RL_CONTROLLERS for e in todo):
        missing = sorted({str(policy_path(run_dir, e.seed)) for e in todo
                          if e.controller in RL_CONTROLLERS and not policy_path(run_dir, e.seed).exists()})
        if missing:
            raise ConfigError(f"missing trained policy: {', '.join(missing)} (train with `ecoassist train`)")
        from pipelines.setup import load_policy

        for seed in sorted({e.seed for e in todo if e.controller in RL_CONTROLLERS}):
            load_policy(policy_path(run_dir, seed), cfg, setup.spec)  # a policy that does not fit: refused now
    n_workers = max(1, min(workers or campaign.workers, len(todo) or 1))
    records = []
    t0 = time.perf_counter()
    bar = tqdm(total=len(episodes), initial=len(episodes) - len(todo), desc="episodes", disable=not progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    with jsonl.open("a") as log:
        if jsonl.stat().st_size and not jsonl.read_bytes().endswith(b"\n"):
            log.write("\n")  # end a line torn by an interruption, so it stays a separate (ignored) line

        def finish(rec: dict) -> None:
            log.write(json.dumps(rec) + "\n")  # one whole line per episode, flushed as it finishes
            log.flush()
            records.append(rec)
            bar.update(1)
            if rec["status"] != "ok":
                tqdm.write(f"episode {rec['key']} failed: {rec['error']}")

        init_args = (cfg.model_dump_json(), str(run_dir), campaign.model_dump_json(), tuned)
        if n_workers == 1:
            _init_worker(*init_args)
            for ep in todo:
                finish(run_one(ep))
        elif todo:
            with ProcessPoolExecutor(n_workers, initializer=_init_worker, initargs=init_args) as pool:
                for fut in as_completed([pool.submit(run_one, ep) for ep in todo]):
                    finish(fut.result())
    bar.close()
    wall = time.perf_counter() - t0
    if todo:
        print(f"{len(todo)} episodes in {wall:.1f} s ({len(todo) / wall * 60:.1f} episodes/min, {n_workers} workers)")
    return records


def load_records(run_dir: Path) -> list[dict]:
    jsonl = run_dir / "eval" / "episodes.jsonl"
    if not jsonl.exists():
        return []
    out = {}
    for line in jsonl.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        out[rec["key"]] = rec
    return list(out.values())
