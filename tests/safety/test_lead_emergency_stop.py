"""The default filter against a lead that brakes hard (issue 12): the lead stops at up to the stopping
row's stated limit (8 m/s², more than the truck's own 5 m/s² brakes) at the moment the truck follows
it closest, with the baseline and with a full-throttle adversary behind the filter: no collision,
the gap stays at z0. And the scenario's emergency stop itself."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ecoassist.errors import ConfigError
from ecoassist.pipelines.assembly import make_filter
from ecoassist.pipelines.config import load_experiment
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld, WorldState
from ecoassist.world.controllers import BaselineController, Command
from ecoassist.world.episode import EpisodeResult, run_episode
from ecoassist.world.scenario import LeadBrake, scenario, with_emergency_stop

Z0 = 2.0
WINDOW_S = 400.0


def test_emergency_stop_profile():
    v = np.array([0.0, 5.0, 10.0, 10.0, 10.0, 0.0, 0.0, 3.0, 6.0])
    out = with_emergency_stop(v, 1.0, LeadBrake(time_s=2.0, decel_mps2=4.0, hold_s=2.0))
    # up to t = 2 s as before; 10 -> 6 -> 2 -> 0 at 4 m/s² (the last step shorter); 2 s standing; the
    # cycle from its next standstill (index 5) on
    np.testing.assert_allclose(out, [0, 5, 10, 6, 2, 0, 0, 0, 0, 0, 3, 6])
    assert np.all(np.diff(out) >= -4.0 - 1e-12)
    from ecoassist.world.scenario import StopAndGo, with_waves

    w = with_waves(np.full(61, 10.0), 1.0, StopAndGo(time_s=10, period_s=20, depth=0.5, waves=2))
    assert w[:10].tolist() == [10.0] * 10 and w[51:].tolist() == [10.0] * 10  # outside the two waves
    assert w[20] == pytest.approx(5.0) and w[40] == pytest.approx(5.0) and w[30] == pytest.approx(10.0)
    with pytest.raises(ConfigError, match="increasing time order"):
        scenario(lead_brakes=[LeadBrake(time_s=5, decel_mps2=3), LeadBrake(time_s=2, decel_mps2=3)])


@dataclass
class FullThrottle:
    """An adversary: always the full-load torque, the baseline's gears."""

    spec: VehicleSpec
    name: str = "full_throttle"

    def __post_init__(self) -> None:
        self.gears = BaselineController(self.spec, 2.0)

    def reset(self, state: WorldState) -> None:
        self.gears.reset(state)

    def act(self, state: WorldState) -> Command:
        gear = self.gears.act(state).gear
        return Command(self.spec.max_traction_nm(state.speed, state.gear), gear)


def _episode(truck_fmu, spec, controller, driver: str, gap: float, brakes=()) -> EpisodeResult:
    cfg = load_experiment("pipelines/configs/paper.yaml")
    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec, cfg.reward, make_filter(cfg.ecbf, spec, cfg.plant.step_s))
        sc = scenario(driver, cycle="artemis_urban", step_s=cfg.plant.step_s, initial_gap_m=gap,
                      lead_brakes=tuple(brakes), end_s=WINDOW_S)
        return run_episode(world, controller, sc)


def _closest_following_time(trace: dict, min_lead_speed: float = 8.0) -> float:
    """When the truck follows the lead closest in time headway (gap / speed), the lead moving fast,
    early enough in the window for both to stop."""
    ok = ((trace["lead_speed"] > min_lead_speed) & (trace["speed"] > 1.0) & (trace["lead_visible"] > 0)
          & (trace["time_s"] < WINDOW_S - 60.0))
    headway = np.where(ok, trace["gap"] / np.maximum(trace["speed"], 1e-3), np.inf)
    return float(trace["time_s"][int(np.argmin(headway))])


@pytest.mark.slow
@pytest.mark.parametrize(("driver", "gap", "adversary"), [
    ("conscientious", 20.0, False), ("distracted", 350.0, False), ("conscientious", 20.0, True)],
    ids=["conscientious", "distracted", "full_throttle"])
