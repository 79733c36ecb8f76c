"""`ecoassist train`: MPO on the FMU plant with the paper's randomization (FTP-75, mass 5-10 t,
lead-speed noise, initial gap, grade, conscientious and distracted drivers) and the ECBF filter on.
Every training episode is logged (collisions, MPG, reward, filter interventions) as it ends;
checkpoints are written atomically and `--resume` continues from the last one.

A checkpoint holds, besides the agent (networks, optimizers, duals, counters, RNG states, demonstrations,
and the replay unless `training.checkpoint_replay` is off), the run's own training state: the episodes
logged, what the training world learnt (its power-reserve fit), the validator's best score and history,
the warm-start record and the wall time. `--resume` restores all of it, drops the log rows and the
TensorBoard points written after the checkpoint (those steps are redone), and keeps the kept policy.
Everything a run depends on is checked before anything is written: a config, checkpoint or run that does
not fit is refused and leaves the run directory as it was."""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ecoassist.errors import CheckpointError, ConfigError
from ecoassist.io import remove_stale_temps, write_json_atomic, write_text_atomic
from ecoassist.pipelines.assembly import (
    load_policy,
    make_adapter,
    make_env,
    make_filter,
    plant_fingerprint,
    plant_setup,
    residual_dwell,
    with_tuned_baseline,
)
from ecoassist.pipelines.config import ExperimentConfig, dump_config, load_experiment
from ecoassist.pipelines.provenance import manifest, sha256_file
from ecoassist.world.metrics import mpg

EPISODE_COLUMNS = ("episode", "agent_steps", "plant_steps", "sim_time_s", "return", "reward_mean", "collision",
                   "distance_km", "fuel_g", "mpg", "interventions", "infeasible", "driver", "mass_kg",
                   "initial_gap_m", "wall_s", "phase")


class TrainingLog(gym.Wrapper):
    """Appends one CSV row per finished training episode (whole lines, flushed). `phase` names who
    was driving when the episode ended: "clone" (the baseline, for behaviour cloning), "critic" (the
    cloned policy, critic-only updates) or "mpo". A fresh log starts empty; a resumed one keeps the
    `keep_rows` episodes of its checkpoint and drops the rest (episodes that are run again)."""

    def __init__(self, env, path: Path, keep_rows: int = 0) -> None:
        super().__init__(env)
        self.path = path
        self.phase = "mpo"
        header, rows = logged_rows(path, keep_rows)
        write_text_atomic(path, header + "".join(rows))
        self.episodes = keep_rows
        self.collisions = _collisions(path, header + "".join(rows))
        self._fh = path.open("a", newline="")
        self._csv = csv.writer(self._fh)
        self._world_at_start = self._world_state()
        self._reset_stats()

    def _world_state(self) -> dict:
        import torch

        learnt = self.env.unwrapped.world.learnt_state()
        pr = learnt["power_reserve"]
        return {**learnt, "power_reserve": {"counts": torch.from_numpy(pr["counts"]), "k": [float(k) for k in pr["k"]]}}

    def training_state(self) -> dict:
        """The log and the world as at the start of the current episode (an episode cut by a checkpoint is
        run again from its start on resume)."""
        return {"episodes": self.episodes, "world": self._world_at_start}

    def load_training_state(self, state: dict) -> None:
        self.env.unwrapped.world.load_learnt_state(state["world"])
        self._world_at_start = self._world_state()

    def _reset_stats(self) -> None:
        self._ret, self._steps, self._interv, self._infeas, self._t0 = 0.0, 0, 0, 0, time.perf_counter()

    def reset(self, **kwargs):
        self._reset_stats()
        out = self.env.reset(**kwargs)
        self._world_at_start = self._world_state()
        return out

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self._ret += r
        self._steps += 1
        f = info.get("filter") or {}
        self._interv += f.get("interventions", 0)
        self._infeas += f.get("infeasible", 0)
        if term or trunc:
            self._write(info)
            self._world_at_start = self._world_state()  # a checkpoint before the next reset: nothing is redone
        return obs, r, term, trunc, info

    def _write(self, info) -> None:
        world = self.env.unwrapped.world
        s, sc = world.state, self.env.unwrapped.scenario
        km = s.distance / 1000.0
        self.episodes += 1
        self.collisions += int(s.collided)
        self._csv.writerow((self.episodes, self._steps, s.step, round(s.time_s, 3), self._ret,
                            self._ret / max(self._steps, 1), int(s.collided), km, s.fuel_mass,
                            mpg(s.distance, s.fuel_mass, world.spec.fuel_density_kgpl), self._interv,
                            self._infeas, sc.driver_name, sc.mass_kg, sc.initial_gap_m,
                            time.perf_counter() - self._t0, self.phase))
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()
        super().close()


