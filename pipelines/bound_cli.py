"""The `ecoassist bound` subcommand's arguments and body (kept beside pipelines/bound.py so that
pipelines/cli.py gains one parser entry only)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ecoassist.bound.dp import DpSettings
from ecoassist.bound.front import tier_b_path
from ecoassist.io import write_text_atomic
from ecoassist.models.parameters import DEFAULT_MASS_KG

# A coarse grid for `make run`: a quarter of the nodes and options (about 8x faster); its MPG
# bound is lower than the default grid's (a coarser DP finds less), so it is stated as coarse.
COARSE = {"n_speed": 13, "n_gap": 9, "offsets_mps2": (-0.6, -0.3, -0.1, 0.0, 0.1, 0.3, 0.6)}
COARSE_LAMBDAS = (0.3, 1.0, 3.0, 10.0)
TIER_B_WINDOW = (15.0, 12.0)  # seconds: the receding window and its committed part on the whole cycle (the
# window of the measured profile: its compiled NLP is shared)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="experiment config (default: paper.yaml)")
    p.add_argument("--cycle", default="artemis_urban", help="drive cycle (name or CSV; default artemis_urban)")
    p.add_argument("--driver", default="conscientious", help="driver preset (default conscientious)")
    p.add_argument("--mass", type=float, default=DEFAULT_MASS_KG,
                   help=f"vehicle mass [kg] (default {DEFAULT_MASS_KG:g})")
    p.add_argument("--run", help="an evaluated run whose controllers are placed on the front (and where the "
                   "result goes: <run>/bound/)")
    p.add_argument("--lambdas", type=float, nargs="+", help="tracking weights of the sweep [g per (m/s²)² s]")
    p.add_argument("--coarse", action="store_true", help="a coarse grid (fast, lower bound; for `make run`)")
    p.add_argument("--no-resim", action="store_true", help="skip re-simulating each point's policy on the FMU")
    p.add_argument("--tier", choices=("A", "B"), default="A", help="A: the MPG vs a_rms front by DP (default); B: the "
                   "paper's reward by multiple shooting, rounded and re-simulated on the FMU")
    p.add_argument("--end-s", type=float, help="only the cycle's first END_S seconds (e.g. a Tier B window)")
    p.add_argument("--window", type=float, nargs=2, metavar=("W", "C"),
                   help="with --tier B: receding windows of W seconds committing the first C (default for the "
                   f"whole cycle: {TIER_B_WINDOW[0]:g} {TIER_B_WINDOW[1]:g}; with --end-s: one NLP unless given)")
    p.add_argument("--tracking-weights", type=float, nargs="+", metavar="F",
                   help="with --tier B: also its MPG vs a_rms front, the NLP solved again with eq. 1's tracking "
                   "weight w_a scaled by each F (1: the paper's), into the summary and a PNG beside the JSON")
    p.add_argument("--readme", help="with --tier B: write the summary between the README's "
                   "'<!-- bound-tier-b:begin -->' and '<!-- bound-tier-b:end -->' markers in this file (the whole "
                   "receding windows: the 'bound-tier-b-cycle' markers)")
    p.add_argument("--cache", default="runs/bound_cache", help="cache directory (default runs/bound_cache)")
    p.add_argument("-o", "--output", help="result JSON (default <run>/bound/<cycle>_<driver>_m<mass>.json, or "
                   "runs/bound/... without --run); a PNG of the front is written beside it")


def bound_for_run(cfg, run_dir: Path, cycle: str = "artemis_urban", driver: str = "conscientious",
                  mass_kg: float = DEFAULT_MASS_KG) -> Path:
    """`make run`'s stage: the coarse bound of the paper's episode into <run>/bound/ (from the cache when
    it is current), unless the run already has a bound of that episode (e.g. the full grid's)."""
    from ecoassist.pipelines.bound import place_controllers, run_bound
    from ecoassist.reporting.bound_panel import front_figure

    stem = f"{Path(cycle).stem}_{driver}_m{mass_kg:g}"
    existing = sorted((run_dir / "bound").glob(f"{stem}*.json"))
    if existing:
        return existing[0]
    # one refinement round and no re-simulation: about 45 s on a busy 2-core CPU, nothing once cached
    result = run_bound(cfg, cycle, driver, mass_kg, DpSettings(**COARSE), COARSE_LAMBDAS,
                       Path("runs") / "bound_cache", None, resim=False, rounds=1)
    result["coarse"] = True
    result["controllers"] = place_controllers(result, run_dir)
    out = run_dir / "bound" / f"{stem}_coarse.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(result, indent=1))
    front_figure(result).savefig(out.with_suffix(".png"), dpi=120)
    print(summary(result, result["controllers"]))
    return out


def _stem(args: argparse.Namespace) -> str:
    end = f"_{args.end_s:g}s" if args.end_s else ""
    return f"{Path(args.cycle).stem}{end}_{args.driver}_m{args.mass:g}"


def tier_b_cli(args: argparse.Namespace, cfg) -> int:
    """Tier B into <stem>_tier_b.json; a Tier A result of the episode beside it gains it (and its figure)."""
    from ecoassist.pipelines.bound import run_tier_b
    from ecoassist.reporting.bound_panel import front_figure

    default_dir = (Path(args.run) if args.run else Path("runs")) / "bound"
    tier_a = default_dir / f"{_stem(args)}.json"
    out = Path(args.output) if args.output else tier_b_path(tier_a)
    window = tuple(args.window) if args.window else (None if args.end_s else TIER_B_WINDOW)
    result = run_tier_b(cfg, args.cycle, args.driver, args.mass, args.end_s, Path(args.cache), window=window)
    if args.tracking_weights:
        result["front"] = tier_b_front(cfg, args, window, result)
    if args.run:  # the run's controllers against the figure (on a part of the episode: driven on that part)
        from ecoassist.bound.front import place_tier_b
        from ecoassist.pipelines.evaluate import load_records

        records = load_records(Path(args.run))
        if args.end_s:
            records = on_the_part(cfg, Path(args.run), result, records, args.end_s)
        from ecoassist.reporting.data import UNFILTERED

        result["controllers"] = place_tier_b(result, records, UNFILTERED)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(result, indent=1))
    print(summary_b(result))
    print(f"wrote {out}")
    if result.get("front"):
        from ecoassist.reporting.bound_panel import tier_b_front_figure

        tier_b_front_figure(result).savefig(out.with_suffix(".png"), dpi=120)
        print(f"wrote {out.with_suffix('.png')}")
    if args.readme:
        from ecoassist.pipelines.results import replace_between

        readme = Path(args.readme)
        command = "ecoassist bound --tier B" + (f" --end-s {args.end_s:g}" if args.end_s else "") + (
            f" --window {args.window[0]:g} {args.window[1]:g}" if args.window else "") + (
            f" --run {args.run}" if args.run else "") + (
            f" --tracking-weights {' '.join(f'{f:g}' for f in args.tracking_weights)}" if args.tracking_weights
            else "") + (f" -o {args.output}" if args.output else "")
        body = f"`{command} --readme {readme.name}` wrote:\n\n```text\n{summary_b(result)}\n```\n"
        marker = "bound-tier-b-cycle" if result.get("receding") else "bound-tier-b"
        write_text_atomic(readme, replace_between(readme.read_text(), marker, body, readme))
        print(f"wrote the summary into {readme}")
    if tier_a.exists() and not args.output:
        a = json.loads(tier_a.read_text())
        a["tier_b"] = result
        write_text_atomic(tier_a, json.dumps(a, indent=1))
        front_figure(a).savefig(tier_a.with_suffix(".png"), dpi=120)
        print(f"added to {tier_a} and its figure")
    return 0 if result["rounded_fmu"]["collisions"] == 0 else 1


