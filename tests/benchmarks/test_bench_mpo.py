"""MPO agent: learner and acting throughput (CPU, and CUDA when present), and learning on Pendulum-v1,
CartPole-v1 and the hybrid-action toy env (tests/agents/mpo/toy_envs.py). Run by `make bench`.

Throughput is measured at the default batch (256 states = 16 sequences x 16 states) with 20 action
samples per state (hybrid 'enumerate': 20 torque samples x 3 gear options = 60 Q evaluations per
state; 'sample': 20 joint samples), best of 5 runs of 20 updates, with 1 and with 2 torch threads.
Learning runs use the training default MPOConfig() (the paper's hyperparameters except the learning
rates, 3e-4 instead of 1e-5) with one torch thread, and evaluate the deterministic policy (mean
torque, most likely gear) over 10 seeded episodes.

Measured on this 2-core Xeon (shared with other jobs), `pytest -q -s tests/benchmarks/test_bench_mpo.py`:
updates/s with 1 thread: Pendulum 42.9, CartPole 98.7, hybrid enumerate 15.5, hybrid sample 40.0;
with 2 threads on a quiet machine: 66.4, 132.3, 22.4, 59.0 (and ~1 when other processes held the cores:
OpenMP threads then spin-wait); acting ~127 us per Pendulum step including the env; 38 env steps/s
while learning at one update per step. Pendulum -114 after 12 000 steps (paper lr 1e-5: -1767 after
6000), CartPole 500 after 20 000, hybrid toy -1.33 after 10 000 (oracle -0.85, random -21.0).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import pytest
import torch

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from tests.agents.mpo.toy_envs import ShiftEnv, oracle_action, rollout_returns
from tests.benchmarks.conftest import best_of, table

# Budgets (env steps) and thresholds
PENDULUM_STEPS, PENDULUM_SOLVED = 12_000, -300.0
PAPER_STEPS = 6_000  # the paper's learning rates, for comparison (the default is near -200 by then)
CARTPOLE_STEPS, CARTPOLE_SOLVED = 20_000, 475.0
TOY_STEPS, TOY_SOLVED = 10_000, -3.0  # oracle ~ -0.8, uniform random ~ -22.5: 90 % of the gap closed
EVAL_EPISODES, EVAL_SEED = 10, 10_000


@pytest.fixture
def threads():
    before = torch.get_num_threads()
    yield torch.set_num_threads
    torch.set_num_threads(before)


def _filled_agent(env: gym.Env, device: str, **kw) -> MPOAgent:
    agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(device=device, learning_starts=10**9, **kw))
    agent.learn(env, 1000, progress=False)  # fills the replay, no updates
    return agent


def _updates_per_s(agent: MPOAgent) -> float:
    batch = agent.sample_batch()
    for _ in range(3):
        agent.update(batch)

    def twenty() -> None:
        for _ in range(20):
            agent.update(batch)
        if agent.device.type == "cuda":
            torch.cuda.synchronize()

    return 20 / best_of(twenty, repeats=3)


def _envs() -> list[tuple[str, gym.Env, dict]]:
    return [("Pendulum-v1 (Box 1)", gym.make("Pendulum-v1"), {}),
            ("CartPole-v1 (Discrete 2)", gym.make("CartPole-v1"), {}),
            ("toy hybrid, enumerate (20x3)", ShiftEnv(), {"discrete_e_step": "enumerate"}),
            ("toy hybrid, sample (20)", ShiftEnv(), {"discrete_e_step": "sample"})]


def _steps_per_s(device: str, learning: bool) -> float:
    env = gym.make("Pendulum-v1")
    agent = MPOAgent(env.observation_space, env.action_space,
                     MPOConfig(device=device, learning_starts=500 if learning else 10**9))
    agent.learn(env, 600, progress=False)  # warm up (and start learning)
    n = 1000 if learning else 5000
    t0 = time.perf_counter()
    agent.learn(env, n, progress=False)
    return n / (time.perf_counter() - t0)


def test_bench_mpo_throughput_cpu(threads):
    rows = []
    for n_threads in (1, 2):
        threads(n_threads)
        for name, env, kw in _envs():
            rate = _updates_per_s(_filled_agent(env, "cpu", **kw))
            rows.append((f"updates/s, {n_threads} thread(s), {name}", f"{rate:.1f}"))
    threads(1)
    acting = _steps_per_s("cpu", learning=False)
    learning = _steps_per_s("cpu", learning=True)
    rows += [("env steps/s acting only (Pendulum, 1 thread)", f"{acting:.0f}  ({1e6 / acting:.0f} us/step incl. env)"),
             ("env steps/s while learning (Pendulum, UTD 1, 1 thread)", f"{learning:.1f}")]
    table("MPO throughput on CPU (batch 256, 20 samples/state; target >= 40 updates/s)", rows)
    # The target, for the Box case on this 2-core CPU: the better of 1 and 2 threads (2 threads win on an
    # idle machine; 1 thread is the robust choice when other processes compete for the cores).
    assert max(float(rows[0][1]), float(rows[4][1])) >= 40.0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_bench_mpo_throughput_cuda():
    rows = [(f"updates/s, CUDA, {name}", f"{_updates_per_s(_filled_agent(env, 'cuda', **kw)):.1f}")
            for name, env, kw in _envs()]
    rows += [("env steps/s acting only (Pendulum, CUDA)", f"{_steps_per_s('cuda', learning=False):.0f}"),
             ("env steps/s while learning (Pendulum, UTD 1, CUDA)", f"{_steps_per_s('cuda', learning=True):.1f}")]
    table("MPO throughput on CUDA (batch 256, 20 samples/state)", rows)


def _train_and_evaluate(env: gym.Env, steps: int, threads, **kw) -> tuple[float, list[float], float, MPOAgent]:
    threads(1)
    agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(device="cpu", **kw))
    t0 = time.perf_counter()
    agent.learn(env, steps, progress=False)
    wall = time.perf_counter() - t0
    returns = agent.evaluate(env, EVAL_EPISODES, seed=EVAL_SEED)
    return float(np.mean(returns)), returns, wall, agent


def _learning_table(title: str, mean: float, note: str, agent: MPOAgent, wall: float,
                    extra: Sequence[tuple[str, str]] = (), digits: int = 1) -> None:
    table(title, [("mean return over 10 episodes", f"{mean:.{digits}f}  ({note})"), *extra,
                  ("learner steps", str(agent.learner_steps)), ("wall time", f"{wall:.0f} s")])


def _min_max(returns: list[float]) -> list[tuple[str, str]]:
    return [("min / max", f"{min(returns):.1f} / {max(returns):.1f}")]


def test_bench_mpo_learns_pendulum(threads):
    mean, returns, wall, agent = _train_and_evaluate(gym.make("Pendulum-v1"), PENDULUM_STEPS, threads)
    _learning_table(f"MPO Pendulum-v1, {PENDULUM_STEPS} env steps, default config", mean,
                    f"solved: >= {PENDULUM_SOLVED}", agent, wall, _min_max(returns))
    assert mean >= PENDULUM_SOLVED


def test_bench_mpo_learns_cartpole(threads):
    mean, returns, wall, agent = _train_and_evaluate(gym.make("CartPole-v1"), CARTPOLE_STEPS, threads)
    _learning_table(f"MPO CartPole-v1, {CARTPOLE_STEPS} env steps, default config", mean,
                    f"solved: >= {CARTPOLE_SOLVED}", agent, wall, _min_max(returns))
    assert mean >= CARTPOLE_SOLVED


def test_bench_mpo_learns_hybrid_toy(threads):
    env = ShiftEnv()
    mean, returns, wall, agent = _train_and_evaluate(env, TOY_STEPS, threads)
    oracle = float(np.mean(rollout_returns(env, oracle_action, EVAL_EPISODES, EVAL_SEED)))
    rng = np.random.default_rng(0)

    def uniform(obs, mask):
        return np.array([rng.uniform(-1, 1)], np.float32), int(rng.choice(np.flatnonzero(mask)))

    rand = float(np.mean(rollout_returns(env, uniform, EVAL_EPISODES, EVAL_SEED)))
    _learning_table(f"MPO hybrid toy (Tuple(Box(1), Discrete(3)) with mask), {TOY_STEPS} env steps, default config",
                    mean, f"solved: >= {TOY_SOLVED}", agent, wall,
                    [("oracle / uniform random", f"{oracle:.2f} / {rand:.2f}")], digits=2)
    assert mean >= TOY_SOLVED


def test_bench_mpo_paper_learning_rates_on_pendulum(threads):
    """Evidence for the training default's learning rates: the paper's 1e-5 on the same task."""
    mean, returns, wall, agent = _train_and_evaluate(gym.make("Pendulum-v1"), PAPER_STEPS, threads,
                                                     actor_lr=1e-5, critic_lr=1e-5)
    _learning_table(f"MPO Pendulum-v1, {PAPER_STEPS} env steps, MPOConfig.paper() learning rates (1e-5)", mean,
                    "the default 3e-4 solves it: see above", agent, wall)
