"""Warm start of the MPO agent from the model-based baseline (a deviation from the paper, stated in
the config and the report). Plain mode: behaviour cloning of the anti-chatter baseline's torque and
gear choices in the training world; residual mode: none needed (the residual policy starts at the
baseline). Then, in both, the baseline's driving is kept as demonstrations in a replay of their own
(sampled into every batch, agent.config.demo_ratio), and a critic-only phase learns Q of the
starting policy, exploring, before MPO moves the actor.

Why: from a random policy, MPO on this task falls into a local optimum within a CPU budget. The
accel-tracking reward is a narrow ridge in the torque action (an error of 1 m/s² keeps 10 % of w_a),
so early policies track worse than standing still, which the fuel term then rewards (measured: after
40-60 k steps with several settings the policy stands still). Starting from a policy that already
drives, MPO's KL-bounded improvements start where the reward is informative. The agent still learns
only from rewards; the baseline's map knowledge enters through the starting point and the demos.

What is cloned: the baseline's torque (the mean only: the Gaussian's std stays at its exploring
initial value unless `fit_std`; fitting it gave σ ≈ 0.004, a critic that never saw the action vary,
and a collapse after the warm start), and as the gear label the direction to its fuel-optimal
feasible gear (`best_gear`) wherever that shift is allowed. Not its dwell-held gear: the dwell is a
timer the policy cannot see, so cloning the held gear makes shifting look random, and the
deterministic clone never shifted (measured: 0 shifts on FTP-75).

Demonstrations are stored with the actions the baseline executed and log μ = DETERMINISTIC_LOG_MU
(a deterministic behaviour): their Retrace traces are cut (c = 0), so they give one-step targets.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch.nn import functional as F

from ecoassist.agents.mpo.agent import episode_seed
from ecoassist.world.adapter import gear_mask
from ecoassist.world.controllers import BaselineController
from ecoassist.world.env import EcoAssistEnv

DETERMINISTIC_LOG_MU = 1e4  # log-probability of a deterministic behaviour's action: π/μ = 0
CLONE_STREAM, DEMO_STREAM = 1, 2  # scenario streams of the warm start, apart from training's (stream 0)


class Demonstrations(NamedTuple):
    obs: np.ndarray  # [N, O]
    u: np.ndarray  # [N, 1] raw (pre-tanh) executed torque
    option: np.ndarray  # [N] executed gear option
    label: np.ndarray  # [N] cloning label of the gear (plain mode: the step towards the fuel-optimal gear)
    mask: np.ndarray  # [N, 3]
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_obs: np.ndarray
    next_mask: np.ndarray


def _option(delta: int, mask: np.ndarray) -> int:
    """Gear option (0 down, 1 hold, 2 up) of a gear step, hold where the step is not allowed."""
    return 1 + delta if mask[1 + delta] else 1


def baseline_demonstrations(env, baseline: BaselineController | None, n_steps: int, seed: int = 0) -> Demonstrations:
    """The baseline driving the env's randomized world for n_steps agent steps (`env` may be wrapped,
    e.g. by the training log). Plain mode: `baseline` acts once per agent step, so it counts its dwell
    in agent steps; the gear label is the step towards its fuel-optimal gear (module docstring).
    Residual mode (`baseline` None): the action 'no correction, the baseline's gear'."""
    base: EcoAssistEnv = env.unwrapped
    spec = base.vehicle
    rows: list[tuple] = []
    obs, info = env.reset(seed=seed)
    if baseline is not None:
        baseline.reset(base.world.state)
    for _ in range(n_steps):
        s, mask = base.world.state, info["action_mask"]
        if baseline is None:
            u, option = 0.0, 1
            label = option
        else:
            cmd = baseline.act(s)
            wanted = s.gear if s.shift_in_progress else baseline.best_gear(
                s.speed, s.gear, spec.wheel_torque_for(s.a_des, s.speed, s.mass, s.grade))
            u = math.atanh(float(np.clip(cmd.torque_nm / spec.brake_limit_nm(s.mass), -0.995, 0.995)))
            option = _option(int(np.sign(cmd.gear - s.gear)), gear_mask(s, spec))
            label = _option(int(np.sign(wanted - s.gear)), mask)
        next_obs, r, term, trunc, info = env.step((np.array([math.tanh(u)], dtype=np.float32), option))
        rows.append((obs, [u], option, label, mask, r, term, trunc, next_obs, info["action_mask"]))
        obs = next_obs
        if term or trunc:
            obs, info = env.reset()
            if baseline is not None:
                baseline.reset(base.world.state)
    cols = list(zip(*rows, strict=True))
    types = (np.float32, np.float32, np.int64, np.int64, bool, np.float32, bool, bool, np.float32, bool)
    return Demonstrations(*(np.asarray(c, dtype=t) for c, t in zip(cols, types, strict=True)))


