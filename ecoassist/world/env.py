"""`EcoAssistEnv`: the car-following world as a gymnasium env for the agent.

Observation and action are the `PolicyAdapter`'s (ecoassist/world/adapter.py), in the plain mode (the
paper's: normalized wheel torque u in [-1, 1] and a gear change down/hold/up, Discrete(3)) or the
residual mode (a bounded torque correction of the anti-chatter baseline and a choice of its
dwell), as a Tuple or a Dict. Infeasible gear options are masked; the mask is in `info["action_mask"]`, and a masked
choice is executed as the default option.

The agent acts every `agent_period` plant steps: its decision is held, and a safety filter, when
given, projects the torque at every plant step. The reward is the mean of the plant-step rewards.

The caller owns the plant unless `owns_plant` (the registered env, ecoassist/envs, opens its own):
then `close()` closes it, which frees the FMU instance and its extraction directory.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np

from ecoassist.plant.base import Plant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import Mode, PolicyAdapter, action_space
from ecoassist.world.car_following import CarFollowingWorld, SafetyFilter, WorldState
from ecoassist.world.reward import PowerReserveModel, RewardConfig, RewardTerms, mean_terms
from ecoassist.world.scenario import Randomization, ScenarioConfig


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
        mode: Mode = "plain",
        residual_scale: float = 0.2,
        baseline_dwell_s: float = 2.0,
        dwell_factors: tuple[float, float] = (0.5, 2.0),
        owns_plant: bool = False,
    ) -> None:
        super().__init__()
        self.vehicle = spec
        self.base_scenario = scenario or ScenarioConfig()
        self.randomization = randomization
        self.world = CarFollowingWorld(plant, spec, reward, safety_filter, power_reserve)
        self.agent_period = agent_period
        self.adapter = PolicyAdapter(spec, self.base_scenario.radar_range_m, agent_period, mode, residual_scale,
                                     baseline_dwell_s, plant.info.step_size_s, dwell_factors)
        self.obs_names = self.adapter.obs_names
        self.observation_space = self.adapter.observation_space
        self.action_format = action_format
        self.action_space = action_space(action_format)
        self.scenario: ScenarioConfig = self.base_scenario
        self.owns_plant = owns_plant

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
        self.adapter.radar_range = cfg.radar_range_m
        self.adapter.reset(s)
        return self._obs(s), self._info(s)

    def step(self, action):
        s = self.world.state
        masked = self.adapter.decide(s, action)
        terms: list[RewardTerms] = []
        has_filter = self.world.safety_filter is not None
        filt = {"interventions": 0, "infeasible": 0, "max_abs_dT": 0.0, "h": 0.0, "bound": 0.0} if has_filter else {}
        terminated = truncated = False
        fuel_g = 0.0
        k = 0
        for k in range(1, self.agent_period + 1):  # noqa: B007 (k counts the plant steps taken)
            fuel0 = s.fuel_mass
            cmd = self.adapter.command(s)
            out = self.world.step(cmd.torque_nm, cmd.gear)
            if k == 1:
                proposed = cmd.torque_nm
            terms.append(out.terms)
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
        reward = sum(t.total for t in terms) / k
        info = self._info(s)
        info.update(
            proposed_torque=proposed,
            applied_torque=applied,
            gear_request=cmd.gear,
            gear_masked=masked,
            fuel_g=fuel_g,
            reward_terms=mean_terms(terms),
            filter=filt,
            collision=s.collided,
        )
        return self._obs(s), float(reward), terminated, truncated, info

    # -- helpers ------------------------------------------------------------------------------

    def _obs(self, s: WorldState) -> np.ndarray:
        return self.adapter.observe(s)

    def _info(self, s: WorldState) -> dict[str, Any]:
        return {"action_mask": self.adapter.mask(s), "a_des": s.a_des, "gap": s.gap, "speed": s.speed, "gear": s.gear,
                "time_s": s.time_s}

    def close(self) -> None:
        if self.owns_plant:
            self.world.plant.close()
