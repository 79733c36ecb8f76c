"""Campaigns: per-episode records written as they finish, resumable, failures recorded, bad input."""

from __future__ import annotations

import json

import pytest

from ecoassist.errors import ConfigError
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_campaign, load_experiment
from ecoassist.pipelines.episode_log import read_log
from ecoassist.pipelines.evaluate import campaign_status, evaluate, expand, log_path

NO_FILTER = "ecbf: {enabled: false}\nname: t\n"


def _cfg(tmp_path, body=NO_FILTER):
    p = tmp_path / "cfg.yaml"
    p.write_text(body)
    return load_experiment(p)


def _campaign(tmp_path, body):
    p = tmp_path / "campaign.yaml"
    p.write_text(body)
    return load_campaign(p)


CAMPAIGN = """cycles: [nycc]
masses_kg: [6000, 9000]
drivers: [{name: conscientious, initial_gap_m: 20}]
controllers: [baseline, baseline_dwell]
seeds: [0]
workers: 1
"""


def test_campaign_records_each_episode_and_resumes(tmp_path):
    cfg = _cfg(tmp_path)
    camp = _campaign(tmp_path, CAMPAIGN)
    run = tmp_path / "run"
    records = evaluate(cfg, run, camp, progress=False)
    assert len(records) == 4 and all(r["status"] == "ok" for r in records)
    assert (run / "eval" / records[0]["trace"]).exists()
    lines = log_path(run).read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(x)["key"] for x in lines)
    # an interrupted campaign: drop the last record (and tear a line) -> only the missing ones run again
    log_path(run).write_text("\n".join(lines[:3]) + '\n{"key": "torn')
    again = evaluate(cfg, run, camp, progress=False)
    assert [r["key"] for r in again] == [json.loads(lines[3])["key"]]
    keys = lambda: sorted(json.loads(x)["key"] for x in log_path(run).read_text().splitlines())  # noqa: E731
    assert keys() == sorted(json.loads(x)["key"] for x in lines)  # one record per key, no torn line
    assert campaign_status(run, camp).complete


def test_failed_episodes_are_retried_and_superseded(tmp_path, monkeypatch, capsys):
    """done means status ok: a rerun drives the failed episodes again, and their error records go."""
    import ecoassist.world.episode

    real = ecoassist.world.episode.run_episode

    def flaky(world, ctl, sc):
        if sc.mass_kg == 9000:
            raise OSError("the FMU's licence server went away")
        return real(world, ctl, sc)

    cfg, camp, run = _cfg(tmp_path), _campaign(tmp_path, CAMPAIGN), tmp_path / "run"
    monkeypatch.setattr(ecoassist.world.episode, "run_episode", flaky)
    first = evaluate(cfg, run, camp, progress=False)
    assert sorted(r["status"] for r in first) == ["error", "error", "ok", "ok"]
    assert campaign_status(run, camp) == type(campaign_status(run, camp))(total=4, ok=2, failed=2)
    monkeypatch.setattr(ecoassist.world.episode, "run_episode", real)
    again = evaluate(cfg, run, camp, progress=False)
    assert sorted(r["key"] for r in again) == sorted(r["key"] for r in first if r["status"] == "error")
    lines = log_path(run).read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(x)["status"] == "ok" for x in lines)
    assert len(read_log(log_path(run))[0]) == 4


def test_cli_exits_non_zero_while_episodes_fail(tmp_path, monkeypatch, capsys):
    import ecoassist.world.episode

    def broken(world, ctl, sc):
        raise RuntimeError("no")

    monkeypatch.setattr(ecoassist.world.episode, "run_episode", broken)
    (tmp_path / "campaign.yaml").write_text(CAMPAIGN)
    (tmp_path / "cfg.yaml").write_text(NO_FILTER)
    argv = ["evaluate", "--run", str(tmp_path / "run"), "--config", str(tmp_path / "cfg.yaml"),
            "--campaign", str(tmp_path / "campaign.yaml")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert "4 episode(s) failed and 0 missing of 4" in err[-1]
    monkeypatch.undo()
    assert main(argv) == 0  # the rerun retries all four
    assert "4 of 4 done" in capsys.readouterr().out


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
        ("controllers: [magic]\n", r"campaign\.yaml: controllers\[0\]: .*unknown controller 'magic'"),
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
