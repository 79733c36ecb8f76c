"""`ecoassist evaluate`: a campaign (cycles x masses x grades x drivers x controllers x seeds) run
episode by episode. Each finished episode appends one JSON line (metrics, or the error it raised)
and writes its trace, so an interrupted campaign resumes where it stopped: a rerun drives every
episode that has no record or a failed one (done means status ok), and the log keeps one record per
episode (pipelines/episode_log.py).

Everything is checked before the run directory is written: the campaign (every cycle parses, every
mass, grade, driver and gap makes a scenario, no two episodes share a key), the plant (opened once,
as a worker opens it) and the policies. Episodes run in a local pool of worker processes (also for
one worker), one FMU instance each: a worker that dies (a crash in the FMU) costs only the episode it
was running, recorded as failed; workers die with their parent and leave no temp directory behind."""

from __future__ import annotations

import difflib
import math
import os
import shutil
import signal
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ecoassist.errors import ConfigError
from ecoassist.pipelines import episode_log
from ecoassist.pipelines.campaign import PEERS, RL_CONTROLLERS, EpisodeSpec, check_campaign, expand, scenario_of
from ecoassist.pipelines.config import FMU_CONTROLLER, CampaignSection, ExperimentConfig
from ecoassist.pipelines.workers import CTX, init_worker_process
from ecoassist.world.metrics import noteworthy

TUNED = "baseline_tuned_ecbf"  # the dwell chosen on the validation episodes (pipelines/tune_baseline.py)


def log_path(run_dir: Path) -> Path:
    return Path(run_dir) / "eval" / "episodes.jsonl"


@dataclass(frozen=True)
class CampaignStatus:
    total: int
    ok: int
    failed: int

    @property
    def missing(self) -> int:
        return self.total - self.ok - self.failed

    @property
    def complete(self) -> bool:
        return self.ok == self.total


def campaign_status(run_dir: Path, campaign: CampaignSection) -> CampaignStatus:
    """How many of the campaign's episodes have an ok record, a failed one, or none."""
    records, _ = episode_log.read_log(log_path(run_dir))
    status = [records[e.key].get("status") if e.key in records else None for e in expand(campaign)]
    return CampaignStatus(len(status), status.count("ok"), sum(s not in (None, "ok") for s in status))


def policy_path(run_dir: Path, seed: int, controller: str = "rl_ecbf") -> Path:
    """The policy file a trained controller drives with: the MPO's seed<k>.pt, an SB3 peer's (PEERS) its own."""
    return run_dir / "policies" / f"{PEERS.get(controller, 'seed')}{seed}.pt"


def load_controller_policy(path: Path, controller: str, cfg: ExperimentConfig, spec, allow_other_plant: bool):
    """(policy, its policy mode) of a trained controller's file, refused with one line if it does not fit."""
    from ecoassist.pipelines.assembly import load_policy, load_sb3_policy

    if controller in PEERS:
        return load_sb3_policy(path, cfg, spec, allow_other_plant)
    return load_policy(path, cfg, spec, allow_other_plant=allow_other_plant), cfg.training.policy.mode


# -- worker ---------------------------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(cfg_json: str, run_dir: str, campaign_json: str, tuned_dwell_s: float | None = None) -> None:
    from ecoassist.pipelines.assembly import make_filter, plant_setup

    cfg = ExperimentConfig.model_validate_json(cfg_json)
    setup = plant_setup(cfg)
    plant = setup.open(instance_name=f"eval-{os.getpid()}")
    _WORKER.update(cfg=cfg, setup=setup, plant=plant, run_dir=Path(run_dir), policies={},
                   campaign=CampaignSection.model_validate_json(campaign_json), tuned_dwell_s=tuned_dwell_s,
                   filter=make_filter(cfg.ecbf.model_copy(update={"enabled": True}), setup.spec, setup.step_s))


