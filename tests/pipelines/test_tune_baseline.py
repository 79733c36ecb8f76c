"""The baseline's dwell chosen on the validation episodes: argmax of the mean validation reward, the
sweep stored in the run and reused until what it depends on changes, the CLI, and the campaign's
baseline_tuned_ecbf driven with the chosen dwell."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ecoassist.errors import ConfigError
from ecoassist.pipelines import tune_baseline as tb
from ecoassist.pipelines.assembly import plant_setup
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_campaign, load_experiment
from ecoassist.pipelines.evaluate import evaluate, load_records
from ecoassist.world.trace import read_trace

DWELLS = (0.5, 2.0, 6.0)


def _cycle(tmp_path):
    """A 60 s cycle: launch, cruise at 40 km/h, stop; enough for a few shifts."""
    t = np.arange(0, 61)
    v = np.interp(t, [0, 3, 20, 38, 55, 60], [0, 0, 25, 25, 0, 0])
    p = tmp_path / "short_mph.csv"
    p.write_text("time_s,speed_mph\n" + "".join(f"{a},{b:.3f}\n" for a, b in zip(t, v, strict=True)))
    return p


def _cfg(tmp_path, extra: str = ""):
    p = tmp_path / "cfg.yaml"
    p.write_text(f"name: t\ntraining:\n  cycle: {_cycle(tmp_path)}\n  validation: {{masses_kg: [5000, 10000]}}\n"
                 + extra)
    return p, load_experiment(p)


def test_choose_dwell_is_the_argmax_of_validation_reward_without_collisions():
    rows = [{"dwell_s": 1.0, "reward_mean": 0.80, "collisions": 0.0},
            {"dwell_s": 3.0, "reward_mean": 0.84, "collisions": 0.0},
            {"dwell_s": 4.0, "reward_mean": 0.84, "collisions": 0.0},  # a tie keeps the first
            {"dwell_s": 6.0, "reward_mean": 0.90, "collisions": 1.0}]  # best reward, but it collided
    assert tb.choose_dwell(rows) == 3.0
    with pytest.raises(ConfigError, match="no dwell to choose"):
        tb.choose_dwell(rows[3:])


def test_sweep_is_stored_reused_and_redone_when_its_inputs_change(tmp_path, monkeypatch):
    _, cfg = _cfg(tmp_path)
    setup = plant_setup(cfg)
    calls = []
    real = tb.dwell_sweep

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(tb, "dwell_sweep", counting)
    run = tmp_path / "run"
    rec = tb.tune_baseline(cfg, setup, run, dwells=DWELLS)
    rows = rec["rows"]
    assert [r["dwell_s"] for r in rows] == list(DWELLS)
    assert all(len(r["episodes"]) == 2 and not r["collisions"] for r in rows)
    for r in rows:  # means over the validation episodes
        assert r["reward_mean"] == pytest.approx(np.mean([e["reward_mean"] for e in r["episodes"]]))
    assert rec["chosen_dwell_s"] == DWELLS[int(np.argmax([r["reward_mean"] for r in rows]))]
    assert rec["continuity_dwell_s"] == 2.0
    assert json.loads((run / tb.TUNING_FILE).read_text()) == rec

    # unchanged inputs (the agent and the campaign do not matter): reused
    other = cfg.model_copy(update={"agent": {"batch_size": 64},
                                   "campaign": cfg.campaign.model_copy(update={"seeds": [0, 1]})})
    assert tb.tune_baseline(other, setup, run, dwells=DWELLS) == rec and len(calls) == 1
    # a new validation set, reward or dwell list: swept again
    changed = cfg.model_copy(update={"reward": cfg.reward.model_copy(update={"w_a": 0.5})})
    again = tb.tune_baseline(changed, setup, run, dwells=DWELLS)
    assert len(calls) == 2 and again["key"] != rec["key"]
    tb.tune_baseline(changed, setup, run, dwells=DWELLS[:2])
    assert len(calls) == 3
    tb.tune_baseline(changed, setup, run, dwells=DWELLS[:2], force=True)
    assert len(calls) == 4


def test_cli_tune_baseline(tmp_path, capsys):
    p, _ = _cfg(tmp_path)
    run = tmp_path / "run"
    assert main(["tune-baseline", "--config", str(p), "--run", str(run), "--dwells", "1", "4"]) == 0
    out = capsys.readouterr().out
    rec = json.loads((run / tb.TUNING_FILE).read_text())
    assert "<- chosen" in out and f"baseline dwell: {rec['chosen_dwell_s']:g} s chosen" in out
    assert main(["tune-baseline", "--config", str(p), "--run", str(run), "--dwells", "1", "4"]) == 0
    assert "reusing" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("training: {validation: {masses_kg: []}}\n")
    assert main(["tune-baseline", "--config", str(bad), "--run", str(run)]) == 2


def test_evaluate_runs_the_tuned_baseline_with_the_chosen_dwell(tmp_path):
    _, cfg = _cfg(tmp_path)
    camp = tmp_path / "campaign.yaml"
    camp.write_text(f"cycles: [{_cycle(tmp_path)}]\ndrivers: [{{name: conscientious, initial_gap_m: 20}}]\n"
                    "controllers: [baseline_ecbf, baseline_tuned_ecbf]\nseeds: [0]\nworkers: 1\n")
    campaign = load_campaign(camp)
    run = tmp_path / "run"
    records = evaluate(cfg, run, campaign, progress=False)
    tuning = json.loads((run / tb.TUNING_FILE).read_text())
    assert tuning["rows"] and {r["status"] for r in records} == {"ok"}
    dwell = {r["controller"]: r["dwell_s"] for r in records}
    assert dwell == {"baseline_ecbf": 2.0, "baseline_tuned_ecbf": tuning["chosen_dwell_s"]}
    for r in records:  # both behind the filter: its barrier value is in the trace
        h = read_trace(run / "eval" / r["trace"])["h"]
        assert np.isfinite(h).all()
    assert evaluate(cfg, run, campaign, progress=False) == []  # done, and the sweep reused
    # a sweep that chose another dwell since: the tuned episode (only) is driven again with it
    tuning["chosen_dwell_s"] = 7.0
    (run / tb.TUNING_FILE).write_text(json.dumps(tuning))
    again = evaluate(cfg, run, campaign, progress=False)
    assert [(r["controller"], r["dwell_s"]) for r in again] == [("baseline_tuned_ecbf", 7.0)]
    assert {r["controller"]: r["dwell_s"] for r in load_records(run)}["baseline_tuned_ecbf"] == 7.0
