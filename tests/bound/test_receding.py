"""Receding windows of Tier B (ecoassist/bound/receding.py) on a tiny synthetic cycle: the windows cover
the cycle, each starts from the previous one's committed end state (speed, gap, torque, gear weights,
shift), the stitched schedule is the one the model drives from the cycle's start, and a chain stopped
after its first window resumes from the cache to the same result."""

import numpy as np
import pytest

from ecoassist.bound.ocp import SOLVED, Ocp, OcpCase, OcpReward, Truck, ecbf_rows
from ecoassist.bound.receding import Reference, Windows, receding
from ecoassist.models.truck import TruckModel
from ecoassist.pipelines.assembly import make_filter, vehicle_of
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.world.driver import driver_preset
from ecoassist.world.reward import RewardScales

N_STAGES, WINDOW = 5, Windows(3, 2)


def test_windows_cover_the_cycle():
    assert Windows(60, 40).starts(1986)[-1] == 1986 - 60
    s = Windows(3, 2).starts(8)
    assert s == [0, 2, 4, 5]
    assert all(b - a <= 2 for a, b in zip(s, s[1:], strict=False))
    assert Windows(3, 3).starts(3) == [0]
    with pytest.raises(ValueError, match="shorter"):
        Windows(4, 2).starts(3)


@pytest.fixture(scope="module")
def chain_setup():
    """A lead speeding up from 6 to 9 m/s over 2.5 s, the truck from 6 m/s at 25 m in gear 5; the NLP of
    a 3-stage window (not compiled: a tiny NLP)."""
    cfg = load_experiment(DEFAULT_CONFIG)
    spec, params = vehicle_of(cfg)
    mass, n = 7500.0, 5
    t = np.arange(N_STAGES * n + 1) * 0.1
    v_lead = 6.0 + 1.2 * t
    pos = 25.0 + np.r_[0.0, np.cumsum(0.5 * (v_lead[1:] + v_lead[:-1]) * 0.1)]
    full = OcpCase.of(pos, v_lead, 0.1, n, 25.0, mass, v0=6.0, gear0=5)
    truck = Truck(TruckModel.from_parameters(params), spec.brake_limit_nm(mass), 2)
    reward = OcpReward(RewardScales.for_vehicle(cfg.reward, spec), (1.0, 0.5, 0.9))
    rows = ecbf_rows(make_filter(cfg.ecbf, spec, 0.1).equations)
    win = OcpCase.of(pos[: WINDOW.stages * n + 1], v_lead[: WINDOW.stages * n + 1], 0.1, n, 25.0, mass, v0=6.0,
                     gear0=5)
    ocp = Ocp(truck, win, driver_preset("conscientious"), reward, rows)
    speed = 6.0 + 0.12 * np.arange(N_STAGES * n + 1)  # per plant step
    ref = Reference(speed, np.array([5, 5, 5, 6, 6]), np.full((N_STAGES, n), 800.0))
    return ocp, full, ref


def _solve(ocp, guess, gears, i):
    return ocp.solve(guess, gears, warm=False)


def test_the_stitched_schedule_is_what_the_model_drives(chain_setup):
    """With gears fixed (one shift, 5 → 6 in stage 1: its traction interruption runs into the second
    window), the stitched nodes are the model's rollout of the stitched torques from the cycle's start, and
    its reward is the rollout's: each window started from the last one's committed speed, gap, torque and
    shift."""
    ocp, full, ref = chain_setup
    gears = np.array([5, 6, 6, 6, 6])
    store: dict = {}
    chain = receding(ocp, full, WINDOW, ref, gears, _solve, store.get, store.__setitem__, say=lambda *_: None)
    assert [w["start_stage"] for w in chain.windows] == [0, 2]
    assert all(w["status"] in SOLVED for w in chain.windows), chain.windows
    sol = chain.solution
    assert len(sol.torque) == N_STAGES and len(sol.speed) == N_STAGES + 1
    rolled, worst = ocp.with_case(full).rollout(sol.torque, gears)
    assert worst <= 1e-6
    np.testing.assert_allclose(rolled.speed, sol.speed, atol=1e-6)
    np.testing.assert_allclose(rolled.gap, sol.gap, atol=1e-6)
    assert rolled.reward == pytest.approx(sol.reward, abs=1e-6)
    # resumable: a chain stopped after its first window solves only the second, to the same schedule
    calls = []
    partial = {0: store[0]}
    again = receding(ocp, full, WINDOW, ref, gears, lambda *a: calls.append(a[3]) or _solve(*a), partial.get,
                     partial.__setitem__, say=lambda *_: None)
    assert calls == [1]
    np.testing.assert_allclose(again.solution.torque, sol.torque, atol=1e-6)


