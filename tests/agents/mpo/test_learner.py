"""MPOLearner.frozen: the documented way to hold parts of the learner (e.g. the policy and the duals
while the critic learns Q of a fixed policy)."""

from __future__ import annotations

import pytest
import torch

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from tests.agents.mpo.toy_envs import ShiftEnv

SMALL = {"hidden_sizes": (32, 32), "batch_size": 32, "retrace_steps": 7, "num_samples": 8,
         "learning_starts": 10**9, "device": "cpu"}


def _filled_agent() -> MPOAgent:
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(**SMALL))
    agent.learn(env, 120, progress=False)  # fills the replay, no updates
    return agent


def _snapshot(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _unchanged(before: list[torch.Tensor], module: torch.nn.Module) -> bool:
    return all(torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


def test_frozen_parts_stay_while_the_others_learn():
    agent = _filled_agent()
    learner = agent.learner
    actor, critic, duals = _snapshot(learner.actor), _snapshot(learner.critic), _snapshot(learner.duals)
    with learner.frozen("policy", "duals"):
        assert learner.frozen_parts == ("policy", "duals")
        for _ in range(5):
            learner.update(agent.sample_batch())
    assert _unchanged(actor, learner.actor) and _unchanged(duals, learner.duals)
    assert not _unchanged(critic, learner.critic)
    assert learner.frozen_parts == ()
    assert [g["lr"] for o in (learner.actor_opt, learner.critic_opt, learner.dual_opt) for g in o.param_groups] \
        == [agent.config.actor_lr, agent.config.critic_lr, agent.config.dual_lr]
    critic = _snapshot(learner.critic)
    with learner.frozen("critic"):
        learner.update(agent.sample_batch())
    assert _unchanged(critic, learner.critic) and not _unchanged(actor, learner.actor)


def test_freezing_is_zeroing_the_learning_rates():
    """The same updates, bit for bit, as a learner whose learning rates were set to 0 by hand (how the
    warm start froze the actor before): the Adam moments of a frozen part follow its gradients."""
    frozen, by_hand = _filled_agent(), _filled_agent()
    groups = by_hand.learner.actor_opt.param_groups + by_hand.learner.dual_opt.param_groups
    lrs = [g["lr"] for g in groups]
    for g in groups:
        g["lr"] = 0.0
    with frozen.learner.frozen("policy", "duals"):
        for _ in range(4):
            frozen.update(frozen.sample_batch(), stats=False)
            by_hand.update(by_hand.sample_batch(), stats=False)
    for g, lr in zip(groups, lrs, strict=True):
        g["lr"] = lr
    for _ in range(3):
        assert frozen.update(frozen.sample_batch()) == by_hand.update(by_hand.sample_batch())
    a, b = frozen.learner.state_dict(), by_hand.learner.state_dict()
    for name, sd in a["networks"].items():
        assert all(torch.equal(v, b["networks"][name][k]) for k, v in sd.items()), name
    for name, sd in a["optimizers"].items():
        for i, s in sd["state"].items():
            assert all(torch.equal(v, b["optimizers"][name]["state"][i][k]) for k, v in s.items()), name


def test_freeze_ends_with_its_block_and_knows_its_parts():
    learner = _filled_agent().learner
    with pytest.raises(RuntimeError, match="boom"), learner.frozen("policy"):
        raise RuntimeError("boom")
    assert learner.actor_opt.param_groups[0]["lr"] > 0 and learner.frozen_parts == ()
    with pytest.raises(ValueError, match="cannot freeze 'actor': the parts are policy, critic, duals"):
        with learner.frozen("actor"):  # type: ignore[arg-type]
            pass
