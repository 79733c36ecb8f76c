"""Shipping trained policies: copy a run's policies and training logs to pipelines/policies/<config>/
(what `make run` evaluates) and record how they were made in TRAINING.md beside them."""

from __future__ import annotations

import json
import re
from pathlib import Path

from ecoassist.io import copy_atomic, write_text_atomic
from ecoassist.pipelines.config import ExperimentConfig, dump_config
from ecoassist.pipelines.run import shipped_dir


def ship(cfg: ExperimentConfig, run_dir: Path, seeds: list[int], command: str) -> Path:
    dst = shipped_dir(cfg)
    rows = []
    for seed in seeds:
        copy_atomic(run_dir / "policies" / f"seed{seed}.pt", dst / f"seed{seed}.pt")
        copy_atomic(run_dir / "train" / f"seed{seed}", dst / "train" / f"seed{seed}")
        s = json.loads((run_dir / "train" / f"seed{seed}" / "summary.json").read_text())
        kept = [v for v in s.get("validation") or [] if v.get("kept")]
        best = (f"{kept[-1]['env_steps']} ({kept[-1]['reward_mean']:.4f}, {kept[-1]['mpg']:.2f} MPG)" if kept
                else "final")
        rows.append(f"| {seed} | {s['total_steps']} | {s['learner_steps']} | {s['episodes']} | {s['collisions']} | "
                    f"{s['wall_time_s'] / 60:.1f} | {best} | `{s['policy_sha256'][:16]}` |")
    from ecoassist.pipelines.results import tuned_validation

    tv = tuned_validation(run_dir)
    tuned = f"{tv['reward_mean']:.4f} (dwell {tv['dwell_s']:g} s)" if tv else "– (no dwell sweep in the run)"
    if (run_dir / "baseline_tuning.json").exists():
        copy_atomic(run_dir / "baseline_tuning.json", dst / "baseline_tuning.json")
    run_cfg = run_dir / "config.yaml"  # the resolved config (tuned dwell filled in) if the run has one
    write_text_atomic(dst / "config.yaml", run_cfg.read_text() if run_cfg.exists() else dump_config(cfg))
    write_text_atomic(dst / "TRAINING.md", f"""# Shipped policies: {cfg.name}

Produced by

```sh
{command}
```

on a 2-core CPU (no GPU), with the resolved config in `config.yaml` beside this file. Per-episode
training logs are in `train/seed<k>/episodes.csv` (collisions, MPG, reward, filter interventions),
the validation history in `train/seed<k>/summary.json`. The shipped policy of a seed is the one with
the best mean validation reward (randomized FTP-75 episodes at {", ".join(f"{m / 1000:g}" for m in
cfg.training.validation.masses_kg)} t, {cfg.training.validation.driver or "randomized"} driver, ECBF on),
kept at the agent step shown; the tuned baseline scores {tuned} on the same episodes. Wall time: from
the start of `ecoassist train` to the seed's last validation, per process.

| seed | agent steps | updates | episodes | collisions | wall (min) | kept at step (val. reward, MPG) | sha256 |
|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}
""" + _peer_section(dst))
    return dst


PEER_BEGIN, PEER_END = "<!-- sb3:begin -->", "<!-- sb3:end -->"


def _peer_section(dst: Path) -> str:
    """The SB3 peer's section of an existing TRAINING.md (kept when the MPO's policies are shipped again)."""
    old = (dst / "TRAINING.md").read_text() if (dst / "TRAINING.md").exists() else ""
    i, j = old.find(PEER_BEGIN), old.find(PEER_END)
    return "\n" + old[i:j + len(PEER_END)] + "\n" if 0 <= i < j else ""


def ship_sb3(cfg: ExperimentConfig, run_dir: Path, seeds: list[int], command: str,
             action: str = "plain") -> Path:
    """Copy the SB3 SAC peer's policies (weights-only actors) and training logs of `action` beside the MPO's,
    and write the peers' section of TRAINING.md: every shipped peer seed's row, and the commands that made
    them (this one added to those already there)."""
    from ecoassist.pipelines.campaign import PEER_ACTION, PEERS
    from ecoassist.pipelines.results import tuned_validation
    from ecoassist.pipelines.train_sb3 import SAC_SETTINGS, paths

    dst = shipped_dir(cfg)
    for seed in seeds:
        p = paths(run_dir, seed, action)  # type: ignore[arg-type]
        copy_atomic(p["policy"], dst / p["policy"].name)
        copy_atomic(p["summary"].parent, dst / "train" / p["summary"].parent.name)
    rows = []
    for peer, stem in PEERS.items():
        for path in sorted((dst / "train").glob(f"{stem}*/summary.json")):
            s = json.loads(path.read_text())
            kept = [v for v in s.get("validation") or [] if v.get("kept")]
            best = (f"{kept[-1]['env_steps']} ({kept[-1]['reward_mean']:.4f}, {kept[-1]['mpg']:.2f} MPG)" if kept
                    else "final")
            rows.append(f"| {peer} | {s['seed']} | {PEER_ACTION[peer]} | {s['total_steps']} | {s['learner_steps']} | "
                        f"{s['episodes']} | {s['collisions']} | {s['wall_time_s'] / 60:.1f} | {best} | "
                        f"`{s['policy_sha256'][:16]}` |")
    md = dst / "TRAINING.md"
    text = md.read_text() if md.exists() else f"# Shipped policies: {cfg.name}\n"
    i, j = text.find(PEER_BEGIN), text.find(PEER_END)
    old = text[i:j] if 0 <= i < j else ""
    commands = [c for c in re.findall(r"```sh\n(.*?)\n```", old, re.S) if c.strip() != command.strip()]
    blocks = "\n\n".join(f"```sh\n{c}\n```" for c in [*commands, command])
    tv = tuned_validation(run_dir) or tuned_validation(dst)
    tuned = f"{tv['reward_mean']:.4f} (dwell {tv['dwell_s']:g} s)" if tv else "– (no dwell sweep)"
    adapted = ", ".join(f"{k} {v}" for k, v in (("gamma", SAC_SETTINGS.gamma),
                                                 ("hidden sizes", list(SAC_SETTINGS.hidden_sizes))))
    section = f"""{PEER_BEGIN}
## The peer: stable-baselines3 SAC (`sb3_sac[_residual]_seed<k>.pt`, controllers `sb3_ecbf`, `sb3_residual_ecbf`)

Produced by

{blocks}

SAC without cloning or demonstrations on the same env (BoxAction over the experiment's EcoAssistEnv:
reward, ECBF, FTP-75 with the randomization, agent period, each episode's scenario as the MPO's
stream), budget and validation; on the paper's action from scratch (sb3_ecbf) or on the residual
action (sb3_residual_ecbf, which starts at the tuned baseline as the MPO does); SB3's defaults but
{adapted} (the MPO's, pipelines/train_sb3.py `SacSettings`). A policy file is the deterministic actor,
weights only (ecoassist/agents/sb3_actor.py), with the plant fingerprint; the tuned baseline scores
{tuned} on the validation episodes. Wall time: from the start of the seed's training to its last
validation, one seed at a time.

| controller | seed | action | steps | updates | episodes | collisions | wall (min) | kept at (val. reward) | sha256 |
|---|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}
{PEER_END}
"""
    text = (text[:i] + section.rstrip("\n") + text[j + len(PEER_END):]) if 0 <= i < j else \
        text.rstrip("\n") + "\n\n" + section
    write_text_atomic(md, text)
    return dst