def tier_b_front(cfg, args: argparse.Namespace, window, result: dict) -> list[dict]:
    """Tier B's MPG vs a_rms front: the NLP again (each cached like the paper's) with eq. 1's tracking weight
    w_a scaled by each factor, the other weights as they are; per factor the relaxed optimum on the model and
    the rounded schedule on the FMU."""
    from ecoassist.pipelines.bound import run_tier_b

    points = []
    for factor in sorted(set(args.tracking_weights)):
        w_a = cfg.reward.w_a * factor
        r = result if factor == 1.0 else run_tier_b(
            cfg.model_copy(update={"reward": cfg.reward.model_copy(update={"w_a": w_a})}), args.cycle, args.driver,
            args.mass, args.end_s, Path(args.cache), window=window)
        keep = ("reward_mean", "mpg", "a_rms", "z_min")
        points.append({"factor": factor, "w_a": w_a, "key": r["key"],
                       "relaxed": {k: r["relaxed"][k] for k in keep} if r.get("relaxed") else None,
                       "schedule_model": {k: r["rounded_model"][k] for k in keep},
                       "schedule_fmu": {k: r["rounded_fmu"][k] for k in (*keep, "collisions")}})
    return points


def below_schedule(relaxed: dict | None, schedule_model: dict | None) -> bool:
    """A relaxed optimum below an integer schedule of the same NLP: IPOPT's local optimum, not a bound (the
    schedule is feasible for the relaxation)."""
    return bool(relaxed and schedule_model and schedule_model["reward_mean"] > relaxed["reward_mean"] + 1e-9)


