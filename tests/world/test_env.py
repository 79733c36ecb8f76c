from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import MARKOV_OBS, PAPER_OBS, command_from_action, gear_mask
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.reward import RewardTerms
from ecoassist.world.scenario import Randomization, scenario


@pytest.fixture(scope="module")
def spec(paper_params):
    return VehicleSpec.from_parameters(paper_params)


@pytest.fixture
def env(truck_fmu, spec):
    plant = FmuPlant(truck_fmu)
    e = EcoAssistEnv(plant, spec, scenario(cycle="ftp75"), randomization=Randomization())
    yield e
    plant.close()


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("fmt", ["tuple", "dict"])
def test_action_formats(truck_fmu, spec, fmt):
    with FmuPlant(truck_fmu) as plant:
        e = EcoAssistEnv(plant, spec, scenario(), action_format=fmt)
        check_env(e, skip_render_check=True)
        e.reset(seed=0)
        a = e.action_space.sample()
        e.step(a)


def _rollout(env, seed, n=300):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(n):
        a = (np.array([rng.uniform(-1, 1)], dtype=np.float32), int(rng.integers(3)))
        obs, r, term, trunc, info = env.step(a)
        out.append(np.concatenate([obs, [r, info["applied_torque"]]]))
        if term or trunc:
            break
    return np.concatenate(out)


def test_same_seed_same_episode(env):
    a = _rollout(env, 11)
    b = _rollout(env, 11)
    c = _rollout(env, 12)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[: len(c)], c[: len(a)])


def test_observation_is_the_papers_state_made_markov(env):
    obs, info = env.reset(seed=0)
    assert env.obs_names == PAPER_OBS + MARKOV_OBS and obs.shape == (11,)
    s = env.world.state
    assert obs[0] == pytest.approx(s.speed / 25) and obs[6] == pytest.approx(s.mass / 10000)
    assert obs[8] == (1.0 if s.lead_visible else 0.0)
    assert obs[9] == 0.0 and obs[10] == 0.0  # no shift under way, nothing applied yet
    for _ in range(30):  # full throttle from standstill: the truck shifts up within 3 s
        obs, _, _, _, info = env.step((np.array([0.6], dtype=np.float32), 2 if info["action_mask"][2] else 1))
        s = env.world.state
        assert obs[9] == float(s.shift_in_progress)
        assert obs[10] == pytest.approx(s.last_applied_torque / (s.mass * 5.0 * env.vehicle.wheel_radius_m), rel=1e-5)
    assert s.gear > 1


def test_masks_and_masked_actions(env, spec):
    env.reset(seed=0, options={"scenario": scenario()})
    s = env.world.state
    mask = gear_mask(s, spec)
    assert mask.tolist() == [False, True, False]  # standstill in 1st: no down, up would lug
    cmd, masked = command_from_action(0.5, 2, s, spec)
    assert masked and cmd.gear == 1
    assert cmd.torque_nm == pytest.approx(0.5 * s.mass * 5.0 * spec.wheel_radius_m)
    _, _, _, _, info = env.step((np.array([0.5], dtype=np.float32), 2))
    assert info["gear_masked"] and "action_mask" in info


def test_agent_period_holds_the_action(truck_fmu, spec):
    with FmuPlant(truck_fmu) as plant:
        e = EcoAssistEnv(plant, spec, scenario(), agent_period=5)
        e.reset(seed=0)
        e.step((np.array([0.3], dtype=np.float32), 1))
        assert e.world.state.step == 5
        assert e.world.state.time_s == pytest.approx(0.5)


def test_truncated_at_the_end_of_the_cycle(truck_fmu, spec, tmp_path):
    cyc = tmp_path / "short.csv"
    cyc.write_text("time_s,speed_kmh\n0,0\n1,10\n2,20\n3,20\n")
    with FmuPlant(truck_fmu) as plant:
        e = EcoAssistEnv(plant, spec, scenario(cycle=str(cyc)))
        e.reset(seed=0)
        steps = 0
        while True:
            _, r, term, trunc, info = e.step((np.array([0.2], dtype=np.float32), 1))
            steps += 1
            if term or trunc:
                break
        assert trunc and not term and steps == 30
        assert isinstance(info["reward_terms"], RewardTerms) and r == pytest.approx(info["reward_terms"].total)


def test_terminated_on_collision(truck_fmu, spec):
    with FmuPlant(truck_fmu) as plant:
        e = EcoAssistEnv(plant, spec, scenario(initial_gap_m=3.0))
        e.reset(seed=0)
        for _ in range(200):
            _, _, term, trunc, info = e.step((np.array([1.0], dtype=np.float32), 1))
            if term:
                break
        assert term and info["collision"] and info["gap"] <= 0
