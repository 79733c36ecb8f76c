"""The validation episodes: where policies are selected and the baseline's dwell is tuned.

They are randomized episodes of the training cycle (never an evaluation cycle), one per mass of
`training.validation.masses_kg`, drawn from the training randomization with their own seed, so a
controller is judged on several trucks and roads rather than on one fixed episode."""

from __future__ import annotations

import numpy as np

from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.world.scenario import ScenarioConfig, scenario


def validation_scenarios(cfg: ExperimentConfig) -> list[ScenarioConfig]:
    t, v = cfg.training, cfg.training.validation
    base = scenario(v.driver or "conscientious", cycle=t.cycle, step_s=cfg.plant.step_s, initial_gap_m=t.initial_gap_m)
    rng = np.random.default_rng(v.seed)
    out = []
    for mass in v.masses_kg:
        sc = t.randomization.sample(rng, base).model_copy(update={"mass_kg": float(mass)})
        if v.driver is not None:  # the preset driver; road, lead noise and mass stay randomized
            sc = sc.model_copy(update={"driver": base.driver, "driver_name": base.driver_name,
                                       "initial_gap_m": t.initial_gap_m})
        out.append(sc)
    return out
