"""The `ecoassist export-ssp` and `ecoassist run-ssp` subcommands: the car-following system as an SSP 1.0
package (scenario FMU + assistant FMU + plant FMU), and a run of one by our master (ecoassist/ssp/master.py),
optionally with the baseline in the assistant's slot. Kept beside cli.py so that it gains two parser entries."""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from ecoassist.errors import ConfigError
from ecoassist.io import write_text_atomic
from ecoassist.models.parameters import DEFAULT_MASS_KG, load_parameters

_SCENARIO_KEYS = {"cycle": "cycle", "initial_gap": "initial_gap_m", "mass": "mass_kg", "grade": "grade_rad",
                  "radar_range": "radar_range_m", "end_s": "end_s"}


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--assistant", help="the assistant FMU (ecoassist export-controller); without it the package "
                   "names the assistant by its interface and runs with `run-ssp --baseline` only")
    p.add_argument("--plant", help="the plant FMU (default: the built-in truck of --params, built if needed)")
    p.add_argument("--params", default="paper", help="parameter set of the built-in truck (default paper)")
    p.add_argument("--scenario", help="scenario YAML (the world's ScenarioConfig); the options below override it")
    p.add_argument("--cycle", help="the lead's drive cycle (name or CSV; default artemis_urban)")
    p.add_argument("--driver", help="driver preset: conscientious, distracted, distracted_50m (default conscientious)")
    p.add_argument("--mass", type=float, help=f"vehicle mass [kg] (default {DEFAULT_MASS_KG:g})")
    p.add_argument("--initial-gap", type=float, help="gap to the lead at t = 0 [m] (default 20)")
    p.add_argument("--grade", type=float, help="constant road grade [rad] (default 0)")
    p.add_argument("--radar-range", type=float, help="radar range [m] (default 350)")
    p.add_argument("--end-s", type=float, help="end the episode at this time [s] (default: the cycle's end)")
    p.add_argument("-o", "--output", required=True, help="the .ssp package to write")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("ssp", help="an SSP package (ecoassist export-ssp)")
    p.add_argument("--baseline", action="store_true", help="the anti-chatter baseline in the assistant's slot "
                   "instead of the package's assistant FMU")
    p.add_argument("--params", default="paper", help="parameter set the baseline and the MPG's fuel density come "
                   "from (default paper)")
    p.add_argument("--stop-s", type=float, help="stop time [s] (default: the package's DefaultExperiment)")
    p.add_argument("--csv", help="write every sweep's outputs here (one column per Component.output)")


def _scenario(args: argparse.Namespace):
    from ecoassist.models.config_file import validate
    from ecoassist.world.driver import driver_preset
    from ecoassist.world.scenario import ScenarioConfig, load_scenario, scenario

    base = load_scenario(args.scenario) if args.scenario else scenario(args.driver or "conscientious")
    update = {key: getattr(args, arg) for arg, key in _SCENARIO_KEYS.items() if getattr(args, arg) is not None}
    if args.driver:
        update |= {"driver": driver_preset(args.driver), "driver_name": args.driver}
    where = args.scenario or "command line"
    return validate(ScenarioConfig, {**base.model_dump(), **update}, where, ConfigError)


def export_ssp_cli(args: argparse.Namespace) -> int:
    from ecoassist.ssp.ssd import validate_ssd
    from ecoassist.ssp.system import export_system

    cfg = _scenario(args)
    if args.plant:
        plant = Path(args.plant)
    else:
        from ecoassist.fmu.builder import ensure_fmu

        plant = ensure_fmu(load_parameters(args.params)).path
    for what, path in (("plant", plant), ("assistant", Path(args.assistant) if args.assistant else None)):
        if path is not None and not path.is_file():
            raise ConfigError(f"{path}: the {what} FMU does not exist")
    out = export_system(Path(args.output), cfg, plant, Path(args.assistant) if args.assistant else None)
    errors = validate_ssd(out.path)
    b = out.scenario.build
    print(f"wrote {out.path}: {out.n_steps} steps of {out.step_s:g} s, lead on {cfg.cycle}, {cfg.driver_name} "
          f"driver, {cfg.mass_kg:g} kg, initial gap {cfg.initial_gap_m:g} m")
    print(f"  scenario FMU GUID {b.guid}, sha256 {b.sha256}")
    print("  SSP 1.0 schema: " + ("valid" if not errors else "INVALID\n    " + "\n    ".join(errors)))
    if not args.assistant:
        print("  no assistant FMU: run it with `ecoassist run-ssp --baseline`")
    return 0 if not errors else 1


def run_ssp_cli(args: argparse.Namespace) -> int:
    from ecoassist.ssp.controller_slot import ControllerSlot
    from ecoassist.ssp.master import run_ssp
    from ecoassist.ssp.system import ASSISTANT, STOP_ON
    from ecoassist.vehicle.spec import VehicleSpec
    from ecoassist.world.controllers import BaselineController, anti_chatter_dwell_s
    from ecoassist.world.metrics import mpg

    spec = VehicleSpec.from_parameters(load_parameters(args.params))
    replace = {ASSISTANT: ControllerSlot(BaselineController(spec, anti_chatter_dwell_s(spec)), spec)} \
        if args.baseline else None
    res = run_ssp(Path(args.ssp), stop_s=args.stop_s, stop_on=STOP_ON, replace=replace)
    n = len(res.time_s)
    last = n - 2 if res.stopped_by else n - 1  # a collision's sweep stops before the plant steps
    dist, fuel = res.columns["Plant.distance"][last], res.columns["Plant.fuel_mass"][last]
    print(f"ran {args.ssp} ({' -> '.join(res.order)}, {n} sweeps): distance {dist:.1f} m, fuel {fuel:.1f} g, "
          f"{mpg(dist, fuel, spec.fuel_density_kgpl):.3f} MPG, "
          f"{'collision at ' + format(res.time_s[-1], '.1f') + ' s' if res.stopped_by else 'no collision'}")
    if args.csv:
        buf = io.StringIO()
        w = csv.writer(buf)
        names = list(res.columns)
        w.writerow(["time_s", *names])
        w.writerows(zip(res.time_s, *(res.columns[c] for c in names), strict=True))
        write_text_atomic(Path(args.csv), buf.getvalue())
        print(f"wrote {args.csv}")
    return 0
