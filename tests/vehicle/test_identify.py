"""Identification of the oem_demo variant FMU (other names, units, 6 gears, torque lag, no FMU
state) through its signal map recovers the variant's true parameters."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.fmu.builder import BUILD_DIR, ensure_fmu, variant_options
from ecoassist.models.signal_maps import OEM_DEMO_MAP
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.files import load_vehicle_spec, save_vehicle_spec
from ecoassist.vehicle.identify import identify
from ecoassist.vehicle.spec import VehicleSpec


@pytest.fixture(scope="module")
def oem_fmu():
    params, options = variant_options("oem_demo")
    return ensure_fmu(params, BUILD_DIR / "oem_demo.fmu", options).path, VehicleSpec.from_parameters(params)


@pytest.fixture(scope="module")
def result(oem_fmu):
    with FmuPlant(oem_fmu[0], OEM_DEMO_MAP) as plant:
        assert plant.info.n_gears == 6 and plant.info.reset_strategy == "reset"
        return identify(plant, 7500.0)


def test_identification_recovers_the_true_parameters(result, oem_fmu):
    true, spec = oem_fmu[1], result.spec
    assert spec.rolling_resistance == pytest.approx(true.rolling_resistance, rel=0.01)
    assert spec.frontal_area_m2 * spec.drag_coefficient == pytest.approx(
        true.frontal_area_m2 * true.drag_coefficient, rel=0.01)
    assert spec.wheel_radius_m == pytest.approx(true.wheel_radius_m, rel=0.01)
    totals = np.array([true.total_ratio(g) for g in range(1, 7)])
    assert np.allclose(np.array(spec.gear_ratios), totals, rtol=0.01)
    assert spec.efficiency == pytest.approx(true.efficiency, abs=0.01)
    assert spec.brake_max_deceleration_mps2 == pytest.approx(true.brake_max_deceleration_mps2, rel=0.02)
    assert spec.shift_time_s == pytest.approx(true.shift_time_s, abs=0.1)
    assert spec.launch_gear_max == true.launch_gear_max == 2  # found by trying launches
    assert spec.idle_speed_radps == pytest.approx(true.idle_speed_radps, rel=1e-6)
    assert spec.governor_speed_radps == pytest.approx(true.governor_speed_radps, rel=0.01)
    w = np.linspace(1.1 * true.idle_speed_radps, 0.95 * true.governor_speed_radps, 30)
    full_err = max(abs(spec.full_load(x) - true.full_load(x)) for x in w)
    assert full_err < 0.03 * 956  # within 3 % of the peak torque
    rng = np.random.default_rng(0)
    pts = [(x, rng.uniform(0.1, 0.9) * true.full_load(x)) for x in rng.uniform(80, 240, 300)]
    fuel_err = np.sqrt(np.mean([(spec.fuel_map(x, t) - true.fuel_map(x, t)) ** 2 for x, t in pts]))
    assert fuel_err < 0.2  # g/s RMS over the part-load region (max fuel 9.7 g/s)
    assert 0 < result.margin_mps2 < 3.0


def test_spec_round_trips_through_yaml(result, tmp_path):
    out = tmp_path / "oem.yaml"
    save_vehicle_spec(result.spec, out, result.grids, {"note": "test"})
    back = load_vehicle_spec(out)
    assert back.gear_ratios == pytest.approx(result.spec.gear_ratios)
    assert back.launch_gear_max == result.spec.launch_gear_max
    assert back.fuel_map(150.0, 300.0) == pytest.approx(result.spec.fuel_map(150.0, 300.0))
    assert (tmp_path / "oem_maps.json").exists()


def test_bad_vehicle_spec_names_key(tmp_path):
    from ecoassist.errors import ConfigError

    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nmass_kg: 7500\nmass_range_kg: [5000, 10000]\nwheel_radius_m: -1\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: .*wheel_radius_m"):
        load_vehicle_spec(p)


def test_distracted_driver_on_the_oem_fmu_with_the_robust_ecbf(result, oem_fmu):
    """With the identified nominal model and its residual as the margin, the filter keeps the
    distracted driver clear on the foreign FMU; without any filter the same driver collides."""
    from ecoassist.safety import BrakingRow, EcbfDesign, EcbfFilter
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.controllers import BaselineController
    from ecoassist.world.episode import run_episode
    from ecoassist.world.scenario import scenario

    spec = result.spec
    sc = scenario("distracted", initial_gap_m=150.0)
    with FmuPlant(oem_fmu[0], OEM_DEMO_MAP) as plant:
        unfiltered = run_episode(CarFollowingWorld(plant, spec), BaselineController(spec, 4.0), sc).metrics
        robust = EcbfFilter(spec, EcbfDesign(margin_mps2=result.margin_mps2, braking=BrakingRow(3.5)))
        filtered = run_episode(CarFollowingWorld(plant, spec, safety_filter=robust), BaselineController(spec, 4.0),
                               sc).metrics
    assert unfiltered["collisions"] == 1
    assert filtered["collisions"] == 0 and filtered["z_min"] >= 2.0 - 1e-6


def test_samples_are_the_records_by_signal_name():
    from ecoassist.plant import PlantOutputs
    from ecoassist.vehicle.identify import _samples

    fields = PlantOutputs._fields
    records = [PlantOutputs(*(float(10 * k + i) for i in range(len(fields))))._replace(wheel_torque=None)
               for k in range(3)]
    s = _samples(records)
    assert s.dtype.names == fields and len(s) == 3
    assert list(s["engine_speed"]) == [r.engine_speed for r in records]
    assert np.isnan(s["wheel_torque"]).all()  # absent
