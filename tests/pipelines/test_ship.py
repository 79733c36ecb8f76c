"""Shipping: a run's policies, logs and how they were made go to pipelines/policies/<config>/, and
`run` installs them from there into a fresh run."""

from __future__ import annotations

import json

import ecoassist.pipelines.run as run_mod
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.pipelines.ship import ship


def test_ship_then_install(tmp_path, monkeypatch):
    monkeypatch.setattr(run_mod, "SHIPPED", tmp_path / "shipped")
    cfg = ExperimentConfig(name="demo")
    run_dir = tmp_path / "run"
    for seed in (0, 1):
        (run_dir / "policies").mkdir(parents=True, exist_ok=True)
        (run_dir / "policies" / f"seed{seed}.pt").write_bytes(b"policy %d" % seed)
        log = run_dir / "train" / f"seed{seed}"
        log.mkdir(parents=True)
        (log / "episodes.csv").write_text("episode,collision\n1,0\n")
        (log / "summary.json").write_text(json.dumps({
            "total_steps": 40000, "learner_steps": 39000, "episodes": 11, "collisions": 0, "wall_time_s": 600.0,
            "policy_sha256": "ab" * 32,
            "validation": [{"env_steps": 10000, "reward_mean": 0.8, "mpg": 12.5, "kept": True},
                           {"env_steps": 13748, "reward_mean": 0.3, "mpg": 4.0}]}))
    dst = ship(cfg, run_dir, [0, 1], "ecoassist train --seeds 0 1 --ship")
    assert dst == tmp_path / "shipped" / "demo"
    md = (dst / "TRAINING.md").read_text()
    assert "ecoassist train --seeds 0 1 --ship" in md
    assert "| 0 | 40000 | 39000 | 11 | 0 | 10.0 | 10000 (0.8000, 12.50 MPG) |" in md
    assert (dst / "config.yaml").exists()

    fresh = tmp_path / "fresh"
    assert run_mod.install_shipped_policies(cfg.model_copy(update={"campaign": cfg.campaign.model_copy(
        update={"seeds": [0, 1, 2]})}), fresh) == [0, 1]
    assert (fresh / "policies" / "seed1.pt").read_bytes() == b"policy 1"
    assert (fresh / "train" / "seed0" / "summary.json").exists()


def test_shipped_policies_are_evaluated_with_the_dwell_they_were_trained_with(tmp_path):
    from ecoassist.pipelines.config import dump_config, load_experiment
    from ecoassist.pipelines.run import with_policy_dwell_of

    cfg = load_experiment("pipelines/configs/paper.yaml")
    assert cfg.training.policy.baseline_dwell_s is None  # the tuning decides, at training time
    policy = cfg.training.policy.model_copy(update={"baseline_dwell_s": 3.0})
    trained = tmp_path / "config.yaml"
    trained.write_text(dump_config(cfg.model_copy(update={"training": cfg.training.model_copy(
        update={"policy": policy})})))
    assert with_policy_dwell_of(cfg, trained).training.policy.baseline_dwell_s == 3.0
    assert with_policy_dwell_of(cfg, tmp_path / "absent.yaml") is cfg
    explicit = cfg.model_copy(update={"training": cfg.training.model_copy(update={"policy": policy.model_copy(
        update={"baseline_dwell_s": 5.0})})})
    assert with_policy_dwell_of(explicit, trained).training.policy.baseline_dwell_s == 5.0
    shipped = load_experiment("pipelines/policies/paper/config.yaml")  # loads with today's schema
    assert shipped.training.policy.mode == "residual" and shipped.training.policy.baseline_dwell_s == 4.0


def test_the_peers_are_shipped_installed_and_kept_when_the_mpo_is_shipped_again(tmp_path, monkeypatch):
    from ecoassist.pipelines.ship import ship_sb3

    monkeypatch.setattr(run_mod, "SHIPPED", tmp_path / "shipped")
    cfg = ExperimentConfig(name="demo")
    run_dir = tmp_path / "run"
    summary = {"total_steps": 40000, "learner_steps": 39900, "episodes": 10, "collisions": 0, "wall_time_s": 480.0,
               "policy_sha256": "cd" * 32, "validation": [{"env_steps": 40000, "reward_mean": 0.81, "mpg": 3.6,
                                                            "kept": True}]}
    for stem, action in (("sb3_sac_seed", "plain"), ("sb3_sac_residual_seed", "residual")):
        (run_dir / "policies").mkdir(parents=True, exist_ok=True)
        (run_dir / "policies" / f"{stem}0.pt").write_bytes(b"actor " + action.encode())
        (run_dir / "train" / f"{stem}0").mkdir(parents=True)
        (run_dir / "train" / f"{stem}0" / "summary.json").write_text(json.dumps({**summary, "seed": 0,
                                                                                  "action": action}))
        ship_sb3(cfg, run_dir, [0], f"ecoassist train --agent sb3-sac --sb3-action {action}", action)
    for seed in (0,):  # the MPO's, shipped after the peers
        (run_dir / "policies" / f"seed{seed}.pt").write_bytes(b"mpo")
        (run_dir / "train" / f"seed{seed}").mkdir(parents=True)
        (run_dir / "train" / f"seed{seed}" / "summary.json").write_text(json.dumps(summary))
    dst = ship(cfg, run_dir, [0], "ecoassist train --seeds 0 --ship")
    md = (dst / "TRAINING.md").read_text()
    assert "ecoassist train --seeds 0 --ship" in md  # the MPO's part, and the peers' section kept
    assert "--sb3-action plain" in md and "--sb3-action residual" in md
    assert "| sb3_ecbf | 0 | plain | 40000 | 39900 | 10 | 0 | 8.0 | 40000 (0.8100, 3.60 MPG) |" in md
    assert "| sb3_residual_ecbf | 0 | residual |" in md

    camp = cfg.campaign.model_copy(update={"controllers": ["rl_ecbf", "sb3_ecbf", "sb3_residual_ecbf"]})
    fresh = tmp_path / "fresh"
    assert run_mod.install_shipped_policies(cfg.model_copy(update={"campaign": camp}), fresh) == [0]
    assert (fresh / "policies" / "sb3_sac_residual_seed0.pt").read_bytes() == b"actor residual"
    assert (fresh / "train" / "sb3_sac_seed0" / "summary.json").exists()
