"""The car-following scenario: a lead vehicle that drives a drive cycle, the road, the truck's
mass, and the seeded randomization used in training.

The lead's trajectory is precomputed on the plant step: speed from the cycle (plus smooth bounded
noise, never negative, vanishing at standstill), position by trapezoidal integration from the
initial gap. The radar sees the lead within `radar_range_m`; beyond it, no lead measurement
reaches the driver, the agent or the filter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ecoassist.errors import ConfigError
from ecoassist.models.config_file import load_model, validate
from ecoassist.models.parameters import DEFAULT_MASS_KG
from ecoassist.world.cycles import load_cycle
from ecoassist.world.driver import DriverName, DriverParams, driver_preset

# The ranges a scenario accepts, shared by every config that names scenario values (training
# randomization, validation, campaigns), so that a value out of range is refused where it is written.
MassKg = Annotated[float, Field(ge=1000, le=60000)]
GradeRad = Annotated[float, Field(ge=-0.15, le=0.15)]
GapM = Annotated[float, Field(gt=0, le=2000)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class LeadBrake(_Strict):
    """An emergency stop of the lead: it brakes at `decel_mps2` to a standstill, stands for `hold_s`,
    then drives the cycle on from the cycle's next stop (so the speed stays continuous). It starts at
    `time_s`, or — with `headway_s` — at the first step from `time_s` on where the truck follows
    closer than that time headway (gap / own speed) while the lead is faster than `min_lead_speed_mps`:
    the emergency stop where the truck follows closest."""

    time_s: float = Field(0.0, ge=0, description="when the lead starts braking (or may start, with headway_s) [s]")
    decel_mps2: float = Field(gt=0, le=15, description="the lead's deceleration [m/s²]")
    hold_s: float = Field(10.0, ge=0, le=600, description="how long it stands after stopping [s]")
    headway_s: float | None = Field(None, gt=0, le=10, description="trigger: the truck's time headway at or below this")
    min_lead_speed_mps: float = Field(5.0, ge=0, description="trigger: only while the lead is faster than this")


class CutIn(_Strict):
    """At `time_s` a vehicle cuts in at `gap_m` ahead of the truck (if the lead is farther) and becomes
    the lead, driving as the old lead did from there on (its position jumps, its speed does not)."""

    time_s: float = Field(ge=0)
    gap_m: float = Field(gt=0, le=500)


class StopAndGo(_Strict):
    """From `time_s` the lead's speed is modulated in `waves` slow-downs of `period_s` each, to
    (1 − depth) of the cycle's speed at the bottom of each: v · (1 − depth · sin²(π (t − t0) / period))."""

    time_s: float = Field(ge=0)
    period_s: float = Field(gt=0, le=600)
    depth: float = Field(gt=0, le=1)
    waves: int = Field(1, ge=1, le=100)


class ScenarioConfig(_Strict):
    cycle: str = Field("artemis_urban", description="lead vehicle's drive cycle (name or CSV path)")
    step_s: float = Field(0.1, gt=0, le=1.0, description="plant step")
    initial_gap_m: GapM = Field(20.0, description="gap to the lead at t = 0")
    radar_range_m: float = Field(350.0, gt=0, le=1000)
    mass_kg: MassKg = DEFAULT_MASS_KG
    grade_rad: GradeRad = Field(0.0, description="constant road grade")
    grade_profile: list[tuple[float, float]] | None = Field(
        None, description="(distance m, grade rad) points, linearly interpolated; overrides grade_rad"
    )
    lead_noise_mps: float = Field(0.0, ge=0, le=5, description="bound of the lead-speed noise")
    lead_noise_time_s: float = Field(10.0, gt=0, le=120, description="shortest period of the noise")
    lead_brakes: tuple[LeadBrake, ...] = Field((), description="emergency stops of the lead, in time order")
    cut_ins: tuple[CutIn, ...] = Field((), description="vehicles cutting in ahead of the truck")
    stop_and_go: tuple[StopAndGo, ...] = Field((), description="stop-and-go waves of the lead")
    start_s: float = Field(0.0, ge=0, description="the episode starts at this time of the cycle [s]")
    end_s: float | None = Field(None, gt=0, description="end the episode here, in episode time [s]")
    driver: DriverParams = Field(default_factory=lambda: driver_preset("conscientious"))
    driver_name: str = "conscientious"
    seed: int = 0

    @model_validator(mode="after")
    def _profile_sorted(self) -> ScenarioConfig:
        if self.grade_profile is not None:
            d = [p[0] for p in self.grade_profile]
            if len(d) < 2 or any(b <= a for a, b in zip(d, d[1:], strict=False)):
                raise ValueError("grade_profile needs >= 2 points with strictly increasing distance")
            if any(abs(g) > 0.15 for _, g in self.grade_profile):
                raise ValueError("grade_profile grades must lie in [-0.15, 0.15] rad")
        return self

    @model_validator(mode="after")
    def _events_in_order(self) -> ScenarioConfig:
        for name in ("lead_brakes", "cut_ins", "stop_and_go"):
            t = [e.time_s for e in getattr(self, name)]
            if any(b <= a for a, b in zip(t, t[1:], strict=False)):
                raise ValueError(f"{name} must be in strictly increasing time order")
        return self

    @property
    def timed_brakes(self) -> tuple[LeadBrake, ...]:
        """The emergency stops at a fixed time (the others wait for their trigger in the world)."""
        return tuple(b for b in self.lead_brakes if b.headway_s is None)

    def grade_at(self, distance_m: float) -> float:
        if self.grade_profile is None:
            return self.grade_rad
        d = self.grade_profile
        if distance_m <= d[0][0]:
            return d[0][1]
        for (d0, g0), (d1, g1) in zip(d, d[1:], strict=False):
            if distance_m <= d1:
                return g0 + (g1 - g0) * (distance_m - d0) / (d1 - d0)
        return d[-1][1]


