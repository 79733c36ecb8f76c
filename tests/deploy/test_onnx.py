"""The actor as ONNX: onnxruntime gives the deterministic `act`'s action, on random observations and on
a real episode's, and a file that is not a policy is refused naming it.

Tolerance on the torque action: 1e-5 absolute (u in [-1, 1]). The graph computes in float32, as the
torch actor does, but onnxruntime's Gemm may sum the 64-wide products in another order than torch's
addmm, and `act` takes tanh in float64 of the float32 mean. Over the five shipped seeds and 3600 random
observations each the largest difference measured was 1.3e-6 (a few float32 ulps of the mean, which
tanh passes on near 0), so 1e-5 leaves a margin and still fails on any real divergence (a wrong
squash or a missing bias is > 1e-3). The gear choice is compared exactly: the argmax of the masked
ONNX logits must be the option `act` chose.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from ecoassist.deploy.onnx import GEAR_LOGITS, INPUT, TORQUE, actor_metadata, export_actor_onnx
from ecoassist.errors import CheckpointError
from ecoassist.world.adapter import observation_names

ort = pytest.importorskip("onnxruntime", reason="onnxruntime (the dev extra) is not installed")

SHIPPED = Path(__file__).resolve().parents[2] / "pipelines" / "policies" / "paper"
POLICY = SHIPPED / "seed0.pt"
TORQUE_ATOL = 1e-5


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    return export_actor_onnx(POLICY, tmp_path_factory.mktemp("onnx") / "actor.onnx")


@pytest.fixture(scope="module")
def session(exported):
    return ort.InferenceSession(str(exported), providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def agent():
    """The torch reference: the policy file as an agent (uncompiled; compile only changes updates)."""
    from ecoassist.agents.mpo import MPOAgent
    from ecoassist.agents.mpo.checkpoint import read_checkpoint

    state = read_checkpoint(POLICY)
    return MPOAgent.from_checkpoint({**state, "config": {**state["config"], "compile": False}}, POLICY, "cpu")


def _onnx_actions(session, obs: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    torque, logits = session.run([TORQUE, GEAR_LOGITS], {INPUT: obs.astype(np.float32)})
    return torque[:, 0], np.argmax(np.where(masks, logits, -np.inf), axis=1)


def _torch_actions(agent, obs: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    acts = [agent.act(o, deterministic=True, action_mask=m) for o, m in zip(obs, masks, strict=True)]
    return np.array([float(a[0][0]) for a in acts]), np.array([int(a[1]) for a in acts])


def test_the_graph_documents_itself(exported, session):
    meta = actor_metadata(exported)
    assert meta["ecoassist.mode"] == "residual"  # the shipped policies are residual
    assert json.loads(meta["ecoassist.observation_names"]) == list(observation_names("residual"))
    assert meta["ecoassist.policy_sha256"] == hashlib.sha256(POLICY.read_bytes()).hexdigest()
    (inp,) = session.get_inputs()
    assert inp.name == INPUT and inp.type == "tensor(float)" and inp.shape == ["batch", 16]
    assert [(o.name, o.shape) for o in session.get_outputs()] == [(TORQUE, ["batch", 1]), (GEAR_LOGITS, ["batch", 3])]


def test_onnx_matches_torch_on_random_observations(session, agent):
    rng = np.random.default_rng(17)
    n = 1500
    # the adapter's observations are O(1); some far out (up to its bound of 10) to reach the tanh's tails
    obs = np.concatenate([rng.normal(0.0, 1.0, (n, 16)), rng.uniform(-10.0, 10.0, (n // 5, 16))]).astype(np.float32)
    masks = rng.random((len(obs), 3)) < 0.7
    masks[~masks.any(axis=1), 1] = True  # the adapter never forbids every option
    torque, gear = _onnx_actions(session, obs, masks)
    ref_torque, ref_gear = _torch_actions(agent, obs, masks)
    np.testing.assert_allclose(torque, ref_torque, rtol=0, atol=TORQUE_ATOL)
    np.testing.assert_array_equal(gear, ref_gear)
    assert (np.abs(ref_torque) > 0.99).any() and np.ptp(ref_torque) > 1.0  # not a constant: tails and middle
    assert len(set(ref_gear.tolist())) == 3
    # one batch of many equals rows one by one: the batch dimension is truly free
    single = np.concatenate([session.run([TORQUE], {INPUT: o[None]})[0][:, 0] for o in obs[:50]])
    np.testing.assert_array_equal(single, torque[:50])


def test_onnx_matches_torch_on_a_real_episode(session, agent):
    from ecoassist.pipelines.assembly import make_env, make_filter, plant_setup
    from ecoassist.pipelines.config import load_experiment

    cfg = load_experiment(SHIPPED / "config.yaml")
    setup = plant_setup(cfg)
    plant = setup.open()
    env = make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec, setup.step_s), train=False)
    try:
        obs, info = env.reset(seed=0)
        seen, masks = [], []
        for _ in range(400):  # 200 s of the training cycle at the agent's 0.5 s
            mask = np.asarray(info["action_mask"], dtype=bool)
            seen.append(obs), masks.append(mask)
            obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=True, action_mask=mask))
            if terminated or truncated:
                break
    finally:
        env.close()
        plant.close()
    obs, masks = np.asarray(seen, np.float32), np.asarray(masks)
    assert len(obs) == 400 and (~masks).any()  # the episode ran, and some options were masked
    torque, gear = _onnx_actions(session, obs, masks)
    ref_torque, ref_gear = _torch_actions(agent, obs, masks)
    np.testing.assert_allclose(torque, ref_torque, rtol=0, atol=TORQUE_ATOL)
    np.testing.assert_array_equal(gear, ref_gear)


@pytest.mark.parametrize("content", [b"", b"not a policy at all", b"PK\x03\x04 a truncated zip"])
def test_a_file_that_is_not_a_policy_is_one_error_naming_it(tmp_path, content):
    bad = tmp_path / "seed9.pt"
    bad.write_bytes(content)
    with pytest.raises(CheckpointError, match=str(bad)):
        export_actor_onnx(bad, tmp_path / "out.onnx")
    assert not (tmp_path / "out.onnx").exists()


def test_a_checkpoint_of_another_task_is_refused_naming_it(tmp_path):
    from gymnasium import spaces

    from ecoassist.agents.mpo import MPOAgent, MPOConfig

    other = MPOAgent(spaces.Box(-1, 1, (4,), np.float32), spaces.Discrete(2), MPOConfig(hidden_sizes=(8,)))
    path = tmp_path / "other.pt"
    other.save(path)
    with pytest.raises(CheckpointError, match=str(path)):
        export_actor_onnx(path, tmp_path / "out.onnx")


def test_a_plain_mode_policy_exports_as_plain(tmp_path):
    """The mode and the observation names follow the policy's observation (11 inputs: the plain mode)."""
    from gymnasium import spaces

    from ecoassist.agents.mpo import MPOAgent, MPOConfig
    from ecoassist.world.adapter import OBS_BOUND, action_space

    n = len(observation_names("plain"))
    agent = MPOAgent(spaces.Box(-OBS_BOUND, OBS_BOUND, (n,), np.float32), action_space(),
                     MPOConfig(hidden_sizes=(16, 16), compile=False, seed=3))  # fmt: skip
    policy = tmp_path / "plain.pt"
    agent.save(policy)
    out = export_actor_onnx(policy, tmp_path / "plain.onnx")
    meta = actor_metadata(out)
    assert meta["ecoassist.mode"] == "plain"
    assert json.loads(meta["ecoassist.observation_names"]) == list(observation_names("plain"))
    obs = np.random.default_rng(0).normal(0.0, 3.0, (200, n)).astype(np.float32)
    masks = np.ones((200, 3), bool)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    torque, gear = _onnx_actions(session, obs, masks)
    ref_torque, ref_gear = _torch_actions(agent, obs, masks)
    np.testing.assert_allclose(torque, ref_torque, rtol=0, atol=TORQUE_ATOL)
    np.testing.assert_array_equal(gear, ref_gear)
