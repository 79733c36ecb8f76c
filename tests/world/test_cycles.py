"""The cycle loader reads every header variant in models/data/cycles and rejects malformed traces."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.errors import ConfigError
from ecoassist.world.cycles import NAMED_CYCLES, load_cycle

# duration s, distance km, max speed km/h (models/data/PROVENANCE.md)
EXPECTED = {
    "ftp75": (1874, 17.769, 91.25),
    "artemis_urban": (993, 4.870, 57.7),
    "hwfet": (765, 16.507, 59.9 * 1.609344),
    "us06": (600, 12.888, 80.3 * 1.609344),
    "wltc3b": (1800, 23.266, 131.3),
    "nycc": (598, 1.180 * 1.609344, 27.7 * 1.609344),
}


@pytest.mark.parametrize("name", sorted(NAMED_CYCLES))
def test_every_shipped_cycle_matches_its_provenance(name):
    c = load_cycle(name)
    duration, km, vmax = EXPECTED[name]
    assert c.duration_s == duration
    assert c.distance_m / 1000 == pytest.approx(km, abs=0.002)
    assert c.speed_mps.max() * 3.6 == pytest.approx(vmax, abs=0.1)


def test_wltc_grade_column_and_resampling():
    c = load_cycle("wltc3b")
    assert c.grade is not None and np.all(c.grade == 0)
    r = load_cycle("artemis_urban").resample(0.1)
    assert len(r.time_s) == 9931 and r.time_s[1] == pytest.approx(0.1)


@pytest.mark.parametrize(
    "text, message",
    [
        ("time_s,speed_kmh\n0,0\n1,abc\n", r"bad\.csv: line 3, column 2: 'abc' is not a number"),
        ("time_s,speed_kmh\n0,0\n2,1\n1,2\n", r"bad\.csv: line 4: time 1 s is before the previous row's 2 s"),
        ("time_s,speed_kmh\n0,0\n1,-5\n", r"bad\.csv: line 3: speed -5 km/h is outside \[0, 70\] m/s"),
        ("time,velocity\n0,0\n1,3\n", r"bad\.csv: cannot tell the speed unit"),
        ("time_s,speed_mps\n0,0\n", r"bad\.csv: 1 data row\(s\); a drive cycle needs at least two"),
        ("time_s,speed_mps\n0\n1\n", r"bad\.csv: line 2: expected time and speed"),
    ],
)
def test_malformed_cycles_are_rejected_with_file_and_line(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_cycle(p)


def test_unknown_cycle_name():
    with pytest.raises(ConfigError, match="unknown drive cycle 'artemis'"):
        load_cycle("artemis")


def test_explicit_unit_overrides_header(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("t,v\n0,0\n1,36\n")
    assert load_cycle(p, unit="km/h").speed_mps[-1] == pytest.approx(10.0)