def test_the_relaxed_chain_bounds_its_rounded_chain(chain_setup):
    """Per window the relaxed optimum is at least the fixed-gear optimum of the same window from the same
    start; on the first window (same start for both chains) that is checked directly."""
    ocp, full, ref = chain_setup
    store: dict = {}
    relaxed = receding(ocp, full, WINDOW, ref, None, _solve, store.get, store.__setitem__, say=lambda *_: None)
    gears = np.argmax(relaxed.solution.weights, axis=1) + 1
    fixed_store: dict = {}
    receding(ocp, full, WINDOW, ref, gears, _solve, fixed_store.get, fixed_store.__setitem__, say=lambda *_: None)
    assert store[0].status in SOLVED and fixed_store[0].status in SOLVED
    assert store[0].reward >= fixed_store[0].reward - 1e-6


def test_controllers_on_the_tier_b_figure():
    """The way to the relaxed optimum in reward from the literal baseline: 0 at the baseline, 100 at the
    optimum; a controller above it is flagged (the figure would then not be a ceiling)."""
    from ecoassist.bound.front import place_tier_b

    result = {"cycle": "artemis_urban", "driver": "conscientious", "mass_kg": 7500.0, "relaxed": {"reward_mean": 0.9}}

    def rec(name, r, seed=0, cycle="artemis_urban"):
        return {"status": "ok", "cycle": cycle, "driver": "conscientious", "mass_kg": 7500.0, "grade_rad": 0.0,
                "controller": name, "seed": seed, "metrics": {"reward_mean": r, "mpg": 10.0, "a_rms": 0.4}}

    rows = {c["controller"]: c for c in place_tier_b(result, [rec("baseline", 0.5), rec("rl_ecbf", 0.8, 1),
                                                              rec("baseline_ecbf", 0.95), rec("rl", 0.1, 0, "nycc")])}
    assert set(rows) == {"baseline", "rl_ecbf (seed 1)", "baseline_ecbf"}
    assert rows["baseline"]["way_pct"] == pytest.approx(0.0)
    assert rows["rl_ecbf (seed 1)"]["way_pct"] == pytest.approx(75.0)
    assert rows["baseline_ecbf"]["above_bound"] and not rows["rl_ecbf (seed 1)"]["above_bound"]
    # a controller without the filter is outside the bound's class (it keeps the ECBF rows): marked, not a failure
    rl = place_tier_b(result, [rec("rl", 0.95)], unfiltered=("rl",))[0]
    assert rl["above_bound"] and rl["outside_class"] and not rows["baseline_ecbf"]["outside_class"]


def test_the_plan_s_speed_at_every_plant_step(chain_setup):
    """A solution's speed per plant step is its model's: the nodes among them, each step's from the last."""
    ocp, full, ref = chain_setup
    store: dict = {}
    sol = receding(ocp, full, WINDOW, ref, np.array([5, 6, 6, 6, 6]), _solve, store.get, store.__setitem__,
                   say=lambda *_: None).solution
    n = full.steps_per_stage
    assert sol.step_speed.shape == (N_STAGES * n + 1,)
    np.testing.assert_allclose(sol.step_speed[::n], sol.speed, atol=1e-9)
    rolled, _ = ocp.with_case(full).rollout(sol.torque, np.array([5, 6, 6, 6, 6]))
    np.testing.assert_allclose(rolled.step_speed, sol.step_speed, atol=1e-6)


def test_a_window_is_never_kept_below_its_feasible_guess():
    """A cold solve that ends below the window's feasible guess is solved again warm from the guess, and the
    better converged solve is kept (with both solves' time); one that ends above it is kept as it is."""
    from types import SimpleNamespace

    from ecoassist.pipelines.bound_receding import solve_window

    def sol(reward, status="Solve_Succeeded"):
        return SimpleNamespace(reward=reward, reward_mean=reward / 10, status=status, wall_s=1.0, iterations=5)

    class Fake:
        def __init__(self, results, guess_reward):
            self.results, self.guess_reward, self.calls = list(results), guess_reward, []

        def solve(self, guess, gears, warm=False, steps=None):
            self.calls.append(warm)
            return self.results.pop(0)

        def evaluate(self, guess):
            return sol(self.guess_reward, "evaluated")

        def constraint_violation(self, s, strict):
            return 0.0

        def bound_violation(self, guess, gears):
            return 0.0

    solve = solve_window(lambda *_: None)
    low = Fake([sol(3.0), sol(8.0)], guess_reward=7.0)
    kept = solve(low, None, None, 0)
    assert low.calls == [False, True] and kept.reward == 8.0 and kept.wall_s == 2.0
    high = Fake([sol(9.0)], guess_reward=7.0)
    assert solve(high, None, None, 0).reward == 9.0 and high.calls == [False]


