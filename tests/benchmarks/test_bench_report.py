"""The report for a 10,000-episode randomized campaign: load, judge, build, HTML, PDF, in one run (target
<= 15 s). The records are synthetic (sampled like pipelines/campaign.py's, with metrics drawn to look like
a real campaign's: a few collisions, infeasible steps, lead events); the report computes every number and
figure of its safety section from them, as from a real run."""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np
from pypdf import PdfReader

from ecoassist.reporting import html, pdf
from ecoassist.reporting.content import build
from ecoassist.reporting.data import load_run
from ecoassist.reporting.report import write_report
from ecoassist.reporting.requirements import evaluate
from tests.benchmarks.conftest import table

N_EPISODES = 10_000
TARGET_S = 15.0
CYCLES = ("artemis_urban", "nycc", "ftp75", "us06", "hwfet", "wltc3b")


def synthetic_records(n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    out: list[dict] = []
    i = 0
    while len(out) < n:
        cycle = CYCLES[i % len(CYCLES)]
        driver = ("conscientious", "distracted")[int(rng.integers(2))]
        scenario: dict = {"start_s": float(rng.integers(0, 900)), "end_s": 45.0,
                          "lead_noise_mps": float(rng.uniform(0, 1)),
                          "driver_params": {"tau_s": float(rng.uniform(1, 2.5)),
                                            "a_max_mps2": float(rng.uniform(.8, 1.5))}}
        events: list[dict] = []
        if rng.uniform() < 0.5:
            decel = float(rng.uniform(2, 11))
            if rng.uniform() < 0.5:
                scenario["lead_brakes"] = [{"decel_mps2": decel, "time_s": float(rng.uniform(5, 20))}]
            else:
                scenario["lead_brakes"] = [{"decel_mps2": decel, "time_s": 5.0, "headway_s": 1.0}]
                if rng.uniform() < 0.6:
                    events.append({"event": "lead_brake", "time_s": float(rng.uniform(5, 40)), "decel_mps2": decel,
                                   "speed_mps": float(rng.uniform(5, 25)), "lead_speed_mps": 10.0,
                                   "gap_m": float(rng.uniform(5, 30))})
        if rng.uniform() < 0.15:
            events.append({"event": "cut_in", "time_s": float(rng.uniform(5, 25)), "gap_before_m": 40.0,
                           "gap_m": float(rng.uniform(5, 30))})
        if rng.uniform() < 0.15:
            scenario["stop_and_go"] = [{"time_s": 5.0, "period_s": 20.0, "depth": 0.5, "waves": 2}]
        ctls = ["baseline_ecbf", "rl_ecbf"] + (["baseline_dwell", "rl"] if rng.uniform() < 0.2 else [])
        for c in ctls:
            filtered = c.endswith("_ecbf")
            harsh = bool(scenario.get("lead_brakes")) and scenario["lead_brakes"][0]["decel_mps2"] > 8 or any(
                e["event"] == "cut_in" for e in events)
            collided = rng.uniform() < (0.01 if filtered else 0.05) * (4 if harsh else 0.2)
            z_min = float(rng.uniform(-1.5, 0)) if collided else float(2.0 + rng.gamma(1.0, 3.0) if filtered
                                                                       else rng.uniform(0.5, 20))
            metrics = {"steps": 450, "duration_s": float(rng.uniform(5, 45)) if collided else 45.0,
                       "distance_km": 0.3, "mpg": float(rng.normal(12, 2)), "l_per_100km": 20.0,
                       "a_rms": float(rng.uniform(.1, .6)), "z_mean": z_min + 8, "z_min": z_min,
                       "collisions": int(collided), "min_ttc_s": float(rng.gamma(2.0, 2.0)) if rng.uniform() < .9
                       else float("inf"), "shifts_per_km": 30.0,
                       "interventions": int(rng.integers(0, 200)) if filtered else 0,
                       "intervention_share": float(rng.uniform(0, .5)) if filtered else 0.0,
                       "infeasible_steps": int(rng.uniform() < 0.05) * int(rng.integers(1, 20)) if filtered else 0,
                       "jerk_rms": 1.0, "reward_mean": 0.8}
            seed = i % 2 if c.startswith("rl") else 0
            out.append({"key": f"r{i:06d}_{cycle}_{c}_s{seed}", "cycle": cycle,
                        "mass_kg": float(rng.uniform(3500, 20000)),
                        "grade_rad": float(rng.uniform(-.06, .06)), "driver": driver,
                        "initial_gap_m": float(rng.uniform(5, 80)), "controller": c, "seed": seed,
                        "scenario": scenario, "index": i, "status": "ok", "error": None, "metrics": metrics,
                        "trace": None, "events": events, "wall_s": 0.05})
        i += 1
    return out[:n]


def grid_records(n: int, seed: int = 1) -> list[dict]:
    """A grid campaign (cycles x masses x grades x drivers x controllers x seeds) as large as n."""
    rng = np.random.default_rng(seed)
    out: list[dict] = []
    ctls = [("baseline", 0), ("baseline_dwell", 0), ("baseline_ecbf", 0), ("baseline_tuned_ecbf", 0)]
    ctls += [(c, s) for c in ("rl_ecbf", "rl") for s in range(13)]
    for cycle in CYCLES:
        for m in np.linspace(3500, 20000, 7):
            for g in (-0.06, -0.02, 0.02, 0.06):
                for driver, gap in (("conscientious", 20.0), ("distracted", 350.0)):
                    for c, s in ctls:
                        z = float(rng.uniform(1.9, 15) if c.endswith("ecbf") else rng.uniform(-1, 15))
                        metrics = {"duration_s": 600.0, "mpg": float(rng.normal(10, 1)), "a_rms": 0.3,
                                   "z_mean": z + 10, "z_min": z, "collisions": int(z <= 0), "min_ttc_s": 3.0,
                                   "interventions": 10, "intervention_share": 0.05, "infeasible_steps": 0}
                        out.append({"key": f"{cycle}_m{m:g}_g{g:g}_{driver}_gap{gap:g}_{c}_s{s}", "cycle": cycle,
                                    "mass_kg": float(m), "grade_rad": g, "driver": driver, "initial_gap_m": gap,
                                    "controller": c, "seed": s, "status": "ok", "error": None, "metrics": metrics,
                                    "trace": None, "wall_s": 1.0})
    return out[:n]


def _bench(tmp_path: Path, records: list[dict], title: str):
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    (run / "eval" / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in records))
    (run / "manifest.json").write_text(json.dumps({"run": "bench-10k", "ecbf": {
        "stopping_row": True, "lead_decel_max_mps2": 8.0, "gains": [0.8, 2.0], "z0_m": 2.0}}))

    t0 = time.perf_counter()
    result = write_report(run, tmp_path / "out")
    total = time.perf_counter() - t0

    t = time.perf_counter()
    data = load_run(run)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    verdicts = evaluate(data)
    t_eval = time.perf_counter() - t
    t = time.perf_counter()
    content = build(data, verdicts)
    t_build = time.perf_counter() - t
    t = time.perf_counter()
    page = html.render(content)
    t_html = time.perf_counter() - t
    t = time.perf_counter()
    doc = pdf.render(content)
    t_pdf = time.perf_counter() - t

    size = {p.name: p.stat().st_size for p in (result.html, result.pdf, result.episodes_csv)}
    table(title, [
        ("write_report (all)", f"{total:.2f} s (target <= {TARGET_S:g} s)"),
        ("  load run", f"{t_load:.2f} s"), ("  requirements", f"{t_eval:.2f} s"), ("  content", f"{t_build:.2f} s"),
        ("  HTML", f"{t_html:.2f} s"), ("  PDF", f"{t_pdf:.2f} s"),
        *((name, f"{b / 1e6:.2f} MB") for name, b in size.items()),
        ("PDF pages", str(len(PdfReader(io.BytesIO(doc)).pages))),
    ])
    assert not content.episodes.rows and len(page) < 8_000_000
    assert result.episodes_csv is not None and result.episodes_csv.read_text().count("\n") == len(records) + 1
    assert total <= TARGET_S, f"report took {total:.1f} s for {len(records)} episodes"
    return content


def test_bench_report_10k_randomized(tmp_path):
    content = _bench(tmp_path, synthetic_records(N_EPISODES), f"report of a {N_EPISODES}-episode randomized campaign")
    assert content.safety is not None and content.conditions is None


def test_bench_report_10k_grid(tmp_path):
    content = _bench(tmp_path, grid_records(N_EPISODES), f"report of a {N_EPISODES}-episode grid campaign")
    assert content.safety is not None and content.conditions is not None
    assert len(content.conditions.rows) <= 240  # pooled by cycle x driver x controller
