"""The front's interpolation, the placement of controllers on it, the report's panel and its
informational requirement row (R11), on a hand-made bound result."""

import math

from ecoassist.bound.front import bound_at, place, way_pct
from ecoassist.reporting.content import _bound
from ecoassist.reporting.data import Episode, RunData
from ecoassist.reporting.requirements import FAIL, MISSING, PASS, _r11_bound

RESULT = {
    "cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0, "key": "k", "wall_s": 1.0,
    "reference": {"controller": "baseline_ecbf", "dwell_s": 2.0, "mpg": 10.0, "a_rms": 0.40},
    "target_a_rms": 0.40, "at_target": {"lam": 1.0, "mpg": 13.0, "a_rms": 0.40, "resim": None},
    "front": [{"lam": 10.0, "mpg": 11.0, "a_rms": 0.20}, {"lam": 1.0, "mpg": 13.0, "a_rms": 0.40},
              {"lam": 0.1, "mpg": 14.0, "a_rms": 0.60}],
}


def _episode(controller: str, mpg: float, a_rms: float, seed: int = 0) -> Episode:
    return Episode(cycle="artemis_urban", mass_kg=7500.0, grade_rad=0.0,
                   driver="conscientious", initial_gap_m=20.0, controller=controller, seed=seed, status="ok",
                   error=None, metrics={"mpg": mpg, "a_rms": a_rms, "collisions": 0}, trace=None, wall_s=0.0)


def test_bound_at_interpolates_and_refuses_below_the_front():
    f = RESULT["front"]
    assert bound_at(f, 0.30) == 12.0 and bound_at(f, 0.60) == 14.0 and bound_at(f, 0.9) == 14.0
    assert math.isnan(bound_at(f, 0.1))
    assert way_pct(11.5, 10.0, 13.0) == 50.0 and math.isnan(way_pct(11.0, 10.0, 9.0))


def test_placement_and_report_row(tmp_path):
    eps = [_episode("baseline", 8.0, 0.60), _episode("baseline_ecbf", 10.0, 0.40), _episode("rl_ecbf", 10.6, 0.30, 0),
           _episode("rl_ecbf", 11.0, 0.35, 1)]
    run = RunData(run_dir=tmp_path, episodes=eps, bound=[RESULT])
    placed = place(RESULT, [{"cycle": e.cycle, "driver": e.driver, "mass_kg": e.mass_kg, "grade_rad": 0.0,
                             "controller": e.controller, "seed": e.seed, "status": "ok", "metrics": e.metrics}
                            for e in eps])
    rl0 = next(c for c in placed if c["controller"] == "rl_ecbf (seed 0)")
    assert rl0["bound_mpg"] == 12.0 and not rl0["beats_bound"]
    assert abs(rl0["way_from_ref_pct"] - 30.0) < 1e-9 and abs(rl0["way_pct"] - 65.0) < 1e-9  # from 10 and from 8
    assert abs(rl0["below_bound_pct"] - 100 * (1 - 10.6 / 12.0)) < 1e-9
    other_gap = [{"cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0, "grade_rad": 0.0,
                  "initial_gap_m": 350.0, "controller": "rl_ecbf", "seed": 9, "status": "ok",
                  "metrics": {"mpg": 99.0, "a_rms": 0.3, "collisions": 0}}]
    assert place({**RESULT, "initial_gap_m": 20.0}, other_gap) == []  # another initial gap: another episode
    status, evidence = _r11_bound(run)
    assert status == PASS and "within" in evidence, evidence
    panel = _bound(run)[0]
    assert panel.png and panel.png.startswith(b"\x89PNG") and len(panel.table.rows) == 4

    beaten = RunData(run_dir=tmp_path, episodes=[*eps, _episode("rl_ecbf", 13.5, 0.40, 2)], bound=[RESULT])
    status, evidence = _r11_bound(beaten)
    assert status == FAIL and "BEATEN" in evidence
    assert _r11_bound(RunData(run_dir=tmp_path, episodes=eps))[0] == MISSING


TIER_B = {"cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0, "reference": {"mpg": 10.0},
          "relaxed": {"reward_mean": 0.9}, "rounded_fmu": {"reward_mean": 0.8, "mpg": 10.0, "a_rms": 0.5},
          "receding": {"window_stages": 30}, "front": [{"factor": 1.0}],
          "controllers": [{"kind": "rl_ecbf", "way_pct": 60.0}, {"kind": "rl_ecbf", "way_pct": 70.0},
                          {"kind": "baseline", "way_pct": 0.0}]}


def test_the_report_row_carries_tier_b_of_the_episode(tmp_path):
    """R11 adds where rl_ecbf is on the way to Tier B's optimum; the report reads a run's Tier B result with its
    episode's Tier A result (the coarse grid's too), never as a Tier A result of its own."""
    import json

    from ecoassist.reporting.data import load_run

    eps = [_episode("baseline", 8.0, 0.60), _episode("rl_ecbf", 10.6, 0.30)]
    _, evidence = _r11_bound(RunData(run_dir=tmp_path, episodes=eps, bound=[{**RESULT, "tier_b": TIER_B}]))
    assert "Tier B (eq. 1, receding-window relaxed optimum, not strict): 0.9000" in evidence, evidence
    assert "rl_ecbf 60.0–70.0 % of the way from the baseline to it" in evidence
    (tmp_path / "bound").mkdir()
    (tmp_path / "bound" / "artemis_urban_conscientious_m7500_coarse.json").write_text(json.dumps(RESULT))
    (tmp_path / "bound" / "artemis_urban_conscientious_m7500_tier_b.json").write_text(json.dumps(TIER_B))
    run = load_run(tmp_path)
    assert len(run.bound) == 1 and run.bound[0]["tier_b"] == TIER_B
    # a hostile Tier B file: one clear problem naming it, the Tier A result still read
    (tmp_path / "bound" / "artemis_urban_conscientious_m7500_tier_b.json").write_text(json.dumps({"relaxed": 3}))
    run = load_run(tmp_path)
    assert len(run.bound) == 1 and run.bound[0]["tier_b"] is None
    assert any("artemis_urban_conscientious_m7500_tier_b.json" in p and "relaxed" in p for p in run.problems)
