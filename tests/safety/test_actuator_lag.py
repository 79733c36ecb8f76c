"""The lag-aware ECBF (issue 16): with a release lag in the spec, the derivation runs on the model with the
delivered torque as a state and finds relative degree 3; its gains are the paper's poles and −1/τ; the
generated C equals the CasADi reference; and on a plant whose torque falls with that lag the lag-aware
filter keeps h ≥ 0 where the lag-free one does not. A spec without a release lag keeps the paper's filter."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ecoassist.safety.derivation import car_following_system, check_gains, derive_ecbf, gap_barrier
from ecoassist.safety.design import PAPER_ECBF, EcbfDesign, StoppingRow
from ecoassist.safety.filter import EcbfFilter, back_to_back
from ecoassist.safety.qp import IN_NAMES, LAGGED_IN_NAMES, FilterEquations
from ecoassist.vehicle.spec import ActuatorLag, VehicleSpec
from ecoassist.world.car_following import WorldState

TAU = 0.5
LEAD_DECEL = 3.0
GAP0 = 25.0


@pytest.fixture(scope="module")
def specs(paper_params):
    plain = VehicleSpec.from_parameters(paper_params)
    return plain, replace(plain, torque_lag=ActuatorLag(TAU, TAU))


def test_the_lagged_model_has_relative_degree_three_and_the_actuator_pole(specs):
    plain, lagged = specs
    eq = FilterEquations.of(lagged, PAPER_ECBF)
    assert eq.lagged and eq.in_names == LAGGED_IN_NAMES
    row = eq.gap_row
    assert row.relative_degree == 3
    paper = check_gains(PAPER_ECBF.gains, 2)
    assert sorted(row.poles) == pytest.approx(sorted([*paper, 1 / TAU]))
    # the lag-free model keeps the paper's row
    assert FilterEquations.of(plain, PAPER_ECBF).gap_row.relative_degree == 2
    assert FilterEquations.of(plain, PAPER_ECBF).in_names == IN_NAMES
    # without holding the lead's acceleration the derivation refuses (it appears in h'')
    system = car_following_system(eq.vehicle_dict, TAU)
    with pytest.raises(Exception, match="appears in L_f"):
        derive_ecbf(system, gap_barrier(system), (1.0, 2.0, 3.0))


def test_a_lag_that_only_slows_rising_torque_keeps_the_paper_row(specs):
    """oem_demo's brakes blend released torque away at once: its engine lag only makes the truck slower, so
    the gap row is the paper's; only at full braking, where the brakes have nothing left to blend with, does
    the engine's decaying torque delay the deceleration: the stopping row brakes τ later."""
    plain, _ = specs
    design = EcbfDesign(stopping=StoppingRow(8.0, 0.1))
    rising_only = FilterEquations.of(replace(plain, torque_lag=ActuatorLag(time_constant_s=0.3)), design)
    lag_free = FilterEquations.of(plain, design)
    assert not rising_only.lagged and rising_only.in_names == IN_NAMES
    assert rising_only.stopping_delay_s == pytest.approx(0.4) and lag_free.stopping_delay_s == pytest.approx(0.1)
    x = np.array([[30.0, 15.0, 15.0, 0.0, 7500.0, 0.0, 3000.0, -2e4, 1e4]])
    gap_only = [FilterEquations.of(s, PAPER_ECBF).closed_form(x.T) for s in (plain, replace(
        plain, torque_lag=ActuatorLag(time_constant_s=0.3)))]
    assert np.array_equal(np.asarray(gap_only[0]), np.asarray(gap_only[1]))


def test_generated_c_equals_casadi_for_a_lagged_design(specs, tmp_path):
    design = EcbfDesign(margin_mps2=0.1, stopping=StoppingRow(8.0, 0.1))
    out = back_to_back(specs[1], n_states=2000, design=design)
    assert out["max_rel_error_c_vs_casadi"] < 1e-9 and out["infeasible_flags_equal"]
    assert 0.05 < out["share_intervened"] < 0.95  # the states exercise the rows


