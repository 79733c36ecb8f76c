from __future__ import annotations

import dataclasses
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from pypdf import PdfReader

from ecoassist.reporting import REQUIREMENTS, Requirement, write_report
from ecoassist.reporting.data import Episode, RunData, load_run
from ecoassist.reporting.fmt import gnum, num
from ecoassist.reporting.requirements import ERROR, FAIL, MISSING, PASS, evaluate
from tests.reporting.fixtures import SEEDS, WARM_EPISODES, build_run

IDS = [r.id for r in REQUIREMENTS]


def verdicts_of(result) -> dict[str, str]:
    return {v.id: v.status for v in result.verdicts}


def junit_cases(path: Path) -> list[ET.Element]:
    root = ET.parse(path).getroot()
    return root.findall(".//testcase")


def pdf_pages(path: Path) -> int:
    return len(PdfReader(path).pages)


def bookmarks(outline: list) -> list[str]:
    """The PDF outline's titles, depth first."""
    out: list[str] = []
    for item in outline:
        out += bookmarks(item) if isinstance(item, list) else [item.title]
    return out


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    root = tmp_path_factory.mktemp("full")
    run = build_run(root)
    return run, write_report(run, root / "out")


# -- the complete run -----------------------------------------------------------------------------------


def test_complete_run_passes_everything(full):
    _, result = full
    # R10 (the stopping row's guarantee) needs emergency stops of the lead, which the paper's grid lacks
    assert verdicts_of(result) == dict.fromkeys(IDS, PASS) | {"R10": MISSING}, result.summary()


def test_html_is_self_contained_and_names_every_requirement(full):
    _, result = full
    html = result.html.read_text()
    for rid in IDS:
        assert f">{rid}<" in html
    assert html.count(">PASS<") >= len(IDS)
    assert "Plotly.newPlot" in html and "plotly.js" in html  # figures, and the library inlined
    assert len(re.findall(r"<script[^>]*>", html)) >= 4
    # offline: no script, style sheet or image fetched from anywhere
    assert not re.search(r"<(script|img|iframe)[^>]+src=[\"']?(https?:)?//", html, re.I)
    assert not re.search(r"<link[^>]+href=[\"']?(https?:)?//", html, re.I)
    assert not re.search(r"@import\s+url\(\s*[\"']?(https?:)?//", html, re.I)
    assert "data:image/png;base64," in html  # the feasibility map is embedded
    assert "C_d = 0.08" in html and "6.875" in html and "7.31" in html  # parameter set and paper Table 2
    assert "fmi2DoStep failed" in html  # the errored episode shows its message


def test_pdf_has_title_page_contents_bookmarks_and_the_episodes(full):
    _, result = full
    pdf = PdfReader(result.pdf)
    assert pdf.metadata.title.startswith("EcoAssist validation report")
    assert len(pdf.pages) >= 8  # title, contents, requirements, 2 figures, training, ECBF, FMU, episodes, inputs
    assert "EcoAssist validation report" in pdf.pages[0].extract_text()
    contents = pdf.pages[1].extract_text()
    assert "Contents" in contents and "Requirements" in contents and "Every episode" in contents
    marks = bookmarks(pdf.outline)
    for title in ("Provenance", "Requirements", "Paper Table 2 beside ours", "Fig. 3 — distracted driver",
                  "Training", "ECBF safety filter", "FMU check", "Evaluation episodes", "Every episode"):
        assert any(m.endswith(title) for m in marks), (title, marks)
    assert "episodes.csv" in pdf.attachments  # the full list travels with the PDF
    text = "".join(p.extract_text() for p in pdf.pages).replace("\u200b", "")
    assert "fmi2DoStep failed" in text and "page 3 of" in text  # the errored episode; running footer
    # the figures are vector graphics: no raster image on the figure pages
    fig3 = next(i for i, p in enumerate(pdf.pages) if "Fig. 3" in p.extract_text() and i > 1)
    assert not pdf.pages[fig3].images


