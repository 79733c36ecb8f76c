"""Campaign throughput: episodes per minute of a randomized campaign (45 s windows, baseline behind the
default filter) on the local pool and on a local Ray, with 1 and 2 workers, measured in one run. Each
engine is timed on the campaign and on a 2-episode one: the difference is its steady throughput (what
a long campaign sees), the short one its start-up. Target: 2 workers >= 1.8x one worker on both
engines (steady); Ray's overhead per episode is its steady time per episode over the local pool's."""

from __future__ import annotations

import time

import pytest

from ecoassist.pipelines.config import load_campaign, load_experiment
from ecoassist.pipelines.evaluate import evaluate
from tests.benchmarks.conftest import table

pytest.importorskip("ray")
N_SCENARIOS, N_SHORT = 1500, 2
TARGET = 1.8


def _campaign(tmp_path, n: int):
    p = tmp_path / f"c{n}.yaml"
    p.write_text(f"cycles: [artemis_urban, nycc, wltc3b]\ncontrollers: [baseline_ecbf]\nseeds: [0]\n"
                 f"traces: failures\nrandomized: {{scenarios: {n}, seed: 9, window_s: 45}}\n")
    return load_campaign(p)


def test_bench_campaign_throughput(tmp_path):
    cfg = load_experiment("pipelines/configs/paper.yaml")
    long, short = _campaign(tmp_path, N_SCENARIOS), _campaign(tmp_path, N_SHORT)
    wall = {}
    for engine in ("local", "ray"):
        for workers in (1, 2):
            for n, camp in ((N_SCENARIOS, long), (N_SHORT, short)):
                t0 = time.perf_counter()
                recs = evaluate(cfg, tmp_path / f"{engine}{workers}_{n}", camp, workers=workers, progress=False,
                                engine=engine)
                wall[engine, workers, n] = time.perf_counter() - t0
                assert len(recs) == n and all(r["status"] == "ok" for r in recs)
    steady = {(e, w): (wall[e, w, N_SCENARIOS] - wall[e, w, N_SHORT]) / (N_SCENARIOS - N_SHORT)
              for e in ("local", "ray") for w in (1, 2)}
    x = {e: steady[e, 1] / steady[e, 2] for e in ("local", "ray")}
    rows = []
    for (e, w), s in steady.items():
        rows.append((f"{e}, {w} worker{'s' if w > 1 else ''}: episodes/min (steady; incl. start-up)",
                     f"{60 / s:.0f}; {60 * N_SCENARIOS / wall[e, w, N_SCENARIOS]:.0f}  "
                     f"(start-up {wall[e, w, N_SHORT]:.1f} s)"))
    rows += [(f"{e}: 2 workers / 1 worker (steady)", f"{x[e]:.2f}x  (target >= {TARGET}x)") for e in x]
    rows.append(("Ray's overhead per episode against the local pool (2 workers, steady)",
                 f"{(steady['ray', 2] - steady['local', 2]) * 1e3:.1f} ms"))
    table(f"randomized campaign, {N_SCENARIOS} episodes of 45 s, baseline_ecbf", rows)
    assert x["local"] >= TARGET and x["ray"] >= TARGET
