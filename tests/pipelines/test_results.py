"""The README's results tables are generated from a run's files: campaign, training, ablation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ecoassist.errors import ConfigError
from ecoassist.pipelines.ablation import VARIANTS, variant
from ecoassist.pipelines.config import load_experiment
from ecoassist.pipelines.results import results


def _metrics(mpg: float, a_rms: float) -> dict:
    return {"mpg": mpg, "a_rms": a_rms, "z_min": 2.0, "shifts": 100, "collisions": 0}


def _fake_run(root: Path, rl: list[tuple[float, float]], kept_rewards: list[float]) -> Path:
    run = root / "run"
    (run / "eval").mkdir(parents=True)
    recs = [{"key": "t", "cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0,
             "controller": "baseline_tuned_ecbf", "seed": 0, "status": "ok", "metrics": _metrics(11.0, 0.30)}]
    recs += [{"key": f"r{i}", "cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0,
              "controller": "rl_ecbf", "seed": i, "status": "ok", "metrics": _metrics(m, a)}
             for i, (m, a) in enumerate(rl)]
    recs.append({"key": "bad", "cycle": "nycc", "driver": "conscientious", "mass_kg": 7500.0, "controller": "rl_ecbf",
                 "seed": 0, "status": "error", "metrics": None})
    (run / "eval" / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    for i, r in enumerate(kept_rewards):
        d = run / "train" / f"seed{i}"
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({
            "seed": i, "total_steps": 1000, "episodes": 3, "collisions": 0, "wall_time_s": 120.0,
            "validation": [{"env_steps": 500, "reward_mean": r - 0.01, "mpg": 13.0, "a_rms": 0.3, "kept": True},
                           {"env_steps": 900, "reward_mean": r, "mpg": 13.1, "a_rms": 0.3, "kept": True}]}))
    (run / "baseline_tuning.json").write_text(json.dumps({"chosen_dwell_s": 4.0, "rows": [
        {"dwell_s": 2.0, "reward_mean": 0.84}, {"dwell_s": 4.0, "reward_mean": 0.86}]}))
    return run


def test_tables_say_what_the_run_holds(tmp_path):
    run = _fake_run(tmp_path, [(11.5, 0.29), (10.9, 0.28)], [0.87, 0.85])
    text = results(run)
    assert "**artemis_urban, conscientious driver, 7.5 t**" in text
    assert "| rl_ecbf | 11.20 ± 0.42 |" in text  # mean ± sample std over the seeds
    assert "1 of 2 seeds have MPG ≥ and a_rms ≤ the tuned baseline's" in text  # 10.9 < 11.0
    assert "MPG 1.82 ± 3.86 %" in text
    assert "0.8600 (dwell 4 s)" in text  # the tuned baseline's validation reward
    rows = [line for line in text.splitlines() if line.startswith("| 0 |") or line.startswith("| 1 |")]
    assert "| 0.8700 | yes |" in rows[0] and "| 0.8500 | no |" in rows[1]
    assert "nycc" not in text  # a failed episode is no result


def test_readme_sections_are_replaced_and_missing_markers_refused(tmp_path):
    run = _fake_run(tmp_path, [(11.5, 0.29)], [0.87])
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- results:begin -->\nold\n<!-- results:end -->\n<!-- ablation:begin -->\n"
                      "<!-- ablation:end -->\ntail\n")
    results(run, [("full", run), ("other", run)], readme)
    text = readme.read_text()
    assert "old" not in text and text.startswith("intro\n") and text.endswith("tail\n")
    assert "| full | 1 | 0.8700 | 0.0100 | 11.50 | 0.290 | 0 |" in text
    assert json.loads((run / "ablation.json").read_text())["rows"][1][0] == "other"
    (tmp_path / "plain.md").write_text("no markers\n")
    with pytest.raises(ConfigError, match="plain.md: no '<!-- results:begin -->'"):
        results(run, readme=tmp_path / "plain.md")


def test_no_evaluation_is_one_clear_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no evaluated episodes"):
        results(tmp_path / "empty")


def test_ablation_variants_change_only_what_they_say():
    cfg = load_experiment("pipelines/configs/paper.yaml")
    for label, overrides in VARIANTS.items():
        v = variant(cfg, overrides, "x")
        assert v.name == "x" and v.reward == cfg.reward and v.campaign == cfg.campaign, label
    v = variant(cfg, VARIANTS["residual, no demonstrations in replay"], "x")
    assert v.agent["demo_ratio"] == 0.0 and v.training == cfg.training


def test_a_broken_ablation_listing_or_summary_is_one_clear_error(tmp_path):
    from ecoassist.pipelines.results import ablation_runs

    with pytest.raises(ConfigError, match="no ablation here"):
        ablation_runs(tmp_path)
    (tmp_path / "ablation.json").write_text('{"not": "a list"}')
    with pytest.raises(ConfigError, match="ablation.json: expected a list"):
        ablation_runs(tmp_path)
    run = _fake_run(tmp_path, [(11.5, 0.29)], [0.87])
    (run / "train" / "seed0" / "summary.json").write_text("{truncated")
    with pytest.raises(ConfigError, match=r"seed0/summary.json: unreadable"):
        results(run)


def test_dwell_options_must_bracket_the_baselines_own():
    from pydantic import ValidationError

    from ecoassist.pipelines.config import PolicySection

    assert PolicySection(dwell_factors=(0.5, 2.0)).dwell_factors == (0.5, 2.0)
    for bad in [(0.0, 2.0), (1.5, 2.0), (0.5, 0.8)]:
        with pytest.raises(ValidationError, match="0 < short <= 1 <= long"):
            PolicySection(dwell_factors=bad)
