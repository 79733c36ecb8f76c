"""Warm start of the MPO agent from the model-based baseline (a deviation from the paper, stated in
the config and the report): behaviour cloning of the anti-chatter baseline's torque and gear choices
in the training world, then critic-only updates on the cloned policy's own experience, then MPO.

Why: from a random policy, MPO on this task falls into a local optimum within a CPU budget. The
accel-tracking reward is a narrow ridge in the torque action (an error of 1 m/s² keeps 10 % of w_a),
so early policies track worse than standing still, which the fuel term then rewards (measured: after
40-60 k steps with several settings the policy stands still). Starting from a policy that already
drives, MPO's KL-bounded improvements start where the reward is informative. The agent still learns
only from rewards; the baseline's map knowledge enters through the starting point alone.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as F

from ecoassist.controllers import BaselineController
from ecoassist.env import EcoAssistEnv, gear_mask, torque_scale


def clone_dataset(env, baseline: BaselineController, n_steps: int, seed: int = 0):
    """(obs, pre-tanh torque, gear option, mask) of the baseline driving the env's randomized world
    (`env` may be wrapped, e.g. by the training log)."""
    base: EcoAssistEnv = env.unwrapped
    obs_l, u_l, g_l, m_l = [], [], [], []
    obs, info = env.reset(seed=seed)
    baseline.reset(base.world.state)
    for _ in range(n_steps):
        s = base.world.state
        cmd = baseline.act(s)
        mask = gear_mask(s, base.vehicle)
        delta = int(np.sign(cmd.gear - s.gear))
        option = 1 + delta if mask[1 + delta] else 1
        u = float(np.clip(cmd.torque_nm / torque_scale(s, base.vehicle), -0.995, 0.995))
        obs_l.append(obs)
        u_l.append(math.atanh(u))
        g_l.append(option)
        m_l.append(mask)
        obs, _, term, trunc, info = env.step((np.array([u], dtype=np.float32), option))
        if term or trunc:
            obs, info = env.reset()
            baseline.reset(base.world.state)
    return (torch.as_tensor(np.array(obs_l), dtype=torch.float32), torch.as_tensor(u_l, dtype=torch.float32)[:, None],
            torch.as_tensor(g_l), torch.as_tensor(np.array(m_l)))


def behaviour_clone(agent, data, epochs: int = 30, batch: int = 256, lr: float = 1e-3, seed: int = 0) -> float:
    """Maximum likelihood of the baseline's actions under the actor (Gaussian torque, categorical gear)."""
    from ecoassist.agents.mpo.networks import hard_update

    obs, u, g, mask = (x.to(agent.device) for x in data)
    opt = torch.optim.Adam(agent.actor.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    n = len(obs)
    loss = torch.zeros(())
    for _ in range(epochs):
        for idx in torch.randperm(n, generator=gen).split(batch):
            p = agent.actor(obs[idx], mask[idx])
            nll = (0.5 * ((u[idx] - p.mean) / p.std) ** 2 + torch.log(p.std)).mean()
            loss = nll + F.cross_entropy(p.logits, g[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    hard_update(agent.target_actor, agent.actor)
    return float(loss.detach())


def warm_start(agent, env, spec, dwell_s: float, clone_steps: int, critic_steps: int,
               seed: int = 0, progress: bool = True) -> dict:
    baseline = BaselineController(spec, dwell_s, env.unwrapped.world.plant.info.step_size_s)
    data = clone_dataset(env, baseline, clone_steps, seed)
    bc_loss = behaviour_clone(agent, data, seed=seed)
    # critic only: learn Q of the cloned policy first. The duals are frozen with the actor: with the
    # actor still, every KL is 0 < ε, so the α's would fall to their floor and the first MPO steps
    # would be unconstrained (measured: the policy then stood still within one episode).
    frozen = list(agent.actor_opt.param_groups) + list(agent.dual_opt.param_groups)
    lrs = [g["lr"] for g in frozen]
    for g in frozen:
        g["lr"] = 0.0
    try:
        agent.learn(env, critic_steps, progress=progress)
    finally:
        for g, lr in zip(frozen, lrs, strict=True):
            g["lr"] = lr
    return {"clone_steps": clone_steps, "critic_steps": critic_steps, "bc_loss": bc_loss, "dwell_s": dwell_s}
