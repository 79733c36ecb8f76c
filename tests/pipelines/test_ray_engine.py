"""The same campaign through the local pool and through Ray (a local Ray on 127.0.0.1) gives the same
per-episode records."""

from __future__ import annotations

import pytest

from ecoassist.pipelines.cli import main
from ecoassist.pipelines.episode_log import read_log
from ecoassist.pipelines.evaluate import log_path

pytest.importorskip("ray")

CAMPAIGN = """cycles: [nycc]
controllers: [baseline_ecbf, baseline]
seeds: [0]
workers: 2
randomized:
  scenarios: 4
  seed: 5
  window_s: 25
  events: {emergency_brake: 0.8, cut_in: 0.3}
"""


def _comparable(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k != "wall_s"}


@pytest.mark.slow
def test_ray_and_local_give_identical_records(tmp_path):
    p = tmp_path / "campaign.yaml"
    p.write_text(CAMPAIGN)
    for engine in ("local", "ray"):
        assert main(["evaluate", "--run", str(tmp_path / engine), "--campaign", str(p), "--engine", engine]) == 0
    local, _ = read_log(log_path(tmp_path / "local"))
    ray_, _ = read_log(log_path(tmp_path / "ray"))
    assert len(local) == 8 and local.keys() == ray_.keys()
    for key in local:
        assert _comparable(local[key]) == _comparable(ray_[key]), key
    for engine in ("local", "ray"):
        for rec in (local if engine == "local" else ray_).values():
            if rec["trace"]:
                assert ((tmp_path / "local" / "eval" / rec["trace"]).read_bytes()
                        == (tmp_path / "ray" / "eval" / rec["trace"]).read_bytes())