def _min_gap(filt: EcbfFilter, spec: VehicleSpec, tau: float) -> float:
    """A lead braking at LEAD_DECEL from 20 m/s, GAP0 ahead, while the driver asks +0.5 m/s²; the plant delivers
    the applied torque through a symmetric first-order lag τ (no brake blending)."""
    dt, m = 0.1, spec.mass_kg
    z, v, vl, delivered = GAP0, 20.0, 20.0, spec.wheel_torque_for(0.5, 20.0, m, 0.0)
    lag = ActuatorLag(tau, tau)
    lo = -spec.brake_limit_nm(m)
    gaps = []
    for k in range(200):
        al = -LEAD_DECEL if vl > 0 else 0.0
        state = WorldState(step=k, speed=v, mass=m, gap=z, lead_speed=vl, lead_accel_est=al)
        if k == 0:
            filt._delivered = delivered  # the observer starts where the plant is
        proposal = spec.wheel_torque_for(0.5, v, m, 0.0)
        applied = filt.project(state, proposal, lo, 1e5).torque_nm
        if k == 0 and filt._lag is not None:
            filt._delivered = lag.follow(delivered, applied, dt)
        acting = lag.mean_over(delivered, applied, dt)
        delivered = lag.follow(delivered, applied, dt)
        a = (acting / spec.wheel_radius_m - spec.resistance(v, m, 0.0)) / m
        v_new = max(v + a * dt, 0.0)
        vl_new = max(vl + al * dt, 0.0)
        z += 0.5 * ((vl - v) + (vl_new - v_new)) * dt
        v, vl = v_new, vl_new
        gaps.append(z)
    return min(gaps)


def test_on_a_lagging_plant_the_lag_aware_filter_keeps_the_gap(specs):
    plain, lagged = specs
    z0 = PAPER_ECBF.z0_m
    unaware = _min_gap(EcbfFilter(plain, PAPER_ECBF, backend="casadi"), plain, TAU)
    aware = _min_gap(EcbfFilter(lagged, PAPER_ECBF, backend="casadi"), lagged, TAU)
    print(f"\nmin gap: lag-free filter {unaware:.3f} m, lag-aware {aware:.3f} m (z0 = {z0} m)")
    assert unaware < z0 - 0.2
    assert aware >= z0 - 0.01
    assert math.isfinite(aware) and np.isfinite(unaware)


def test_the_lagged_row_matches_its_hand_derivation_and_its_guaranteed_set(specs):
    from ecoassist.pipelines.ecbf_stage import hand_derivation
    from ecoassist.safety.codegen import reference_states

    plain, lagged = specs
    x = reference_states(lagged, 3000, 1, lagged=True)
    c = EcbfFilter(lagged, PAPER_ECBF).evaluate_inputs(x)[:, 0]
    hand = hand_derivation(x, lagged, PAPER_ECBF, TAU)
    assert np.max(np.abs(c - hand) / np.maximum(np.abs(hand), 1.0)) < 1e-9
    # the paper's set, and the paper's row holding at the delivered torque
    filt = EcbfFilter(lagged, PAPER_ECBF, backend="casadi")
    assert filt.fastest_pole == pytest.approx(EcbfFilter(plain, PAPER_ECBF, backend="casadi").fastest_pole)
    m = lagged.mass_kg
    coast = lagged.wheel_torque_for(0.0, 15.0, m, 0.0)
    assert filt.in_guaranteed_set(3.0, 15.0, 15.0, delivered_torque=coast, mass=m)
    assert not filt.in_guaranteed_set(3.0, 15.0, 15.0, delivered_torque=coast + 3 * m * lagged.wheel_radius_m,
                                      mass=m)  # accelerating at 3 m/s² more towards it: ν_2 < 0


def test_the_feasibility_map_follows_the_lagged_design(specs, tmp_path):
    """The lagged filter's map: asked with the actuator holding the speed, its stopping row braking τ later —
    so no state is feasible for it that is not for the lag-free one."""
    from ecoassist.safety import feasibility_map
    from ecoassist.safety.feasibility import Envelope

    env = Envelope(n_gap=30, n_closing=12, n_speed=8, masses_kg=(7500.0,), grades_rad=(0.0,), lead_accels_mps2=(0.0,))
    design = EcbfDesign(stopping=StoppingRow(8.0, 0.1))
    free, lagged = (feasibility_map(s, tmp_path / s.name, design, env, backend="casadi", figures=False)["summary"]
                    for s in (specs[0], replace(specs[1], name="lagged")))
    key = "infeasible share (a_l = 0 m/s²)"
    assert lagged[key] > free[key] > 0
    assert "delay 0.6 s" in lagged["stopping row"] and "delay 0.1 s" in free["stopping row"]
    assert lagged["gains K_alpha"] == "1.6, 4.8, 4"  # (s + 0.553)(s + 1.447)(s + 2)
