"""`ecoassist run` (`make run`): the main job on the embedded default. Build and check the FMU,
generate and verify the ECBF C code, draw its feasibility map, tune the baseline's dwell on the
validation episodes, evaluate the shipped trained policies (or retrain with --train) against the
baselines on ARTEMIS Urban for the conscientious and the distracted driver, and write the validation
report."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ecoassist.errors import FmuError
from ecoassist.io import copy_atomic, write_json_atomic
from ecoassist.models.parameters import DEFAULT_MASS_KG
from ecoassist.pipelines.assembly import plant_setup
from ecoassist.pipelines.campaign import PEER_ACTION, PEERS, controller_seeds
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.pipelines.evaluate import campaign_status, evaluate, policy_path
from ecoassist.pipelines.provenance import manifest, sha256_file, write_foreign_plant_record
from ecoassist.pipelines.tune_baseline import TUNING_FILE, tune_baseline

SHIPPED = Path(__file__).resolve().parent / "policies"


def shipped_dir(cfg: ExperimentConfig) -> Path:
    return SHIPPED / (cfg.shipped_policies or cfg.name)


def _stage(title: str) -> float:
    print(f"\n== {title}", flush=True)
    return time.perf_counter()


def check_shipped_plant(cfg: ExperimentConfig, spec) -> None:
    """The shipped policies were trained on the plant of their resolved config (beside them): refuse them
    for another plant (their own files may predate the fingerprints), unless the campaign allows it."""
    from ecoassist.errors import CheckpointError
    from ecoassist.pipelines.assembly import plant_fingerprint, vehicle_of
    from ecoassist.pipelines.config import load_experiment

    trained = shipped_dir(cfg) / "config.yaml"
    if cfg.campaign.allow_other_plant or not trained.exists():
        return
    theirs, ours = plant_fingerprint(vehicle_of(load_experiment(trained))[0]), plant_fingerprint(spec)
    if theirs != ours:
        raise CheckpointError(f"{shipped_dir(cfg)}: the shipped policies were trained on another plant "
                              f"('{theirs['vehicle']}', {theirs['gears']} gears), not on this one "
                              f"('{ours['vehicle']}', {ours['gears']} gears): train for this plant "
                              "(`ecoassist run --train`), or pass --allow-other-plant")


def install_shipped_policies(cfg: ExperimentConfig, run_dir: Path) -> list[int]:
    """Copy the shipped policies and their training logs into the run; returns the seeds found."""
    src = shipped_dir(cfg)
    seeds = []
    for seed in cfg.campaign.seeds:
        pol = src / f"seed{seed}.pt"
        if not pol.exists():
            continue
        copy_atomic(pol, policy_path(run_dir, seed))
        log_src = src / "train" / f"seed{seed}"
        if log_src.is_dir():
            copy_atomic(log_src, run_dir / "train" / f"seed{seed}")
        seeds.append(seed)
    for peer in (c for c in cfg.campaign.controllers if c in PEERS):  # the SB3 peers', where shipped
        for seed in controller_seeds(cfg.campaign, peer):
            pol = src / policy_path(Path(), seed, peer).name  # shipped beside the MPO's, not in policies/
            if pol.exists():
                copy_atomic(pol, policy_path(run_dir, seed, peer))
                log_src = src / "train" / f"{PEERS[peer]}{seed}"
                if log_src.is_dir():
                    copy_atomic(log_src, run_dir / "train" / log_src.name)
    return seeds


def with_policy_dwell_of(cfg: ExperimentConfig, trained_config: Path) -> ExperimentConfig:
    """cfg with the baseline dwell the policies were trained with (their resolved config), where cfg
    leaves it to the tuning."""
    from ecoassist.pipelines.config import load_experiment

    if cfg.training.policy.baseline_dwell_s is not None or not trained_config.exists():
        return cfg
    dwell = load_experiment(trained_config).training.policy.baseline_dwell_s
    return cfg.model_copy(update={"training": cfg.training.model_copy(
        update={"policy": cfg.training.policy.model_copy(update={"baseline_dwell_s": dwell})})})


def run_main(cfg: ExperimentConfig, train: bool = False, out: Path | None = None,
             report_dir: Path | None = None, steps: int | None = None) -> int:
    from ecoassist.pipelines.ecbf_stage import ecbf_artifacts
    from ecoassist.plant.check import check_fmu
    from ecoassist.reporting import write_report

    t_start = time.perf_counter()
    run_dir = out or Path("runs") / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)

    _stage("FMU: build and check")
    setup = plant_setup(cfg)
    check = check_fmu(setup.fmu_path, setup.map_path)
    print(check.summary())
    write_json_atomic(run_dir / "fmu_check.json", check.to_json())
    if check.crash:
        raise FmuError(check.crash)
    write_foreign_plant_record(cfg, setup, run_dir, check.reset_strategy)

    _stage("ECBF: derive, generate C, verify back-to-back, feasibility map")
    ecbf = ecbf_artifacts(cfg, setup, run_dir / "ecbf")

    if train:
        from ecoassist.pipelines.train import train_seeds

        _stage("training from scratch")
        seeds = list(cfg.campaign.seeds)
        # side by side, one process each, as many as the campaign has workers (its cores)
        train_seeds(cfg, run_dir, seeds, min(len(seeds), cfg.campaign.workers), total_steps=steps)
        for peer in (c for c in cfg.campaign.controllers if c in PEERS):
            from ecoassist.pipelines.train_sb3 import train_sac

            for seed in controller_seeds(cfg.campaign, peer):
                train_sac(cfg, run_dir, seed=seed, total_steps=steps, action=PEER_ACTION[peer])
    else:
        _stage("policies")
        seeds = [s for s in cfg.campaign.seeds if policy_path(run_dir, s).exists()]
        if seeds:
            print(f"the run's own policies for seeds {seeds} ({run_dir / 'policies'})")
        else:
            check_shipped_plant(cfg, setup.spec)
            seeds = install_shipped_policies(cfg, run_dir)
            print(f"shipped policies for seeds {seeds} from {shipped_dir(cfg)}" if seeds else
                  f"no shipped policies in {shipped_dir(cfg)}: evaluating the baselines only (RL rows MISSING)")
        # the policies correct the baseline they were trained with: take its dwell from their config
        cfg = with_policy_dwell_of(cfg, run_dir / "config.yaml" if (run_dir / "config.yaml").exists()
                                   else shipped_dir(cfg) / "config.yaml")
    campaign = cfg.campaign
    # the SB3 peers: the seeds whose policies every peer of the campaign has; a peer without any is dropped
    have = {c: {s for s in controller_seeds(campaign, c) if policy_path(run_dir, s, c).exists()}
            for c in campaign.controllers if c in PEERS}
    for c in [c for c, found in have.items() if not found]:
        print(f"no SB3 peer policies (policies/{PEERS[c]}<k>.pt): its rows ({c}) MISSING")
        del have[c]
    peer_seeds = sorted(set.intersection(*have.values())) if have else []
    dropped = ({"rl_ecbf", "rl"} if not seeds else set()) | {c for c in PEERS if c not in have or not peer_seeds}
    campaign = campaign.model_copy(update={"controllers": [c for c in campaign.controllers if c not in dropped],
                                           "seeds": seeds or campaign.seeds, "sb3_seeds": peer_seeds or None})

    _stage("baseline: dwell tuned on the validation episodes")
    tuning = tune_baseline(cfg, setup, run_dir)

    _stage("evaluation campaign")
    evaluate(cfg, run_dir, campaign)
    status = campaign_status(run_dir, campaign)

    checkpoints = {f"seed{s}": {"path": str(policy_path(run_dir, s)), "sha256": sha256_file(policy_path(run_dir, s))}
                   for s in seeds}
    checkpoints |= {f"{PEERS[c]}{s}": {"path": str(policy_path(run_dir, s, c)),
                                       "sha256": sha256_file(policy_path(run_dir, s, c))}
                    for c in have for s in peer_seeds}
    write_json_atomic(run_dir / "manifest.json", manifest(cfg, setup, {
        "run": run_dir.name, "ecbf": ecbf, "checkpoints": checkpoints,
        "baseline_tuning": {"path": str(run_dir / TUNING_FILE), "chosen_dwell_s": tuning["chosen_dwell_s"],
                            "sha256": sha256_file(run_dir / TUNING_FILE)}}))
    if setup.params is not None and "artemis_urban" in campaign.cycles and DEFAULT_MASS_KG in campaign.masses_kg:
        _stage(f"optimal-control bound (ARTEMIS Urban, conscientious, {DEFAULT_MASS_KG / 1000:g} t; coarse grid, "
               "cached)")
        from ecoassist.pipelines.bound_cli import bound_for_run

        bound_for_run(cfg, run_dir)  # the built-in truck's symbolic model only

    _stage("report")
    result = write_report(run_dir, report_dir or Path("reports") / run_dir.name)
    print(f"\nreport: {result.html}\n        {result.pdf}\n        {result.junit}")
    print(f"done in {time.perf_counter() - t_start:.0f} s")
    if not status.complete:
        print(f"ecoassist run: error: {run_dir / 'eval'}: {status.failed} episode(s) failed and {status.missing} "
              f"missing of {status.total} (the report marks them); rerun the same command to retry them",
              file=sys.stderr)
        return 1
    return 0
