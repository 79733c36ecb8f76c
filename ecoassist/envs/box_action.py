"""`BoxAction`: the env's hybrid action (torque and a gear option of three) as one Box, for libraries
without Tuple or Dict action spaces."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ecoassist.world.adapter import action_space

# a[1] below the first cut is "down", above the second "up", between them "hold": equal thirds of [-1, 1]
GEAR_CUTS = np.array((-1.0 / 3.0, 1.0 / 3.0), dtype=np.float32)


class BoxAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Box([-1, 1]²): a[0] is the env's torque command u, a[1] a continuous gear command cut into down /
    hold / up at GEAR_CUTS. The env's gear mask still applies (a masked option runs as its default)."""

    def __init__(self, env: gym.Env) -> None:
        if env.action_space not in (action_space("tuple"), action_space("dict")):
            raise TypeError(f"BoxAction wraps the hybrid action (torque, gear option of 3), not {env.action_space}")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self._as_dict = isinstance(env.action_space, spaces.Dict)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def action(self, action: np.ndarray) -> tuple[np.ndarray, int] | dict:
        torque, gear = hybrid_action(action)
        return {"torque": torque, "gear": gear} if self._as_dict else (torque, gear)


def hybrid_action(action: np.ndarray) -> tuple[np.ndarray, int]:
    """(torque [u], gear option) of a Box action [u, gear command]."""
    a = np.asarray(action, dtype=np.float32)
    return a[:1], int(np.digitize(a[1], GEAR_CUTS))


class BoxPolicy:
    """A policy of the Box action (e.g. an SB3 actor: `act(obs, deterministic, action_mask)` gives
    [u, gear command]) as one of the hybrid action, so that the `PolicyController` drives it through
    the experiment's adapter exactly as `BoxAction` fed the env in training."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.observation_space = getattr(policy, "observation_space", None)

    def act(self, obs: np.ndarray, deterministic: bool = True,
            action_mask: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        return hybrid_action(self.policy.act(obs, deterministic=deterministic, action_mask=action_mask))