def front_lines(r: dict) -> list[str]:
    """The Tier B front as a table (its rewards are each factor's own eq. 1, not comparable across rows)."""
    paper = r["front"][0]["w_a"] / r["front"][0]["factor"]
    out = [f"  the front: eq. 1's tracking weight w_a x F (the paper's {paper:g}), the other weights as they are; "
           "MPG and a_rms of each optimum",
           f"    {'F':>5} {'w_a':>6}   {'relaxed (model)':>16}   {'schedule (FMU)':>16}  collisions",
           f"    {'':>5} {'':>6}   {'MPG':>8} {'a_rms':>7}   {'MPG':>8} {'a_rms':>7}"]
    for q in r["front"]:
        b, f = q["relaxed"], q["schedule_fmu"]
        relaxed = f"{b['mpg']:>8.3f} {b['a_rms']:>7.3f}" if b else f"{'no bound':>16}"
        out.append(f"    {q['factor']:>5g} {q['w_a']:>6.3g}   {relaxed}   {f['mpg']:>8.3f} {f['a_rms']:>7.3f}  "
                   f"{f['collisions']:>10d}" + ("  relaxed optimum below its own schedule on the model: a local "
                                                "optimum, no bound" if below_schedule(b, q["schedule_model"]) else ""))
    return out


def on_the_part(cfg, run_dir: Path, result: dict, records: list[dict], end_s: float) -> list[dict]:
    """The run's controllers that drove the bound's episode, driven again on its first end_s seconds (in
    this process; nothing is written into the run): what a figure on a part of the cycle is compared with."""
    from ecoassist.bound.front import episode_records
    from ecoassist.pipelines.campaign import EpisodeSpec
    from ecoassist.pipelines.evaluate import drive_here

    episodes = [EpisodeSpec(r["cycle"], r["mass_kg"], r["grade_rad"], r["driver"], r["initial_gap_m"],
                            r["controller"], r["seed"], scenario=json.dumps({"end_s": end_s}))
                for r in episode_records(result, records) if r.get("index") is None and not r.get("scenario")]
    print(f"  the run's controllers on the first {end_s:g} s: {len(episodes)} episodes")
    return drive_here(cfg, run_dir, episodes)


def terms_lines(r: dict) -> list[str]:
    """Eq. 1's terms of the bound, the schedule and the reference (on the model and on the FMU)."""
    rows = [("the bound (model)", r["relaxed"]), ("the rounded schedule (model)", r["rounded_model"]),
            (f"reference {r['reference']['controller']} (model)", r["reference_model"]),
            (f"reference {r['reference']['controller']} (FMU)", r["reference"])]
    out = [f"  eq. 1's terms, mean per plant step:   {'accel':>7} {'fuel':>7} {'torque':>7} {'gear':>7} {'reserve':>7}"]
    for name, d in rows:
        if d.get("terms"):
            out.append(f"    {name:<34}" + "".join(f" {t:7.4f}" for t in d["terms"].values()))
    return out


def fixed_chain_lines(rec: dict) -> list[str]:
    """The receding chains with the gears fixed: the windows IPOPT solved, and the stitched schedule rolled out
    through the model from the cycle's start (the better one is the schedule)."""
    from ecoassist.bound.ocp import SOLVED

    out = ["  the chains with the gears fixed, rolled out from the cycle's start (the better is the schedule):"]
    for name, c in rec["fixed_chains"].items():
        bad = sum(w["status"] not in SOLVED for w in c["windows"])
        out.append(f"    {name:<28} {len(c['windows']) - bad} of {len(c['windows'])} windows solved, reward "
                   f"{c['rolled_out']['reward_mean']:.4f}, {c['rolled_out']['mpg']:.3f} MPG, largest row violation "
                   f"{c['largest_violation']:.1e}")
    return out


