from __future__ import annotations

import math

import numpy as np
import pytest

from ecoassist.world.metrics import GALLON_L, MILE_M, episode_metrics, mpg


def _trace(**over):
    n = 5
    t = {
        "time_s": np.arange(1, n + 1) * 0.1,
        "distance": np.array([1.0, 2.0, 3.0, 4.0, 1000.0]),
        "fuel_mass": np.array([0.1, 0.2, 0.3, 0.4, 85.0]),
        "speed": np.array([10.0, 10.0, 12.0, 12.0, 12.0]),
        "lead_speed": np.array([10.0, 9.0, 10.0, 12.0, 13.0]),
        "gap": np.array([20.0, 19.0, 10.0, 11.0, 12.0]),
        "lead_visible": np.array([True] * n),
        "accel": np.array([0.0, 0.5, 1.0, 0.5, 0.0]),
        "a_des": np.array([0.0, 0.0, 1.0, 1.0, 0.0]),
        "gear": np.array([3, 3, 4, 4, 5]),
        "intervened": np.array([False, True, True, False, False]),
        "torque_proposed": np.array([100.0, 500.0, 300.0, 0.0, 0.0]),
        "torque_applied": np.array([100.0, 300.0, 0.0, 0.0, 0.0]),
        "infeasible": np.array([False, False, True, False, False]),
        "reward": np.ones(n),
    }
    t.update(over)
    return t


def test_metrics_against_hand_figures():
    m = episode_metrics(_trace(), 0.1, 0.85)
    litres = 85.0 / 1000 / 0.85  # 0.1 L over 1 km
    assert m["l_per_100km"] == pytest.approx(10.0)
    assert m["mpg"] == pytest.approx((1000 / MILE_M) / (litres / GALLON_L))
    assert m["mpg"] == pytest.approx(23.52, abs=0.01)  # 10 L/100 km is 23.52 MPG (US)
    assert m["a_rms"] == pytest.approx(math.sqrt((0.25 + 0.25) / 5))
    assert m["z_mean"] == pytest.approx(14.4) and m["z_min"] == 10.0
    assert m["collisions"] == 0
    assert m["min_ttc_s"] == pytest.approx(5.0)  # gap 10 m closing at 2 m/s
    assert m["shifts"] == 2 and m["shifts_per_km"] == pytest.approx(2.0)
    assert m["interventions"] == 2 and m["intervention_share"] == pytest.approx(0.4)
    assert m["intervention_mean_abs_dT"] == pytest.approx(250.0)
    assert m["infeasible_steps"] == 1
    assert m["jerk_rms"] == pytest.approx(math.sqrt(np.mean((np.array([5, 5, -5, -5.0])) ** 2)))


def test_collision_and_no_closing():
    m = episode_metrics(_trace(gap=np.array([5.0, 3.0, 1.0, 0.5, -0.1])), 0.1, 0.85)
    assert m["collisions"] == 1 and m["z_min"] == -0.1
    m = episode_metrics(_trace(lead_speed=np.full(5, 30.0)), 0.1, 0.85)
    assert m["min_ttc_s"] == math.inf


def test_mpg_against_the_us_conversion():
    # 235.215 / (L/100 km) is the usual conversion: 10 L over 100 km at diesel's 0.85 kg/L
    assert mpg(100e3, 8500.0, 0.85) == pytest.approx(235.215 / 10.0, rel=1e-5)
    assert math.isnan(mpg(1000.0, 0.0, 0.85))  # nothing burnt: no figure
