"""The exported assistant FMU: the shipped paper policy through `ecoassist export-controller`
(validation, -Werror build, reset and determinism checks), then FMU in the loop against the Python
rl_ecbf episode on ARTEMIS Urban (conscientious, 7.5 t); the same for assistants of the 6-gear
oem_demo variant in both policy modes (fresh actors set to drive: see policies.py)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
import torch
from fmpy import read_model_description

from ecoassist.deploy.design import AssistantDesign
from ecoassist.deploy.equivalence import MPG_REL_TOL, open_loop, run_pair
from ecoassist.deploy.interface import value_references, variables
from ecoassist.deploy.package import export_fmu
from ecoassist.fmu.builder import variant_fmu
from ecoassist.models.parameters import load_parameters
from ecoassist.models.signal_maps import OEM_DEMO_MAP
from ecoassist.pipelines.cli import main
from ecoassist.plant import FmuPlant
from ecoassist.safety import EcbfFilter
from ecoassist.safety.design import PAPER_ECBF
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import PolicyAdapter
from ecoassist.world.controllers import PolicyController
from ecoassist.world.reward import RewardConfig
from ecoassist.world.scenario import scenario
from tests.deploy.policies import driving_agent

SHIPPED = Path(__file__).resolve().parents[2] / "pipelines" / "policies" / "paper"
MASS = 7500.0


def _artemis():
    return scenario("conscientious", cycle="artemis_urban", step_s=0.1, mass_kg=MASS, initial_gap_m=20.0)


@pytest.fixture(scope="module")
def shipped_fmu(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "assistant.fmu"
    assert main(["export-controller", "--policy", str(SHIPPED / "seed0.pt"), "-o", str(out), "--onnx"]) == 0
    return out


def test_onnx_asks_for_the_actor_beside_the_fmu(shipped_fmu):
    """`--onnx` without a path writes the same policy's actor as <fmu>.onnx."""
    import hashlib

    from ecoassist.deploy.onnx import actor_metadata

    meta = actor_metadata(shipped_fmu.with_suffix(".onnx"))
    assert meta["ecoassist.policy_sha256"] == hashlib.sha256((SHIPPED / "seed0.pt").read_bytes()).hexdigest()


def _assert_equivalent(eq) -> None:
    assert eq.first_divergence_step is None, eq
    assert eq.steps_python == eq.steps_fmu and eq.collisions_python == eq.collisions_fmu
    for col, tol in eq.tolerances.items():
        assert eq.max_abs_diff[col] <= tol, (col, eq)
    assert eq.mpg_rel_diff <= MPG_REL_TOL and eq.passed


def test_shipped_policy_exports_a_valid_fmu_with_its_sources(shipped_fmu, capsys):
    md = read_model_description(str(shipped_fmu), validate=True)
    with zipfile.ZipFile(shipped_fmu) as zf:
        names = set(zf.namelist())
    assert {"sources/assistant.c", "sources/ecbf.c", "sources/fmi2_cosim.c", "sources/assistant_runtime.c",
            "binaries/linux64/ecoassist_assistant.so"} <= names
    assert md.coSimulation.modelIdentifier == "ecoassist_assistant"
    assert float(md.defaultExperiment.stepSize) == 0.1
    period = next(v for v in md.modelVariables if v.name == "agent_period")
    assert period.causality == "parameter" and int(period.start) == 5  # the trained agent period


def test_interface_is_the_table(shipped_fmu):
    """The modelDescription is the interface table: names, causality, type, unit and value reference."""
    md = read_model_description(str(shipped_fmu))
    table = variables(5, 7500.0, 350.0, 10)
    vrs = value_references(table)
    got = {v.name: (v.causality, v.type, v.unit or "", v.valueReference) for v in md.modelVariables}
    assert got == {v.name: (v.causality, v.type, v.unit, vrs[v.name]) for v in table}
    assert {v.name for v in table if v.causality == "input"} == {
        "radar_gap", "lead_speed", "lead_accel", "lead_visible", "ego_speed", "ego_accel", "a_des", "gear",
        "shifting", "mass", "grade"}


def test_shipped_policy_fmu_in_the_loop_matches_python_on_artemis_urban(shipped_fmu, truck_fmu):
    from ecoassist.pipelines.assembly import load_policy, make_adapter, make_filter, plant_setup
    from ecoassist.pipelines.config import load_experiment

    torch.set_num_threads(1)
    cfg = load_experiment(SHIPPED / "config.yaml")
    setup = plant_setup(cfg)
    plant = setup.open()
    try:
        ctl = PolicyController(load_policy(SHIPPED / "seed0.pt", cfg, setup.spec), make_adapter(cfg, setup.spec),
                               "rl_ecbf")
        py, fmu, eq = run_pair(plant, setup.spec, cfg.reward, make_filter(cfg.ecbf, setup.spec, setup.step_s), ctl,
                               shipped_fmu, _artemis())
    finally:
        plant.close()
    _assert_equivalent(eq)
    assert eq.steps_python > 9000 and fmu.metrics["distance_km"] > 4.0  # the whole cycle was driven
    assert fmu.metrics["interventions"] > 0  # the FMU's own ECBF acted, and the world did not filter again


