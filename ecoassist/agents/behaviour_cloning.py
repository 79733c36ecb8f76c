"""Learning from a reference controller's driving, for an MPO agent whose action is one Box part and
one Discrete part (the truck's torque and gear): its steps as a `Demonstrations` record, kept as
demonstrations in the agent's replay of their own (`add_demonstrations`), the actor fitted to them
(`behaviour_clone`), or the actor set to be the reference itself (`start_at_baseline`, for a
residual policy, whose zero action is the reference's). How the demonstrations are gathered and
when each step runs is the caller's (pipelines/warm_start.py).

Demonstrations are stored with the actions the reference executed and log μ = DETERMINISTIC_LOG_MU
(a deterministic behaviour): their Retrace traces are cut (c = 0), so they give one-step targets.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch.nn import functional as F

from ecoassist.agents.mpo.learner import MPOLearner
from ecoassist.agents.mpo.replay import SequenceReplay

DETERMINISTIC_LOG_MU = 1e4  # log-probability of a deterministic behaviour's action: π/μ = 0


class Demonstrations(NamedTuple):
    obs: np.ndarray  # [N, O]
    u: np.ndarray  # [N, 1] raw (pre-tanh) executed continuous action
    option: np.ndarray  # [N] executed option of the discrete part
    label: np.ndarray  # [N] the option to clone (may differ from the executed one)
    mask: np.ndarray  # [N, n] the options allowed
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_obs: np.ndarray
    next_mask: np.ndarray


def add_demonstrations(replay: SequenceReplay, demos: Demonstrations) -> None:
    """Store the demonstrations' executed actions in `replay` (e.g. `agent.demos`), as a deterministic behaviour."""
    for i in range(len(demos.obs)):
        replay.add(demos.obs[i], demos.u[i], demos.option[i : i + 1], DETERMINISTIC_LOG_MU, float(demos.reward[i]),
                   bool(demos.terminated[i]), bool(demos.truncated[i]), demos.mask[i], demos.next_obs[i],
                   demos.next_mask[i])


def behaviour_clone(learner: MPOLearner, demos: Demonstrations, epochs: int = 150, batch: int = 256,
                    lr: float = 1e-3, seed: int = 0, fit_std: bool = False) -> float:
    """Maximum likelihood of the demonstrated actions (`u`, `label`) under the actor (Gaussian
    continuous part, categorical discrete part), then the target actor set to it; the final loss.
    Without `fit_std` the continuous mean is fitted by least squares and the std head is left as it was
    (a fitted std would be the reference's, near 0: a critic that never saw the action vary)."""
    actor = learner.actor
    obs, u, g, mask = (torch.as_tensor(x, device=learner.device) for x in (demos.obs, demos.u, demos.label, demos.mask))
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    n = len(obs)
    std_bias = actor.head.bias.detach().clone()
    std_weight = actor.head.weight.detach().clone()
    d = learner.layout.cont_dim
    loss = torch.zeros(())
    for _ in range(epochs):
        for idx in torch.randperm(n, generator=gen).split(batch):
            p = actor(obs[idx], mask[idx])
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
                    actor.head.weight[d : 2 * d] = std_weight[d : 2 * d]
                    actor.head.bias[d : 2 * d] = std_bias[d : 2 * d]
    learner.sync_targets(critic=False)
    return float(loss.detach())


def start_at_baseline(learner: MPOLearner, follow_probability: float) -> None:
    """Residual mode: the first policy is the baseline: its mean correction is exactly 0 (the reward's
    tracking term is a sharp peak at zero error, so even a small bias costs reward on every step), and
    it takes the discrete part's middle option (the baseline's own dwell) with `follow_probability`
    where the other two options are open."""
    p, d, head = follow_probability, learner.layout.cont_dim, learner.actor.head
    with torch.no_grad():
        head.weight[:d] = 0.0
        head.bias[:d] = 0.0
        head.bias[2 * d + 1] = math.log(2 * p / (1 - p))
    learner.sync_targets(critic=False)
