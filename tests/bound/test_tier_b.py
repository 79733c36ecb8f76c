"""Tier B of the bound (ecoassist/bound/ocp.py): the NLP against brute force on a tiny case, and the
whole chain (relaxed NLP, rounding, fixed-gear NLP, the FMU) on the first seconds of ARTEMIS Urban."""

import itertools
import json

import numpy as np
import pytest

from ecoassist.bound.ocp import SOLVED, Guess, Ocp, OcpCase, OcpReward, Truck, ecbf_rows, one_hot
from ecoassist.bound.rounding import sum_up_rounding
from ecoassist.models.truck import TruckModel
from ecoassist.pipelines.assembly import make_filter, vehicle_of
from ecoassist.pipelines.cli import DEFAULT_CONFIG, main
from ecoassist.pipelines.config import load_experiment
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.driver import driver_preset
from ecoassist.world.reward import RewardScales

GEARS = (3, 4)  # the tiny case's gears (others fixed at weight 0)


@pytest.fixture(scope="module")
def tiny():
    """Two stages of one plant step each behind a lead at a steady 8 m/s, from 6 m/s at 25 m in gear 3: every
    gear sequence over GEARS and a grid of the torques (one per plant step), against the NLP. One step per
    stage keeps the brute force's grid small; the windows below check stages of five steps."""
    cfg = load_experiment(DEFAULT_CONFIG)
    spec, params = vehicle_of(cfg)
    model = TruckModel.from_parameters(params)
    mass, n = 7500.0, 1
    t = np.arange(2 * n + 1) * 0.1
    case = OcpCase.of(25.0 + 8.0 * t, np.full(len(t), 8.0), 0.1, n, 25.0, mass, v0=6.0, gear0=3)
    truck = Truck(model, spec.brake_limit_nm(mass), 2)
    reward = OcpReward(RewardScales.for_vehicle(cfg.reward, spec), (1.0, 0.5, 0.9))
    rows = ecbf_rows(make_filter(cfg.ecbf, spec, 0.1).equations)
    ocp = Ocp(truck, case, driver_preset("conscientious"), reward, rows)
    return ocp, spec


def _brute_force(ocp: Ocp, spec: VehicleSpec):
    """The best (reward, gears, torques) over GEARS^2 and a torque grid, each schedule simulated on the
    NLP's model (Ocp.rollout) and kept only where it is feasible."""
    grid = np.linspace(-0.2, 1.0, 25) * spec.max_traction_nm(6.0, 4)
    best = (-np.inf, None, None)
    for gears in itertools.product(GEARS, repeat=2):
        for torque in itertools.product(grid, repeat=2):
            sol, worst = ocp.rollout(np.array(torque).reshape(2, 1), np.array(gears))
            if worst <= 1e-9 and sol.reward > best[0]:
                best = (sol.reward, np.array(gears), np.array(torque).reshape(2, 1))
    return best


def test_nlp_matches_brute_force_on_a_tiny_case(tiny):
    """The relaxed optimum bounds the brute-force optimum; with the brute force's gears fixed, the NLP
    finds the brute force's reward or better, by at most what the torque grid misses (stated: 1e-3 of
    the reward summed over the steps)."""
    ocp, spec = tiny
    reward, gears, torque = _brute_force(ocp, spec)
    assert np.isfinite(reward)
    mask = np.zeros(ocp.truck.n_gears)
    mask[[g - 1 for g in GEARS]] = 1.0
    start = Guess(np.full(3, 6.0), np.full(3, 25.0), torque, one_hot(gears, ocp.truck.n_gears))
    fixed = ocp.solve(start, gears)
    assert fixed.status == "Solve_Succeeded"
    assert fixed.reward >= reward - 1e-6 and fixed.reward - reward <= 1e-3 * fixed.n_steps
    relaxed = ocp.solve(start)
    assert relaxed.status in SOLVED
    assert relaxed.reward >= fixed.reward - 1e-6


def test_sum_up_rounding_keeps_the_plant_s_rules():
    w = np.array([[0.4, 0.6], [0.4, 0.6], [0.9, 0.1], [0.0, 1.0], [0.0, 1.0]])
    # a shift lasts two stages: none starts in the second (the shift to 1 in stage 2 holds stage 3)
    assert sum_up_rounding(w, np.zeros(6), 1, lambda v, a, b: True, 2).tolist() == [2, 2, 1, 1, 2]
    assert sum_up_rounding(np.array([[0, 1], [1, 0], [1, 0]]), np.zeros(4), 1, lambda v, a, b: True, 2).tolist() \
        == [2, 2, 1]
    # a refused request holds the gear
    assert sum_up_rounding(w, np.zeros(6), 1, lambda v, a, b: False, 2).tolist() == [1] * 5
    # the largest deficit among the gears the plant accepts: 3 is refused, so 2 (not the held 1)
    w3 = np.array([[0.2, 0.3, 0.5]] * 3)
    only_2 = lambda v, a, b: b != 3  # noqa: E731
    assert sum_up_rounding(w3, np.zeros(4), 1, only_2, 2).tolist() == [2, 2, 1]