def test_pdf_prints_hostile_text_as_text(tmp_path):
    """FMU names, paths and error messages are data, not Typst markup."""
    hostile = '#panic("boom") *x* $y$ ] [ \\ <lab> @ref // /* `raw` _u_ {z}'
    run = build_run(tmp_path / "r", errors={("conscientious", "rl_ecbf", 1): hostile})
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["fmu"]["model_name"] = hostile
    (run / "manifest.json").write_text(json.dumps(manifest))
    result = write_report(run, tmp_path / "out")
    text = "".join(p.extract_text() for p in PdfReader(result.pdf).pages).replace("\u200b", "")
    assert re.sub(r"\s+", "", hostile) in re.sub(r"\s+", "", text)


def test_junit_has_one_case_per_requirement(full):
    _, result = full
    cases = junit_cases(result.junit)
    assert [c.get("name").split(":")[0] for c in cases] == IDS
    assert not any(c.find("failure") is not None for c in cases)
    assert [c.get("name").split(":")[0] for c in cases if c.find("skipped") is not None] == ["R10"]  # no stops


def test_episode_log_last_record_wins_and_torn_line_is_ignored(full):
    run_dir, _ = full
    run = load_run(run_dir)
    assert run.torn_lines == 1
    keys = [e.key for e in run.episodes]
    assert len(keys) == len(set(keys)) == 16
    baseline = next(e for e in run.episodes if e.controller == "baseline" and e.driver == "conscientious")
    assert baseline.ok  # the stale error record was superseded
    assert sum(not e.ok for e in run.episodes) == 1


# -- verdicts from constructed runs ---------------------------------------------------------------------


def test_collision_of_rl_ecbf_fails_r1_r2_r6(tmp_path):
    run = build_run(tmp_path, collide={("distracted", "rl_ecbf", 1)})
    result = write_report(run, tmp_path / "out")
    v = verdicts_of(result)
    assert v["R1"] == v["R2"] == v["R6"] == FAIL
    assert v["R3"] == v["R5"] == v["R8"] == PASS
    cases = {c.get("name").split(":")[0]: c for c in junit_cases(result.junit)}
    failed = {k for k, c in cases.items() if c.find("failure") is not None}
    assert failed == {k for k, s in v.items() if s == FAIL}
    assert "distracted_gap350_rl_ecbf_s1" in cases["R1"].find("failure").get("message")


def test_missing_training_and_ecbf_are_missing_not_errors(tmp_path):
    run = build_run(tmp_path, train=False, ecbf=False, fmu_ok=False)
    result = write_report(run, tmp_path / "out")
    v = verdicts_of(result)
    assert v["R5"] == MISSING and v["R9"] == MISSING and v["R8"] == FAIL
    assert v["R1"] == PASS
    cases = {c.get("name").split(":")[0]: c for c in junit_cases(result.junit)}
    assert cases["R5"].find("skipped") is not None and cases["R9"].find("skipped") is not None
    assert cases["R8"].find("failure") is not None
    html = result.html.read_text()
    assert "no feasibility map" in html and "no training episode logs" in html


def test_training_collision_fails_r5(tmp_path):
    run = build_run(tmp_path, train_collisions=1, evaluate=False)
    v = verdicts_of(write_report(run, tmp_path / "out"))
    assert v["R5"] == FAIL
    assert v["R1"] == MISSING  # no evaluation at all


def test_errored_rl_ecbf_episode_makes_the_evidence_incomplete(tmp_path):
    run = build_run(tmp_path, errors={("conscientious", "rl_ecbf", 1): "ConfigError: policies/seed1.pt not found"})
    result = write_report(run, tmp_path / "out")
    v = verdicts_of(result)
    assert v["R1"] == v["R2"] == v["R3"] == v["R4"] == ERROR
    cases = {c.get("name").split(":")[0]: c for c in junit_cases(result.junit)}
    assert cases["R1"].find("error") is not None
    assert "seed1.pt not found" in result.html.read_text()


