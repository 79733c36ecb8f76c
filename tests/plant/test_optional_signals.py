"""Required and optional signals: an FMU mapped with only some optional outputs (the README's own
8-signal example map) passes check-fmu; the outputs it lacks are derived or absent by the rule
declared in signals.py, and every consumer copes with that rule."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ecoassist.errors import ConfigError, SignalMapError
from ecoassist.fmu.builder import variant_fmu, variant_options
from ecoassist.models.signal_maps import OEM_DEMO_MAP
from ecoassist.plant import FmuPlant
from ecoassist.plant.check import check_fmu
from ecoassist.plant.signals import BY_NAME, OUTPUTS, SIGNALS

README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.fixture(scope="module")
def oem_fmu() -> Path:
    return variant_fmu("oem_demo").path


@pytest.fixture
def readme_map(tmp_path) -> Path:
    """Exactly the README's example map (the yaml block of 'Swapping in an OEM vehicle FMU')."""
    block = re.search(r"```yaml\n(# my_map\.yaml.*?)```", README.read_text(), re.S)
    assert block, "the README's example map is gone"
    path = tmp_path / "my_map.yaml"
    path.write_text(block.group(1))
    return path


def test_every_signal_declares_required_or_its_rule_when_absent():
    for s in SIGNALS:
        assert s.uses
        assert s.required == (s.absent == "") or s.kind != "output", s.name
    assert {s.name for s in SIGNALS if s.absent == "derived"} == {"vehicle_acceleration", "distance", "fuel_mass"}


def test_the_readme_example_map_passes_check_fmu(oem_fmu, readme_map):
    report = check_fmu(oem_fmu, readme_map)
    assert report.passed, report.summary()
    assert "max |diff|" not in report.summary()


def test_absent_outputs_are_absent_and_derived_ones_follow_the_full_map(oem_fmu, readme_map):
    with FmuPlant(oem_fmu, readme_map) as part, FmuPlant(oem_fmu, OEM_DEMO_MAP) as full:
        absent = {n for n in OUTPUTS if BY_NAME[n].absent == "none"} - {"engine_speed"}
        assert absent.isdisjoint(part.info.outputs) and set(full.info.outputs) == set(OUTPUTS)
        for plant in (part, full):
            plant.reset(vehicle_mass=7500.0)
        rows = []
        for k in range(300):
            torque, gear = (3000.0, 1 + min(k // 60, 3)) if k < 240 else (-8000.0, 4)
            a, b = part.step(torque, gear).as_dict(), full.step(torque, gear).as_dict()
            assert absent.isdisjoint(a) and all(v is not None for v in a.values())
            rows.append([a["distance"], b["distance"], a["fuel_mass"], b["fuel_mass"], a["vehicle_acceleration"],
                         b["vehicle_acceleration"]])
        assert part.outputs.engine_torque is None and part.outputs.wheel_torque is None
        r = np.array(rows)
        assert r[-1, 0] == pytest.approx(r[-1, 1], rel=0.01)  # trapezoidal distance vs the FMU's odometer
        assert r[-1, 2] == pytest.approx(r[-1, 3], rel=0.02)
        # the speed change over the step: the mean acceleration the FMU reports at the step's end, lagged
        assert np.mean(np.abs(r[:, 4] - r[:, 5])) < 0.05


def test_branching_restores_the_derived_outputs(truck_fmu, tmp_path):
    m = tmp_path / "required_only.yaml"
    m.write_text("signals:\n" + "".join(f"  {s.name}: {s.name}\n" for s in SIGNALS if s.required))
    with FmuPlant(truck_fmu, m, reset_strategy="state") as plant:
        plant.reset(vehicle_mass=7500.0)
        for _ in range(50):
            plant.step(4000.0, 1)
        state = plant.get_state()
        ahead = [plant.step(4000.0, 1).as_dict() for _ in range(30)]
        plant.set_state(state)
        assert [plant.step(4000.0, 1).as_dict() for _ in range(30)] == ahead
        assert ahead[-1]["distance"] > 0 and ahead[-1]["fuel_mass"] > 0


def test_the_world_refuses_the_power_reserve_term_without_engine_signals(oem_fmu, readme_map, tmp_path):
    from ecoassist.vehicle.spec import VehicleSpec
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.controllers import BaselineController
    from ecoassist.world.episode import run_episode
    from ecoassist.world.reward import RewardConfig
    from ecoassist.world.scenario import scenario

    params, _ = variant_options("oem_demo")
    spec = VehicleSpec.from_parameters(params)
    with FmuPlant(oem_fmu, readme_map) as plant:
        with pytest.raises(ConfigError, match=r"my_map\.yaml: the power-reserve reward term \(reward\.w_pr = 0\.05\) "
                                              r"needs engine_torque, engine_max_torque.*set reward\.w_pr: 0"):
            CarFollowingWorld(plant, spec)
        world = CarFollowingWorld(plant, spec, RewardConfig(w_pr=0.0))
        r = run_episode(world, BaselineController(spec, 2.0), scenario("conscientious", mass_kg=7500.0,
                                                                       cycle="artemis_urban"))
    assert np.isfinite(r.metrics["mpg"]) and np.isfinite(r.metrics["a_rms"]) and r.metrics["distance_km"] > 1
    assert all(v is None for v in r.trace["engine_torque"]) and np.isfinite(r.trace["reward"].astype(float)).all()
    r.write_trace(tmp_path / "trace.csv")  # an absent signal's column is empty
    import csv

    rows = list(csv.DictReader((tmp_path / "trace.csv").open()))
    assert {rows[5][k] for k in ("engine_torque", "engine_max_torque", "wheel_torque")} == {""}
    assert float(rows[5]["engine_speed"]) > 0 and float(rows[-1]["distance"]) > 1000


def test_identify_says_which_signals_it_needs(oem_fmu, readme_map):
    from ecoassist.vehicle.identify import identify

    with FmuPlant(oem_fmu, readme_map) as plant:
        with pytest.raises(SignalMapError, match=r"my_map\.yaml: identification needs engine_torque, which the plant "
                                                 r"does not provide"):
            identify(plant, 7500.0)
