"""A foreign plant in the system: the oem_demo variant FMU (6 gears, km/h, kN.m, %, t, km, kg: nothing
canonical) through its signal map. The package connects its own variables in its own units; the
master converts units across the connections through SI, as the world's plant wrapper does through
the map, so the baseline's episode in the package equals the world's."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.errors import SignalMapError
from ecoassist.fmu.builder import BUILD_DIR, variant_fmu
from ecoassist.models.parameters import load_parameters
from ecoassist.plant import FmuPlant
from ecoassist.ssp.controller_slot import ControllerSlot
from ecoassist.ssp.master import run_ssp
from ecoassist.ssp.ssd import read_ssp, validate_ssd
from ecoassist.ssp.system import ASSISTANT, STOP_ON, export_system
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import scenario

MAP = BUILD_DIR.parent.parent / "models" / "signal_maps" / "oem_demo.yaml"
EPISODE = scenario("distracted", cycle="artemis_urban", initial_gap_m=80.0, mass_kg=9000.0, grade_rad=0.01,
                   end_s=300.0)


@pytest.fixture(scope="module")
def oem_fmu():
    return variant_fmu("oem_demo").path


def test_the_oem_plant_through_its_map_runs_as_in_the_world(tmp_path, oem_fmu):
    spec = VehicleSpec.from_parameters(load_parameters("oem_demo"))
    path = export_system(tmp_path / "oem.ssp", EPISODE, oem_fmu, None, plant_map=MAP).path
    assert validate_ssd(path) == []
    system, zf = read_ssp(path)
    zf.close()
    assert system.parameters["Plant.VehMass"] == pytest.approx(9.0)  # in the FMU's unit, t
    res = run_ssp(path, stop_on=STOP_ON, replace={ASSISTANT: ControllerSlot(BaselineController(spec, 2.0), spec)})
    with FmuPlant(oem_fmu, MAP) as plant:
        ep = run_episode(CarFollowingWorld(plant, spec), BaselineController(spec, 2.0), EPISODE)
    n = len(ep.trace["speed"])
    assert n == 3000 and len(res.time_s) == n and not ep.metrics["collisions"]
    speed = res.columns["Plant.VehSpd"][:n] / 3.6
    assert np.max(np.abs(speed - ep.trace["speed"])) <= 1e-9
    assert np.array_equal(res.columns["Plant.GearAct"][:n], ep.trace["gear"])
    assert np.array_equal(res.columns["Assistant.wheel_torque_request"][:n], ep.trace["torque_applied"])
    assert len(np.unique(ep.trace["gear"])) >= 2  # the box shifts


def test_a_plant_without_the_signals_the_system_needs_is_refused(tmp_path, oem_fmu):
    with pytest.raises(SignalMapError, match="required signal"):
        export_system(tmp_path / "x.ssp", EPISODE, oem_fmu, None)  # its names are not canonical: no map, no system
    assert not (tmp_path / "x.ssp").exists()
