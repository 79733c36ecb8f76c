"""The `ecoassist bound` subcommand's arguments and body (kept beside pipelines/bound.py so that
pipelines/cli.py gains one parser entry only)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ecoassist.bound.dp import DpSettings
from ecoassist.io import write_text_atomic

# A coarse grid for `make run`: a quarter of the nodes and options (about 8x faster); its MPG
# bound is lower than the default grid's (a coarser DP finds less), so it is stated as coarse.
COARSE = {"n_speed": 13, "n_gap": 9, "offsets_mps2": (-0.6, -0.3, -0.1, 0.0, 0.1, 0.3, 0.6)}
COARSE_LAMBDAS = (0.1, 0.3, 1.0, 10.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--cycle", default="artemis_urban", help="drive cycle (name or CSV; default artemis_urban)")
    p.add_argument("--driver", default="conscientious", help="driver preset (default conscientious)")
    p.add_argument("--mass", type=float, default=7500.0, help="vehicle mass [kg] (default 7500)")
    p.add_argument("--run", help="an evaluated run whose controllers are placed on the front (and where the "
                   "result goes: <run>/bound/)")
    p.add_argument("--lambdas", type=float, nargs="+", help="tracking weights of the sweep [g per (m/s²)² s]")
    p.add_argument("--coarse", action="store_true", help="a coarse grid (fast, lower bound; for `make run`)")
    p.add_argument("--no-resim", action="store_true", help="skip re-simulating each point's policy on the FMU")
    p.add_argument("--cache", default="runs/bound_cache", help="cache directory (default runs/bound_cache)")
    p.add_argument("-o", "--output", help="result JSON (default <run>/bound/<cycle>_<driver>_m<mass>.json, or "
                   "runs/bound/... without --run); a PNG of the front is written beside it")


def bound_cli(args: argparse.Namespace, cfg) -> int:
    from ecoassist.reporting.bound_panel import front_figure
    from pipelines.bound import DEFAULT_LAMBDAS, place_controllers, run_bound, summary

    settings = DpSettings(**COARSE) if args.coarse else DpSettings()
    lambdas = tuple(args.lambdas) if args.lambdas else (COARSE_LAMBDAS if args.coarse else DEFAULT_LAMBDAS)
    stem = f"{Path(args.cycle).stem}_{args.driver}_m{args.mass:g}" + ("_coarse" if args.coarse else "")
    out = Path(args.output) if args.output else (Path(args.run) if args.run else Path("runs")) / "bound" / f"{stem}.json"
    result = run_bound(cfg, args.cycle, args.driver, args.mass, settings, lambdas, Path(args.cache), None,
                       resim=not args.no_resim)
    result["coarse"] = bool(args.coarse)
    placed = place_controllers(result, Path(args.run)) if args.run else []
    result["controllers"] = placed
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(result, indent=1))
    front_figure(result).savefig(out.with_suffix(".png"), dpi=120)
    print(summary(result, placed))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 1 if any(c["beats_bound"] for c in placed) else 0
