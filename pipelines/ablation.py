"""`ecoassist ablation`: the training recipe with one ingredient changed at a time, trained and
evaluated the same way (rl_ecbf on ARTEMIS Urban, conscientious, 7.5 t), each in
<out>/<label>; `ecoassist results --ablation ...` then tabulates them beside the full recipe.

Every variant is an override of the experiment config: what is listed is all that differs. Runs
are resumable like any training run (a finished seed is skipped)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ecoassist.io import write_text_atomic
from ecoassist.models.parameters import DEFAULT_MASS_KG
from ecoassist.pipelines.config import CampaignDriver, ExperimentConfig

# label -> {section: {key: value}} (nested sections by dotted name)
VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "the full recipe (at the ablation's budget)": {},
    "plain (the paper's action), mean-only clone + demos + regulariser": {
        "training.policy": {"mode": "plain"},
        "agent": {"init_std": 0.2, "bc_weight": 1.0, "bc_decay": 0.99995},
    },
    "plain, from scratch (no warm start, no demos)": {
        "training.policy": {"mode": "plain"},
        "training.warm_start": {"enabled": False},
        "agent": {"init_std": 0.2},
    },
    "residual, no demonstrations in replay": {"agent": {"demo_ratio": 0.0}},
    "residual, no critic-only phase": {"training.warm_start": {"critic_steps": 0}},
    "residual, with a torque correction (scale 0.05)": {"training.policy": {"residual_scale": 0.05}},
    "residual, actor lr 3e-4 (10x)": {"agent": {"actor_lr": 3e-4}},
    "residual, wider dwell options (x0.25, x3) and ε_d 0.01": {
        "training.policy": {"dwell_factors": [0.25, 3.0]}, "agent": {"epsilon_discrete": 0.01}},
    "the full recipe, 4x longer (80 000 steps)": {"training": {"total_steps": 80_000}},
    "residual without demonstrations or critic-only phase, 60 000 steps": {
        "agent": {"demo_ratio": 0.0}, "training.warm_start": {"enabled": False}, "training": {"total_steps": 60_000}},
}


def variant(cfg: ExperimentConfig, overrides: dict[str, dict[str, Any]], name: str) -> ExperimentConfig:
    data = cfg.model_dump(mode="json")
    for section, values in overrides.items():
        node = data
        for part in section.split("."):
            node = node[part]
        node.update(values)
    data["name"] = name
    return ExperimentConfig.model_validate(data)


def ablation(cfg: ExperimentConfig, out: Path, seeds: list[int], steps: int | None, labels: list[str] | None = None,
             workers: int = 1) -> list[tuple[str, Path]]:
    from ecoassist.pipelines.evaluate import evaluate
    from ecoassist.pipelines.train import train

    chosen = labels or list(VARIANTS)
    unknown = [x for x in chosen if x not in VARIANTS]
    if unknown:
        from ecoassist.errors import ConfigError

        raise ConfigError(f"unknown ablation variant(s) {unknown}; known: {list(VARIANTS)}")
    campaign = cfg.campaign.model_copy(update={
        "cycles": ["artemis_urban"], "masses_kg": [DEFAULT_MASS_KG], "grades_rad": [0.0],
        "drivers": [CampaignDriver(name="conscientious", initial_gap_m=20.0)], "controllers": ["rl_ecbf"],
        "seeds": seeds, "workers": workers})
    runs = []
    for label in chosen:
        i = list(VARIANTS).index(label)
        run_dir = out / f"v{i}"
        vcfg = variant(cfg, VARIANTS[label], f"{cfg.name}-ablation-v{i}")
        write_text_atomic(run_dir / "label.txt", label + "\n")
        # a variant that sets its own budget keeps it; the others get --steps
        own_budget = "total_steps" in VARIANTS[label].get("training", {})
        for seed in seeds:
            if not (run_dir / "train" / f"seed{seed}" / "summary.json").exists():
                resume = (run_dir / "checkpoints" / f"seed{seed}.pt").exists()  # an interrupted variant goes on
                train(vcfg, run_dir, seed=seed, total_steps=None if own_budget else steps, resume=resume,
                      progress=False)
        evaluate(vcfg, run_dir, campaign, workers=workers, progress=False)
        runs.append((label, run_dir))
    # the listing holds every finished variant in `out`, also those of other (parallel) invocations
    done = [(label, out / f"v{i}") for i, label in enumerate(VARIANTS)
            if (out / f"v{i}" / "eval" / "episodes.jsonl").exists()]
    write_text_atomic(out / "ablation.json", json.dumps([[label, str(p)] for label, p in done], indent=1) + "\n")
    return runs
