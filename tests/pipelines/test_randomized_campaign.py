"""Randomized campaigns: scenarios sampled from distributions (seeded, every sample in the record),
lead events, traces kept for failures only, any episode replayable by its key."""

from __future__ import annotations

import json

from ecoassist.pipelines.campaign import expand
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_campaign
from ecoassist.pipelines.episode_log import read_log
from ecoassist.pipelines.evaluate import log_path

RANDOMIZED = """cycles: [nycc, artemis_urban]
controllers: [baseline_ecbf]
seeds: [0]
workers: 2
traces: failures
randomized:
  scenarios: 8
  seed: 3
  window_s: 30
  unfiltered_share: 0.5
  events: {emergency_brake: 0.7, brake_decel_mps2: [4, 9], cut_in: 0.3, stop_and_go: 0.3}
"""


def test_sampling_is_seeded_recorded_and_covers_the_events(tmp_path):
    p = tmp_path / "campaign.yaml"
    p.write_text(RANDOMIZED)
    camp = load_campaign(p)
    a, b = expand(camp), expand(load_campaign(p))
    assert a == b and len({e.key for e in a}) == len(a)
    assert {e.controller for e in a} == {"baseline_ecbf", "baseline_dwell"}  # the unfiltered twin on a share
    assert sorted({e.index for e in a}) == list(range(8))
    extras = [e.extras for e in a]
    assert any("lead_brakes" in x for x in extras) and all(x["end_s"] == 30 for x in extras)
    other = load_campaign(p).model_copy(update={"randomized": camp.randomized.model_copy(update={"seed": 4})})
    assert [e.key for e in expand(other)] != [e.key for e in a] or [e.extras for e in expand(other)] != extras


def test_a_randomized_campaign_runs_and_any_episode_replays(tmp_path, capsys):
    p = tmp_path / "campaign.yaml"
    p.write_text(RANDOMIZED)
    run = tmp_path / "run"
    assert main(["evaluate", "--run", str(run), "--campaign", str(p)]) == 0
    records, _ = read_log(log_path(run))
    assert len(records) == len(expand(load_campaign(p)))
    rec = next(iter(records.values()))
    assert rec["status"] == "ok" and rec["scenario"]["end_s"] == 30 and "events" in rec
    filtered = [r for r in records.values() if r["controller"] == "baseline_ecbf"]
    assert all(r["metrics"]["collisions"] == 0 for r in filtered)
    # only failures keep a trace; a replay of one episode writes it and reproduces its metrics
    for r in records.values():
        assert (r["trace"] is not None) == bool(r["metrics"]["collisions"] or r["metrics"]["infeasible_steps"]
                                                or r["metrics"]["z_min"] < 2.0 - 0.1)
    key = filtered[0]["key"]
    assert main(["evaluate", "--run", str(run), "--campaign", str(p), "--only", key]) == 0
    again, _ = read_log(log_path(run))
    assert again[key]["trace"] is not None and (run / "eval" / again[key]["trace"]).exists()
    assert json.dumps(again[key]["metrics"], sort_keys=True) == json.dumps(records[key]["metrics"], sort_keys=True)
    assert len(again) == len(records)
    assert main(["evaluate", "--run", str(run), "--campaign", str(p), "--only", "r999_nope"]) == 2
    assert "no such episode" in capsys.readouterr().err
