"""`ecoassist bound --tier B` on the whole cycle: receding windows (ecoassist/bound/receding.py, each window
set up, solved and cached by `bound_receding.py`). The relaxed chain, then a chain with the gears fixed for
each candidate schedule, as `solve_tier_b` does on one NLP: sum-up rounding of the relaxed chain's stitched
weights, plain and with a dwell (`bound.roundings`), and the reference's own gears (held where the FMU would
refuse them on the stage grid); of the stitched schedules, rolled out through the model from the cycle's
start, the better is the schedule, and it goes on the FMU behind the filter.
"""

from __future__ import annotations

import time
from pathlib import Path

from ecoassist.bound.receding import Windows
from ecoassist.pipelines.bound_receding import chain_setup


def solve_tier_b_cycle(p, windows: Windows, directory: Path, library_dir: Path, say=print) -> dict:
    """The whole cycle by receding windows; the result dict of `solve_tier_b` plus the windows."""
    from ecoassist.pipelines.bound import roundings, schedule_fields
    from ecoassist.pipelines.bound_episode import reference_on_model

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
    whole = ocp.with_case(full)
    chains = {}
    candidates = {**roundings(relaxed.solution, whole, spec, p.settings.stage_s), "reference's gears": ref.gears}
    for name, gears in candidates.items():
        say(f"  the chain with the gears fixed ({name}):")
        chain = setup.run(gears, directory, say)
        rolled, worst = whole.rollout(chain.solution.torque, gears)  # the stitched schedule from the cycle's start
        say(f"    rolled out from the cycle's start: reward {rolled.reward_mean:.4f}, largest violation {worst:.1e}")
        chains[name] = (chain, gears, rolled, worst)
    # the better stitched schedule: one that keeps every row from the start before one that does not
    rounding = max(chains, key=lambda n: (chains[n][3] <= 1e-6, chains[n][2].reward))
    fixed, gears, sched, worst = chains[rounding]
    ref_model, _ = reference_on_model(p, whole)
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
        "relaxed_runs": {"receding windows, relaxed": best.as_dict(rho),
                         "receding windows, gears fixed": fixed.solution.as_dict(rho)},
        "relaxed_violation": None,
        **schedule_fields(p, whole, best, ref_model, chains["reference's gears"][2], sched, rounding, gears, worst,
                          t0, say),
    }
