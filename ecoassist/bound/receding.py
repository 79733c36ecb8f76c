"""Tier B over a whole cycle by receding windows: the NLP (ocp.py) solved on windows of W stages, each
committing its first C stages and starting the next one from the committed end state (the stage
before it: its torque, gear weights and shift share), warm-started from the previous window's
solution and, for its last stages, the reference driven through the model (`Ocp.follow`). Each window
keeps its slice of the case's tube around the reference (`OcpCase.tube`, Tier A's neighbourhood): without
one the chain derailed on ARTEMIS Urban (after a window IPOPT did not solve, eq. 1 over the next 15 s
windows preferred stopping, until the gap reached the radar's range and no window was feasible). Each
window but the cycle's last also ends no further behind the lead than the reference there, or than it
started (`Reference.gap`, `end_gap_at_most`: a terminal constraint): within the tube a 15 s window still
preferred lagging at its lower speed edge, and the next window, where the lead slowed to a stop, then had to
close the gap into the tube's narrow end, and IPOPT did not converge there.

What the stitched trajectory is (stated): NOT a strict bound on the whole cycle. A window cannot see
beyond its horizon, so its committed part is optimal for the window, not for the cycle; and each window
starts where the relaxed chain left off, not where an integer schedule would be. What holds per
window: its relaxed optimum bounds (locally, as every Tier B figure) any integer schedule of the same
window from the same start. The stitched relaxed reward is therefore an estimate of the ceiling, the
"receding-window relaxed optimum".

The chain is resumable: each window's solution goes through `store` (the caller's disk cache), so a
run stopped mid-cycle resumes at the next window.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ecoassist.bound.ocp import Guess, Ocp, OcpCase, OcpSolution, as_guess, one_hot


@dataclass(frozen=True)
class Windows:
    """W stages per window, the first C committed."""

    stages: int
    commit: int

    def starts(self, n_total: int) -> list[int]:
        """The windows' first stages: every C stages, the last one moved back to end at the cycle's end."""
        if not 0 < self.commit <= self.stages:
            raise ValueError(f"commit {self.commit} must be in 1..{self.stages} stages")
        if n_total < self.stages:
            raise ValueError(f"a cycle of {n_total} stages is shorter than one window ({self.stages})")
        out = [0]
        while out[-1] + self.stages < n_total:
            out.append(min(out[-1] + self.commit, n_total - self.stages))
        return out


@dataclass(frozen=True)
class Reference:
    """The reference schedule on the whole cycle's stage grid (the tail of each window's guess)."""

    speed: np.ndarray  # (K·n + 1,) speeds per plant step
    gears: np.ndarray  # (K,)
    torque: np.ndarray  # (K, n) torques per plant step
    gap: np.ndarray | None = None  # (K·n + 1,) gaps per plant step: the guesses follow them too, and each
    # window's end is held no further behind


def window_case(full: OcpCase, start: int, stages: int, before: OcpSolution | None, at: int) -> OcpCase:
    """The window [start, start + stages) of the whole cycle, starting from node `at` of the previous
    window's solution `before` (None: the cycle's start)."""
    sl = slice(start, start + stages)
    case = replace(full, lead_advance_m=full.lead_advance_m[sl], lead_speed_mps=full.lead_speed_mps[sl],
                   lead_accel_mps2=full.lead_accel_mps2[sl],
                   tube=None if full.tube is None else full.tube[start:start + stages + 1])
    if before is None:
        return case
    return replace(case, v0=float(before.speed[at]), z0=float(before.gap[at]),
                   gear0=int(np.argmax(before.weights[at - 1])) + 1, w_prev=before.weights[at - 1].copy(),
                   torque_prev=float(before.torque[at - 1, -1]), shift_prev=float(before.shift[at - 1]))


def end_gap_at_most(case: OcpCase, gap_m: float) -> OcpCase:
    """The case with its last node's gap at most `gap_m` (inside its tube, if it has one)."""
    K = case.n_stages
    tube = np.tile([0.0, np.inf, 0.0, np.inf], (K + 1, 1)) if case.tube is None else case.tube.copy()
    tube[-1, 3] = min(tube[-1, 3], gap_m)
    return replace(case, tube=tube)


def window_guess(ocp: Ocp, start: int, before: OcpSolution | None, at: int, ref: Reference,
                 gears: np.ndarray | None) -> Guess:
    """The previous solution from node `at` on, then the reference's speeds followed through the model
    (in the reference's gears, or the fixed ones) from its last node; a whole window of that on the first."""
    K, G = ocp.case.n_stages, ocp.truck.n_gears
    keep = 0 if before is None else len(before.torque) - at
    head_case = ocp.case if before is None else replace(
        ocp.case, v0=float(before.speed[-1]), z0=float(before.gap[-1]),
        gear0=int(np.argmax(before.weights[-1])) + 1, w_prev=before.weights[-1],
        torque_prev=float(before.torque[-1, -1]),
        shift_prev=float(before.shift[-1]))
    tail = slice(start + keep, start + K)
    tail_gears = (ref.gears if gears is None else gears)[tail].copy()
    if gears is None and before is not None:
        # the tail's first stage turns the head's fractional weights into one gear, a partial shift; a shift of
        # the reference's in the stage after it would break "one shift at a time": the head's gear held there
        tail_gears[:2] = int(np.argmax(before.weights[-1])) + 1
    tail_case = replace(head_case, lead_advance_m=ocp.case.lead_advance_m[keep:],
                        lead_speed_mps=ocp.case.lead_speed_mps[keep:], lead_accel_mps2=ocp.case.lead_accel_mps2[keep:],
                        tube=None if ocp.case.tube is None else ocp.case.tube[keep:])
    follower = ocp.with_case(tail_case)
    n = ocp.case.steps_per_stage
    steps = slice((start + keep) * n, (start + K) * n + 1)
    gap = None if ref.gap is None else ref.gap[steps]
    torque = follower.follow(ref.speed[steps], tail_gears, ref.torque[tail], gap)
    sol, _ = follower.rollout(torque, tail_gears)
    if before is None:
        return as_guess(sol)
    return Guess(np.r_[before.speed[at:], sol.speed[1:]], np.r_[before.gap[at:], sol.gap[1:]],
                 np.vstack([before.torque[at:], sol.torque]), np.vstack([before.weights[at:], one_hot(tail_gears, G)]))


