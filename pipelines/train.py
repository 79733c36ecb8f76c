"""`ecoassist train`: MPO on the FMU plant with the paper's randomization (FTP-75, mass 5-10 t,
lead-speed noise, initial gap, grade, conscientious and distracted drivers) and the ECBF filter on.
Every training episode is logged (collisions, MPG, reward, filter interventions) as it ends;
checkpoints are written atomically and `--resume` continues from the last one."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import gymnasium as gym

from ecoassist.io import write_json_atomic, write_text_atomic
from ecoassist.metrics import GALLON_L, MILE_M
from pipelines.config import ExperimentConfig, dump_config
from pipelines.setup import (
    make_adapter,
    make_env,
    make_filter,
    manifest,
    plant_setup,
    residual_dwell,
    sha256_file,
    with_tuned_baseline,
)

EPISODE_COLUMNS = ("episode", "agent_steps", "plant_steps", "sim_time_s", "return", "reward_mean", "collision",
                   "distance_km", "fuel_g", "mpg", "interventions", "infeasible", "driver", "mass_kg",
                   "initial_gap_m", "wall_s", "phase")


class TrainingLog(gym.Wrapper):
    """Appends one CSV row per finished training episode (whole lines, flushed). `phase` names who
    was driving when the episode ended: "clone" (the baseline, for behaviour cloning), "critic" (the
    cloned policy, critic-only updates) or "mpo"."""

    def __init__(self, env, path: Path) -> None:
        super().__init__(env)
        self.path = path
        self.phase = "mpo"
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists() or path.stat().st_size == 0
        self._fh = path.open("a", newline="")
        self._csv = csv.writer(self._fh)
        if new:
            self._csv.writerow(EPISODE_COLUMNS)
            self._fh.flush()
        self.episodes = self._count_existing()
        self.collisions = 0
        self._reset_stats()

    def _count_existing(self) -> int:
        with self.path.open() as fh:
            return max(0, sum(1 for _ in fh) - 1)

    def _reset_stats(self) -> None:
        self._ret, self._steps, self._interv, self._infeas, self._t0 = 0.0, 0, 0, 0, time.perf_counter()

    def reset(self, **kwargs):
        self._reset_stats()
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self._ret += r
        self._steps += 1
        f = info.get("filter") or {}
        self._interv += f.get("interventions", 0)
        self._infeas += f.get("infeasible", 0)
        if term or trunc:
            self._write(info)
        return obs, r, term, trunc, info

    def _write(self, info) -> None:
        world = self.env.unwrapped.world
        s, sc = world.state, self.env.unwrapped.scenario
        km = s.distance / 1000.0
        litres = s.fuel_mass / 1000.0 / world.spec.fuel_density_kgpl
        mpg = (s.distance / MILE_M) / (litres / GALLON_L) if litres > 0 else math.nan
        self.episodes += 1
        self.collisions += int(s.collided)
        self._csv.writerow((self.episodes, self._steps, s.step, round(s.time_s, 3), self._ret,
                            self._ret / max(self._steps, 1), int(s.collided), km, s.fuel_mass, mpg, self._interv,
                            self._infeas, sc.driver_name, sc.mass_kg, sc.initial_gap_m,
                            time.perf_counter() - self._t0, self.phase))
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()
        super().close()


class Validator:
    """Model selection on the validation episodes (pipelines/validation.py: randomized episodes of the
    training cycle, never an evaluation cycle), filter on: the deterministic policy drives each through
    the experiment's adapter; the policy with the best mean reward so far, without a collision, is saved."""

    def __init__(self, cfg: ExperimentConfig, setup, policy_path: Path) -> None:
        from pipelines.validation import validation_scenarios

        self.cfg, self.setup, self.path = cfg, setup, policy_path
        self.plant = setup.open(instance_name="validation")
        self.filter = make_filter(cfg.ecbf, setup.spec)
        self.scenarios = validation_scenarios(cfg)
        self.best = -math.inf
        self.history: list[dict] = []

    def __call__(self, agent) -> None:
        from ecoassist.controllers import PolicyController
        from ecoassist.episode import run_episode
        from ecoassist.world import CarFollowingWorld

        # a fresh world per episode, as in the baseline's dwell sweep: the reward's power-reserve
        # requirement is learnt online, so a shared world would carry one episode into the next
        spec = self.setup.spec
        runs = [run_episode(CarFollowingWorld(self.plant, spec, self.cfg.reward, self.filter),
                            PolicyController(agent, make_adapter(self.cfg, spec, sc.radar_range_m)), sc).metrics
                for sc in self.scenarios]
        mean = lambda k: float(sum(m[k] for m in runs) / len(runs))  # noqa: E731
        rec = {"env_steps": agent.env_steps, "reward_mean": mean("reward_mean"), "mpg": mean("mpg"),
               "a_rms": mean("a_rms"), "collisions": int(sum(m["collisions"] for m in runs)),
               "episodes": [{k: m[k] for k in ("reward_mean", "mpg", "a_rms", "collisions")} for m in runs]}
        self.history.append(rec)
        if rec["reward_mean"] > self.best and not rec["collisions"]:
            self.best = rec["reward_mean"]
            agent.save(self.path, include_demos=False)
            rec["kept"] = True
        print(f"validation at {agent.env_steps} steps: reward {rec['reward_mean']:.4f}, MPG {rec['mpg']:.2f}, "
              f"a_rms {rec['a_rms']:.3f}{' (best, kept)' if rec.get('kept') else ''}", flush=True)


