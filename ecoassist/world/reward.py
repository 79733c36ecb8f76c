"""The reward of the paper's eq. 1 and the power-reserve term with its learned requirement (eq. 2).

    r = w_a 0.1^(|a - a_des| / a_norm) + w_f 0.1^(mdot_f / mdot_norm) + w_T 0.1^(|dT| / T_norm)
        + w_g 0.1^(|dn_g| / n_norm) + r_pr

    r_pr = w_pr 0.1^((P_req - P_res) / P_req) if P_res < P_req else w_pr,
    P_res = (T_e,max(w) - T_e) w,   P_req = m v a_req(v),   a_req(v) = k1 / (1 + k2 k3^(-v))

Normalizers (the paper says only "maximum values"; ours are stated in RewardConfig): an
acceleration error of a_norm = 1 m/s² (about a_max of the driver) keeps 10 % of w_a; mdot_norm is
the engine's maximum fuel rate; T_norm the largest wheel traction torque (1st gear, full load);
n_norm = 1, the largest gear change per agent step. a_req(v) is refitted continuously to the 90 %
quantile of the driver's demanded acceleration per speed bin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import least_squares

if TYPE_CHECKING:  # the config loads without the vehicle model
    from ecoassist.vehicle.spec import VehicleSpec


class RewardConfig(BaseModel):
    # a weight or normalizer of inf or NaN would make every reward inf or NaN: refused where it is written
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    w_a: float = Field(0.65, ge=0)
    w_f: float = Field(0.2, ge=0)
    w_T: float = Field(0.05, ge=0)
    w_g: float = Field(0.05, ge=0)
    w_pr: float = Field(0.05, ge=0)
    accel_norm_mps2: float = Field(1.0, gt=0, description="a_des,max")
    fuel_norm_gps: float | None = Field(None, gt=0, description="m_f,max; default: the engine's maximum")
    torque_norm_nm: float | None = Field(None, gt=0, description="T_t,max; default: 1st-gear full-load traction")
    gear_norm: float = Field(1.0, gt=0, description="n_g,max: largest gear change per agent step")
    quantile: float = Field(0.9, gt=0, lt=1, description="confidence level of a_req(v)")


@dataclass(frozen=True)
class RewardScales:
    """Eq. 1's weights and normalizers for one vehicle: the config's, with the fuel and torque
    normalizers it leaves open taken from the vehicle. Fixed over a run; the step's quantities vary."""

    cfg: RewardConfig
    fuel_norm_gps: float
    torque_norm_nm: float

    @classmethod
    def for_vehicle(cls, cfg: RewardConfig, spec: VehicleSpec) -> RewardScales:
        return cls(cfg, cfg.fuel_norm_gps or spec.max_fuel_rate_gps,
                   cfg.torque_norm_nm or spec.max_traction_nm(0.0, 1))


class RewardTerms(NamedTuple):
    """Eq. 1 term by term; `total` is the step's reward. (A named tuple: cheap to build in the
    env's hot loop.)"""

    accel: float
    fuel: float
    torque: float
    gear: float
    power_reserve: float

    @property
    def total(self) -> float:
        return self.accel + self.fuel + self.torque + self.gear + self.power_reserve


def mean_terms(terms: Sequence[RewardTerms]) -> RewardTerms:
    """Each term's mean over plant steps (what the agent's reward over its period is made of)."""
    n = len(terms)
    return RewardTerms(*(sum(column) / n for column in zip(*terms, strict=True)))


def power_reserve_reward(w_pr: float, p_res: float, p_req: float) -> float:
    if p_req <= 0.0 or p_res >= p_req:
        return w_pr
    return w_pr * 0.1 ** ((p_req - p_res) / p_req)


def reward_terms(scales: RewardScales, *, accel: float, accel_demand: float, fuel_rate: float,
                 torque_change: float, gear_change: float, p_res: float, p_req: float) -> RewardTerms:
    """Eq. 1, term by term: a pure function of one step's quantities (SI; p_res, p_req in W)."""
    cfg = scales.cfg
    return RewardTerms(
        accel=cfg.w_a * 0.1 ** (abs(accel - accel_demand) / cfg.accel_norm_mps2),
        fuel=cfg.w_f * 0.1 ** (max(fuel_rate, 0.0) / scales.fuel_norm_gps),
        torque=cfg.w_T * 0.1 ** (abs(torque_change) / scales.torque_norm_nm),
        gear=cfg.w_g * 0.1 ** (abs(gear_change) / cfg.gear_norm),
        power_reserve=power_reserve_reward(cfg.w_pr, p_res, p_req),
    )


