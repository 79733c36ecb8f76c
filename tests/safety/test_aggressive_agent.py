"""An aggressive exploring agent (mostly full throttle, random shifts) in the training world: the
paper's ECBF row alone lets the paper-parameter truck (C_d 0.08, up to ~40 m/s) close in faster than
5 m/s² brakes can absorb; with the stopping row, the default (or the older braking-distance row), it
never collides."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.pipelines.assembly import make_env, make_filter
from ecoassist.pipelines.config import EcbfSection, load_experiment
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec


def _run(truck_fmu, paper_params, ecbf: EcbfSection, episode: int) -> tuple[bool, float]:
    cfg = load_experiment("pipelines/configs/paper.yaml")
    plain = cfg.training.policy.model_copy(update={"mode": "plain"})  # the agent commands the torque itself
    cfg = cfg.model_copy(update={"training": cfg.training.model_copy(update={"agent_period": 5, "policy": plain})})
    spec = VehicleSpec.from_parameters(paper_params)
    with FmuPlant(truck_fmu) as plant:
        env = make_env(cfg, plant, spec, make_filter(ecbf, spec, cfg.plant.step_s))
        env.reset(seed=episode)
        rng = np.random.default_rng(1)
        z_min = np.inf
        while True:
            u = float(np.clip(rng.normal(0.8, 0.5), -1, 1))
            _, _, term, trunc, info = env.step((np.array([u], dtype=np.float32), int(rng.choice(3, p=[.1, .8, .1]))))
            if env.world.state.lead_visible:
                z_min = min(z_min, env.world.state.gap)
            if term or trunc:
                return bool(term), z_min


@pytest.mark.slow
def test_the_ecbf_row_alone_is_not_enough_against_an_aggressive_agent(truck_fmu, paper_params):
    collided, _ = _run(truck_fmu, paper_params, EcbfSection(braking_row=False, stopping_row=False), episode=0)
    assert collided


@pytest.mark.slow
@pytest.mark.parametrize("episode", [0, 6])
@pytest.mark.parametrize("rows", [{}, {"braking_row": True, "stopping_row": False}], ids=["stopping", "braking"])
def test_with_a_braking_row_it_never_collides(truck_fmu, paper_params, episode, rows):
    collided, z_min = _run(truck_fmu, paper_params, EcbfSection(**rows), episode)
    assert not collided and z_min >= 2.0 - 0.05
