"""Shipping trained policies: copy a run's policies and training logs to pipelines/policies/<config>/
(what `make run` evaluates) and record how they were made in TRAINING.md beside them."""

from __future__ import annotations

import json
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
""")
    return dst
