"""Campaign throughput: episodes per minute of a randomized campaign (45 s windows, baseline behind the
default filter) on the local pool with 1 and 2 workers and on a local Ray with 2 workers, measured in
one run, wall time including each engine's start-up. Target: 2 workers >= 1.8x one worker, for both
engines; Ray's overhead per episode is the difference to the local pool with 2 workers."""

from __future__ import annotations

import time

import pytest

from pipelines.config import load_campaign, load_experiment
from pipelines.evaluate import evaluate
from tests.benchmarks.conftest import table

pytest.importorskip("ray")
N_SCENARIOS = 1500
TARGET = 1.8
CAMPAIGN = f"""cycles: [artemis_urban, nycc, wltc3b]
controllers: [baseline_ecbf]
seeds: [0]
traces: failures
randomized: {{scenarios: {N_SCENARIOS}, seed: 9, window_s: 45}}
"""


def test_bench_campaign_throughput(tmp_path):
    cfg = load_experiment("pipelines/configs/paper.yaml")
    (tmp_path / "c.yaml").write_text(CAMPAIGN)
    camp = load_campaign(tmp_path / "c.yaml")
    walls = {}
    for name, engine, workers in (("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2),
                                  ("ray, 2 workers", "ray", 2)):
        t0 = time.perf_counter()
        recs = evaluate(cfg, tmp_path / name.replace(", ", "_").replace(" ", ""), camp, workers=workers,
                        progress=False, engine=engine)
        walls[name] = time.perf_counter() - t0
        assert len(recs) == N_SCENARIOS and all(r["status"] == "ok" for r in recs)
    per_min = {k: N_SCENARIOS / w * 60 for k, w in walls.items()}
    local_x = walls["local, 1 worker"] / walls["local, 2 workers"]
    ray_x = walls["local, 1 worker"] / walls["ray, 2 workers"]
    overhead_ms = (walls["ray, 2 workers"] - walls["local, 2 workers"]) / N_SCENARIOS * 1e3
    table(f"randomized campaign, {N_SCENARIOS} episodes of 45 s (episodes/min, wall incl. start-up)", [
        *((k, f"{v:.0f}") for k, v in per_min.items()),
        ("local: 2 workers / 1 worker", f"{local_x:.2f}x  (target >= {TARGET}x)"),
        ("ray 2 workers / local 1 worker", f"{ray_x:.2f}x  (target >= {TARGET}x)"),
        ("Ray's overhead per episode against the local pool", f"{overhead_ms:.1f} ms"),
    ])
    assert local_x >= TARGET and ray_x >= TARGET