def logged_rows(path: Path, keep_rows: int) -> tuple[str, list[str]]:
    """The log's header and its first `keep_rows` rows (whole lines); refused if it has fewer."""
    header = ",".join(EPISODE_COLUMNS) + "\r\n"
    if keep_rows == 0:
        return header, []
    if not path.exists():
        raise CheckpointError(f"{path}: training log not found, but the checkpoint counts {keep_rows} episodes "
                              "(restore it, or train afresh without --resume)")
    with path.open(newline="") as fh:  # the rows' own line ends (csv's \r\n) kept as they are
        lines = fh.read().splitlines(keepends=True)
    rows = [ln for ln in lines[1:] if ln.endswith("\n")]
    if len(rows) < keep_rows:
        raise CheckpointError(f"{path}: {len(rows)} episodes logged, but the checkpoint counts {keep_rows}: not this "
                              "run's log (restore it, or train afresh without --resume)")
    return lines[0], rows[:keep_rows]


def _collisions(path: Path, text: str) -> int:
    try:
        return sum(int(float(r["collision"])) for r in csv.DictReader(io.StringIO(text)))
    except (KeyError, ValueError, TypeError):
        raise CheckpointError(f"{path}: not a training log (no readable collision column): restore it, or train "
                              "afresh without --resume") from None


def plain_record(x: Any) -> Any:
    """Numbers as Python floats/ints, so a record goes into a weights_only checkpoint and into JSON."""
    if isinstance(x, dict):
        return {k: plain_record(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain_record(v) for v in x]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, numbers.Integral):
        return int(x)
    return float(x) if isinstance(x, numbers.Real) else x


class Validator:
    """Model selection on the validation episodes (pipelines/validation.py: randomized episodes of the
    training cycle, never an evaluation cycle), filter on: the deterministic policy drives each through
    the experiment's adapter; the policy with the best mean reward so far, without a collision, is saved.
    `before_keep()` runs before a new best is written (the trainer checkpoints there, so the checkpoint
    always knows the policy on disk)."""

    def __init__(self, cfg: ExperimentConfig, setup, plant, policy_path: Path, before_keep: Callable[[], None]) -> None:
        from ecoassist.pipelines.validation import validation_scenarios

        self.cfg, self.setup, self.plant, self.path, self.before_keep = cfg, setup, plant, policy_path, before_keep
        self.filter = make_filter(cfg.ecbf, setup.spec, setup.step_s)
        self.scenarios = validation_scenarios(cfg)
        self.best = -math.inf
        self.history: list[dict] = []

    def state_dict(self) -> dict:
        return {"best": self.best, "history": self.history}

    def load_state_dict(self, state: dict) -> None:
        self.best, self.history = float(state["best"]), list(state["history"])

    @property
    def kept(self) -> dict | None:
        """The record of the policy kept so far (None: none yet)."""
        return next((r for r in reversed(self.history) if r.get("kept")), None)

    def __call__(self, agent) -> None:
        from ecoassist.world.car_following import CarFollowingWorld
        from ecoassist.world.controllers import PolicyController
        from ecoassist.world.episode import run_episode

        if self.history and self.history[-1]["env_steps"] == agent.env_steps:
            return  # validated at this step already (e.g. before a resume)
        # a fresh world per episode, as in the baseline's dwell sweep: the reward's power-reserve
        # requirement is learnt online, so a shared world would carry one episode into the next
        spec = self.setup.spec
        runs = [run_episode(CarFollowingWorld(self.plant, spec, self.cfg.reward, self.filter),
                            PolicyController(agent, make_adapter(self.cfg, spec, sc.radar_range_m)), sc).metrics
                for sc in self.scenarios]
        mean = lambda k: float(sum(m[k] for m in runs) / len(runs))  # noqa: E731
        rec = plain_record({"env_steps": agent.env_steps, "reward_mean": mean("reward_mean"), "mpg": mean("mpg"),
                            "a_rms": mean("a_rms"), "collisions": int(sum(m["collisions"] for m in runs)),
                            "episodes": [{k: m[k] for k in ("reward_mean", "mpg", "a_rms", "collisions")}
                                         for m in runs]})
        self.history.append(rec)
        if rec["reward_mean"] > self.best and not rec["collisions"]:
            self.best = rec["reward_mean"]
            rec["kept"] = True
            self.before_keep()
            self.keep(agent)
        print(f"validation at {agent.env_steps} steps: reward {rec['reward_mean']:.4f}, MPG {rec['mpg']:.2f}, "
              f"a_rms {rec['a_rms']:.3f}{' (best, kept)' if rec.get('kept') else ''}", flush=True)

    def policy_is_kept(self, agent, ckpt: Path) -> bool:
        """After a resume: whether the policy file is the one the checkpoint kept. A run killed between
        the two writes (checkpoint first) has the agent at the kept step, so the caller writes it again
        (False); any other policy is refused."""
        kept = self.kept
        if kept is None:
            return True
        found = self.recorded_validation() if self.path.exists() else None
        if found == kept:
            return True
        if agent.env_steps != kept["env_steps"]:
            raise CheckpointError(f"{self.path}: not the policy kept at step {kept['env_steps']} (validation reward "
                                  f"{kept['reward_mean']:.4f}) that {ckpt} records: restore it, or train afresh "
                                  "without --resume")
        return False

    def recorded_validation(self) -> dict | None:
        """The validation record the kept policy file carries."""
        from ecoassist.agents.mpo.checkpoint import read_checkpoint

        return (read_checkpoint(self.path).get("extra") or {}).get("validation")

    def keep(self, agent) -> None:
        """Write the kept policy (again) from the agent at its step."""
        agent.save(self.path, include_demos=False,
                   extra={"validation": self.kept, "plant": plant_fingerprint(self.setup.spec)})


