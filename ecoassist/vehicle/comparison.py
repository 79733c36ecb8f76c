"""An identified vehicle against the true one (for our own FMUs, whose parameters we have): every
identified figure, its true value, the error and the tolerance it is held to: 1 % on the driveline
and resistance figures, 2 % on the governor, 10 % on the torque lag (0.02 s absolute on a truck without
one: identification must say none, not invent one), a few per cent of their scale on the engine's curves.
`ecoassist identify --against` prints it; the identification tests hold it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.vehicle.identify import TOTALS_ONLY, IdentificationResult
from ecoassist.vehicle.spec import VehicleSpec


@dataclass(frozen=True)
class Row:
    figure: str
    unit: str
    identified: float | None  # None for a curve, whose error is over its range
    true: float | None
    error: float  # relative (a fraction) when `relative`, else in `unit`
    tolerance: float
    relative: bool = True

    @property
    def ok(self) -> bool:
        return abs(self.error) <= self.tolerance


def _scalar(figure: str, unit: str, identified: float, true: float, tolerance: float, relative: bool = True) -> Row:
    error = (identified - true) / true if relative else identified - true
    return Row(figure, unit, identified, true, error, tolerance, relative)


def _curve(figure: str, errors: list[float], scale: float, tolerance: float) -> Row:
    """A curve's largest error over its range, as a fraction of `scale`."""
    return Row(figure, "N.m", None, None, max(abs(e) for e in errors) / scale, tolerance)


def _lag(figure: str, identified: float, true: float) -> Row:
    """10 % of a lag; a lag-free truck's must come out below 0.02 s (a fifth of a 0.1 s step)."""
    if true > 0:
        return _scalar(figure, "s", identified, true, 0.10)
    return _scalar(figure, "s", identified, true, 0.02, relative=False)


def compare(result: IdentificationResult, true: VehicleSpec) -> list[Row]:
    s = result.spec
    rows = [
        _scalar("rolling resistance f", "", s.rolling_resistance, true.rolling_resistance, 0.01),
        _scalar("C_d·A", "m2", s.frontal_area_m2 * s.drag_coefficient, true.frontal_area_m2 * true.drag_coefficient,
                0.01),
        _scalar("air density", "kg/m3", s.air_density_kgpm3, true.air_density_kgpm3, 0.01),
        _scalar("wheel radius", "m", s.wheel_radius_m, true.wheel_radius_m, 0.01),
        *(_scalar(f"total ratio, gear {g}", "", s.total_ratio(g), true.total_ratio(g), 0.01)
          for g in range(1, true.n_gears + 1)),
    ]
    if result.sources.get("final_drive_ratio") != TOTALS_ONLY:  # the axle apart (the FMU declares it)
        rows.append(_scalar("final drive ratio", "", s.final_drive_ratio, true.final_drive_ratio, 0.01))
        rows += [_scalar(f"gearbox ratio, gear {g}", "", s.gear_ratios[g - 1], true.gear_ratios[g - 1], 0.01)
                 for g in range(1, true.n_gears + 1)]
    idle, governor = true.idle_speed_radps, true.governor_speed_radps
    w = np.linspace(1.1 * idle, governor, 60)
    rng = np.random.default_rng(0)
    part_load = [(x, rng.uniform(0.1, 0.9) * true.full_load(x)) for x in rng.uniform(1.3 * idle, 0.9 * governor, 300)]
    fuel_rms = math.sqrt(np.mean([(s.fuel_map(x, t) - true.fuel_map(x, t)) ** 2 for x, t in part_load]))
    rows += [
        _scalar("driveline efficiency", "", s.efficiency, true.efficiency, 0.01),
        _scalar("service-brake deceleration", "m/s2", s.brake_max_deceleration_mps2, true.brake_max_deceleration_mps2,
                0.01),
        _scalar("shift time", "s", s.shift_time_s, true.shift_time_s, 0.1, relative=False),
        _scalar("launch_gear_max", "", s.launch_gear_max, true.launch_gear_max, 0.0, relative=False),
        _scalar("idle speed", "rpm", s.idle_speed_radps / RPM_TO_RADPS, idle / RPM_TO_RADPS, 0.01),
        _scalar("governor speed", "rpm", s.governor_speed_radps / RPM_TO_RADPS, governor / RPM_TO_RADPS, 0.02),
        _curve("full-load curve (of its peak)", [s.full_load(x) - true.full_load(x) for x in w[w < 0.97 * governor]],
               max(true.full_load(x) for x in w), 0.03),
        _curve("motoring curve (of its value)", [(s.motoring(x) - true.motoring(x)) / true.motoring(x) for x in w],
               1.0, 0.02),
        Row("fuel map, part-load RMS (of max rate)", "g/s", None, None, fuel_rms / true.max_fuel_rate_gps, 0.02),
        _lag("torque lag, rising", s.torque_lag.time_constant_s, true.torque_lag.time_constant_s),
        _lag("torque lag, falling", s.torque_lag.release_time_constant_s, true.torque_lag.release_time_constant_s),
        _scalar("torque dead time", "s", s.torque_lag.dead_time_s, true.torque_lag.dead_time_s, 0.02, relative=False),
    ]
    return rows


def table(rows: list[Row]) -> str:
    """The rows as an aligned text table."""
    def num(x: float | None) -> str:
        return "" if x is None else f"{x:.6g}"

    def err(r: Row) -> str:
        return f"{100 * r.error:+.3f} %" if r.relative else f"{r.error:+.4g}"

    def tol(r: Row) -> str:
        return f"{100 * r.tolerance:g} %" if r.relative else f"{r.tolerance:g}"

    lines = [f"  {'figure':<38} {'unit':<6} {'identified':>12} {'true':>12} {'error':>11} {'tolerance':>9}"]
    lines += [f"  {r.figure:<38} {r.unit:<6} {num(r.identified):>12} {num(r.true):>12} {err(r):>11} {tol(r):>9}"
              f"{'' if r.ok else '  OUT'}" for r in rows]
    return "\n".join(lines)