def test_empty_run_dir_gives_all_three_files_marked_missing(tmp_path):
    run = tmp_path / "empty"
    run.mkdir()
    result = write_report(run, tmp_path / "out")
    assert set(verdicts_of(result).values()) == {MISSING}
    html = result.html.read_text()
    assert "MISSING" in html and "Plotly" in html
    assert result.pdf.read_bytes().startswith(b"%PDF") and pdf_pages(result.pdf) >= 3
    cases = junit_cases(result.junit)
    assert len(cases) == len(IDS) and all(c.find("skipped") is not None for c in cases)


def test_unreadable_files_are_reported_not_raised(tmp_path):
    run = build_run(tmp_path, evaluate=False)
    (run / "manifest.json").write_text("{not json")
    (run / "config.yaml").write_text("name: [unclosed")
    (run / "train" / "seed0" / "episodes.csv").write_text("episode,return\n1,2\n3")  # torn row
    (run / "eval").mkdir()
    (run / "eval" / "episodes.jsonl").write_text(json.dumps({
        "key": "artemis_urban_m7500_g0_conscientious_gap20_rl_ecbf_s0", "cycle": "artemis_urban", "mass_kg": 7500,
        "grade_rad": 0, "driver": "conscientious",
        "initial_gap_m": 20, "controller": "rl_ecbf", "seed": 0, "status": "ok", "error": None,
        "metrics": {"mpg": 7.0, "z_min": 3.0, "collisions": 0, "a_rms": 0.2}, "trace": "traces/absent.csv"}) + "\n")
    result = write_report(run, tmp_path / "out")
    assert any(p.startswith("manifest.json") for p in result.problems)
    assert any(p.startswith("config.yaml") for p in result.problems)
    assert any("absent.csv" in p for p in result.problems)
    assert verdicts_of(result)["R1"] == PASS
    assert "trace of artemis_urban_m7500_g0_conscientious_gap20_rl_ecbf_s0 is absent" in result.html.read_text()


# -- requirement logic on hand-made episodes ------------------------------------------------------------


def ep(controller: str, driver: str = "conscientious", seed: int = 0, **metrics: float) -> Episode:
    gap = 20.0 if driver == "conscientious" else 350.0
    m = {"mpg": 7.0, "a_rms": 0.3, "z_min": 5.0, "z_mean": 15.0, "collisions": 0.0, "interventions": 0.0,
         "infeasible_steps": 0.0, "intervention_share": 0.0, "duration_s": 100.0, **metrics}
    return Episode(cycle="artemis_urban", mass_kg=7500.0, grade_rad=0.0,
                   driver=driver, initial_gap_m=gap, controller=controller, seed=seed, status="ok", error=None,
                   metrics=m, trace=None, wall_s=1.0)


def judge(tmp_path: Path, episodes: list[Episode], **config) -> dict[str, tuple[str, str]]:
    run = RunData(run_dir=tmp_path, episodes=episodes, config=config or None)
    return {v.id: (v.status, v.evidence) for v in evaluate(run)}


def test_r3_r4_compare_mean_over_seeds_with_the_literal_baseline(tmp_path):
    eps = [ep("baseline", mpg=7.0, a_rms=0.30), ep("baseline_dwell", mpg=7.5, a_rms=0.25),
           ep("rl_ecbf", seed=0, mpg=7.4, a_rms=0.2), ep("rl_ecbf", seed=1, mpg=7.2, a_rms=0.36)]
    v = judge(tmp_path, eps)
    assert v["R3"][0] == PASS  # 7.3 >= 7.0, though below baseline_dwell (shown, not judged)
    assert "+4.29 %" in v["R3"][1] and "-2.67 %" in v["R3"][1]
    assert v["R4"][0] == PASS  # mean 0.28 <= 0.3
    eps[2] = ep("rl_ecbf", seed=0, mpg=6.0, a_rms=0.5)
    v = judge(tmp_path, eps)
    assert v["R3"][0] == FAIL and v["R4"][0] == FAIL


