"""`python -m ecoassist.pipelines.lag_figures --variant V`: what knowing the actuator buys the ECBF on one of
our OEM stand-in FMUs (issue 16). It identifies the variant's FMU (torque lag and margin), then runs
baseline_ecbf on a campaign of distracted drivers with lead emergency stops (pipelines/configs/oem_lag.yaml,
fitted to the variant: its FMU, map, mass range and the cycles `ecoassist init` would pick) three times:

  before      the spec without its lag and the former two-sided margin (a lag-free model's 99.5 % |residual|)
  margin only the identified spec with its lag removed and the new one-sided margin: a lag-free filter
  after       the identified spec: the lag the rows model (the release lag, relative degree 3 where there is
              one) and the new margin

and prints margin, a_rms, MPG, collisions, infeasible steps and min gap per row; `--readme README.md` writes
them between `<!-- lag_figures:<variant>:begin/end -->`. Runs are resumable (`evaluate` skips done episodes).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from ecoassist.io import write_text_atomic

ROWS = ("before", "margin_only", "after")
LABELS = {"before": "lag-free ECBF, former margin", "margin_only": "lag-free ECBF, new margin",
          "after": "lag-aware ECBF, new margin"}


@dataclass(frozen=True)
class RowFigures:
    """baseline_ecbf over one row's campaign."""

    name: str
    margin_mps2: float
    lagged: bool  # the filter models a lag (relative degree 3)
    episodes_ok: int
    episodes: int
    braked: int
    a_rms: float
    mpg: float
    collisions: int
    infeasible_steps: int
    min_gap_m: float


def row_specs(spec_path: Path, fit: dict) -> dict[str, Path]:
    """The three specs beside the identified one (its maps are named relative to that directory)."""
    spec = yaml.safe_load(spec_path.read_text())
    lag_free = {k: v for k, v in spec.items() if k != "torque_lag"}
    rows = {"before": {**lag_free, "acceleration_residual_mps2": fit["robust_margin_former_estimate_mps2"]},
            "margin_only": lag_free, "after": spec}
    out = {}
    for name, s in rows.items():
        path = spec_path.with_name(f"{name}_spec.yaml")
        write_text_atomic(path, yaml.safe_dump(s, sort_keys=False))
        out[name] = path
    return out


def campaign_config(variant: str, fmu: Path, signal_map: Path, spec_path: Path, out: Path) -> Path:
    """oem_lag.yaml fitted to the variant, written to `out` (its `extends` made absolute)."""
    from ecoassist.fmu.builder import variant_options
    from ecoassist.pipelines.config import CONFIG_DIR
    from ecoassist.pipelines.init import drivable_cycles
    from ecoassist.vehicle.files import load_vehicle_spec

    params, _ = variant_options(variant)
    spec = load_vehicle_spec(spec_path)
    top = spec.governor_speed_radps * spec.wheel_radius_m / spec.total_ratio(spec.n_gears)
    cycles, _ = drivable_cycles(top)
    raw = yaml.safe_load((CONFIG_DIR / "oem_lag.yaml").read_text())
    raw["extends"] = str(CONFIG_DIR / raw["extends"])
    raw["name"] = f"lag_{variant}_{spec_path.stem.removesuffix('_spec')}"
    raw["plant"] = {"fmu": str(fmu), "map": str(signal_map), "vehicle": str(spec_path.absolute())}
    raw["campaign"]["cycles"] = cycles or ["artemis_urban"]
    raw["campaign"]["randomized"]["mass_kg"] = [params.vehicle.mass_min_kg, params.vehicle.mass_max_kg]
    write_text_atomic(out, yaml.safe_dump(raw, sort_keys=False))
    return out


def summarize(name: str, run_dir: Path, margin: float, lagged: bool) -> RowFigures:
    eps = [json.loads(x) for x in (run_dir / "eval" / "episodes.jsonl").read_text().splitlines() if x.strip()]
    ok = [e for e in eps if e["status"] == "ok"]
    if not ok:
        raise RuntimeError(f"{run_dir / 'eval' / 'episodes.jsonl'}: no episode finished")
    m = [e["metrics"] for e in ok]

    def mean(k: str) -> float:
        return sum(x[k] for x in m) / len(m)

    return RowFigures(name, margin, lagged, len(ok), len(eps), sum(1 for e in ok if e["scenario"].get("lead_brakes")),
                      mean("a_rms"), mean("mpg"), int(sum(x["collisions"] for x in m)),
                      int(sum(x["infeasible_steps"] for x in m)), min(x["z_min"] for x in m))


