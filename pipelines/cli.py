"""The `ecoassist` command: one subcommand per job. Errors the user can act on are printed as one
line naming the file and the problem, with a non-zero exit; nothing half-written is left behind."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ecoassist.errors import ConfigError, EcoAssistError
from ecoassist.models.parameters import ParameterError

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "paper.yaml"


def _experiment(args: argparse.Namespace, campaign: bool = False):
    """The experiment config with the command line's plant options applied (validated as the file's are);
    with `campaign`, its campaign section checked episode by episode (errors name the config file)."""
    from ecoassist.models.config_file import validate
    from ecoassist.pipelines.config import PlantSection, load_experiment

    path = getattr(args, "config", None) or DEFAULT_CONFIG
    cfg = load_experiment(path)
    if campaign:
        from ecoassist.pipelines.campaign import check_campaign

        check_campaign(cfg.campaign, str(path), "campaign.")
    plant = {k: v for k, v in (("fmu", getattr(args, "fmu", None)), ("map", getattr(args, "map", None)),
                               ("vehicle", getattr(args, "vehicle", None))) if v is not None}
    if getattr(args, "params", None):
        plant["params"] = args.params
    if plant:
        section = validate(PlantSection, {**cfg.plant.model_dump(), **plant}, "command line", ConfigError)
        cfg = cfg.model_copy(update={"plant": section})
    return cfg


def _cmd_build_fmu(args: argparse.Namespace) -> int:
    from ecoassist.fmu.builder import BUILD_DIR, build_fmu, default_fmu_path, variant_options
    from ecoassist.models.parameters import load_parameters

    if args.variant:
        params, options = variant_options(args.variant)
        out = Path(args.output) if args.output else BUILD_DIR / f"{args.variant}.fmu"
    else:
        params, options = load_parameters(args.params or "paper"), None
        out = Path(args.output) if args.output else default_fmu_path(params)
    result = build_fmu(params, out, options)
    print(f"built {result.path}\n  parameter set: {params.name}\n  GUID: {result.guid}\n  sha256: {result.sha256}")
    return 0


def _cmd_check_fmu(args: argparse.Namespace) -> int:
    from ecoassist.plant.check import check_fmu, write_report

    report = check_fmu(args.fmu, args.map)
    print(report.summary())
    out = Path(args.json) if args.json else Path(args.fmu).with_suffix(".check.json")
    write_report(report, out)
    print(f"wrote {out}")
    if report.crash:
        print(f"ecoassist check-fmu: error: {report.crash}", file=sys.stderr)
        return 2
    return 0 if report.passed else 1


def _cmd_codegen_ecbf(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.ecbf_stage import codegen_ecbf

    return codegen_ecbf(_experiment(args), Path(args.output))


def _locked(args: argparse.Namespace, run_dir: Path):
    """The run directory held for this command (pipelines/run_lock.py)."""
    from ecoassist.pipelines.run_lock import run_lock

    return run_lock(run_dir, " ".join(["ecoassist", *args.argv]))


def _cmd_train(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.train import train_seeds

    cfg = _experiment(args)
    run_dir = Path(args.out) if args.out else Path("runs") / cfg.name
    seeds = args.seeds if args.seeds else [cfg.training.seed]
    if args.agent == "sb3-sac":
        from ecoassist.pipelines.train_sb3 import train_sac_seeds

        if args.workers != 1 or args.engine != "local":
            raise ConfigError("--agent sb3-sac trains its seeds one after another in this process: drop --workers "
                              "and --engine")
        with _locked(args, run_dir):
            train_sac_seeds(cfg, run_dir, seeds, total_steps=args.steps, resume=args.resume, action=args.sb3_action)
        if args.ship:
            from ecoassist.pipelines.ship import ship_sb3

            cmd = "ecoassist " + " ".join(sys.argv[1:])
            print(f"shipped to {ship_sb3(cfg, run_dir, seeds, cmd, args.sb3_action)}")
        return 0
    with _locked(args, run_dir):
        train_seeds(cfg, run_dir, seeds, args.workers, total_steps=args.steps, resume=args.resume,
                    engine=args.engine, address=args.address)
    if args.ship:
        from ecoassist.pipelines.ship import ship

        print(f"shipped to {ship(cfg, run_dir, seeds, 'ecoassist ' + ' '.join(sys.argv[1:]))}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.config import load_campaign
    from ecoassist.pipelines.evaluate import campaign_status, evaluate

    cfg = _experiment(args, campaign=not args.campaign)
    campaign = load_campaign(args.campaign) if args.campaign else cfg.campaign
    if args.allow_other_plant:
        campaign = campaign.model_copy(update={"allow_other_plant": True})
    run_dir = Path(args.run)
    with _locked(args, run_dir):
        records = evaluate(cfg, run_dir, campaign, workers=args.workers, only=args.only, engine=args.engine,
                           address=args.address)
        status = campaign_status(run_dir, campaign)
    print(f"{len(records)} episodes evaluated now; {status.total - status.failed - status.missing} of {status.total} "
          f"done; results in {run_dir / 'eval'}")
    if not status.complete:
        print(f"ecoassist evaluate: error: {run_dir / 'eval'}: {status.failed} episode(s) failed and {status.missing} "
              f"missing of {status.total}; rerun the same command to retry them", file=sys.stderr)
    return 0 if status.complete else 1


def _cmd_tune_baseline(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.assembly import plant_setup
    from ecoassist.pipelines.tune_baseline import DWELLS, tune_baseline

    cfg = _experiment(args)
    run_dir = Path(args.run) if args.run else Path("runs") / cfg.name
    setup = plant_setup(cfg)
    with _locked(args, run_dir):
        rec = tune_baseline(cfg, setup, run_dir, dwells=tuple(args.dwells or DWELLS), force=args.force)
    print(f"{'dwell (s)':>9}  {'val. reward':>11}  {'MPG':>6}  {'a_rms':>6}  collisions")
    for r in rec["rows"]:
        mark = "  <- chosen" if r["dwell_s"] == rec["chosen_dwell_s"] else ""
        print(f"{r['dwell_s']:>9g}  {r['reward_mean']:>11.4f}  {r['mpg']:>6.2f}  {r['a_rms']:>6.3f}  "
              f"{r['collisions']:>10g}{mark}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.report import report_run

    return report_run(Path(args.run), Path(args.out) if args.out else None)


def _cmd_identify(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.identify import identify_fmu, true_spec
    from ecoassist.vehicle.comparison import compare, table

    truth = true_spec(args.against) if args.against else None  # an unknown set fails before the experiments
    r = identify_fmu(Path(args.fmu), Path(args.map) if args.map else None, Path(args.output), args.mass,
                     tuple(args.mass_range) if args.mass_range else None, args.air_density)
    for k, f in r.fits.items():
        r2 = f", R² {f.r2:.6f}" if f.r2 is not None else ""
        print(f"  {k:<30} {f.value:12.6g} {f.unit:<5} (residual rms {f.residual_rms:.3g}, n={f.n}{r2})")
    totals = (r.spec.total_ratio(g) for g in range(1, r.spec.n_gears + 1))
    print(f"  gear ratios (total)            {', '.join(f'{x:.4g}' for x in totals)}")
    for k, source in r.sources.items():
        print(f"  {k:<30} {getattr(r.spec, k):12.6g}       ({source})")
    print(f"  robust ECBF margin             {r.margin_mps2:.3f} m/s2 (99.5 % of (a - a_nominal)+, lag modelled; "
          f"{r.margin_former_mps2:.3f} as 99.5 % of |a - a_nominal| without the lag)")
    if truth is not None:
        print(f"against the parameter set {args.against!r}:\n{table(compare(r, truth))}")
    print(f"wrote {args.output}, its maps, .fit.json and .fit.png")
    return 0


def _cmd_init(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.init import init_config

    out = Path(args.output) if args.output else Path(f"{Path(args.fmu).stem}.yaml")
    r = init_config(Path(args.fmu), Path(args.map) if args.map else None, out, Path(args.vehicle) if args.vehicle
                    else None, args.force, args.mass, tuple(args.mass_range) if args.mass_range else None,
                    args.air_density)
    for note in r.notes:
        print(f"  {note}")
    c = r.cfg
    print(f"  training: {c.training.total_steps} agent steps per seed, seeds {c.campaign.seeds} side by side\n"
          f"  campaign: {', '.join(c.campaign.cycles)}; masses {c.campaign.masses_kg} kg; "
          f"{len(c.campaign.drivers)} drivers; {len(c.campaign.controllers)} controllers")
    print(f"wrote {r.config}\nnext: ecoassist run --config {r.config} --train   (without --train: the baselines only)")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.run import run_main

    if args.steps is not None and not args.train:
        raise ConfigError("--steps sets the training length: it needs --train")
    cfg = _experiment(args, campaign=True)
    if args.allow_other_plant:
        cfg = cfg.model_copy(update={"campaign": cfg.campaign.model_copy(update={"allow_other_plant": True})})
    run_dir = Path(args.out) if args.out else Path("runs") / cfg.name
    with _locked(args, run_dir):
        return run_main(cfg, train=args.train, out=run_dir, report_dir=Path(args.report) if args.report else None,
                        steps=args.steps)


def _cmd_results(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.results import ablation_runs, results

    ablation = []
    if args.ablation:
        ablation = [("full recipe (the run's own seeds)", Path(args.run)), *ablation_runs(Path(args.ablation))]
    print(results(Path(args.run), ablation, Path(args.readme) if args.readme else None,
                  Path(args.safety) if args.safety else None))
    return 0


def _cmd_ablation(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.ablation import ablation

    cfg = _experiment(args)
    out = Path(args.out) if args.out else Path("runs") / f"{cfg.name}-ablation"
    runs = ablation(cfg, out, args.seeds, args.steps, args.only, args.workers)
    print(f"{len(runs)} variants in {out}; tabulate with `ecoassist results --run RUN --ablation {out}`")
    return 0


def _cmd_bound(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.bound_cli import bound_cli

    return bound_cli(args, _experiment(args))


def _cmd_export_controller(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.export_controller import comparison_text, export_controller, write_readme

    onnx = None if args.onnx is None else Path(args.onnx or Path(args.output).with_suffix(".onnx"))
    info = export_controller(Path(args.policy), Path(args.output), Path(args.run) if args.run else None,
                             Path(args.config) if args.config else None, compare=args.compare or bool(args.readme),
                             onnx=onnx)
    print(f"exported {info['fmu']}\n  {info['mode']} policy {info['policy']} ({info['policy_sha256'][:16]}) for "
          f"'{info['vehicle']}', {info['gears']} gears, agent period {info['agent_period']} steps\n"
          f"  GUID: {info['guid']}\n  sha256: {info['sha256']}\n  compiled: {info['compile_command']}")
    if "onnx" in info:
        print(f"  actor as ONNX: {info['onnx']} (sha256 {info['onnx_sha256']})")
    for c in info["checks"]:
        print(f"  [{'ok' if c['passed'] else 'FAIL'}] {c['name']}: {c['detail']}")
    ok = all(c["passed"] for c in info["checks"])
    if "comparison" in info:
        command = " ".join(["ecoassist", *args.argv])
        print(comparison_text(info, info["comparison"], command))
        cmp = info["comparison"]
        ok = ok and cmp["closed_loop"]["passed"] and cmp["open_loop"]["passed"]
        if args.readme:
            write_readme(Path(args.readme), info, command)
            print(f"wrote the interface and the equivalence figures into {args.readme}")
    return 0 if ok else 1


def _cmd_export_ssp(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.ssp_cli import export_ssp_cli

    return export_ssp_cli(args)


def _cmd_run_ssp(args: argparse.Namespace) -> int:
    from ecoassist.pipelines.ssp_cli import run_ssp_cli

    return run_ssp_cli(args)


def _plant_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant (a foreign FMU instead of the built-in truck)")
    g.add_argument("--fmu", help="FMI 2.0 co-simulation FMU")
    g.add_argument("--map", help="signal map YAML (canonical signal -> FMU variable)")
    g.add_argument("--vehicle", help="vehicle spec YAML: the nominal model the ECBF and baseline use")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ecoassist",
        description="Safe RL eco driver assistance for trucks: FMU plant, ECBF safety filter, MPO agent, reports.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-fmu", help="generate, compile and package the truck as an FMI 2.0 co-simulation FMU")
    p.add_argument("--params", default="paper", help="parameter set name (paper, realistic) or YAML file")
    p.add_argument("--variant", help="a variant FMU of models/variants.py instead (e.g. oem_demo)")
    p.add_argument("-o", "--output", help="output .fmu (default fmu/build/truck_<params>.fmu)")
    p.set_defaults(handler=_cmd_build_fmu)

    p = sub.add_parser("check-fmu", help="validate an FMU statically (fmpy) and at run time (reset, determinism, ...)")
    p.add_argument("fmu", help="the .fmu file")
    p.add_argument("--map", help="signal map YAML for an FMU without canonical variable names")
    p.add_argument("--json", help="where to write the JSON report (default: beside the FMU)")
    p.set_defaults(handler=_cmd_check_fmu)

    p = sub.add_parser("codegen-ecbf", help="generate the ECBF safety filter the config's loop runs as standalone C "
                       "(ecbf.c/.h, test harness)")
    p.add_argument("--config", help=f"experiment config whose ecbf section and plant fix the filter (default "
                   f"{DEFAULT_CONFIG.name})")
    p.add_argument("--params", help="parameter set name or YAML file (default: the config's)")
    p.add_argument("-o", "--output", required=True, help="output directory")
    _plant_options(p)
    p.set_defaults(handler=_cmd_codegen_ecbf)

    p = sub.add_parser("train", help="train the MPO agent with the ECBF filter on (FTP-75, randomized)")
    p.add_argument("--config", help=f"experiment config (default {DEFAULT_CONFIG.name})")
    p.add_argument("--out", help="run directory (default runs/<config name>)")
    p.add_argument("--seeds", type=int, nargs="+", help="training seeds (default: the config's)")
    p.add_argument("--steps", type=int, help="agent steps (default: the config's; a run shorter than the warm start "
                   "shortens it in proportion)")
    p.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint")
    p.add_argument("--workers", type=int, default=1, help="seeds trained in parallel, one process each (default 1)")
    p.add_argument("--engine", choices=("local", "ray"), default="local", help="local processes (default) or Ray "
                   "tasks (a local Ray on 127.0.0.1, or the cluster at --address; the run directory must be shared)")
    p.add_argument("--address", help="a running Ray cluster for --engine ray")
    p.add_argument("--ship", action="store_true", help="copy the policies to pipelines/policies/<config> for `run`")
    p.add_argument("--agent", choices=("mpo", "sb3-sac"), default="mpo", help="mpo (ours, default) or sb3-sac: "
                   "stable-baselines3's SAC on the same task, budget and validation "
                   "(policies/sb3_sac[_residual]_seed<k>.pt)")
    p.add_argument("--sb3-action", choices=("plain", "residual"), default="plain", help="sb3-sac: the paper's "
                   "torque and gear steps from scratch (default) or the config's residual action")
    _plant_options(p)
    p.set_defaults(handler=_cmd_train)

    p = sub.add_parser("evaluate", help="run an evaluation campaign (resumable; per-episode metrics and traces)")
    p.add_argument("--run", required=True, help="run directory (holds policies/; results go to <run>/eval)")
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--campaign", help="campaign YAML (default: the config's campaign section)")
    p.add_argument("--workers", type=int, help="worker processes (default: the campaign's)")
    p.add_argument("--only", nargs="+", metavar="KEY", help="replay just these episodes (their record's key), "
                   "with traces")
    p.add_argument("--engine", choices=("local", "ray"), default="local", help="local process pool (default) or "
                   "Ray actors (a local Ray on 127.0.0.1, or the cluster at --address)")
    p.add_argument("--address", help="a running Ray cluster (e.g. ray://head:10001) for --engine ray")
    p.add_argument("--allow-other-plant", action="store_true", help="evaluate policies trained on another plant "
                   "(refused otherwise)")
    _plant_options(p)
    p.set_defaults(handler=_cmd_evaluate)

    p = sub.add_parser("tune-baseline", help="choose the anti-chatter baseline's dwell on the validation episodes "
                       "(a sweep behind the ECBF; <run>/baseline_tuning.json, reused while its inputs are unchanged)")
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--run", help="run directory (default runs/<config name>)")
    p.add_argument("--dwells", type=float, nargs="+", help="dwells to try, in s (default 1 1.5 2 3 4 5 6 8)")
    p.add_argument("--force", action="store_true", help="sweep again even if the stored sweep is current")
    _plant_options(p)
    p.set_defaults(handler=_cmd_tune_baseline)

    p = sub.add_parser("report", help="write the validation report (HTML, PDF, junit.xml) of a run")
    p.add_argument("--run", required=True, help="run directory")
    p.add_argument("--out", help="output directory (default reports/<run name>)")
    p.set_defaults(handler=_cmd_report)

    p = sub.add_parser("results", help="the results tables of a run (and an ablation over runs) as Markdown, "
                       "optionally written into a README between <!-- results:begin/end --> markers")
    p.add_argument("--run", required=True, help="evaluated run directory")
    p.add_argument("--ablation", metavar="DIR", help="an `ecoassist ablation` output directory for the ablation table")
    p.add_argument("--safety", metavar="RUN", help="an evaluated safety campaign (e.g. runs/safety) for the safety "
                   "tables (between <!-- safety:begin/end -->)")
    p.add_argument("--readme", help="file whose marked sections are replaced (e.g. README.md)")
    p.set_defaults(handler=_cmd_results)

    p = sub.add_parser("ablation", help="train and evaluate the training recipe with one ingredient changed at a "
                       "time (pipelines/ablation.py)")
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--out", help="output directory (default runs/<config name>-ablation)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (default 0)")
    p.add_argument("--steps", type=int, help="agent steps per seed (default: the config's)")
    p.add_argument("--only", nargs="+", metavar="LABEL", help="only these variants (labels of pipelines/ablation.py)")
    p.add_argument("--workers", type=int, default=1, help="evaluation workers")
    p.set_defaults(handler=_cmd_ablation)

    p = sub.add_parser("identify", help="fit the nominal vehicle model (spec + fuel map) of a black-box FMU")
    p.add_argument("--fmu", required=True, help="FMI 2.0 co-simulation FMU")
    p.add_argument("--map", help="signal map YAML")
    p.add_argument("-o", "--output", required=True, help="vehicle spec YAML to write")
    p.add_argument("--mass", type=float, help="vehicle mass during the experiments [kg] (default: the FMU's "
                   "vehicle_mass start value)")
    p.add_argument("--mass-range", type=float, nargs=2, metavar=("MIN", "MAX"), help="mass range of the spec [kg]")
    p.add_argument("--air-density", type=float, help="air density the FMU computes its drag with [kg/m3] (default: "
                   "the FMU's air_density parameter if mapped, else 1.225)")
    p.add_argument("--against", metavar="PARAMS", help="print every identified figure against this parameter set's "
                   "true values (our own FMUs: paper, oem_demo, ...)")
    p.set_defaults(handler=_cmd_identify)

    p = sub.add_parser("bound", help="the optimal-control bound on one episode: the most fuel-efficient schedule at "
                       "a given tracking (Tier A DP), its MPG vs a_rms front, and a run's controllers on it")
    from ecoassist.pipelines.bound_cli import add_arguments

    add_arguments(p)
    p.set_defaults(handler=_cmd_bound)

    p = sub.add_parser("export-controller", help="export a trained policy with its baseline, gear mask and ECBF as an "
                       "FMI 2.0 co-simulation FMU (C99), and check it")
    p.add_argument("--policy", required=True, help="policy file (runs/<run>/policies/seedN.pt)")
    p.add_argument("--run", help="its run directory (default: where config.yaml is beside the policy or above it)")
    p.add_argument("--config", help="experiment config the policy was trained under (instead of the run's)")
    p.add_argument("-o", "--output", default="assistant.fmu", help="the FMU to write (default assistant.fmu)")
    p.add_argument("--compare", action="store_true", help="drive ARTEMIS Urban (conscientious, 7.5 t) with the FMU "
                   "and with the Python rl_ecbf and compare (writes <fmu>.equivalence.json)")
    p.add_argument("--onnx", nargs="?", const="", metavar="PATH", help="also write the actor alone as ONNX (the "
                   "normalized observation in; the deterministic torque action and the gear logits out; default "
                   "PATH: the FMU's name with .onnx)")
    p.add_argument("--readme", help="also write the interface table and the comparison into this file, between "
                   "'<!-- assistant-interface:begin/end -->' and "
                   "'<!-- assistant-equivalence-<config name>:begin/end -->'")
    p.set_defaults(handler=_cmd_export_controller)

    from ecoassist.pipelines.ssp_cli import add_export_arguments, add_run_arguments

    p = sub.add_parser("export-ssp", help="the car-following system as an SSP 1.0 package: a scenario FMU (lead on a "
                       "cycle, radar, IDM driver), the assistant FMU and the plant FMU, connected")
    add_export_arguments(p)
    p.set_defaults(handler=_cmd_export_ssp)

    p = sub.add_parser("run-ssp", help="run an SSP package with our co-simulation master (Gauss-Seidel, the world "
                       "loop's order)")
    add_run_arguments(p)
    p.set_defaults(handler=_cmd_run_ssp)

    p = sub.add_parser("init", help="the newcomer's path: identify a foreign FMU and write a complete, commented "
                       "experiment config for it, for `ecoassist run --config`")
    p.add_argument("--fmu", required=True, help="FMI 2.0 co-simulation FMU")
    p.add_argument("--map", help="signal map YAML (canonical signal -> FMU variable)")
    p.add_argument("-o", "--output", help="config to write (default <fmu name>.yaml here); the identified vehicle "
                   "spec goes beside it as <name>.vehicle.yaml")
    p.add_argument("--vehicle", help="an existing vehicle spec to use instead of identifying the FMU")
    p.add_argument("--force", action="store_true", help="overwrite an existing config and vehicle spec")
    p.add_argument("--mass", type=float, help="vehicle mass of the experiments [kg] (default: the FMU's vehicle_mass "
                   "start value)")
    p.add_argument("--mass-range", type=float, nargs=2, metavar=("MIN", "MAX"), help="mass range [kg] (default: "
                   "the FMU's declared min and max of vehicle_mass)")
    p.add_argument("--air-density", type=float, help="air density of the FMU's drag [kg/m3] (default: its "
                   "air_density parameter if mapped, else 1.225)")
    p.set_defaults(handler=_cmd_init)

    p = sub.add_parser("run", help="the main job: build and check the FMU, generate the ECBF, evaluate, report")
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--train", action="store_true", help="retrain the policies from scratch instead of the shipped ones")
    p.add_argument("--steps", type=int, help="with --train: agent steps per seed (default: the config's; a run shorter "
                   "than the warm start shortens it in proportion)")
    p.add_argument("--out", help="run directory (default runs/<config name>)")
    p.add_argument("--report", help="report directory (default reports/<run name>)")
    p.add_argument("--allow-other-plant", action="store_true", help="evaluate shipped or trained policies on a "
                   "plant other than the one they were trained on (refused otherwise)")
    _plant_options(p)
    p.set_defaults(handler=_cmd_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv  # the command line, for the run-directory lock's holder record
    try:
        return args.handler(args)
    except (EcoAssistError, ParameterError) as exc:
        print(f"ecoassist {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # the last resort for a file-system error no writer or reader above turned into a line (those
        # that know which artifact it is do); programming errors keep their traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ecoassist {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ecoassist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
