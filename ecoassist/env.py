"""`EcoAssistEnv`: the car-following world as a gymnasium env for the agent.

Observation (the paper's state, normalized; 9 floats): v, v_rel, a_des, a, z, n_g, m_v, theta, f.
Without a lead in radar range, v_rel reads 0 and z the radar range.

Action: normalized wheel torque u in [-1, 1] (Box) and a gear change -1/0/+1 (Discrete(3):
index 0 = down, 1 = hold, 2 = up), as a Tuple or a Dict. The torque is T = u * m * A_SCALE * r_w,
so u = -1 is exactly the brake limit at A_SCALE = the brake deceleration limit, for any mass.
Infeasible gear changes (over-speed, lugging, or a shift already under way) are masked; the mask
is in `info["action_mask"]`, and a masked choice is executed as "hold".

The agent may act every `agent_period` plant steps: the action is held, and a safety filter, when
given, projects the torque at every plant step. The reward is the mean of the plant-step rewards.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ecoassist.controllers import Command
from ecoassist.plant.base import Plant
from ecoassist.reward import PowerReserveModel, RewardConfig
from ecoassist.scenario import Randomization, ScenarioConfig
from ecoassist.vehicle import VehicleSpec
from ecoassist.world import CarFollowingWorld, SafetyFilter, WorldState

OBS_NAMES = ("v", "v_rel", "a_des", "a", "z", "n_g", "m_v", "theta", "f")
SPEED_SCALE, ACCEL_SCALE, GRADE_SCALE = 25.0, 3.0, 0.1
OBS_BOUND = 10.0
GEAR_DELTAS = (-1, 0, 1)


def _bounded(x: float) -> float:
    return OBS_BOUND if x > OBS_BOUND else -OBS_BOUND if x < -OBS_BOUND else x


def observation(s: WorldState, spec: VehicleSpec, radar_range: float) -> np.ndarray:
    visible = s.lead_visible
    values = (
        s.speed / SPEED_SCALE,
        (s.lead_speed - s.speed) / SPEED_SCALE if visible else 0.0,
        _bounded(s.a_des / ACCEL_SCALE),
        _bounded(s.accel / ACCEL_SCALE),
        (s.gap if visible else radar_range) / radar_range,
        s.gear / spec.n_gears,
        s.mass / spec.mass_max_kg,
        s.grade / GRADE_SCALE,
        1.0 if visible else 0.0,
    )
    return np.array(values, dtype=np.float32)


def gear_mask(s: WorldState, spec: VehicleSpec) -> np.ndarray:
    """Which of (down, hold, up) the plant would accept now."""
    if s.shift_in_progress:
        return np.array((False, True, False))
    g, v = s.gear, s.speed
    return np.array((spec.gear_allowed(v, g, g - 1), True, spec.gear_allowed(v, g, g + 1)))


def torque_scale(s: WorldState, spec: VehicleSpec) -> float:
    return s.mass * spec.brake_max_deceleration_mps2 * spec.wheel_radius_m


def command_from_action(
    u: float, gear_index: int, s: WorldState, spec: VehicleSpec, mask: np.ndarray | None = None
) -> tuple[Command, bool]:
    """(command, whether the gear choice was masked and replaced by 'hold')."""
    if mask is None:
        mask = gear_mask(s, spec)
    masked = not mask[gear_index]
    delta = 0 if masked else GEAR_DELTAS[gear_index]
    u = min(max(float(u), -1.0), 1.0)
    return Command(u * torque_scale(s, spec), s.gear + delta), masked


class EcoAssistEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(
        self,
        plant: Plant,
        spec: VehicleSpec,
        scenario: ScenarioConfig | None = None,
        randomization: Randomization | None = None,
        reward: RewardConfig | None = None,
        safety_filter: SafetyFilter | None = None,
        agent_period: int = 1,
        action_format: Literal["tuple", "dict"] = "tuple",
        power_reserve: PowerReserveModel | None = None,
    ) -> None:
        super().__init__()
        if agent_period < 1:
            raise ValueError("agent_period must be >= 1")
        self.vehicle = spec
        self.base_scenario = scenario or ScenarioConfig()
        self.randomization = randomization
        self.world = CarFollowingWorld(plant, spec, reward, safety_filter, power_reserve)
        self.agent_period = agent_period
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(len(OBS_NAMES),), dtype=np.float32)
        torque = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        gear = spaces.Discrete(3)
        self.action_format = action_format
        self.action_space = (
            spaces.Tuple((torque, gear)) if action_format == "tuple" else spaces.Dict({"torque": torque, "gear": gear})
        )
        self.scenario: ScenarioConfig = self.base_scenario

    # -- gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "scenario" in options:
            cfg = options["scenario"]
        elif self.randomization is not None:
            cfg = self.randomization.sample(self.np_random, self.base_scenario)
        else:
            cfg = self.base_scenario
        self.scenario = cfg
        s = self.world.reset(cfg)
        return self._obs(s), self._info(s)

    def step(self, action):
        u, gear_index = self._split(action)
        s = self.world.state
        cmd, masked = command_from_action(u, gear_index, s, self.vehicle, self._mask)
        total = 0.0
        terms_sum = [0.0] * 5
        has_filter = self.world.safety_filter is not None
        filt = {"interventions": 0, "infeasible": 0, "max_abs_dT": 0.0, "h": 0.0, "bound": 0.0} if has_filter else {}
        applied = proposed = cmd.torque_nm
        terminated = truncated = False
        fuel_g = 0.0
        k = 0
        for k in range(1, self.agent_period + 1):  # noqa: B007 (k counts the plant steps taken)
            fuel0 = s.fuel_mass
            out = self.world.step(cmd.torque_nm, cmd.gear)
            t = out.terms
            total += t.total
            for i, x in enumerate((t.accel, t.fuel, t.torque, t.gear, t.power_reserve)):
                terms_sum[i] += x
            fuel_g += s.fuel_mass - fuel0
            applied = out.applied_torque
            if out.filter is not None:
                f = out.filter
                filt["interventions"] += int(f.intervened)
                filt["infeasible"] += int(f.infeasible)
                filt["max_abs_dT"] = max(filt["max_abs_dT"], abs(out.proposed_torque - f.torque_nm))
                filt["h"], filt["bound"] = f.h, f.bound
            if out.collision:
                terminated = True
                break
            if out.end_of_cycle:
                truncated = True
                break
        reward = total / k
        info = self._info(s)
        info.update(
            proposed_torque=proposed,
            applied_torque=applied,
            gear_request=cmd.gear,
            gear_masked=masked,
            fuel_g=fuel_g,
            reward_terms=dict(zip(("accel", "fuel", "torque", "gear", "power_reserve"), (x / k for x in terms_sum),
                                  strict=True)),
            filter=filt,
            collision=s.collided,
        )
        return self._obs(s), float(reward), terminated, truncated, info

    # -- helpers ------------------------------------------------------------------------------

    def _split(self, action) -> tuple[float, int]:
        if isinstance(action, dict):
            torque, gear = action["torque"], action["gear"]
        else:
            torque, gear = action
        return float(torque[0] if hasattr(torque, "__len__") else torque), int(gear)

    def _obs(self, s: WorldState) -> np.ndarray:
        return observation(s, self.vehicle, self.scenario.radar_range_m)

    def _info(self, s: WorldState) -> dict[str, Any]:
        self._mask = gear_mask(s, self.vehicle)  # also used to execute the next action
        return {"action_mask": self._mask, "a_des": s.a_des, "gap": s.gap, "speed": s.speed, "gear": s.gear,
                "time_s": s.time_s}

    def close(self) -> None:
        pass
