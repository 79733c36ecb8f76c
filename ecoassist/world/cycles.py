"""Drive cycles: one loader for every header variant in models/data/cycles (and users' files).

A cycle file is CSV with time in seconds in the first column and speed in the second, after any
number of header lines. The speed unit comes from the header (`kmh`, `km/h`, `mph`, `mps`, `m/s`)
or from the `unit` argument; a UTF-8 byte-order mark and CRLF line ends are accepted. A column whose
header says `grade` is read as road grade (fraction). Anything else (a cell that is not a finite
number, a short or ragged row, time that does not increase, a negative speed, an unknown or
ambiguous unit, a binary file) is an error naming the file and the line.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from ecoassist.errors import ConfigError
from ecoassist.models.config_file import checked_on_load, read_text
from ecoassist.models.parameters import DATA_DIR

CYCLES_DIR = DATA_DIR / "cycles"
NAMED_CYCLES: dict[str, str] = {
    "ftp75": "ftp75_epa_ftpcol_mph.csv",
    "artemis_urban": "artemis_urban_kmh.csv",
    "hwfet": "hwfet_epa_hwycol_mph.csv",
    "us06": "us06_epa_us06col_mph.csv",
    "wltc3b": "wltc_class3b_mps.csv",
    "nycc": "nycc_epa_mph.csv",
}
_TO_MPS = {"m/s": 1.0, "km/h": 1 / 3.6, "mph": 0.44704}
_UNIT_PATTERNS = (
    (re.compile(r"km\s*/\s*h|kmh|kph", re.I), "km/h"),
    (re.compile(r"mph|miles", re.I), "mph"),
    (re.compile(r"m\s*/\s*s|mps", re.I), "m/s"),
)
MAX_SPEED_MPS = 70.0


@dataclass(frozen=True)
class DriveCycle:
    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    source: str
    grade: np.ndarray | None = None

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def resample(self, dt: float) -> DriveCycle:
        """Linear interpolation onto a regular grid of step dt starting at the first sample."""
        n = int(np.floor(self.duration_s / dt + 1e-9)) + 1
        t = self.time_s[0] + dt * np.arange(n)
        v = np.interp(t, self.time_s, self.speed_mps)
        g = None if self.grade is None else np.interp(t, self.time_s, self.grade)
        return DriveCycle(self.name, t, v, self.source, g)


def cycle_path(name_or_path: str | Path) -> Path:
    key = str(name_or_path)
    if key in NAMED_CYCLES:
        return CYCLES_DIR / NAMED_CYCLES[key]
    path = Path(name_or_path)
    if not path.exists() and not path.suffix:
        close = difflib.get_close_matches(key, NAMED_CYCLES, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(f"unknown drive cycle {key!r}; {hint}named cycles: {', '.join(NAMED_CYCLES)} (or a CSV path)")
    return path


def _detect_unit(header_lines: list[list[str]], path: Path) -> str | None:
    """The speed unit: from the speed column's own header if it names one, else from the whole
    header, which must then name exactly one."""
    names = header_lines[-1] if header_lines else []
    for text in ((names[1],) if len(names) > 1 else ()) + (" ".join(" ".join(h) for h in header_lines),):
        found = {unit for pattern, unit in _UNIT_PATTERNS if pattern.search(text)}
        if len(found) > 1:
            raise ConfigError(f"{path}: the header names several speed units ({', '.join(sorted(found))}); "
                              "name one, or pass unit=")
        if found:
            return found.pop()
    return None


def _number(cell: str, path: Path, line: int, column: int) -> float:
    try:
        x = float(cell)
    except ValueError:
        raise ConfigError(f"{path}: line {line}, column {column}: {cell!r} is not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"{path}: line {line}, column {column}: {cell!r} is not a finite number")
    return x


def _rows(text: str, path: Path) -> tuple[list[list[str]], list[int], list[list[float]]]:
    """(header rows, line numbers of the data rows, data rows). Header rows are the rows before the
    first whose first cell is a number; every data row has as many cells as the first."""
    header: list[list[str]] = []
    lines: list[int] = []
    data: list[list[float]] = []
    reader = csv.reader(io.StringIO(text))
    try:
        for row in reader:
            cells = [c.strip() for c in row]
            while cells and not cells[-1]:
                cells.pop()
            if not cells:
                continue
            line = reader.line_num
            if not data:
                try:
                    float(cells[0])
                except ValueError:
                    header.append(cells)
                    continue
            if len(cells) < 2:
                raise ConfigError(f"{path}: line {line}: expected time and speed, got one column")
            if data and len(cells) != len(data[0]):
                raise ConfigError(f"{path}: line {line}: {len(cells)} columns, the first data row (line {lines[0]}) "
                                  f"has {len(data[0])}")
            data.append([_number(c, path, line, k) for k, c in enumerate(cells, start=1)])
            lines.append(line)
    except csv.Error as exc:
        raise ConfigError(f"{path}: line {reader.line_num}: not CSV: {exc}") from None
    return header, lines, data


def load_cycle(name_or_path: str | Path, unit: str | None = None) -> DriveCycle:
    """Load a named cycle (see NAMED_CYCLES) or a CSV file; speed in m/s."""
    path = cycle_path(name_or_path)
    header_lines, lines, data = _rows(read_text(path, "drive cycle", ConfigError), path)
    if len(data) < 2:
        raise ConfigError(f"{path}: {len(data)} data row(s); a drive cycle needs at least two (time s, speed)")
    unit = unit or _detect_unit(header_lines, path)
    if unit not in _TO_MPS:
        header = " ".join(" ".join(h) for h in header_lines)
        raise ConfigError(
            f"{path}: cannot tell the speed unit from the header {header!r}; name it there (e.g. speed_kmh) or "
            f"pass unit= one of {sorted(_TO_MPS)}"
        )
    arr = np.array(data)
    t, v = arr[:, 0], arr[:, 1] * _TO_MPS[unit]
    for k in range(1, len(t)):
        if t[k] <= t[k - 1]:
            what = "repeats" if t[k] == t[k - 1] else "is before"
            raise ConfigError(f"{path}: line {lines[k]}: time {t[k]:g} s {what} the previous row's {t[k - 1]:g} s; "
                              "time must increase strictly")
    bad = np.flatnonzero((v < 0) | (v > MAX_SPEED_MPS))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(f"{path}: line {lines[k]}: speed {arr[k, 1]:g} {unit} is outside [0, {MAX_SPEED_MPS:g}] m/s")
    grade = None
    names = header_lines[-1] if header_lines else []
    for k, h in enumerate(names[: arr.shape[1]]):
        if k >= 2 and "grade" in h.lower():
            grade = arr[:, k]
    name = next((n for n, f in NAMED_CYCLES.items() if f == path.name), path.stem)
    return DriveCycle(name=name, time_s=t - t[0], speed_mps=v, source=str(path), grade=grade)


def _loadable(name_or_path: str) -> None:
    try:
        load_cycle(name_or_path)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None


CycleName = Annotated[str, checked_on_load(_loadable)]
"""A config's cycle: a named cycle or a CSV path, refused when the config is loaded if it is unknown
or malformed."""
