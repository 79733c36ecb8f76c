"""`ecoassist init`: the newcomer's path from a foreign FMU to a run. Identify the FMU (or take a
given vehicle spec) and write a complete experiment config for it, every key commented, so that
`ecoassist run --config it.yaml [--train]` gives a report without editing a file by hand.

What it chooses, and from what: the plant (FMU, map, identified spec); the ECBF margin left to the
spec's identified residual; the masses from the FMU's own declared range of its mass parameter; the
evaluation cycles those shipped cycles the truck can drive (their top speed within its own); a
training budget sized from a measured training speed to about an hour; the rest (reward, ECBF rows,
MPO settings, policy mode) the paper config's. Nothing is overwritten without `force`, and the config
is validated through pipelines/config.py before it is written (atomically)."""

from __future__ import annotations

import math
import tempfile
import textwrap
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from pydantic import BaseModel

from ecoassist.errors import ConfigError
from ecoassist.io import check_writable, write_text_atomic
from ecoassist.pipelines.config import ExperimentConfig, load_experiment

if TYPE_CHECKING:
    from ecoassist.vehicle.spec import VehicleSpec

# Training speed that sizes the budget: agent steps per second of wall time of one seed, everything of
# `ecoassist train` included (torch.compile, warm start, MPO updates, a validation after every episode),
# with two seeds side by side as `run --train` trains them. Measured on this project's 2-core machine
# with other jobs on it (load average 4.9-6.5; an idle machine is faster) by `ecoassist run --config
# <init's config for oem_demo> --train --steps 20000`: 753 s wall per seed (README, "Swapping in an OEM
# vehicle FMU"). One seed alone, on a lighter load (2.2-2.9), ran 100 steps/s.
MEASURED_STEPS_PER_S = 26.5
MEASURED_ON = "oem_demo, two seeds side by side, 20000 agent steps in 753 s each, under load"
TRAINING_WALL_S = 3600.0  # one hour per seed; `run --train` trains the seeds side by side, one core each
BUDGET_SHARE = 0.8  # of the hour: the rest for the baseline's dwell sweep, which training runs first
TRAINING_SEEDS = (0, 1)  # two seeds, one per core
# a truck's gross mass over its empty mass stays below this (a class-2 rigid truck 12 t / 4.7 t, a 40 t
# semi ~2.7): declared bounds wider than that are the variable's limits, not its loading range
LOADING_RATIO_MAX = 4.0
EVALUATION_CYCLES = ("artemis_urban", "nycc", "wltc3b", "hwfet", "us06")  # the paper config's: all but ftp75


@dataclass(frozen=True)
class FmuMass:
    """What the FMU declares of its mass parameter (canonical kg), through the map."""

    start_kg: float | None
    min_kg: float | None
    max_kg: float | None


@dataclass(frozen=True)
class InitResult:
    config: Path
    vehicle: Path
    identified: bool
    cfg: ExperimentConfig
    notes: list[str]


def declared_mass(fmu: Path, signal_map: Path | None) -> FmuMass:
    """The start value and the declared min/max of the FMU's mapped vehicle_mass, in kg (None where absent)."""
    from fmpy import read_model_description

    from ecoassist.plant.signal_map import SignalMap

    md = read_model_description(str(fmu))
    smap = SignalMap.load(signal_map) if signal_map else SignalMap.identity(md)
    variables = smap.resolve(md, fmu)
    if "vehicle_mass" not in variables:
        return FmuMass(None, None, None)
    var, entry = variables["vehicle_mass"], smap.entries["vehicle_mass"]

    def si(x: Any) -> float | None:
        return None if x is None or x == "" else entry.factor * float(x) + entry.offset

    return FmuMass(si(var.start), si(var.min), si(var.max))


