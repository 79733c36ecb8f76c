"""The registered env: gym.make with its keywords is the task `ecoassist train` builds, every variant
passes gymnasium's checker, a bad keyword is one error naming it, and closing frees the FMU."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ecoassist import TRUCK_FOLLOWING_ID
from ecoassist.envs import truck_following
from ecoassist.envs.truck_following import filter_design
from ecoassist.errors import ConfigError
from ecoassist.pipelines.assembly import make_env, make_filter, plant_setup
from ecoassist.pipelines.config import EcbfSection, ExperimentConfig, load_experiment
from ecoassist.vehicle.spec import VehicleSpec


def _plain(cfg: ExperimentConfig, **training) -> ExperimentConfig:
    """The config with the paper's plain action (the registered env's) and `training` overrides."""
    t = cfg.training
    plain = t.policy.model_copy(update={"mode": "plain"})
    return cfg.model_copy(update={"training": t.model_copy(update={"policy": plain, **training})})


def _rollout(env: gym.Env, seed: int, n: int = 150) -> tuple[np.ndarray, int]:
    """Rows of (observation, reward, applied torque) under an aggressive random driver (mostly full
    throttle, so that the filter has work), and the filter's interventions."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows, interventions = [np.concatenate([obs, [0.0, 0.0]])], 0
    for _ in range(n):
        u = np.array([np.clip(rng.normal(0.8, 0.5), -1, 1)], dtype=np.float32)
        obs, r, term, trunc, info = env.step((u, int(rng.choice(3, p=[0.1, 0.8, 0.1]))))
        rows.append(np.concatenate([obs, [r, info["applied_torque"]]]))
        interventions += info["filter"].get("interventions", 0)
        if term or trunc:
            break
    return np.stack(rows), interventions


@pytest.mark.parametrize(("kwargs", "overrides"), [
    ({"randomization": True}, {}),
    ({"cycle": "nycc", "safety_filter": False, "agent_period": 2, "initial_gap_m": 50.0,
      "reward": {"w_a": 0.5, "w_f": 0.35}}, {"cycle": "nycc", "agent_period": 2, "initial_gap_m": 50.0}),
], ids=["defaults", "keywords"])
def test_the_registered_env_is_the_task_we_train_on(truck_fmu, kwargs, overrides):
    """gym.make's defaults (with the training randomization) are paper.yaml's task in the plain mode;
    each keyword maps onto its config key."""
    cfg = _plain(load_experiment("paper"), **overrides)
    if not kwargs.get("safety_filter", True):
        cfg = cfg.model_copy(update={"ecbf": cfg.ecbf.model_copy(update={"enabled": False}),
                                     "reward": cfg.reward.model_copy(update=kwargs["reward"])})
    setup = plant_setup(cfg)
    with setup.open() as plant:
        trained = make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec, setup.step_s),
                           train=kwargs.get("randomization", False))
        expected, interventions = _rollout(trained, seed=3)
        expected_scenario = trained.scenario
    env = gym.make(TRUCK_FOLLOWING_ID, **kwargs)
    try:
        got, got_interventions = _rollout(env, seed=3)
        assert env.unwrapped.scenario == expected_scenario
    finally:
        env.close()
    assert np.array_equal(got, expected)
    assert got_interventions == interventions
    if env.unwrapped.world.safety_filter is not None:
        assert interventions > 0  # the filter's part of the task is compared too


def test_the_filter_is_the_experiments_default(paper_params):
    spec = VehicleSpec.from_parameters(paper_params)
    assert filter_design(spec, 0.1) == EcbfSection().design(spec, 0.1)


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")  # gym.make's wrappers
@pytest.mark.parametrize("kwargs", [
    {"action": "hybrid"}, {"action": "dict"}, {"action": "box"},
    {"action": "box", "safety_filter": False, "randomization": True},
], ids=["hybrid", "dict", "box", "box-unfiltered-randomized"])
def test_check_env_passes(truck_fmu, kwargs):
    env = gym.make(TRUCK_FOLLOWING_ID, **kwargs)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize(("kwargs", "key", "says"), [
    ({"cycel": "nycc"}, "cycel", "did you mean 'cycle'"),
    ({"action": "discrete"}, "action", "'hybrid', 'dict' or 'box'"),
    ({"params": "no_such_truck"}, "params", "unknown parameter set"),
    ({"cycle": "no_such_cycle"}, "cycle", "no_such_cycle"),
    ({"agent_period": 0}, "agent_period", "greater than or equal to 1"),
    ({"randomization": {"mass_kg": [9000, 5000]}}, "randomization", "mass_kg: lower bound"),
    ({"randomization": {"mas": [5000, 9000]}}, "randomization.mas", "did you mean 'mass_kg'"),
    ({"reward": {"w_a": -1}}, "reward.w_a", "greater than or equal to 0"),
])
def test_a_bad_keyword_is_one_error_naming_it(kwargs, key, says):
    with pytest.raises(ConfigError) as exc:
        gym.make(TRUCK_FOLLOWING_ID, **kwargs)
    message = str(exc.value)
    assert message.startswith(f"{TRUCK_FOLLOWING_ID}: {key}") and says in message and "\n" not in message


@pytest.mark.parametrize("action", ["hybrid", "box"])
def test_closing_the_env_frees_the_fmu(truck_fmu, private_tmp, action):
    env = gym.make(TRUCK_FOLLOWING_ID, action=action)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert list(private_tmp.iterdir()), "the FMU is extracted where the fixture looks"
    env.close()
    env.close()  # gymnasium allows a second close


def test_a_failed_make_leaves_no_fmu_open(truck_fmu, private_tmp, monkeypatch):
    def refuse(*args, **kwargs):
        raise RuntimeError("refused")

    monkeypatch.setattr(truck_following, "EcoAssistEnv", refuse)
    with pytest.raises(RuntimeError, match="refused"):
        gym.make(TRUCK_FOLLOWING_ID)
