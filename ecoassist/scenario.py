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

from ecoassist.cycles import load_cycle
from ecoassist.driver import DriverName, DriverParams, driver_preset
from ecoassist.errors import ConfigError
from models.config_file import load_model, validate

# The ranges a scenario accepts, shared by every config that names scenario values (training
# randomization, validation, campaigns), so that a value out of range is refused where it is written.
MassKg = Annotated[float, Field(ge=1000, le=60000)]
GradeRad = Annotated[float, Field(ge=-0.15, le=0.15)]
GapM = Annotated[float, Field(gt=0, le=2000)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ScenarioConfig(_Strict):
    cycle: str = Field("artemis_urban", description="lead vehicle's drive cycle (name or CSV path)")
    step_s: float = Field(0.1, gt=0, le=1.0, description="plant step")
    initial_gap_m: GapM = Field(20.0, description="gap to the lead at t = 0")
    radar_range_m: float = Field(350.0, gt=0, le=1000)
    mass_kg: MassKg = 7500.0
    grade_rad: GradeRad = Field(0.0, description="constant road grade")
    grade_profile: list[tuple[float, float]] | None = Field(
        None, description="(distance m, grade rad) points, linearly interpolated; overrides grade_rad"
    )
    lead_noise_mps: float = Field(0.0, ge=0, le=5, description="bound of the lead-speed noise")
    lead_noise_time_s: float = Field(10.0, gt=0, le=120, description="shortest period of the noise")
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


def lead_trajectory(cfg: ScenarioConfig) -> LeadTrajectory:
    cyc = load_cycle(cfg.cycle).resample(cfg.step_s)
    v = cyc.speed_mps.copy()
    if cfg.lead_noise_mps > 0:
        rng = np.random.default_rng(cfg.seed)
        noise = smooth_bounded_noise(rng, len(v), cfg.step_s, cfg.lead_noise_mps, cfg.lead_noise_time_s)
        v = np.maximum(v + noise * np.minimum(1.0, v / 3.0), 0.0)
    pos = cfg.initial_gap_m + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * cfg.step_s)])
    acc = np.concatenate([np.diff(v) / cfg.step_s, [0.0]])
    return LeadTrajectory(cfg.step_s, pos, v, acc, cyc.name)
