"""`ecoassist export-controller`: a trained policy file -> the assistant FMU (ecoassist/deploy/),
then its checks (fmpy validation, reset equivalence, determinism). The config is the run's
(config.yaml beside the policy, or in the run directory above policies/), or `--config`."""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path

from ecoassist.errors import ConfigError
from ecoassist.models.parameters import DEFAULT_MASS_KG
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


EXPORTS_DIR = "exports"  # in a run directory: one manifest per exported FMU (the report lists them)


def run_dir_of(policy: Path, run_dir: Path | None) -> Path | None:
    """The run a policy file belongs to: --run, else <run>/policies/seedN.pt's <run> if it has a config."""
    if run_dir is not None:
        return run_dir
    above = policy.parent.parent
    return above if policy.parent.name == "policies" and (above / "config.yaml").is_file() else None


def export_controller(policy: Path, out: Path, run_dir: Path | None = None, config: Path | None = None,
                      check: bool = True, compare: bool = False, onnx: Path | None = None) -> dict:
    """Export, then check (and with `compare`, drive ARTEMIS Urban with it and with the Python rl_ecbf;
    with `onnx`, also write the actor alone as ONNX there); returns what was written and found (printed
    by the command). Inside a run, its manifest goes to <run>/exports/<name>.json."""
    from ecoassist.deploy.check import check_assistant
    from ecoassist.deploy.package import export_fmu
    from ecoassist.io import write_json_atomic

    policy = Path(policy)
    run_dir = run_dir_of(policy, run_dir)
    cfg = config_of_policy(policy, run_dir, config)
    design = assistant_design(policy, cfg, run_dir)
    result = export_fmu(design, Path(out))
    info = {"config": cfg.name, "fmu": str(result.path), "guid": result.guid, "sha256": result.sha256,
            "policy": str(policy), "policy_sha256": design.policy_sha256, "mode": design.mode,
            "vehicle": design.spec.name, "gears": design.spec.n_gears, "agent_period": design.agent_period,
            "mass_kg": design.spec.mass_kg, "radar_range_m": design.radar_range_m,
            "compile_command": result.compile_command}
    if onnx is not None:
        from ecoassist.deploy.onnx import export_actor_onnx
        from ecoassist.pipelines.provenance import sha256_file

        written = export_actor_onnx(policy, Path(onnx))
        info["onnx"], info["onnx_sha256"] = str(written), sha256_file(written)
    if check:
        info["checks"] = [asdict(c) for c in check_assistant(result.path)]
    if compare:
        info["comparison"] = compare_episode(policy, result.path, cfg)
        write_json_atomic(result.path.with_suffix(".equivalence.json"), info["comparison"])
    if run_dir is not None:
        write_json_atomic(run_dir / EXPORTS_DIR / f"{result.path.stem}.json",
                          {k: v for k, v in info.items() if k != "comparison"})
    return info


def write_readme(readme: Path, info: dict, command: str) -> None:
    """The README's interface table and this export's equivalence figures, between their markers."""
    from ecoassist.deploy.interface import markdown_table, variables
    from ecoassist.io import write_text_atomic
    from ecoassist.pipelines.results import replace_between

    table = markdown_table(variables(info["agent_period"], info["mass_kg"], info["radar_range_m"], info["gears"]))
    table += (f"\n\n(start values and gear range of the last export written here: '{info['vehicle']}', "
              f"{info['gears']} gears, `{command}`)")
    text = replace_between(readme.read_text(), "assistant-interface", table, readme)
    text = replace_between(text, f"assistant-equivalence-{info['config']}",
                           comparison_text(info, info["comparison"], command), readme)
    write_text_atomic(readme, text)