def _baseline_dwell(controller: str) -> float | None:
    """The dwell a baseline controller runs with; None for the RL controllers."""
    from ecoassist.pipelines.tune_baseline import continuity_dwell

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
    from ecoassist.world.controllers import BaselineController, PolicyController

    cfg, spec = _WORKER["cfg"], _WORKER["setup"].spec
    if ep.controller.startswith(FMU_CONTROLLER):  # filters itself: the world must not filter again
        from ecoassist.deploy.controller import FmuController

        fmus = _WORKER.setdefault("fmus", {})
        if ep.controller not in fmus:
            fmus[ep.controller] = FmuController(ep.controller[len(FMU_CONTROLLER):], name=ep.controller, spec=spec)
        return fmus[ep.controller], False
    dwell = _baseline_dwell(ep.controller)
    if dwell is not None:
        return BaselineController(spec, dwell, cfg.plant.step_s), ep.controller in ("baseline_ecbf", TUNED)
    path = policy_path(_WORKER["run_dir"], ep.seed, ep.controller)
    if path not in _WORKER["policies"]:
        if not path.exists():
            raise ConfigError(f"{path}: trained policy not found (train with `ecoassist train`)")
        import torch

        torch.set_num_threads(1)  # one worker per core
        _WORKER["policies"][path] = load_controller_policy(path, ep.controller, cfg, spec,
                                                           _WORKER["campaign"].allow_other_plant)
    from ecoassist.pipelines.assembly import make_adapter

    policy, mode = _WORKER["policies"][path]
    ctl = PolicyController(policy, make_adapter(cfg, spec, mode=mode), name=ep.controller)
    return ctl, ep.controller == "rl_ecbf" or ep.controller in PEERS



def _drive(ep: EpisodeSpec):
    """The episode driven on this worker's plant, behind the filter where its controller has one."""
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.episode import run_episode

    cfg = _WORKER["cfg"]
    ctl, filtered = _controller(ep)
    own = getattr(ctl, "reported_filter", None)  # an assistant FMU reports its own ECBF's outcome
    world = CarFollowingWorld(_WORKER["plant"], _WORKER["setup"].spec, cfg.reward,
                              own() if own else _WORKER["filter"] if filtered else None)
    return run_episode(world, ctl, scenario_of(ep, cfg.plant.step_s))


def run_one(ep: EpisodeSpec) -> dict:
    """The episode's record; what the episode raises is recorded in it, but a trace that cannot be
    written (a full disk) stops the campaign: that is the run directory's fault, not the episode's."""
    t0 = time.perf_counter()
    rec = {"key": ep.key, **ep.record(), "status": "ok", "error": None, "metrics": None, "trace": None}
    result = None
    try:
        rec["dwell_s"] = _baseline_dwell(ep.controller)
        result = _drive(ep)
    except Exception as exc:  # recorded, not lost: the campaign goes on
        rec.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=3))
    if result is not None:
        rec.update(metrics=result.metrics, events=result.events)
        if _WORKER["campaign"].traces == "all" or noteworthy(result.metrics, _WORKER["cfg"].ecbf.z0_m):
            trace_rel = f"traces/{ep.key}.csv"
            result.write_trace(_WORKER["run_dir"] / "eval" / trace_rel)
            rec["trace"] = trace_rel
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def drive_here(cfg: ExperimentConfig, run_dir: Path, episodes: Sequence[EpisodeSpec]) -> list[dict]:
    """These episodes driven in this process with the run's controllers, outside its campaign: nothing is
    written into the run (no record, no trace). Their records (as the campaign's, with metrics)."""
    from ecoassist.pipelines.assembly import plant_setup, with_tuned_baseline

    run_dir = Path(run_dir)
    setup = plant_setup(cfg)
    if any(e.controller in RL_CONTROLLERS for e in episodes):
        cfg = with_tuned_baseline(cfg, setup, run_dir)  # the policies' adapter, as in training
    tuned = None
    if any(e.controller == TUNED for e in episodes):
        from ecoassist.pipelines.tune_baseline import tune_baseline

        tuned = tune_baseline(cfg, setup, run_dir)["chosen_dwell_s"]
    _init_worker(cfg.model_dump_json(), str(run_dir), cfg.campaign.model_dump_json(), tuned)
    try:
        return [{"key": ep.key, **ep.record(), "status": "ok", "metrics": _drive(ep).metrics} for ep in episodes]
    finally:
        _close_plant()
        _WORKER.clear()


# -- pool -----------------------------------------------------------------------------------------------

def _close_plant() -> None:
    if _WORKER.get("plant") is not None:
        _WORKER["plant"].close()


def _init_pool_worker(parent_pid: int, tmp_root: str, *init_args) -> None:
    init_worker_process(parent_pid, tmp_root, _close_plant)
    _init_worker(*init_args)


