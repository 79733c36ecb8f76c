"""Policies for the export tests that need no training: a fresh actor whose weights are set so that
it drives (plain mode: a torque that tracks the driver's demand, upshifts when allowed and
downshifts for a strong demand) plus seeded noise on every weight, so every path of the network is
used. An equivalence test needs a policy that moves the truck, not a good one."""

from __future__ import annotations

import torch

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from ecoassist.world.adapter import PolicyAdapter, action_space

A_DES = 2  # the observation's a_des / 3 (ecoassist/world/adapter.py PAPER_OBS)


def driving_agent(adapter: PolicyAdapter, seed: int = 0, noise: float = 0.05) -> MPOAgent:
    spec = adapter.spec
    agent = MPOAgent(adapter.observation_space, action_space(), MPOConfig(hidden_sizes=(32, 32), seed=seed))
    actor = agent.learner.actor
    first, second = (m for m in actor.torso if isinstance(m, torch.nn.Linear))
    head = actor.head
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in actor.parameters():
            p.copy_(noise * torch.randn(p.shape, generator=g))
        # hidden unit 0 of both layers carries a_des / 3 + 5, in ELU's identity range
        first.weight[0, A_DES] += 1.0
        first.bias[0] += 5.0
        second.weight[0, 0] += 1.0
        if adapter.mode == "plain":
            # u ≈ (a_des + g f) / A: the torque m (a_des + g f) r_w as a fraction of the brake limit m A r_w
            a = spec.brake_max_deceleration_mps2
            head.weight[0, 0] += 3.0 / a
            head.bias[0] += -15.0 / a + spec.gravity_mps2 * spec.rolling_resistance / a
            head.bias[2 + 2] += 1.0  # up, when the mask allows it
            head.bias[2 + 0] -= 3.0  # down only for a strong demand
            head.weight[2 + 0, 0] += 1.0
    return agent
