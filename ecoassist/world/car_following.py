"""The car-following world at the plant step: lead vehicle, radar, driver, optional safety filter,
plant and reward. The gymnasium env and the episode runner are thin layers over it.

Order within a step: the controller has seen the state (including the driver's demand a_des);
the filter projects its torque; the plant advances one step; the lead advances; the reward compares
the acceleration achieved over the step with the demand it answered; the driver forms the next
demand from the new radar picture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from ecoassist.errors import ConfigError
from ecoassist.models.parameters import DEFAULT_MASS_KG
from ecoassist.plant.base import Plant
from ecoassist.plant.signals import ENGINE_OUTPUTS, PlantOutputs
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.driver import idm_acceleration
from ecoassist.world.reward import PowerReserveModel, RewardConfig, RewardScales, RewardTerms, reward_terms
from ecoassist.world.scenario import (
    CutIn,
    LeadBrake,
    LeadTrajectory,
    ScenarioConfig,
    braking_from,
    lead_trajectory,
    shifted_from,
)


@dataclass
class FilterOutcome:
    torque_nm: float  # applied (safe) torque
    h: float = math.nan  # barrier value z - z0
    bound: float = math.nan  # ECBF constraint's right-hand side (-K_alpha eta_b)
    intervened: bool = False
    infeasible: bool = False
    slack: float = 0.0


class SafetyFilter(Protocol):
    def project(self, state: WorldState, torque_nm: float, torque_min: float, torque_max: float) -> FilterOutcome:
        """The torque closest to `torque_nm` that keeps the barrier's constraint (or the braking limit)."""
        ...


@dataclass
class WorldState:
    """What the controller may see at the start of a step (SI units)."""

    step: int = 0
    time_s: float = 0.0
    speed: float = 0.0
    accel: float = 0.0
    gear: int = 1
    shift_in_progress: bool = False
    gear_refused: bool = False  # the plant refused the gear request this step (over-speed, lugging); False if unmapped
    mass: float = DEFAULT_MASS_KG
    grade: float = 0.0
    distance: float = 0.0
    lead_visible: bool = True
    gap: float = 0.0  # true gap (scenario); the radar reports it when lead_visible
    lead_speed: float = 0.0
    lead_accel_est: float = 0.0  # radar-based estimate (filtered difference of the lead's speed)
    a_des: float = 0.0
    fuel_rate: float = 0.0
    fuel_mass: float = 0.0
    # optional plant outputs: None when the plant does not provide them (signals.py)
    engine_speed: float | None = 0.0
    engine_torque: float | None = 0.0
    engine_max_torque: float | None = 0.0
    wheel_torque: float | None = 0.0
    last_applied_torque: float = 0.0
    collided: bool = False

    @property
    def v_rel(self) -> float:
        """Radar relative speed v_lead - v (0 without a lead in range)."""
        return self.lead_speed - self.speed if self.lead_visible else 0.0


@dataclass
class StepOutcome:
    terms: RewardTerms
    proposed_torque: float
    applied_torque: float
    gear_request: int
    filter: FilterOutcome | None
    collision: bool
    end_of_cycle: bool
    a_des_answered: float
    p_res: float = 0.0
    p_req: float = 0.0
    extra: dict = field(default_factory=dict)


