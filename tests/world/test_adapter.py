"""The policy adapter: one mapping between policy and world for training, validation and evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import PolicyAdapter
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController, PolicyController
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import scenario

SCENARIO = scenario(cycle="nycc", mass_kg=8000.0, grade_rad=0.01, lead_noise_mps=0.5, seed=3)


@pytest.fixture(scope="module")
def spec(paper_params):
    return VehicleSpec.from_parameters(paper_params)


def _env_episode(env: EcoAssistEnv, policy) -> tuple[float, float, list[float]]:
    """Drive the env to the end with the policy's deterministic actions; (fuel g, distance m, rewards)."""
    obs, info = env.reset(options={"scenario": SCENARIO})
    rewards, done = [], False
    while not done:
        obs, r, term, trunc, info = env.step(policy.act(obs, deterministic=True, action_mask=info["action_mask"]))
        rewards.append(r)
        done = term or trunc
    s = env.world.state
    return s.fuel_mass, s.distance, rewards


@pytest.mark.parametrize("mode", ["plain", "residual"])
def test_same_policy_same_episode_through_env_and_controller(truck_fmu, spec, mode):
    with FmuPlant(truck_fmu) as plant:
        env = EcoAssistEnv(plant, spec, SCENARIO, agent_period=5, mode=mode, baseline_dwell_s=3.0)
        # an untrained policy with a visible, state-dependent action (larger head weights than at init)
        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(hidden_sizes=(16,), seed=1))
        agent.learner.actor.head.weight.data.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(0))
        fuel, dist, rewards = _env_episode(env, agent)
        adapter = PolicyAdapter(spec, agent_period=5, mode=mode, baseline_dwell_s=3.0, plant_step_s=0.1)
        res = run_episode(CarFollowingWorld(plant, spec), PolicyController(agent, adapter), SCENARIO)
    r = res.trace["reward"]
    assert len(rewards) == -(-len(r) // 5) > 20  # ceil: the last agent step may end early (collision, cycle end)
    per_agent_step = [float(np.mean(r[i : i + 5])) for i in range(0, len(r), 5)]
    assert per_agent_step == pytest.approx(rewards, abs=1e-12)
    assert res.metrics["distance_km"] * 1000.0 == pytest.approx(dist, abs=1e-9)
    assert res.metrics["fuel_g"] == pytest.approx(fuel, abs=1e-9)


def test_residual_mode_without_correction_is_the_baseline(truck_fmu, spec):
    class NoCorrection:
        def act(self, obs, deterministic=True, action_mask=None):
            return np.array([0.0], np.float32), 1

    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec)
        adapter = PolicyAdapter(spec, agent_period=5, mode="residual", baseline_dwell_s=3.0, plant_step_s=0.1)
        a = run_episode(world, PolicyController(NoCorrection(), adapter), SCENARIO).trace
        b = run_episode(world, BaselineController(spec, 3.0, 0.1), SCENARIO).trace
    assert a["gear"].max() > 2  # it drives and shifts
    for k in ("torque_proposed", "gear_request", "fuel_mass", "speed"):
        assert np.array_equal(a[k], b[k]), k


def test_residual_options_and_masks(truck_fmu, spec):
    with FmuPlant(truck_fmu) as plant:
        env = EcoAssistEnv(plant, spec, SCENARIO, agent_period=5, mode="residual", residual_scale=0.2,
                           baseline_dwell_s=2.0)
        obs, info = env.reset(options={"scenario": SCENARIO})
        names = ("u_base", "dn_short", "dn_base", "dn_long", "dwell_timer")
        assert obs.shape == (16,) and env.obs_names[-5:] == names
        assert env.adapter.dwell_steps == (10, 20, 40)  # 1 s, its own 2 s, 4 s at 0.1 s plant steps
        s = env.world.state
        # a shorter or longer dwell is an option only where it gives another gear than the baseline's own
        dn = dict(zip(names, obs[11:], strict=True))
        assert info["action_mask"].tolist() == [dn["dn_short"] != dn["dn_base"], True, dn["dn_long"] != dn["dn_base"]]
        _, _, _, _, info = env.step((np.array([1.0], np.float32), 1))
        t_base = obs[11] * s.mass * 5.0 * spec.wheel_radius_m
        expected = min(t_base + 0.2 * s.mass * 5.0 * spec.wheel_radius_m, spec.max_traction_nm(s.speed, s.gear))
        assert info["proposed_torque"] == pytest.approx(expected, rel=1e-5)


def test_a_policy_of_another_mode_is_refused(truck_fmu, spec):
    with FmuPlant(truck_fmu) as plant:
        env = EcoAssistEnv(plant, spec, SCENARIO, mode="plain")
        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig(hidden_sizes=(8,)))
    with pytest.raises(ValueError, match="residual adapter gives 16 values"):
        PolicyController(agent, PolicyAdapter(spec, mode="residual"))
