"""The SB3 peer (sb3_ecbf) in the report: its own column in Table 2, its rows by condition, its
training seeds beside the MPO's."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

from ecoassist.world.metrics import episode_metrics
from tests.reporting.fixtures import FUEL_DENSITY, STEP_S, build_run, episode_id, simulate, write_training


def _add_peer(run, seeds=(0, 1)) -> None:
    lines = []
    for driver in ("conscientious", "distracted"):
        for s in seeds:
            ep = replace(episode_id(driver, "rl_ecbf", s), controller="sb3_ecbf")
            m = episode_metrics(simulate(driver, "baseline_ecbf", s), STEP_S, FUEL_DENSITY)  # a plainer driver
            lines.append(json.dumps({"key": ep.key, **asdict(ep), "status": "ok", "error": None, "metrics": m,
                                     "trace": None, "wall_s": 1.0}))
    with (run / "eval" / "episodes.jsonl").open("a") as fh:
        fh.write("\n" + "\n".join(lines) + "\n")
    write_training(run / "peer", seeds=seeds)
    for s in seeds:
        (run / "peer" / "train" / f"seed{s}").rename(run / "train" / f"sb3_sac_seed{s}")


def test_the_peer_is_its_own_controller_in_the_report(tmp_path):
    from ecoassist.reporting.content import build
    from ecoassist.reporting.data import load_run
    from ecoassist.reporting.requirements import evaluate

    run = build_run(tmp_path)
    plain = build(load_run(run), evaluate(load_run(run)))
    assert "Peer: sb3_ecbf" not in plain.table2.columns  # no peer driven, no column

    _add_peer(run)
    data = load_run(run)
    content = build(data, evaluate(data))
    t2 = content.table2
    col = t2.columns.index("Peer: sb3_ecbf")
    mpg = next(r for r in t2.rows if r[0].startswith("MPG") and r[0] != "MPG change")
    assert "±" in mpg[col] and "MISSING" not in mpg[col]  # two seeds: mean ± std
    assert "sb3_ecbf" in t2.caption and "2 seed(s)" in t2.caption
    assert any("sb3_ecbf" in str(cell) for row in content.conditions.rows for cell in row)
    peer_rows = [r for r in content.training_table.rows if r[0].startswith("sb3_ecbf (SAC)")]
    assert [r[0] for r in peer_rows] == ["sb3_ecbf (SAC) 0", "sb3_ecbf (SAC) 1"]
    assert [r[5:7] for r in peer_rows] == [["6000", "0.6000"], ["6000", "0.8000"]]  # kept at step, reward
    assert len(content.training) == 2  # the curves stay the MPO's seeds
