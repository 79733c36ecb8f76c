"""Identification of a black-box FMU through its signal map recovers the true parameters: the oem_demo
variant (other names, units, 6 gears, torque lag, no FMU state, no declared axle ratio or air density)
the box_demo variant (other names and units again, 10 gears, a 0.45 s lag both ways: no brake blending,
declared axle ratio and air density) and the built-in truck (which declares them), every figure within the tolerances of
ecoassist/vehicle/comparison.py."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.errors import SignalMapError
from ecoassist.fmu.builder import ensure_fmu, variant_fmu, variant_options
from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.models.signal_maps import BOX_DEMO_MAP, OEM_DEMO_MAP
from ecoassist.plant import FmuPlant
from ecoassist.safety.design import PAPER_ECBF
from ecoassist.safety.qp import FilterEquations
from ecoassist.vehicle.comparison import compare, table
from ecoassist.vehicle.files import load_vehicle_spec, save_vehicle_spec
from ecoassist.vehicle.identify import TOTALS_ONLY, identify
from ecoassist.vehicle.spec import VehicleSpec


@pytest.fixture(scope="module")
def oem_fmu():
    params, _ = variant_options("oem_demo")
    return variant_fmu("oem_demo").path, VehicleSpec.from_parameters(params)


@pytest.fixture(scope="module")
def result(oem_fmu):
    with FmuPlant(oem_fmu[0], OEM_DEMO_MAP) as plant:
        assert plant.info.n_gears == 6 and plant.info.reset_strategy == "reset"
        return identify(plant)  # at the FMU's own mass


@pytest.fixture(scope="module")
def box_fmu():
    params, _ = variant_options("box_demo")
    return variant_fmu("box_demo").path, VehicleSpec.from_parameters(params)


@pytest.fixture(scope="module")
def truck_result(truck_fmu):
    with FmuPlant(truck_fmu) as plant:
        return identify(plant)


def test_identification_recovers_the_true_parameters(result, oem_fmu):
    true, spec = oem_fmu[1], result.spec
    rows = compare(result, true)
    print(f"\noem_demo:\n{table(rows)}")
    assert [r.figure for r in rows if not r.ok] == [], table(rows)
    assert spec.idle_speed_radps == pytest.approx(true.idle_speed_radps, rel=1e-6)
    assert spec.launch_gear_max == true.launch_gear_max == 2  # found by trying launches
    # the engine's 0.3 s lag, within 10 %; released torque falls at once (the brakes blend), so the filter's
    # model is lag-free and its one-sided margin far below the former two-sided, lag-free estimate
    assert spec.torque_lag.time_constant_s == pytest.approx(0.3, rel=0.10) and spec.torque_lag.r2 > 0.99
    assert spec.torque_lag.release_time_constant_s == 0.0 and spec.torque_lag.dead_time_s < 0.02
    assert 0 <= result.margin_mps2 < 0.5 * result.margin_former_mps2


def test_the_second_variant_is_recovered_through_its_own_names_and_units(box_fmu):
    """box_demo: mph, miles, 1/min, g/h, degrees, a slower lag (0.45 s), a lighter truck with a declared
    mass range. The motoring curve is held to 3 % (not 2 %): the lag's fall onto the curve costs the
    sweeps the top ~9 % of the speed range, which the curve's end line then extends (2.2 % at 2560 rpm)."""
    true = box_fmu[1]
    with FmuPlant(box_fmu[0], BOX_DEMO_MAP) as plant:
        assert plant.info.n_gears == 10
        r = identify(plant)
    rows = compare(r, true)
    print(f"\nbox_demo:\n{table(rows)}")
    assert [x.figure for x in rows if not x.ok and x.figure != "motoring curve (of its value)"] == [], table(rows)
    assert next(x for x in rows if x.figure == "motoring curve (of its value)").error <= 0.03, table(rows)
    assert {x.figure for x in rows} >= {"final drive ratio", "gearbox ratio, gear 10", "governor speed"}
    assert r.spec.mass_kg == 6500.0 and r.spec.final_drive_ratio == 4.11 and r.spec.air_density_kgpm3 == 1.2
    # no brake blending (engine.brake_blending: false): the torque falls with the 0.45 s lag too, so the
    # release lag is identified (the comparison's "torque lag, falling" row holds it to 10 % as well) and
    # the ECBF of the identified spec is the relative-degree-3 one
    assert r.spec.torque_lag.release_time_constant_s == pytest.approx(0.45, rel=0.10), r.spec.torque_lag
    assert true.torque_lag.release_time_constant_s == 0.45
    eq = FilterEquations.of(r.spec, PAPER_ECBF)
    assert eq.lagged and eq.gap_row.relative_degree == 3
    assert 0 <= r.margin_mps2 < 0.5 * r.margin_former_mps2  # the margin of the lagged model's residual


