"""`ecoassist export-controller`: a trained policy file -> the assistant FMU (ecoassist/deploy/),
then its checks (fmpy validation, reset equivalence, determinism). The config is the run's
(config.yaml beside the policy, or in the run directory above policies/), or `--config`."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ecoassist.errors import ConfigError
from ecoassist.pipelines.config import ExperimentConfig, load_experiment


def config_of_policy(policy: Path, run_dir: Path | None = None, config: Path | None = None) -> ExperimentConfig:
    """The experiment a policy file belongs to: `config`, else the run's config.yaml."""
    if config is not None:
        return load_experiment(config)
    candidates = [run_dir / "config.yaml"] if run_dir is not None else \
        [policy.parent / "config.yaml", policy.parent.parent / "config.yaml"]
    for c in candidates:
        if c.is_file():
            return load_experiment(c)
    where = ", ".join(map(str, candidates))
    raise ConfigError(f"{policy}: no config.yaml beside it or in its run directory ({where}); pass --run DIR or "
                      "--config FILE")


def assistant_design(policy: Path, cfg: ExperimentConfig, run_dir: Path | None = None):
    """The AssistantDesign of a policy file under its experiment: the same adapter and ECBF as
    evaluation's rl_ecbf (pipelines/evaluate.py)."""
    from ecoassist.deploy.design import AssistantDesign
    from ecoassist.pipelines.assembly import load_policy, make_adapter, plant_setup, vehicle_of, with_tuned_baseline
    from ecoassist.pipelines.provenance import sha256_file

    spec, _ = vehicle_of(cfg)
    if cfg.training.policy.mode == "residual" and cfg.training.policy.baseline_dwell_s is None:
        if run_dir is None:
            raise ConfigError(f"{policy}: the config leaves the baseline's dwell to tuning "
                              "(training.policy.baseline_dwell_s: null); pass --run DIR of the run that tuned it")
        cfg = with_tuned_baseline(cfg, plant_setup(cfg), run_dir)
    agent = load_policy(policy, cfg, spec)
    adapter = make_adapter(cfg, spec)
    ecbf = cfg.ecbf.design(spec, cfg.plant.step_s)
    return AssistantDesign.of(adapter, agent.learner.actor, ecbf, cfg.plant.step_s, sha256_file(policy))


def export_controller(policy: Path, out: Path, run_dir: Path | None = None, config: Path | None = None,
                      check: bool = True) -> dict:
    """Export, then check; returns what was written and found (printed by the command)."""
    from ecoassist.deploy.check import check_assistant
    from ecoassist.deploy.package import export_fmu

    policy = Path(policy)
    cfg = config_of_policy(policy, run_dir, config)
    design = assistant_design(policy, cfg, run_dir)
    result = export_fmu(design, Path(out))
    info = {"fmu": str(result.path), "guid": result.guid, "sha256": result.sha256, "policy": str(policy),
            "policy_sha256": design.policy_sha256, "mode": design.mode, "vehicle": design.spec.name,
            "gears": design.spec.n_gears, "agent_period": design.agent_period,
            "compile_command": result.compile_command}
    if check:
        info["checks"] = [asdict(c) for c in check_assistant(result.path)]
    return info
