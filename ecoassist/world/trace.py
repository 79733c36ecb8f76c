"""What an evaluated episode leaves on disk, defined once for the runner and the campaign that write
it, the report that reads it and the tests that fake it: which episode it was (`EpisodeId`, whose key
names its record and its trace file) and the trace schema, one column per quantity of a plant step.

Files are read by column name, so traces written before a column was added (gear_refused) still read;
a column's name, once written, stays.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ecoassist.io import write_text_atomic

Trace = dict[str, np.ndarray]


@dataclass(frozen=True)
class EpisodeId:
    """Which episode: the campaign's grid point (or its sampled scenario's number) and who drove it."""

    cycle: str  # a built-in cycle's name or a cycle file's path
    mass_kg: float
    grade_rad: float
    driver: str
    initial_gap_m: float
    controller: str
    seed: int
    index: int | None = None  # the scenario's number in a randomized campaign

    # cached: a report looks these up many times per episode

    @cached_property
    def cycle_name(self) -> str:
        return Path(self.cycle).stem

    @cached_property
    def key(self) -> str:
        """The episode's name in the log, in file names and for `evaluate --only`."""
        # a controller named by a path (fmu:runs/x/assistant.fmu) is one file name: fmu_runs_x_assistant.fmu
        controller = re.sub(r"[^A-Za-z0-9_.-]", "_", self.controller)
        if self.index is not None:
            return f"r{self.index:06d}_{self.cycle_name}_{controller}_s{self.seed}"
        return (f"{self.cycle_name}_m{self.mass_kg:g}_g{self.grade_rad:g}_{self.driver}_gap{self.initial_gap_m:g}"
                f"_{controller}_s{self.seed}")


@dataclass(frozen=True)
class Column:
    name: str
    unit: str  # the plant signals' notation (plant/signals.py); "" for flags, gears and rewards
    meaning: str


# one row per plant step, the state after the step; flags are written True/False
TRACE: tuple[Column, ...] = (
    Column("time_s", "s", "time at the end of the step"),
    Column("speed", "m/s", "ego speed"),
    Column("lead_speed", "m/s", "lead vehicle's speed"),
    Column("gap", "m", "true gap to the lead"),
    Column("lead_visible", "", "the lead is within radar range"),
    Column("accel", "m/s2", "ego acceleration over the step"),
    Column("a_des", "m/s2", "the driver's demand the step answered"),
    Column("torque_proposed", "N.m", "wheel torque the controller asked for"),
    Column("torque_applied", "N.m", "wheel torque after the safety filter"),
    Column("wheel_torque", "N.m", "wheel torque the plant reports (empty where it reports none)"),
    Column("gear", "", "engaged gear"),
    Column("gear_request", "", "gear the controller asked for"),
    Column("gear_refused", "", "the plant refused the gear request"),
    Column("shift_in_progress", "", "a shift is under way"),
    Column("fuel_rate", "g/s", "fuel mass flow"),
    Column("fuel_mass", "g", "fuel used since the start"),
    Column("distance", "m", "distance driven since the start"),
    Column("engine_speed", "rad/s", "engine speed (empty where the plant reports none)"),
    Column("engine_torque", "N.m", "engine torque (empty where the plant reports none)"),
    Column("engine_max_torque", "N.m", "full-load engine torque at this speed (empty where none)"),
    Column("grade", "rad", "road grade"),
    Column("h", "m", "barrier value z - z0 (NaN without a filter)"),
    Column("bound", "m/s2", "right-hand side of the filter's ECBF row (NaN without a filter)"),
    Column("intervened", "", "the filter changed the torque"),
    Column("infeasible", "", "the filter could not meet its rows"),
    Column("reward", "", "the step's reward (eq. 1)"),
    Column("r_accel", "", "reward term: acceleration tracking"),
    Column("r_fuel", "", "reward term: fuel"),
    Column("r_torque", "", "reward term: torque change"),
    Column("r_gear", "", "reward term: gear change"),
    Column("r_power_reserve", "", "reward term: power reserve"),
)
COLUMNS: tuple[str, ...] = tuple(c.name for c in TRACE)


def write_trace(path: Path, trace: Trace) -> None:
    """The trace as CSV in the schema's column order, written atomically (no half trace after a crash)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    w.writerows(zip(*(trace[c] for c in COLUMNS), strict=True))
    write_text_atomic(path, buf.getvalue())


_FLAGS = {"True": 1.0, "False": 0.0, "true": 1.0, "false": 0.0}


def cell_value(cell: str) -> float:
    """A CSV cell as a number: a flag as 1/0, NaN where it holds none (an empty optional signal)."""
    if cell in _FLAGS:
        return _FLAGS[cell]
    try:
        return float(cell)
    except ValueError:
        return math.nan


def read_trace(path: Path) -> Trace:
    """A trace file as float columns, by the names in its header; rows with the wrong number of
    fields (a torn last line) are skipped. Empty when the file is."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header = rows[0]
    body = [r for r in rows[1:] if len(r) == len(header)]
    return {name: np.array([cell_value(r[j]) for r in body], dtype=float) for j, name in enumerate(header)}