def scenario(driver: str = "conscientious", **kwargs) -> ScenarioConfig:
    """A scenario with a driver preset (conscientious, distracted) and overrides."""
    return validate(ScenarioConfig, {"driver": driver_preset(driver), "driver_name": driver, **kwargs}, "scenario",
                    ConfigError)


def load_scenario(path) -> ScenarioConfig:
    return load_model(ScenarioConfig, path, "scenario", ConfigError)


_Noise = Annotated[float, Field(ge=0, le=5)]  # ScenarioConfig.lead_noise_mps
_DriverTime = Annotated[float, Field(gt=0, le=5)]  # DriverParams.tau_s
_DriverAccel = Annotated[float, Field(gt=0, le=5)]  # DriverParams.a_max_mps2


class Randomization(_Strict):
    """Training randomization (paper section 4), sampled per episode from a seeded generator."""

    mass_kg: tuple[MassKg, MassKg] = (5000.0, 10000.0)
    initial_gap_m: tuple[GapM, GapM] = (10.0, 350.0)
    grade_rad: tuple[GradeRad, GradeRad] = (-0.03, 0.03)
    grade_profile_probability: float = Field(0.5, ge=0, le=1)
    lead_noise_mps: tuple[_Noise, _Noise] = (0.0, 1.5)
    drivers: tuple[DriverName, ...] = Field(("conscientious", "distracted"), min_length=1)
    tau_s: tuple[_DriverTime, _DriverTime] = (1.0, 2.5)
    a_max_mps2: tuple[_DriverAccel, _DriverAccel] = (0.8, 1.5)

    @model_validator(mode="after")
    def _ranges(self) -> Randomization:
        for name in ("mass_kg", "initial_gap_m", "grade_rad", "lead_noise_mps", "tau_s", "a_max_mps2"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} above upper bound {hi}")
        return self

    def sample(self, rng: np.random.Generator, base: ScenarioConfig) -> ScenarioConfig:
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        name = str(rng.choice(list(self.drivers)))
        drv = driver_preset(name, tau_s=u(self.tau_s), a_max_mps2=u(self.a_max_mps2))
        profile = None
        grade = u(self.grade_rad)
        if rng.uniform() < self.grade_profile_probability:
            n = 6
            dist = np.linspace(0.0, 20000.0, n)
            profile = [(float(d), float(g)) for d, g in zip(dist, rng.uniform(*self.grade_rad, size=n), strict=True)]
        return base.model_copy(update={
            "mass_kg": u(self.mass_kg),
            "initial_gap_m": u(self.initial_gap_m),
            "grade_rad": grade,
            "grade_profile": profile,
            "lead_noise_mps": u(self.lead_noise_mps),
            "driver": drv,
            "driver_name": name,
            "seed": int(rng.integers(2**31)),
        })


@dataclass(frozen=True)
class LeadTrajectory:
    """The lead vehicle on the plant step: position, speed and acceleration at t_k = k * step."""

    step_s: float
    position_m: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    cycle_name: str

    @property
    def n_steps(self) -> int:
        return len(self.speed_mps) - 1


