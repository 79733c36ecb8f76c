"""The `ecoassist export-ssp` and `ecoassist run-ssp` subcommands: the car-following system as an SSP 1.0
package (scenario FMU + assistant FMU + plant FMU), and a run of one by our master (ecoassist/ssp/master.py),
optionally with the baseline in the assistant's slot. Kept beside cli.py so that it gains two parser entries."""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from ecoassist.errors import ConfigError, EcoAssistError
from ecoassist.io import write_text_atomic
from ecoassist.models.parameters import DEFAULT_MASS_KG, load_parameters

_SCENARIO_KEYS = {"cycle": "cycle", "initial_gap": "initial_gap_m", "mass": "mass_kg", "grade": "grade_rad",
                  "radar_range": "radar_range_m", "end_s": "end_s"}


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--assistant", help="the assistant FMU (ecoassist export-controller); without it (and without "
                   "--policy) the package names the assistant by its interface and runs with `run-ssp --baseline` only")
    p.add_argument("--policy", help="a policy file to export as the assistant FMU first (beside the package, "
                   "<output>.assistant.fmu), under its run's config.yaml")
    p.add_argument("--compare", action="store_true", help="with --policy: run the package by our master and compare "
                   "it with the world loop (the same FMU in the world, and the Python rl_ecbf)")
    p.add_argument("--readme", help="with --compare: write the comparison between the '<!-- ssp-equivalence:begin -->' "
                   "and '<!-- ssp-equivalence:end -->' markers of this file")
    p.add_argument("--plant", help="the plant FMU (default: the built-in truck of --params, built if needed)")
    p.add_argument("--params", default="paper", help="parameter set of the built-in truck (default paper)")
    p.add_argument("--map", help="the signal map of a foreign --plant (canonical signal -> its variable and unit)")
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
    p.add_argument("--map", help="the signal map of the package's plant, if it is a foreign FMU (for the summary's "
                   "distance and fuel)")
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
    from ecoassist.ssp.scenario_fmu import refuse_triggered_events

    where = args.scenario or "command line"
    cfg = validate(ScenarioConfig, {**base.model_dump(), **update}, where, ConfigError)
    refuse_triggered_events(cfg, where)
    return cfg


def export_ssp_cli(args: argparse.Namespace) -> int:
    from ecoassist.ssp.ssd import validate_ssd
    from ecoassist.ssp.system import export_system

    cfg = _scenario(args)
    if (args.compare or args.readme) and not args.policy:
        raise ConfigError("command line: --compare and --readme need --policy (the Python loop to compare with)")
    if args.policy and args.assistant:
        raise ConfigError("command line: give --assistant or --policy, not both")
    if args.policy:
        from ecoassist.pipelines.export_controller import export_controller

        info = export_controller(Path(args.policy), Path(args.output).with_suffix(".assistant.fmu"), check=False)
        args.assistant = info["fmu"]
        print(f"exported {info['fmu']} from {args.policy}: GUID {info['guid']}, sha256 {info['sha256']}")
    if args.plant:
        plant = Path(args.plant)
    else:
        from ecoassist.fmu.builder import ensure_fmu

        plant = ensure_fmu(load_parameters(args.params)).path
    for what, path in (("plant", plant), ("assistant", Path(args.assistant) if args.assistant else None)):
        if path is not None and not path.is_file():
            raise ConfigError(f"{path}: the {what} FMU does not exist")
    out = export_system(Path(args.output), cfg, plant, Path(args.assistant) if args.assistant else None,
                        plant_map=Path(args.map) if args.map else None)
    errors = validate_ssd(out.path)
    b = out.scenario.build
    print(f"wrote {out.path}: {out.n_steps} steps of {out.step_s:g} s, lead on {cfg.cycle}, {cfg.driver_name} "
          f"driver, {cfg.mass_kg:g} kg, initial gap {cfg.initial_gap_m:g} m")
    print(f"  scenario FMU GUID {b.guid}, sha256 {b.sha256}")
    print("  SSP 1.0 schema: " + ("valid" if not errors else "INVALID\n    " + "\n    ".join(errors)))
    if not args.assistant:
        print("  no assistant FMU: run it with `ecoassist run-ssp --baseline`")
    if errors:
        return 1
    if args.compare:
        if args.map:
            raise ConfigError("command line: --compare runs the world on the built-in truck; drop --map and --plant")
        summary = compare_with_world(out.path, Path(args.assistant), Path(args.policy), cfg, plant)
        print(summary)
        if args.readme:
            from ecoassist.pipelines.results import replace_between

            readme = Path(args.readme)
            command = " ".join(["ecoassist export-ssp", *args.argv[1:]]) if hasattr(args, "argv") else "export-ssp"
            body = f"`{command}` wrote:\n\n```text\n{summary}\n```\n"
            write_text_atomic(readme, replace_between(readme.read_text(), "ssp-equivalence", body, readme))
            print(f"wrote the comparison into {readme}")
    return 0


