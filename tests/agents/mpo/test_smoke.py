"""CI smoke runs: a few thousand steps on Pendulum-v1 and the hybrid toy env, finite losses, resume."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from tests.agents.mpo.toy_envs import ShiftEnv, oracle_action, rollout_returns

# Small networks keep this fast; the full-size default is exercised in test_default_config_updates.
FAST = {"hidden_sizes": (64, 64), "batch_size": 64, "retrace_steps": 15, "num_samples": 10,
        "learning_starts": 300, "updates_per_step": 0.5, "target_update_period": 50, "device": "cpu"}


def _run(env, steps, tmp_path, **kw):
    agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(**{**FAST, **kw}))
    episodes, stats = [], []

    def on_episode(info):
        episodes.append(info["episode_return"])
        stats.append(info["stats"])

    agent.learn(env, steps, on_episode, progress=False, log_dir=tmp_path / "tb", log_interval=50)
    return agent, episodes, stats


def _finite(stats: dict[str, float]) -> bool:
    return bool(stats) and all(math.isfinite(v) for v in stats.values())


def test_toy_env_passes_gymnasium_checks():
    check_env(ShiftEnv(), skip_render_check=True)
    check_env(ShiftEnv(dict_actions=True), skip_render_check=True)
    env = ShiftEnv()
    _, info = env.reset(seed=0)
    masks = [info["action_mask"]]
    for _ in range(200):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        masks.append(info["action_mask"])
        if term or trunc:
            env.reset()
    assert not np.all(masks)  # sometimes an option is forbidden


def test_pendulum_smoke_and_resume(tmp_path):
    env = gym.make("Pendulum-v1")
    agent, episodes, stats = _run(env, 2000, tmp_path)
    assert agent.env_steps == 2000 and len(episodes) == 10
    assert agent.learner_steps == pytest.approx(0.5 * (2000 - 300), abs=1)
    assert all(_finite(s) for s in stats[2:])
    assert list((tmp_path / "tb").iterdir())  # TensorBoard events written
    path = agent.save(tmp_path / "pendulum.pt")
    learner_steps = agent.learner_steps

    resumed = MPOAgent.load(path)
    more = []
    resumed.learn(env, 400, lambda info: more.append(info), progress=False)
    assert resumed.env_steps == 2400
    # the replay was not saved: it refills for 15 steps (one sequence), then updates continue
    assert resumed.learner_steps >= learner_steps + 0.5 * (400 - 15) - 1
    assert more[0]["episode"] == 11 and _finite(more[-1]["stats"])


@pytest.mark.parametrize("dict_actions", [False, True])
def test_hybrid_toy_smoke_and_resume_with_replay(tmp_path, dict_actions):
    env = ShiftEnv(dict_actions=dict_actions)
    agent, episodes, stats = _run(env, 1500, tmp_path, temperature_solve="exact" if dict_actions else "gradient",
                                  discrete_e_step="sample" if dict_actions else "enumerate")
    assert agent.env_steps == 1500 and len(episodes) > 15
    assert all(_finite(s) for s in stats if s)
    assert {"kl/disc_over_eps", "kl/mean_over_eps", "kl/std_over_eps", "dual/alpha_disc"} <= set(stats[-1])
    path = agent.save(tmp_path / "toy.pt", include_replay=True)
    resumed = MPOAgent.load(path)
    assert len(resumed.replay) == 1500
    steps_before = resumed.learner_steps
    resumed.learn(env, 300, progress=False)
    assert resumed.env_steps == 1800 and resumed.learner_steps == steps_before + 150


def test_toy_learning_signal():
    """Not a solve (that is the benchmark's job), but learning must close a good part of the gap between
    the initial policy and the oracle. γ = 0.5 keeps the critic's job small enough for 3000 steps."""
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space,
                     MPOConfig(**{**FAST, "updates_per_step": 1.0, "gamma": 0.5}))
    before = np.mean(agent.evaluate(env, 10, seed=100))
    agent.learn(env, 3000, progress=False)
    after = np.mean(agent.evaluate(env, 10, seed=100))
    oracle = np.mean(rollout_returns(env, oracle_action, 10, seed=100))
    assert after > before + 0.3 * (oracle - before), (before, after, oracle)


def test_callback_false_stops_training():
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(**FAST))
    agent.learn(env, 10_000, lambda info: info["episode"] < 3, progress=False)
    assert agent.episodes == 3 and agent.env_steps < 10_000


def test_default_config_updates():
    """The full-size default (3x256, batch 256 = 16 sequences x 16 states, 20 samples) on both kinds of env."""
    for env in (gym.make("Pendulum-v1"), ShiftEnv(), gym.make("CartPole-v1")):
        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(learning_starts=40, device="cpu"))
        agent.learn(env, 45, progress=False)
        assert agent.learner_steps == 5
        stats = agent.update(agent.sample_batch())
        assert _finite(stats)
