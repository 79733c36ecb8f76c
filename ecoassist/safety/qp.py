"""The filter's QP as CasADi Functions: T* = argmin ½(T − T_a)² s.t. the barrier rows and T_min ≤ T ≤ T_max.

Two Functions with the same inputs and outputs (the layout of the generated C, see IN_NAMES/OUT_NAMES):

- `closed_form`: one input, any number of rows a_i·T ≥ c_i. Exact: T* = clip(T_a, lo, hi) with
  [lo, hi] the rows' half-lines intersected with [T_min, T_max]; a T_a that already satisfies
  everything is returned bitwise (fmax/fmin return their argument). This is what the truck's filter
  runs, with or without the braking-distance row.
- `qp`: the general path (several inputs; also several rows), solved by CasADi's qrqp, whose
  generated C has no dependencies. For one input it must agree with the closed form; near a row
  whose coefficient vanishes (the braking row at zero closing speed) qrqp can fail and fall back,
  which is why one input always takes the closed form. The torque is scaled to
  acceleration units (T / (m r_w)) so that the rows and the bounds are O(1). A T_a that satisfies
  everything is the QP's solution, returned bitwise without the solver's rounding.

When no torque satisfies the rows within the bounds, both command the braking limit T_min and flag
the step infeasible. That is the exact-penalty (L1 slack) solution of the relaxed problem for rows
that bound T from above, and its slack — the rows' violation at T_min, in the rows' units (m/s² for
the ECBF row) — is reported.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ecoassist.safety.derivation import (
    ControlSystem,
    Ecbf,
    SafetyError,
    braking_barrier,
    car_following_system,
    check_gains,
    derive_ecbf,
    gap_barrier,
    stopping_barrier,
    vehicle_constants,
    with_actuator_pole,
    worst_case_lead,
)
from ecoassist.safety.design import BrakingRow, EcbfDesign
from ecoassist.vehicle.spec import ActuatorLag

IN_NAMES: tuple[str, ...] = (
    "gap_m", "speed_mps", "lead_speed_mps", "lead_accel_mps2", "mass_kg", "grade_rad",
    "torque_nm", "torque_min_nm", "torque_max_nm",
)
# a filter whose model has the actuator's lag reads the delivered torque (its observer's estimate) last
LAGGED_IN_NAMES: tuple[str, ...] = (*IN_NAMES, "delivered_torque_nm")
OUT_NAMES: tuple[str, ...] = ("torque_nm", "h_m", "bound_mps2", "infeasible", "slack")
N_IN, N_OUT = len(IN_NAMES), len(OUT_NAMES)
# qrqp's answer is accepted when it violates no row or bound by more than this (scaled units, m/s²).
QP_FEASIBILITY_TOL = 1e-7
QRQP_OPTIONS = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}


def filter_inputs(system: ControlSystem) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """(input vector [x; d; w; u_a; u_min; u_max; x_extra], u_a, u_min, u_max) as SX symbols (x_extra: the
    system's trailing actuator states, none without a lag)."""
    m = system.u.numel()
    ua, umin, umax = ca.SX.sym("u_a", m), ca.SX.sym("u_min", m), ca.SX.sym("u_max", m)
    k = system.n - system.n_extra
    parts = [system.x[:k] if system.n_extra else system.x, system.d, system.w, ua, umin, umax]
    if system.n_extra:
        parts.append(system.x[k:])
    return ca.vertcat(*parts), ua, umin, umax


def _finite(e):
    """1 when every entry is finite (NaN and ±inf compare false with inf); SX or MX."""
    return ca.mmin(ca.fabs(e) < ca.inf)


def _fail_closed(inp, system: ControlSystem, out):
    """The filter's outputs, or — when a state, disturbance, parameter, the proposal or the braking limit
    is not finite, or the upper bound is NaN — the braking limit T_min (0 if T_min itself is not finite)
    flagged infeasible with an infinite slack: an input the rows cannot be evaluated on must not pass
    the proposal through."""
    n, m = system.n - system.n_extra + system.d.numel() + system.w.numel(), system.u.numel()
    umin, umax = inp[n + m : n + 2 * m], inp[n + 2 * m : n + 3 * m]
    valid = ca.logic_and(_finite(inp[: n + 2 * m]), ca.mmin(umax == umax))
    if system.n_extra:
        valid = ca.logic_and(valid, _finite(inp[n + 3 * m :]))
    brake = ca.if_else(_finite(umin), umin, ca.DM.zeros(m))
    failed = ca.vertcat(brake, out[m], out[m + 1], 1.0, ca.inf)
    return ca.if_else(valid, out, failed)


def _row(r: Ecbf) -> tuple[ca.SX, ca.SX]:
    """(a, c) with the row written a·u ≥ c: a = L_g L_f^(r−1) h, c = −K_α η_b + margin − L_f^r h."""
    return r.lglf, r.bound - r.drift


def closed_form_function(rows: Ecbf | Sequence[Ecbf], name: str = "ecbf_closed_form") -> ca.Function:
    rows = (rows,) if isinstance(rows, Ecbf) else tuple(rows)
    s = rows[0].system
    if s.u.numel() != 1:
        raise SafetyError(f"the closed form covers one input; the system has {s.u.numel()} (use the QP)")
    inp, ua, umin, umax = filter_inputs(s)
    inf = ca.inf
    pairs = [_row(r) for r in rows]
    lo, hi, ok = umin, umax, 1
    for a, c in pairs:  # each row a·T ≥ c is a half-line (or, with a = 0, holds or not)
        lo = ca.fmax(lo, ca.if_else(a > 0, c / a, -inf))
        hi = ca.fmin(hi, ca.if_else(a < 0, c / a, inf))
        ok = ca.logic_and(ok, ca.logic_or(a != 0, c <= 0))
    ok = ca.logic_and(ok, lo <= hi)
    torque = ca.if_else(ok, ca.fmin(ca.fmax(ua, lo), hi), umin)
    slack = ca.if_else(ok, 0.0, _largest_violation(pairs, umin))
    out = _fail_closed(inp, s, ca.vertcat(torque, rows[0].h, rows[0].bound, 1 - ok, slack))
    return ca.Function(name, [inp], [out], ["in"], ["out"])


def _largest_violation(pairs: Sequence[tuple[ca.SX, ca.SX]], u: ca.SX) -> ca.SX:
    """max_i (c_i − a_i·u)⁺ over the rows a_i·u ≥ c_i: the slack an infeasible step reports."""
    return ca.mmax(ca.vertcat(*(ca.fmax(c - ca.mtimes(a, u), 0.0) for a, c in pairs)))


def fallback_function(rows: Sequence[Ecbf], name: str = "ecbf_fallback") -> ca.Function:
    """The infeasible step's outputs: T_min, the first row's h and bound, flag 1, the rows' largest violation."""
    s = rows[0].system
    inp, _, umin, _ = filter_inputs(s)
    out = ca.vertcat(umin, rows[0].h, rows[0].bound, 1.0, _largest_violation([_row(r) for r in rows], umin))
    return ca.Function(name, [inp], [out], ["in"], ["out"])


def qp_function(rows: Sequence[Ecbf], scale: ca.SX, name: str = "ecbf_qp") -> ca.Function:
    """The general path through qrqp; `scale` (an SX expression of w) converts u to O(1) units."""
    s = rows[0].system
    m, k = s.u.numel(), len(rows)
    inp_sx, ua, umin, umax = filter_inputs(s)
    pairs = [_row(r) for r in rows]
    a_rows = ca.vertcat(*(a for a, _ in pairs)) * scale  # rows in the scaled input
    c_rows = ca.vertcat(*(c for _, c in pairs))
    problem = ca.Function("ecbf_qp_data", [inp_sx], [a_rows, c_rows, ua, ua / scale, umin / scale, umax / scale, scale])
    fallback = fallback_function(rows, name + "_fallback")

    inp = ca.MX.sym("in", inp_sx.numel())
    a, c, u_a, ua_s, lo_s, hi_s, sc = problem(inp)
    # a row that the input cannot move and that holds anyway is dropped (qrqp fails on such rows)
    movable = ca.sum2(ca.fabs(a))
    lba = ca.if_else(ca.logic_and(movable == 0, c <= 0), -ca.inf, c)
    solver = ca.conic(name + "_qrqp", "qrqp", {"h": ca.Sparsity.dense(m, m), "a": ca.Sparsity.dense(k, m)},
                      QRQP_OPTIONS)
    # with one input the projection of a proposal beyond the bounds equals that of the bound it
    # exceeds; giving qrqp the clipped target keeps its numbers O(1) (a proposal of 1e6 N·m made it
    # report infeasibility, and the filter would have braked for nothing)
    target = ca.fmin(ca.fmax(ua_s, lo_s), hi_s) if m == 1 else ua_s
    u_s = solver(h=ca.DM.eye(m), g=-target, a=a, lba=lba, uba=ca.inf, lbx=lo_s, ubx=hi_s)["x"]

    def violation(u):
        return ca.mmax(ca.vertcat(0.0, c - ca.mtimes(a, u), lo_s - u, u - hi_s))

    torque = ca.if_else(violation(ua_s) <= 0, u_a, u_s * sc)  # a feasible T_a is the solution: pass it bitwise
    first = fallback(inp)  # the first row's h and bound, the same in both branches
    solved = ca.vertcat(torque, first[m], first[m + 1], 0.0, 0.0)
    out = _fail_closed(inp, s, ca.if_else(violation(u_s) <= QP_FEASIBILITY_TOL, solved, first))
    return ca.Function(name, [inp], [out], ["in"], ["out"])


# --- the truck's filter: a design on a vehicle -------------------------------------------------------


def modelled_lag_s(spec_or_params) -> tuple[float, float]:
    """(the lag the rows model, the engine's lag) of a VehicleSpec or TruckParameters: the safety-relevant
    release lag (ActuatorLag.safety_relevant; with brake blending, our FMUs' default, none) and
    the longer of its time constants plus its dead time (the stopping row's extra delay; the dead time is
    modelled there only)."""
    lag = getattr(spec_or_params, "torque_lag", None)
    if lag is None:  # TruckParameters: its engine's, as VehicleSpec reads it
        lag = ActuatorLag.of_engine(spec_or_params.engine)
    return (float(lag.safety_relevant.release_time_constant_s),
            float(max(lag.time_constant_s, lag.release_time_constant_s) + lag.dead_time_s))


def braking_limit_mps2(spec_or_params) -> float:
    """The service brakes' deceleration of a VehicleSpec or TruckParameters."""
    brakes = getattr(spec_or_params, "brakes", None)
    return brakes.max_deceleration_mps2 if brakes is not None else spec_or_params.brake_max_deceleration_mps2


@dataclass(frozen=True)
class FilterEquations:
    """An EcbfDesign on a vehicle: its rows, the CasADi Functions and the digest. Everything that fixes
    the filter's equations; the generated C embeds these numbers."""

    vehicle: tuple[tuple[str, float], ...]
    brake_decel_mps2: float  # the service brakes' deceleration (the vehicle's braking limit)
    design: EcbfDesign
    # the actuator lag the rows model (ActuatorLag.safety_relevant: how fast the delivered torque falls); 0: none
    torque_lag_s: float = 0.0
    # the engine's own lag (the longer of rising and falling, plus any dead time): at full braking the brakes
    # have nothing left to blend away the engine torque still decaying, so the stopping row brakes this much later
    engine_lag_s: float = 0.0

    @classmethod
    def of(cls, spec_or_params, design: EcbfDesign) -> FilterEquations:
        v = vehicle_constants(spec_or_params)
        return cls(tuple(sorted((k, float(x)) for k, x in v.items())), float(braking_limit_mps2(spec_or_params)),
                   design, *modelled_lag_s(spec_or_params))

    @property
    def lagged(self) -> bool:
        return self.torque_lag_s > 0.0

    @cached_property
    def paper_poles(self) -> tuple[float, ...]:
        """The poles the design's gains place (fastest first): the whole chain without a lag, its paper
        part with one (the actuator's pole comes last)."""
        return check_gains(self.design.gains, len(self.design.gains))

    @property
    def stopping_delay_s(self) -> float:
        """The stopping row's delay: the design's (one plant step), plus the engine's lag (a first-order lag
        delivers a step's braking impulse as if it came τ late; at full braking the brakes cannot blend the
        engine's decaying torque away)."""
        d = self.design.stopping
        return (d.delay_s if d is not None else 0.0) + max(self.torque_lag_s, self.engine_lag_s)

    @property
    def in_names(self) -> tuple[str, ...]:
        """The filter's inputs in order (the C API's in[])."""
        return LAGGED_IN_NAMES if self.lagged else IN_NAMES

    @property
    def vehicle_dict(self) -> dict[str, float]:
        return dict(self.vehicle)

    @cached_property
    def system(self) -> ControlSystem:
        return car_following_system(self.vehicle_dict, self.torque_lag_s)

    @cached_property
    def gap_row(self) -> Ecbf:
        """The paper's row, h = z − z0: derives and checks the model, the relative degree and the gains. With a
        lag the model has the delivered torque as a state: r = 3, the paper's poles and one at −1/τ."""
        d = self.design
        h = gap_barrier(self.system, d.z0_m)
        if not self.lagged:
            return derive_ecbf(self.system, h, d.gains, margin=d.margin_mps2)
        return derive_ecbf(self.system, h, with_actuator_pole(d.gains, self.torque_lag_s), margin=d.margin_mps2,
                           hold_disturbance=True)

    @cached_property
    def rows(self) -> tuple[Ecbf, ...]:
        """The gap row, then the braking-distance and stopping rows. These two are derived on the lag-free view
        (relative degree 1 in the commanded torque); with a lag, the stopping row's braking starts τ later
        (a first-order lag delivers the braking impulse of a step as if it came τ late, so the stopping
        distance it keeps covers the lag)."""
        d = self.design
        rows = [self.gap_row]
        base = self.system.base
        if d.braking is not None:
            hb = braking_barrier(base, d.z0_m, d.braking.decel_mps2)
            rows.append(derive_ecbf(base, hb, (d.braking.gain,)))
        if d.stopping is not None:
            if self.brake_decel_mps2 <= 0:
                raise SafetyError("the stopping row needs a vehicle with a positive braking limit")
            s = d.stopping
            hs = stopping_barrier(base, self.vehicle_dict, d.z0_m, self.brake_decel_mps2, s.lead_decel_mps2,
                                  self.stopping_delay_s, d.margin_mps2)
            rows.append(worst_case_lead(derive_ecbf(base, hs, (s.gain,)), s.lead_decel_mps2))
        return tuple(rows)

    @cached_property
    def closed_form(self) -> ca.Function:
        """The exact one-input solution over all rows."""
        return closed_form_function(self.rows)

    @cached_property
    def qp(self) -> ca.Function:
        """The qrqp path over all rows."""
        return qp_function(self.rows, self.system.w[0] * self.vehicle_dict["wheel_radius"])

    @cached_property
    def fallback(self) -> ca.Function:
        return fallback_function(self.rows, "ecbf_qp_fallback")

    @property
    def default_function(self) -> ca.Function:
        """What the filter runs: the closed form for one input (the truck), the QP for several."""
        return self.closed_form if self.system.u.numel() == 1 else self.qp

    def as_dict(self) -> dict:
        """The digest's record. The braking row's parameters appear whether it is on or not (its defaults
        when off), as they always have: the digests of recorded designs stay valid."""
        d, e = self.design, self.gap_row
        b, s = d.braking or BrakingRow(), d.stopping
        return {
            "vehicle": self.vehicle_dict, "z0_m": d.z0_m, "gains": list(e.gains),
            "poles": [-p for p in e.poles], "margin_mps2": d.margin_mps2, "braking_row": d.braking is not None,
            "braking_decel_mps2": b.decel_mps2, "braking_gain": b.gain,
            **({"stopping_row": True, "lead_decel_mps2": s.lead_decel_mps2,
                "brake_decel_mps2": self.brake_decel_mps2, "delay_s": s.delay_s,
                "stopping_gain": s.gain} if s is not None else {}),
            "relative_degree": e.relative_degree,
            **({"torque_lag_s": self.torque_lag_s} if self.lagged else {}),
            **({"engine_lag_s": self.engine_lag_s} if self.engine_lag_s > 0 else {}),
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()


def evaluate(f: ca.Function, inputs: np.ndarray) -> np.ndarray:
    """A CasADi filter Function over the rows of `inputs` (n × N_IN) -> n × N_OUT."""
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    return np.asarray(f.map(inputs.shape[0])(inputs.T)).T.reshape(inputs.shape[0], N_OUT)
