from __future__ import annotations

import math

import pytest

from ecoassist.errors import ConfigError
from ecoassist.world.driver import MAX_DEMANDED_DECEL_MPS2, PRESETS, driver_preset, idm_acceleration


def test_idm_matches_hand_computation():
    p = driver_preset("conscientious")  # a_max 1, b 1.5, v0 25, z0 2, tau 1.5, approach below 100 m
    v, v_rel, gap = 10.0, -2.0, 40.0
    z_app = v_rel * v / (2 * math.sqrt(1.0 * 1.5))
    z_star = 2.0 + 1.5 * v - z_app
    expected = 1.0 * (1 - (v / 25.0) ** 4 - (z_star / gap) ** 2)
    assert idm_acceleration(p, v, v_rel, gap, True) == pytest.approx(expected, rel=1e-12)


def test_approach_term_only_below_threshold():
    p = driver_preset("distracted")
    far = idm_acceleration(p, 15.0, -10.0, p.approach_gap_m + 1, True)
    expected_far = 1.0 * (1 - (15 / 25) ** 4 - ((2 + 2.0 * 15) / (p.approach_gap_m + 1)) ** 2)
    assert far == pytest.approx(expected_far)
    near = idm_acceleration(p, 15.0, -10.0, p.approach_gap_m - 1, True)
    assert near < far - 1.0  # the approach term makes the driver brake


def test_free_road_without_lead_and_demand_clip():
    p = PRESETS["conscientious"]
    assert idm_acceleration(p, 5.0, 0.0, 1000.0, False) == pytest.approx(1 - (5 / 25) ** 4)
    assert idm_acceleration(p, 20.0, -20.0, 0.5, True) == -MAX_DEMANDED_DECEL_MPS2


def test_presets_and_overrides():
    assert PRESETS["distracted"].tau_s == 2.0 and PRESETS["distracted_50m"].approach_gap_m == 50.0
    assert PRESETS["conscientious"].approach_gap_m == 100.0
    assert driver_preset("distracted", tau_s=1.0).tau_s == 1.0
    with pytest.raises(ConfigError, match="unknown driver 'sleepy'"):
        driver_preset("sleepy")
