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
