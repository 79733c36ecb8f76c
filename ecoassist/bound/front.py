"""The MPG vs a_rms front of the bound, and controllers placed on it (pure functions of the result dict
that `ecoassist bound` writes and of evaluation records)."""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable
from pathlib import Path

import numpy as np


def tier_b_path(tier_a_path: Path) -> Path:
    """Where Tier B of the episode of a Tier A result lies (beside it; the coarse grid's too)."""
    return tier_a_path.with_name(tier_a_path.stem.removesuffix("_coarse") + "_tier_b.json")


def bound_at(front: list[dict], a_rms: float) -> float:
    """The front's MPG at an a_rms: linear between its points (each a Lagrangian optimum, so the
    segments lie on the upper convex hull of what the DP reaches), the running maximum over smaller
    a_rms (a looser tracking can always do what a tighter one does), its largest MPG beyond its
    last point; NaN below its smallest a_rms (the DP does not reach that tracking)."""
    pts = sorted((q["a_rms"], q["mpg"]) for q in front)
    xs, ys = np.array([x for x, _ in pts]), np.maximum.accumulate(np.array([y for _, y in pts]))
    if a_rms < xs[0]:
        return math.nan
    return float(np.interp(a_rms, xs, ys))


def way_pct(mpg: float, reference_mpg: float, bound_mpg: float) -> float:
    """How far a controller is on the way from a reference's MPG to the bound at its own tracking, in %."""
    if not (math.isfinite(bound_mpg) and bound_mpg > reference_mpg):
        return math.nan
    return 100.0 * (mpg - reference_mpg) / (bound_mpg - reference_mpg)


def place(result: dict, records: Iterable[dict]) -> list[dict]:
    """The records (cycle, driver, mass_kg, grade_rad, controller, seed, status, metrics) of the bound's
    episode on its front: MPG, a_rms, the bound at that a_rms, the shortfall below it, whether it beats
    it, and the way to it at its own a_rms, 100 (MPG − MPG_0) / (bound − MPG_0), from two zeros: the
    literal baseline (IDM only, the paper's baseline: `way_pct`) and the bound's reference
    (baseline_ecbf: `way_from_ref_pct`)."""
    cycle, gap = Path(result["cycle"]).stem, result.get("initial_gap_m")
    mine = [rec for rec in records
            if rec.get("status") == "ok" and rec.get("metrics") and Path(rec["cycle"]).stem == cycle
            and rec["driver"] == result["driver"] and abs(rec["mass_kg"] - result["mass_kg"]) <= 1e-6
            and rec["grade_rad"] == 0.0
            and (gap is None or rec.get("initial_gap_m") is None or abs(rec["initial_gap_m"] - gap) <= 1e-6)]
    literal = next((r["metrics"]["mpg"] for r in mine if r["controller"] == "baseline"), math.nan)
    ref = result["reference"]["mpg"]
    rows = []
    for rec in mine:
        m = rec["metrics"]
        b = bound_at(result["front"], m["a_rms"])
        name = rec["controller"] + (f" (seed {rec['seed']})" if rec["controller"].startswith("rl") else "")
        rows.append({"controller": name, "kind": rec["controller"], "seed": rec.get("seed", 0), "mpg": m["mpg"],
                     "a_rms": m["a_rms"], "collisions": m["collisions"], "bound_mpg": b,
                     "below_bound_pct": 100.0 * (1.0 - m["mpg"] / b) if math.isfinite(b) else math.nan,
                     "beats_bound": bool(m["mpg"] > b) if math.isfinite(b) else False,
                     "outside_front": not math.isfinite(b), "way_pct": way_pct(m["mpg"], literal, b),
                     "way_from_ref_pct": way_pct(m["mpg"], ref, b)})
    return rows


def episode_records(result: dict, records: Iterable[dict]) -> list[dict]:
    """The records of a Tier B result's episode: same cycle, driver and mass, no grade, driven to the end."""
    cycle = Path(result["cycle"]).stem
    return [rec for rec in records
            if rec.get("status") == "ok" and rec.get("metrics") and Path(rec["cycle"]).stem == cycle
            and rec["driver"] == result["driver"] and abs(rec["mass_kg"] - result["mass_kg"]) <= 1e-6
            and rec["grade_rad"] == 0.0]


def place_tier_b(result: dict, records: Iterable[dict], unfiltered: Collection[str] = ()) -> list[dict]:
    """The records of Tier B's episode against its relaxed optimum, in the paper's reward (mean per plant
    step): the shortfall below it and the way to it from the literal baseline (IDM only),
    100 (R − R_0) / (R_bound − R_0); and the way to the rounded schedule on the FMU (measured like the
    controllers). A Tier A result's filter applies (same cycle, driver, mass, no grade). The `unfiltered`
    controllers drive without the ECBF filter, outside the bound's class (it keeps the filter's rows): above
    the bound they are marked so (`outside_class`), not flagged as beating it."""
    mine = episode_records(result, records)
    bound = result["relaxed"]["reward_mean"] if result.get("relaxed") else math.nan
    # the rounded schedule measured on the FMU like the controllers (the relaxed optimum is on the NLP's model)
    achieved = (result.get("rounded_fmu") or {}).get("reward_mean", math.nan)
    zero = next((r["metrics"]["reward_mean"] for r in mine if r["controller"] == "baseline"), math.nan)
    rows = []
    for rec in mine:
        r = rec["metrics"]["reward_mean"]
        name = rec["controller"] + (f" (seed {rec['seed']})" if rec["controller"].startswith(("rl", "sb3")) else "")
        rows.append({"controller": name, "kind": rec["controller"], "seed": rec.get("seed", 0), "reward_mean": r,
                     "mpg": rec["metrics"]["mpg"], "a_rms": rec["metrics"]["a_rms"],
                     "below_bound_pct": 100.0 * (1.0 - r / bound) if math.isfinite(bound) else math.nan,
                     "above_bound": bool(r > bound) if math.isfinite(bound) else False,
                     "outside_class": rec["controller"] in unfiltered,
                     "way_pct": way_pct(r, zero, bound), "way_to_schedule_pct": way_pct(r, zero, achieved)})
    return rows
