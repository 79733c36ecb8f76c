"""Tier B's front (`ecoassist bound --tier B --tracking-weights ...`): each factor solves the NLP with eq. 1's
tracking weight scaled and nothing else changed; the table and the figure show every point. The solves
themselves are Tier B's own (tests/bound/test_tier_b.py); here they are replaced by a recorder."""

import argparse

import numpy as np

from ecoassist.pipelines import bound, bound_cli
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.reporting.bound_panel import tier_b_front_figure


def _result(cfg, key: str) -> dict:
    """A Tier B result whose optimum tracks better as the tracking weight grows (MPG falls)."""
    w = cfg.reward.w_a
    point = {"reward_mean": 0.8, "mpg": 9.0 - w, "a_rms": 0.6 / (1.0 + w), "z_min": 2.0}
    # at the largest weight the schedule scores above the relaxed optimum: flagged, not a bound
    schedule = {**point, "reward_mean": 0.9 if w > 1.0 else 0.7}
    return {"key": key, "relaxed": point, "rounded_model": schedule,
            "rounded_fmu": {**point, "mpg": point["mpg"] - 0.3, "collisions": 0},
            "cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0, "end_s": 15.0,
            "reference": {"controller": "baseline_ecbf", "reward_mean": 0.7, "mpg": 7.6, "a_rms": 0.46}}


def test_each_factor_scales_the_tracking_weight_only(monkeypatch, tmp_path):
    cfg = load_experiment(DEFAULT_CONFIG)
    seen = []

    def fake_run_tier_b(c, cycle, driver, mass, end_s, cache, window=None):
        seen.append(c)
        return _result(c, f"k{len(seen)}")

    monkeypatch.setattr(bound, "run_tier_b", fake_run_tier_b)
    args = argparse.Namespace(tracking_weights=[2.0, 0.5, 1.0, 2.0], cycle="artemis_urban", driver="conscientious",
                              mass=7500.0, end_s=15.0, cache=str(tmp_path))
    paper = _result(cfg, "paper")
    front = bound_cli.tier_b_front(cfg, args, None, paper)
    assert [q["factor"] for q in front] == [0.5, 1.0, 2.0]  # sorted, each once
    assert front[1]["key"] == "paper"  # factor 1 is the result already solved, not solved again
    assert [c.reward.w_a for c in seen] == [0.5 * cfg.reward.w_a, 2.0 * cfg.reward.w_a]
    for c in seen:  # nothing but w_a changed
        assert c.reward.model_dump(exclude={"w_a"}) == cfg.reward.model_dump(exclude={"w_a"})
        assert c.model_dump(exclude={"reward"}) == cfg.model_dump(exclude={"reward"})
    assert np.all(np.diff([q["relaxed"]["a_rms"] for q in front]) < 0)
    paper["front"] = front
    text = "\n".join(bound_cli.front_lines(paper))
    for q in front:
        assert f"{q['relaxed']['mpg']:.3f}" in text and f"{q['schedule_fmu']['mpg']:.3f}" in text
    flagged = [line for line in text.splitlines() if "no bound" in line]
    assert len(flagged) == 1 and flagged[0].split()[0] == "2"  # the factor whose relaxed solve fell short
    png = tmp_path / "front.png"
    tier_b_front_figure(paper).savefig(png, dpi=60)
    assert png.read_bytes()[:4] == b"\x89PNG"
