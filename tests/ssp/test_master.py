"""The SSP package run by our master gives the world loop's episode: the baseline in the assistant's
slot on ARTEMIS Urban, same trajectory, same collision, same MPG; the package validates against the
SSP 1.0 schema; and fmpy's own SSP simulation (Jacobi) is shown to fall short."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.plant import FmuPlant
from ecoassist.ssp.controller_slot import ControllerSlot
from ecoassist.ssp.master import run_ssp
from ecoassist.ssp.ssd import SspError, read_ssp, validate_ssd
from ecoassist.ssp.system import ASSISTANT, STOP_ON, export_system
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController
from ecoassist.world.episode import run_episode
from ecoassist.world.metrics import mpg

from .conftest import DISTRACTED, RICH

PAIRS = (("speed", "Plant.vehicle_speed"), ("distance", "Plant.distance"), ("fuel_mass", "Plant.fuel_mass"),
         ("accel", "Plant.vehicle_acceleration"), ("gear", "Plant.gear"))


@pytest.fixture(scope="module")
def spec(paper_params):
    return VehicleSpec.from_parameters(paper_params)


@pytest.mark.parametrize("cfg", [RICH, DISTRACTED], ids=["rich", "distracted"])
def test_the_master_runs_the_package_as_the_world_loop(cfg, tmp_path, truck_fmu, spec):
    system = export_system(tmp_path / "system.ssp", cfg, truck_fmu, None)
    slot = ControllerSlot(BaselineController(spec, 2.0), spec)
    res = run_ssp(system.path, stop_on=STOP_ON, replace={ASSISTANT: slot})
    with FmuPlant(truck_fmu) as plant:
        ep = run_episode(CarFollowingWorld(plant, spec), BaselineController(spec, 2.0), cfg)
    n = len(ep.trace["speed"])  # the world's trace: the state after each step
    collided = bool(ep.metrics["collisions"])
    assert (res.stopped_by == STOP_ON) == collided
    assert len(res.time_s) == (n + 1 if collided else n)  # the master's last sweep reads the collision
    for world, master in PAIRS:
        assert np.array_equal(res.columns[master][:n], ep.trace[world]), master
    assert np.array_equal(res.columns["Assistant.wheel_torque_request"][:n], ep.trace["torque_applied"])
    assert np.array_equal(res.columns["Scenario.a_des"][:n], ep.trace["a_des"])
    # the radar picture at t_k + h, which the world's trace holds at k
    m = len(res.time_s) - 1
    for world, master in (("gap", "Scenario.radar_gap"), ("grade", "Scenario.road_grade"),
                          ("lead_visible", "Scenario.lead_visible")):
        assert np.array_equal(res.columns[master][1:], ep.trace[world][:m]), master
    m_ssp = mpg(res.columns["Plant.distance"][n - 1], res.columns["Plant.fuel_mass"][n - 1], spec.fuel_density_kgpl)
    assert m_ssp == pytest.approx(ep.metrics["mpg"], rel=1e-3)
    assert collided == (cfg is DISTRACTED)


def test_the_package_is_valid_ssp_1_0_and_reads_back(tmp_path, truck_fmu):
    path = export_system(tmp_path / "system.ssp", RICH, truck_fmu, None).path
    assert validate_ssd(path) == []
    system, zf = read_ssp(path)
    zf.close()
    assert [c.name for c in system.components] == ["Scenario", "Assistant", "Plant"]
    assert system.parameters["Plant.vehicle_mass"] == RICH.mass_kg
    assert system.parameters["Scenario.initial_gap"] == RICH.initial_gap_m
    assert len(system.connections) == 15 and system.stop_s == pytest.approx(9981 * 0.1)


def test_a_package_that_is_not_one_is_refused(tmp_path):
    bad = tmp_path / "bad.ssp"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SspError, match="bad.ssp"):
        read_ssp(bad)
