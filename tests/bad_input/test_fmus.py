"""Bad FMUs and signal maps through the CLI: one line naming the file (and signal or call) and the
problem, a non-zero exit, no traceback, nothing written beside the inputs, and no extraction
directory left in the temp dir."""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import pytest

from tests.bad_input.harness import check_refusal, expect_clean_refusal, run_cli_subprocess
from tests.fixtures.fmus import VARIABLES, make_fmu

BASE = """signals:
  wheel_torque_request: {variable: wheel_torque_request, unit: N.m}
  gear_request: gear_request
  vehicle_speed: vehicle_speed
  fuel_rate: {variable: fuel_rate, unit: g/s}
  gear: gear
"""


@pytest.fixture
def inputs(tmp_path, private_tmp) -> Path:
    """A directory for the bad inputs (beside the private temp dir that must stay empty)."""
    d = tmp_path / "in"
    d.mkdir()
    return d


def _map(d: Path, text: str | bytes, name: str = "map.yaml") -> Path:
    p = d / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def _check(d: Path, fmu: Path, m: Path | None, capsys, names, expect_rc=2) -> str:
    argv = ["check-fmu", str(fmu), "--json", str(d.parent / "report.json")] + (["--map", str(m)] if m else [])
    return expect_clean_refusal(argv, capsys, names=names, watch=[d], expect_rc=expect_rc)


# -- signal maps -------------------------------------------------------------------------------------


def test_two_inputs_on_one_variable(inputs, capsys):
    """An FMU that declares no units: nothing but the map's duplicate tells the mistake."""
    fmu = make_fmu(inputs, "unitless", variables=VARIABLES.replace(' unit="N.m"', "").replace(' unit="rad"', ""))
    m = _map(inputs, BASE.replace("{variable: wheel_torque_request, unit: N.m}", "wheel_torque_request")
             + "  road_grade: wheel_torque_request\n")
    _check(inputs, fmu, m, capsys, ["map.yaml", "signals wheel_torque_request and road_grade both map to FMU "
                                    "variable 'wheel_torque_request'"])


def test_two_outputs_on_one_variable(inputs, capsys, truck_fmu):
    m = _map(inputs, "signals:\n" + "".join(f"  {n}: {n}\n" for n in (
        "wheel_torque_request", "gear_request", "vehicle_speed", "fuel_rate", "gear", "engine_torque"))
             + "  engine_max_torque: engine_torque\n")
    _check(inputs, truck_fmu, m, capsys, [truck_fmu.name, "map.yaml", "signals engine_torque and engine_max_torque "
                                          "both map to FMU variable 'engine_torque'"])


def test_two_mapped_signals_on_aliased_variables(inputs, capsys):
    """fuel_rate given the valueReference of vehicle_speed: one value read as two signals."""
    fmu = make_fmu(inputs, "alias", variables=VARIABLES.replace('name="fuel_rate" valueReference="3"',
                                                                  'name="fuel_rate" valueReference="2"'))
    _check(inputs, fmu, _map(inputs, BASE), capsys,
           ["alias.fmu", "vehicle_speed", "fuel_rate", "share Real valueReference 2"])


def test_an_input_aliased_with_a_parameter_is_reported(inputs, capsys):
    """Not mapped, so the plant is not ambiguous, but check-fmu reports it (and fails)."""
    from ecoassist.pipelines.cli import main

    fmu = make_fmu(inputs, "alias_in", variables=VARIABLES.replace('name="road_grade" valueReference="1"',
                                                                    'name="road_grade" valueReference="0"'))
    assert main(["check-fmu", str(fmu), "--map", str(_map(inputs, BASE)), "--json", str(inputs.parent / "r.json")]) == 1
    out = capsys.readouterr().out
    assert ("alias_in.fmu: Real valueReference 0 is shared by 'wheel_torque_request' (input), 'road_grade' (input)"
            in out)


@pytest.mark.parametrize("body, names", [
    ("signals: [vehicle_speed, gear]\n", ["map.yaml", "signals: expected a mapping"]),
    ("- just\n- a list\n", ["map.yaml", "expected a mapping with a 'signals' key"]),
    ("signals:\n  vehicle_speed: {variable: v\n", ["map.yaml", "not valid YAML"]),
    (b"signals:\n  vehicle_speed: \xff\xfe\n", ["map.yaml", "not UTF-8"]),
    (BASE.replace("  gear: gear\n", ""), ["map.yaml", "required signal 'gear' is not mapped"]),
    (BASE + "  distance: {variable: odo}\n", ["map.yaml", "distance -> 'odo': no such variable"]),
    (BASE + "  road_grade: {variable: vehicle_speed}\n", ["map.yaml", "road_grade -> vehicle_speed: causality is "
                                                          "'output', 'input' is needed"]),
])
def test_bad_maps(inputs, capsys, body, names):
    fmu = make_fmu(inputs, "ok")
    _check(inputs, fmu, _map(inputs, body), capsys, names)