def test_the_filter_stops_the_truck_behind_a_lead_braking_at_the_limit(truck_fmu, paper_params, driver, gap,
                                                                       adversary):
    spec = VehicleSpec.from_parameters(paper_params)
    make = (lambda: FullThrottle(spec)) if adversary else (lambda: BaselineController(spec, 2.0))
    free = _episode(truck_fmu, spec, make(), driver, gap)
    t_brake = _closest_following_time(free.trace)
    for decel in (5.0, 8.0):  # the truck's own braking limit, the stated one
        r = _episode(truck_fmu, spec, make(), driver, gap, [LeadBrake(time_s=t_brake, decel_mps2=decel)])
        lead, time = r.trace["lead_speed"], r.trace["time_s"]
        k = int(np.argmin(np.abs(time - t_brake)))
        assert lead[k - 1] > 7.0 and np.min(np.diff(lead[k - 1:k + 20])) == pytest.approx(-decel * 0.1)  # it braked
        assert np.any(lead[k:] == 0.0) and time[-1] > t_brake + 30.0  # to a stop, inside the window
        assert r.metrics["collisions"] == 0, (driver, decel, t_brake)
        assert r.metrics["z_min"] >= Z0 - 0.05, (driver, decel, t_brake, r.metrics["z_min"])


def test_triggered_events_fire_once_where_they_say(truck_fmu, paper_params):
    """A headway-triggered emergency stop fires at the first step the truck follows that close; a cut-in
    moves the lead to its gap without changing its speed; stop-and-go waves slow the lead down."""
    from ecoassist.world.scenario import CutIn, StopAndGo

    spec = VehicleSpec.from_parameters(paper_params)
    cfg = load_experiment("pipelines/configs/paper.yaml")
    brake = LeadBrake(time_s=30.0, decel_mps2=6.0, headway_s=2.5, hold_s=2.0)
    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec, cfg.reward, make_filter(cfg.ecbf, spec, cfg.plant.step_s))
        sc = scenario("conscientious", cycle="artemis_urban", initial_gap_m=20.0, lead_brakes=(brake,),
                      cut_ins=(CutIn(time_s=100.0, gap_m=8.0),), stop_and_go=(StopAndGo(time_s=200, period_s=20,
                                                                                        depth=0.8, waves=2),),
                      end_s=300.0)
        r = run_episode(world, BaselineController(spec, 2.0), sc)
    kinds = [e["event"] for e in r.events]
    assert kinds.count("lead_brake") == 1 and kinds.count("cut_in") == 1
    ev = r.events[kinds.index("lead_brake")]
    tr = r.trace
    k = int(np.argmin(np.abs(tr["time_s"] - ev["time_s"])))
    assert ev["time_s"] >= 30.0 and ev["gap_m"] / ev["speed_mps"] <= 2.5
    before = ((tr["time_s"] >= 30.0) & (tr["time_s"] < ev["time_s"] - 1e-9) & (tr["lead_speed"] > 5.0)
              & (tr["speed"] > 0.1))
    assert not np.any(tr["gap"][before] / tr["speed"][before] <= 2.5)  # it fired at the first such step
    assert np.min(np.diff(tr["lead_speed"][k:k + 20])) == pytest.approx(-0.6, abs=1e-9)
    c = r.events[kinds.index("cut_in")]
    j = int(np.argmin(np.abs(tr["time_s"] - c["time_s"])))
    assert c["time_s"] == pytest.approx(100.0) and c["gap_before_m"] > 8.0
    assert tr["gap"][j] == pytest.approx(8.0, abs=0.5) and abs(tr["lead_speed"][j] - tr["lead_speed"][j - 1]) < 0.5
    assert r.metrics["collisions"] == 0


def test_a_stop_with_no_standstill_left_keeps_the_lead_standing_to_the_end():
    """A lead that stops where its cycle has no later standstill stands for the rest of the episode (it
    used to end the trajectory early: the world then held the lead's last position with its last speed)."""
    v = np.full(50, 10.0)
    out = with_emergency_stop(v, 1.0, LeadBrake(time_s=5.0, decel_mps2=5.0, hold_s=3.0))
    assert len(out) == len(v) and np.all(out[7:] == 0.0)
