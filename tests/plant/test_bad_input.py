"""Bad input gives one clear error naming the file and the problem; the CLI exits non-zero."""

from __future__ import annotations

import zipfile

import pytest

from ecoassist.errors import FmuError, PlantError, SignalMapError
from ecoassist.pipelines.cli import main
from ecoassist.plant import FmuPlant, SignalMap
from tests.fixtures.fmus import make_fmu


def test_a_file_that_is_not_a_zip(tmp_path):
    bad = tmp_path / "notzip.fmu"
    bad.write_text("hello")
    with pytest.raises(FmuError, match=r"notzip\.fmu: not an FMU \(not a zip archive\)"):
        FmuPlant(bad)
    assert main(["check-fmu", str(bad)]) == 2


def test_a_zip_with_a_parent_member_is_refused_before_extraction(tmp_path, monkeypatch):
    evil = make_fmu(tmp_path, "evil", extra_members={"../escape.txt": b"x"})
    monkeypatch.chdir(tmp_path / "..")
    with pytest.raises(FmuError, match=r"evil\.fmu: unsafe member '\.\./escape\.txt'.*refused before extraction"):
        FmuPlant(evil)
    import tempfile
    from pathlib import Path

    assert not (Path(tempfile.gettempdir()) / "escape.txt").exists()


@pytest.mark.parametrize("version", ["1.0", "3.0"])
def test_other_fmi_versions(tmp_path, version):
    fmu = make_fmu(tmp_path, f"v{version}", version=version)
    with pytest.raises(FmuError, match=rf"FMI {version} is not supported"):
        FmuPlant(fmu)


def test_model_exchange_only(tmp_path):
    fmu = make_fmu(tmp_path, "me", interface="ModelExchange")
    with pytest.raises(FmuError, match=r"me\.fmu: the FMU offers model exchange only; co-simulation is needed"):
        FmuPlant(fmu)
    assert main(["check-fmu", str(fmu)]) == 2


def _map(tmp_path, body: str):
    p = tmp_path / "map.yaml"
    p.write_text("signals:\n" + body)
    return p


BASE = """  wheel_torque_request: {variable: wheel_torque_request, unit: N.m}
  gear_request: gear_request
  fuel_rate: {variable: fuel_rate, unit: g/s}
  gear: gear
"""


@pytest.mark.parametrize(
    "line, message",
    [
        ("  vehicle_speed: {variable: v_missing}\n", r"vehicle_speed -> 'v_missing': no such variable in the FMU"),
        ("  vehicle_speed: {variable: road_grade}\n", r"vehicle_speed -> road_grade: causality is 'input'"),
        ("  vehicle_speed: {variable: gear}\n", r"vehicle_speed -> gear: type is Integer, Real is needed"),
        ("  vehicle_speed: {variable: vehicle_speed, unit: km/h}\n",
         r"vehicle_speed -> vehicle_speed: the FMU declares unit 'm/s', the map says 'km/h'"),
        ("  vehicle_speed: {variable: vehicle_speed, unit: km/h, factor: 3.6}\n", r"inconsistent units"),
    ],
)
def test_signal_map_errors_name_the_file_and_signal(tmp_path, line, message):
    fmu = make_fmu(tmp_path, "ok")
    m = _map(tmp_path, BASE + line)
    with pytest.raises(SignalMapError, match=message) as info:
        FmuPlant(fmu, m)
    assert "map.yaml" in str(info.value)
    if "inconsistent" not in message:  # a unit conversion is checked when the map is read, before the FMU
        assert "ok.fmu" in str(info.value)
    assert main(["check-fmu", str(fmu), "--map", str(m)]) == 2


def test_map_missing_a_required_signal(tmp_path):
    fmu = make_fmu(tmp_path, "ok")
    m = _map(tmp_path, BASE.replace("  gear: gear\n", "") + "  vehicle_speed: vehicle_speed\n")
    with pytest.raises(SignalMapError, match="required signal 'gear' is not mapped"):
        FmuPlant(fmu, m)


def test_map_with_unknown_signal_or_key(tmp_path):
    with pytest.raises(SignalMapError, match=r"signals\.speedo: unknown canonical signal"):
        SignalMap.load(_map(tmp_path, "  speedo: v\n"))
    with pytest.raises(SignalMapError, match=r"signals\.vehicle_speed: unknown key\(s\) \['scale'\]"):
        SignalMap.load(_map(tmp_path, "  vehicle_speed: {variable: v, scale: 2}\n"))


def _faulty_plant(tmp_path, mode):
    fmu = make_fmu(tmp_path, f"fault{mode}", fault_mode=mode)
    return FmuPlant(fmu, _map(tmp_path, BASE + "  vehicle_speed: vehicle_speed\n"), reset_strategy="reinstantiate")


@pytest.mark.parametrize("mode, status", [(1, "error"), (2, "discard")])
def test_do_step_error_or_discard(tmp_path, mode, status):
    plant = _faulty_plant(tmp_path, mode)
    plant.step(100.0, 1)
    plant.step(100.0, 1)
    with pytest.raises(PlantError, match=rf"fault{mode}\.fmu: step at t=0\.200 s .* returned {status}"):
        plant.step(100.0, 1)
    plant.close()


def test_nan_outputs(tmp_path):
    plant = _faulty_plant(tmp_path, 3)
    plant.step(100.0, 1)
    plant.step(100.0, 1)
    with pytest.raises(PlantError, match=r"fault3\.fmu: non-finite output\(s\) fuel_rate=nan at t=0\.300 s"):
        plant.step(100.0, 1)
    plant.close()


def test_faulty_fmu_with_auto_reset_fails_at_construction_clearly(tmp_path):
    fmu = make_fmu(tmp_path, "fault1", fault_mode=1)
    with pytest.raises(PlantError, match=r"fault1\.fmu: step at t=0\.200 s"):
        FmuPlant(fmu, _map(tmp_path, BASE + "  vehicle_speed: vehicle_speed\n"))


def test_truck_fmu_refuses_wrong_step_and_nan_input(truck_fmu):
    with pytest.raises(PlantError, match=r"communication step 0\.033 s is not a positive multiple of the integ"):
        FmuPlant(truck_fmu, step_size=0.033)
    with FmuPlant(truck_fmu) as plant:
        with pytest.raises(PlantError, match=r"non-finite input: wheel_torque_request=nan"):
            plant.step(float("nan"), 1)
        with pytest.raises(PlantError, match=r"gear_request=11 is outside \[1, 10\]"):
            plant.step(0.0, 11)


def test_zip_without_model_description(tmp_path):
    p = tmp_path / "empty.fmu"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("readme.txt", "x")
    with pytest.raises(FmuError, match=r"empty\.fmu: no modelDescription\.xml"):
        FmuPlant(p)