RESUME_MAY_CHANGE = ("name", "description", "campaign", "training.total_steps", "training.seed",
                     "training.checkpoint_every", "training.checkpoint_replay")


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and key != "agent":
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def resumable_config(cfg: ExperimentConfig, run_dir: Path) -> ExperimentConfig:
    """cfg, if the run in run_dir was made with it (up to RESUME_MAY_CHANGE; a baseline dwell left to the
    tuning is the run's tuned one); else one line saying where they differ."""
    path = run_dir / "config.yaml"
    if not path.exists():
        raise ConfigError(f"{run_dir}: no run to resume (no config.yaml): train without --resume to start one")
    run_cfg = load_experiment(path)
    policy = cfg.training.policy
    if policy.baseline_dwell_s is None:
        cfg = cfg.model_copy(update={"training": cfg.training.model_copy(update={"policy": policy.model_copy(
            update={"baseline_dwell_s": run_cfg.training.policy.baseline_dwell_s})})})
    ours, theirs = _flat(cfg.model_dump(mode="json")), _flat(run_cfg.model_dump(mode="json"))
    diff = [k for k in sorted(set(ours) | set(theirs)) if ours.get(k) != theirs.get(k)
            and not any(k == p or k.startswith(p + ".") for p in RESUME_MAY_CHANGE)]
    if diff:
        k = diff[0]
        more = f" (and {len(diff) - 1} more)" if len(diff) > 1 else ""
        raise ConfigError(f"{path}: the run was trained with another config: {k} is {theirs.get(k)!r} there, "
                          f"{ours.get(k)!r} in the config given{more}: resume with --config {path}, or train into "
                          "a new --out")
    return cfg


def _training_state(ckpt: Path, state: dict) -> dict:
    extra = state.get("extra")
    training = extra.get("training") if isinstance(extra, dict) else None
    keys = ("log", "validator", "warm_start", "wall_time_s", "resumes")
    if not isinstance(training, dict) or any(k not in training for k in keys):
        raise CheckpointError(f"{ckpt}: holds no training state of a run (a bare agent, or written by an older "
                              "version): train afresh without --resume")
    return training


def warm_start_steps(clone_steps: int, critic_steps: int, config_total: int, total: int) -> tuple[int, int]:
    """The warm start's baseline and critic-only steps for a run of `total` agent steps: the config's, or,
    when a run shorter than the config's and than its warm start is asked for (`--steps`), scaled by the
    run's share of the config's, so that a short try is short (the critic-only steps are part of `total`;
    at least one baseline step is kept to start from). A shorter run that holds the whole warm start keeps
    it: so `--steps` can stop a run early that `--resume` continues as if it had not stopped."""
    if total >= config_total or clone_steps + critic_steps <= total:
        return clone_steps, critic_steps
    share = total / config_total
    return max(1, round(clone_steps * share)), round(critic_steps * share)


