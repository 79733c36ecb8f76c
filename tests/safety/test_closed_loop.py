"""The filter in the loop with the truck FMU: the paper's distracted driver, the conscientious one, and
random lead braking events.

The plant integrates at 25 ms inside each 0.1 s step with the torque held, so the continuous-time
guarantee holds up to discretization: Z_min >= z0 - Z_TOL_M is asserted. Measured on ARTEMIS Urban
(both drivers): Z_min - z0 = +1e-11 m at standstill (the truck creeps up to a stopped lead) and
+0.19 m while moving. Under sudden lead braking the radar estimate of a_l lags (0.5 s) and the row can
become infeasible (the filter then brakes fully): there no collision is asserted, not z0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ecoassist.safety import BrakingRow, EcbfDesign, EcbfFilter
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import BaselineController
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import scenario

Z0_M = 2.0
Z_TOL_M = 1e-3


def _run(plant, spec, filt, cfg):
    return run_episode(CarFollowingWorld(plant, spec, safety_filter=filt), BaselineController(spec, 2.0), cfg)


def test_distracted_driver_collides_without_and_keeps_z0_with_the_filter(plant, spec, ecbf_c):
    cfg = scenario("distracted", initial_gap_m=350.0)
    bare = _run(plant, spec, None, cfg)
    assert bare.metrics["collisions"] == 1
    r = _run(plant, spec, ecbf_c, cfg)
    m = r.metrics
    assert m["collisions"] == 0 and m["steps"] == 9930  # the whole ARTEMIS Urban cycle
    assert m["z_min"] >= Z0_M - Z_TOL_M
    assert m["interventions"] > 0
    assert np.nanmin(r.trace["h"]) >= -Z_TOL_M


@pytest.mark.parametrize("design", [EcbfDesign(lead_accel="worst_case"), EcbfDesign(braking=BrakingRow(5.0)),
                                    EcbfDesign(margin_mps2=0.3)], ids=["worst_case_lead", "braking_row_qrqp", "margin"])
def test_variants_keep_z0_for_the_distracted_driver(plant, spec, design):
    m = _run(plant, spec, EcbfFilter(spec, design), scenario("distracted", initial_gap_m=350.0)).metrics
    assert m["collisions"] == 0 and m["z_min"] >= Z0_M - Z_TOL_M


def test_conscientious_driver_with_the_filter(plant, spec, ecbf_c):
    m = _run(plant, spec, ecbf_c, scenario("conscientious", initial_gap_m=350.0)).metrics
    assert m["collisions"] == 0 and m["z_min"] >= Z0_M - Z_TOL_M
    assert m["infeasible_steps"] == 0


def braking_cycle(rng: np.random.Generator, path: Path, duration_s: float = 240.0, decel=(2.0, 4.5)) -> Path:
    """A lead that cruises at 8-22 m/s and brakes suddenly (at 2-4.5 m/s², within the truck's 5 m/s²),
    to a lower speed or to a stop, at random times."""
    dt, t, v, rows = 0.1, 0.0, 0.0, []
    target, rate, until = float(rng.uniform(10, 22)), 1.0, 0.0
    while t <= duration_s + 1e-9:
        rows.append(f"{t:.1f},{v:.6f}")
        if t >= until:
            if v < 5.0 or rng.uniform() < 0.4:
                target, rate = float(rng.uniform(max(v, 8.0), 22.0)), float(rng.uniform(0.5, 1.5))
            else:
                target, rate = float(rng.uniform(0.0, v - 5.0)), -float(rng.uniform(*decel))
            until = t + abs(target - v) / abs(rate) + float(rng.uniform(3.0, 15.0))
        v = min(v + rate * dt, target) if rate > 0 else max(v + rate * dt, target)
        t += dt
    path.write_text("time_s,speed_mps\n" + "\n".join(rows) + "\n")
    return path


def test_random_lead_braking_never_collides(plant, spec, ecbf_c, tmp_path):
    rng = np.random.default_rng(2024)
    bare_collisions, z_min = 0, np.inf
    for i in range(8):
        cycle = braking_cycle(rng, tmp_path / f"lead_braking_{i}.csv")
        for driver in ("distracted", "conscientious"):
            cfg = scenario(driver, cycle=str(cycle), initial_gap_m=float(rng.uniform(10.0, 60.0)),
                           mass_kg=float(rng.uniform(5000.0, 10000.0)), grade_rad=float(rng.uniform(-0.04, 0.04)))
            bare_collisions += _run(plant, spec, None, cfg).metrics["collisions"]
            m = _run(plant, spec, ecbf_c, cfg).metrics
            assert m["collisions"] == 0, (i, driver)
            z_min = min(z_min, m["z_min"])
    assert bare_collisions > 0  # the events are hard enough to matter
    assert z_min > 0.5
