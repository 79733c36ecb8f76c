"""Controllers: the one interface shared by the baseline and the agents, and the model-based
baseline of the paper's section 4 ("IDM only")."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import WorldState


@dataclass(frozen=True)
class Command:
    torque_nm: float  # requested wheel torque (before any safety filter)
    gear: int  # requested absolute gear


class Controller(Protocol):
    name: str

    def reset(self, state: WorldState) -> None: ...

    def act(self, state: WorldState) -> Command: ...


def anti_chatter_dwell_s(spec: VehicleSpec) -> float:
    """The anti-chatter rule's minimum dwell after a shift, max(2 s, 2 x shift time): a gear is held at
    least twice as long as its shift interrupted traction."""
    return max(2.0, 2.0 * spec.shift_time_s)


class BaselineController:
    """Inverse-model torque that delivers the driver's a_des, and each step the feasible gear with
    the lowest fuel rate from the engine map (the scheme of Yoon et al. 2020), with full knowledge
    of the vehicle and map.

    A gear is feasible when the FMU would accept it (no over-speed, no lugging upshift) and its
    full load can deliver the torque (none in a gear above launch_gear_max whose clutch would slip:
    the clutch is open there); ties keep the current gear. When no gear can deliver the
    torque, the one with the most traction is taken. `min_dwell_s` > 0 holds each gear at least that
    long after a shift (the anti-chatter variant); 0 is the literal per-step scheme.
    """

    def __init__(self, spec: VehicleSpec, min_dwell_s: float = 0.0, step_s: float = 0.1) -> None:
        self.spec = spec
        self._ratios = tuple(spec.total_ratio(g) for g in range(1, spec.n_gears + 1))
        self.min_dwell_steps = int(math.ceil(min_dwell_s / step_s - 1e-9))
        self.name = "baseline" if min_dwell_s == 0 else f"baseline_dwell{min_dwell_s:g}s"
        self._since_shift = 10**9
        self._last_gear = 1

    def reset(self, state: WorldState) -> None:
        self._since_shift = 10**9
        self._last_gear = state.gear

    def best_gear(self, v: float, current: int, torque: float) -> int:
        spec = self.spec
        idle, gov, eta = spec.idle_speed_radps, spec.governor_speed_radps, spec.efficiency
        launch_max = spec.launch_gear_max
        full_load, motoring, fuel_map = spec.full_load, spec.motoring, spec.fuel_map
        best, best_fuel, best_traction, most = current, math.inf, -math.inf, current
        for g, ratio in enumerate(self._ratios, start=1):
            omega_sync = v / spec.wheel_radius_m * ratio
            if g != current and (omega_sync > gov or (g > current and omega_sync < idle)):
                continue  # the FMU would refuse it (over-speed, or an upshift that lugs)
            locked = omega_sync >= idle
            omega = omega_sync if locked else idle
            drives = locked or g <= launch_max  # else the clutch is open: no engine torque
            traction = full_load(omega) * ratio * eta if drives else 0.0
            if traction > best_traction:
                best_traction, most = traction, g
            if torque > traction:
                continue
            t_e = torque / (ratio * eta) if torque >= 0 else torque * eta / ratio
            t_low = motoring(omega) if locked else 0.0
            if t_e <= t_low or not drives:
                t_e = t_low
            fuel = 0.0 if locked and t_e <= t_low else max(fuel_map(omega, t_e), 0.0)
            if fuel < best_fuel - 1e-12 or (abs(fuel - best_fuel) <= 1e-12 and g == current):
                best, best_fuel = g, fuel
        return best if best_fuel < math.inf else most

    def tick(self, s: WorldState) -> None:
        """Advance the dwell timer by one call (one plant step, or one agent step if acting per agent step)."""
        if s.gear != self._last_gear:
            self._since_shift = 0
            self._last_gear = s.gear
        else:
            self._since_shift += 1

    @property
    def since_shift(self) -> int:
        """Calls since the last gear change (the dwell timer)."""
        return self._since_shift

    def commands(self, s: WorldState, dwells_steps: Sequence[int]) -> tuple[Command, ...]:
        """The command at the timer's current count for each dwell (in calls) of `dwells_steps`; the
        fuel-optimal gear, the same for all of them, is searched at most once."""
        spec = self.spec
        torque = spec.wheel_torque_for(s.a_des, s.speed, s.mass, s.grade)
        lo = -spec.brake_limit_nm(s.mass)
        best: int | None = None
        out = []
        for dwell in dwells_steps:
            if s.shift_in_progress or self._since_shift < dwell:
                gear = s.gear
            else:
                best = self.best_gear(s.speed, s.gear, torque) if best is None else best
                gear = best
            out.append(Command(min(max(torque, lo), spec.max_traction_nm(s.speed, gear)), gear))
        return tuple(out)

    def command(self, s: WorldState) -> Command:
        """The command at the timer's current count, with its own dwell."""
        return self.commands(s, (self.min_dwell_steps,))[0]

    def act(self, s: WorldState) -> Command:
        self.tick(s)
        return self.command(s)


class Policy(Protocol):
    def act(self, obs, deterministic: bool = False, action_mask=None): ...


class PolicyController:
    """A trained policy (e.g. an MPOAgent) as a controller, through the same `PolicyAdapter` as the
    training env (ecoassist/world/adapter.py): deterministic actions every `adapter.agent_period` plant
    steps, the decision held in between."""

    def __init__(self, policy: Policy, adapter, name: str = "rl") -> None:
        n_obs = len(adapter.obs_names)
        space = getattr(policy, "observation_space", None)
        if space is not None and tuple(space.shape) != (n_obs,):
            raise ValueError(f"the policy observes {tuple(space.shape)} but the {adapter.mode} adapter gives "
                             f"{n_obs} values ({', '.join(adapter.obs_names)}): a policy of another mode or version")
        self.policy, self.adapter, self.name = policy, adapter, name

    def reset(self, state: WorldState) -> None:
        self.adapter.reset(state)

    def act(self, s: WorldState) -> Command:
        a = self.adapter
        if a.due():
            a.decide(s, self.policy.act(a.observe(s), deterministic=True, action_mask=a.mask(s)))
        return a.command(s)