def train(cfg: ExperimentConfig, run_dir: Path, seed: int | None = None, total_steps: int | None = None,
          resume: bool = False, progress: bool = True) -> dict:
    import torch

    from ecoassist.agents.mpo import MPOAgent, MPOConfig
    from ecoassist.agents.mpo.checkpoint import check_config, read_checkpoint
    from ecoassist.agents.mpo.training import Checkpointing

    # one thread: with the env and other jobs on a 2-core machine, torch's second worker thread
    # spin-waits and updates drop to about 1/s (tests/benchmarks/test_bench_mpo.py)
    torch.set_num_threads(1)
    seed = cfg.training.seed if seed is None else seed
    total = cfg.training.total_steps if total_steps is None else total_steps
    ckpt = run_dir / "checkpoints" / f"seed{seed}.pt"
    policy = run_dir / "policies" / f"seed{seed}.pt"
    log_path = run_dir / "train" / f"seed{seed}" / "episodes.csv"

    # -- checks and set-up: nothing is written until all of it has passed
    if resume:
        cfg = resumable_config(cfg, run_dir)
        if not ckpt.exists() and not any((run_dir / "checkpoints").glob("seed*.pt")):
            raise CheckpointError(f"{run_dir / 'checkpoints'}: no checkpoint to resume from (the run stopped before "
                                  "its first one): train without --resume to start afresh")
    setup = plant_setup(cfg)
    agent_cfg = MPOConfig(**{**cfg.agent, "seed": seed})
    with ExitStack() as stack:
        plant = stack.enter_context(setup.open(instance_name=f"train-seed{seed}"))
        env = make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec, setup.step_s))
        env.reset(seed=0)  # the training cycle, drivers and randomization, checked now
        state = training = None
        if resume and ckpt.exists():
            state = read_checkpoint(ckpt)
            agent = load_policy(ckpt, cfg, setup.spec, state)  # made for this env: spaces, so policy mode
            check_config(ckpt, state, agent_cfg.to_dict())
            training = _training_state(ckpt, state)
        else:
            if resume:
                print(f"no checkpoint for seed {seed} yet ({ckpt}): training it from the start")
            agent = MPOAgent(env.observation_space, env.action_space, agent_cfg)
        validator = None
        if cfg.training.validate_every:
            vplant = stack.enter_context(setup.open(instance_name="validation"))
            validator = Validator(cfg, setup, vplant, policy, lambda: save_checkpoint())
            if training is not None and training["validator"] is not None:
                validator.load_state_dict(training["validator"])
        rewrite_policy = validator is not None and training is not None and not validator.policy_is_kept(agent, ckpt)
        if training is not None:
            logged_rows(log_path, training["log"]["episodes"])  # the log holds the checkpoint's episodes

        # -- the run directory, from here on
        tuned = with_tuned_baseline(cfg, setup, run_dir)  # the dwell sweep, if the run has none yet
        if tuned is not cfg:
            cfg, env = tuned, make_env(tuned, plant, setup.spec, make_filter(tuned.ecbf, setup.spec, setup.step_s))
            if validator is not None:
                validator.cfg = cfg
        config_text = dump_config(cfg)
        if not (run_dir / "config.yaml").exists() or (run_dir / "config.yaml").read_text() != config_text:
            write_text_atomic(run_dir / "config.yaml", config_text)
        for path in (ckpt, policy):
            remove_stale_temps(path)
        env = TrainingLog(env, log_path, training["log"]["episodes"] if training else 0)
        stack.callback(env.close)
        warm = training["warm_start"] if training else None
        resumes = list(training["resumes"]) if training else []
        wall_before = float(training["wall_time_s"]) if training else 0.0
        replay_on = cfg.training.checkpoint_replay
        t0 = time.perf_counter()

        def training_state() -> dict:
            return {"plant": plant_fingerprint(setup.spec), "training": {"log": env.training_state(),
                                 "validator": validator.state_dict() if validator is not None else None,
                                 "warm_start": warm, "wall_time_s": wall_before + time.perf_counter() - t0,
                                 "resumes": resumes}}

        checkpoints = Checkpointing(ckpt, cfg.training.checkpoint_every, replay_on, training_state)

        def save_checkpoint() -> None:
            checkpoints.write(agent)

        if training is not None:
            env.load_training_state(training["log"])
            replay = len(agent.replay) if state.get("replay") is not None else None
            resumes.append({"at_step": agent.env_steps, "replay_steps": replay})
            best = f"validation best {validator.best:.4f}, " if validator is not None and validator.kept else ""
            print(f"resuming seed {seed} from {ckpt} at step {agent.env_steps}, episode {agent.episodes} ({best}"
                  + (f"replay of {replay} steps restored)" if replay is not None else
                     "replay not in the checkpoint (training.checkpoint_replay false): refilled from new steps)"),
                  flush=True)
            if rewrite_policy:
                validator.keep(agent)  # type: ignore[union-attr]
        else:
            ws = cfg.training.warm_start
            if cfg.training.policy.mode == "residual":
                from ecoassist.agents.behaviour_cloning import start_at_baseline

                start_at_baseline(agent.learner, cfg.training.policy.follow_probability)
            if ws.enabled:
                from ecoassist.pipelines.warm_start import warm_start

                clone, critic = warm_start_steps(ws.clone_steps, ws.critic_steps, cfg.training.total_steps, total)
                warm = plain_record(warm_start(agent, env, setup.spec, residual_dwell(cfg, setup.spec), clone,
                                               critic, seed, progress, ws.clone_epochs, ws.fit_std, ws.keep_demos))
                print(f"warm start: {clone} baseline steps ({warm['demos']} kept as demonstrations"
                      + (f", cloned, loss {warm['bc_loss']:.3f}" if "bc_loss" in warm else "")
                      + f"), {critic} critic-only steps"
                      + (f" (the config's {ws.clone_steps} and {ws.critic_steps} scaled to --steps {total})"
                         if (clone, critic) != (ws.clone_steps, ws.critic_steps) else ""), flush=True)
                save_checkpoint()  # a resume never redoes the warm start
            if validator is not None:
                validator(agent)  # the starting point (e.g. the warm-started policy) is a candidate too
        if agent.env_steps < total:
            def every_episode(info: dict) -> None:
                if validator is not None and info["episode"] % cfg.training.validate_every == 0:
                    validator(info["agent"])

            agent.learn(env, total - agent.env_steps, callback=every_episode, progress=progress,
                        log_dir=run_dir / "tb" / f"seed{seed}", checkpoints=checkpoints)
        if validator is not None:
            validator(agent)
        save_checkpoint()  # the finished state: a resume of a finished run has nothing to redo
        if validator is None or validator.kept is None:
            agent.save(policy, include_demos=False, extra={"plant": plant_fingerprint(setup.spec)})
        wall = wall_before + time.perf_counter() - t0
    summary = {
        "seed": seed,
        "total_steps": agent.env_steps,
        "learner_steps": agent.learner_steps,
        "agent_period": cfg.training.agent_period,
        "wall_time_s": wall,
        "warm_start": warm,
        "validation": validator.history if validator is not None else None,
        "episodes": env.episodes,
        "agent_episodes": agent.episodes,
        "collisions": env.collisions,
        "resumed": resumes,
        "policy": str(policy),
        "policy_sha256": sha256_file(policy),
    }
    write_json_atomic(run_dir / "train" / f"seed{seed}" / "summary.json", summary)
    write_json_atomic(run_dir / "manifest.json", manifest(cfg, setup, {"run": run_dir.name}))
    print(json.dumps(summary, indent=2))
    return summary


