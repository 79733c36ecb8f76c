"""`ecoassist bound --tier B --window W --commit C`: Tier B over the whole cycle by receding windows
(ecoassist/bound/receding.py): the relaxed chain, sum-up rounding of its stitched gear weights, the
chain again with those gears fixed (the schedule), the reference driven through the model, and the
schedule on the FMU behind the filter. Every window's solution is cached on disk
(<cache>/<key>/w<W>_c<C>/{relaxed,fixed_<gears hash>}/<i>.json, the key that of the episode and the code),
so a run stopped mid-cycle resumes at the next window.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ecoassist.bound.ocp import EPS_ABS, SOLVED, Guess, Ocp, OcpSolution
from ecoassist.bound.receding import Reference, Windows, receding
from ecoassist.io import write_text_atomic

ARRAYS = ("speed", "gap", "torque", "weights", "shift", "stage_reward", "stage_fuel_g", "stage_distance_m",
          "stage_err2", "stage_terms", "step_speed")
SCALARS = ("reward", "fuel_g", "distance_m", "err2", "n_steps", "status", "iterations", "wall_s")


def dump(sol: OcpSolution) -> dict:
    return {**{k: np.asarray(getattr(sol, k)).tolist() for k in ARRAYS}, **{k: getattr(sol, k) for k in SCALARS}}


def undump(d: dict) -> OcpSolution:
    arrays = {k: np.asarray(d[k], float) for k in ARRAYS}
    return OcpSolution(**arrays, **{k: d[k] for k in SCALARS})


class WindowCache:
    """One file per window under a directory (written atomically: a killed run leaves whole windows)."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory

    def load(self, i: int) -> OcpSolution | None:
        path = self.dir / f"{i:04d}.json"
        return undump(json.loads(path.read_text())) if path.exists() else None

    def store(self, i: int, sol: OcpSolution) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.dir / f"{i:04d}.json", json.dumps(dump(sol)))


def solve_window(say):
    """One window. Relaxed: cold from the guess (the previous window's optimum, then the reference followed
    through the model) through the ε continuation, which finds better optima than a solve at the final ε
    alone (the first 15 s of ARTEMIS Urban: 0.8232 against 0.7821 mean reward, in 62 s against 37 s). Gears
    fixed: warm (a small barrier that keeps the guess). Where IPOPT does not converge, or ends below a
    feasible guess, one second start: warm from the guess where it is feasible (a relaxed window), else cold
    (at the final ε alone; gears fixed: through the continuation); the better converged of the two is kept.
    A cold solve can end far below its guess (the first 120 s of ARTEMIS Urban, window 5: 0.54 against the
    reference's 0.96 on the FMU, and the chain never recovered); a warm start of every relaxed window from the
    previous solution ends in worse local optima (the second window: 0.717 against 0.792)."""
    def solve(ocp: Ocp, guess: Guess, gears: np.ndarray | None, i: int) -> OcpSolution:
        sol = ocp.solve(guess, gears, warm=gears is not None)
        start = ocp.evaluate(guess)
        feasible = max(ocp.constraint_violation(start), ocp.bound_violation(guess, gears)) <= 1e-6
        below = feasible and start.reward > sol.reward
        if sol.status in SOLVED and not below:
            return sol
        why = f"{sol.status}, {sol.reward_mean:.4f}" + (f", below its guess ({start.reward_mean:.4f})" if below
                                                           else "")
        if gears is None and feasible:
            return _better(ocp, sol, ocp.solve(guess, gears, warm=True),
                           f"    window {i + 1}: {why}; warm from the guess", say)
        again = dict(warm=False, steps=(EPS_ABS,)) if gears is None else dict(warm=False)
        return _better(ocp, sol, ocp.solve(guess, gears, **again), f"    window {i + 1}: {why}; "
                       f"{'at the final ε alone' if gears is None else 'through the continuation'}", say)
    return solve


def _better(ocp: Ocp, first: OcpSolution, second: OcpSolution, what: str, say) -> OcpSolution:
    """The better of two solves of one window: of those IPOPT reports converged, the higher reward; if
    neither converged, the nearer feasible (the chain goes on from its end state; a higher reward of a point
    that breaks the continuity means nothing), then the higher reward. Both solves' time and iterations."""
    say(f"{what}: {second.status}, {second.reward_mean:.4f}")
    both = (first, second)
    solved = [s for s in both if s.status in SOLVED]
    if solved:
        keep = max(solved, key=lambda s: s.reward)
    else:
        keep = min(both, key=lambda s: (round(ocp.constraint_violation(s), 4), -s.reward))
        say(f"    neither converged: kept the {'first' if keep is first else 'second'} (largest violation "
            f"{ocp.constraint_violation(keep):.1e})")
    keep.wall_s, keep.iterations = first.wall_s + second.wall_s, first.iterations + second.iterations
    return keep