def train(cfg: ExperimentConfig, run_dir: Path, seed: int | None = None, total_steps: int | None = None,
          resume: bool = False, progress: bool = True) -> dict:
    import torch

    from ecoassist.agents.mpo import MPOAgent, MPOConfig

    # one thread: with the env and other jobs on a 2-core machine, torch's second worker thread
    # spin-waits and updates drop to about 1/s (tests/benchmarks/test_bench_mpo.py)
    torch.set_num_threads(1)
    seed = cfg.training.seed if seed is None else seed
    total = cfg.training.total_steps if total_steps is None else total_steps
    run_dir.mkdir(parents=True, exist_ok=True)
    setup = plant_setup(cfg)
    cfg = with_tuned_baseline(cfg, setup, run_dir)
    write_text_atomic(run_dir / "config.yaml", dump_config(cfg))
    plant = setup.open(instance_name=f"train-seed{seed}")
    env = TrainingLog(make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec)),
                      run_dir / "train" / f"seed{seed}" / "episodes.csv")
    ckpt = run_dir / "checkpoints" / f"seed{seed}.pt"
    if resume and ckpt.exists():
        agent = MPOAgent.load(ckpt)  # networks, optimizers, duals, counters, RNG states; replay is refilled
        print(f"resuming from {ckpt} at step {agent.env_steps}")
    else:
        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(**{**cfg.agent, "seed": seed}))
    t0 = time.perf_counter()
    ws = cfg.training.warm_start
    warm = None
    fresh = agent.env_steps == 0
    if fresh and cfg.training.policy.mode == "residual":
        from pipelines.warm_start import start_at_baseline

        start_at_baseline(agent, cfg.training.policy.follow_probability)
    if ws.enabled and fresh:
        from pipelines.warm_start import warm_start

        warm = warm_start(agent, env, setup.spec, residual_dwell(cfg, setup.spec), ws.clone_steps, ws.critic_steps,
                          seed, progress, ws.clone_epochs, ws.fit_std, ws.keep_demos)
        print(f"warm start: {ws.clone_steps} baseline steps ({warm['demos']} kept as demonstrations"
              + (f", cloned, loss {warm['bc_loss']:.3f}" if "bc_loss" in warm else "")
              + f"), {ws.critic_steps} critic-only steps", flush=True)
    policy = run_dir / "policies" / f"seed{seed}.pt"
    validator = Validator(cfg, setup, policy) if cfg.training.validate_every else None
    if validator is not None:
        validator(agent)  # the starting point (e.g. the warm-started policy) is a candidate too
    if agent.env_steps < total:
        def every_episode(info: dict) -> None:
            if validator is not None and info["episode"] % cfg.training.validate_every == 0:
                validator(info["agent"])

        agent.learn(env, total - agent.env_steps, callback=every_episode, progress=progress,
                    log_dir=run_dir / "tb" / f"seed{seed}", checkpoint_path=ckpt,
                    checkpoint_interval=cfg.training.checkpoint_every)
    wall = time.perf_counter() - t0
    if validator is not None:
        validator(agent)
    if validator is None or not policy.exists():
        agent.save(policy)
    env.close()
    plant.close()
    summary = {
        "seed": seed,
        "total_steps": agent.env_steps,
        "learner_steps": agent.learner_steps,
        "agent_period": cfg.training.agent_period,
        "wall_time_s": wall,
        "warm_start": warm,
        "validation": validator.history if validator is not None else None,
        "episodes": env.episodes,
        "collisions": env.collisions,
        "policy": str(policy),
        "policy_sha256": sha256_file(policy),
    }
    write_json_atomic(run_dir / "train" / f"seed{seed}" / "summary.json", summary)
    write_json_atomic(run_dir / "manifest.json", manifest(cfg, setup, {"run": run_dir.name}))
    print(json.dumps(summary, indent=2))
    return summary
