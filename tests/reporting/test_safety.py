"""The report's safety section: Wilson bounds, lead-event classes, the section's numbers from a small real
randomized campaign, the stopping row's requirement (R10), and a report that stays readable at scale."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import re
import shlex
import warnings
from pathlib import Path

import pytest

from ecoassist.reporting import write_report
from ecoassist.reporting.content import EPISODE_TABLE_MAX, _table2
from ecoassist.reporting.data import Episode, RunData, load_run
from ecoassist.reporting.requirements import FAIL, MISSING, PASS, evaluate
from ecoassist.reporting.safety import (
    BEYOND,
    CUT_IN,
    NONE,
    STOP_AND_GO,
    WITHIN,
    envelope,
    in_envelope,
    lead_events,
    primary_event,
    safety_section,
    wilson_interval,
)

# -- Wilson score interval ------------------------------------------------------------------------------


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [
    # Newcombe (1998), "Two-sided confidence intervals for the single proportion", Table I, method 3
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718),
    (5, 10, 0.2366, 0.7634), (10, 10, 0.7225, 1.0),
])
def test_wilson_interval_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_interval_edges():
    z2 = 1.959963984540054**2
    for n in (1, 10, 248, 10_000):  # no collisions: the upper bound is z²/(n + z²), the lower exactly 0
        lo, hi = wilson_interval(0, n)
        assert lo == 0.0 and hi == pytest.approx(z2 / (n + z2), rel=1e-12)
        assert wilson_interval(n, n) == pytest.approx((1 - hi, 1.0), rel=1e-12)  # symmetric
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(13, 248)  # the issue's 13 collisions in 248 filtered episodes
    assert lo < 13 / 248 < hi and wilson_interval(13, 248, z=2.5758)[1] > hi  # 99 % is wider
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


# -- lead events and the envelope -----------------------------------------------------------------------


def ep(key: str = "r000001_nycc_baseline_ecbf_s0", controller: str = "baseline_ecbf", *, collided: bool = False,
       brakes: list[dict] | None = None, events: list[dict] | None = None, stop_and_go: bool = False,
       duration_s: float = 30.0, ok: bool = True, driver: str = "conscientious") -> Episode:
    scenario: dict = {"start_s": 0.0, "end_s": 30.0}
    if brakes:
        scenario["lead_brakes"] = brakes
    if stop_and_go:
        scenario["stop_and_go"] = [{"time_s": 3.0, "period_s": 20.0, "depth": 0.5, "waves": 1}]
    metrics = {"collisions": float(collided), "z_min": -0.2 if collided else 2.5, "min_ttc_s": 1.0 if collided else
               4.0, "duration_s": duration_s, "interventions": 3.0, "intervention_share": 0.1,
               "infeasible_steps": 2.0 if collided else 0.0, "mpg": 10.0, "a_rms": 0.3}
    idx = int(key[1:7])
    e = Episode(cycle="nycc", mass_kg=7000.0 + idx, grade_rad=0.0, driver=driver, initial_gap_m=20.0,
                controller=controller, seed=0, status="ok" if ok else "error", error=None if ok else "boom",
                metrics=metrics if ok else {}, trace=None, wall_s=0.1, index=idx, scenario=scenario,
                events=tuple(events or ()))
    assert e.key == key  # the key a test names is the episode's own
    return e


def test_lead_events_come_from_what_happened():
    assert lead_events(ep(), 8.0) == {NONE}
    assert lead_events(ep(brakes=[{"decel_mps2": 6.0, "time_s": 10.0}]), 8.0) == {WITHIN}
    assert lead_events(ep(brakes=[{"decel_mps2": 9.5, "time_s": 10.0}]), 8.0) == {BEYOND}
    assert lead_events(ep(brakes=[{"decel_mps2": 9.5, "time_s": 10.0}], duration_s=8.0), 8.0) == {NONE}  # ended first
    # a headway-triggered stop counts only once the world fired it
    armed = [{"decel_mps2": 6.0, "time_s": 5.0, "headway_s": 1.0}]
    assert lead_events(ep(brakes=armed), 8.0) == {NONE}
    fired = [{"event": "lead_brake", "time_s": 12.3, "decel_mps2": 6.0, "speed_mps": 15.0, "gap_m": 14.0}]
    assert lead_events(ep(brakes=armed, events=fired), 8.0) == {WITHIN}
    cut = [{"event": "cut_in", "time_s": 9.0, "gap_before_m": 30.0, "gap_m": 6.0}]
    both = lead_events(ep(events=cut, stop_and_go=True), 8.0)
    assert both == {CUT_IN, STOP_AND_GO} and not in_envelope(both)
    assert lead_events(ep(brakes=[{"decel_mps2": 6.0, "time_s": 10.0}]), None) == {BEYOND}  # no stated limit
    assert primary_event({WITHIN, CUT_IN, STOP_AND_GO}) == CUT_IN and primary_event({NONE}) == NONE


def judge(episodes: list[Episode], tmp_path: Path, **manifest) -> tuple[str, str]:
    run = RunData(run_dir=tmp_path, episodes=episodes, manifest=manifest or None)
    v = {x.id: x for x in evaluate(run)}["R10"]
    return v.status, v.evidence


def test_r10_fails_when_a_filtered_episode_collides_within_the_limit(tmp_path):
    stop = [{"decel_mps2": 6.0, "time_s": 10.0}]
    safe = [ep(f"r{i:06d}_nycc_baseline_ecbf_s0", brakes=stop) for i in range(5)]
    assert judge(safe, tmp_path)[0] == PASS
    hit = ep("r000009_nycc_rl_ecbf_s0", "rl_ecbf", collided=True, brakes=stop)
    status, evidence = judge(safe + [hit], tmp_path)
    assert status == FAIL and hit.key in evidence and "1 collision(s) in 6" in evidence
    # beyond the limit, after a cut-in, or without the filter: outside what the guarantee covers
    beyond = ep("r000009_nycc_rl_ecbf_s0", "rl_ecbf", collided=True, brakes=[{"decel_mps2": 9.0, "time_s": 10.0}])
    cut = ep("r000010_nycc_rl_ecbf_s0", "rl_ecbf", collided=True,
             events=[{"event": "cut_in", "time_s": 9.0, "gap_m": 4.0}])
    unfiltered = ep("r000011_nycc_rl_s0", "rl", collided=True, brakes=stop)
    status, evidence = judge(safe + [beyond, cut, unfiltered], tmp_path)
    assert status == PASS and "2 episode(s) outside the envelope" in evidence
    # the manifest's limit is the one judged against
    assert judge(safe + [beyond], tmp_path, ecbf={"stopping_row": True, "lead_decel_max_mps2": 10.0})[0] == FAIL
    # no stopping row: no stated limit; no emergency stop: not tested
    assert judge(safe, tmp_path, ecbf={"stopping_row": False})[0] == MISSING
    assert judge([ep()], tmp_path)[0] == MISSING


def test_envelope_reads_the_manifest_then_the_config(tmp_path):
    run = RunData(run_dir=tmp_path, manifest={"ecbf": {"stopping_row": True, "lead_decel_max_mps2": 7.5,
                                                       "delay_s": 0.2}})
    e = envelope(run)
    assert (e.lead_decel_max_mps2, e.delay_s) == (7.5, 0.2) and "manifest" in e.source
    run = RunData(run_dir=tmp_path, config={"ecbf": {"lead_decel_max_mps2": 6.0}})
    assert envelope(run).lead_decel_max_mps2 == 6.0
    assert envelope(RunData(run_dir=tmp_path)).lead_decel_max_mps2 == 8.0  # the ecbf section's default


def test_grid_table_names_why_it_shows_a_condition_that_is_not_the_papers(tmp_path):
    eps = []
    for i, cyc in enumerate(("nycc", "ftp75")):
        for c in ("baseline", "baseline_dwell", "baseline_tuned_ecbf", "rl_ecbf"):
            e = ep(f"r{i:06d}_nycc_{c}_s0", c)
            eps.append(dataclasses.replace(e, cycle=cyc, index=None, scenario={}))
    cap = _table2(RunData(run_dir=tmp_path, episodes=eps)).caption
    assert "nycc" in cap and "no ARTEMIS Urban condition" in cap and "first of its 2" in cap


# -- a small real randomized campaign -------------------------------------------------------------------

CAMPAIGN = """cycles: [us06, artemis_urban]
controllers: [baseline_ecbf]
seeds: [0]
workers: 2
traces: failures
randomized:
  scenarios: 16
  seed: 1
  window_s: 30
  initial_gap_m: [5, 25]
  grade_rad: [-0.06, -0.03]
  unfiltered_share: 0.6
  events: {emergency_brake: 0.9, brake_decel_mps2: [5, 12], brake_at_closest: 0.7, headway_s: [0.4, 1.0],
           cut_in: 0.3, cut_in_gap_m: [3, 10], stop_and_go: 0.3}
