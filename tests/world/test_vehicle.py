"""The plain-Python nominal model agrees with the CasADi model it is taken from."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.vehicle import VehicleSpec
from models.truck import TruckModel, param_values, resistance_force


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
        pt = model.powertrain(v, torque, spec.total_ratio(g), 1.0, p)
        omega, t_e = spec.engine_operating_point(v, g, torque)
        assert omega == pytest.approx(float(pt["engine_speed"]))
        assert t_e == pytest.approx(float(pt["engine_torque"]))
        locked = v / spec.wheel_radius_m * spec.total_ratio(g) >= spec.idle_speed_radps
        assert spec.fuel_rate(omega, t_e, locked) == pytest.approx(float(pt["fuel_rate"]), abs=1e-12)
    assert spec.resistance(10.0, 7500.0, 0.02) == pytest.approx(float(resistance_force(
        10.0, 7500.0, 0.02, 7.71, 0.08, 1.225, 0.015, 9.81)))