@pytest.fixture(scope="module")
def oem():
    fmu = variant_fmu("oem_demo").path
    spec = VehicleSpec.from_parameters(load_parameters("oem_demo"))
    assert spec.n_gears == 6
    plant = FmuPlant(fmu, OEM_DEMO_MAP, step_size=0.1)
    yield spec, plant
    plant.close()


def _oem_assistant(spec, mode: str, tmp_path: Path):
    adapter = PolicyAdapter(spec, 350.0, 5, mode, 0.2, 4.0, 0.1)
    agent = driving_agent(adapter)
    design = AssistantDesign.of(adapter, agent.learner.actor, PAPER_ECBF, 0.1)
    result = export_fmu(design, tmp_path / f"oem_{mode}.fmu")
    return adapter, agent, result.path


@pytest.mark.parametrize("mode", ["residual", "plain"])
def test_oem_demo_assistant_matches_python(oem, mode, tmp_path):
    spec, plant = oem
    torch.set_num_threads(1)
    adapter, agent, fmu_path = _oem_assistant(spec, mode, tmp_path)
    reward = RewardConfig(w_pr=0.0)
    args = (plant, spec, reward, EcbfFilter(spec, PAPER_ECBF))
    ol = open_loop(*args, PolicyController(agent, adapter), fmu_path, _artemis())
    assert ol.passed, ol  # the same mapping: gears and flags equal, torque within the float32 bound
    assert ol.max_abs_torque_diff_nm > 0.0  # float32 against double shows, and is bounded
    py, fmu, eq = run_pair(*args, PolicyController(agent, adapter), fmu_path, _artemis())
    assert py.metrics["distance_km"] > 1.0 and py.metrics["shifts"] > 10  # the policy drives and shifts
    if mode == "residual":
        _assert_equivalent(eq)
    else:  # a gear decision at a threshold may tip the other way in closed loop (equivalence.py)
        assert eq.passed, eq


def test_a_campaign_runs_the_fmu_as_a_controller_and_the_world_does_not_filter_again(shipped_fmu, tmp_path):
    import shutil

    from ecoassist.pipelines.config import load_experiment
    from ecoassist.pipelines.evaluate import evaluate

    run = tmp_path / "run"
    (run / "policies").mkdir(parents=True)
    shutil.copy(SHIPPED / "seed0.pt", run / "policies" / "seed0.pt")
    cfg = load_experiment(SHIPPED / "config.yaml")
    camp = cfg.campaign.model_copy(update={"cycles": ["nycc"], "drivers": cfg.campaign.drivers[:1], "seeds": [0],
                                           "controllers": ["rl_ecbf", f"fmu:{shipped_fmu}"], "workers": 1})
    records = {r["controller"]: r for r in evaluate(cfg, run, camp, progress=False)}
    assert all(r["status"] == "ok" for r in records.values()), [r.get("error") for r in records.values()]
    py, fmu = records["rl_ecbf"]["metrics"], records[f"fmu:{shipped_fmu}"]["metrics"]
    assert fmu["interventions"] > 0 and fmu == py  # the shipped policy's FMU is the Python rl_ecbf, bit for bit
    assert "/" not in records[f"fmu:{shipped_fmu}"]["key"]  # one trace file name


def test_a_campaign_refuses_a_missing_assistant_fmu(tmp_path):
    from ecoassist.errors import ConfigError
    from ecoassist.pipelines.campaign import check_campaign
    from ecoassist.pipelines.config import CampaignSection

    camp = CampaignSection(controllers=["baseline", f"fmu:{tmp_path / 'none.fmu'}"])
    with pytest.raises(ConfigError, match=r"controllers\[1\]: .*none\.fmu: no such assistant FMU"):
        check_campaign(camp)
    with pytest.raises(ValueError, match="unknown controller 'fmu'"):
        CampaignSection(controllers=["fmu"])


def test_the_readme_interface_table_is_the_table():
    """README's table is written by `export-controller --readme`; a changed table without a rerun fails here."""
    import re

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = re.search(r"<!-- assistant-interface:begin -->\n(.*?)\n\n\(start values", readme, re.S)
    assert section is not None
    from ecoassist.deploy.interface import markdown_table

    spec = VehicleSpec.from_parameters(load_parameters("paper"))
    assert section.group(1) == markdown_table(variables(5, spec.mass_kg, 350.0, spec.n_gears))


def test_a_third_party_master_runs_it(shipped_fmu):
    """fmpy's own simulate_fmu (its master, its start values: no lead in range, a truck at rest) runs it."""
    import fmpy

    r = fmpy.simulate_fmu(str(shipped_fmu), stop_time=2.0, output=["wheel_torque_request", "gear_request"])
    assert len(r) == 21 and r["wheel_torque_request"][-1] > 0.0 and set(r["gear_request"]) == {1}


def test_the_runners_records_follow_the_interface_order():
    """AssistantFmu sets and reads by position: its records' fields must be the table's names in order."""
    from dataclasses import fields

    from ecoassist.deploy import runner

    assert [f.name for f in fields(runner.AssistantInputs)] == [*runner.REAL_IN, *runner.INT_IN, *runner.BOOL_IN]
    assert [f.name for f in fields(runner.AssistantOutputs)] == [*runner.REAL_OUT, *runner.INT_OUT, *runner.BOOL_OUT]
