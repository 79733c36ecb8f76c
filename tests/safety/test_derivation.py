"""The ECBF derivation: what comes out of the symbolic model, and one clear error for each bad input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ecoassist.models.truck import vehicle_acceleration
from ecoassist.safety import (
    BrakingRow,
    EcbfDesign,
    EcbfFilter,
    SafetyError,
    StoppingRow,
    derive_ecbf,
    gains_from_poles,
    truck_ecbf,
)
from ecoassist.safety.derivation import (
    ControlSystem,
    car_following_system,
    check_gains,
    control_affine_split,
    gap_barrier,
    guarantee_coefficients,
    vehicle_constants,
)


@pytest.fixture(scope="module")
def vehicle(paper_params):
    return vehicle_constants(paper_params)


@pytest.fixture(scope="module")
def system(vehicle):
    return car_following_system(vehicle)


def test_relative_degree_two_and_the_lie_derivatives_of_eq_14_15(vehicle, paper_params):
    e = truck_ecbf(vehicle)
    assert e.relative_degree == 2
    assert e.gains == (0.8, 2.0)
    v = paper_params.vehicle
    rng = np.random.default_rng(0)
    for _ in range(20):
        z, vh, vl, al = rng.uniform(0, 100), rng.uniform(0, 25), rng.uniform(0, 25), rng.uniform(-4, 2)
        m, th = rng.uniform(5000, 10000), rng.uniform(-0.08, 0.08)
        h, eta, bound, drift, lglf = (np.asarray(o).ravel() for o in e.terms([z, vh, vl], al, [m, th]))
        f_r = 0.5 * v.air_density_kgpm3 * v.frontal_area_m2 * v.drag_coefficient * vh**2 + m * v.gravity_mps2 * (
            v.rolling_resistance * np.cos(th) + np.sin(th))
        np.testing.assert_allclose(eta, [z - 2.0, vl - vh], rtol=1e-14)  # eq. 14
        np.testing.assert_allclose(drift, f_r / m + al, rtol=1e-12)  # eq. 15 with T = 0
        np.testing.assert_allclose(lglf, -1.0 / (m * v.wheel_radius_m), rtol=1e-14)  # eq. 15, the T term
        np.testing.assert_allclose(bound, -0.8 * (z - 2.0) - 2.0 * (vl - vh), rtol=1e-12, atol=1e-12)  # eq. 16


def test_the_split_is_checked_not_assumed(system):
    f, g = control_affine_split(system)
    assert not ca.depends_on(g, system.u)
    assert ca.simplify(system.xdot - f - g * system.u).is_zero()


def test_gains_from_poles_and_the_guaranteed_set(vehicle):
    assert gains_from_poles([-0.5, -1.5]) == pytest.approx((0.75, 2.0))
    p = check_gains((0.8, 2.0), 2)
    assert p == pytest.approx((1 + np.sqrt(0.2), 1 - np.sqrt(0.2)))
    placed = truck_ecbf(vehicle, poles=[-p[0], -p[1]])
    assert placed.gains == pytest.approx((0.8, 2.0))
    np.testing.assert_allclose(guarantee_coefficients(p), [[1, 0], [p[0], 1]])
    e = truck_ecbf(vehicle)
    # h >= 0 and hdot + p1 h >= 0, with p1 the fastest pole
    assert e.in_guaranteed_set([12.0, 10.0, 0.0])  # h = 10, hdot = -10: -10 + 14.47 >= 0
    assert not e.in_guaranteed_set([8.0, 10.0, 0.0])  # h = 6: -10 + 8.7 < 0
    assert not e.in_guaranteed_set([1.9, 0.0, 5.0])  # h < 0
    assert e.in_guaranteed_set([2.0, 0.0, 0.0])


def test_third_order_poles_place_a_third_order_chain():
    assert gains_from_poles([-1, -2, -3]) == pytest.approx((6.0, 11.0, 6.0))
    assert check_gains((6.0, 11.0, 6.0), 3) == pytest.approx((3.0, 2.0, 1.0))


def test_repeated_real_poles_are_real():
    assert check_gains((1.0, 2.0), 2) == pytest.approx((1.0, 1.0))
    assert check_gains(gains_from_poles([-3, -3, -3]), 3) == pytest.approx((3.0, 3.0, 3.0), abs=1e-4)


# --- bad input: one clear error each ---------------------------------------------------------------


def test_a_model_that_is_not_control_affine(vehicle):
    """An engine map that saturates the torque inside the dynamics (tanh) is not control-affine."""
    base = car_following_system(vehicle)
    m, grade = base.w[0], base.w[1]
    t_sat = 2e4 * ca.tanh(base.u / 2e4)
    xdot = ca.vertcat(base.x[2] - base.x[1], vehicle_acceleration(base.x[1], t_sat, m, grade, vehicle), base.d)
    bad = ControlSystem(base.x, base.u, base.d, base.w, xdot, base.x_names, base.u_names, base.d_names, base.w_names)
    with pytest.raises(SafetyError, match=r"not control-affine in torque_nm: .*d\(speed_mps\)/dt"):
        derive_ecbf(bad, gap_barrier(bad), (0.8, 2.0))


def test_a_barrier_without_relative_degree(system):
    """h = v_l - 1 (the lead's speed): the torque never reaches it."""
    with pytest.raises(SafetyError, match=r"has no relative degree: L_g L_f\^i h ≡ 0 for i = 0 … 2"):
        derive_ecbf(system, system.x[2] - 1.0, (1.0,))


def test_gains_that_are_not_hurwitz(vehicle, spec):
    with pytest.raises(SafetyError, match=r"gains K_α = \(0\.8, -2\.0\) are not Hurwitz: F − G K_α has poles"):
        truck_ecbf(vehicle, gains=(0.8, -2.0))
    with pytest.raises(SafetyError, match="not Hurwitz"):
        EcbfFilter(spec, EcbfDesign(gains=(-0.8, 2.0)), backend="casadi")


def test_complex_poles_and_wrong_gain_counts_are_refused(vehicle):
    with pytest.raises(SafetyError, match="complex poles .* needs real negative poles"):
        truck_ecbf(vehicle, gains=(4.0, 1.0))
    with pytest.raises(SafetyError, match=r"K_α needs 2 entries \(the relative degree\)"):
        truck_ecbf(vehicle, gains=(1.0,))
    with pytest.raises(SafetyError, match="the relative degree is 2, so 2 poles are needed"):
        truck_ecbf(vehicle, poles=(-1.0,))


def test_a_disturbance_before_the_input_is_refused(system):
    """h = z - v_l^2: its first derivative already holds a_l, so the row would need da_l/dt."""
    with pytest.raises(SafetyError, match=r"lead_accel_mps2 appears in L_f\^1 h before the input"):
        derive_ecbf(system, system.x[0] - system.x[2] ** 2, (0.8, 2.0))


def test_the_design_and_the_backend_are_checked(spec):
    with pytest.raises(SafetyError, match="lead_accel must be 'radar' or 'worst_case'"):
        EcbfDesign(lead_accel="psychic")
    with pytest.raises(SafetyError, match="backend must be 'c' or 'casadi'"):
        EcbfFilter(spec, backend="fortran")
    with pytest.raises(SafetyError, match="z0 = -1.0 m"):
        EcbfDesign(z0_m=-1.0)
    with pytest.raises(SafetyError, match="worst_case_lead_decel must be positive"):
        EcbfDesign(worst_case_lead_decel_mps2=0.0)
    with pytest.raises(SafetyError, match="braking-distance row needs a positive deceleration"):
        BrakingRow(decel_mps2=-1.0)
    with pytest.raises(SafetyError, match="stopping row needs .* a delay >= 0"):
        StoppingRow(delay_s=-0.1)
