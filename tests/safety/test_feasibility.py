"""The feasibility map: data and figure written atomically, numbers that match the row by hand."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from ecoassist.safety import feasibility_map
from ecoassist.safety.feasibility import Envelope


def test_feasibility_map_files_and_numbers(spec, tmp_path):
    env = Envelope(masses_kg=(5000.0, 10000.0), grades_rad=(0.0, 0.05), lead_accels_mps2=(0.0, -3.0), n_gap=61,
                   n_closing=41, n_speed=11)
    r = feasibility_map(spec, tmp_path, envelope=env)
    names = sorted(p.name for p in r["paths"].values())
    assert names == ["feasibility.csv", "feasibility.json", "feasibility.png", "feasibility_al-3.png",
                     "feasibility_detail.json"]
    assert (tmp_path / "feasibility.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))
    summary = json.loads((tmp_path / "feasibility.json").read_text())
    assert all(isinstance(v, str | int | float) for v in summary.values())  # flat, for the report's table
    assert summary["infeasible share (a_l = 0 m/s²)"] == r["summary"]["infeasible share (a_l = 0 m/s²)"]
    detail = json.loads((tmp_path / "feasibility_detail.json").read_text())
    level = detail["by_lead_accel"]["0"]
    braking = detail["by_lead_accel"]["-3"]
    assert 0.0 < level["infeasible_share"] < braking["infeasible_share"] < 0.2
    assert 0.0 < level["infeasible_share_in_guaranteed_set"] < level["infeasible_share"]
    rows = list(csv.DictReader(open(tmp_path / "feasibility.csv")))
    assert len(rows) > 0 and set(rows[0]) >= {"gap_m", "closing_speed_mps", "infeasible_share"}
    # by hand: infeasible iff a_l + F_r/m + k1 h + k2 (v_l - v_h) < -a_brake; at grade 0 and v_h = 0 .. 25 the
    # edge lies between c = (0.8 h + 5 + g f) / 2 and that plus the drag term
    g_f = spec.gravity_mps2 * spec.rolling_resistance
    for row in rows:
        if float(row["lead_accel_mps2"]) != 0.0 or float(row["grade_rad"]) != 0.0:
            continue
        h, c, share = float(row["gap_m"]) - 2.0, float(row["closing_speed_mps"]), float(row["infeasible_share"])
        edge = (0.8 * h + 5.0 + g_f) / 2.0
        drag = 0.5 * spec.air_density_kgpm3 * spec.frontal_area_m2 * spec.drag_coefficient * 25.0**2 / 5000.0 / 2.0
        if c < edge - 1e-9:
            assert share == 0.0, row
        elif c > edge + drag + 1e-9:
            assert share == 1.0, row
    m = level["by_mass_grade"]["m=5000,grade=0"]["min_feasible_gap_m"]
    assert m["10"] == pytest.approx(2.0 + (20.0 - 5.0 - g_f) / 0.8, abs=350.0 / 60 + 1e-9)
    assert summary["fastest_pole_per_s"] == pytest.approx(1 + np.sqrt(0.2), abs=1e-6)
