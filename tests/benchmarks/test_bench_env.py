"""The car-following world and env against FmuPlant.step alone, per plant step, in one run."""

from __future__ import annotations

import numpy as np

from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.controllers import BaselineController
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import scenario
from tests.benchmarks.conftest import best_of, table

N = 5000


def test_bench_env_step(truck_fmu, paper_params):
    spec = VehicleSpec.from_parameters(paper_params)
    plant = FmuPlant(truck_fmu)
    env = EcoAssistEnv(plant, spec, scenario(cycle="ftp75"))
    world = env.world
    base = BaselineController(spec, 2.0)
    hold = (np.array([0.1], dtype=np.float32), 1)

    def plant_only():
        plant.reset()
        for _ in range(N):
            plant.step(1000.0, 3)

    def env_steps():
        env.reset(seed=0)
        for _ in range(N):
            env.step(hold)

    def baseline_steps():
        s = world.reset(scenario(cycle="ftp75"))
        base.reset(s)
        for _ in range(N):
            c = base.act(s)
            world.step(c.torque_nm, c.gear)

    t_plant = best_of(plant_only) / N * 1e6
    t_env = best_of(env_steps) / N * 1e6
    t_base = best_of(baseline_steps) / N * 1e6
    cfg = scenario("conscientious")
    t_episode = best_of(lambda: run_episode(world, base, cfg), 3)
    table("Car-following world, per 0.1 s plant step (best of 5)", [
        ("FmuPlant.step alone", f"{t_plant:.2f} µs"),
        ("env.step (agent action, no filter)", f"{t_env:.2f} µs   ratio {t_env / t_plant:.2f}x (target <= 4x)"),
        ("baseline act + world.step, no filter", f"{t_base:.2f} µs   ratio {t_base / t_plant:.2f}x"),
        ("ARTEMIS Urban episode, baseline, 9930 steps", f"{t_episode:.3f} s (target < 1 s)"),
    ])
    plant.close()
    assert t_env <= 4 * t_plant
    assert t_episode < 1.0
