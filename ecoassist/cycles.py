"""Drive cycles: one loader for every header variant in models/data/cycles (and users' files).

A cycle file is CSV with time in seconds in the first column and speed in the second, after any
number of header lines. The speed unit comes from the header (`kmh`, `km/h`, `mph`, `mps`, `m/s`)
or from the `unit` argument; a UTF-8 byte-order mark and CRLF line ends are accepted. A column whose
header says `grade` is read as road grade (fraction). Anything else that does not parse is an
error naming the file and the line.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecoassist.errors import ConfigError
from models.parameters import DATA_DIR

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
        raise ConfigError(f"unknown drive cycle {key!r}; named cycles: {', '.join(NAMED_CYCLES)} (or a CSV path)")
    return path


def _detect_unit(header: str) -> str | None:
    for pattern, unit in _UNIT_PATTERNS:
        if pattern.search(header):
            return unit
    return None


def load_cycle(name_or_path: str | Path, unit: str | None = None) -> DriveCycle:
    """Load a named cycle (see NAMED_CYCLES) or a CSV file; speed in m/s."""
    path = cycle_path(name_or_path)
    if not path.exists():
        raise ConfigError(f"{path}: drive cycle file not found")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    rows = list(csv.reader(io.StringIO(text)))
    header_lines: list[list[str]] = []
    data: list[list[float]] = []
    for lineno, row in enumerate(rows, start=1):
        cells = [c.strip() for c in row]
        if not any(cells):
            continue
        try:
            values = [float(c) for c in cells if c != ""]
        except ValueError:
            if data:
                raise ConfigError(f"{path}:{lineno}: not numeric after data started: {row}") from None
            header_lines.append(cells)
            continue
        if len(values) < 2:
            raise ConfigError(f"{path}:{lineno}: expected time and speed, got {row}")
        data.append(values)
    if len(data) < 2:
        raise ConfigError(f"{path}: fewer than two data rows")
    header = " ".join(" ".join(h) for h in header_lines)
    unit = unit or _detect_unit(header)
    if unit not in _TO_MPS:
        raise ConfigError(
            f"{path}: cannot tell the speed unit from the header {header!r}; pass unit= one of {sorted(_TO_MPS)}"
        )
    width = min(len(r) for r in data)
    arr = np.array([r[:width] for r in data])
    t, v = arr[:, 0], arr[:, 1] * _TO_MPS[unit]
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{path}: non-finite values")
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0))
        raise ConfigError(f"{path}: time is not strictly increasing at data row {bad + 2}")
    if np.any(v < 0) or np.any(v > MAX_SPEED_MPS):
        raise ConfigError(f"{path}: speeds must lie in [0, {MAX_SPEED_MPS}] m/s after conversion from {unit}")
    grade = None
    names = header_lines[-1] if header_lines else []
    for k, h in enumerate(names[:width]):
        if k >= 2 and "grade" in h.lower():
            grade = arr[:, k]
    name = next((n for n, f in NAMED_CYCLES.items() if f == path.name), path.stem)
    return DriveCycle(name=name, time_s=t - t[0], speed_mps=v, source=str(path), grade=grade)
