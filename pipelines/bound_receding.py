"""What a receding window of Tier B reads (`chain_setup`: the NLP, the cycle's case, the reference) and how
it is solved (`solve_window`: the starts and the choice between two solves) and kept (`WindowCache`: one file
per window, <cache>/<key>/w<W>_c<C>/{relaxed,fixed_<gears hash>}/<i>.json, the key that of the episode and of
this code, `WINDOW_CODE`), so a run stopped mid-cycle resumes at the next window. The whole cycle's pipeline,
which only picks the gears of the chains it runs, is `bound_cycle.py`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecoassist.bound.ocp import EPS_ABS, SOLVED, Guess, Ocp, OcpCase, OcpSolution
from ecoassist.bound.receding import Chain, Reference, Windows, receding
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
        feasible = max(ocp.constraint_violation(start, gears is not None), ocp.bound_violation(guess, gears)) <= 1e-6
        below = feasible and start.reward > sol.reward
        if sol.status in SOLVED and not below:
            return sol
        why = f"{sol.status}, {sol.reward_mean:.4f}" + (f", below its guess ({start.reward_mean:.4f})" if below
                                                           else "")
        if gears is None and feasible:
            return _better(ocp, sol, ocp.solve(guess, gears, warm=True), gears,
                           f"    window {i + 1}: {why}; warm from the guess", say)
        again = dict(warm=False, steps=(EPS_ABS,)) if gears is None else dict(warm=False)
        return _better(ocp, sol, ocp.solve(guess, gears, **again), gears, f"    window {i + 1}: {why}; "
                       f"{'at the final ε alone' if gears is None else 'through the continuation'}", say)
    return solve


def _better(ocp: Ocp, first: OcpSolution, second: OcpSolution, gears: np.ndarray | None, what: str,
            say) -> OcpSolution:
    """The better of two solves of one window: of those IPOPT reports converged, the higher reward; if
    neither converged, the nearer feasible (the chain goes on from its end state; a higher reward of a point
    that breaks the continuity means nothing), then the higher reward. Both solves' time and iterations."""
    say(f"{what}: {second.status}, {second.reward_mean:.4f}")
    both = (first, second)
    solved = [s for s in both if s.status in SOLVED]
    if solved:
        keep = max(solved, key=lambda s: s.reward)
    else:
        violation = {id(s): ocp.constraint_violation(s, gears is not None) for s in both}
        keep = min(both, key=lambda s: (round(violation[id(s)], 4), -s.reward))
        say(f"    neither converged: kept the {'first' if keep is first else 'second'} (largest violation "
            f"{violation[id(keep)]:.1e})")
    keep.wall_s, keep.iterations = first.wall_s + second.wall_s, first.iterations + second.iterations
    return keep


@dataclass
class ChainSetup:
    """What every window of a chain reads: the NLP of a window's shape, the whole cycle's case, the reference
    (its schedule, the guesses' tail, and its gaps: the guesses follow them, each window's end is held by them)
    and how a window is solved."""

    ocp: Ocp
    full: OcpCase
    ref: Reference
    windows: Windows
    solve: Callable[[Ocp, Guess, np.ndarray | None, int], OcpSolution]

    def run(self, gears: np.ndarray | None, directory: Path, say=print) -> Chain:
        """The chain, relaxed (gears None) or with these gears fixed, its windows kept under `directory`
        (relaxed/, or fixed_<a hash of the gears>/)."""
        name = "relaxed" if gears is None else \
            f"fixed_{hashlib.sha256(np.asarray(gears, np.int64).tobytes()).hexdigest()[:12]}"
        cache = WindowCache(directory / name)
        return receding(self.ocp, self.full, self.windows, self.ref, gears, self.solve, cache.load, cache.store,
                        say)


def chain_setup(p, windows: Windows, library_dir: Path, say=print) -> ChainSetup:
    """The chains' setup for the bound's episode `p` (a BoundProblem)."""
    from ecoassist.pipelines.bound_episode import reference_gaps, reference_schedule, tier_b_case, tier_b_ocp

    full = tier_b_case(p)
    speed, gears, torque = reference_schedule(p, full.n_stages)
    return ChainSetup(tier_b_ocp(p, stages=windows.stages, library_dir=library_dir), full,
                      Reference(speed, gears, torque, reference_gaps(p, full.n_stages)), windows, solve_window(say))
