"""Bad checkpoints and policies, and runs that cannot be resumed: each is refused with one line naming
the file and the problem, before anything is written (the run directory stays as it was). A pickled
payload is refused without being run."""

from __future__ import annotations

import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

from ecoassist.agents.mpo import MPOAgent, MPOConfig
from ecoassist.pipelines.cli import main
from tests.bad_input.harness import expect_clean_refusal
from tests.pipelines.tiny_training import tiny_config

ACTION = spaces.Tuple((spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3)))
SMALL = MPOConfig(hidden_sizes=(8, 8), batch_size=8, retrace_steps=3)


def _agent(obs_dim: int = 16, action: spaces.Space = ACTION) -> MPOAgent:
    return MPOAgent(spaces.Box(-10.0, 10.0, (obs_dim,), np.float32), action, SMALL)


class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def trained(tmp_path_factory, truck_fmu) -> tuple[Path, Path]:
    """(config, run) of a finished tiny training run (residual mode), copied by each test."""
    root = tmp_path_factory.mktemp("trained")
    cfg = tiny_config(root)
    assert main(["train", "--config", str(cfg), "--out", str(root / "run")]) == 0
    return cfg, root / "run"


@pytest.fixture
def run(trained, tmp_path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(trained[1], dst)
    return dst


def _bad_files(tmp_path: Path, good: Path) -> dict[str, tuple[object, list[str]]]:
    """name -> (how to write it, what the error must name besides the file)."""
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    malformed = torch.load(good, weights_only=True)
    malformed["config"] = {**malformed["config"], "hidden_sizes": [4, 4]}  # weights of 16x16 networks
    torch.save(malformed, tmp_path / "malformed.pt")
    return {
        "empty": (b"", ["empty file"]),
        "truncated": (good.read_bytes()[: good.stat().st_size // 2], ["not a readable checkpoint"]),
        "text": (b"policy: best\nreward: 0.9\n", ["not a torch file"]),
        "zip, not torch": ("zip", ["not a readable checkpoint"]),
        "pickle payload": (pickle.dumps(_Payload(tmp_path / "pwned")), ["pickled Python objects"]),
        "torch-saved payload": ("torch-payload", ["pickled Python objects"]),
        "another torch file": (foreign.read_bytes(), ["not an EcoAssist MPO checkpoint"]),
        "weights not of its config": ((tmp_path / "malformed.pt").read_bytes(), ["malformed checkpoint"]),
        "another action space": ("action", ["action space", "(2,)"]),
        "another observation": ("obs", ["observation space", "(7,)"]),
        "a plain-mode policy": ("plain", ["plain mode", "residual"]),
    }


def _write(path: Path, how: object, tmp_path: Path) -> None:
    path.unlink(missing_ok=True)
    if isinstance(how, bytes):
        path.write_bytes(how)
    elif how == "zip":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("policy/weights.txt", "0.1 0.2")
    elif how == "torch-payload":
        torch.save({"format": "ecoassist.mpo/1", "config": _Payload(tmp_path / "pwned")}, path)
    elif how == "action":
        _agent(action=spaces.Tuple((spaces.Box(-1.0, 1.0, (2,), np.float32), spaces.Discrete(3)))).save(path)
    elif how == "obs":
        _agent(obs_dim=7).save(path)
    elif how == "plain":
        _agent(obs_dim=11).save(path)


CASES = ["empty", "truncated", "text", "zip, not torch", "pickle payload", "torch-saved payload", "another torch file",
         "weights not of its config", "another action space", "another observation", "a plain-mode policy"]


@pytest.mark.parametrize("case", CASES)
def test_evaluate_refuses_a_bad_policy(case, trained, run, tmp_path, capsys):
    policy = run / "policies" / "seed0.pt"
    how, names = _bad_files(tmp_path, policy)[case]
    _write(policy, how, tmp_path)
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(trained[0])], capsys,
                         names=[str(policy), *names], watch=[run])
    assert not (tmp_path / "pwned").exists()  # never unpickled


@pytest.mark.parametrize("case", ["truncated", "pickle payload", "another torch file", "another action space",
                                  "a plain-mode policy"])
def test_resume_refuses_a_bad_checkpoint(case, trained, run, tmp_path, capsys):
    ckpt = run / "checkpoints" / "seed0.pt"
    how, names = _bad_files(tmp_path, ckpt)[case]
    _write(ckpt, how, tmp_path)
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(ckpt), *names], watch=[run])
    assert not (tmp_path / "pwned").exists()


