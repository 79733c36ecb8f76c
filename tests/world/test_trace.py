"""The episode's on-disk schema: its identity's key and the trace file as the report reads it."""

from __future__ import annotations

import math

import numpy as np

from ecoassist.world.trace import COLUMNS, TRACE, EpisodeId, read_trace


def test_keys_name_grid_points_and_sampled_scenarios():
    grid = EpisodeId("cycles/artemis_urban.csv", 7500.0, 0.0, "conscientious", 20.0, "rl_ecbf", 1)
    assert grid.cycle_name == "artemis_urban"
    assert grid.key == "artemis_urban_m7500_g0_conscientious_gap20_rl_ecbf_s1"
    sampled = EpisodeId("hwfet", 7707.33, -0.047, "distracted", 24.3, "baseline_ecbf", 0, index=15)
    assert sampled.key == "r000015_hwfet_baseline_ecbf_s0"


def test_every_column_is_named_once_and_explained():
    assert len(set(COLUMNS)) == len(COLUMNS) == len(TRACE)
    assert all(c.meaning for c in TRACE)


def test_read_trace_reads_flags_empty_cells_and_skips_a_torn_row(tmp_path):
    # an earlier run's trace: no gear_refused column, an unmapped signal left empty, a torn last line
    path = tmp_path / "t.csv"
    path.write_text("time_s,gap,intervened,engine_torque\n0.1,20.5,False,\n0.2,20.25,True,\n0.3,2")
    tr = read_trace(path)
    assert list(tr) == ["time_s", "gap", "intervened", "engine_torque"] and "gear_refused" not in tr
    assert np.array_equal(tr["gap"], [20.5, 20.25]) and np.array_equal(tr["intervened"], [0.0, 1.0])
    assert all(math.isnan(x) for x in tr["engine_torque"])
    (tmp_path / "empty.csv").write_text("")
    assert read_trace(tmp_path / "empty.csv") == {}