def _crash_record(ep: EpisodeSpec, exitcode: int | None, wall_s: float) -> dict:
    try:
        how = f"signal {signal.Signals(-exitcode).name}" if exitcode is not None and exitcode < 0 else \
            f"exit code {exitcode}"
    except ValueError:
        how = f"signal {-exitcode}"
    return {"key": ep.key, **ep.record(), "status": "error", "metrics": None, "trace": None, "wall_s": wall_s,
            "error": f"WorkerDied: the evaluation worker died ({how}) while running this episode (a crash in the "
                     "FMU?); rerun to retry it"}


def _isolated_child(conn, parent_pid: int, tmp_root: str, init_args: tuple, ep: EpisodeSpec) -> None:
    try:
        _init_pool_worker(parent_pid, tmp_root, *init_args)
        conn.send(("record", run_one(ep)))
    except BaseException as exc:
        conn.send(("raise", exc))


def _run_isolated(ep: EpisodeSpec, tmp_root: Path, init_args: tuple) -> dict:
    """One episode in a process of its own: its record, or a failed record if the process dies."""
    recv, send = CTX.Pipe(duplex=False)
    t0 = time.perf_counter()
    proc = CTX.Process(target=_isolated_child, args=(send, os.getpid(), str(tmp_root), init_args, ep), daemon=True)
    proc.start()
    send.close()
    try:
        kind, value = recv.recv()
    except EOFError:
        kind, value = "died", None
    proc.join()
    if kind == "raise":
        raise value
    return value if kind == "record" else _crash_record(ep, proc.exitcode, time.perf_counter() - t0)


def _pool_round(queue: list[EpisodeSpec], n_workers: int, tmp_root: Path, init_args: tuple,
                finish: Callable[[dict], None]) -> list[EpisodeSpec]:
    """Run the queue on a pool until it is empty or the pool breaks (a worker died); returns the
    episodes that were running then. At most n_workers are submitted at a time, so these are exactly
    the ones in the workers' hands."""
    running: dict[Future, EpisodeSpec] = {}
    with ProcessPoolExecutor(n_workers, mp_context=CTX, initializer=_init_pool_worker,
                             initargs=(os.getpid(), str(tmp_root), *init_args)) as pool:
        try:
            while queue or running:
                while queue and len(running) < n_workers:
                    ep = queue.pop(0)
                    running[pool.submit(run_one, ep)] = ep
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: f.exception() is not None):  # results first
                    if isinstance(fut.exception(), BrokenProcessPool):
                        return list(running.values())
                    finish(fut.result())
                    del running[fut]
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return []


def _run_pool(todo: list[EpisodeSpec], n_workers: int, init_args: tuple, finish: Callable[[dict], None]) -> None:
    queue = list(todo)
    tmp_root = Path(tempfile.mkdtemp(prefix="ecoassist-eval-"))
    try:
        while queue:
            for ep in _pool_round(queue, n_workers, tmp_root, init_args, finish):
                # one of these killed its worker: each alone, to record the one that did and finish the others
                finish(_run_isolated(ep, tmp_root, init_args))
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)


# -- driver ---------------------------------------------------------------------------------------------