def test_evaluate_residual_policy_where_plain_is_configured(trained, run, tmp_path, capsys):
    plain = tiny_config(tmp_path, mode="plain")
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(plain)], capsys,
                         names=[str(run / "policies" / "seed0.pt"), "residual mode", "plain"], watch=[run])


def test_evaluate_with_a_seed_missing_from_the_policies(trained, run, tmp_path, capsys):
    campaign = tmp_path / "campaign.yaml"
    cycle = trained[0].parent / "hump.csv"
    campaign.write_text(f"cycles: [{cycle}]\ndrivers: [{{name: conscientious, initial_gap_m: 20}}]\n"
                        "controllers: [rl_ecbf]\nseeds: [0, 1]\nworkers: 1\n")
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(trained[0]), "--campaign", str(campaign)],
                         capsys, names=[str(run / "policies" / "seed1.pt"), "missing trained policy"], watch=[run])


def test_evaluate_with_a_directory_for_a_policy(trained, run, capsys):
    policy = run / "policies" / "seed0.pt"
    policy.unlink()
    policy.mkdir()
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(trained[0])], capsys,
                         names=[str(policy), "not a file"], watch=[run])


# -- train --resume: runs that cannot be resumed -----------------------------------------------------------


def test_resume_without_a_run(trained, tmp_path, capsys):
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(tmp_path / "none"), "--resume"], capsys,
                         names=[str(tmp_path / "none"), "no run to resume"], watch=[tmp_path])


def test_resume_without_a_checkpoint(trained, run, capsys):
    shutil.rmtree(run / "checkpoints")
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(run / "checkpoints"), "no checkpoint to resume from"], watch=[run])


def test_resume_with_another_config_keeps_the_runs_config(trained, run, tmp_path, capsys):
    other = tmp_path / "other.yaml"
    other.write_text(trained[0].read_text() + "reward: {w_a: 0.5, w_f: 0.35}\n")
    expect_clean_refusal(["train", "--config", str(other), "--out", str(run), "--resume"], capsys,
                         names=[str(run / "config.yaml"), "reward.w_a", "another config"], watch=[run])


def test_resume_with_a_checkpoint_of_another_agent_config(trained, run, capsys):
    ckpt = run / "checkpoints" / "seed0.pt"
    state = torch.load(ckpt, weights_only=True)
    state["config"] = {**state["config"], "gamma": 0.9}
    torch.save(state, ckpt)
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(ckpt), "another agent config", "gamma"], watch=[run])


def test_resume_with_a_bare_agent_checkpoint(trained, run, capsys):
    ckpt = run / "checkpoints" / "seed0.pt"
    MPOAgent.load(ckpt).save(ckpt)  # the agent alone, no training state of the run
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(ckpt), "no training state"], watch=[run])


def test_resume_with_a_log_shorter_than_the_checkpoint(trained, run, capsys):
    log = run / "train" / "seed0" / "episodes.csv"
    log.write_text(log.read_text().splitlines()[0] + "\n")
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(log), "the checkpoint counts"], watch=[run])


def test_resume_with_a_policy_not_the_kept_one(trained, run, capsys):
    policy = run / "policies" / "seed0.pt"
    MPOAgent.load(policy).save(policy, include_demos=False)  # a policy with no validation record
    expect_clean_refusal(["train", "--config", str(trained[0]), "--out", str(run), "--resume"], capsys,
                         names=[str(policy), "not the policy kept"], watch=[run])


# -- a config that fails after it loads leaves no run directory ---------------------------------------------


@pytest.mark.parametrize("problem", ["vehicle", "cycle"])
def test_train_that_fails_in_set_up_makes_no_run_directory(problem, trained, truck_fmu, tmp_path, capsys):
    text = trained[0].read_text()
    if problem == "vehicle":
        text += f"plant: {{fmu: {truck_fmu}, vehicle: {tmp_path / 'nothing.yaml'}}}\n"
        names = [str(tmp_path / "nothing.yaml")]
    else:
        text = text.replace(str(trained[0].parent / "hump.csv"), str(tmp_path / "gone.csv"), 1)
        names = [str(tmp_path / "gone.csv")]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(text)
    runs = tmp_path / "runs"
    runs.mkdir()
    expect_clean_refusal(["train", "--config", str(cfg), "--out", str(runs / "new")], capsys, names=names,
                         watch=[runs])