def compare_with_world(ssp: Path, assistant: Path, policy: Path, cfg, plant: Path) -> str:
    """The package run by our master against the world loop on the same episode: the world running the
    same assistant FMU (FmuController), and the Python rl_ecbf (torch policy, CasADi ECBF). Wall times are
    of this machine as it is (say whether it was loaded)."""
    import time

    import numpy as np

    from ecoassist.deploy.controller import FmuController
    from ecoassist.pipelines.assembly import load_policy, make_adapter, make_filter, vehicle_of
    from ecoassist.pipelines.export_controller import config_of_policy
    from ecoassist.plant import FmuPlant
    from ecoassist.ssp.master import run_ssp
    from ecoassist.ssp.system import STOP_ON
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.controllers import PolicyController
    from ecoassist.world.episode import run_episode
    from ecoassist.world.metrics import mpg

    exp = config_of_policy(policy)
    spec, _ = vehicle_of(exp)
    t0 = time.perf_counter()
    res = run_ssp(ssp, stop_on=STOP_ON)
    t_ssp = time.perf_counter() - t0
    ctl = FmuController(assistant)
    try:
        t0 = time.perf_counter()
        with FmuPlant(plant) as p:
            same = run_episode(CarFollowingWorld(p, spec, exp.reward, ctl.reported_filter()), ctl, cfg)
        t_fmu = time.perf_counter() - t0
    finally:
        ctl.close()
    t0 = time.perf_counter()
    with FmuPlant(plant) as p:
        world = CarFollowingWorld(p, spec, exp.reward, make_filter(exp.ecbf, spec, exp.plant.step_s))
        py = run_episode(world, PolicyController(load_policy(policy, exp, spec), make_adapter(exp, spec)), cfg)
    t_py = time.perf_counter() - t0
    try:
        from ecoassist.ssp.libcosim_run import run_libcosim

        t0 = time.perf_counter()
        lc = run_libcosim(ssp, len(res.time_s), exp.plant.step_s)
        t_lc = time.perf_counter() - t0
        lc_row = (f"{'SSP package, libcosim (Jacobi)':<34}{lc['steps']:>7}{'yes' if lc['stopped'] else 'no':>11}"
                  f"{mpg(lc['distance'], lc['fuel_mass'], spec.fuel_density_kgpl):>10.4f}{t_lc:>8.2f}")
    except (ImportError, EcoAssistError) as exc:  # libcosimpy is optional; say why there is no row
        lc_row = f"SSP package, libcosim: not run ({exc})"
    pairs = (("speed", "Plant.vehicle_speed"), ("distance", "Plant.distance"), ("fuel_mass", "Plant.fuel_mass"),
             ("gear", "Plant.gear"), ("torque_applied", "Assistant.wheel_torque_request"))
    n_ssp = res.n_stepped
    last = n_ssp - 1
    m_ssp = mpg(res.columns["Plant.distance"][last], res.columns["Plant.fuel_mass"][last], spec.fuel_density_kgpl)
    lines = [f"episode: lead on {cfg.cycle}, {cfg.driver_name} driver, initial gap {cfg.initial_gap_m:g} m, "
             f"{cfg.mass_kg:g} kg; assistant from {policy.name}; wall s: this machine as it was, load included",
             f"{'loop':<34}{'steps':>7}{'collision':>11}{'MPG':>10}{'wall s':>8}",
             f"{'SSP package, our master':<34}{n_ssp:>7}{'yes' if res.stopped_by else 'no':>11}{m_ssp:>10.4f}"
             f"{t_ssp:>8.2f}", lc_row]
    for label, ep, t in (("world + the same assistant FMU", same, t_fmu), ("world + Python rl_ecbf", py, t_py)):
        lines.append(f"{label:<34}{len(ep.trace['speed']):>7}{'yes' if ep.metrics['collisions'] else 'no':>11}"
                     f"{ep.metrics['mpg']:>10.4f}{t:>8.2f}")
    for label, ep in (("world + the same assistant FMU", same), ("world + Python rl_ecbf", py)):
        n = min(n_ssp, len(ep.trace["speed"]))
        diffs = ", ".join(f"{w} {float(np.max(np.abs(np.asarray(res.columns[m][:n], float) - ep.trace[w][:n]))):.3g}"
                          for w, m in pairs)
        rel = abs(m_ssp - ep.metrics["mpg"]) / ep.metrics["mpg"]
        lines.append(f"SSP vs {label}: max |diff| {diffs}; MPG {100 * rel:.2g} % apart")
    return "\n".join(lines)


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
    last = res.n_stepped - 1
    names = {"distance": ("distance", 1.0, 0.0), "fuel_mass": ("fuel_mass", 1.0, 0.0)}
    if args.map:
        from ecoassist.plant.signal_map import SignalMap

        entries = SignalMap.load(args.map).entries
        names = {n: (entries[n].variable, entries[n].factor, entries[n].offset) for n in names if n in entries}
    if set(names) != {"distance", "fuel_mass"}:
        raise ConfigError(f"{args.map}: distance and fuel_mass must be mapped for the summary")
    (dv, df, do), (fv, ff, fo) = names["distance"], names["fuel_mass"]
    dist = df * res.columns[f"Plant.{dv}"][last] + do  # the canonical units: m
    fuel = ff * res.columns[f"Plant.{fv}"][last] + fo  # and g
    print(f"ran {args.ssp} ({' -> '.join(res.order)}, {len(res.time_s)} sweeps): distance {dist:.1f} m, "
          f"fuel {fuel:.1f} g, "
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