def lag_figures(variant: str, out_dir: Path, scenarios: int | None = None, workers: int | None = None
                ) -> tuple[str, list[RowFigures]]:
    from ecoassist.fmu.builder import variant_fmu, variant_options
    from ecoassist.models.signal_maps import SIGNAL_MAPS
    from ecoassist.pipelines.config import load_experiment
    from ecoassist.pipelines.evaluate import campaign_status, evaluate
    from ecoassist.pipelines.identify import identify_fmu
    from ecoassist.vehicle.files import load_vehicle_spec

    params, _ = variant_options(variant)
    fmu = variant_fmu(variant).path
    signal_map = SIGNAL_MAPS / f"{variant}.yaml"
    out_dir.mkdir(parents=True, exist_ok=True)
    spec_path = out_dir / f"{variant}_spec.yaml"
    v = params.vehicle
    identify_fmu(fmu, signal_map, spec_path, mass_range_kg=(v.mass_min_kg, v.mass_max_kg))
    fit = json.loads(spec_path.with_suffix(".fit.json").read_text())
    lag = fit["fits"]
    blending = ("the brakes blend released torque away" if params.engine.brake_blending
                else "no brake blending: the torque falls with it")
    head = (f"{variant}: identified torque lag {lag['torque_lag_s']['value']:.4f} s rising, "
            f"{lag['torque_release_lag_s']['value']:.4g} s falling (true {params.engine.torque_lag_s:g} s, "
            f"{blending}; "
            f"R² {lag['torque_lag_s']['r2']:.6f}), dead time {lag['torque_dead_time_s']['value']:.3g} s")
    rows = []
    for name, path in row_specs(spec_path, fit).items():
        cfg_path = campaign_config(variant, fmu, signal_map, path, out_dir / f"{name}.yaml")
        cfg = load_experiment(cfg_path)
        campaign = cfg.campaign
        if scenarios is not None:
            campaign = campaign.model_copy(update={"randomized": campaign.randomized.model_copy(
                update={"scenarios": scenarios})})
        if not rows:
            lo, hi = campaign.randomized.mass_kg
            head += (f"\ncampaign: cycles {', '.join(Path(c).stem for c in campaign.cycles)}; "
                     f"mass {lo:g}-{hi:g} kg; lead stops up to {campaign.randomized.events.brake_decel_mps2[1]:g} m/s2")
        run_dir = out_dir / name
        evaluate(cfg, run_dir, campaign, workers=workers, progress=False)
        status = campaign_status(run_dir, campaign)
        if not status.complete:
            raise RuntimeError(f"{run_dir / 'eval'}: {status.failed} failed, {status.missing} missing; rerun")
        spec = load_vehicle_spec(path)
        rows.append(summarize(name, run_dir, spec.acceleration_residual_mps2,
                              spec.torque_lag.safety_relevant.lagged))
    return head, rows


def render(head: str, rows: list[RowFigures]) -> str:
    lines = [head]
    for r in rows:
        lines.append(f"baseline_ecbf, {LABELS[r.name]:<28} (margin {r.margin_mps2:.3f} m/s2, "
                     f"{'relative degree 3' if r.lagged else 'relative degree 2'}): {r.episodes_ok}/{r.episodes} "
                     f"episodes ({r.braked} with lead emergency braking): a_rms {r.a_rms:.3f} m/s2, MPG {r.mpg:.2f}, "
                     f"collisions {r.collisions}, infeasible steps {r.infeasible_steps}, min gap {r.min_gap_m:.2f} m")
    by = {r.name: r for r in rows}
    if {"margin_only", "after"} <= by.keys():
        free, aware = by["margin_only"], by["after"]
        if free.collisions and not aware.collisions:
            verdict = f"the lag-free filter collides {free.collisions} time(s), the lag-aware one never"
        elif not free.collisions and not aware.collisions:
            verdict = "neither the lag-free nor the lag-aware filter collides"
        else:
            verdict = f"collisions: lag-free {free.collisions}, lag-aware {aware.collisions}"
        lines.append(f"with the new margin, {verdict}; infeasible steps {free.infeasible_steps} -> "
                     f"{aware.infeasible_steps}, a_rms {free.a_rms:.3f} -> {aware.a_rms:.3f} m/s2, "
                     f"MPG {free.mpg:.2f} -> {aware.mpg:.2f}, min gap {free.min_gap_m:.2f} -> {aware.min_gap_m:.2f} m")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ecoassist.pipelines.lag_figures", description=__doc__.split("\n")[0])
    ap.add_argument("--variant", required=True, help="a variant FMU of models/variants.py (oem_demo, box_demo)")
    ap.add_argument("--out", type=Path, help="run directory (default runs/lag_<variant>)")
    ap.add_argument("--scenarios", type=int, help="randomized scenarios per row (default the config's 300)")
    ap.add_argument("--workers", type=int, help="evaluation processes (default the config's)")
    ap.add_argument("--readme", type=Path, help="write the figures between <!-- lag_figures:<variant>:begin/end -->")
    args = ap.parse_args(argv)
    from ecoassist.errors import EcoAssistError
    from ecoassist.pipelines.results import replace_between

    out = args.out or Path("runs") / f"lag_{args.variant}"
    try:
        head, rows = lag_figures(args.variant, out, args.scenarios, args.workers)
        text = render(head, rows)
        write_text_atomic(out / "figures.txt", text)
        print(text, end="")
        if args.readme:
            body = f"```\n{text}```"
            write_text_atomic(args.readme, replace_between(args.readme.read_text(), f"lag_figures:{args.variant}",
                                                           body, args.readme))
    except (EcoAssistError, RuntimeError) as e:
        print(f"lag_figures: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
