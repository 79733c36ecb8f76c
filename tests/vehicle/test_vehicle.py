"""The plain-Python nominal model agrees with the CasADi model it is taken from."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.models.truck import TruckModel, param_values, resistance_force
from ecoassist.vehicle.spec import VehicleSpec


@pytest.fixture(scope="module")
def model_and_spec(paper_params):
    return TruckModel.from_parameters(paper_params), VehicleSpec.from_parameters(paper_params)


def test_lookups_match_casadi(model_and_spec):
    model, spec = model_and_spec
    rng = np.random.default_rng(0)
    for w, t in zip(rng.uniform(50, 290, 300), rng.uniform(-130, 980, 300), strict=True):
        assert max(spec.fuel_map(w, t), 0.0) == pytest.approx(float(model.fuel_map(w, t)), abs=1e-12)
        assert spec.full_load(w) == pytest.approx(float(model.full_load_torque(w)), abs=1e-9)


def test_powertrain_matches_casadi(model_and_spec, paper_params):
    model, spec = model_and_spec
    p = dict(zip(("vehicle_mass", "frontal_area", "drag_coefficient", "air_density", "rolling_resistance",
                  "wheel_radius", "gravity", "driveline_efficiency", "brake_max_deceleration"),
                 param_values(paper_params), strict=True))
    rng = np.random.default_rng(1)
    for _ in range(200):
        v, g, torque = rng.uniform(0, 20), int(rng.integers(1, 11)), rng.uniform(-5000, 20000)
        launch_gear = 1.0 if g <= spec.launch_gear_max else 0.0
        pt = model.powertrain(v, torque, spec.total_ratio(g), 1.0, p, launch_gear=launch_gear)
        omega, t_e = spec.engine_operating_point(v, g, torque)
        assert omega == pytest.approx(float(pt["engine_speed"]))
        assert t_e == pytest.approx(float(pt["engine_torque"]))
        locked = v / spec.wheel_radius_m * spec.total_ratio(g) >= spec.idle_speed_radps
        assert spec.fuel_rate(omega, t_e, locked) == pytest.approx(float(pt["fuel_rate"]), abs=1e-12)
    assert spec.resistance(10.0, 7500.0, 0.02) == pytest.approx(float(resistance_force(
        10.0, 7500.0, 0.02, 7.71, 0.08, 1.225, 0.015, 9.81)))


def test_launch_gear_max_follows_the_vecto_start_gear_rule(model_and_spec, paper_params):
    """Paper set: 4th is the highest gear whose engine turns above idle at VECTO's 2 m/s start speed
    (5th: 551 rpm); its torque reserve at 10 t and 0.6 m/s^2 is ample. oem_demo: 2nd (3rd: 426 rpm)."""
    from ecoassist.models.parameters import load_parameters

    model, spec = model_and_spec
    assert model.launch_gear_max == spec.launch_gear_max == 4
    assert VehicleSpec.from_parameters(load_parameters("oem_demo")).launch_gear_max == 2
    heavy = paper_params.model_copy(update={"transmission": paper_params.transmission.model_copy(
        update={"start_acceleration_mps2": 3.0})})
    assert TruckModel.from_parameters(heavy).launch_gear_max < 4  # the torque reserve binds


def test_no_traction_in_a_slipping_gear_above_the_launch_gear(model_and_spec):
    _, spec = model_and_spec
    assert spec.max_traction_nm(0.0, 4) > 0 and spec.max_traction_nm(0.0, 5) == 0.0
    assert spec.engine_operating_point(1.0, 8, 5000.0)[1] == 0.0
    assert spec.max_traction_nm(12.0, 8) > 0  # locked: drives
    assert spec.gear_allowed(1.0, 8, 7)  # downshifts stay allowed, to reach a launch gear


def test_the_baseline_launches_in_a_launch_gear(model_and_spec):
    from ecoassist.world.controllers import BaselineController

    _, spec = model_and_spec
    baseline = BaselineController(spec)
    for current in range(1, 11):
        gear = baseline.best_gear(0.0, current, 3000.0)
        assert gear <= spec.launch_gear_max and spec.gear_allowed(0.0, current, gear)
