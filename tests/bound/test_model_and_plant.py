"""Where Tier B's model meets the plant: the strict traction limit an integer schedule is held to (the FMU's
clutch opens below a gear's lock speed), the follower's gap feedback (`Ocp.follow`) and the re-simulation's
feedback towards the planned speed and gap (`ScheduleController`)."""

import numpy as np
import pytest

from ecoassist.bound.ocp import Guess, Ocp, OcpCase, OcpReward, Truck, ecbf_rows, one_hot, step_gaps
from ecoassist.bound.problem import ScheduleController
from ecoassist.models.truck import TruckModel
from ecoassist.pipelines.assembly import make_filter, vehicle_of
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.world.car_following import WorldState
from ecoassist.world.driver import driver_preset
from ecoassist.world.reward import RewardScales

MASS, N = 7500.0, 5


@pytest.fixture(scope="module")
def parts():
    cfg = load_experiment(DEFAULT_CONFIG)
    spec, params = vehicle_of(cfg)
    truck = Truck(TruckModel.from_parameters(params), spec.brake_limit_nm(MASS), 2)
    reward = OcpReward(RewardScales.for_vehicle(cfg.reward, spec), (1.0, 0.5, 0.9))
    rows = ecbf_rows(make_filter(cfg.ecbf, spec, 0.1).equations)
    return spec, (truck, driver_preset("conscientious"), reward, rows)


def _case(stages: int, v0: float, gear0: int, z0: float, lead_speed: float) -> OcpCase:
    t = np.arange(stages * N + 1) * 0.1
    return OcpCase.of(z0 + lead_speed * t, np.full(len(t), lead_speed), 0.1, N, z0, MASS, v0=v0, gear0=gear0)


def test_an_integer_schedule_gets_no_traction_below_its_gear_s_lock_speed(parts):
    """Gear 6 (above the launch gears) just below its lock speed: the FMU passes no engine torque there; the
    relaxed NLP's looser ramp accepts a pulling torque (as a bound must), the strict limit of an integer
    schedule (its rollout, the fixed-gear NLP) refuses it, and accepts it once the engine is locked."""
    spec, args = parts
    gear, torque = 6, 2000.0
    lock = spec.idle_speed_radps * spec.wheel_radius_m / spec.total_ratio(gear)
    assert gear > spec.launch_gear_max and spec.max_traction_nm(lock - 0.05, gear) == 0.0
    for v0, strict_ok in ((lock - 0.05, False), (lock + 0.6, True)):
        case = _case(1, v0, gear, 40.0, v0 + 2.0)
        ocp = Ocp(args[0], case, *args[1:])
        sol, worst = ocp.rollout(np.full((1, N), torque), np.array([gear]))
        assert (worst <= 1e-6) == strict_ok, (v0, worst)
        point = ocp.evaluate(Guess(sol.speed, sol.gap, sol.torque, one_hot(np.array([gear]), ocp.truck.n_gears)))
        assert ocp.violation_by_group(point, strict=False)["stage rows"] <= 1e-6
        assert (ocp.violation_by_group(point, strict=True)["stage rows"] <= 1e-6) == strict_ok


def test_the_follower_makes_up_a_gap_error(parts):
    """A profile at the lead's steady speed and gap, followed from 2 m further back: with the profile's gaps the
    model closes the error (it decays in ~2 s); on speeds alone it stays 2 m behind for good."""
    _, args = parts
    stages, v, gap = 20, 8.0, 25.0
    case = _case(stages, v, 7, gap + 2.0, v)
    ocp = Ocp(args[0], _case(1, v, 7, gap, v), *args[1:]).with_case(case)
    speeds, gears = np.full(stages * N + 1, v), np.full(stages, 7)
    start = np.full((stages, N), 800.0)
    for gaps, final_error in ((None, (1.9, 2.1)), (np.full(stages * N + 1, gap), (-0.05, 0.05))):
        sol, worst = ocp.rollout(ocp.follow(speeds, gears, start, gaps), gears)
        assert worst <= 1e-6
        assert final_error[0] <= sol.gap[-1] - gap <= final_error[1], sol.gap[-1]
        np.testing.assert_allclose(step_gaps(case, sol.step_speed)[::N], sol.gap, atol=1e-9)


def test_the_schedule_s_replay_pulls_towards_the_planned_gap(parts):
    """On the plan's speed but 2 m further back than planned, the replay adds m r k_z 2 m to the planned torque;
    on plan, it adds nothing."""
    spec, _ = parts
    plan_torque = np.full((2, N), 1000.0)
    speed, gap = np.full(2 * N + 1, 8.0), np.full(2 * N + 1, 25.0)
    ctl = ScheduleController(spec, np.array([7, 7]), plan_torque, speed, gap, N)
    state = WorldState(step=3, speed=8.0, gear=7, mass=MASS, gap=25.0)
    assert ctl.act(state).torque_nm == pytest.approx(1000.0)
    state.gap = 27.0
    cmd = ctl.act(state)
    assert cmd.torque_nm == pytest.approx(1000.0 + MASS * spec.wheel_radius_m * ctl.k_z * 2.0) and cmd.gear == 7