def test_a_unit_mismatch_refused_by_identify(inputs, capsys):
    fmu = make_fmu(inputs, "ok")
    m = _map(inputs, BASE.replace("vehicle_speed: vehicle_speed",
                                  "vehicle_speed: {variable: vehicle_speed, unit: km/h}"))
    out = inputs.parent / "out"
    expect_clean_refusal(["identify", "--fmu", str(fmu), "--map", str(m), "-o", str(out / "spec.yaml")], capsys,
                         names=["ok.fmu", "map.yaml", "vehicle_speed", "declares unit 'm/s', the map says 'km/h'"],
                         watch=[inputs, out])


def test_identify_on_a_map_without_the_engine(inputs, capsys):
    """The faulty FMU has no engine: identify says what it needs before running any experiment."""
    fmu = make_fmu(inputs, "ok")
    out = inputs.parent / "out"
    expect_clean_refusal(["identify", "--fmu", str(fmu), "--map", str(_map(inputs, BASE)), "-o", str(out / "s.yaml")],
                         capsys, names=["map.yaml", "identification needs engine_speed, engine_torque"],
                         watch=[inputs, out])


# -- FMU files ---------------------------------------------------------------------------------------


def _zip(d: Path, name: str, members: dict[str, bytes]) -> Path:
    p = d / name
    with zipfile.ZipFile(p, "w") as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    return p


@pytest.mark.parametrize("make, names", [
    (lambda d: _map(d, b"", "empty.fmu"), ["empty.fmu", "not an FMU (not a zip archive)"]),
    (lambda d: _zip(d, "nomd.fmu", {"readme.txt": b"x"}), ["nomd.fmu", "no modelDescription.xml"]),
    (lambda d: _zip(d, "badxml.fmu", {"modelDescription.xml": b"<fmiModelDescription"}),
     ["badxml.fmu", "not valid XML"]),
    (lambda d: (d / "dir.fmu").mkdir() or d / "dir.fmu", ["dir.fmu", "not a file"]),
])
def test_files_that_are_no_fmu(inputs, capsys, make, names):
    _check(inputs, make(inputs), None, capsys, names)


def test_a_truncated_fmu(inputs, capsys):
    fmu = make_fmu(inputs, "whole")
    data = fmu.read_bytes()
    cut = inputs / "cut.fmu"
    cut.write_bytes(data[: len(data) // 2] + data[-22:])  # the end record survives, the members do not
    fmu.unlink()
    _check(inputs, cut, None, capsys, ["cut.fmu"])


# -- FMUs that fail at run time -----------------------------------------------------------------------


@pytest.mark.parametrize("mode, names", [
    (4, ["fault4.fmu", "crashed (SIGSEGV) in fmi2DoStep at t=0.200 s", "'instantiate and reset self-test' check"]),
    (5, ["fault5.fmu", "crashed (SIGABRT) in fmi2Instantiate at t=0.000 s"]),
    (3, ["fault3.fmu", "non-finite output(s) fuel_rate=nan at t=0.300 s"]),
    (1, ["fault1.fmu", "step at t=0.200 s", "returned error"]),
])
def test_an_fmu_that_crashes_or_fails(inputs, capsys, mode, names):
    fmu = make_fmu(inputs, f"fault{mode}", fault_mode=mode)
    _check(inputs, fmu, _map(inputs, BASE), capsys, names)
    if mode in (4, 5):  # the report says which check crashed
        import json

        report = json.loads((inputs.parent / "report.json").read_text())
        assert not report["passed"] and report["crash"] and report["checks"][-1]["passed"] is False


def test_an_fmu_that_hangs_is_killed(inputs, capsys, monkeypatch):
    import ecoassist.plant.check as check

    monkeypatch.setattr(check, "CHILD_TIMEOUT_S", 3.0)
    fmu = make_fmu(inputs, "fault6", fault_mode=6)
    _check(inputs, fmu, _map(inputs, BASE), capsys, ["fault6.fmu", "did not return within 3 s (killed) in fmi2DoStep "
                                                     "at t=0.200 s"])


def test_a_segfault_is_one_line_from_the_real_process(inputs):
    fmu = make_fmu(inputs, "fault4", fault_mode=4)
    p = run_cli_subprocess(["check-fmu", str(fmu), "--map", str(_map(inputs, BASE)), "--json",
                            str(inputs.parent / "r.json")], timeout=60, env={"TMPDIR": str(tempfile.tempdir)})
    check_refusal(p.returncode, p.stdout, p.stderr, ["fault4.fmu", "SIGSEGV", "fmi2DoStep", "t=0.200 s"], 2)


def test_check_fmu_and_failed_opens_leave_no_temp_dir(inputs, capsys):
    """A passing check, a check of an FMU that fails, and FmuPlant opens that fail after extraction."""
    from ecoassist.errors import EcoAssistError
    from ecoassist.pipelines.cli import main
    from ecoassist.plant import FmuPlant

    ok = make_fmu(inputs, "ok")
    m = _map(inputs, BASE)
    assert main(["check-fmu", str(ok), "--map", str(m), "--json", str(inputs.parent / "r.json")]) == 0
    for bad_map in (BASE.replace("  gear: gear\n", ""), BASE + "  distance: odo\n"):
        with pytest.raises(EcoAssistError):
            FmuPlant(ok, _map(inputs, bad_map, "bad.yaml"))
    with pytest.raises(EcoAssistError):
        FmuPlant(make_fmu(inputs, "fault1", fault_mode=1), m)  # fails in the reset self-test
    # the fixture's teardown asserts the private temp dir is empty