def _train_in_worker(cfg_json: str, run_dir: str, seed: int, total_steps: int | None, resume: bool) -> dict:
    return train(ExperimentConfig.model_validate_json(cfg_json), Path(run_dir), seed, total_steps, resume,
                 progress=False)


def train_seeds(cfg: ExperimentConfig, run_dir: Path, seeds: list[int], workers: int = 1,
                total_steps: int | None = None, resume: bool = False, engine: str = "local",
                address: str | None = None) -> list[dict]:
    """Train the seeds one after another, or with workers > 1 in that many worker processes (one torch
    thread each; they die with this process), or as Ray tasks (`engine="ray"`, on the cluster at
    `address`). The baseline's dwell sweep, which the seeds share, is then done first, here, so that
    they do not each run it."""
    if engine != "ray" and (workers <= 1 or len(seeds) <= 1):
        return [train(cfg, run_dir, seed=s, total_steps=total_steps, resume=resume) for s in seeds]
    if not resume:
        with_tuned_baseline(cfg, plant_setup(cfg), run_dir)
    if engine == "ray":
        from ecoassist.pipelines.ray_engine import train_on_ray

        return train_on_ray(cfg.model_dump_json(), str(Path(run_dir).absolute()), seeds, max(workers, 1),
                            total_steps, resume, address)
    import os
    import shutil
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from ecoassist.pipelines.workers import CTX, init_worker_process

    tmp_root = tempfile.mkdtemp(prefix="ecoassist-train-")
    try:
        with ProcessPoolExecutor(min(workers, len(seeds)), mp_context=CTX, initializer=init_worker_process,
                                 initargs=(os.getpid(), tmp_root)) as pool:
            futures = [pool.submit(_train_in_worker, cfg.model_dump_json(), str(run_dir), s, total_steps, resume)
                       for s in seeds]
            return [f.result() for f in futures]
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