def mass_choice(mass: FmuMass, given_kg: float | None, given_range: tuple[float, float] | None
                ) -> tuple[float, tuple[float, float], str]:
    """The experiments' mass, the mass range of the spec and campaign, and where they come from."""
    nominal = given_kg if given_kg is not None else mass.start_kg
    if nominal is None:
        raise ConfigError("the FMU's vehicle mass is not mapped (or has no start value): give --mass KG "
                          "(and --mass-range MIN MAX)")
    if given_range is not None:
        lo, hi = given_range
        why = "--mass-range"
    elif (mass.min_kg is not None and mass.max_kg is not None and mass.min_kg > 0
          and mass.max_kg / mass.min_kg <= LOADING_RATIO_MAX):
        lo, hi = mass.min_kg, mass.max_kg
        why = "the FMU's declared range of its mass parameter (min..max)"
    elif mass.min_kg is not None and mass.max_kg is not None:
        lo = hi = nominal
        why = (f"the FMU's declared bounds {mass.min_kg:g}..{mass.max_kg:g} kg are a variable's limits, not a "
               f"truck's loading range (more than {LOADING_RATIO_MAX:g}x): its start value only (give --mass-range)")
    else:
        lo = hi = nominal
        why = "the FMU declares no range of its mass parameter: its start value only (give --mass-range)"
    if not lo <= nominal <= hi:
        raise ConfigError(f"mass {nominal:g} kg is outside the mass range [{lo:g}, {hi:g}] kg")
    return nominal, (lo, hi), why


def _three(lo: float, mid: float, hi: float) -> list[float]:
    return sorted({round(lo, 3), round(mid, 3), round(hi, 3)})


def drivable_cycles(top_speed_mps: float) -> tuple[list[str], list[str]]:
    """The evaluation cycles whose top speed the truck reaches, and those it cannot."""
    from ecoassist.world.cycles import load_cycle

    keep, drop = [], []
    for name in EVALUATION_CYCLES:
        (keep if float(load_cycle(name).speed_mps.max()) <= top_speed_mps else drop).append(name)
    return keep, drop


