"""`train --agent sb3-sac`: a tiny run end to end writes a weights-only actor that the campaign drives as
sb3_ecbf; the rebuilt actor computes SB3's deterministic predict; a pickle or SB3's own zip is refused."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from ecoassist.agents.sb3_actor import SAC_ACTOR_FORMAT, SacActor, read_sac_actor
from ecoassist.errors import CheckpointError
from ecoassist.pipelines.cli import main
from tests.pipelines.tiny_training import tiny_config


def test_tiny_run_ships_a_weights_only_actor_that_the_campaign_drives(tmp_path, truck_fmu):
    from ecoassist.pipelines.assembly import load_sb3_policy, plant_fingerprint, plant_setup
    from ecoassist.pipelines.config import load_experiment
    from ecoassist.pipelines.evaluate import evaluate

    cfg_path = tiny_config(tmp_path, mode="residual")  # the config's mode; the peer's default is plain
    run = tmp_path / "run"
    assert main(["train", "--agent", "sb3-sac", "--config", str(cfg_path), "--out", str(run), "--steps", "200"]) == 0
    summary = json.loads((run / "train" / "sb3_sac_seed0" / "summary.json").read_text())
    assert (summary["total_steps"], summary["learner_steps"], summary["action"]) == (200, 100, "plain")
    with (run / "train" / "sb3_sac_seed0" / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == summary["episodes"] == 5 and {r["phase"] for r in rows} == {"sb3-sac"}
    # the untrained start and every episode's end (the final one is that of the last episode)
    assert [v["env_steps"] for v in summary["validation"]] == [0, 40, 80, 120, 160, 200]

    cfg = load_experiment(cfg_path)
    spec = plant_setup(cfg).spec
    actor, extra = read_sac_actor(run / "policies" / "sb3_sac_seed0.pt")
    assert extra["plant"] == plant_fingerprint(spec) and extra["validation"]["kept"]
    assert actor.observation_space.shape == (11,)  # the plain adapter's observation
    _, mode = load_sb3_policy(run / "policies" / "sb3_sac_seed0.pt", cfg, spec)
    assert mode == "plain"

    # resumed from its checkpoint (learner, replay, RNGs, log, validator): it continues the count
    assert main(["train", "--agent", "sb3-sac", "--config", str(cfg_path), "--out", str(run), "--steps", "240",
                 "--resume"]) == 0
    resumed = json.loads((run / "train" / "sb3_sac_seed0" / "summary.json").read_text())
    assert (resumed["total_steps"], resumed["episodes"]) == (240, 6) and resumed["resumed"] == [{"at_step": 200}]

    campaign = cfg.campaign.model_copy(update={"controllers": ["sb3_ecbf"]})
    recs = evaluate(cfg, run, campaign, workers=1, progress=False)
    assert [(r["controller"], r["status"]) for r in recs] == [("sb3_ecbf", "ok")], recs
    assert recs[0]["metrics"]["collisions"] == 0 and recs[0]["seed"] == 0


class _Boxes(gym.Env):
    """Spaces only, with an action box other than [-1, 1] so that the rescaling is exercised."""

    observation_space = spaces.Box(-10.0, 10.0, shape=(11,), dtype=np.float32)
    action_space = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([3.0, 1.0], np.float32))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        obs = self.observation_space.sample()
        return obs, float(-np.sum(np.square(action))), False, False, {}


@pytest.fixture(scope="module")
def sac_model():
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    model = SAC("MlpPolicy", _Boxes(), learning_starts=0, batch_size=16, seed=3, device="cpu",
                policy_kwargs={"net_arch": [32, 16]})
    model.learn(60)  # weights moved from their initial values
    return model


def test_rebuilt_actor_computes_sb3_deterministic_predict(sac_model, tmp_path):
    path = SacActor.from_sb3(sac_model).save(tmp_path / "actor.pt", extra={"plant": {"vehicle": "x"}})
    actor, extra = read_sac_actor(path)
    assert extra == {"plant": {"vehicle": "x"}}
    obs = np.random.default_rng(0).uniform(-3, 3, size=(64, 11)).astype(np.float32)
    theirs, _ = sac_model.predict(obs, deterministic=True)
    ours = np.stack([actor.act(o) for o in obs])
    assert np.abs(theirs).max() > 0.05 and not np.allclose(theirs[:, 0], theirs[0, 0])  # not a constant
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="deterministically"):
        actor.act(obs[0], deterministic=False)


class Payload:  # a class: torch.save pickles it, weights_only refuses it
    pass


def test_pickles_and_sb3_zips_are_refused(sac_model, tmp_path):
    state = SacActor.from_sb3(sac_model).state()
    pickled = tmp_path / "pickled.pt"
    torch.save({**state, "extra": {"payload": Payload()}}, pickled)
    with pytest.raises(CheckpointError, match=r"pickled.pt: refused: it holds pickled Python objects"):
        read_sac_actor(pickled)
    sb3_zip = tmp_path / "sac_model.zip"
    sac_model.save(sb3_zip)  # SB3's own format: cloudpickled data inside a zip
    with pytest.raises(CheckpointError, match="sac_model.zip: not a readable checkpoint"):
        read_sac_actor(sb3_zip)
    other = tmp_path / "other.pt"
    torch.save({**state, "format": "ecoassist.mpo/1"}, other)
    with pytest.raises(CheckpointError, match="not an EcoAssist SAC actor"):
        read_sac_actor(other)
    bent = tmp_path / "bent.pt"
    torch.save({**state, "hidden_sizes": [8, 16], "format": SAC_ACTOR_FORMAT}, bent)
    with pytest.raises(CheckpointError, match="bent.pt: malformed SAC actor"):
        read_sac_actor(bent)


def test_the_peer_is_driven_with_its_own_seeds():
    from ecoassist.pipelines.campaign import expand
    from ecoassist.pipelines.config import CampaignSection, RandomizedCampaign

    grid = CampaignSection(controllers=["baseline_ecbf", "rl_ecbf", "sb3_ecbf"], seeds=[0, 1, 2], sb3_seeds=[5, 6])
    seeds = {c: sorted(e.seed for e in expand(grid) if e.controller == c) for c in grid.controllers}
    assert seeds == {"baseline_ecbf": [0, 0], "rl_ecbf": [0, 0, 1, 1, 2, 2], "sb3_ecbf": [5, 5, 6, 6]}
    assert sorted(e.seed for e in expand(grid.model_copy(update={"sb3_seeds": None}))
                  if e.controller == "sb3_ecbf") == [0, 0, 1, 1, 2, 2]
    sampled = expand(grid.model_copy(update={"randomized": RandomizedCampaign(scenarios=4)}))
    assert [e.seed for e in sampled if e.controller == "sb3_ecbf"] == [5, 6, 5, 6]
    assert [e.seed for e in sampled if e.controller == "rl_ecbf"] == [0, 1, 2, 0]


def test_the_residual_peer_has_its_own_files_and_mode(tmp_path, truck_fmu):
    from ecoassist.pipelines.assembly import load_sb3_policy, plant_setup
    from ecoassist.pipelines.config import load_experiment
    from ecoassist.pipelines.evaluate import policy_path

    cfg_path = tiny_config(tmp_path, mode="plain")  # the config's mode; --sb3-action decides
    run = tmp_path / "run"
    assert main(["train", "--agent", "sb3-sac", "--sb3-action", "residual", "--config", str(cfg_path), "--out",
                 str(run), "--steps", "80"]) == 0
    path = policy_path(run, 0, "sb3_residual_ecbf")
    assert path.name == "sb3_sac_residual_seed0.pt" and not policy_path(run, 0, "sb3_ecbf").exists()
    cfg = load_experiment(cfg_path)
    _, mode = load_sb3_policy(path, cfg, plant_setup(cfg).spec)
    assert mode == "residual"
    summary = json.loads((run / "train" / "sb3_sac_residual_seed0" / "summary.json").read_text())
    assert summary["action"] == "residual" and summary["total_steps"] == 80
