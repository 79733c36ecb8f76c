"""The scenario FMU against the world: stepped with the truck's recorded trajectory of an ARTEMIS
Urban episode, it shows what the world showed the controller at every step (radar gap, lead speed and
its radar estimate of the lead acceleration, lead visibility, road grade, the driver's demand, the
collision), bit for bit."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from ecoassist.errors import ConfigError
from ecoassist.plant import FmuPlant
from ecoassist.ssp.scenario_fmu import build_scenario_fmu
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController
from ecoassist.world.scenario import scenario

WORLD = ("gap", "lead_speed", "lead_accel_est", "lead_visible", "a_des", "grade", "collided")
FMU = ("radar_gap", "lead_speed", "lead_accel", "lead_visible", "a_des", "road_grade", "collided")


def _recorded(truck_fmu, params, cfg) -> dict[str, np.ndarray]:
    """The world's state at every step of a baseline episode: the ego's trajectory and what it saw."""
    spec = VehicleSpec.from_parameters(params)
    rows = []
    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec)
        s = world.reset(cfg)
        ctl = BaselineController(spec, 2.0)
        ctl.reset(s)
        for _ in range(world.n_steps):
            rows.append((s.distance, s.speed, *(getattr(s, n) for n in WORLD)))
            cmd = ctl.act(s)
            if world.step(cmd.torque_nm, cmd.gear).collision:
                break
        rows.append((s.distance, s.speed, *(getattr(s, n) for n in WORLD)))
    cols = zip(*rows, strict=True)
    return {name: np.asarray(c, dtype=float) for name, c in zip(("distance", "speed", *WORLD), cols, strict=True)}


def _stepped(path, distance, speed, step_s) -> dict[str, np.ndarray]:
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="scenario")
    reals = [vr[n] for n in FMU if n not in ("lead_visible", "collided")]
    bools = [vr["lead_visible"], vr["collided"]]
    out = []
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k, (d, v) in enumerate(zip(distance, speed, strict=True)):
            fmu.setReal([vr["ego_distance"], vr["ego_speed"]], [d, v])
            r, b = fmu.getReal(reals), fmu.getBoolean(bools)
            out.append((r[0], r[1], r[2], b[0], r[3], r[4], b[1]))
            if k + 1 < len(distance):
                fmu.doStep(k * step_s, step_s)
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return {name: np.asarray(c, dtype=float) for name, c in zip(WORLD, zip(*out, strict=True), strict=True)}


@pytest.mark.parametrize("name", ["rich", "distracted"])
def test_the_scenario_fmu_shows_what_the_world_showed(name, scenario_fmus, truck_fmu, paper_params):
    cfg, path = scenario_fmus[name]
    world = _recorded(truck_fmu, paper_params, cfg)
    fmu = _stepped(path, world["distance"], world["speed"], cfg.step_s)
    for w, f in zip(WORLD, FMU, strict=True):
        worst = float(np.max(np.abs(fmu[w] - world[w])))
        assert np.array_equal(fmu[w], world[w]), f"{f}: off by up to {worst:g}"
    # the episode exercises what it claims to
    if name == "rich":
        visible = world["lead_visible"].astype(bool)
        assert not visible[0] and visible.any()  # the lead comes into radar range
        assert not world["collided"].any() and len(world["gap"]) > 9931  # the whole cycle, lengthened by the stop
        assert np.ptp(world["grade"]) > 0.02 and np.ptp(world["lead_accel_est"]) > 1.0
    else:
        assert world["collided"][-1] and not world["collided"][0]


def test_it_validates_and_declares_its_feedthrough(scenario_fmus):
    _, path = scenario_fmus["rich"]
    assert validate_fmu(str(path)) == []
    md = read_model_description(path)
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["a_des"] == ["ego_distance", "ego_speed"] and deps["lead_speed"] == []


def test_a_scenario_whose_events_the_truck_triggers_is_refused(tmp_path):
    cfg = scenario("conscientious", cut_ins=[{"time_s": 10.0, "gap_m": 15.0}])
    with pytest.raises(ConfigError, match="cut_ins"):
        build_scenario_fmu(cfg, tmp_path / "s.fmu")


def test_reset_and_a_restored_state_repeat_the_run(scenario_fmus):
    """fmi2Reset and fmi2SetFMUstate give back exactly the run from there (the radar filter and the
    collision latch are part of the state)."""
    _, path = scenario_fmus["distracted"]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="scenario")
    outs = [vr[n] for n in ("radar_gap", "lead_accel", "a_des")]

    def run(k0: int, n: int) -> list[tuple]:
        rows = []
        for k in range(k0, k0 + n):
            fmu.setReal([vr["ego_distance"], vr["ego_speed"]], [0.9 * k * 0.1 * 8.0, 8.0 if k > 5 else 0.5 * k])
            rows.append((*fmu.getReal(outs), *fmu.getBoolean([vr["lead_visible"]])))
            fmu.doStep(k * 0.1, 0.1)
        return rows

    try:
        fmu.instantiate()
        for _ in range(2):
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            first = run(0, 100)
            state = fmu.getFMUstate()
            tail = run(100, 100)
            fmu.setFMUstate(state)
            assert run(100, 100) == tail
            fmu.freeFMUstate(state)
            fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        assert run(0, 100) == first and len({r[2] for r in first}) > 50  # the demand varies: not a trivial run
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
