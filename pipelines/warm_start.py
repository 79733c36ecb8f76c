"""Warm start of the MPO agent from the model-based baseline (a deviation from the paper, stated in
the config and the report): behaviour cloning of the anti-chatter baseline's torque and gear choices
in the training world, then critic-only updates on the cloned policy's own experience, then MPO.

Why: from a random policy, MPO on this task falls into a local optimum within a CPU budget. The
accel-tracking reward is a narrow ridge in the torque action (an error of 1 m/s² keeps 10 % of w_a),
so early policies track worse than standing still, which the fuel term then rewards (measured: after
40-60 k steps with several settings the policy stands still). Starting from a policy that already
drives, MPO's KL-bounded improvements start where the reward is informative. The agent still learns
only from rewards; the baseline's map knowledge enters through the starting point alone.

What is cloned: the baseline's torque, and as the gear label the direction to its fuel-optimal
feasible gear (`best_gear`) wherever that shift is allowed. Not its dwell-held gear: the dwell is
a timer the policy cannot see (the observation is the paper's state), so cloning the held gear
makes shifting look random, and the deterministic clone never shifted (measured: 0 shifts on
FTP-75, 10 % shift labels all predicted as "hold"). Shifts stay spaced by the agent period and the
AMT's shift time; the reward's w_g term then trades them against fuel in MPO.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as F

from ecoassist.controllers import BaselineController
from ecoassist.env import EcoAssistEnv, gear_mask, torque_scale


def _option(delta: int, mask: np.ndarray) -> int:
    """Gear option (0 down, 1 hold, 2 up) of a gear step, hold where the step is not allowed."""
    return 1 + delta if mask[1 + delta] else 1


def clone_dataset(env, baseline: BaselineController, n_steps: int, seed: int = 0):
    """(obs, pre-tanh torque, gear label, mask) along the baseline driving the env's randomized
    world (`env` may be wrapped, e.g. by the training log); the baseline acts once per agent step,
    so it must count its dwell in agent steps. The gear label is the step towards the baseline's
    fuel-optimal gear (module docstring)."""
    base: EcoAssistEnv = env.unwrapped
    spec = base.vehicle
    obs_l, u_l, g_l, m_l = [], [], [], []
    obs, info = env.reset(seed=seed)
    baseline.reset(base.world.state)
    for _ in range(n_steps):
        s = base.world.state
        cmd = baseline.act(s)
        mask = gear_mask(s, spec)
        wanted = s.gear if s.shift_in_progress else baseline.best_gear(
            s.speed, s.gear, spec.wheel_torque_for(s.a_des, s.speed, s.mass, s.grade))
        u = float(np.clip(cmd.torque_nm / torque_scale(s, spec), -0.995, 0.995))
        obs_l.append(obs)
        u_l.append(math.atanh(u))
        g_l.append(_option(int(np.sign(wanted - s.gear)), mask))
        m_l.append(mask)
        option = _option(int(np.sign(cmd.gear - s.gear)), mask)
        obs, _, term, trunc, info = env.step((np.array([u], dtype=np.float32), option))
        if term or trunc:
            obs, info = env.reset()
            baseline.reset(base.world.state)
    return (torch.as_tensor(np.array(obs_l), dtype=torch.float32), torch.as_tensor(u_l, dtype=torch.float32)[:, None],
            torch.as_tensor(g_l), torch.as_tensor(np.array(m_l)))


def behaviour_clone(agent, data, epochs: int = 150, batch: int = 256, lr: float = 1e-3, seed: int = 0) -> float:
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


def _set_phase(env, phase: str) -> None:
    """Tell the training log (if `env` is one) which phase its episodes belong to."""
    if hasattr(env, "phase"):
        env.phase = phase


def warm_start(agent, env, spec, dwell_s: float, clone_steps: int, critic_steps: int,
               seed: int = 0, progress: bool = True, clone_epochs: int = 150) -> dict:
    base: EcoAssistEnv = env.unwrapped
    baseline = BaselineController(spec, dwell_s, base.world.plant.info.step_size_s * base.agent_period)
    _set_phase(env, "clone")
    data = clone_dataset(env, baseline, clone_steps, seed)
    bc_loss = behaviour_clone(agent, data, epochs=clone_epochs, seed=seed)
    # critic only: learn Q of the cloned policy first. The duals are frozen with the actor: with the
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
    return {"clone_steps": clone_steps, "clone_epochs": clone_epochs, "critic_steps": critic_steps,
            "bc_loss": bc_loss, "dwell_s": dwell_s}
