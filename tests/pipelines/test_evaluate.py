"""Campaigns: per-episode records written as they finish, resumable, failures recorded, bad input."""

from __future__ import annotations

import json

import pytest

from ecoassist.errors import ConfigError
from pipelines.cli import main
from pipelines.config import load_campaign, load_experiment
from pipelines.evaluate import done_keys, evaluate, expand

NO_FILTER = "ecbf: {enabled: false}\nname: t\n"


def _cfg(tmp_path, body=NO_FILTER):
    p = tmp_path / "cfg.yaml"
    p.write_text(body)
    return load_experiment(p)


def _campaign(tmp_path, body):
    p = tmp_path / "campaign.yaml"
    p.write_text(body)
    return load_campaign(p)


CAMPAIGN = """cycles: [nycc, {bad}]
drivers: [{{name: conscientious, initial_gap_m: 20}}]
controllers: [baseline, baseline_dwell]
seeds: [0]
workers: 1
"""


def test_campaign_records_each_episode_and_resumes(tmp_path):
    cfg = _cfg(tmp_path)
    gone = tmp_path / "missing.csv"  # valid when the campaign is loaded (it is checked then), gone when it runs
    gone.write_text("time_s,speed_kmh\n0,0\n1,1\n")
    camp = _campaign(tmp_path, CAMPAIGN.format(bad=str(gone)))
    gone.unlink()
    run = tmp_path / "run"
    records = evaluate(cfg, run, camp, progress=False)
    assert len(records) == 4
    ok = [r for r in records if r["status"] == "ok"]
    failed = [r for r in records if r["status"] == "error"]
    assert len(ok) == 2 and len(failed) == 2
    assert "missing.csv: drive cycle file not found" in failed[0]["error"]
    assert (run / "eval" / ok[0]["trace"]).exists()
    lines = (run / "eval" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(x)["key"] for x in lines)
    # an interrupted campaign: drop the last record (and tear a line) -> only the missing ones run again
    (run / "eval" / "episodes.jsonl").write_text("\n".join(lines[:3]) + '\n{"key": "torn')
    again = evaluate(cfg, run, camp, progress=False)
    assert [r["key"] for r in again] == [json.loads(lines[3])["key"]]
    assert len(done_keys(run / "eval" / "episodes.jsonl")) == 4


def test_baselines_run_once_rl_per_seed(tmp_path):
    camp = _campaign(tmp_path, "controllers: [baseline, rl_ecbf]\nseeds: [0, 1, 2]\n")
    eps = expand(camp)
    assert sum(e.controller == "baseline" for e in eps) == 2  # two default drivers
    assert sum(e.controller == "rl_ecbf" for e in eps) == 6


def test_missing_checkpoint_is_one_clear_error(tmp_path):
    cfg = _cfg(tmp_path)
    camp = _campaign(tmp_path, "controllers: [rl_ecbf]\nseeds: [0]\n")
    with pytest.raises(ConfigError, match=r"missing trained policy: .*policies/seed0\.pt"):
        evaluate(cfg, tmp_path / "run", camp, progress=False)


@pytest.mark.parametrize(
    "body, message",
    [
        ("", r"campaign\.yaml: empty campaign"),
        ("controllers: [magic]\n", r"campaign\.yaml: controllers\[0\]: Input should be"),
        ("cycles: []\n", r"campaign\.yaml: cycles: List should have at least 1 item"),
        ("workers: 0\n", r"campaign\.yaml: workers"),
        ("seeds: [0]\ncolour: red\n", r"campaign\.yaml: colour: unknown key"),
    ],
)
def test_broken_or_empty_campaign(tmp_path, body, message):
    with pytest.raises(ConfigError, match=message):
        _campaign(tmp_path, body)


@pytest.mark.parametrize(
    "body, message",
    [
        ("training: {total_steps: 0}\n", r"cfg\.yaml: training\.total_steps"),
        ("reward: {w_a: -1}\n", r"cfg\.yaml: reward\.w_a"),
        ("ecbf: {gains: [1]}\n", r"cfg\.yaml: ecbf\.gains"),
        ("plant: {colour: red}\n", r"cfg\.yaml: plant\.colour: unknown key"),
        ("[1, 2]\n", r"cfg\.yaml: expected a mapping"),
    ],
)
def test_broken_config(tmp_path, body, message):
    with pytest.raises(ConfigError, match=message):
        _cfg(tmp_path, body)


def test_cli_exits_non_zero_with_one_line(tmp_path, capsys):
    p = tmp_path / "cfg.yaml"
    p.write_text("training: {total_steps: -5}\n")
    assert main(["evaluate", "--run", str(tmp_path / "r"), "--config", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cfg.yaml: training.total_steps" in err[0]
