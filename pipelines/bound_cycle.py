"""`ecoassist bound --tier B` on the whole cycle: receding windows (ecoassist/bound/receding.py, each window
set up, solved and cached by `bound_receding.py`). The relaxed chain, then two chains with the gears fixed: sum-up
rounding of the relaxed chain's stitched weights, and the reference's own gears (held where the FMU would
refuse them on the stage grid), as `solve_tier_b` does on one NLP; of the two stitched schedules, rolled out
through the model from the cycle's start, the better is the schedule, and it goes on the FMU behind the filter.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ecoassist.bound.receding import Windows
from ecoassist.pipelines.bound_receding import chain_setup


def solve_tier_b_cycle(p, windows: Windows, directory: Path, library_dir: Path, say=print) -> dict:
    """The whole cycle by receding windows; the result dict of `solve_tier_b` plus the windows."""
    from ecoassist.bound.rounding import sum_up_rounding
    from ecoassist.pipelines.bound import resimulate_schedule

    t0 = time.perf_counter()
    spec = p.setup.spec
    rho = spec.fuel_density_kgpl
    setup = chain_setup(p, windows, library_dir, say)
    ocp, full, ref = setup.ocp, setup.full, setup.ref
    K, G = full.n_stages, ocp.truck.n_gears
    n_win = len(windows.starts(K))
    say(f"  Tier B by receding windows: {K} stages x {G} gears, windows of {windows.stages} stages committing "
        f"{windows.commit} ({n_win} windows); NLP built in {ocp.build_s:.0f} s")
    say("  the relaxed chain (gears by partial outer convexification):")
    relaxed = setup.run(None, directory, say)
    sur = sum_up_rounding(relaxed.solution.weights, relaxed.solution.speed, full.gear0, spec.gear_allowed,
                          ocp.truck.shift_stages)
    whole = ocp.with_case(full)
    chains = {}
    for name, gears in (("sum-up rounding", sur), ("reference's gears", ref.gears)):
        say(f"  the chain with the gears fixed ({name}):")
        chain = setup.run(gears, directory, say)
        rolled, worst = whole.rollout(chain.solution.torque, gears)  # the stitched schedule from the cycle's start
        say(f"    rolled out from the cycle's start: reward {rolled.reward_mean:.4f}, largest violation {worst:.1e}")
        chains[name] = (chain, gears, rolled, worst)
    # the better stitched schedule: one that keeps every row from the start before one that does not
    rounding = max(chains, key=lambda n: (chains[n][3] <= 1e-6, chains[n][2].reward))
    fixed, gears, sched, worst = chains[rounding]
    ref_model, _ = whole.rollout(whole.follow(ref.speed, ref.gears, ref.torque), ref.gears)
    t1 = time.perf_counter()
    fmu = resimulate_schedule(p, gears, sched.torque, sched.step_speed)
    say(f"  the schedule ({rounding}) on the FMU behind the filter: reward {fmu['reward_mean']:.4f}, "
        f"{fmu['mpg']:.3f} MPG ({time.perf_counter() - t1:.0f} s)")
    best = relaxed.solution
    return {
        "receding": {"window_stages": windows.stages, "commit_stages": windows.commit,
                     "stage_s": p.settings.stage_s, "relaxed_windows": relaxed.windows,
                     "fixed_windows": fixed.windows, "relaxed_status": best.status,
                     "fixed_status": fixed.solution.status,
                     "fixed_chains": {n: {"status": c.solution.status, "windows": c.windows,
                                          "rolled_out": r.as_dict(rho), "largest_violation": w}
                                      for n, (c, _, r, w) in chains.items()},
                     "stitched_fixed_model_reward_mean": fixed.solution.reward_mean,
                     "build_s": ocp.build_s},
        "relaxed": best.as_dict(rho),
        "relaxed_runs": {"receding windows, relaxed": best.as_dict(rho),
                         "receding windows, gears fixed": fixed.solution.as_dict(rho)},
        "relaxed_violation": None,
        "reference_model": ref_model.as_dict(rho),
        "fixed_reference_gears": chains["reference's gears"][2].as_dict(rho),
        "rounded_model": sched.as_dict(rho), "rounding": rounding,
        "rounded_fmu": {k: fmu[k] for k in ("reward_mean", "mpg", "a_rms", "z_min", "collisions", "shifts",
                                            "interventions", "fuel_g", "distance_km")},
        "gap_model_pct": 100.0 * (1.0 - sched.reward / best.reward),
        "gap_fmu_pct": 100.0 * (1.0 - fmu["reward_mean"] / best.reward_mean),
        "constraint_violation_rounded": worst,
        "gears": np.asarray(gears).tolist(), "torque": sched.torque.tolist(), "speed": sched.speed.tolist(),
        "step_speed": sched.step_speed.tolist(),
        "fuel_fit_rms_gps": ocp.truck.maps.fuel_rms_gps, "full_load_fit_rms_nm": ocp.truck.maps.full_load_rms_nm,
        "n_stages": K, "wall_s": time.perf_counter() - t0, "load_average": os.getloadavg()[0],
    }
