"""Warm start: the cloned dataset is the baseline's torque and fuel-optimal gear steps in the env's
action space, behaviour cloning makes the actor reproduce them (the mean only: the std keeps
exploring), and the baseline's steps are kept as demonstrations."""

from __future__ import annotations

import csv

import torch

from ecoassist.agents.behaviour_cloning import DETERMINISTIC_LOG_MU, add_demonstrations, behaviour_clone
from ecoassist.agents.mpo import MPOAgent, MPOConfig
from ecoassist.pipelines.train import TrainingLog
from ecoassist.pipelines.warm_start import baseline_demonstrations
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.controllers import BaselineController
from ecoassist.world.cycles import load_cycle
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.scenario import Randomization, scenario


def test_cloning_reproduces_the_baseline(truck_fmu, paper_params):
    torch.manual_seed(0)
    spec = VehicleSpec.from_parameters(paper_params)
    with FmuPlant(truck_fmu) as plant:
        env = EcoAssistEnv(plant, spec, scenario(cycle="nycc"), Randomization(), agent_period=5)
        demos = baseline_demonstrations(env, BaselineController(spec, 2.0, step_s=0.5), 600)
        obs, u, g, mask = (torch.as_tensor(x) for x in (demos.obs, demos.u, demos.label, demos.mask))
        assert obs.shape == (600, 11) and u.shape == (600, 1)
        assert bool(mask[torch.arange(600), g].all())  # every cloned gear option is allowed where it was taken
        assert (g != 1).any() and u.abs().max() < 3.0  # some shifts; atanh of |u| <= 0.995
        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(hidden_sizes=(64, 64), batch_size=32,
                                                                            retrace_steps=5))
        p0 = agent.learner.actor(obs, mask)
        before = (p0.mean - u).abs().mean().item()
        behaviour_clone(agent.learner, demos, batch=64)
        p = agent.learner.actor(obs, mask)
        after = (p.mean - u).abs().mean().item()
        assert after < 0.5 * before
        assert torch.allclose(p.std, p0.std, atol=0.01)  # the std head was not fitted (mean-only clone)
        predicted = p.logits.argmax(-1)
        hold_share = (g == 1).float().mean()
        assert (predicted == g).float().mean() > hold_share + 0.05  # better than "never shift"
        assert (predicted != 1).sum() > 0.5 * (g != 1).sum()  # the deterministic clone shifts too
        assert torch.equal(agent.learner.target_actor.head.weight, agent.learner.actor.head.weight)
        add_demonstrations(agent.demos, demos)  # executed actions, a deterministic behaviour
        assert len(agent.demos) == 600 and bool((agent.demos.data["log_mu"][:600] == DETERMINISTIC_LOG_MU).all())
        executed = agent.demos.data["disc"][:600, 0]
        assert (executed != demos.label).any()  # the dwell holds some gears the label would change


def test_critic_phase_moves_only_the_critic(truck_fmu, paper_params, monkeypatch, tmp_path):
    """The critic-only phase leaves the cloned actor and the duals where they were: with the actor
    still, each KL is 0 < ε, and learning α then would drive it to its floor, so the first MPO steps
    afterwards would be unconstrained."""
    import ecoassist.pipelines.warm_start as ws

    cloned: list[torch.Tensor] = []

    def clone_and_record(learner, data, **kw):
        loss = behaviour_clone(learner, data, **kw)
        cloned.extend(p.detach().clone() for p in learner.actor.parameters())
        return loss

    monkeypatch.setattr(ws, "behaviour_clone", clone_and_record)
    torch.manual_seed(0)
    spec = VehicleSpec.from_parameters(paper_params)
    with FmuPlant(truck_fmu) as plant:
        env = TrainingLog(EcoAssistEnv(plant, spec, scenario(cycle="nycc"), Randomization(), agent_period=5),
                          tmp_path / "episodes.csv")
        agent = MPOAgent(env.observation_space, env.action_space,
                         MPOConfig(hidden_sizes=(32, 32), batch_size=12, retrace_steps=3, learning_starts=50))
        learner = agent.learner
        duals = {k: v.detach().clone() for k, v in learner.duals.items()}
        critic = [p.detach().clone() for p in learner.critic.parameters()]
        one_episode = int(load_cycle("nycc").duration_s / 0.5)  # agent steps of 0.5 s
        ws.warm_start(agent, env, spec, 2.0, clone_steps=one_episode + 10, critic_steps=150, progress=False)
        env.close()
        assert agent.learner_steps > 0
        assert all(torch.equal(duals[k], v) for k, v in learner.duals.items())
        assert any(not torch.equal(a, b) for a, b in zip(critic, learner.critic.parameters(), strict=True))
        assert cloned and all(torch.equal(a, b) for a, b in zip(cloned, learner.actor.parameters(), strict=True))
        assert learner.frozen_parts == ()  # the freeze ended with the phase
        assert all(g["lr"] > 0 for g in learner.actor_opt.param_groups + learner.dual_opt.param_groups)
        phases = [row["phase"] for row in csv.DictReader((tmp_path / "episodes.csv").open())]
        assert phases[0] == "clone" and set(phases) <= {"clone", "critic"}  # the log tells who drove
        assert phases == sorted(phases)  # clone rows, then critic rows
        assert env.phase == "mpo"


def test_a_shorter_run_shortens_the_warm_start_in_proportion():
    from ecoassist.pipelines.train import warm_start_steps

    assert warm_start_steps(10_000, 5_000, 40_000, 40_000) == (10_000, 5_000)
    assert warm_start_steps(10_000, 5_000, 40_000, 80_000) == (10_000, 5_000)  # a longer run keeps the config's
    assert warm_start_steps(10_000, 5_000, 40_000, 4_000) == (1_000, 500)
    assert warm_start_steps(10_000, 5_000, 40_000, 2) == (1, 0)  # at least one baseline step to start from
    assert warm_start_steps(10_000, 5_000, 40_000, 20_000) == (10_000, 5_000)  # it fits: a stop to resume from
