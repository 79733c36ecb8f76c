"""FmuPlant: resets reproduce a fresh instance bitwise, instances are independent, maps adapt names."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.plant import FmuPlant
from ecoassist.plant.check import check_fmu


def trajectory(plant, n=200, mass=7500.0):
    plant.reset(vehicle_mass=mass)
    rows = []
    for k in range(n):
        o = plant.step(4000.0 if k < 120 else -2000.0, 1 + min(k // 25, 4), 0.01)
        rows.append(tuple(o.as_dict().values()))
    return rows


@pytest.mark.parametrize("strategy", ["state", "reset", "reinstantiate"])
def test_every_reset_strategy_reproduces_a_fresh_instance_bitwise(truck_fmu, strategy):
    with FmuPlant(truck_fmu, reset_strategy="reinstantiate") as fresh:
        expected = trajectory(fresh)
    with FmuPlant(truck_fmu, reset_strategy=strategy) as plant:
        trajectory(plant, mass=9000.0)  # dirty it with another mass first
        assert trajectory(plant) == expected


def test_auto_reset_picks_state_restore_for_our_fmu(plant):
    assert plant.info.reset_strategy == "state"


def test_two_instances_do_not_share_state(truck_fmu):
    with FmuPlant(truck_fmu) as a, FmuPlant(truck_fmu) as b:
        a.reset(vehicle_mass=5000.0)
        b.reset(vehicle_mass=10000.0)
        for _ in range(50):
            va = a.step(5000.0, 1).vehicle_speed
        assert b.outputs.vehicle_speed == 0.0  # b never stepped
        for _ in range(50):
            vb = b.step(5000.0, 1).vehicle_speed
        assert va > vb > 0  # lighter truck is faster


def test_mass_is_applied_on_reset(plant):
    plant.reset(vehicle_mass=5000.0)
    for _ in range(10):
        light = plant.step(3000.0, 1).vehicle_speed
    plant.reset(vehicle_mass=10000.0)
    for _ in range(10):
        heavy = plant.step(3000.0, 1).vehicle_speed
    assert light == pytest.approx(2 * heavy, rel=0.25)


def test_check_fmu_passes_on_the_truck(truck_fmu):
    report = check_fmu(truck_fmu)
    assert report.passed, report.summary()
    names = [c.name for c in report.checks]
    assert names == ["reset equivalence", "finite outputs", "determinism", "step-size convergence", "time per step"]
    assert report.to_json()["passed"] is True


def test_check_fmu_drives_a_foreign_fmu_at_its_own_mass():
    """box_demo refuses the default 7.5 t (its declared range is 5-7.2 t): the checks run at its start value,
    the 0.05 s run with the same inputs as the 0.1 s one."""
    from ecoassist.fmu.builder import variant_fmu
    from ecoassist.models.signal_maps import BOX_DEMO_MAP

    report = check_fmu(variant_fmu("box_demo").path, BOX_DEMO_MAP)
    assert report.passed, report.summary()


def test_ftp75_episode_runs_whole(plant):
    from ecoassist.world.cycles import load_cycle

    cyc = load_cycle("ftp75").resample(0.1)
    o = plant.reset()
    for k in range(len(cyc.time_s) - 1):
        o = plant.step(7500 * 0.498 * 2.0 * (cyc.speed_mps[k + 1] - o.vehicle_speed), 1 + min(int(o.vehicle_speed), 9))
    assert plant.time == pytest.approx(1874.0)
    assert np.isfinite(o.fuel_mass)