def test_r3b_r4b_r4c_judge_against_the_tuned_baseline(tmp_path):
    eps = [ep("baseline_dwell", mpg=7.5, a_rms=0.25), ep("baseline_tuned_ecbf", mpg=7.2, a_rms=0.28),
           ep("rl_ecbf", seed=0, mpg=7.4, a_rms=0.27), ep("rl_ecbf", seed=1, mpg=7.1, a_rms=0.27)]
    v = judge(tmp_path, eps)
    assert v["R3b"][0] == PASS and "vs baseline_dwell 7.500 (-3.33 %)" in v["R3b"][1]  # 7.25 >= 7.2
    assert v["R4b"][0] == PASS  # 0.27 <= 0.28
    assert v["R4c"][0] == FAIL and "1 of 2 seeds" in v["R4c"][1]  # seed 1's MPG is below the tuned baseline's
    eps[3] = ep("rl_ecbf", seed=1, mpg=7.2, a_rms=0.28)
    assert judge(tmp_path, eps)["R4c"][0] == PASS  # equal counts as not worse
    assert judge(tmp_path, eps[:1] + eps[2:])["R4c"][0] == MISSING


def test_r2_uses_z0_from_the_config(tmp_path):
    eps = [ep("rl_ecbf", z_min=2.95)]
    assert judge(tmp_path, eps)["R2"][0] == PASS  # default z0 = 2 m
    assert judge(tmp_path, eps, ecbf={"z0_m": 3.2})["R2"][0] == FAIL
    assert judge(tmp_path, [ep("rl_ecbf", z_min=math.nan)])["R2"][0] == FAIL


def test_r6_needs_the_unfiltered_run_to_collide(tmp_path):
    def distracted(**hit: bool) -> list[Episode]:
        return [ep(c, "distracted", collisions=float(hit.get(c, False)), z_min=-0.5 if hit.get(c) else 4.0)
                for c in ("baseline", "baseline_dwell", "baseline_ecbf", "rl_ecbf", "rl")]

    assert judge(tmp_path, distracted(baseline_dwell=True))["R6"][0] == PASS
    assert judge(tmp_path, distracted(rl=True))["R6"][0] == PASS
    status, evidence = judge(tmp_path, distracted())["R6"]
    assert status == FAIL and "not shown" in evidence
    assert judge(tmp_path, distracted(rl=True, baseline_ecbf=True))["R6"][0] == FAIL
    partial = [e for e in distracted(rl=True) if e.controller != "baseline_ecbf"]
    assert judge(tmp_path, partial)["R6"][0] == MISSING
    # the tuned baseline is filtered too: judged where it ran, not required where it did not
    tuned = [ep("baseline_tuned_ecbf", "distracted", collisions=1.0, z_min=-0.5)]
    assert judge(tmp_path, distracted(rl=True) + tuned)["R6"][0] == FAIL
    # a second cycle where no unfiltered controller collides neither passes nor fails R6
    calm = [dataclasses.replace(e, cycle="hwfet") for e in distracted()]
    status, evidence = judge(tmp_path, distracted(rl=True) + calm)["R6"]
    assert status == PASS and "not shown here" in evidence


def test_r7_requires_interventions_reported(tmp_path):
    assert judge(tmp_path, [ep("rl_ecbf", interventions=3.0)])["R7"][0] == PASS
    bare = ep("rl_ecbf")
    bare.metrics.pop("infeasible_steps")
    assert judge(tmp_path, [bare])["R7"][0] == FAIL
    assert judge(tmp_path, [ep("baseline")])["R7"][0] == MISSING


