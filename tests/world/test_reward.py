from __future__ import annotations

import numpy as np
import pytest

from ecoassist.world.reward import (
    PowerReserveModel,
    RewardConfig,
    RewardScales,
    RewardTerms,
    fit_logistic,
    logistic_a_req,
    mean_terms,
    power_reserve_reward,
    reward_terms,
)


def test_reward_terms_on_constructed_values():
    scales = RewardScales(RewardConfig(), fuel_norm_gps=10.0, torque_norm_nm=40000.0)
    t = reward_terms(scales, accel=0.5, accel_demand=1.0, fuel_rate=5.0, torque_change=4000.0, gear_change=1,
                     p_res=50e3, p_req=100e3)
    assert t.accel == pytest.approx(0.65 * 0.1**0.5)
    assert t.fuel == pytest.approx(0.2 * 0.1**0.5)
    assert t.torque == pytest.approx(0.05 * 0.1**0.1)
    assert t.gear == pytest.approx(0.05 * 0.1)
    assert t.power_reserve == pytest.approx(0.05 * 0.1**0.5)
    assert t.total == pytest.approx(t.accel + t.fuel + t.torque + t.gear + t.power_reserve)
    perfect = reward_terms(scales, accel=1.0, accel_demand=1.0, fuel_rate=0.0, torque_change=0.0, gear_change=0,
                           p_res=1.0, p_req=1.0)
    assert perfect.total == pytest.approx(1.0)  # the weights sum to one


def test_scales_take_the_open_normalizers_from_the_vehicle():
    class Truck:  # the two maxima RewardScales reads off a VehicleSpec
        max_fuel_rate_gps = 12.0

        def max_traction_nm(self, speed: float, gear: int) -> float:
            return 30000.0 + speed + gear

    open_ = RewardScales.for_vehicle(RewardConfig(), Truck())
    assert (open_.fuel_norm_gps, open_.torque_norm_nm) == (12.0, 30001.0)  # 1st gear from standstill
    stated = RewardScales.for_vehicle(RewardConfig(fuel_norm_gps=5.0, torque_norm_nm=9.0), Truck())
    assert (stated.fuel_norm_gps, stated.torque_norm_nm) == (5.0, 9.0)


def test_mean_terms_is_each_terms_mean():
    a, b = RewardTerms(0.5, 0.1, 0.0, 0.05, 0.05), RewardTerms(0.3, 0.2, 0.04, 0.0, 0.01)
    m = mean_terms([a, b])
    assert m == pytest.approx(RewardTerms(0.4, 0.15, 0.02, 0.025, 0.03))
    assert m.total == pytest.approx((a.total + b.total) / 2)
    assert mean_terms([a]) == a


def test_power_reserve_cases():
    assert power_reserve_reward(0.05, 2.0, 1.0) == 0.05
    assert power_reserve_reward(0.05, 0.0, 0.0) == 0.05  # standstill: nothing required
    assert power_reserve_reward(0.05, 0.0, 1.0) == pytest.approx(0.005)


def test_logistic_fit_recovers_parameters():
    v = np.linspace(0.5, 25, 25)
    k = (1.6, 0.3, 0.85)
    a = logistic_a_req(v, *k)
    fit = fit_logistic(v, a)
    assert np.allclose(logistic_a_req(v, *fit), a, atol=1e-6)


def test_power_reserve_model_fits_the_90_percent_quantile():
    rng = np.random.default_rng(0)
    model = PowerReserveModel(quantile=0.9, min_count=50)
    true = (1.2, 0.2, 0.9)
    for _ in range(60000):
        v = rng.uniform(0, 25)
        # demands uniform in [-1, 2 q90(v) + 1]... constructed so the 90 % quantile is a_req(v)
        q = float(logistic_a_req(v, *true))
        lo = q - 0.9 * 2.0
        model.observe(v, lo + rng.uniform(0, 2.0))
    speeds, q = model.bin_quantiles()
    assert np.allclose(q, logistic_a_req(speeds, *true), atol=0.05)
    model.refit()
    assert np.allclose([model.a_req(s) for s in speeds], logistic_a_req(speeds, *true), atol=0.05)
    state = model.state_dict()
    other = PowerReserveModel()
    other.load_state_dict(state)
    assert other.k == model.k and (other.counts == model.counts).all()
