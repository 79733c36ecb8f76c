"""The paper's scenarios with the baseline ("IDM only") on the truck FMU, ARTEMIS Urban."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController
from ecoassist.world.driver import driver_preset
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import ScenarioConfig, scenario
from ecoassist.world.trace import COLUMNS, read_trace


@pytest.fixture(scope="module")
def world(truck_fmu, paper_params):
    plant = FmuPlant(truck_fmu)
    yield CarFollowingWorld(plant, VehicleSpec.from_parameters(paper_params))
    plant.close()


@pytest.mark.parametrize("dwell", [0.0, 2.0])
def test_baseline_conscientious_no_collision(world, dwell, record_property):
    r = run_episode(world, BaselineController(world.spec, dwell), scenario("conscientious", mass_kg=7500.0))
    m = r.metrics
    for k in ("mpg", "a_rms", "z_mean", "z_min", "shifts"):
        record_property(k, m[k])
    assert m["collisions"] == 0 and m["steps"] == 9930
    assert 3 < m["mpg"] < 20 and m["a_rms"] > 0
    if dwell == 0:
        assert m["shifts"] > 500  # the literal per-step greedy chatters (README, "Baselines")
    else:
        assert m["shifts"] < 300 and m["a_rms"] < 0.6


def test_distracted_driver_without_filter_collides(world):
    r = run_episode(world, BaselineController(world.spec, 2.0), scenario("distracted", initial_gap_m=350.0))
    assert r.metrics["collisions"] == 1 and r.trace["gap"][-1] <= 0
    assert r.metrics["duration_s"] < 993


def test_the_same_driver_with_the_approach_term_always_on_does_not(world):
    always = driver_preset("distracted", approach_gap_m=1e9)
    r = run_episode(world, BaselineController(world.spec, 2.0), ScenarioConfig(driver=always, initial_gap_m=350.0))
    assert r.metrics["collisions"] == 0 and r.metrics["z_min"] > 1.5


def test_trace_is_written_atomically(world, tmp_path):
    r = run_episode(world, BaselineController(world.spec, 2.0), scenario(cycle="nycc"))
    out = tmp_path / "trace.csv"
    r.write_trace(out)
    head = out.read_text().splitlines()[0].split(",")
    assert tuple(head) == COLUMNS and tuple(r.trace) == COLUMNS
    assert len(out.read_text().splitlines()) == r.metrics["steps"] + 1
    back = read_trace(out)  # what the report reads: every column, flags as 1/0
    assert all(np.array_equal(back[c], r.trace[c].astype(float), equal_nan=True) for c in COLUMNS)
