"""Engine data: full-load and motoring curves, and the fuel map resampled onto a regular grid.

The VECTO fuel map is scattered (146 points on 12 speed lines, each from motoring torque to full
load). All curves go onto one regular speed grid (exact for the VECTO curves, whose points lie on
multiples of 100 rpm), so that lookups need no search. The map is resampled in two passes, both
linear so that every measured point is reproduced where it lies on the grid: first along each
speed line onto a regular torque grid, then across speed lines onto the speed grid. Below the
motoring curve the fuel is zero (fuel cut); above a line's last measured torque it is extrapolated
with that line's last slope (such points lie beyond full load and are reached only as corners of
a bilinear cell).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RPM_TO_RADPS = np.pi / 30.0


@dataclass(frozen=True)
class EngineMaps:
    """Engine curves on grids, in SI: speeds in rad/s, torques in N·m, fuel in g/s."""

    grid_speed_radps: np.ndarray  # regular speed grid of the curves and the fuel map
    full_load_nm: np.ndarray  # on grid_speed
    motoring_nm: np.ndarray  # on grid_speed; negative: drag torque when motored with fuel cut
    grid_torque_nm: np.ndarray  # regular torque grid of the fuel map
    fuel_gps: np.ndarray  # shape (len(grid_speed), len(grid_torque))
    idle_speed_radps: float
    governor_speed_radps: float


def _read_numeric_csv(path: Path, n_cols: int) -> np.ndarray:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    data = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            data.append([float(x) for x in row[:n_cols]])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: expected {n_cols} numbers, got {row}") from None
    arr = np.asarray(data, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != n_cols or not np.isfinite(arr).all():
        raise ValueError(f"{path}: malformed table")
    return arr


def resample_fuel_map(
    points_rpm_nm_gph: np.ndarray, speed_grid_rpm: np.ndarray, torque_grid_nm: np.ndarray
) -> np.ndarray:
    """Resample scattered (rpm, N·m, g/h) points on speed lines to a regular grid, in g/h."""
    speeds = np.unique(points_rpm_nm_gph[:, 0])
    lines = np.empty((speeds.size, torque_grid_nm.size))
    for i, n in enumerate(speeds):
        pts = points_rpm_nm_gph[points_rpm_nm_gph[:, 0] == n]
        pts = pts[np.argsort(pts[:, 1])]
        t, f = pts[:, 1], pts[:, 2]
        row = np.interp(torque_grid_nm, t, f, left=0.0)
        beyond = torque_grid_nm > t[-1]
        slope = (f[-1] - f[-2]) / (t[-1] - t[-2])
        row[beyond] = f[-1] + slope * (torque_grid_nm[beyond] - t[-1])
        lines[i] = row
    grid = np.empty((speed_grid_rpm.size, torque_grid_nm.size))
    for j in range(torque_grid_nm.size):
        grid[:, j] = np.interp(speed_grid_rpm, speeds, lines[:, j])
    return np.maximum(grid, 0.0)


def load_engine_maps(
    full_load_csv: Path,
    fuel_map_csv: Path,
    idle_speed_rpm: float,
    governor_speed_rpm: float,
    speed_step_rpm: float,
    torque_step_nm: float,
) -> EngineMaps:
    curve = _read_numeric_csv(full_load_csv, 3)  # rpm, full load, motoring (PT1 column unused)
    points = _read_numeric_csv(fuel_map_csv, 3)
    speed_grid = np.arange(idle_speed_rpm, governor_speed_rpm + 0.5 * speed_step_rpm, speed_step_rpm)
    t_lo = np.floor(curve[:, 2].min() / torque_step_nm) * torque_step_nm
    t_hi = np.ceil(curve[:, 1].max() / torque_step_nm) * torque_step_nm
    torque_grid = np.arange(t_lo, t_hi + 0.5 * torque_step_nm, torque_step_nm)
    fuel_gph = resample_fuel_map(points, speed_grid, torque_grid)
    return EngineMaps(
        full_load_nm=np.interp(speed_grid, curve[:, 0], curve[:, 1]),
        motoring_nm=np.interp(speed_grid, curve[:, 0], curve[:, 2]),
        grid_speed_radps=speed_grid * RPM_TO_RADPS,
        grid_torque_nm=torque_grid,
        fuel_gps=fuel_gph / 3600.0,
        idle_speed_radps=idle_speed_rpm * RPM_TO_RADPS,
        governor_speed_radps=governor_speed_rpm * RPM_TO_RADPS,
    )
