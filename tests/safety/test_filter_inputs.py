"""The filter refuses non-finite inputs, naming the input, its value and the time, instead of letting
NaN torque through to the plant."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ecoassist.safety.filter import NonFiniteInputError
from ecoassist.world.car_following import WorldState


def _state(**kw) -> WorldState:
    return WorldState(step=123, time_s=12.3, speed=10.0, gap=30.0, lead_speed=10.0, lead_visible=True, **kw)


@pytest.mark.parametrize("torque", [math.nan, math.inf])
def test_a_nan_proposed_torque_is_refused(ecbf_c, torque):
    with pytest.raises(NonFiniteInputError, match=rf"ECBF filter: non-finite input proposed torque = {torque} at "
                                                  r"t=12\.300 s \(step 123\), from the controller's proposal"):
        ecbf_c.project(_state(), torque, -30000.0, 20000.0)


def test_a_nan_proposed_torque_without_a_lead_is_refused_too(ecbf_c):
    s = _state()
    s.lead_visible = False
    with pytest.raises(NonFiniteInputError, match=r"proposed torque = nan"):
        ecbf_c.project(s, math.nan, -30000.0, 20000.0)


def test_a_nan_state_is_refused(ecbf_c):
    with pytest.raises(NonFiniteInputError, match=r"non-finite input gap = nan at t=12\.300 s .* world state"):
        ecbf_c.project(replace(_state(), gap=math.nan), 0.0, -30000.0, 20000.0)
    assert math.isfinite(ecbf_c.project(_state(), 1000.0, -30000.0, 20000.0).torque_nm)


def test_a_policy_proposing_nan_stops_the_episode_at_its_first_step(truck_fmu, spec, ecbf_c):
    """Through the world: the first NaN proposal is refused, with its time (not 54.7 s later by the FMU)."""
    from ecoassist.plant import FmuPlant
    from ecoassist.world.car_following import CarFollowingWorld
    from ecoassist.world.scenario import scenario

    with FmuPlant(truck_fmu) as plant:
        world = CarFollowingWorld(plant, spec, safety_filter=ecbf_c)
        world.reset(scenario("conscientious", mass_kg=7500.0))
        for _ in range(20):
            world.step(1000.0, 1)
        with pytest.raises(NonFiniteInputError, match=r"proposed torque = nan at t=2\.000 s"):
            world.step(math.nan, 1)
