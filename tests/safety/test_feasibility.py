"""The feasibility map: data and figure written atomically, numbers that match the row by hand."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from ecoassist.safety import EcbfDesign, EcbfFilter, StoppingRow, feasibility_map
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


def _cells(path) -> dict[tuple[float, ...], tuple[int, int]]:
    """(mass, grade, a_l, gap, closing) -> (states, infeasible) from a feasibility.csv."""
    return {tuple(float(r[k]) for k in ("mass_kg", "grade_rad", "lead_accel_mps2", "gap_m", "closing_speed_mps")):
            (int(r["n_states"]), int(r["n_infeasible"])) for r in csv.DictReader(open(path))}


def test_the_map_is_of_the_filter_that_runs_every_row(spec, tmp_path):
    """With the stopping row on, the map counts the states that row cannot meet within the brakes (a gap
    short of the truck's stopping distance while the lead keeps pace): each cell's count is the running
    filter's own flags over the cell's speeds, and it differs from the gap row alone, which finds the
    same states feasible."""
    env = Envelope(masses_kg=(7500.0,), grades_rad=(0.0,), lead_accels_mps2=(0.0,), gap_m=(0.0, 60.0),
                   closing_mps=(-5.0, 10.0), n_gap=31, n_closing=16, n_speed=11)
    design = EcbfDesign(stopping=StoppingRow(delay_s=0.1))
    r = feasibility_map(spec, tmp_path / "stopping", design, envelope=env, figures=False)
    single = _cells(feasibility_map(spec, tmp_path / "single", design.gap_row_only(), envelope=env,
                                    figures=False)["paths"]["feasibility.csv"])
    cells = _cells(r["paths"]["feasibility.csv"])
    assert "stopping row" in r["summary"] and cells.keys() == single.keys()

    # the filter itself, evaluated on every state of every cell
    filt = EcbfFilter(spec, design)
    speeds = np.linspace(*env.speed_mps, env.n_speed)
    keys = np.array(list(cells))
    mass, grade, a_l, gap, closing = (keys[:, i, None] + 0 * speeds for i in range(5))
    v_h = speeds + 0 * gap
    v_l = v_h - closing
    valid = (v_l >= env.speed_mps[0]) & (v_l <= env.speed_mps[1])
    t_min = -spec.brake_limit_nm(7500.0)
    out = filt.evaluate_batch(gap[valid], v_h[valid], v_l[valid], a_l[valid], mass[valid], grade[valid], t_min,
                              t_min, np.inf)
    flags = np.zeros(valid.shape)
    flags[valid] = out.infeasible
    by_filter = {k: (int(n), int(f)) for k, n, f in zip(cells, valid.sum(axis=1), flags.sum(axis=1), strict=True)}
    assert cells == by_filter

    # a 10 m gap at 20 m/s behind a lead at the same speed: the gap row admits it, the stopping row cannot
    state = np.array([[10.0, 20.0, 20.0, 0.0, 7500.0, 0.0, t_min, t_min, np.inf]])
    assert EcbfFilter(spec, design.gap_row_only()).evaluate_inputs(state)[0, 3] == 0.0
    assert filt.evaluate_inputs(state)[0, 3] == 1.0
    assert cells[(7500.0, 0.0, 0.0, 10.0, 0.0)][1] > single[(7500.0, 0.0, 0.0, 10.0, 0.0)][1]
    more = [k for k in cells if cells[k][1] > single[k][1]]
    assert len(more) > 10 and all(cells[k][1] >= single[k][1] for k in cells)  # extra rows only ever add


def test_the_map_spans_the_vehicle_s_own_masses(spec, tmp_path):
    """Unless the envelope names masses, the map covers the vehicle's lightest, nominal and heaviest mass
    (a foreign truck of 3-6 t is not mapped at the paper's 5-10 t)."""
    light = dataclasses.replace(spec, mass_kg=4000.0, mass_min_kg=3000.0, mass_max_kg=6000.0)
    env = Envelope(grades_rad=(0.0,), lead_accels_mps2=(0.0,), n_gap=11, n_closing=6, n_speed=3)
    r = feasibility_map(light, tmp_path, envelope=env, figures=False)
    assert set(r["detail"]["by_lead_accel"]["0"]["by_mass_grade"]) == {"m=3000,grade=0", "m=4000,grade=0",
                                                                       "m=6000,grade=0"}
    assert "mass 3, 4, 6 t" in r["summary"]["envelope"]
