"""The MPO training loop: the agent's policy drives the env, every step goes into the replay, the
learner updates at `updates_per_step` once `learning_starts` steps are in, TensorBoard gets the
statistics and the episodes, checkpoints are written at their cadence. And `evaluate`, the returns of
a policy without learning."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

if TYPE_CHECKING:
    from ecoassist.agents.mpo.agent import MPOAgent
    from ecoassist.agents.mpo.policy import MPOPolicy

Callback = Callable[[dict[str, Any]], bool | None]


def episode_seed(seed: int, episode: int, stream: int = 0) -> int:
    """The env seed of `episode` of a run seeded `seed`: independent streams for different seeds (a
    plain seed + episode would make seed 0's episode 2 seed 2's episode 0) and for other `stream`s."""
    return int(np.random.SeedSequence((seed, stream, episode)).generate_state(1)[0])


@dataclass(frozen=True)
class Checkpointing:
    """Where and how often `learn` writes the agent's checkpoint: every `interval` env steps (0: only at
    the end), after that step's episode end if it has one (so its counters never replay a finished
    episode); with the replay if `replay`; with `extra()` as its `extra` (e.g. the caller's own state)."""

    path: Path
    interval: int = 0
    replay: bool = False
    extra: Callable[[], dict] | None = None

    def write(self, agent: MPOAgent) -> None:
        agent.save(self.path, include_replay=self.replay, extra=self.extra() if self.extra is not None else None)


def learn(agent: MPOAgent, env: gym.Env, total_steps: int, callback: Callback | None = None, *,
          log_dir: str | Path | None = None, progress: bool = True, log_interval: int = 100,
          checkpoints: Checkpointing | None = None) -> MPOAgent:
    """Run `total_steps` more env steps, learning as configured. Step counters continue across calls
    (and across save/load). Every episode is reset with episode_seed(config.seed, episodes): every seed
    has its own scenario stream, a function of the episode counter alone, so a resumed run continues it
    exactly. Each call starts a fresh episode; one left unfinished by the previous call ends there in
    the replay (truncated), so no sequence runs from it into the next.
    callback(info) is called at every episode end with a dict (agent, episode, episode_return,
    episode_length, env_steps, learner_steps, stats); returning False stops training. The learner's
    statistics are logged every `log_interval` updates."""
    from torch.utils.tensorboard import SummaryWriter

    cfg, policy, learner = agent.config, agent.policy, agent.learner
    # purge_step: what a run killed after its last checkpoint logged beyond it is hidden, not doubled
    writer = SummaryWriter(str(log_dir), purge_step=agent.env_steps or None) if log_dir is not None else None
    bar = tqdm(total=total_steps, disable=not progress, desc="MPO", unit="step", dynamic_ncols=True)
    agent.replay.cut()
    obs, info = env.reset(seed=episode_seed(cfg.seed, agent.episodes))
    mask = policy.layout.normalize_mask(info.get("action_mask"))
    ep_return, ep_len, stats = 0.0, 0, {}
    try:
        for _ in range(total_steps):
            u, disc, logp = policy.propose(obs, mask)
            next_obs, reward, terminated, truncated, info = env.step(policy.to_env(u, disc))
            next_mask = policy.layout.normalize_mask(info.get("action_mask"))
            agent.replay.add(np.asarray(obs, np.float32).ravel(), u, disc, logp, float(reward), bool(terminated),
                             bool(truncated), mask, np.asarray(next_obs, np.float32).ravel(), next_mask)
            agent.env_steps += 1
            ep_return += float(reward)
            ep_len += 1
            if agent.env_steps > cfg.learning_starts and (agent.replay.can_sample() or agent.demos.can_sample()):
                agent.update_debt += cfg.updates_per_step
                while agent.update_debt >= 1.0:
                    agent.update_debt -= 1.0
                    logged = (learner.steps + 1) % log_interval == 0 or not stats
                    step_stats = learner.update(agent.sample_batch(), stats=logged)
                    if logged:
                        stats = step_stats
                        if writer is not None:
                            for k, v in stats.items():
                                writer.add_scalar(k, v, agent.env_steps)
            bar.update(1)
            if terminated or truncated:
                agent.episodes += 1
                if writer is not None:
                    writer.add_scalar("episode/return", ep_return, agent.env_steps)
                    writer.add_scalar("episode/length", ep_len, agent.env_steps)
                bar.set_postfix(ep=agent.episodes, ret=f"{ep_return:.1f}", refresh=False)
                keep_going = callback({"agent": agent, "episode": agent.episodes, "episode_return": ep_return,
                                       "episode_length": ep_len, "env_steps": agent.env_steps,
                                       "learner_steps": learner.steps, "stats": stats}) if callback else None
                if keep_going is False:
                    break
                obs, info = env.reset(seed=episode_seed(cfg.seed, agent.episodes))
                mask = policy.layout.normalize_mask(info.get("action_mask"))
                ep_return, ep_len = 0.0, 0
            else:
                obs, mask = next_obs, next_mask
            if checkpoints is not None and checkpoints.interval and agent.env_steps % checkpoints.interval == 0:
                checkpoints.write(agent)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    if checkpoints is not None:
        checkpoints.write(agent)
    return agent


def evaluate(policy: MPOPolicy, env: gym.Env, episodes: int = 10, seed: int | None = None,
             deterministic: bool = True) -> list[float]:
    """Undiscounted return of each of `episodes` episodes (no learning, nothing stored)."""
    returns = []
    for i in range(episodes):
        obs, info = env.reset(seed=None if seed is None else seed + i)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs, deterministic, info.get("action_mask")))
            total += float(r)
            done = term or trunc
        returns.append(total)
    return returns
