"""`train --resume` restores everything the run's outcome depends on: resumed at an episode end it
continues exactly as the run would have; killed (-9) after a checkpoint it loses at most one
checkpoint interval, keeps the best policy and its score, and its logs count every episode once."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ecoassist.agents.mpo.checkpoint import read_checkpoint
from ecoassist.pipelines.cli import main
from tests.bad_input.harness import REPO
from tests.pipelines.tiny_training import tiny_config


def _rows(run: Path) -> list[dict]:
    with (run / "train" / "seed0" / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


def _summary(run: Path) -> dict:
    return json.loads((run / "train" / "seed0" / "summary.json").read_text())


def _same_run(a: Path, b: Path) -> None:
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in _rows(a)] == \
        [{k: v for k, v in r.items() if k not in drop} for r in _rows(b)]
    sa, sb = _summary(a), _summary(b)
    assert sa["validation"] == sb["validation"] and sa["warm_start"] == sb["warm_start"]
    assert (sa["total_steps"], sa["learner_steps"], sa["episodes"]) == (sb["total_steps"], sb["learner_steps"],
                                                                          sb["episodes"])
    pa, pb = (read_checkpoint(r / "policies" / "seed0.pt") for r in (a, b))
    assert pa["extra"] == pb["extra"]


def test_resume_at_an_episode_end_continues_exactly(tmp_path, truck_fmu, capsys):
    """Stopped at step 100 (an episode end) and resumed to 160: the same episodes, validations, kept
    policy and learner steps as one run to 160 (replay, RNGs, scenario stream, the world's power-reserve
    fit and the validator's best all restored)."""
    cfg = str(tiny_config(tmp_path))
    assert main(["train", "--config", cfg, "--out", str(tmp_path / "straight")]) == 0
    assert main(["train", "--config", cfg, "--out", str(tmp_path / "resumed"), "--steps", "100"]) == 0
    assert main(["train", "--config", cfg, "--out", str(tmp_path / "resumed"), "--resume"]) == 0
    assert "replay of 100 steps restored" in capsys.readouterr().out
    _same_run(tmp_path / "straight", tmp_path / "resumed")
    assert _summary(tmp_path / "resumed")["resumed"] == [{"at_step": 100, "replay_steps": 100}]
    # a finished run resumed: nothing to redo, nothing changes
    before = (tmp_path / "resumed" / "train" / "seed0" / "episodes.csv").read_bytes()
    assert main(["train", "--config", cfg, "--out", str(tmp_path / "resumed"), "--resume"]) == 0
    assert (tmp_path / "resumed" / "train" / "seed0" / "episodes.csv").read_bytes() == before
    assert _summary(tmp_path / "resumed")["validation"] == _summary(tmp_path / "straight")["validation"]


def _start(argv: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, "-m", "ecoassist.pipelines", *argv], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_kill_9_then_resume_loses_at_most_one_interval(tmp_path, truck_fmu):
    interval = 40
    cfg = str(tiny_config(tmp_path, total_steps=400, checkpoint_every=interval))
    run = tmp_path / "run"
    ckpt = run / "checkpoints" / "seed0.pt"
    log = run / "train" / "seed0" / "episodes.csv"
    proc = _start(["train", "--config", cfg, "--out", str(run)])
    deadline = time.monotonic() + 60
    try:  # killed once it has checkpointed during MPO (past the warm start's) and logged a few episodes
        while time.monotonic() < deadline and proc.poll() is None:
            if ckpt.exists() and log.exists() and len(log.read_text().splitlines()) > 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"the run ended before it could be killed:\n{proc.stdout.read()}"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    rows_at_kill = _rows(run)
    at_kill = read_checkpoint(ckpt)
    training = at_kill["extra"]["training"]
    done_at_kill = 20 + sum(int(r["agent_steps"]) for r in rows_at_kill)  # 20 critic-only steps before the rows
    assert at_kill["counters"]["env_steps"] >= done_at_kill - interval  # at most one interval lost
    history_at_kill = training["validator"]["history"]
    assert history_at_kill and training["warm_start"] is not None

    resumed = subprocess.run([sys.executable, "-m", "ecoassist.pipelines", "train", "--config", cfg, "--out", str(run),
                              "--resume"], cwd=REPO, capture_output=True, text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
    assert resumed.returncode == 0, resumed.stderr
    assert f"at step {at_kill['counters']['env_steps']}" in resumed.stdout
    s, rows, final = _summary(run), _rows(run), read_checkpoint(ckpt)
    assert s["total_steps"] == 400
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))  # none twice, none missing
    assert s["episodes"] == len(rows) == final["counters"]["episodes"] == s["agent_episodes"]
    assert rows[: training["log"]["episodes"]] == rows_at_kill[: training["log"]["episodes"]]
    assert s["collisions"] == sum(int(r["collision"]) for r in rows)
    # the validation history before the checkpoint is kept; no step validated twice
    assert s["validation"][: len(history_at_kill)] == history_at_kill
    steps = [v["env_steps"] for v in s["validation"]]
    assert steps == sorted(set(steps))
    # the kept policy is the best validated one, and its score is the best
    best = max((v for v in s["validation"] if not v["collisions"]), key=lambda v: v["reward_mean"])
    assert read_checkpoint(run / "policies" / "seed0.pt")["extra"]["validation"] == {**best, "kept": True}
    assert s["warm_start"] == training["warm_start"]
    assert s["resumed"] == [{"at_step": at_kill["counters"]["env_steps"], "replay_steps":
                             at_kill["counters"]["env_steps"]}]
    assert not list(run.rglob(".*.tmp"))


def test_seeds_trained_in_parallel_workers_match_one_after_another(tmp_path):
    """`train --seeds 0 1 --workers 2` (processes or Ray tasks): the same policies and logs as one seed
    after the other."""
    import json

    from ecoassist.pipelines.cli import main
    from tests.pipelines.tiny_training import tiny_config

    cfg = tiny_config(tmp_path, total_steps=80)
    runs = (("serial", ["--workers", "1"]), ("parallel", ["--workers", "2"]),
            ("ray", ["--engine", "ray", "--workers", "2"]))
    for name, extra in runs:
        assert main(["train", "--config", str(cfg), "--seeds", "0", "1", *extra, "--out", str(tmp_path / name)]) == 0
    import torch

    def without_wall_time(path: Path) -> list[dict]:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(path.open())]

    for seed in (0, 1):
        for other in ("parallel", "ray"):
            a, b = (json.loads((tmp_path / n / "train" / f"seed{seed}" / "summary.json").read_text())
                    for n in ("serial", other))
            assert a["validation"] == b["validation"] and a["learner_steps"] == b["learner_steps"]
            nets = [torch.load(tmp_path / n / "policies" / f"seed{seed}.pt", weights_only=True)["networks"]
                    for n in ("serial", other)]
            for part in nets[0]:
                for name, tensor in nets[0][part].items():
                    assert torch.equal(tensor, nets[1][part][name]), (other, seed, part, name)
            assert (without_wall_time(tmp_path / "serial" / "train" / f"seed{seed}" / "episodes.csv")
                    == without_wall_time(tmp_path / other / "train" / f"seed{seed}" / "episodes.csv"))
