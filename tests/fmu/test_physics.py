"""Physics of the built-in truck FMU against hand figures from the paper's equations and the data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecoassist.models.engine import RPM_TO_RADPS

M, RW, CD, A, RHO, F, G = 7500.0, 0.498, 0.08, 7.71, 1.225, 0.015, 9.81
RATIOS = np.array([11.706, 8.20, 6.06, 4.49, 3.32, 2.46, 1.82, 1.35, 1.00, 0.74]) * 4.33
ETA = 0.92
FULL_LOAD = np.loadtxt("models/data/engine/vecto_generic_175kW_fullload.csv", delimiter=",", skiprows=1)


def drive_to(plant, speed, gear, torque=4000.0):
    """Accelerate, shifting up from 1st at 1500 rpm, until `speed` in `gear` (paper set: C_d 0.08, so the
    governor caps each gear at e.g. 5.2 m/s in 3rd, 9.4 m/s in 5th, 17 m/s in 7th)."""
    o = plant.reset(vehicle_mass=M)
    g = 1
    while o.vehicle_speed < speed:
        if g < gear and o.engine_speed > 1500 * RPM_TO_RADPS and not o.shift_in_progress:
            g += 1
        o = plant.step(torque, g)
        assert plant.time < 120
    while o.shift_in_progress or o.gear != gear:
        o = plant.step(torque, gear)
    return o


def resistance(v, grade=0.0):
    return 0.5 * RHO * A * CD * v**2 + M * G * F * math.cos(grade) + M * G * math.sin(grade)


def test_coast_down_deceleration_equals_resistance_over_mass(plant):
    drive_to(plant, 12.0, 6)
    v0 = plant.outputs.vehicle_speed
    o = plant.step(0.0, 6)  # zero wheel torque: only F_r acts
    assert o.wheel_torque == 0.0 and o.engine_torque == 0.0
    v_mid = 0.5 * (v0 + o.vehicle_speed)
    assert o.vehicle_acceleration == pytest.approx(-resistance(v_mid) / M, rel=1e-5)


def test_idle_fuel_is_0_141_gps(plant):
    o = plant.reset(vehicle_mass=M)
    for _ in range(5):
        o = plant.step(0.0, 1)
    assert o.vehicle_speed == 0.0
    assert o.engine_speed == pytest.approx(600 * RPM_TO_RADPS)
    assert o.fuel_rate == pytest.approx(508 / 3600, abs=1e-12)  # VECTO map: 508 g/h at (600 rpm, 0 N·m)
    assert round(o.fuel_rate, 3) == 0.141


def test_fuel_is_cut_while_motoring(plant):
    drive_to(plant, 14.0, 7)
    o = plant.step(-3000.0, 7)
    omega_rpm = o.engine_speed / RPM_TO_RADPS
    drag = np.interp(omega_rpm, FULL_LOAD[:, 0], FULL_LOAD[:, 2])
    assert o.fuel_rate == 0.0
    assert o.engine_torque == pytest.approx(drag)
    # the brakes supply the rest of the request
    assert o.wheel_torque == pytest.approx(-3000.0)


def test_shift_interrupts_traction_for_the_shift_time(plant):
    drive_to(plant, 4.0, 3)
    accel, flags = [], []
    for _ in range(15):
        o = plant.step(3000.0, 4)
        accel.append(o.vehicle_acceleration)
        flags.append(o.shift_in_progress)
        if o.shift_in_progress:
            assert o.wheel_torque == 0.0 and o.engine_torque == 0.0
    coasting = next(k for k, a in enumerate(accel) if a > 0)
    assert coasting * 0.1 == pytest.approx(1.0)  # shift_time of the paper set: 10 steps without traction
    assert flags[: coasting - 1] == [True] * (coasting - 1) and not flags[coasting - 1]  # flag clears at its end
    assert o.gear == 4 and o.wheel_torque == pytest.approx(3000.0)


def test_a_gear_that_would_overspeed_is_refused_and_flagged(plant):
    drive_to(plant, 8.0, 5)
    o = plant.step(1000.0, 1)  # 8 m/s in 1st would be ~7800 rpm
    assert o.gear == 5 and o.gear_refused and not o.shift_in_progress
    o = plant.step(1000.0, 5)
    assert not o.gear_refused


def test_an_upshift_that_would_lug_is_refused(plant):
    o = plant.reset(vehicle_mass=M)
    o = plant.step(0.0, 8)  # 8th gear at standstill
    assert o.gear == 1 and o.gear_refused


def test_max_traction_in_first_gear_matches_full_load_curve(plant):
    o = plant.reset(vehicle_mass=M)
    while o.engine_speed < 1300 * RPM_TO_RADPS:
        o = plant.step(1e6, 1)
    rpm = o.engine_speed / RPM_TO_RADPS
    assert 1200 <= rpm <= 1600  # on the flat top of the curve
    expected = 956.0 * RATIOS[0] * ETA  # 956 N·m x 11.706 x 4.33 x 0.92 = 44,580 N·m
    assert o.engine_torque == pytest.approx(956.0)
    assert o.wheel_torque == pytest.approx(expected, rel=1e-12)
    assert o.engine_max_torque == pytest.approx(np.interp(rpm, FULL_LOAD[:, 0], FULL_LOAD[:, 1]))


def test_no_rolling_backwards_at_standstill_uphill(plant):
    plant.reset(vehicle_mass=M)
    for _ in range(20):
        o = plant.step(0.0, 1, 0.05)  # 5 % uphill, no torque
    assert o.vehicle_speed == 0.0 and o.distance == 0.0


def test_brake_limit(plant):
    drive_to(plant, 8.0, 5)
    o = plant.step(-1e6, 5)
    assert o.wheel_torque == pytest.approx(-M * 5.0 * RW + o.engine_torque * RATIOS[4] / ETA)


def stop_in(plant, gear):
    """Drive into `gear` (clutch locked), then brake to a standstill holding it."""
    o = drive_to(plant, RATIOS_LOCK_SPEED[gear - 1] * 1.3, gear)
    while o.vehicle_speed > 0.0:
        v0 = o.vehicle_speed
        o = plant.step(-20000.0, gear)
        assert o.vehicle_speed < v0 or o.vehicle_speed == 0.0  # braking works with the clutch open too
    return o


RATIOS_LOCK_SPEED = 600 * RPM_TO_RADPS * RW / RATIOS  # speed below which each gear's clutch slips


def test_launch_gear_max_is_a_derived_parameter(truck_fmu):
    from fmpy import read_model_description

    var = {v.name: v for v in read_model_description(str(truck_fmu)).modelVariables}["launch_gear_max"]
    assert var.causality == "parameter" and var.type == "Integer" and int(var.start) == 4


def test_no_launch_in_a_gear_above_the_launch_gear(plant):
    """Stopped in 7th, the clutch stays open: full traction moves nothing and costs idle fuel; downshifts
    are accepted one at a time, and the truck launches once 4th (launch_gear_max) is engaged."""
    o = stop_in(plant, 7)
    assert o.gear == 7
    for _ in range(10):
        o = plant.step(1e6, 7)
    assert o.vehicle_speed == 0.0 and o.wheel_torque == 0.0 and o.engine_torque == 0.0
    assert o.fuel_rate == pytest.approx(508 / 3600, abs=1e-12)
    for gear in (6, 5):
        o = plant.step(1e6, gear)
        assert o.gear == gear and not o.gear_refused
        while o.shift_in_progress:
            o = plant.step(1e6, gear)
        o = plant.step(1e6, gear)
        assert o.vehicle_speed == 0.0 and o.wheel_torque == 0.0
    o = plant.step(1e6, 4)
    while o.shift_in_progress:
        o = plant.step(1e6, 4)
    o = plant.step(1e6, 4)
    assert o.vehicle_speed > 0.0
    assert o.wheel_torque == pytest.approx(np.interp(600, FULL_LOAD[:, 0], FULL_LOAD[:, 1]) * RATIOS[3] * ETA)


def test_a_slipping_gear_above_the_launch_gear_is_refused_and_flagged(plant):
    o = stop_in(plant, 3)
    o = plant.step(1e6, 6)  # an upshift into a gear whose clutch would slip: never a launch gear
    assert o.gear == 3 and o.gear_refused and o.vehicle_speed > 0.0  # 3rd launches meanwhile


def test_the_clutch_opens_when_slowing_below_the_lock_speed_in_a_high_gear(plant):
    o = drive_to(plant, RATIOS_LOCK_SPEED[5] + 0.3, 6)
    while o.engine_speed > 600 * RPM_TO_RADPS:
        o = plant.step(-3000.0, 6)
    o = plant.step(1e6, 6)  # below 6th's lock speed: traction request, no traction
    assert o.wheel_torque == 0.0 and o.vehicle_acceleration < 0.0