def evaluate(cfg: ExperimentConfig, run_dir: Path, campaign: CampaignSection | None = None,
             workers: int | None = None, progress: bool = True, only: Sequence[str] | None = None,
             engine: str = "local", address: str | None = None) -> list[dict]:
    """Run the campaign's episodes that are not done yet; returns their records. `only`: just these
    episodes (by key), driven again whether done or not, with their traces (a replay). `engine`:
    "local" (a process pool) or "ray" (pipelines/ray_engine.py, on the cluster at `address`)."""
    from ecoassist.pipelines.assembly import plant_setup, with_tuned_baseline

    campaign = campaign or cfg.campaign
    run_dir = Path(run_dir)
    episodes = check_campaign(campaign)
    if only:
        by_key = {e.key: e for e in episodes}
        unknown = [k for k in only if k not in by_key]
        if unknown:
            close = difflib.get_close_matches(unknown[0], list(by_key), n=1)
            raise ConfigError(f"--only {unknown[0]}: no such episode in the campaign"
                              + (f" (did you mean {close[0]}?)" if close else ""))
        episodes = [by_key[k] for k in dict.fromkeys(only)]
        campaign = campaign.model_copy(update={"traces": "all"})
    setup = plant_setup(cfg)
    with setup.open(instance_name=f"eval-{os.getpid()}") as probe:  # as a worker opens it: a bad FMU or map fails here
        reset_strategy = probe.info.reset_strategy
    jsonl = log_path(run_dir)
    records, torn = episode_log.read_log(jsonl)
    done = {k for k, r in records.items() if r.get("status") == "ok" and not only}
    needed = sorted({(policy_path(run_dir, e.seed, e.controller), e.controller) for e in episodes
                     if e.controller in RL_CONTROLLERS and e.key not in done})
    missing = [str(p) for p, _ in needed if not p.exists()]
    if missing:
        raise ConfigError(f"missing trained policy: {', '.join(missing)} (train with `ecoassist train`"
                          + (", `--agent sb3-sac [--sb3-action residual]` for the SB3 peers)"
                             if any("sb3_sac" in m for m in missing) else ")"))
    for path, controller in needed:
        # a policy that does not fit, or was trained on another plant: refused now
        load_controller_policy(path, controller, cfg, setup.spec, campaign.allow_other_plant)
    # everything is checked: from here on the run directory is written
    from ecoassist.pipelines.provenance import write_foreign_plant_record

    # a foreign FMU's record (its identity, map, spec), so that `report` after a plain evaluate knows the plant;
    # not the manifest or config.yaml, which say a run or training made the run directory
    write_foreign_plant_record(cfg, setup, run_dir, reset_strategy)
    if any(e.controller in RL_CONTROLLERS for e in episodes):
        cfg = with_tuned_baseline(cfg, setup, run_dir)  # the policies' adapter, as in training
    tuned = None
    if any(e.controller == TUNED for e in episodes):
        from ecoassist.pipelines.tune_baseline import tune_baseline

        tuned = tune_baseline(cfg, setup, run_dir)["chosen_dwell_s"]
        # a tuned-baseline episode driven with another dwell (the sweep was redone since) is driven again
        done -= {k for k, r in records.items() if r.get("controller") == TUNED
                 and r.get("dwell_s") is not None and not math.isclose(r["dwell_s"], tuned)}
    todo = [e for e in episodes if e.key not in done]
    redo = {e.key for e in todo}
    # one current record per key: the records about to be redone (and torn lines) go first
    if redo & records.keys() or episode_log.needs_rewrite(jsonl, torn):
        episode_log.rewrite_log(jsonl, [r for k, r in records.items() if k not in redo])
    return _run(cfg, run_dir, campaign, todo, len(episodes), tuned, workers, progress, engine, address)


def _run(cfg: ExperimentConfig, run_dir: Path, campaign: CampaignSection, todo: list[EpisodeSpec], total: int,
         tuned: float | None, workers: int | None, progress: bool, engine: str = "local",
         address: str | None = None) -> list[dict]:
    jsonl = log_path(run_dir)
    jsonl.parent.mkdir(parents=True, exist_ok=True)
    n_workers = max(1, min(workers or campaign.workers, len(todo) or 1))
    records: list[dict] = []
    t0 = time.perf_counter()
    with jsonl.open("a") as log, tqdm(total=total, initial=total - len(todo), desc="episodes",
                                      disable=not progress) as bar:

        def finish(rec: dict) -> None:
            episode_log.append_record(log, rec)
            records.append(rec)
            bar.update(1)
            if rec["status"] != "ok":
                tqdm.write(f"episode {rec['key']} failed: {rec['error']}")

        if todo:  # in worker processes even for one worker: a crash in the FMU then costs one episode, not the run
            init_args = (cfg.model_dump_json(), str(run_dir), campaign.model_dump_json(), tuned)
            if engine == "ray":
                from ecoassist.pipelines.ray_engine import run_on_ray

                run_on_ray(todo, n_workers, init_args, finish, address)
            else:
                _run_pool(todo, n_workers, init_args, finish)
    wall = time.perf_counter() - t0
    if todo:
        print(f"{len(todo)} episodes in {wall:.1f} s ({len(todo) / wall * 60:.1f} episodes/min, {n_workers} workers, "
              f"{engine})")
    return records


def load_records(run_dir: Path) -> list[dict]:
    """The current record of every episode key of the run's log."""
    return list(episode_log.read_log(log_path(run_dir))[0].values())