class CarFollowingWorld:
    """One truck behind one lead vehicle, stepped at the plant's communication step."""

    def __init__(
        self,
        plant: Plant,
        spec: VehicleSpec,
        reward: RewardConfig | None = None,
        safety_filter: SafetyFilter | None = None,
        power_reserve: PowerReserveModel | None = None,
        lead_accel_filter_s: float = 0.5,
        refit_every: int = 5000,
    ) -> None:
        self.plant = plant
        self.spec = spec
        self.reward_cfg = reward or RewardConfig()
        # the power-reserve term needs the engine's operating point: without it the term is off, which
        # is only honest when its weight is 0
        missing = plant.info.missing(ENGINE_OUTPUTS)
        if missing and self.reward_cfg.w_pr != 0.0:
            raise ConfigError(
                f"{plant.info.signal_map or plant.info.name}: the power-reserve reward term (reward.w_pr = "
                f"{self.reward_cfg.w_pr:g}) needs {', '.join(missing)}, which the plant does not provide; map "
                "them, or set reward.w_pr: 0"
            )
        self._power_reserve_on = not missing
        self.safety_filter = safety_filter
        self.power_reserve = power_reserve or PowerReserveModel(quantile=self.reward_cfg.quantile)
        self.reward_scales = RewardScales.for_vehicle(self.reward_cfg, spec)
        self._lead_tau = lead_accel_filter_s
        self._refit_every = refit_every
        self._since_refit = 0
        self.state = WorldState()
        self.cfg: ScenarioConfig | None = None
        self.lead: LeadTrajectory | None = None
        self._lead_base: LeadTrajectory | None = None
        self._lead_key: tuple | None = None
        self._pending: list[LeadBrake | CutIn] = []
        self.events: list[dict] = []  # the triggered events of the episode: what happened when

    # -- life cycle ---------------------------------------------------------------------------

    def reset(self, cfg: ScenarioConfig) -> WorldState:
        if abs(cfg.step_s - self.plant.info.step_size_s) > 1e-12:
            raise ConfigError(
                f"scenario step {cfg.step_s} s differs from the plant step {self.plant.info.step_size_s} s"
            )
        self.cfg = cfg
        key = (cfg.cycle, cfg.step_s, cfg.initial_gap_m, cfg.lead_noise_mps, cfg.lead_noise_time_s, cfg.seed,
               cfg.timed_brakes, cfg.stop_and_go, cfg.start_s, cfg.end_s)
        if self._lead_base is None or self._lead_key != key:
            self._lead_base, self._lead_key = lead_trajectory(cfg), key
        self.lead = self._lead_base  # triggered events replace it, never change it
        self._pending = sorted([b for b in cfg.lead_brakes if b.headway_s is not None] + list(cfg.cut_ins),
                               key=lambda e: e.time_s)
        self.events = []
        grade = cfg.grade_at(0.0)
        o = self.plant.reset(vehicle_mass=cfg.mass_kg, road_grade=grade)
        s = WorldState(mass=cfg.mass_kg, grade=grade)
        self._read_plant(s, o)
        self._update_lead(s, 0, initial=True)
        s.a_des = idm_acceleration(cfg.driver, s.speed, s.v_rel, s.gap, s.lead_visible)
        self.state = s
        return s

    def learnt_state(self) -> dict:
        """What the world carries from one episode to the next: the power-reserve fit and its refit timer."""
        return {"power_reserve": self.power_reserve.state_dict(), "since_refit": self._since_refit}

    def load_learnt_state(self, state: dict) -> None:
        self.power_reserve.load_state_dict(state["power_reserve"])
        self._since_refit = int(state["since_refit"])

    @property
    def n_steps(self) -> int:
        assert self.lead is not None
        return self.lead.n_steps

    # -- stepping -----------------------------------------------------------------------------

    def step(self, torque_request: float, gear_request: int) -> StepOutcome:
        s, cfg, spec = self.state, self.cfg, self.spec
        assert cfg is not None, "call reset() first"
        proposed = applied = torque_request
        outcome = None
        if self.safety_filter is not None:
            t_min = -spec.brake_limit_nm(s.mass)
            t_max = spec.max_traction_nm(s.speed, s.gear)
            outcome = self.safety_filter.project(s, proposed, t_min, t_max)
            applied = outcome.torque_nm
        a_des = s.a_des
        gear_before = s.gear
        torque_before = s.last_applied_torque
        o = self.plant.step(applied, gear_request, s.grade)
        self._read_plant(s, o)
        s.step += 1
        s.time_s = s.step * cfg.step_s
        s.grade = cfg.grade_at(s.distance)
        if self._pending:
            self._fire_events(s, s.step)
        collision = self._update_lead(s, s.step)
        s.last_applied_torque = applied
        # power reserve at the new operating point
        if self._power_reserve_on:
            p_res = max(s.engine_max_torque - s.engine_torque, 0.0) * s.engine_speed
            p_req = s.mass * s.speed * max(self.power_reserve.a_req(s.speed), 0.0)
        else:  # reward.w_pr is 0 (checked above): the term contributes nothing
            p_res = p_req = 0.0
        terms = reward_terms(
            self.reward_scales, accel=s.accel, accel_demand=a_des, fuel_rate=s.fuel_rate,
            torque_change=applied - torque_before, gear_change=s.gear - gear_before, p_res=p_res, p_req=p_req,
        )
        s.a_des = idm_acceleration(cfg.driver, s.speed, s.v_rel, s.gap, s.lead_visible)
        self.power_reserve.observe(s.speed, s.a_des)
        self._since_refit += 1
        if self._since_refit >= self._refit_every:
            self.power_reserve.refit()
            self._since_refit = 0
        return StepOutcome(
            terms=terms, proposed_torque=proposed, applied_torque=applied, gear_request=gear_request,
            filter=outcome, collision=collision, end_of_cycle=s.step >= self.n_steps, a_des_answered=a_des,
            p_res=p_res, p_req=p_req,
        )

    # -- helpers ------------------------------------------------------------------------------

    @staticmethod
    def _read_plant(s: WorldState, o: PlantOutputs) -> None:
        s.speed, s.accel, s.distance = o.vehicle_speed, o.vehicle_acceleration, o.distance
        s.engine_speed, s.engine_torque, s.engine_max_torque = o.engine_speed, o.engine_torque, o.engine_max_torque
        s.fuel_rate, s.fuel_mass, s.wheel_torque = o.fuel_rate, o.fuel_mass, o.wheel_torque
        s.gear, s.shift_in_progress, s.gear_refused = o.gear, o.shift_in_progress, o.gear_refused

    def _fire_events(self, s: WorldState, k: int) -> None:
        """Triggered lead events due at step k (the truck's state is the step's new one)."""
        lead = self.lead
        assert lead is not None
        k = min(k, lead.n_steps)
        gap = float(lead.position_m[k]) - s.distance
        for ev in list(self._pending):
            if s.time_s < ev.time_s - 1e-9:
                break
            if isinstance(ev, CutIn):
                self._pending.remove(ev)
                if gap > ev.gap_m:
                    lead = shifted_from(lead, k, ev.gap_m - gap)
                    self.events.append({"event": "cut_in", "time_s": s.time_s, "gap_before_m": gap,
                                        "gap_m": ev.gap_m})
                    gap = ev.gap_m
            elif (lead.speed_mps[k] > ev.min_lead_speed_mps and s.speed > 0.1 and gap / s.speed <= ev.headway_s):
                self._pending.remove(ev)
                lead = braking_from(lead, k, ev)
                self.events.append({"event": "lead_brake", "time_s": s.time_s, "decel_mps2": ev.decel_mps2,
                                    "speed_mps": s.speed, "lead_speed_mps": float(lead.speed_mps[k]), "gap_m": gap})
        self.lead = lead

    def _update_lead(self, s: WorldState, k: int, initial: bool = False) -> bool:
        lead = self.lead
        assert lead is not None and self.cfg is not None
        k = min(k, lead.n_steps)
        v_prev = s.lead_speed
        s.gap = float(lead.position_m[k]) - s.distance
        s.lead_speed = float(lead.speed_mps[k])
        s.lead_visible = s.gap <= self.cfg.radar_range_m
        if initial or not s.lead_visible:
            s.lead_accel_est = 0.0
        else:  # first-order low-pass of the radar's speed difference
            alpha = self.cfg.step_s / (self._lead_tau + self.cfg.step_s)
            s.lead_accel_est += alpha * ((s.lead_speed - v_prev) / self.cfg.step_s - s.lead_accel_est)
        if s.gap <= 0.0:
            s.collided = True
        return s.collided
