"""What the assistant FMU and the exporter refuse, each with one message naming the file and the problem;
and the one FMI leniency, the plant runtime's (an identical fmi2SetupExperiment repeated in initialization
mode, for libcosim)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from ecoassist.deploy.check import synthetic_drive
from ecoassist.deploy.design import AssistantDesign
from ecoassist.deploy.package import export_fmu
from ecoassist.deploy.runner import AssistantFmu
from ecoassist.errors import ConfigError, FmuError
from ecoassist.models.parameters import load_parameters
from ecoassist.pipelines.cli import main
from ecoassist.safety.design import PAPER_ECBF
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import PolicyAdapter
from tests.deploy.policies import driving_agent


@pytest.fixture(scope="module")
def plain_fmu(tmp_path_factory) -> Path:
    spec = VehicleSpec.from_parameters(load_parameters("paper"))
    adapter = PolicyAdapter(spec, 350.0, 5, "plain")
    design = AssistantDesign.of(adapter, driving_agent(adapter).learner.actor, PAPER_ECBF, 0.1)
    return export_fmu(design, tmp_path_factory.mktemp("plain") / "plain.fmu").path


def test_a_non_finite_input_fails_the_step_naming_it(plain_fmu):
    x = synthetic_drive(10, 3)
    with AssistantFmu(plain_fmu) as fmu:
        fmu.reset()
        fmu.step(x[0])
        bad = x[1].__class__(**{**x[1].__dict__, "ego_speed": math.nan})
        with pytest.raises(FmuError, match=r"plain\.fmu: fmi2DoStep at t = 0\.100 s failed: .*ego_speed = nan"):
            fmu.step(bad)


def test_a_gear_out_of_range_fails_the_step(plain_fmu):
    x = synthetic_drive(10, 1)[0]
    with AssistantFmu(plain_fmu) as fmu:
        fmu.reset()
        with pytest.raises(FmuError, match=r"input gear = 11 is not usable"):
            fmu.step(x.__class__(**{**x.__dict__, "gear": 11}))


def _slave(path: Path, tmp_path: Path) -> FMU2Slave:
    import zipfile

    md = read_model_description(str(path))
    with zipfile.ZipFile(path) as zf:
        zf.extractall(tmp_path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(tmp_path), modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    return s


def test_setup_experiment_again_before_the_first_step_is_accepted_after_it_refused(plain_fmu, tmp_path):
    s = _slave(plain_fmu, tmp_path)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.setupExperiment(startTime=1.0)  # another experiment than the one being initialized
    s.setupExperiment(startTime=0.0)  # what libcosim does when a start value is set
    s.exitInitializationMode()
    s.doStep(0.0, 0.1)
    with pytest.raises(FMICallException):
        s.setupExperiment(startTime=0.0)
    with pytest.raises(FMICallException):
        s.doStep(0.1, 0.05)  # the hold and the dwell count plant steps: no other step size
    with pytest.raises(FMICallException):
        s.doStep(0.1, 0.2)  # not even a multiple of it
    s.freeInstance()


def test_the_initial_outputs_are_readable_in_initialization_mode(plain_fmu, tmp_path):
    md = read_model_description(str(plain_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = _slave(plain_fmu, tmp_path)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setInteger([vr["gear"]], [3])
    s.setBoolean([vr["lead_visible"]], [True])
    assert s.getInteger([vr["gear_request"]]) == [3]  # the engaged gear until the first step
    torque, h = s.getReal([vr["wheel_torque_request"], vr["h"]])
    assert torque == 0.0 and math.isnan(h) and s.getBoolean([vr["intervened"]]) == [False]
    with pytest.raises(FMICallException):
        s.setBoolean([vr["intervened"]], [True])  # an output
    s.freeInstance()


def test_export_without_a_config_names_the_policy(tmp_path, capsys):
    policy = tmp_path / "seed0.pt"
    policy.write_bytes(b"PK\x03\x04")
    assert main(["export-controller", "--policy", str(policy), "-o", str(tmp_path / "a.fmu")]) == 2
    err = capsys.readouterr().err
    assert "seed0.pt: no config.yaml beside it or in its run directory" in err and not (tmp_path / "a.fmu").exists()


def test_an_assistant_for_another_gearbox_is_refused_by_the_world(plain_fmu):
    from ecoassist.deploy.controller import FmuController

    oem = VehicleSpec.from_parameters(load_parameters("oem_demo"))
    with pytest.raises(ConfigError, match=r"plain\.fmu: an assistant for 10 gears, but the plant's vehicle has 6"):
        FmuController(plain_fmu, spec=oem)