@dataclass
class Chain:
    """The stitched result of a receding chain: the committed stages of every window."""

    solution: OcpSolution
    windows: list[dict]  # per window: start, committed stages, status, iterations, wall time, reward


def stitch(parts: list[tuple[OcpSolution, int]], status: str, wall_s: float) -> OcpSolution:
    """Committed pieces (solution, stages kept) into one trajectory."""
    def cat(get, nodes: bool = False):
        arrays = [get(s)[:c] for s, c in parts]
        if nodes:
            last, c = parts[-1]
            arrays.append(get(last)[c:c + 1])
        return np.concatenate(arrays)

    sol = OcpSolution(cat(lambda s: s.speed, True), cat(lambda s: s.gap, True),
                      np.vstack([s.torque[:c] for s, c in parts]),
                      np.vstack([s.weights[:c] for s, c in parts]), cat(lambda s: s.shift),
                      float(cat(lambda s: s.stage_reward).sum()), float(cat(lambda s: s.stage_fuel_g).sum()),
                      float(cat(lambda s: s.stage_distance_m).sum()), float(cat(lambda s: s.stage_err2).sum()),
                      sum(c for _, c in parts) * parts[0][0].torque.shape[1], status,
                      sum(s.iterations for s, _ in parts), wall_s)
    sol.stage_reward, sol.stage_fuel_g = cat(lambda s: s.stage_reward), cat(lambda s: s.stage_fuel_g)
    sol.stage_distance_m, sol.stage_err2 = cat(lambda s: s.stage_distance_m), cat(lambda s: s.stage_err2)
    sol.stage_terms = np.vstack([s.stage_terms[:c] for s, c in parts])
    n = parts[0][0].torque.shape[1]
    sol.step_speed = np.concatenate([parts[0][0].step_speed[:1], *(s.step_speed[1:c * n + 1] for s, c in parts)])
    return sol


def receding(ocp: Ocp, full: OcpCase, windows: Windows, ref: Reference, gears: np.ndarray | None,
             solve: Callable[[Ocp, Guess, np.ndarray | None, int], OcpSolution],
             load: Callable[[int], OcpSolution | None], store: Callable[[int, OcpSolution], None],
             say: Callable[[str], None] = print) -> Chain:
    """The chain over the whole cycle, relaxed (gears None) or with these gears fixed. `solve(ocp, guess,
    window gears, window index)` solves one window; `load`/`store` the cache of window solutions."""
    starts = windows.starts(full.n_stages)
    n = len(starts)
    parts: list[tuple[OcpSolution, int]] = []
    info: list[dict] = []
    before, at, t0, solved_here = None, 0, time.perf_counter(), 0
    for i, start in enumerate(starts):
        commit = (starts[i + 1] if i + 1 < n else full.n_stages) - start
        sol = load(i)
        cached = sol is not None
        if sol is None:
            case = window_case(full, start, windows.stages, before, at)
            end = start + windows.stages
            if ref.gap is not None and end < full.n_stages:
                # the terminal constraint: the window ends no further behind the lead than the reference there,
                # or than it started (behind a stopped lead the reference may stand nearer: no creeping forced)
                case = end_gap_at_most(case, max(float(ref.gap[end * full.steps_per_stage]), case.z0))
            win = ocp.with_case(case)
            g = None if gears is None else gears[start:start + windows.stages]
            sol = solve(win, window_guess(win, start, before, at, ref, gears), g, i)
            store(i, sol)
            solved_here += 1
        parts.append((sol, commit))
        info.append({"window": i, "start_stage": start, "committed": commit, "status": sol.status,
                     "iterations": sol.iterations, "wall_s": sol.wall_s, "reward_mean": sol.reward_mean,
                     "cached": cached})
        elapsed = time.perf_counter() - t0
        eta = elapsed / solved_here * (n - i - 1) if solved_here else 0.0
        say(f"  window {i + 1} of {n} (stages {start}..{start + windows.stages}): {sol.status}, "
            f"{sol.iterations} it., {sol.wall_s:.1f} s{' (cache)' if cached else ''}; elapsed {elapsed:.0f} s, "
            f"ETA {eta:.0f} s")
        if i + 1 < n:
            before, at = sol, starts[i + 1] - start
    ok = all(w["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for w in info)
    bad = sum(w["status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for w in info)
    status = "all windows solved" if ok else f"{bad} of {n} windows not solved"
    return Chain(stitch(parts, status, sum(w["wall_s"] for w in info)), info)