"""


@pytest.fixture(scope="module")
def randomized(tmp_path_factory):
    from ecoassist.pipelines.cli import main

    root = tmp_path_factory.mktemp("randomized")
    (root / "campaign.yaml").write_text(CAMPAIGN)
    run = root / "run"
    assert main(["evaluate", "--run", str(run), "--campaign", str(root / "campaign.yaml")]) == 0
    records = [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    return root, run, records, write_report(run, root / "out")


def _lead_classes(rec: dict, limit: float) -> set[str]:
    """The classification, independently from the raw record."""
    dur = rec["metrics"]["duration_s"]
    brakes = [b["decel_mps2"] for b in rec["scenario"].get("lead_brakes", []) if "headway_s" not in b
              and b["time_s"] < dur] + [e["decel_mps2"] for e in rec["events"] if e["event"] == "lead_brake"]
    out = set()
    if brakes:
        out.add(WITHIN if max(brakes) <= limit else BEYOND)
    if any(e["event"] == "cut_in" for e in rec["events"]):
        out.add(CUT_IN)
    if any(w["time_s"] < dur for w in rec["scenario"].get("stop_and_go", [])):
        out.add(STOP_AND_GO)
    return out or {NONE}


def test_section_numbers_match_the_records(randomized):
    _, run_dir, records, _ = randomized
    run = load_run(run_dir)
    s = safety_section(run)
    assert s is not None and run.randomized
    by_ctl: dict[str, list[dict]] = {}
    for r in records:
        by_ctl.setdefault(r["controller"], []).append(r)
    assert {"baseline_ecbf", "baseline_dwell"} <= by_ctl.keys()
    rows = {r[0]: r for r in s.summary.rows}
    for ctl, recs in by_ctl.items():
        hit = sum(r["metrics"]["collisions"] > 0 or r["metrics"]["z_min"] <= 0 for r in recs)
        lo, hi = wilson_interval(hit, len(recs))
        row = rows[ctl]
        assert row[2] == str(len(recs)) and row[4].startswith(f"{hit}/{len(recs)} = ")
        assert float(re.search(r"–([\d.]+) %\)", row[4]).group(1)) == pytest.approx(100 * hi, rel=3e-3, abs=0.05)
        assert math.isclose(float(row[6]), min(r["metrics"]["z_min"] for r in recs), rel_tol=1e-3, abs_tol=1e-3)
    # by lead event: each episode in one row (its primary class), classified from the raw record
    for row in s.by_event.rows:
        cls = row[0]
        for j, ctl in enumerate(c.split(":")[0] for c in s.by_event.columns[1:-3]):
            n = sum(primary_event(_lead_classes(r, 8.0)) == cls for r in by_ctl[ctl])
            assert row[1 + j] == "—" if n == 0 else row[1 + j].split(" ")[0].endswith(f"/{n}")
    # the distributions are the records' own values
    d = next(x for x in s.distributions if x.controller == "baseline_ecbf")
    assert sorted(d.z_min.tolist()) == sorted(r["metrics"]["z_min"] for r in by_ctl["baseline_ecbf"])
    # the failures table: the noteworthy episodes (collided or infeasible), each with a replay command
    bad = {r["key"] for r in records if r["metrics"]["collisions"] or r["metrics"]["infeasible_steps"]}
    assert {r[0] for r in s.failures.rows} == bad
    assert all(r[-1].endswith(f"--only {r[0]}") for r in s.failures.rows)
    assert "8 m/s²" in s.envelope_text and "Tested with the filter" in s.envelope_text


def test_report_has_the_section_and_the_full_list_beside_it(randomized):
    root, run_dir, records, result = randomized
    html = result.html.read_text()
    assert 'id="safety"' in html and "Safety at scale" in html and "Wilson" in html
    assert "R10" in html and "a randomized campaign has no paper condition" in html
    rows = list(csv.DictReader(io.StringIO(result.episodes_csv.read_text())))
    assert [r["key"] for r in rows] == [r["key"] for r in records]
    for row, rec in zip(rows, records, strict=True):
        assert float(row["z_min"]) == rec["metrics"]["z_min"] and row["controller"] == rec["controller"]
        assert set(row["lead_events"].split(";")) == _lead_classes(rec, 8.0)
    assert result.pdf.read_bytes().startswith(b"%PDF")


def test_a_replay_command_of_the_table_replays(randomized, tmp_path):
    from ecoassist.pipelines.cli import main

    root, run_dir, _, _ = randomized
    s = safety_section(load_run(run_dir))
    if not s.failures.rows:
        pytest.skip("the sample has no noteworthy episode")
    argv = shlex.split(s.failures.rows[0][-1].replace("CAMPAIGN.yaml", str(root / "campaign.yaml")))
    assert argv[0] == "ecoassist"
    assert main(argv[1:]) == 0


def test_many_episodes_are_summarised_not_listed(tmp_path):
    from ecoassist.reporting.content import build

    eps = [ep(f"r{i:06d}_nycc_{c}_s0", c, collided=(i == 7 and c == "rl"),
              brakes=[{"decel_mps2": 4.0 + i % 8, "time_s": 10.0}]) for i in range(70) for c in ("rl_ecbf", "rl")]
    run = RunData(run_dir=tmp_path, episodes=eps)
    c = build(run, evaluate(run))
    assert len(eps) > EPISODE_TABLE_MAX and not c.episodes.rows and "episodes.csv" in c.episodes.caption
    assert c.conditions is None and c.safety is not None  # randomized: the safety section summarises
    assert [r[0] for r in c.safety.failures.rows] == ["r000007_nycc_rl_s0"]
    assert c.episodes_csv.count("\n") == len(eps) + 1


def test_a_grid_is_summarised_by_condition(tmp_path):
    from ecoassist.reporting.content import CONDITION_ROWS_MAX, build
    from tests.reporting.fixtures import build_run

    run = load_run(build_run(tmp_path))
    c = build(run, evaluate(run))
    groups = {(e.condition, e.driver, e.controller) for e in run.episodes}
    assert c.conditions is not None and len(c.conditions.rows) == len(groups) <= CONDITION_ROWS_MAX
    rl = next(r for r in c.conditions.rows if r[4] == "conscientious" and r[5] == "rl_ecbf")
    assert rl[6] == "2" and "±" in rl[8]  # two seeds: mean ± std
    assert c.episodes.rows and c.errored is None  # a small run is still listed episode by episode


def test_errored_and_odd_episodes_do_not_break_the_section(tmp_path):
    odd = ep("r000002_nycc_baseline_ecbf_s0")
    odd = dataclasses.replace(odd, metrics={"collisions": 0.0, "duration_s": 30.0, "min_ttc_s": math.inf})
    eps = [ep("r000001_nycc_baseline_ecbf_s0", ok=False), odd, ep("r000003_nycc_rl_s0", "rl", collided=True)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = safety_section(RunData(run_dir=tmp_path, episodes=eps))
    rows = {r[0]: r for r in s.summary.rows}
    assert rows["baseline_ecbf"][2:4] == ["1", "1"] and rows["baseline_ecbf"][6] == "—"
    assert rows["rl"][4].startswith("1/1 = 100 %")
    assert [r[0] for r in s.failures.rows] == ["r000003_nycc_rl_s0"]
