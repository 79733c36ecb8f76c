"""A policy records the plant it was trained on; evaluating it on another plant is refused with one line
unless asked for (a 10-gear truck's residual policy has the same spaces as a 6-gear one's)."""

from __future__ import annotations

import pytest
import torch

from ecoassist.errors import CheckpointError
from ecoassist.models.parameters import load_parameters
from ecoassist.pipelines.assembly import load_policy, plant_fingerprint
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_experiment
from ecoassist.vehicle.spec import VehicleSpec
from tests.bad_input.harness import expect_clean_refusal
from tests.pipelines.tiny_training import tiny_config


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fp")
    cfg = tiny_config(tmp, total_steps=80)
    assert main(["train", "--config", str(cfg), "--out", str(tmp / "run")]) == 0
    return tmp, cfg, tmp / "run" / "policies" / "seed0.pt"


def test_the_policy_records_its_plant_and_another_plant_is_refused(trained):
    _, cfg_path, policy = trained
    cfg = load_experiment(cfg_path)
    paper = VehicleSpec.from_parameters(load_parameters("paper"))
    oem = VehicleSpec.from_parameters(load_parameters("oem_demo"))
    state = torch.load(policy, weights_only=True)
    assert state["extra"]["plant"] == plant_fingerprint(paper)
    load_policy(policy, cfg, paper)
    with pytest.raises(CheckpointError, match=r"seed0\.pt: trained on another plant \('paper', 10 gears.*'oem_demo', "
                                              r"6 gears.*--allow-other-plant"):
        load_policy(policy, cfg, oem)
    assert load_policy(policy, cfg, oem, allow_other_plant=True) is not None


def test_evaluate_refuses_a_policy_of_another_plant_unless_asked(trained, capsys):
    tmp, cfg_path, policy = trained
    state = torch.load(policy, weights_only=True)
    state["extra"]["plant"] = {**state["extra"]["plant"], "vehicle": "someone_elses", "gears": 6}
    torch.save(state, policy)
    run = tmp / "run"
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(cfg_path)], capsys,
                         names=["seed0.pt", "trained on another plant", "'someone_elses', 6 gears"],
                         watch=[run / "eval"])
    assert main(["evaluate", "--run", str(run), "--config", str(cfg_path), "--allow-other-plant"]) == 0


def test_shipped_policies_are_refused_for_another_plant():
    """`run --fmu … --vehicle …` on a foreign truck with the default config: the shipped paper policies
    (trained on the built-in truck, per their config beside them) are refused, not evaluated silently."""
    from ecoassist.pipelines.run import check_shipped_plant

    cfg = load_experiment("pipelines/configs/paper.yaml")
    check_shipped_plant(cfg, VehicleSpec.from_parameters(load_parameters("paper")))
    oem = VehicleSpec.from_parameters(load_parameters("oem_demo"))
    with pytest.raises(CheckpointError, match=r"policies/paper: the shipped policies were trained on another plant "
                                              r"\('paper', 10 gears\), not on this one \('oem_demo', 6 gears\)"):
        check_shipped_plant(cfg, oem)
    allowed = cfg.model_copy(update={"campaign": cfg.campaign.model_copy(update={"allow_other_plant": True})})
    check_shipped_plant(allowed, oem)
