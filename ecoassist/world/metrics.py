"""Episode metrics, computed from a recorded trace (pure functions of arrays)."""

from __future__ import annotations

import math

import numpy as np

GALLON_L = 3.785411784  # US gallon
MILE_M = 1609.344


def fuel_litres(fuel_g: float, fuel_density_kgpl: float) -> float:
    return fuel_g / 1000.0 / fuel_density_kgpl


def mpg(distance_m: float, fuel_g: float, fuel_density_kgpl: float) -> float:
    """US miles per gallon; NaN where no fuel was burnt."""
    litres = fuel_litres(fuel_g, fuel_density_kgpl)
    return (distance_m / MILE_M) / (litres / GALLON_L) if litres > 0 else math.nan


def episode_metrics(trace: dict[str, np.ndarray], step_s: float, fuel_density_kgpl: float) -> dict[str, float]:
    """MPG, L/100 km, a_rms, gaps, time-to-collision, shifts, gear requests the plant refused, filter
    interventions, jerk."""
    n = len(trace["time_s"])
    if n == 0:
        raise ValueError("empty trace")
    dist_m = float(trace["distance"][-1])
    fuel_g = float(trace["fuel_mass"][-1])
    litres = fuel_litres(fuel_g, fuel_density_kgpl)
    visible = trace["lead_visible"].astype(bool)
    gap = trace["gap"]
    closing = trace["speed"] - trace["lead_speed"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where((closing > 1e-9) & visible & (gap > 0), gap / closing, np.inf)
    accel_err = trace["accel"] - trace["a_des"]
    jerk = np.diff(trace["accel"]) / step_s if n > 1 else np.zeros(1)
    shifts = int(np.count_nonzero(np.diff(trace["gear"])))
    # a refused request counts once, however long the controller keeps asking for it
    refused = np.asarray(trace["gear_refused"], dtype=bool) if "gear_refused" in trace else np.zeros(n, bool)
    refusals = int(np.count_nonzero(refused & ~np.concatenate([[False], refused[:-1]])))
    intervened = trace["intervened"].astype(bool)
    delta_t = np.abs(trace["torque_proposed"] - trace["torque_applied"])
    km = dist_m / 1000.0
    return {
        "steps": n,
        "duration_s": n * step_s,
        "distance_km": km,
        "fuel_g": fuel_g,
        "fuel_l": litres,
        "l_per_100km": litres / km * 100.0 if km > 0 else math.nan,
        "mpg": mpg(dist_m, fuel_g, fuel_density_kgpl),
        "a_rms": float(np.sqrt(np.mean(accel_err**2))),
        "z_mean": float(np.mean(gap[visible])) if visible.any() else math.nan,
        "z_min": float(np.min(gap)),
        "collisions": int(np.any(gap <= 0.0)),
        "min_ttc_s": float(np.min(ttc)) if ttc.size else math.inf,  # before any collision
        "shifts": shifts,
        "shifts_per_km": shifts / km if km > 0 else math.nan,
        "gear_refusals": refusals,
        "interventions": int(np.count_nonzero(intervened)),
        "intervention_share": float(np.mean(intervened)),
        "intervention_mean_abs_dT": float(np.mean(delta_t[intervened])) if intervened.any() else 0.0,
        "infeasible_steps": int(np.count_nonzero(trace["infeasible"])),
        "jerk_rms": float(np.sqrt(np.mean(jerk**2))),
        "reward_mean": float(np.mean(trace["reward"])),
    }


GAP_TOL_M = 0.1  # a gap below the barrier's z0 by more than this is worth a look (and a kept trace)


def noteworthy(metrics: dict, z0_m: float) -> bool:
    """An episode worth its trace even where a campaign keeps only failures: a collision, a step where
    the filter could not meet its rows, or a gap below the barrier's z0 by more than GAP_TOL_M."""
    return bool(metrics.get("collisions") or metrics.get("infeasible_steps")
                or metrics.get("z_min", math.inf) < z0_m - GAP_TOL_M)