def smooth_bounded_noise(rng: np.random.Generator, n: int, dt: float, bound: float, period_s: float) -> np.ndarray:
    """A sum of random sinusoids with periods from period_s to 6 period_s: bounded by `bound`
    by construction and smooth (|dn/dt| <= 2 pi bound / period_s)."""
    if bound == 0.0:
        return np.zeros(n)
    t = np.arange(n) * dt
    k = 6
    periods = rng.uniform(period_s, 6 * period_s, k)
    weights = rng.uniform(0.2, 1.0, k)
    phases = rng.uniform(0, 2 * np.pi, k)
    x = (weights[:, None] * np.sin(2 * np.pi * t[None, :] / periods[:, None] + phases[:, None])).sum(axis=0)
    return bound * x / weights.sum()


def with_emergency_stop(v: np.ndarray, dt: float, brake: LeadBrake) -> np.ndarray:
    """The speed profile v (on step dt) with the lead braking to a stop at brake.time_s, standing for
    brake.hold_s, then resuming v from its next standstill after that time (or ending there)."""
    k = int(round(brake.time_s / dt))
    if k >= len(v) - 1:
        return v
    n_brake = int(np.ceil(v[k] / (brake.decel_mps2 * dt)))
    ramp = np.maximum(v[k] - brake.decel_mps2 * dt * np.arange(1, n_brake + 1), 0.0)
    stands = np.zeros(int(round(brake.hold_s / dt)))
    stops = np.flatnonzero(v[k:] <= 0.0)
    rest = v[k + stops[0]:] if len(stops) else np.zeros(0)
    out = np.concatenate([v[: k + 1], ramp, stands, rest])
    # no standstill left to resume from: the lead stands until the profile's end (never a shorter episode)
    return np.concatenate([out, np.zeros(max(0, len(v) - len(out)))])


def with_waves(v: np.ndarray, dt: float, wave: StopAndGo) -> np.ndarray:
    t = np.arange(len(v)) * dt - wave.time_s
    on = (t >= 0) & (t <= wave.waves * wave.period_s)
    return np.where(on, v * (1.0 - wave.depth * np.sin(np.pi * t / wave.period_s) ** 2), v)


def _trajectory(v: np.ndarray, dt: float, start_position_m: float, name: str) -> LeadTrajectory:
    pos = start_position_m + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    acc = np.concatenate([np.diff(v) / dt, [0.0]])
    return LeadTrajectory(dt, pos, v, acc, name)


def lead_trajectory(cfg: ScenarioConfig) -> LeadTrajectory:
    cyc = load_cycle(cfg.cycle).resample(cfg.step_s)
    v = cyc.speed_mps[int(round(cfg.start_s / cfg.step_s)):].copy()
    if len(v) < 2:
        raise ConfigError(f"scenario: start_s {cfg.start_s:g} s is beyond the cycle {cyc.name}")
    if cfg.lead_noise_mps > 0:
        rng = np.random.default_rng(cfg.seed)
        noise = smooth_bounded_noise(rng, len(v), cfg.step_s, cfg.lead_noise_mps, cfg.lead_noise_time_s)
        v = np.maximum(v + noise * np.minimum(1.0, v / 3.0), 0.0)
    for wave in cfg.stop_and_go:
        v = with_waves(v, cfg.step_s, wave)
    for brake in cfg.timed_brakes:  # each at its time in the episode (after the earlier ones' stops)
        v = with_emergency_stop(v, cfg.step_s, brake)
    if cfg.end_s is not None:
        v = v[: int(round(cfg.end_s / cfg.step_s)) + 1]
    return _trajectory(v, cfg.step_s, cfg.initial_gap_m, cyc.name)


def braking_from(lead: LeadTrajectory, k: int, brake: LeadBrake) -> LeadTrajectory:
    """The trajectory with an emergency stop starting at step k (the steps before unchanged), cut at
    the old end: a triggered LeadBrake."""
    n = len(lead.speed_mps)
    tail = with_emergency_stop(lead.speed_mps[k:], lead.step_s, brake.model_copy(update={"time_s": 0.0}))[: n - k]
    new = _trajectory(tail, lead.step_s, float(lead.position_m[k]), lead.cycle_name)
    return LeadTrajectory(lead.step_s, np.concatenate([lead.position_m[:k], new.position_m]),
                          np.concatenate([lead.speed_mps[:k], new.speed_mps]),
                          np.concatenate([lead.accel_mps2[:k], new.accel_mps2]), lead.cycle_name)


def shifted_from(lead: LeadTrajectory, k: int, offset_m: float) -> LeadTrajectory:
    """The trajectory with the lead's position moved by offset_m from step k on: a cut-in."""
    pos = lead.position_m.copy()
    pos[k:] += offset_m
    return LeadTrajectory(lead.step_s, pos, lead.speed_mps, lead.accel_mps2, lead.cycle_name)