def fixed_solve_lines(r: dict) -> list[str]:
    """One NLP: each candidate schedule's NLP with its gears fixed (the best is the schedule)."""
    out = ["  the NLP with the gears fixed, per candidate (the best is the schedule):"]
    for name, s in r["fixed_solves"].items():
        out.append(f"    {name:<28} {s['status']} ({s['iterations']} it.), reward {s['reward_mean']:.4f}, "
                   f"{s['mpg']:.3f} MPG, {s['shifts']} shifts")
    return out


def summary_b(r: dict) -> str:
    b, m, f, ref = r["relaxed"], r["rounded_model"], r["rounded_fmu"], r["reference"]
    window = f"first {r['end_s']:g} s of " if r.get("end_s") else ""
    row = "  {:<54} {:>8.4f} {:>7.3f} {:>6.3f} {:>6.2f}"

    def line(name: str, d: dict) -> str:
        return row.format(name, d["reward_mean"], d["mpg"], d["a_rms"], d["z_min"])

    from ecoassist.bound.ocp import SOLVED

    rec = r.get("receding")
    if rec:
        wins = rec["relaxed_windows"]
        n_bad = sum(w["status"] not in SOLVED for w in wins + rec["fixed_windows"])
        how = (f"receding windows of {rec['window_stages'] * rec['stage_s']:g} s committing "
               f"{rec['commit_stages'] * rec['stage_s']:g} s, {len(wins)} windows per chain")
        runs = (f"relaxed chain: {rec['relaxed_status']} ({sum(w['iterations'] for w in wins)} it.), chain with the "
                f"gears fixed: {rec['fixed_status']} ({sum(w['iterations'] for w in rec['fixed_windows'])} it.)"
                + (f"; {n_bad} windows not converged" if n_bad else ""))
        bound_name = "receding-window relaxed optimum (model; NOT strict)"
    else:
        how = f"{r['n_stages']} stages"
        runs = ", ".join(f"{k}: {v['status']} ({v['iterations']} it.)" for k, v in r["relaxed_runs"].items())
        bound_name = "relaxed optimum (the bound, NLP model)"
    fixed_ref = r.get("fixed_reference_gears")
    lines = [
        f"Tier B (the paper's reward, mean per plant step) on the {window}{r['cycle']}, {r['driver']}, "
        f"{r['mass_kg']:g} kg (key {r['key']}, {how}, solved in {r['wall_s']:.0f} s on a CPU with "
        f"load average {r.get('load_average', math.nan):.1f})",
        f"  {'':<54} {'reward':>8} {'MPG':>7} {'a_rms':>6} {'Z_min':>6}",
        *([line(bound_name, b)] if b else []),
        line(f"rounded schedule ({r['rounding']}, model)", m),
        line("rounded schedule on the FMU behind the filter", f),
        *([line("reference's gears, torques re-optimised (model)", fixed_ref)] if fixed_ref else []),
        line(f"reference {ref['controller']} driven on the model", r["reference_model"]),
        line(f"reference {ref['controller']} on the FMU", ref),
        f"  {'relaxed solves' if not rec else 'solves'}: {runs}",
        *(fixed_chain_lines(rec) if rec and rec.get("fixed_chains") else []),
        *(fixed_solve_lines(r) if r.get("fixed_solves") else []),
        (f"  gap of the rounded schedule to the bound: {r['gap_model_pct']:.2f} % on the model, "
         f"{r['gap_fmu_pct']:.2f} % on the FMU; relaxation's largest fractional gear weight "
         f"{b['integrality_gap']:.2f}" if b else "  NO BOUND: no relaxed solve converged"),
        *(["  WARNING: the rounded schedule scores above the relaxed optimum on the NLP's own model: the relaxed "
           "solves ended in a worse local optimum, so this is no bound"] if below_schedule(b, m) else []),
        f"  the schedule on the FMU: collisions {f['collisions']}, filter interventions {f['interventions']}",
        *(terms_lines(r) if b and "terms" in b else []),
        *(front_lines(r) if r.get("front") else []),
    ]
    placed = r.get("controllers") or []
    if placed and b:
        lines.append(f"  the run's controllers on the FMU against the {'receding-window ' if rec else ''}relaxed "
                     f"optimum {b['reward_mean']:.4f} (model): shortfall below it; way to it from the literal "
                     f"baseline; way to the rounded schedule on the FMU ({f['reward_mean']:.4f})")
        for c in sorted(placed, key=lambda c: (c["kind"], c["seed"])):
            flag = ("  above it: unfiltered, outside the bound's class (no ECBF rows)" if c.get("outside_class")
                    else "  ABOVE IT") if c["above_bound"] else ""
            lines.append(f"  {c['controller']:<28} reward {c['reward_mean']:.4f}  below {c['below_bound_pct']:5.1f} %"
                         f"  way {c['way_pct']:6.1f} %  way to the schedule {c['way_to_schedule_pct']:6.1f} %{flag}")
    return "\n".join(lines)