def logistic_a_req(v, k1: float, k2: float, k3: float):
    """a_req(v) = k1 / (1 + k2 k3^(-v)) (eq. 2); works on floats and arrays."""
    return k1 / (1.0 + k2 * np.power(k3, -np.asarray(v)))


def fit_logistic(speed: np.ndarray, accel: np.ndarray, x0: tuple[float, float, float] = (1.0, 0.5, 0.9)
                 ) -> tuple[float, float, float]:
    """Least-squares fit of (k1, k2, k3) to points (v, a), bounded to physically sensible values."""
    def resid(k):
        return logistic_a_req(speed, *k) - accel

    sol = least_squares(resid, x0=np.clip(x0, [1e-3, 1e-4, 0.05], [10.0, 1e3, 20.0]),
                        bounds=([1e-3, 1e-4, 0.05], [10.0, 1e3, 20.0]))
    return tuple(float(k) for k in sol.x)  # type: ignore[return-value]


class PowerReserveModel:
    """a_req(v) learned from the driver's demands: per speed bin, a histogram of demanded
    accelerations; `refit` takes each bin's quantile and fits the logistic curve to them."""

    def __init__(self, quantile: float = 0.9, speed_bin_mps: float = 1.0, max_speed_mps: float = 35.0,
                 accel_range: tuple[float, float] = (-3.0, 4.0), accel_bin: float = 0.02, min_count: int = 20,
                 initial: tuple[float, float, float] = (1.0, 0.5, 0.9)) -> None:
        self.quantile = quantile
        self.speed_bin = speed_bin_mps
        self.n_speed = int(math.ceil(max_speed_mps / speed_bin_mps))
        self.a_lo, self.a_bin = accel_range[0], accel_bin
        self.n_accel = int(round((accel_range[1] - accel_range[0]) / accel_bin))
        self.counts = np.zeros((self.n_speed, self.n_accel), dtype=np.int64)
        self._pending: list[tuple[int, int]] = []
        self.min_count = min_count
        self.k = initial

    def a_req(self, v: float) -> float:
        k1, k2, k3 = self.k
        return k1 / (1.0 + k2 * k3 ** (-v))

    def observe(self, v: float, a_des: float) -> None:
        i = min(int(v / self.speed_bin), self.n_speed - 1)
        j = min(max(int((a_des - self.a_lo) / self.a_bin), 0), self.n_accel - 1)
        self._pending.append((i, j))

    def bin_quantiles(self) -> tuple[np.ndarray, np.ndarray]:
        """(bin centre speeds, demanded-acceleration quantiles) of the bins with enough samples."""
        self._flush()
        speeds, q = [], []
        for i in range(self.n_speed):
            row = self.counts[i]
            total = row.sum()
            if total < self.min_count:
                continue
            j = int(np.searchsorted(np.cumsum(row), self.quantile * total))
            speeds.append((i + 0.5) * self.speed_bin)
            q.append(self.a_lo + (j + 0.5) * self.a_bin)
        return np.array(speeds), np.array(q)

    def refit(self) -> tuple[float, float, float]:
        speeds, q = self.bin_quantiles()
        if len(speeds) >= 3:
            self.k = fit_logistic(speeds, np.maximum(q, 1e-3), self.k)
        return self.k

    def _flush(self) -> None:
        if self._pending:
            idx = np.array(self._pending)
            np.add.at(self.counts, (idx[:, 0], idx[:, 1]), 1)
            self._pending.clear()

    def state_dict(self) -> dict:
        self._flush()
        return {"counts": self.counts.copy(), "k": list(self.k)}

    def load_state_dict(self, d: dict) -> None:
        self.counts = np.asarray(d["counts"], dtype=np.int64).copy()
        self.k = tuple(float(x) for x in d["k"])  # type: ignore[assignment]
