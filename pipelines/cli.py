"""The `ecoassist` command: one subcommand per job. Errors the user can act on are printed as one
line naming the file and the problem, with a non-zero exit; nothing half-written is left behind."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from ecoassist.errors import EcoAssistError
from models.parameters import ParameterError

Handler = Callable[[argparse.Namespace], int]


def _cmd_build_fmu(args: argparse.Namespace) -> int:
    from fmu.builder import build_fmu, default_fmu_path
    from models.parameters import load_parameters

    params = load_parameters(args.params)
    out = Path(args.output) if args.output else default_fmu_path(params)
    result = build_fmu(params, out)
    print(f"built {result.path}\n  parameter set: {params.name}\n  GUID: {result.guid}\n  sha256: {result.sha256}")
    return 0


def _cmd_check_fmu(args: argparse.Namespace) -> int:
    from ecoassist.plant.check import check_fmu, write_report

    report = check_fmu(args.fmu, args.map)
    print(report.summary())
    out = Path(args.json) if args.json else Path(args.fmu).with_suffix(".check.json")
    write_report(report, out)
    print(f"wrote {out}")
    return 0 if report.passed else 1


def _cmd_run(args: argparse.Namespace) -> int:
    from pipelines.demo import run_demo

    run_demo(params_name=args.params, out_dir=Path(args.out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ecoassist",
        description="Safe RL eco driver assistance for trucks: FMU plant, ECBF safety filter, MPO agent, reports.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-fmu", help="generate, compile and package the truck as an FMI 2.0 co-simulation FMU")
    p.add_argument("--params", default="paper", help="parameter set name (paper, realistic) or YAML file")
    p.add_argument("-o", "--output", help="output .fmu (default fmu/build/truck_<params>.fmu)")
    p.set_defaults(handler=_cmd_build_fmu)

    p = sub.add_parser("check-fmu", help="validate an FMU statically (fmpy) and at run time (reset, determinism, ...)")
    p.add_argument("fmu", help="the .fmu file")
    p.add_argument("--map", help="signal map YAML for an FMU without canonical variable names")
    p.add_argument("--json", help="where to write the JSON report (default: beside the FMU)")
    p.set_defaults(handler=_cmd_check_fmu)

    p = sub.add_parser("run", help="the main job on the embedded default: build and check the FMU, demo episode")
    p.add_argument("--params", default="paper", help="parameter set name or YAML file")
    p.add_argument("--out", default="reports/demo", help="output directory")
    p.set_defaults(handler=_cmd_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (EcoAssistError, ParameterError) as exc:
        print(f"ecoassist {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ecoassist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
