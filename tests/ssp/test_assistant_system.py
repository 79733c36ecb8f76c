"""The whole system file: the shipped policy exported as the assistant FMU, packaged with the
scenario FMU and the plant FMU, run by our master on ARTEMIS Urban (the distracted driver from 350 m,
the paper's Fig. 3A), against our world loop.

- Against the world running the same assistant FMU (`FmuController`): identical bit for bit, so the
  master and the package add nothing of their own.
- Against the Python rl_ecbf loop (the policy in torch, the ECBF in CasADi): the same trajectory
  within a tolerance set by the float32 actor (the C sums the float32 weights in double, torch in
  float32; the action mean is rounded to float32 on both sides, so a torch-vs-C difference of a few
  float32 ulps moves the torque by at most ~1e-7 relative): speed within 1e-6 m/s, distance within
  1e-4 m, the same gears, the same collisions, MPG within 0.1 %."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from ecoassist.deploy.controller import FmuController
from ecoassist.pipelines.assembly import load_policy, make_adapter, make_filter, vehicle_of
from ecoassist.pipelines.config import load_experiment
from ecoassist.plant import FmuPlant
from ecoassist.ssp.master import run_ssp
from ecoassist.ssp.ssd import validate_ssd
from ecoassist.ssp.system import STOP_ON
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import PolicyController
from ecoassist.world.episode import run_episode
from ecoassist.world.metrics import mpg

from .conftest import DISTRACTED, POLICIES

PAIRS = (("speed", "Plant.vehicle_speed"), ("distance", "Plant.distance"), ("fuel_mass", "Plant.fuel_mass"),
         ("gear", "Plant.gear"), ("torque_applied", "Assistant.wheel_torque_request"),
         ("intervened", "Assistant.intervened"))


@pytest.fixture(scope="module")
def ssp_run(system):
    return run_ssp(system[1], stop_on=STOP_ON)


def _cut(res, n: int) -> dict[str, np.ndarray]:
    return {m: np.asarray(res.columns[m][:n], dtype=float) for _, m in PAIRS}


def test_the_package_runs_as_the_world_runs_the_same_fmu(system, ssp_run, truck_fmu, paper_params):
    cfg = load_experiment(POLICIES / "config.yaml")
    spec, _ = vehicle_of(cfg)
    ctl = FmuController(system[0])
    try:
        with FmuPlant(truck_fmu) as plant:
            ep = run_episode(CarFollowingWorld(plant, spec, cfg.reward, ctl.reported_filter()), ctl, DISTRACTED)
    finally:
        ctl.close()
    n = len(ep.trace["speed"])
    assert len(ssp_run.time_s) == n and ssp_run.stopped_by is None
    for world, master in PAIRS:
        assert np.array_equal(_cut(ssp_run, n)[master], ep.trace[world].astype(float)), master


def test_the_package_runs_as_the_python_rl_ecbf_loop(ssp_run, truck_fmu):
    cfg = load_experiment(POLICIES / "config.yaml")
    spec, _ = vehicle_of(cfg)
    policy = PolicyController(load_policy(POLICIES / "seed0.pt", cfg, spec), make_adapter(cfg, spec))
    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec, cfg.reward, make_filter(cfg.ecbf, spec, cfg.plant.step_s))
        ep = run_episode(world, policy, DISTRACTED)
    n = len(ep.trace["speed"])
    got = _cut(ssp_run, n)
    assert len(ssp_run.time_s) == n and ssp_run.stopped_by is None and ep.metrics["collisions"] == 0
    assert np.max(np.abs(got["Plant.vehicle_speed"] - ep.trace["speed"])) <= 1e-6
    assert np.max(np.abs(got["Plant.distance"] - ep.trace["distance"])) <= 1e-4
    assert np.array_equal(got["Plant.gear"], ep.trace["gear"])
    assert ep.trace["intervened"].any()  # the filter acts in this episode: the comparison covers it
    m = mpg(got["Plant.distance"][-1], got["Plant.fuel_mass"][-1], spec.fuel_density_kgpl)
    assert m == pytest.approx(ep.metrics["mpg"], rel=1e-3)


def test_the_package_is_valid_and_fmpy_reads_it(system):
    assert validate_ssd(system[1]) == []
    ssd = read_ssd(str(system[1]), validate=True)  # fmpy's reader, its own schema check
    assert [e.name for e in ssd.system.elements] == ["Scenario", "Assistant", "Plant"]
    assert len(ssd.system.connections) == 15
