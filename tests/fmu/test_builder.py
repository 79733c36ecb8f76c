"""The builder: a valid FMI 2.0 co-simulation FMU that fmpy validates, simulates and rebuilds."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from ecoassist.fmu.builder import FmuOptions, build_fmu, compute_guid
from ecoassist.models.parameters import load_parameters
from ecoassist.models.variables import truck_variables
from ecoassist.world.cycles import load_cycle


def test_validate_fmu_finds_no_problem(truck_fmu):
    assert validate_fmu(str(truck_fmu)) == []


def test_model_description_has_units_starts_and_structure(truck_fmu, paper_params):
    md = read_model_description(str(truck_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
    by = {v.name: v for v in md.modelVariables}
    assert by["vehicle_speed"].unit == "m/s" and by["vehicle_speed"].causality == "output"
    assert by["wheel_torque_request"].causality == "input" and by["wheel_torque_request"].unit == "N.m"
    assert by["vehicle_mass"].variability == "tunable" and float(by["vehicle_mass"].start) == 7500.0
    assert by["drag_coefficient"].start == "0.08" or float(by["drag_coefficient"].start) == 0.08
    assert by["gear_request"].type == "Integer" and by["gear_request"].max == "10"
    outputs = [u.variable.name for u in md.outputs]
    assert set(outputs) >= {"vehicle_speed", "fuel_rate", "gear", "shift_in_progress", "engine_max_torque"}
    with zipfile.ZipFile(truck_fmu) as zf:
        names = zf.namelist()
    assert "sources/truck_casadi.c" in names and "sources/fmi2_cosim.c" in names
    assert any(n.startswith("binaries/linux64/") for n in names)


def test_guid_is_a_hash_of_model_and_parameters(paper_params):
    realistic = load_parameters("realistic")
    g_paper = compute_guid(paper_params, truck_variables(paper_params), FmuOptions())
    assert g_paper == compute_guid(paper_params, truck_variables(paper_params), FmuOptions())
    assert g_paper != compute_guid(realistic, truck_variables(realistic), FmuOptions())


def test_build_is_reproducible_and_atomic(tmp_path, paper_params, truck_fmu):
    out = tmp_path / "again.fmu"
    result = build_fmu(paper_params, out)
    assert out.read_bytes() == truck_fmu.read_bytes()
    assert result.guid == read_model_description(str(out)).guid
    assert [p.name for p in tmp_path.iterdir()] == ["again.fmu"]  # no temp files left


def test_fmpy_simulate_fmu_over_ftp75_with_input_table(truck_fmu):
    cyc = load_cycle("ftp75").resample(0.1)
    t = cyc.time_s
    mass, rw = 7500.0, 0.498
    # feed-forward torque from the cycle's acceleration (a plain input table, no feedback)
    acc = np.gradient(cyc.speed_mps, t)
    torque = mass * rw * (acc + 9.81 * 0.015)
    gear = np.clip(1 + (cyc.speed_mps / 2.5).astype(int), 1, 10)
    table = np.array(
        list(zip(t, torque, np.zeros_like(t), gear, strict=True)),
        dtype=[("time", float), ("wheel_torque_request", float), ("road_grade", float), ("gear_request", np.int32)],
    )
    res = simulate_fmu(
        str(truck_fmu), input=table, stop_time=float(t[-1]), step_size=0.1, output_interval=0.1,
        output=["vehicle_speed", "distance", "fuel_mass", "gear"],
    )
    assert len(res) >= 18740
    assert np.isfinite(res["vehicle_speed"]).all() and res["fuel_mass"][-1] > 0
    # fmpy's simulation loop and FmuPlant drive the same FMU to the same result
    from ecoassist.plant import FmuPlant

    with FmuPlant(truck_fmu) as plant:
        for k in range(len(t) - 1):
            o = plant.step(torque[k], int(gear[k]), 0.0)
            assert o.vehicle_speed == res["vehicle_speed"][k + 1]
        assert o.fuel_mass == res["fuel_mass"][len(t) - 1]


@pytest.mark.slow
def test_fmpy_compile_rebuilds_from_sources(tmp_path, truck_fmu):
    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed")
    from fmpy import extract
    from fmpy.build import build_platform_binary

    unzipdir = extract(str(truck_fmu), str(tmp_path / "x"))
    shutil.rmtree(f"{unzipdir}/binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(unzipdir, tmp_path / "build")
    from ecoassist.plant import FmuPlant

    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", unzipdir)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    with FmuPlant(rebuilt) as a, FmuPlant(truck_fmu) as b:
        for _ in range(50):
            va = a.step(3000.0, 1).vehicle_speed
            vb = b.step(3000.0, 1).vehicle_speed
        assert va == pytest.approx(vb, rel=1e-12)
