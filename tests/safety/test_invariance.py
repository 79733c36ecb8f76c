"""Forward invariance under arbitrary nominal torques (property-based), on the nominal model.

Each example: a random initial state inside the set where the guarantee holds (h >= 0 and
ḣ + p1 h >= 0), a random lead acceleration profile (piecewise constant, known to the filter) and a
random sequence of proposed torques (any value, held for random times). The filter runs every 0.1 s
and the torque is held while the model is integrated with RK4 at 25 ms, as in the plant.

- With braking authority to spare, h stays >= -H_TOL_M everywhere: the ECBF's guarantee, up to the
  sampling. Measured over 1500 runs drawn like these: min h = +3e-5 m, never negative (the held
  torque brakes at the rate required at the step's start, and along an approach that rate falls).
- With the truck's real brakes, the same holds up to the first step the filter flags infeasible (beyond
  it the ECBF promises nothing; the feasibility map shows where that happens).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecoassist.world.car_following import WorldState

H_TOL_M = 1e-3
DT, SUBSTEPS, N_STEPS = 0.1, 4, 150
MAX_CLOSING_MPS = 30.0
# "to spare": with ḣ + p1 h >= 0 and closing <= c_max the row never asks for more than p1 c_max (43 m/s²)
AMPLE_DECEL_MPS2 = 200.0


def simulate(filt, spec, z, vh, vl, mass, grade, torques, lead_accels, brake_nm):
    """(min h before the first infeasible step, index of that step or None)."""
    s = WorldState(mass=mass, grade=grade)
    r_w, h = spec.wheel_radius_m, DT / SUBSTEPS
    h_min, first_infeasible = z - 2.0, None

    def rates(v, torque, a_l, v_l):
        return v_l - v, torque / (r_w * mass) - spec.resistance(v, mass, grade) / mass

    for k in range(N_STEPS):
        a_l = lead_accels[k] if vl > 0 else 0.0
        s.gap, s.speed, s.lead_speed, s.lead_accel_est = z, vh, vl, a_l
        o = filt.project(s, torques[k], -brake_nm, spec.max_traction_nm(vh, 1))
        if o.infeasible and first_infeasible is None:
            first_infeasible = k
        for _ in range(SUBSTEPS):  # RK4 on (z, v_h); the lead's speed is exact (constant acceleration)
            vl_mid, vl_end = max(vl + 0.5 * h * a_l, 0.0), max(vl + h * a_l, 0.0)
            k1 = rates(vh, o.torque_nm, a_l, vl)
            k2 = rates(vh + 0.5 * h * k1[1], o.torque_nm, a_l, vl_mid)
            k3 = rates(vh + 0.5 * h * k2[1], o.torque_nm, a_l, vl_mid)
            k4 = rates(vh + h * k3[1], o.torque_nm, a_l, vl_end)
            z += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            vh = max(vh + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), 0.0)  # no rolling backwards
            vl = vl_end
            if first_infeasible is None:
                h_min = min(h_min, z - 2.0)
    return h_min, first_infeasible


def _held(values: list[float], hold: int) -> list[float]:
    return [v for v in values for _ in range(hold)][:N_STEPS]


@st.composite
def examples(draw):
    h0 = draw(st.one_of(st.floats(0.0, 3.0), st.floats(0.0, 80.0)))
    closing_frac = draw(st.one_of(st.just(1.0), st.floats(-0.3, 1.0)))  # 1: on the guarantee's edge
    vl = draw(st.floats(0.0, 20.0))
    mass = draw(st.floats(5000.0, 10000.0))
    grade = draw(st.floats(-0.05, 0.05))
    hold = draw(st.integers(1, 30))
    torques = draw(st.lists(st.floats(-3e4, 6e4), min_size=N_STEPS // hold + 1, max_size=N_STEPS // hold + 1))
    accels = draw(st.lists(st.floats(-3.0, 1.5), min_size=N_STEPS // 10 + 1, max_size=N_STEPS // 10 + 1))
    return h0, closing_frac, vl, mass, grade, _held(torques, hold), _held(accels, 10)


def _initial(ecbf, h0, closing_frac, vl):
    # ḣ + p1 h = (1 - frac) p1 h >= 0; closing speeds beyond 30 m/s are outside any truck's envelope
    closing = min(closing_frac * ecbf.fastest_pole * h0, MAX_CLOSING_MPS)
    vh = max(vl + closing, 0.0)
    vl = vh - closing if vh == 0.0 else vl
    assert ecbf.in_guaranteed_set(2.0 + h0, vh, vl, tol=1e-9)
    return vh, vl


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(examples())
def test_h_stays_nonnegative_with_braking_authority_to_spare(ecbf_c, spec, ex):
    h0, frac, vl, mass, grade, torques, accels = ex
    vh, vl = _initial(ecbf_c, h0, frac, vl)
    h_min, infeasible = simulate(ecbf_c, spec, 2.0 + h0, vh, vl, mass, grade, torques, accels,
                                 brake_nm=mass * AMPLE_DECEL_MPS2 * spec.wheel_radius_m)
    assert infeasible is None
    assert h_min >= -H_TOL_M


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(examples())
def test_h_stays_nonnegative_while_the_brakes_suffice(ecbf_c, spec, ex):
    h0, frac, vl, mass, grade, torques, accels = ex
    vh, vl = _initial(ecbf_c, h0, frac, vl)
    h_min, _ = simulate(ecbf_c, spec, 2.0 + h0, vh, vl, mass, grade, torques, accels,
                        brake_nm=spec.brake_limit_nm(mass))
    assert h_min >= -H_TOL_M or math.isnan(h_min)


def test_the_margin_measured_on_the_guarantee_edge(ecbf_c, spec):
    """Starting exactly on ḣ + p1 h = 0 with full traction requested: the worst case for sampling."""
    rng = np.random.default_rng(5)
    worst = np.inf
    for _ in range(40):
        h0, vl, mass = rng.uniform(0.0, 30.0), rng.uniform(0.0, 15.0), rng.uniform(5000.0, 10000.0)
        vh, vl = _initial(ecbf_c, h0, 1.0, vl)
        h_min, _ = simulate(ecbf_c, spec, 2.0 + h0, vh, vl, mass, 0.0, [6e4] * N_STEPS, [0.0] * N_STEPS,
                            brake_nm=mass * AMPLE_DECEL_MPS2 * spec.wheel_radius_m)
        worst = min(worst, h_min)
    assert worst >= -1e-6
