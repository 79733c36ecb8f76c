"""A small hybrid-action env for the MPO tests and benchmark.

ShiftEnv: each step the agent sees a demand d in [-1, 1], its gear g in 0..4, a target gear g* and a
shift-lock flag. Action: (torque u in Box(-1, 1, (1,)), shift in Discrete(3): 0 down, 1 hold, 2 up).
Reward: -(u - d)^2 - 0.5 |g' - g*| / 4 - 0.05 [shifted]. Down is infeasible in gear 0, up in gear 4,
and both while the shift lock is on (20 % of the steps): `info["action_mask"]` says so, and a masked
choice is executed as hold (as the truck env does). The target gear moves now and then, and the
episode ends after 50 steps (truncated) or, with 2 % per step, terminates early. The random draws
per step do not depend on the action, so two policies see the same episode under the same seed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

N_GEARS = 5


class ShiftEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 50, lock_prob: float = 0.2, end_prob: float = 0.02,
                 dict_actions: bool = False) -> None:
        self.horizon, self.lock_prob, self.end_prob = horizon, lock_prob, end_prob
        self.dict_actions = dict_actions
        self.observation_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        torque, shift = spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3)
        self.action_space = spaces.Dict({"torque": torque, "gear": shift}) if dict_actions else spaces.Tuple(
            (torque, shift))

    def _obs(self) -> np.ndarray:
        scale = 2.0 / (N_GEARS - 1)
        return np.array([self.demand, self.gear * scale - 1.0, self.target * scale - 1.0, float(self.lock)],
                        dtype=np.float32)

    def action_mask(self) -> np.ndarray:
        return np.array([self.gear > 0 and not self.lock, True, self.gear < N_GEARS - 1 and not self.lock])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.gear, self.target = int(rng.integers(N_GEARS)), int(rng.integers(N_GEARS))
        self.demand, self.lock, self.t = float(rng.uniform(-1, 1)), bool(rng.random() < self.lock_prob), 0
        return self._obs(), {"action_mask": self.action_mask()}

    def step(self, action: Any):
        if self.dict_actions:
            u, shift = float(np.asarray(action["torque"])[0]), int(action["gear"])
        else:
            u, shift = float(np.asarray(action[0])[0]), int(action[1])
        u = min(max(u, -1.0), 1.0)
        if not self.action_mask()[shift]:
            shift = 1
        self.gear += shift - 1
        reward = -((u - self.demand) ** 2) - 0.5 * abs(self.gear - self.target) / (N_GEARS - 1) - 0.05 * (shift != 1)
        rng = self.np_random
        draws = rng.random(4)
        self.demand = float(2.0 * draws[0] - 1.0)
        if draws[1] < 0.1:
            self.target = int(draws[2] * N_GEARS)
        self.lock = bool(draws[3] < self.lock_prob)
        self.t += 1
        terminated = bool(rng.random() < self.end_prob)
        truncated = self.t >= self.horizon and not terminated
        return self._obs(), float(reward), terminated, truncated, {"action_mask": self.action_mask()}


def oracle_action(obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The best action: u = demand; shift towards the target gear when allowed."""
    gear, target = obs[1], obs[2]
    shift = 1 if abs(gear - target) < 1e-3 else (2 if target > gear else 0)
    return np.array([obs[0]], np.float32), shift if mask[shift] else 1


def rollout_returns(env: ShiftEnv, policy, episodes: int, seed: int) -> list[float]:
    """policy(obs, mask) -> Tuple action; the return of each of `episodes` seeded episodes."""
    out = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(policy(obs, info["action_mask"]))
            total += r
            done = term or trunc
        out.append(total)
    return out
