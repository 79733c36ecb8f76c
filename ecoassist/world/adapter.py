"""`PolicyAdapter`: the one mapping between a policy and the car-following world. The gymnasium env
(training), the validator and the evaluation campaign all drive the policy through it, so what is
evaluated is what was trained.

Observation (normalized): the paper's state v, v_rel, a_des, a, z, n_g, m_v, theta, f, and, so that
it is Markov for the reward and the plant (a deviation from the paper), `shifting` (a shift's 1 s
traction interruption is under way) and `T_prev` (the last applied wheel torque, which the reward's
ΔT term compares against). Without a lead in radar range, v_rel reads 0 and z the radar range.

Two modes (`mode`):
- "plain" (the paper's): u in [-1, 1] is the wheel torque T = u m A r_w (u = -1 is the brake limit,
  A the brake deceleration limit, for any mass) and the gear option is down / hold / up (0, 1, 2);
  infeasible options are masked, and a masked choice is executed as hold.
- "residual" (after Kerbel et al. 2022, "Residual Policy Learning for Powertrain Control"): the
  policy corrects the anti-chatter baseline. T = T_baseline + u * residual_scale * m A r_w, and the
  gear option chooses the baseline's dwell for this step: 0 = short (shift sooner), 1 = its own,
  2 = long (hold longer), short and long being `dwell_factors` times its own; an option that would
  give the same gear as the baseline's own is masked. Bounded dwells, not a free veto or a free
  "shift now": with those, MPO learnt to veto every shift (each one-step veto looks better while
  the policy is expected to shift later) or to chatter, and lost validation reward (README,
  "Training: what we found"); every deterministic policy over bounded dwells is a state-dependent mix of sensible
  baselines. The observation adds the baseline's proposal (its torque, the gear step of each
  option, its dwell timer), so the policy sees what it corrects. With u = 0 and option 1 the
  adapter *is* the baseline: a residual policy starts where the baseline is.

The policy acts every `agent_period` plant steps; in between its decision is held (plain: the
command; residual: the correction and the gear option, applied to the baseline's proposal of each
plant step, so the baseline keeps tracking at the plant rate).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import WorldState
from ecoassist.world.controllers import BaselineController, Command

PAPER_OBS = ("v", "v_rel", "a_des", "a", "z", "n_g", "m_v", "theta", "f")
MARKOV_OBS = ("shifting", "T_prev")
RESIDUAL_OBS = ("u_base", "dn_short", "dn_base", "dn_long", "dwell_timer")
SPEED_SCALE, ACCEL_SCALE, GRADE_SCALE = 25.0, 3.0, 0.1
OBS_BOUND = 10.0
GEAR_DELTAS = (-1, 0, 1)
Mode = Literal["plain", "residual"]


def observation_names(mode: Mode) -> tuple[str, ...]:
    return PAPER_OBS + MARKOV_OBS + (RESIDUAL_OBS if mode == "residual" else ())


def action_space(action_format: Literal["tuple", "dict"] = "tuple") -> spaces.Space:
    """A policy's action in either mode: u in [-1, 1] and a gear option of three."""
    torque, gear = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32), spaces.Discrete(3)
    return spaces.Tuple((torque, gear)) if action_format == "tuple" else spaces.Dict({"torque": torque, "gear": gear})


def _bounded(x: float) -> float:
    return OBS_BOUND if x > OBS_BOUND else -OBS_BOUND if x < -OBS_BOUND else x


def observation(s: WorldState, spec: VehicleSpec, radar_range: float) -> np.ndarray:
    """The Markov observation of the plain mode (module docstring)."""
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
        1.0 if s.shift_in_progress else 0.0,
        _bounded(s.last_applied_torque / spec.brake_limit_nm(s.mass)),
    )
    return np.array(values, dtype=np.float32)


def gear_mask(s: WorldState, spec: VehicleSpec) -> np.ndarray:
    """Which of (down, hold, up) the plant would accept now."""
    if s.shift_in_progress:
        return np.array((False, True, False))
    g, v = s.gear, s.speed
    return np.array((spec.gear_allowed(v, g, g - 1), True, spec.gear_allowed(v, g, g + 1)))


def command_from_action(
    u: float, gear_index: int, s: WorldState, spec: VehicleSpec, mask: np.ndarray | None = None
) -> tuple[Command, bool]:
    """Plain mode: (command, whether the gear choice was masked and replaced by 'hold')."""
    if mask is None:
        mask = gear_mask(s, spec)
    masked = not mask[gear_index]
    delta = 0 if masked else GEAR_DELTAS[gear_index]
    u = min(max(float(u), -1.0), 1.0)
    return Command(u * spec.brake_limit_nm(s.mass), s.gear + delta), masked