def test_the_built_in_truck_is_recovered_with_its_declared_axle_and_air_density(truck_result, paper_params):
    true = VehicleSpec.from_parameters(paper_params)
    rows = compare(truck_result, true)
    print(f"\nbuilt-in truck (paper):\n{table(rows)}")
    assert [r.figure for r in rows if not r.ok] == [], table(rows)
    assert {r.figure for r in rows} >= {"final drive ratio", "gearbox ratio, gear 10"}
    assert truck_result.spec.final_drive_ratio == true.final_drive_ratio  # declared, not measured
    assert not truck_result.spec.torque_lag.lagged  # no lag: identification says none, not a fitted figure
    assert truck_result.sources == {"mass_kg": "the FMU's vehicle_mass parameter",
                                    "air_density_kgpm3": "the FMU's air_density parameter",
                                    "final_drive_ratio": "the FMU's final_drive_ratio parameter"}


def test_without_a_declared_axle_the_totals_are_the_gear_ratios(result, oem_fmu):
    """Speeds give the products of gearbox and axle only; the oem_demo map declares no axle ratio."""
    true = oem_fmu[1]
    assert result.sources["final_drive_ratio"] == TOTALS_ONLY and result.spec.final_drive_ratio == 1.0
    assert np.allclose(result.spec.gear_ratios, [true.total_ratio(g) for g in range(1, 7)], rtol=0.01)
    assert "final drive ratio" not in {r.figure for r in compare(result, true)}


def test_the_governor_is_the_steady_state_and_does_not_move_with_the_mass(oem_fmu):
    from ecoassist.vehicle.identify import _governor, _Recorder

    with FmuPlant(oem_fmu[0], OEM_DEMO_MAP) as plant:
        light, heavy = (_governor(_Recorder(plant, m, 9.81)).value for m in (5000.0, 10000.0))
    true_rpm = oem_fmu[1].governor_speed_radps / RPM_TO_RADPS
    assert light == pytest.approx(true_rpm, rel=0.02) and heavy == pytest.approx(true_rpm, rel=0.02)
    assert heavy == pytest.approx(light, rel=0.002)


def test_a_lagging_engine_overshoot_is_waited_out():
    """A third-party engine whose torque lag overshoots the governor by a quarter: the steady value is the
    governor, not the peak."""
    from ecoassist.vehicle.identify import steady_value

    t = np.arange(0, 30, 0.1)
    rpm = np.where(t < 1, 600 + 2617 * t, 2600 + 617 * np.exp(-(t - 1) / 2.0) * np.cos(t - 1))
    assert rpm.max() == pytest.approx(3217)
    steady = steady_value(rpm, 30, 0.002)
    assert steady is not None and steady.value == pytest.approx(2600, rel=0.002)
    assert steady_value(rpm[:40], 30, 0.002) is None  # still ringing


def test_the_air_density_comes_from_the_fmu_or_the_caller(tmp_path, paper_params):
    """An FMU computing its drag with 1.2 kg/m3: read from its parameter, C_d·A comes out right; told 1.225
    instead, C_d·A takes the 2 %."""
    from ecoassist.fmu.builder import FmuOptions

    params = paper_params.model_copy(update={"vehicle": paper_params.vehicle.model_copy(
        update={"air_density_kgpm3": 1.2})})
    fmu = ensure_fmu(params, tmp_path / "rho_1.2.fmu", FmuOptions()).path
    cda = params.vehicle.frontal_area_m2 * params.vehicle.drag_coefficient
    with FmuPlant(fmu) as plant:
        assert plant.info.parameters["air_density"] == 1.2
        declared, told = identify(plant), identify(plant, air_density=1.225)
    assert declared.spec.air_density_kgpm3 == 1.2 and told.sources["air_density_kgpm3"] == "given"
    assert declared.spec.frontal_area_m2 == pytest.approx(cda, rel=0.005)
    assert told.spec.frontal_area_m2 == pytest.approx(cda * 1.2 / 1.225, rel=0.005)


def test_the_mass_is_the_fmus_unless_given_and_needed_when_unmapped(result, oem_fmu, tmp_path):
    assert result.spec.mass_kg == 7500.0 and result.sources["mass_kg"] == "the FMU's vehicle_mass parameter"
    lines = [x for x in OEM_DEMO_MAP.read_text().splitlines() if not x.lstrip().startswith("vehicle_mass:")]
    no_mass = tmp_path / "no_mass.yaml"
    no_mass.write_text("\n".join(lines) + "\n")
    with FmuPlant(oem_fmu[0], no_mass) as plant:
        with pytest.raises(SignalMapError, match=r"no_mass\.yaml: the vehicle mass is not mapped .*identify --mass"):
            identify(plant)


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