def test_a_crashing_check_is_an_error_verdict(tmp_path):
    def boom(run):
        raise ZeroDivisionError("division by zero")

    extra = (*REQUIREMENTS, Requirement("R99", "A broken check.", boom))
    v = evaluate(RunData(run_dir=tmp_path), extra)
    assert v[-1].status == ERROR and "ZeroDivisionError" in v[-1].evidence
    assert len(v) == len(REQUIREMENTS) + 1


# -- formatting --------------------------------------------------------------------------------------


def test_number_formatting():
    assert num(6.875) == "6.875" and num(0.38) == "0.3800" and num(12345.6) == "12346" and num(9.99996) == "10.00"
    assert num(math.nan) == "NaN" and num(math.inf) == "∞" and num(None) == "—" and num(3.1e-15) == "3.1e-15"
    assert gnum(0.8) == "0.8" and gnum(2.0) == "2" and gnum(1e-9) == "1e-9"


def test_garbled_trace_and_ok_record_without_metrics_do_not_crash(tmp_path):
    run = build_run(tmp_path, train=False)
    trace = next((run / "eval" / "traces").glob("*distracted*rl_ecbf_s0.csv"))
    trace.write_text("time_s,speed,gear\nabc,def,ghi\nnan,1,x\n")
    log = run / "eval" / "episodes.jsonl"
    rec = json.loads(log.read_text().splitlines()[1])
    log.write_text(log.read_text() + "\n" + json.dumps({**rec, "metrics": None}) + "\n")  # now the last record
    result = write_report(run, tmp_path / "out")
    assert result.pdf.read_bytes().startswith(b"%PDF")
    assert "recorded as ok, but without metrics" in result.html.read_text()


def test_training_marks_the_warm_start_and_the_kept_policy(tmp_path):
    """The training figure knows where MPO starts and which validated policy was kept, and Figs. 3-4
    show the seed that validated best in training (seed 1 here), not simply the lowest."""
    from ecoassist.reporting.content import build
    from ecoassist.reporting.data import load_run
    from ecoassist.reporting.requirements import evaluate

    data = load_run(build_run(tmp_path))
    content = build(data, evaluate(data))
    assert [c.mpo_start for c in content.training] == [WARM_EPISODES + 1] * len(SEEDS)
    assert [c.kept for c in content.training] == [(6000.0, 0.6 + 0.2 * s) for s in SEEDS]
    assert all("rl_ecbf seed 1 " in f.caption for f in content.figures)
    assert content.training_table.rows[1][5:7] == ["6000", "0.8000"]  # kept at step, its validation reward


def test_baseline_dwell_sweep_is_shown_with_the_chosen_dwell(full, tmp_path):
    from ecoassist.reporting.content import build
    from tests.reporting.fixtures import TUNING_CHOSEN_S

    run_dir, result = full
    data = load_run(run_dir)
    content = build(data, evaluate(data))
    sw = content.dwell_sweep
    assert sw is not None and sw.chosen_s == TUNING_CHOSEN_S and sw.continuity_s == 2.0
    assert list(sw.dwell_s) == [1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0]
    notes = {r[0]: r[-1] for r in content.dwell_table.rows}
    assert notes["3"] == "chosen" and notes["2"] == "baseline_ecbf" and notes["8"] == "–"
    assert "Ours: baseline_tuned_ecbf" in content.table2.columns
    assert "vs baseline_tuned_ecbf" in content.table2.rows[1][-1] and "(3 s)" in content.table2.caption
    html = result.html.read_text()
    assert 'id="tuning"' in html and "Baseline dwell tuned on the validation episodes" in html
    assert "baseline_tuned_ecbf" in html
    # a run without the sweep says so
    bare = write_report(build_run(tmp_path, tuning=False, train=False), tmp_path / "out")
    assert "no baseline dwell sweep" in bare.html.read_text()
    assert bare.pdf.read_bytes().startswith(b"%PDF")