def split_action(action: Any) -> tuple[float, int]:
    """(u, gear option) of a Tuple or Dict action."""
    torque, gear = (action["torque"], action["gear"]) if isinstance(action, dict) else action
    return float(torque[0] if hasattr(torque, "__len__") else torque), int(gear)


class PolicyAdapter:
    """Observation, mask and plant commands of a policy in one world (module docstring).

    Per plant step, every user does the same:
        if adapter.due(): adapter.decide(s, policy(adapter.observe(s), adapter.mask(s)))
        command = adapter.command(s)
    """

    def __init__(self, spec: VehicleSpec, radar_range_m: float = 350.0, agent_period: int = 1,
                 mode: Mode = "plain", residual_scale: float = 0.2, baseline_dwell_s: float = 2.0,
                 plant_step_s: float = 0.1, dwell_factors: tuple[float, float] = (0.5, 2.0)) -> None:
        if agent_period < 1:
            raise ValueError("agent_period must be >= 1")
        if mode not in ("plain", "residual"):
            raise ValueError(f"unknown policy mode {mode!r} (plain, residual)")
        self.spec, self.radar_range, self.agent_period, self.mode = spec, radar_range_m, agent_period, mode
        self.residual_scale = residual_scale
        self.baseline = BaselineController(spec, baseline_dwell_s, plant_step_s) if mode == "residual" else None
        own = self.baseline.min_dwell_steps if self.baseline is not None else 0
        self.dwell_steps = (round(dwell_factors[0] * own), own, round(dwell_factors[1] * own))
        self.obs_names = observation_names(mode)
        self._k = 0
        self._u, self._option = 0.0, 1
        self._cmd: Command | None = None
        self._base_step = -1
        self._options: tuple[Command, ...] = ()

    @property
    def observation_space(self) -> spaces.Box:
        return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(len(self.obs_names),), dtype=np.float32)

    def reset(self, s: WorldState) -> None:
        self._k, self._cmd, self._base_step = 0, None, -1
        if self.baseline is not None:
            self.baseline.reset(s)

    def due(self) -> bool:
        """Whether the policy acts at this plant step."""
        return self._k % self.agent_period == 0

    # -- what the policy sees -----------------------------------------------------------------

    def _proposal(self, s: WorldState) -> tuple[Command, ...]:
        """The baseline's command under each gear option's dwell at this plant step (its timer ticks
        once per plant step, however often this is asked)."""
        assert self.baseline is not None
        if self._base_step != s.step:
            self.baseline.tick(s)
            self._options = self.baseline.commands(s, self.dwell_steps)
            self._base_step = s.step
        return self._options

    def observe(self, s: WorldState) -> np.ndarray:
        obs = observation(s, self.spec, self.radar_range)
        if self.baseline is None:
            return obs
        short, own, long = self._proposal(s)
        timer = min(self.baseline.since_shift, self.dwell_steps[2]) / max(self.dwell_steps[2], 1)
        extra = (_bounded(own.torque_nm / self.spec.brake_limit_nm(s.mass)), float(short.gear - s.gear),
                 float(own.gear - s.gear), float(long.gear - s.gear), timer)
        return np.concatenate([obs, np.array(extra, np.float32)])

    def mask(self, s: WorldState) -> np.ndarray:
        if self.baseline is None:
            return gear_mask(s, self.spec)
        short, own, long = self._proposal(s)
        return np.array((short.gear != own.gear, True, long.gear != own.gear))

    # -- what the world gets ------------------------------------------------------------------

    def decide(self, s: WorldState, action: Any) -> bool:
        """Take the policy's action at an agent step; returns whether its gear option was masked
        (and replaced by the default: hold in plain mode, the baseline's gear in residual mode)."""
        u, option = split_action(action)
        mask = self.mask(s)
        masked = not mask[option]
        if self.baseline is None:
            self._cmd, _ = command_from_action(u, option, s, self.spec, mask)
        else:
            self._u, self._option = min(max(u, -1.0), 1.0), 1 if masked else option
        return masked

    def command(self, s: WorldState) -> Command:
        """The command of this plant step (the held decision)."""
        self._k += 1
        if self.baseline is None:
            assert self._cmd is not None, "decide() before command()"
            return self._cmd
        base = self._proposal(s)[self._option]
        brake = self.spec.brake_limit_nm(s.mass)  # also the torque of u = 1
        torque = base.torque_nm + self._u * self.residual_scale * brake
        lo, hi = -brake, self.spec.max_traction_nm(s.speed, base.gear)
        return Command(min(max(torque, lo), hi), base.gear)
