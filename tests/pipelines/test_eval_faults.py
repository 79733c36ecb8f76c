"""Faults during an evaluation campaign: kill -9, a second process on the run, a full disk, a worker
that crashes. Each leaves the last good state, and the rerun finishes exactly the missing work."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ecoassist.io
import ecoassist.world.episode
from ecoassist.pipelines import episode_log
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_campaign, load_experiment
from ecoassist.pipelines.evaluate import campaign_status, evaluate, log_path
from tests.bad_input.harness import REPO, expect_clean_refusal

CFG = "name: t\necbf: {enabled: false}\n"
MASSES = [5000, 5500, 6000, 6500, 7000, 7500, 8000, 9000]


def _files(tmp_path: Path, masses=MASSES, workers: int = 1) -> tuple[Path, Path, Path]:
    (tmp_path / "cfg.yaml").write_text(CFG)
    (tmp_path / "campaign.yaml").write_text(
        f"cycles: [nycc]\nmasses_kg: {masses}\ndrivers: [{{name: conscientious, initial_gap_m: 20}}]\n"
        f"controllers: [baseline]\nworkers: {workers}\n")
    return tmp_path / "cfg.yaml", tmp_path / "campaign.yaml", tmp_path / "run"


def _keys(run: Path) -> list[str]:
    return [json.loads(line)["key"] for line in log_path(run).read_text().splitlines()]


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _env(tmp: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(tmp)}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_mid_campaign_then_rerun(tmp_path):
    """kill -9 of a 2-worker `evaluate`: its workers die with it and remove their temp directories;
    the rerun drives exactly the episodes without a record, and the log has one record per key."""
    cfg, camp, run = _files(tmp_path, workers=2)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    argv = [sys.executable, "-m", "ecoassist.pipelines", "evaluate", "--run", str(run), "--config", str(cfg),
            "--campaign", str(camp)]
    proc = subprocess.Popen(argv, cwd=REPO, env=_env(tmp), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (log_path(run).exists() and log_path(run).read_text().count("\n") >= 1):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no episode finished"
        time.sleep(0.02)
    workers = _children(proc.pid)
    proc.kill()
    proc.wait()
    assert workers
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    orphans = [p for p in workers if _alive(p)]
    for p in orphans:  # not to leave them behind when the test fails
        os.kill(p, signal.SIGKILL)
    assert not orphans, "pool workers outlived their parent"
    assert not list(tmp.iterdir()), f"left in the temp dir: {list(tmp.iterdir())}"

    before = set(_keys(run))
    assert 1 <= len(before) < len(MASSES)
    campaign = load_campaign(camp)
    again = evaluate(load_experiment(cfg), run, campaign, workers=1, progress=False)
    assert {r["key"] for r in again} == {f"nycc_m{m}_g0_conscientious_gap20_baseline_s0" for m in MASSES} - before
    keys = _keys(run)
    assert len(keys) == len(set(keys)) == len(MASSES) and campaign_status(run, campaign).complete


def _hold(run: Path) -> subprocess.Popen:
    code = ("import sys, time\nfrom pipelines.run_lock import run_lock\n"
            f"with run_lock({str(run)!r}, 'ecoassist evaluate --run {run}'):\n"
            "    print('locked', flush=True)\n    time.sleep(60)\n")
    holder = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=_env(Path(os.environ.get("TMPDIR", "/tmp"))),
                              stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    return holder


@pytest.mark.parametrize("command", ["evaluate", "train", "tune-baseline", "run"])
def test_second_process_on_a_locked_run_is_refused(tmp_path, capsys, command):
    cfg, camp, run = _files(tmp_path)
    run.mkdir()
    (run / "config.yaml").write_text(CFG)
    holder = _hold(run)
    try:
        out_opt = "--out" if command in ("train", "run") else "--run"
        argv = [command, "--config", str(cfg), out_opt, str(run)] + (["--campaign", str(camp)]
                                                                    if command == "evaluate" else [])
        line = expect_clean_refusal(argv, capsys, names=[str(run), "in use", f"pid {holder.pid}",
                                                         "ecoassist evaluate --run", "since"], watch=[run])
        assert line.count("\n") == 0
    finally:
        holder.kill()
        holder.wait()
    # killed with -9, the holder leaves no stale lock: the run can be taken at once
    from ecoassist.pipelines.run_lock import run_lock

    with run_lock(run, "test"):
        assert json.loads((run / ".lock").read_text())["pid"] == os.getpid()
    assert not (run / ".lock").exists()


def test_lock_leaves_no_half_made_run_directory(tmp_path):
    from ecoassist.pipelines.run_lock import run_lock

    with pytest.raises(RuntimeError), run_lock(tmp_path / "new" / "run"):
        raise RuntimeError("a config that fails after loading")
    assert not (tmp_path / "new" / "run").exists()


@pytest.mark.parametrize("where", ["log", "trace"])
def test_disk_full_keeps_the_last_good_state_and_the_rerun_finishes(tmp_path, monkeypatch, where):
    """ENOSPC on the 3rd record (a torn half line) or the 3rd trace (the atomic writer): the records
    before stay as they were, and the rerun drives the rest."""
    cfg_path, camp_path, run = _files(tmp_path, masses=MASSES[:5])
    cfg, campaign = load_experiment(cfg_path), load_campaign(camp_path)
    calls = {"n": 0}

    def full(real):
        def write(*args):
            calls["n"] += 1
            if calls["n"] == 3:
                if where == "log":
                    args[0].write(json.dumps(args[1])[:40])  # what fit before the disk filled up
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real(*args)
        return write

    if where == "log":
        monkeypatch.setattr(episode_log, "append_record", full(episode_log.append_record))
    else:
        monkeypatch.setattr(ecoassist.io, "write_atomic", full(ecoassist.io.write_atomic))
    with pytest.raises(OSError, match="No space left"):
        evaluate(cfg, run, campaign, progress=False)
    records, torn = episode_log.read_log(log_path(run))
    assert len(records) == 2 and torn == (1 if where == "log" else 0)
    assert all((run / "eval" / r["trace"]).exists() for r in records.values())
    assert not [p for p in (run / "eval").rglob("*.tmp")]  # no half-written trace left behind
    monkeypatch.undo()
    again = evaluate(cfg, run, campaign, progress=False)
    assert len(again) == 3 and not {r["key"] for r in again} & records.keys()
    keys = _keys(run)
    assert len(keys) == len(set(keys)) == 5 and campaign_status(run, campaign).complete


def test_a_crashing_worker_costs_only_its_episode(tmp_path, monkeypatch, capsys):
    """A segfault in a pool worker (as in a crashing FMU): a failed record naming the signal for that
    episode, the others finish, one error line and rc 1; no temp directory is left behind."""
    import faulthandler
    import tempfile

    real = ecoassist.world.episode.run_episode

    def crash(world, ctl, sc):
        if sc.mass_kg == 6000:
            faulthandler.disable()
            os.kill(os.getpid(), signal.SIGSEGV)
        return real(world, ctl, sc)

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setattr(ecoassist.world.episode, "run_episode", crash)  # the forked workers inherit it
    cfg, camp, run = _files(tmp_path, masses=MASSES[:4], workers=2)
    assert main(["evaluate", "--run", str(run), "--config", str(cfg), "--campaign", str(camp)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]
    assert len(err) == 1 and "1 episode(s) failed and 0 missing of 4" in err[0]
    records, _ = episode_log.read_log(log_path(run))
    failed = [r for r in records.values() if r["status"] != "ok"]
    assert len(records) == 4 and len(failed) == 1 and failed[0]["mass_kg"] == 6000
    assert "worker died (signal SIGSEGV) while running this episode" in failed[0]["error"]
    assert not list(tmp.iterdir())
