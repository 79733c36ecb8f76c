"""BoxAction: one Box [u, gear command] onto the hybrid action, the gear command cut into thirds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from ecoassist import TRUCK_FOLLOWING_ID
from ecoassist.envs.box_action import BoxAction
from ecoassist.world.adapter import action_space


class _Echo(gym.Env):
    """Returns the action it was given in info."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def __init__(self, action_format: str = "tuple") -> None:
        self.action_space = action_space(action_format)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {"action": action}


@pytest.mark.parametrize(("command", "option"), [(-1.0, 0), (-0.34, 0), (-0.33, 1), (0.0, 1), (0.33, 1),
                                                 (0.34, 2), (1.0, 2)])
@pytest.mark.parametrize("action_format", ["tuple", "dict"])
def test_gear_command_in_thirds(command, option, action_format):
    env = BoxAction(_Echo(action_format))
    assert env.action_space == spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    env.reset(seed=0)
    action = env.step(np.array([0.25, command], dtype=np.float32))[4]["action"]
    torque, gear = (action["torque"], action["gear"]) if action_format == "dict" else action
    assert gear == option and torque.shape == (1,) and torque[0] == np.float32(0.25)
    assert env.env.action_space.contains(action if action_format == "dict" else (torque, gear))


def test_refuses_another_action_space():
    class _Discrete(_Echo):
        def __init__(self) -> None:
            self.action_space = spaces.Discrete(3)

    with pytest.raises(TypeError, match="hybrid action"):
        BoxAction(_Discrete())


def test_box_drives_the_truck_as_the_hybrid_action_does(truck_fmu):
    box, hybrid = (gym.make(TRUCK_FOLLOWING_ID, action=a, safety_filter=False) for a in ("box", "hybrid"))
    try:
        rng = np.random.default_rng(0)
        box.reset(seed=1), hybrid.reset(seed=1)
        gears = set()
        for _ in range(100):
            u, command = rng.uniform((0.0, -1.0), 1.0).astype(np.float32)  # forward, so that it shifts
            got = box.step(np.array([u, command], dtype=np.float32))[0]
            expected = hybrid.step((np.array([u], dtype=np.float32), 0 if command < -1 / 3 else 1 if command < 1 / 3
                                    else 2))[0]
            assert np.array_equal(got, expected)
            gears.add(box.unwrapped.world.state.gear)
        assert len(gears) > 2
    finally:
        box.close()
        hybrid.close()
