"""The exported FMU's sources/ is all a customer needs: gcc as C99 with every warning an error builds
the files its modelDescription lists into a binary that steps exactly like the shipped one."""

from __future__ import annotations

import shutil
import struct
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from ecoassist.deploy.check import synthetic_drive
from ecoassist.deploy.design import AssistantDesign
from ecoassist.deploy.package import export_fmu
from ecoassist.deploy.runner import AssistantFmu
from ecoassist.models.parameters import load_parameters
from ecoassist.safety.design import PAPER_ECBF
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import PolicyAdapter
from tests.deploy.policies import driving_agent

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-ffp-contract=off")


def _bits(path: Path, n: int = 300) -> list[tuple]:
    with AssistantFmu(path) as fmu:
        fmu.reset()
        outs = [fmu.step(x) for x in synthetic_drive(10, n)]
    return [(struct.pack("<ddd", o.wheel_torque_request, o.wheel_torque_proposed, o.h), o.gear_request,
             o.intervened, o.infeasible) for o in outs]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")
def test_the_fmu_rebuilds_from_its_own_sources(tmp_path):
    spec = VehicleSpec.from_parameters(load_parameters("paper"))
    adapter = PolicyAdapter(spec, 350.0, 5, "residual", 0.2, 4.0, 0.1)
    design = AssistantDesign.of(adapter, driving_agent(adapter).learner.actor, PAPER_ECBF, 0.1)
    shipped = export_fmu(design, tmp_path / "shipped.fmu").path
    tree = tmp_path / "tree"
    with zipfile.ZipFile(shipped) as zf:
        zf.extractall(tree)
    md = read_model_description(str(shipped))
    listed = [f.get("name") for f in ET.parse(tree / "modelDescription.xml").iterfind("CoSimulation/SourceFiles/File")]
    assert "fmi2_cosim.c" in listed and "assistant.c" in listed
    so = tree / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    so.unlink()
    src = tree / "sources"
    proc = subprocess.run(["gcc", *STRICT, "-shared", "-fPIC", "-I", str(src), *(str(src / f) for f in listed),
                           "-o", str(so), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for p in sorted(tree.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(tree).as_posix())
    first = _bits(shipped)
    assert any(row[2] for row in first)  # the drive reached the ECBF
    assert _bits(rebuilt) == first