def bound_cli(args: argparse.Namespace, cfg) -> int:
    from ecoassist.pipelines.bound import DEFAULT_LAMBDAS, place_controllers, run_bound
    from ecoassist.reporting.bound_panel import front_figure

    if args.tier == "B":
        return tier_b_cli(args, cfg)
    settings = DpSettings(**COARSE) if args.coarse else DpSettings()
    lambdas = tuple(args.lambdas) if args.lambdas else (COARSE_LAMBDAS if args.coarse else DEFAULT_LAMBDAS)
    stem = _stem(args) + ("_coarse" if args.coarse else "")
    default_dir = (Path(args.run) if args.run else Path("runs")) / "bound"
    out = Path(args.output) if args.output else default_dir / f"{stem}.json"
    result = run_bound(cfg, args.cycle, args.driver, args.mass, settings, lambdas, Path(args.cache), None,
                       resim=not args.no_resim, end_s=args.end_s)
    result["coarse"] = bool(args.coarse)
    if tier_b_path(out).exists():
        result["tier_b"] = json.loads(tier_b_path(out).read_text())
    placed = place_controllers(result, Path(args.run)) if args.run else []
    result["controllers"] = placed
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(result, indent=1))
    front_figure(result).savefig(out.with_suffix(".png"), dpi=120)
    print(summary(result, placed))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 1 if any(c["beats_bound"] for c in placed) else 0


def summary(result: dict, placed: list[dict] | None = None) -> str:
    ref, tgt = result["reference"], result["at_target"]
    head = ref["mpg"]
    lines = [
        f"bound on {result['cycle']}, {result['driver']}, {result['mass_kg']:g} kg (key {result['key']}, "
        f"{result['wall_s']:.0f} s)",
        f"  reference {ref['controller']} (dwell {ref['dwell_s']:g} s): {ref['mpg']:.3f} MPG at a_rms "
        f"{ref['a_rms']:.3f}",
        f"  Tier A at a_rms ≤ {result['target_a_rms']:.3f}: {tgt['mpg']:.3f} MPG (DP model, a_rms {tgt['a_rms']:.3f}, "
        f"λ = {tgt['lam']:.3g}), {100 * (tgt['mpg'] / head - 1):+.2f} % over the reference",
    ]
    if tgt.get("resim"):
        r = tgt["resim"]
        lines.append(f"    its policy on the FMU behind the filter: {r['mpg']:.3f} MPG, a_rms {r['a_rms']:.3f}, "
                     f"Z_min {r['z_min']:.2f} m, {r['shifts']} shifts, collisions {r['collisions']}")
    lines.append(f"  {'λ':>8} {'MPG':>7} {'a_rms':>6} {'shifts':>6}   FMU: {'MPG':>7} {'a_rms':>6} {'Z_min':>6}")
    for q in result["front"]:
        r = q.get("resim") or {}
        nan = math.nan
        lines.append(f"  {q['lam']:>8.3g} {q['mpg']:>7.3f} {q['a_rms']:>6.3f} {q['shifts']:>6d}        "
                     f"{r.get('mpg', nan):>7.3f} {r.get('a_rms', nan):>6.3f} {r.get('z_min', nan):>6.2f}")
    if placed:
        lines.append("  controllers at their own a_rms: the bound there, the shortfall below it, and the way to it from"
                     " the baseline (IDM only) and from the reference")
        lines.append(f"  {'controller':<24} {'MPG':>7} {'a_rms':>6} {'bound':>7} {'below':>7} {'way':>7} "
                     f"{'way ref':>7}")
        for c in placed:
            flag = "  BEATS THE BOUND" if c["beats_bound"] else ""
            if c["outside_front"]:
                flag = "  (tracks better than the front reaches: add larger λ)"
            pcts = " ".join(f"{c[k]:>6.1f}%" if math.isfinite(c[k]) else f"{'—':>7}"
                            for k in ("below_bound_pct", "way_pct", "way_from_ref_pct"))
            lines.append(f"  {c['controller']:<24} {c['mpg']:>7.3f} {c['a_rms']:>6.3f} {c['bound_mpg']:>7.3f} "
                         f"{pcts}{flag}")
    return "\n".join(lines)