def add_demonstrations(agent, demos: Demonstrations) -> None:
    for i in range(len(demos.obs)):
        agent.demos.add(demos.obs[i], demos.u[i], demos.option[i : i + 1], DETERMINISTIC_LOG_MU, float(demos.reward[i]),
                        bool(demos.terminated[i]), bool(demos.truncated[i]), demos.mask[i], demos.next_obs[i],
                        demos.next_mask[i])


def behaviour_clone(agent, demos: Demonstrations, epochs: int = 150, batch: int = 256, lr: float = 1e-3,
                    seed: int = 0, fit_std: bool = False) -> float:
    """Maximum likelihood of the baseline's actions under the actor (Gaussian torque, categorical gear).
    Without `fit_std` the torque's mean is fitted by least squares and the std head is left as it was."""
    from ecoassist.agents.mpo.networks import hard_update

    obs, u, g, mask = (torch.as_tensor(x, device=agent.device) for x in (demos.obs, demos.u, demos.label, demos.mask))
    opt = torch.optim.Adam(agent.actor.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    n = len(obs)
    std_bias = agent.actor.head.bias.detach().clone()
    std_weight = agent.actor.head.weight.detach().clone()
    d = agent.D
    loss = torch.zeros(())
    for _ in range(epochs):
        for idx in torch.randperm(n, generator=gen).split(batch):
            p = agent.actor(obs[idx], mask[idx])
            if fit_std:
                torque = (0.5 * ((u[idx] - p.mean) / p.std) ** 2 + torch.log(p.std)).mean()
            else:
                torque = 0.5 * ((u[idx] - p.mean) ** 2).mean()
            loss = torque + F.cross_entropy(p.logits, g[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if not fit_std:  # the std head keeps its initial, exploring output
                with torch.no_grad():
                    agent.actor.head.weight[d : 2 * d] = std_weight[d : 2 * d]
                    agent.actor.head.bias[d : 2 * d] = std_bias[d : 2 * d]
    hard_update(agent.target_actor, agent.actor)
    return float(loss.detach())


def start_at_baseline(agent, follow_probability: float) -> None:
    """Residual mode: the first policy is the baseline: its mean correction is exactly 0 (the reward's
    tracking term is a sharp peak at zero error: a bias of 0.0025 m/s² costs 0.004 of reward per
    step, measured), and it takes the baseline's own dwell with `follow_probability` where the other
    two options are open."""
    from ecoassist.agents.mpo.networks import hard_update

    p, d, head = follow_probability, agent.D, agent.actor.head
    with torch.no_grad():
        head.weight[:d] = 0.0
        head.bias[:d] = 0.0
        head.bias[2 * d + 1] = math.log(2 * p / (1 - p))
    hard_update(agent.target_actor, agent.actor)


def _set_phase(env, phase: str) -> None:
    """Tell the training log (if `env` is one) which phase its episodes belong to."""
    if hasattr(env, "phase"):
        env.phase = phase


def warm_start(agent, env, spec, dwell_s: float, clone_steps: int, critic_steps: int, seed: int = 0,
               progress: bool = True, clone_epochs: int = 150, fit_std: bool = False,
               keep_demos: bool = True) -> dict:
    base: EcoAssistEnv = env.unwrapped
    residual = base.adapter.mode == "residual"
    record: dict = {"clone_steps": clone_steps, "clone_epochs": 0 if residual else clone_epochs,
                    "critic_steps": critic_steps, "dwell_s": dwell_s, "fit_std": fit_std, "demos": 0}
    if clone_steps:
        baseline = None if residual else BaselineController(
            spec, dwell_s, base.world.plant.info.step_size_s * base.agent_period)
        _set_phase(env, "clone")
        demos = baseline_demonstrations(env, baseline, clone_steps, episode_seed(seed, 0, CLONE_STREAM))
        if not residual:
            record["bc_loss"] = behaviour_clone(agent, demos, epochs=clone_epochs, seed=seed, fit_std=fit_std)
        if keep_demos:
            add_demonstrations(agent, demos)
            record["demos"] = len(demos.obs)
    # critic only: learn Q of the starting policy first. The duals are frozen with the actor: with the
    # actor still, every KL is 0 < ε, so the α's would fall to their floor and the first MPO steps
    # would be unconstrained.
    frozen = list(agent.actor_opt.param_groups) + list(agent.dual_opt.param_groups)
    lrs = [g["lr"] for g in frozen]
    for g in frozen:
        g["lr"] = 0.0
    _set_phase(env, "critic")
    try:
        agent.learn(env, critic_steps, progress=progress)
    finally:
        for g, lr in zip(frozen, lrs, strict=True):
            g["lr"] = lr
        _set_phase(env, "mpo")
    return record
