"""Learner cost of the paper experiment: updates/s of the MPO agent on the truck env's spaces, the
paper config as shipped (pipelines/configs/paper.yaml: 2x64 MLPs, the loss fused by torch.compile)
against the config main had before the training recipe of issue 11 (2x256 MLPs, eager), measured side
by side in one run, interleaved, best of 5; the shipped config without torch.compile is shown too.
Target: >= 4x the updates/s of the old config. Run by `make bench`."""

from __future__ import annotations

import time

import torch

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from ecoassist.pipelines.assembly import make_env, make_filter, plant_setup
from ecoassist.pipelines.config import load_experiment
from tests.benchmarks.conftest import table

# The agent section of pipelines/configs/paper.yaml before issue 11 (commit 0854057)
OLD_PAPER_AGENT = {"hidden_sizes": [256, 256], "batch_size": 128, "num_samples": 10, "gamma": 0.95,
                   "retrace_steps": 8, "actor_lr": 3.0e-5, "critic_lr": 3.0e-4, "epsilon_mean": 0.01}
TARGET_RATIO = 4.0


def _filled(env, agent_cfg: dict) -> MPOAgent:
    agent = MPOAgent(env.observation_space, env.action_space,
                     MPOConfig(**{**agent_cfg, "device": "cpu", "learning_starts": 10**9}))
    agent.learn(env, 1000, progress=False)
    for _ in range(3):
        agent.update(agent.sample_batch())
    return agent


def _time_updates(agent: MPOAgent, n: int = 20) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        agent.update(agent.sample_batch(), stats=False)  # as in training, which logs every 100th update
    return (time.perf_counter() - t0) / n


def test_bench_training_updates_per_second():
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # as `ecoassist train` runs
    try:
        cfg = load_experiment("pipelines/configs/paper.yaml")
        setup = plant_setup(cfg)
        with setup.open() as plant:
            env = make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec, setup.step_s))
            old, new = _filled(env, OLD_PAPER_AGENT), _filled(env, cfg.agent)
            eager = _filled(env, {**cfg.agent, "compile": False})
            t_old = t_new = t_eager = float("inf")
            for _ in range(5):  # interleaved: all see the same machine load
                t_old, t_new = min(t_old, _time_updates(old)), min(t_new, _time_updates(new))
                t_eager = min(t_eager, _time_updates(eager))
            t0 = time.perf_counter()
            new.learn(env, 500, progress=False)  # acting + env only (learning_starts not reached)
            act = (time.perf_counter() - t0) / 500
    finally:
        torch.set_num_threads(before)
    ratio = t_old / t_new
    widths = "x".join(map(str, cfg.agent.get("hidden_sizes", [])))
    table("MPO learner on the truck env (1 torch thread)", [
        ("updates/s, old paper config (2x256, batch 128, 10 samples x 3 gears)", f"{1 / t_old:.1f}"),
        (f"updates/s, paper.yaml now ({widths}, compile {new.config.compile})", f"{1 / t_new:.1f}"),
        (f"updates/s, paper.yaml without torch.compile ({widths})", f"{1 / t_eager:.1f}"),
        ("ratio", f"{ratio:.2f}x  (target >= {TARGET_RATIO:g}x)"),
        ("env + acting per agent step (5 plant steps, ECBF on)", f"{act * 1e3:.2f} ms"),
    ])
    assert ratio >= TARGET_RATIO
