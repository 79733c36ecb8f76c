"""Behaviour cloning on a toy dataset: the actor's mean and option follow the demonstrations, the std
head keeps exploring unless fitted, the targets follow; demonstrations are stored as a deterministic
behaviour; `start_at_baseline` makes the first policy the reference exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ecoassist.agents.behaviour_cloning import (
    DETERMINISTIC_LOG_MU,
    Demonstrations,
    add_demonstrations,
    behaviour_clone,
    start_at_baseline,
)
from ecoassist.agents.mpo import MPOAgent, MPOConfig
from tests.agents.mpo.toy_envs import ShiftEnv

N = 400


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _agent() -> MPOAgent:
    env = ShiftEnv()
    return MPOAgent(env.observation_space, env.action_space, MPOConfig(hidden_sizes=(32, 32), device="cpu"))


def _demos() -> Demonstrations:
    """u follows the demand (obs[0]); the option is up where the target gear is above the gear, else hold."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (N, 4)).astype(np.float32)
    u = (1.5 * obs[:, :1]).astype(np.float32)
    label = np.where(obs[:, 2] > obs[:, 1], 2, 1).astype(np.int64)
    mask = np.ones((N, 3), bool)
    ends = np.arange(N) % 50 == 49
    return Demonstrations(obs, u, label, label, mask, -np.abs(u[:, 0]), np.zeros(N, bool), ends,
                          np.roll(obs, -1, axis=0), mask)


def test_cloning_fits_the_mean_and_the_option_and_keeps_the_std():
    agent, demos = _agent(), _demos()
    learner = agent.learner
    obs, mask = torch.from_numpy(demos.obs), torch.from_numpy(demos.mask)
    with torch.no_grad():
        p0 = learner.actor(obs, mask)
    loss = behaviour_clone(learner, demos, epochs=30, batch=64)
    with torch.no_grad():
        p = learner.actor(obs, mask)
    u = torch.from_numpy(demos.u)
    assert math.isfinite(loss)
    assert (p.mean - u).abs().mean() < 0.2 * (p0.mean - u).abs().mean()
    assert (p.logits.argmax(-1) == torch.from_numpy(demos.label)).float().mean() > 0.9
    torch.testing.assert_close(p.std, p0.std, atol=0.02, rtol=0.0)  # the std head was not fitted (the torso was)
    for t, s in zip(learner.target_actor.parameters(), learner.actor.parameters(), strict=True):
        assert torch.equal(t, s)
    fitted = _agent().learner
    behaviour_clone(fitted, demos, epochs=30, batch=64, fit_std=True)
    with torch.no_grad():
        assert fitted.actor(obs, mask).std.mean() < 0.5 * p0.std.mean()  # fitted: a near-deterministic copy


def test_demonstrations_are_stored_as_a_deterministic_behaviour():
    agent, demos = _agent(), _demos()
    add_demonstrations(agent.demos, demos)
    d = agent.demos.data
    assert len(agent.demos) == N and bool((d["log_mu"][:N] == DETERMINISTIC_LOG_MU).all())
    np.testing.assert_array_equal(d["disc"][:N, 0], demos.option)
    np.testing.assert_array_equal(d["cont"][:N], demos.u)
    assert len(agent.replay) == 0  # the agent's own replay is apart


def test_start_at_baseline_is_the_reference_exactly():
    agent = _agent()
    start_at_baseline(agent.learner, follow_probability=0.8)
    obs = torch.from_numpy(_demos().obs)
    with torch.no_grad():
        for net in (agent.learner.actor, agent.learner.target_actor):
            p = net(obs, None)
            assert bool((p.mean == 0.0).all())
            torch.testing.assert_close(torch.softmax(p.logits, -1)[:, 1], torch.full((N,), 0.8),
                                       atol=1e-2, rtol=0.0)