def training_budget(steps_per_s: float = MEASURED_STEPS_PER_S) -> int:
    """Agent steps that fit the hour per seed at the measured speed, in whole thousands."""
    return max(1000, int(steps_per_s * TRAINING_WALL_S * BUDGET_SHARE) // 1000 * 1000)


def build_config(name: str, fmu: Path, signal_map: Path | None, vehicle: Path, spec: VehicleSpec,
                 mass_range: tuple[float, float], mass_from: str = "the FMU's declared range of its mass parameter"
                 ) -> tuple[ExperimentConfig, dict[str, str]]:
    """The experiment for this FMU (the paper config's settings where the FMU does not decide) and the
    comments saying why each FMU-specific value is what it is."""
    from ecoassist.pipelines.train import warm_start_steps

    paper = load_experiment("paper")
    lo, hi = mass_range
    masses = _three(lo, spec.mass_kg, hi)
    top = spec.governor_speed_radps * spec.wheel_radius_m / spec.total_ratio(spec.n_gears)
    cycles, dropped = drivable_cycles(top)
    if not cycles:
        cycles = ["artemis_urban"]  # the slowest (57.7 km/h): a truck slower than that is still measured on it
    total = training_budget()
    ws = paper.training.warm_start
    clone, critic = warm_start_steps(ws.clone_steps, ws.critic_steps, paper.training.total_steps, total)
    t = paper.training
    training = t.model_copy(update={
        "total_steps": total, "checkpoint_every": max(1000, total // 8 // 1000 * 1000),
        "warm_start": ws.model_copy(update={"clone_steps": clone, "critic_steps": critic}),
        "validation": t.validation.model_copy(update={"masses_kg": masses}),
        "randomization": t.randomization.model_copy(update={"mass_kg": (lo, hi)}),
    })
    campaign = paper.campaign.model_copy(update={"cycles": cycles, "masses_kg": masses, "seeds": list(TRAINING_SEEDS),
                                                 "workers": 2})
    cfg = paper.model_copy(update={
        "name": name, "description": f"{fmu.name} through {signal_map.name if signal_map else 'its own names'}, "
        f"identified by ecoassist init", "shipped_policies": name,
        "plant": paper.plant.model_copy(update={"fmu": str(fmu), "map": str(signal_map) if signal_map else None,
                                                "vehicle": str(vehicle)}),
        "ecbf": paper.ecbf.model_copy(update={"margin_mps2": None}),
        "training": training, "campaign": campaign,
    })
    cfg = ExperimentConfig.model_validate(cfg.model_dump())  # every value checked as a file's would be
    km_h = 3.6 * top
    notes = {
        "shipped_policies": f"none are shipped for this FMU: `run` without --train evaluates the baselines only "
                            f"(RL rows MISSING); `run --train` trains seeds {list(TRAINING_SEEDS)} for it",
        "plant.params": "unused: the plant is the FMU below (the built-in truck's parameter set otherwise)",
        "reward": "eq. 1's weights [w_a, w_f, w_T, w_g, w_pr] and normalizers: the paper config's",
        "agent": "MPO hyperparameters (MPOConfig fields): the paper config's, whose comments say why each differs "
                 "from the paper's Table 1",
        "plant.vehicle": "the nominal model the ECBF and the baselines use, identified from the FMU by "
                         "`ecoassist init` (its evidence: the .fit.png and .fit.json beside it)",
        "ecbf.margin_mps2": f"null: the vehicle spec's identified acceleration residual, "
                            f"{spec.acceleration_residual_mps2:.3f} m/s2 for this FMU (99.5 % quantile of "
                            "|a_FMU - a_nominal|); a number here overrides it",
        "training.total_steps": f"sized for about an hour per seed ({BUDGET_SHARE:.0%} of it, the rest for the "
                                f"baseline's dwell sweep): {MEASURED_STEPS_PER_S:g} agent steps/s measured on a "
                                f"2-core machine ({MEASURED_ON}); seeds train side by side, one core each",
        "training.warm_start": f"the paper config's {ws.clone_steps} baseline and {ws.critic_steps} critic-only "
                               f"steps of its {paper.training.total_steps}, scaled to this budget where it is "
                               "shorter",
        "training.randomization.mass_kg": f"the mass range: {mass_from}",
        "training.validation.masses_kg": "the lightest, nominal and heaviest mass",
        "campaign.cycles": f"the shipped evaluation cycles whose top speed the truck reaches ({km_h:.0f} km/h at "
                           "its governor in top gear)" + (f"; left out: {', '.join(dropped)}" if dropped else ""),
        "campaign.masses_kg": f"the lightest, nominal and heaviest mass ({mass_from})",
        "campaign.seeds": "the training seeds",
        "campaign.workers": "episodes in parallel: one per core",
    }
    return cfg, notes


# -- the commented file ----------------------------------------------------------------------------------


def _flow(value: Any) -> str:
    """A value as one line of YAML (floats keep a form YAML reads back as floats)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=math.inf, sort_keys=False).strip()
    return text[:-4].strip() if text.endswith("\n...") else text.removesuffix("...").strip()


def _comment(text: str, indent: str) -> list[str]:
    return [f"{indent}# {line}" for line in textwrap.wrap(text, 110 - len(indent))]


def render(model: BaseModel, notes: dict[str, str], prefix: str = "", depth: int = 0) -> list[str]:
    """Every field of `model` as YAML, each with its note (why init chose it) or else its description."""
    indent = "  " * depth
    lines: list[str] = []
    for name, info in type(model).model_fields.items():
        key = f"{prefix}{name}"
        value = getattr(model, name)
        comment = notes.get(key) or info.description
        if comment:
            lines += _comment(comment, indent)
        if isinstance(value, BaseModel):
            lines.append(f"{indent}{name}:")
            lines += render(value, notes, f"{key}.", depth + 1)
        elif isinstance(value, dict) and value:
            lines.append(f"{indent}{name}:")
            lines += [f"{indent}  {k}: {_flow(v)}" for k, v in value.items()]
        else:
            dumped = value.model_dump(mode="json") if isinstance(value, BaseModel) else value
            if isinstance(dumped, list | tuple):
                dumped = [v.model_dump(mode="json") if isinstance(v, BaseModel) else v for v in dumped]
            lines.append(f"{indent}{name}: {_flow(dumped)}")
    return lines


def config_text(cfg: ExperimentConfig, notes: dict[str, str], header: list[str]) -> str:
    """The header (prose wrapped; indented lines, the commands, kept whole) and every key of `cfg`."""
    lines = []
    for h in header:
        lines += ["#"] if not h else [f"# {h}"] if h.startswith("  ") else [f"# {x}" for x in textwrap.wrap(h, 108)]
    return "\n".join([*lines, *render(cfg, notes)]) + "\n"


def init_config(fmu: Path, signal_map: Path | None, out: Path, vehicle: Path | None = None, force: bool = False,
                mass_kg: float | None = None, mass_range: tuple[float, float] | None = None,
                air_density: float | None = None) -> InitResult:
    """Identify `fmu` (unless `vehicle` is given) into `<out>.vehicle.yaml` and write the config `out`."""
    fmu, out = Path(fmu).absolute(), Path(out).absolute()
    signal_map = Path(signal_map).absolute() if signal_map else None
    if not fmu.is_file():
        raise ConfigError(f"{fmu}: no such FMU")
    spec_path = Path(vehicle).absolute() if vehicle else out.with_suffix(".vehicle.yaml")
    for path in [out] + ([] if vehicle else [spec_path]):
        if path.exists() and not force:
            raise ConfigError(f"{path}: exists; pass --force to overwrite it")
    check_writable(out)
    nominal, (lo, hi), mass_from = mass_choice(declared_mass(fmu, signal_map), mass_kg, mass_range)
    notes = [f"masses: {lo:g}..{hi:g} kg, nominal {nominal:g} kg ({mass_from})"]
    if vehicle:
        from ecoassist.vehicle.files import load_vehicle_spec

        spec = load_vehicle_spec(spec_path)
        notes.append(f"vehicle spec given: {spec_path} (not identified again)")
    else:
        from ecoassist.pipelines.identify import identify_fmu

        result = identify_fmu(fmu, signal_map, spec_path, mass_kg, (lo, hi), air_density)
        spec = result.spec
        notes.append(f"identified: {spec_path} (+ its maps, .fit.json, .fit.png); robust margin "
                     f"{result.margin_mps2:.3f} m/s2")
    name = out.stem
    cfg, key_notes = build_config(name, fmu, signal_map, spec_path, spec, (lo, hi), mass_from)
    header = [
        f"Experiment config for {fmu.name}, written by `ecoassist init` on "
        f"{datetime.now(UTC).isoformat(timespec='seconds')}.",
        "",
        f"  ecoassist run --config {out} --train   # trains policies for this FMU, evaluates, reports",
        f"  ecoassist run --config {out}           # the baselines only (no policies trained for it yet)",
        "",
        f"Vehicle spec ({spec_path.name}): {spec.n_gears} gears, total ratios "
        f"{', '.join(f'{spec.total_ratio(g):.4g}' for g in range(1, spec.n_gears + 1))}; r_w "
        f"{spec.wheel_radius_m:.4g} m; C_d·A {spec.frontal_area_m2 * spec.drag_coefficient:.4g} m2; f "
        f"{spec.rolling_resistance:.4g}; governor {spec.governor_speed_radps * 30 / math.pi:.0f} rpm; robust margin "
        f"{spec.acceleration_residual_mps2:.3f} m/s2.",
        "",
        "Every key is here, with its meaning; the FMU-specific values say where they come from. Unchanged",
        "from the paper config (pipelines/configs/paper.yaml): the reward, the ECBF's rows and gains, the MPO",
        "settings and the residual policy mode.",
        "",
    ]
    text = config_text(cfg, key_notes, header)
    with tempfile.TemporaryDirectory(prefix="ecoassist-init-") as tmp:  # validated as `run` will read it
        probe = Path(tmp) / out.name
        probe.write_text(text)
        back = load_experiment(probe)
    if back != cfg:
        raise ConfigError(f"{out}: the written config does not read back as the one built (a bug in init)")
    write_text_atomic(out, text)
    return InitResult(out, spec_path, not vehicle, cfg, notes)