def test_a_dwell_keeps_the_rounding_from_chattering():
    """Weights spread evenly over gears 2 and 4: plain sum-up rounding changes gear as often as a shift allows;
    with a dwell of D stages it changes at most every D stages, and its running integral still follows the
    relaxation's within D stages of each gear."""
    K, D = 40, 8
    w = np.zeros((K, 4))
    w[:, [1, 3]] = 0.5
    anything = lambda v, a, b: True  # noqa: E731
    plain = sum_up_rounding(w, np.zeros(K + 1), 2, anything, 2)
    dwell = sum_up_rounding(w, np.zeros(K + 1), 2, anything, 2, dwell_stages=D)
    changes = [np.flatnonzero(np.diff(np.r_[2, g])) for g in (plain, dwell)]
    assert len(changes[0]) >= K // 2 - 1
    assert len(changes[1]) >= 2 and np.all(np.diff(changes[1]) >= D)
    drift = np.cumsum(w - np.eye(4)[dwell - 1], axis=0)
    assert np.abs(drift).max() <= D
    # no dwell is plain sum-up rounding
    assert sum_up_rounding(w, np.zeros(K + 1), 2, anything, 2, dwell_stages=0).tolist() == plain.tolist()


def test_tier_b_on_a_window_of_artemis_urban(tmp_path, truck_fmu, capsys):
    """The command on the first 10 s of ARTEMIS Urban (the launch, two shifts). Every check can fail: the
    relaxed NLP must converge (IPOPT's status) and bound the rounded schedule's reward on the model; the
    NLP with the reference's gears fixed, started from the reference driven through the model (a feasible
    point of it), must reach at least that point's reward; the schedule on the FMU behind the filter is
    collision-free and its reward within 0.02 of the model's; a second call comes from the cache."""
    out = tmp_path / "b.json"
    args = ["bound", "--tier", "B", "--end-s", "10", "--cache", str(tmp_path / "cache"), "-o", str(out)]
    assert main(args) == 0
    r = json.loads(out.read_text())
    assert r["relaxed"] is not None and r["relaxed"]["status"] in SOLVED
    assert r["relaxed_violation"] and max(r["relaxed_violation"].values()) <= 1e-6
    assert r["rounded_model"]["status"] in SOLVED
    assert r["relaxed"]["reward_sum"] >= r["rounded_model"]["reward_sum"]
    assert r["fixed_reference_gears"]["status"] in SOLVED
    assert r["fixed_reference_gears"]["reward_sum"] >= r["reference_model"]["reward_sum"]
    # every candidate's fixed-gear NLP is reported, and the schedule is the best that converged
    tried = r["fixed_solves"]
    assert set(tried) == {"sum-up rounding", "sum-up rounding, 3 s dwell", "reference's gears"}
    assert r["rounded_model"]["reward_mean"] == max(s["reward_mean"] for s in tried.values() if s["status"] in SOLVED)
    assert r["rounded_fmu"]["collisions"] == 0 and r["rounded_fmu"]["z_min"] > 0
    assert abs(r["rounded_fmu"]["reward_mean"] - r["rounded_model"]["reward_mean"]) <= 0.02
    assert "Tier B" in capsys.readouterr().out
    assert main(args) == 0
    assert "from the cache" in capsys.readouterr().out


def test_tier_b_by_receding_windows_on_the_first_3_s(tmp_path, truck_fmu, capsys):
    """The whole-cycle pipeline on a part (windows of 2 s committing 1 s): the relaxed chain, the chains with
    the gears fixed (sum-up rounding, plain and with a dwell, the reference's), the best rolled-out schedule kept
    and driven on the
    FMU (collision-free, its reward within 0.02 of the model's); a second call solves no window again."""
    out = tmp_path / "b.json"
    args = ["bound", "--tier", "B", "--end-s", "3", "--window", "2", "1", "--cache", str(tmp_path / "cache"),
            "-o", str(out)]
    assert main(args) == 0
    r = json.loads(out.read_text())
    chains = r["receding"]["fixed_chains"]
    assert set(chains) == {"sum-up rounding", "sum-up rounding, 3 s dwell", "reference's gears"}
    better = max(chains, key=lambda n: (chains[n]["largest_violation"] <= 1e-6,
                                        chains[n]["rolled_out"]["reward_sum"]))
    assert r["rounding"] == better
    assert r["rounded_model"]["reward_sum"] == chains[better]["rolled_out"]["reward_sum"]
    assert r["rounded_fmu"]["collisions"] == 0
    assert abs(r["rounded_fmu"]["reward_mean"] - r["rounded_model"]["reward_mean"]) <= 0.02
    assert "the chains with the gears fixed" in capsys.readouterr().out
    out.unlink()
    (tmp_path / "cache" / r["key"] / "tier_b_w4_c2.json").unlink()  # the result, not its windows
    assert main(args) == 0
    windows = [line for line in capsys.readouterr().out.splitlines() if " windows; " not in line
               and line.lstrip().startswith("window ") and " of " in line]
    assert len(windows) == (1 + len(chains)) * len(r["receding"]["relaxed_windows"])
    assert all("(cache)" in w for w in windows)
    assert json.loads(out.read_text())["rounded_model"] == r["rounded_model"]


def test_a_gear_sequence_held_where_the_plant_refuses():
    from ecoassist.bound.rounding import held_where_refused

    speed = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    # 1 -> 2 refused below 2 m/s: made at stage 2; a shift lasts two stages: 2 -> 3 waits for stage 4
    assert held_where_refused(np.array([2, 2, 2, 3, 3]), speed, 1, lambda v, a, b: v >= 2.0, 2).tolist() \
        == [1, 1, 2, 2, 3]
    assert held_where_refused(np.array([1, 2, 1]), speed, 1, lambda v, a, b: True, 1).tolist() == [1, 2, 1]