def compare_episode(policy: Path, fmu: Path, cfg: ExperimentConfig, cycle: str = "artemis_urban",
                    driver: str = "conscientious", mass_kg: float = DEFAULT_MASS_KG,
                    initial_gap_m: float = 20.0) -> dict:
    """The exported FMU against the Python rl_ecbf of the same policy on one episode, closed loop and
    open loop (ecoassist/deploy/equivalence.py)."""
    import platform
    import time

    import torch

    from ecoassist.deploy.equivalence import open_loop, run_pair
    from ecoassist.pipelines.assembly import load_policy, make_adapter, make_filter, plant_setup
    from ecoassist.world.controllers import PolicyController
    from ecoassist.world.scenario import scenario

    torch.set_num_threads(1)
    setup = plant_setup(cfg)
    agent = load_policy(policy, cfg, setup.spec)
    flt = make_filter(cfg.ecbf.model_copy(update={"enabled": True}), setup.spec, setup.step_s)
    sc = scenario(driver, cycle=cycle, step_s=setup.step_s, mass_kg=mass_kg, initial_gap_m=initial_gap_m)
    plant = setup.open("compare")
    t0 = time.perf_counter()
    try:
        _, fmu_ep, eq = run_pair(plant, setup.spec, cfg.reward, flt,
                                 PolicyController(agent, make_adapter(cfg, setup.spec), "rl_ecbf"), fmu, sc)
        ol = open_loop(plant, setup.spec, cfg.reward, flt,
                       PolicyController(agent, make_adapter(cfg, setup.spec), "rl_ecbf"), fmu, sc)
    finally:
        plant.close()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return {"cycle": cycle, "driver": driver, "mass_kg": mass_kg, "initial_gap_m": initial_gap_m,
            "closed_loop": eq.to_json(), "open_loop": {**asdict(ol), "passed": ol.passed},
            "interventions_fmu": int(fmu_ep.metrics["interventions"]), "wall_s": time.perf_counter() - t0,
            "machine": f"{platform.machine()}, load average {load:.1f}"}


def comparison_text(info: dict, cmp: dict, command: str) -> str:
    """The README's equivalence figures of one export (what `--readme` writes)."""
    from ecoassist.deploy.equivalence import U_TOL

    cl, ol = cmp["closed_loop"], cmp["open_loop"]
    d, tol = cl["max_abs_diff"], cl["tolerances"]
    div = cl["first_divergence_step"]
    lines = [
        f"`{command}` wrote:", "", "```text",
        f"{info['mode']} policy {info['policy']} ({info['policy_sha256'][:16]}) for '{info['vehicle']}', "
        f"{info['gears']} gears -> {Path(info['fmu']).name}, GUID {info['guid']}",
        f"{cmp['cycle']}, {cmp['driver']}, {cmp['mass_kg']:g} kg, initial gap {cmp['initial_gap_m']:g} m; "
        f"{cl['steps_python']} steps, {cmp['wall_s']:.0f} s on {cmp['machine']}",
        "closed loop (FMU in the world vs Python rl_ecbf, same plant):",
        f"  gear requests part at step: {'never' if div is None else div}",
        f"  max |speed diff| {d['speed']:.3g} m/s (tolerance {tol['speed']:.3g}), max |distance diff| "
        f"{d['distance']:.3g} m (tolerance {tol['distance']:.3g})",
        f"  max |applied torque diff| {d['torque_applied']:.3g} N.m, max |fuel diff| {d['fuel_mass']:.3g} g, "
        f"max |h diff| {d['h']:.3g} m",
        f"  collisions {cl['collisions_python']} / {cl['collisions_fmu']}, MPG {cl['mpg_python']:.6g} / "
        f"{cl['mpg_fmu']:.6g} (rel. diff {cl['mpg_rel_diff']:.2g}, tolerance {cl['mpg_rel_tol']:g}), "
        f"ECBF interventions in the FMU {cmp['interventions_fmu']}",
        "open loop (the FMU fed the Python episode's states):",
        f"  gear requests differing {ol['gear_mismatch_steps']}, ECBF flags differing {ol['flag_mismatch_steps']}, "
        f"max |torque diff| {ol['max_abs_torque_diff_nm']:.3g} N.m (bound {U_TOL * ol['torque_scale_nm']:.3g})",
        f"verdict: closed loop {'PASS' if cl['passed'] else 'FAIL'}, open loop {'PASS' if ol['passed'] else 'FAIL'}",
        "```",
    ]
    return "\n".join(lines)
