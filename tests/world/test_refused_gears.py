"""Gear requests the plant refuses (an over-speed downshift) are in the trace and counted per episode,
once per refused request however long it is held."""

from __future__ import annotations

import numpy as np

from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld, WorldState
from ecoassist.world.controllers import BaselineController, Command
from ecoassist.world.episode import run_episode
from ecoassist.world.metrics import episode_metrics
from ecoassist.world.scenario import scenario


class DownshiftPest:
    """The baseline, but from t = 60 s, in two bursts of 2 s, asking for first gear at speed."""

    name = "downshift_pest"

    def __init__(self, spec: VehicleSpec) -> None:
        self.base = BaselineController(spec, 2.0)

    def reset(self, state: WorldState) -> None:
        self.base.reset(state)

    def act(self, state: WorldState) -> Command:
        cmd = self.base.act(state)
        pest = state.speed > 8.0 and any(t0 <= state.time_s < t0 + 2.0 for t0 in (60.0, 90.0))
        return Command(cmd.torque_nm, 1) if pest and not state.shift_in_progress else cmd


def test_refused_requests_are_traced_and_counted_once_each(truck_fmu, paper_params):
    spec = VehicleSpec.from_parameters(paper_params)
    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec)
        sc = scenario("conscientious", cycle="hwfet", initial_gap_m=30.0, end_s=120.0)
        pest = run_episode(world, DownshiftPest(spec), sc)
        calm = run_episode(world, BaselineController(spec, 2.0), sc)
    refused = pest.trace["gear_refused"].astype(bool)
    assert refused.any() and not calm.trace["gear_refused"].any()
    assert pest.metrics["gear_refusals"] == 2 and calm.metrics["gear_refusals"] == 0
    assert np.all(pest.trace["gear_request"][refused] == 1) and np.all(pest.trace["gear"][refused] > 1)


def test_the_count_is_by_request_not_by_step():
    n = 8
    trace = {"time_s": np.arange(n) * 0.1, "distance": np.linspace(0, 10, n), "fuel_mass": np.linspace(0, 1, n),
             "lead_visible": np.ones(n, bool), "gap": np.full(n, 20.0), "speed": np.full(n, 5.0),
             "lead_speed": np.full(n, 5.0), "accel": np.zeros(n), "a_des": np.zeros(n), "gear": np.full(n, 3),
             "intervened": np.zeros(n, bool), "torque_proposed": np.zeros(n), "torque_applied": np.zeros(n),
             "infeasible": np.zeros(n, bool), "reward": np.zeros(n),
             "gear_refused": np.array([0, 1, 1, 1, 0, 1, 0, 1], bool)}
    assert episode_metrics(trace, 0.1, 0.85)["gear_refusals"] == 3