def test_each_window_keeps_its_part_of_the_tube(chain_setup):
    """A tube around the reference (per node: speed and gap limits) goes with each window's slice of the
    cycle, and the NLP holds the window's nodes after the first (its fixed start) inside it."""
    from dataclasses import replace

    from ecoassist.bound.ocp import GAP_SCALE_M, SPEED_SCALE_MPS
    from ecoassist.bound.receding import window_case

    ocp, full, _ = chain_setup
    nodes = np.arange(N_STAGES + 1, dtype=float)
    tube = np.stack([5.0 + nodes, 8.0 + nodes, 10.0 + nodes, 40.0 + nodes], axis=1)
    full = replace(full, tube=tube)
    case = window_case(full, 2, WINDOW.stages, None, 0)
    np.testing.assert_array_equal(case.tube, tube[2:2 + WINDOW.stages + 1])
    lo, hi = ocp.with_case(case)._bounds(None)
    K = WINDOW.stages
    np.testing.assert_allclose(lo[1:K + 1] * SPEED_SCALE_MPS, case.tube[1:, 0])
    np.testing.assert_allclose(hi[1:K + 1] * SPEED_SCALE_MPS, case.tube[1:, 1])
    np.testing.assert_allclose(lo[K + 2:2 * K + 2] * GAP_SCALE_M, case.tube[1:, 2])
    np.testing.assert_allclose(hi[K + 2:2 * K + 2] * GAP_SCALE_M, case.tube[1:, 3])
    assert lo[0] == hi[0] == case.v0 / SPEED_SCALE_MPS  # the start stays the window's own


def test_each_window_but_the_last_ends_no_further_behind_than_the_reference(chain_setup):
    """The terminal constraint: given the reference's gaps, every window but the one that ends the cycle
    has its last node's gap at most the reference's there (or its own start gap, where that is larger), and
    its optimum keeps it."""
    from dataclasses import replace

    from ecoassist.bound.ocp import GAP_SCALE_M
    from ecoassist.bound.receding import end_gap_at_most, window_case

    ocp, full, ref = chain_setup
    free: dict = {}
    receding(ocp, full, WINDOW, ref, None, _solve, free.get, free.__setitem__, say=lambda *_: None)
    end_gap = free[0].gap[-1]  # where the first window ends when nothing holds it (the lead pulls away)
    assert end_gap > full.z0 + 0.2
    cap = 0.5 * (full.z0 + end_gap)  # the reference nearer there, further than the start
    gaps = np.full(N_STAGES * full.steps_per_stage + 1, cap)  # per plant step
    caps, store = [], {}

    def solve(win, guess, gears, i):
        caps.append(win._bounds(None)[1][2 * WINDOW.stages + 1] * GAP_SCALE_M)  # the last node's gap
        return _solve(win, guess, gears, i)

    receding(ocp, full, WINDOW, replace(ref, gap=gaps), None, solve, store.get, store.__setitem__,
             say=lambda *_: None)
    assert caps[0] == pytest.approx(cap) and caps[1] == pytest.approx(full.gap_max_m)
    assert store[0].status in SOLVED and store[0].gap[-1] <= cap + 1e-6
    # never nearer than the window's start: behind a stopped lead the truck need not creep up to the reference
    class Seen(Exception):
        pass

    def peek(win, guess, gears, i):
        caps.append(win._bounds(None)[1][2 * WINDOW.stages + 1] * GAP_SCALE_M)
        raise Seen

    caps.clear()
    with pytest.raises(Seen):
        near = replace(ref, gap=np.full(N_STAGES * full.steps_per_stage + 1, 1.0))
        receding(ocp, full, WINDOW, near, None, peek, {}.get, lambda *_: None, say=lambda *_: None)
    assert caps == [pytest.approx(full.z0)]
    # a tube's own last gap limit stays where it is the tighter one
    tube = np.tile([0.0, 30.0, 0.0, cap - 0.1], (N_STAGES + 1, 1))
    case = end_gap_at_most(window_case(replace(full, tube=tube), 0, WINDOW.stages, None, 0), cap)
    assert case.tube[-1, 3] == cap - 0.1 and case.tube[-2, 3] == cap - 0.1


def test_the_guess_holds_the_head_s_gear_where_its_tail_begins(chain_setup):
    """A relaxed window's guess: the previous optimum's overlap, then the reference's gears, but the overlap's
    gear held over the tail's first two stages, so that the guess keeps one shift at a time."""
    from dataclasses import replace

    from ecoassist.bound.receding import window_case, window_guess

    ocp, full, ref = chain_setup
    store: dict = {}
    receding(ocp, full, WINDOW, ref, None, _solve, store.get, store.__setitem__, say=lambda *_: None)
    before, start, at = store[0], 2, 2
    other = replace(ref, gears=np.array([5, 5, 5, 8, 8]))  # a shift where the tail begins
    win = ocp.with_case(window_case(full, start, WINDOW.stages, before, at))
    guess = window_guess(win, start, before, at, other, None)
    head = int(np.argmax(before.weights[-1])) + 1
    assert head != 8 and list(np.argmax(guess.weights[1:], axis=1) + 1) == [head, head]
    assert win.violation_by_group(win.evaluate(guess), strict=False)["one shift"] <= 1e-9