def solve_tier_b_cycle(p, windows: Windows, directory: Path, library_dir: Path, say=print) -> dict:
    """The whole cycle by receding windows; the result dict of `solve_tier_b` plus the windows."""
    from ecoassist.bound.rounding import sum_up_rounding
    from ecoassist.pipelines.bound import (
        reference_gaps,
        reference_schedule,
        resimulate_schedule,
        tier_b_case,
        tier_b_ocp,
    )

    t0 = time.perf_counter()
    spec = p.setup.spec
    rho = spec.fuel_density_kgpl
    full = tier_b_case(p)
    ocp = tier_b_ocp(p, stages=windows.stages, library_dir=library_dir)
    K, G = full.n_stages, ocp.truck.n_gears
    n_win = len(windows.starts(K))
    say(f"  Tier B by receding windows: {K} stages x {G} gears, windows of {windows.stages} stages committing "
        f"{windows.commit} ({n_win} windows); NLP built in {ocp.build_s:.0f} s")
    speed, ref_gears, ref_torque = reference_schedule(p, K)
    ref = Reference(speed, ref_gears, ref_torque, reference_gaps(p, K))
    solve = solve_window(say)
    relaxed_cache = WindowCache(directory / "relaxed")
    say("  the relaxed chain (gears by partial outer convexification):")
    relaxed = receding(ocp, full, windows, ref, None, solve, relaxed_cache.load, relaxed_cache.store, say)
    sur = sum_up_rounding(relaxed.solution.weights, relaxed.solution.speed, full.gear0, spec.gear_allowed,
                          ocp.truck.shift_stages)
    gears_hash = hashlib.sha256(np.asarray(sur, np.int64).tobytes()).hexdigest()[:12]
    fixed_cache = WindowCache(directory / f"fixed_{gears_hash}")
    say("  the chain with the gears fixed (sum-up rounding of the relaxed chain):")
    fixed = receding(ocp, full, windows, ref, sur, solve, fixed_cache.load, fixed_cache.store, say)
    whole = ocp.with_case(full)
    rounded, worst = whole.rollout(fixed.solution.torque, sur)  # the stitched schedule from the cycle's start
    ref_model, _ = whole.rollout(whole.follow(speed, ref_gears, ref_torque), ref_gears)
    t1 = time.perf_counter()
    fmu = resimulate_schedule(p, sur, rounded.torque, rounded.step_speed)
    say(f"  the schedule on the FMU behind the filter: reward {fmu['reward_mean']:.4f}, {fmu['mpg']:.3f} MPG "
        f"({time.perf_counter() - t1:.0f} s)")
    best, sched = relaxed.solution, rounded
    return {
        "receding": {"window_stages": windows.stages, "commit_stages": windows.commit,
                     "stage_s": p.settings.stage_s, "relaxed_windows": relaxed.windows,
                     "fixed_windows": fixed.windows, "relaxed_status": best.status,
                     "fixed_status": fixed.solution.status,
                     "stitched_fixed_model_reward_mean": fixed.solution.reward_mean,
                     "build_s": ocp.build_s},
        "relaxed": best.as_dict(rho),
        "relaxed_runs": {"receding windows, relaxed": best.as_dict(rho),
                         "receding windows, gears fixed": fixed.solution.as_dict(rho)},
        "relaxed_violation": None,
        "reference_model": ref_model.as_dict(rho),
        "fixed_reference_gears": None,
        "rounded_model": sched.as_dict(rho), "rounding": "sum-up rounding",
        "rounded_fmu": {k: fmu[k] for k in ("reward_mean", "mpg", "a_rms", "z_min", "collisions", "shifts",
                                            "interventions", "fuel_g", "distance_km")},
        "gap_model_pct": 100.0 * (1.0 - sched.reward / best.reward),
        "gap_fmu_pct": 100.0 * (1.0 - fmu["reward_mean"] / best.reward_mean),
        "constraint_violation_rounded": worst,
        "gears": np.asarray(sur).tolist(), "torque": sched.torque.tolist(), "speed": sched.speed.tolist(),
        "step_speed": sched.step_speed.tolist(),
        "fuel_fit_rms_gps": ocp.truck.maps.fuel_rms_gps, "full_load_fit_rms_nm": ocp.truck.maps.full_load_rms_nm,
        "n_stages": K, "wall_s": time.perf_counter() - t0, "load_average": os.getloadavg()[0],
    }
