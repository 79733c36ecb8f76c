"""The ECBF, derived from the symbolic truck model (paper section 3, eq. 5-16).

Car following: x = (z, v_h, v_l), input u = T (wheel torque), measured disturbance d = a_l (the
lead's acceleration), runtime parameters w = (m, θ):

    ż = v_l − v_h,   v̇_h = vehicle_acceleration(v_h, T, m, θ)   (models/truck.py),   v̇_l = a_l.

Nothing about the barrier is assumed: the control-affine split ẋ = f(x) + g(x) u is checked
(∂ẋ/∂u must not depend on u), the relative degree r of h comes out of the Lie derivatives
(L_g L_f^i h ≡ 0 symbolically for i < r − 1, L_g L_f^(r−1) h ≢ 0), and the ECBF row is

    L_f^r h + L_g L_f^(r−1) h · u ≥ −K_α η_b,   η_b = (h, ḣ, …, h^(r−1))

(the paper writes η_b up to h^r; K_α has r entries, so the chain state is h … h^(r−1)). For
h = z − z0 this gives r = 2 and eq. 14-16.

With an actuator lag (`car_following_system(..., torque_lag_s=τ)`) the delivered wheel torque T_d is a
fourth state, Ṫ_d = (T − T_d)/τ, the commanded T entering through it: the same derivation then finds
r = 3 for h = z − z0. The lead's acceleration appears in L_f^2 h there; it is held constant over the
step (its derivative, the lead's jerk, is not modelled: `derive_ecbf(..., hold_disturbance=True)`).

The disturbance is held constant over the Lie derivatives: it may appear in L_f^r h only (where it
enters like the input); if it appeared earlier, the row would need its time derivative, and
`derive_ecbf` refuses.

Guarantee (Nguyen & Sreenath 2016): with F − G K_α Hurwitz with real poles −p_1 … −p_r (p_1 the
largest), factor the chain as ν_0 = h, ν_i = ν̇_(i−1) + p_i ν_(i−1). The row is ν̇_(r−1) + p_r ν_(r−1) ≥ 0,
so h(x(t)) ≥ 0 for all t when, at t = 0, ν_i(x0) ≥ 0 for i = 0 … r−1 — for r = 2: h(x0) ≥ 0 and
ḣ(x0) + p_1 h(x0) ≥ 0 — and the row stays feasible within the actuator limits along the way (braking
authority: see feasibility.py). Taking p_1 as the fastest pole gives the largest such set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import casadi as ca
import numpy as np

from ecoassist.models.truck import vehicle_acceleration
from ecoassist.safety.design import DEFAULT_GAINS, DEFAULT_Z0_M, SafetyError

# The keys of models.truck's parameter dict that the longitudinal equation reads.
VEHICLE_KEYS = ("frontal_area", "drag_coefficient", "air_density", "rolling_resistance", "wheel_radius", "gravity")


@dataclass(frozen=True)
class ControlSystem:
    """ẋ = xdot(x, u, d, w) in CasADi SX: states, inputs, measured disturbances, runtime parameters."""

    x: ca.SX
    u: ca.SX
    d: ca.SX
    w: ca.SX
    xdot: ca.SX
    x_names: tuple[str, ...]
    u_names: tuple[str, ...]
    d_names: tuple[str, ...]
    w_names: tuple[str, ...]
    # trailing states that the filter's inputs carry after the paper's layout (the actuator's state),
    # so that a lag-free filter's inputs stay as they were
    n_extra: int = 0

    @property
    def n(self) -> int:
        return int(self.x.numel())

    @property
    def base(self) -> ControlSystem:
        """The lag-free view on the same symbols: x = (z, v_h, v_l), the commanded torque delivered at once.
        Rows derived on it use only symbols the extended system's filter has as inputs."""
        if self.n_extra == 0:
            return self
        k = self.n - self.n_extra
        a = ca.substitute(self.xdot[1], self.x[k:], self.u)  # the delivered torque is the commanded one
        xdot = ca.vertcat(self.xdot[0], a, self.xdot[2])
        return ControlSystem(self.x[:k], self.u, self.d, self.w, xdot, self.x_names[:k], self.u_names, self.d_names,
                             self.w_names)


def vehicle_constants(spec_or_params) -> dict[str, float]:
    """The nominal longitudinal constants (models.truck's parameter names) of a VehicleSpec or TruckParameters."""
    if hasattr(spec_or_params, "vehicle"):  # TruckParameters
        v = spec_or_params.vehicle
        return {
            "frontal_area": v.frontal_area_m2, "drag_coefficient": v.drag_coefficient,
            "air_density": v.air_density_kgpm3, "rolling_resistance": v.rolling_resistance,
            "wheel_radius": v.wheel_radius_m, "gravity": v.gravity_mps2,
        }
    s = spec_or_params
    return {
        "frontal_area": s.frontal_area_m2, "drag_coefficient": s.drag_coefficient, "air_density": s.air_density_kgpm3,
        "rolling_resistance": s.rolling_resistance, "wheel_radius": s.wheel_radius_m, "gravity": s.gravity_mps2,
    }


def car_following_system(vehicle: Mapping[str, float | ca.SX], torque_lag_s: float = 0.0) -> ControlSystem:
    """The paper's eq. 8 with the truck's longitudinal equation taken from models/truck.py; with a lag τ > 0
    the delivered torque T_d is a state following the commanded T, Ṫ_d = (T − T_d)/τ."""
    z, v_h, v_l = ca.SX.sym("z"), ca.SX.sym("v_h"), ca.SX.sym("v_l")
    torque, a_l = ca.SX.sym("T"), ca.SX.sym("a_l")
    mass, grade = ca.SX.sym("m"), ca.SX.sym("grade")
    if torque_lag_s < 0:
        raise SafetyError(f"torque lag {torque_lag_s} s: cannot be negative")
    if torque_lag_s == 0:
        xdot = ca.vertcat(v_l - v_h, vehicle_acceleration(v_h, torque, mass, grade, dict(vehicle)), a_l)
        return ControlSystem(
            x=ca.vertcat(z, v_h, v_l), u=torque, d=a_l, w=ca.vertcat(mass, grade), xdot=xdot,
            x_names=("gap_m", "speed_mps", "lead_speed_mps"), u_names=("torque_nm",),
            d_names=("lead_accel_mps2",), w_names=("mass_kg", "grade_rad"),
        )
    delivered = ca.SX.sym("T_d")
    rate = 1.0 / torque_lag_s  # written as rate·T − rate·T_d, so that the affine split cancels exactly
    xdot = ca.vertcat(v_l - v_h, vehicle_acceleration(v_h, delivered, mass, grade, dict(vehicle)), a_l,
                      rate * torque - rate * delivered)
    return ControlSystem(
        x=ca.vertcat(z, v_h, v_l, delivered), u=torque, d=a_l, w=ca.vertcat(mass, grade), xdot=xdot,
        x_names=("gap_m", "speed_mps", "lead_speed_mps", "delivered_torque_nm"), u_names=("torque_nm",),
        d_names=("lead_accel_mps2",), w_names=("mass_kg", "grade_rad"), n_extra=1,
    )


# --- symbolic checks ----------------------------------------------------------------------------------


def _identically_zero(e: ca.SX) -> bool:
    """True when every entry simplifies to the constant 0 (structural zeros included)."""
    e = ca.SX(e)
    return all(ca.simplify(e.nz[k]).is_zero() for k in range(e.nnz()))


def control_affine_split(system: ControlSystem) -> tuple[ca.SX, ca.SX]:
    """(f, g) with ẋ = f + g u; SafetyError when ∂ẋ/∂u depends on u (the model is not control-affine)."""
    g = ca.jacobian(system.xdot, system.u)
    bad = [system.x_names[i] for i in range(system.n) if ca.depends_on(g[i, :], system.u)]
    if bad:
        raise SafetyError(
            f"the model is not control-affine in {', '.join(system.u_names)}: the derivative of "
            f"d({', '.join(bad)})/dt with respect to the input depends on the input, so no QP filter applies"
        )
    f = ca.substitute(system.xdot, system.u, ca.SX.zeros(system.u.shape))
    if not _identically_zero(system.xdot - f - ca.mtimes(g, system.u)):  # cannot fail when g is u-free
        raise SafetyError("internal: f + g u does not reproduce the model")
    return ca.simplify(f), g


def lie_derivatives(system: ControlSystem, f: ca.SX, g: ca.SX, h: ca.SX, hold_disturbance: bool = False
                    ) -> tuple[int, list[ca.SX], ca.SX]:
    """Relative degree r, [L_f^0 h … L_f^r h] and L_g L_f^(r−1) h (a 1×m row), from the model.

    SafetyError when L_g L_f^i h ≡ 0 for all i < n (no relative degree), or when the disturbance
    appears in some L_f^i h with i < r (the row would need its time derivative) unless
    `hold_disturbance`: then it is taken as constant over the step (its derivative neglected).
    """
    x, d = system.x, system.d
    lf = [ca.SX(h)]
    for i in range(system.n):
        grad = ca.jacobian(lf[i], x)
        lg = ca.simplify(ca.mtimes(grad, g))
        lf.append(ca.simplify(ca.mtimes(grad, f)))
        if not _identically_zero(lg):
            r = i + 1
            break
    else:
        raise SafetyError(
            f"h = {h} has no relative degree: L_g L_f^i h ≡ 0 for i = 0 … {system.n - 1}, "
            "so the input never reaches the barrier and no ECBF constraint can be formed"
        )
    for i in range(1, r):
        if not hold_disturbance and ca.depends_on(lf[i], d):
            raise SafetyError(
                f"the disturbance {', '.join(system.d_names)} appears in L_f^{i} h before the input does: "
                "the ECBF row would need its time derivative; choose another h or model it as a state"
            )
    return r, lf, lg


# --- gains ----------------------------------------------------------------------------------------------


def gains_from_poles(poles: Sequence[float]) -> tuple[float, ...]:
    """K_α that places the integrator chain's closed-loop poles: s^r + k_r s^(r−1) + … + k_1 = ∏(s − p_i)."""
    coeffs = np.real_if_close(np.poly(np.asarray(poles, dtype=complex)))
    if np.iscomplexobj(coeffs):
        raise SafetyError(f"poles {list(poles)}: complex poles must come in conjugate pairs")
    return tuple(float(c) for c in coeffs[1:][::-1])


def closed_loop_matrix(gains: Sequence[float]) -> np.ndarray:
    """F − G K_α for the integrator chain η̇ = F η + G μ (companion form)."""
    r = len(gains)
    a = np.diag(np.ones(r - 1), 1)
    a[-1, :] -= np.asarray(gains, dtype=float)
    return a


def check_gains(gains: Sequence[float], relative_degree: int) -> tuple[float, ...]:
    """The closed-loop poles' magnitudes p_1 ≥ … ≥ p_r (real, > 0); SafetyError otherwise."""
    if len(gains) != relative_degree:
        raise SafetyError(f"gains {tuple(gains)}: K_α needs {relative_degree} entries (the relative degree)")
    if not all(np.isfinite(gains)):
        raise SafetyError(f"gains {tuple(gains)}: not finite")
    eig = np.linalg.eigvals(closed_loop_matrix(gains))
    if np.any(eig.real >= 0):
        raise SafetyError(
            f"gains K_α = {tuple(gains)} are not Hurwitz: F − G K_α has poles "
            f"{', '.join(f'{e:.4g}' for e in eig)} (all need a negative real part)"
        )
    # repeated real poles come out of eigvals with imaginary parts ~ eps^(1/multiplicity): not complex
    if np.any(np.abs(eig.imag) > 1e-4 * np.abs(eig)):
        raise SafetyError(
            f"gains K_α = {tuple(gains)} give complex poles {', '.join(f'{e:.4g}' for e in eig)}: h(t) would "
            "oscillate through zero; the ECBF guarantee needs real negative poles (place them with gains_from_poles)"
        )
    return tuple(sorted((float(-e.real) for e in eig), reverse=True))


def guarantee_coefficients(poles: Sequence[float]) -> np.ndarray:
    """Rows c_i with ν_i = c_i · η_b: ν_0 = h, ν_i = ν̇_(i−1) + p_i ν_(i−1) (i = 0 … r−1)."""
    r = len(poles)
    rows = np.zeros((r, r))
    poly = np.array([1.0])  # coefficients of ∏_{j≤i}(s + p_j), highest power first
    for i in range(r):
        if i > 0:
            poly = np.polymul(poly, [1.0, poles[i - 1]])
        rows[i, : len(poly)] = poly[::-1]
    return rows


# --- the ECBF --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ecbf:
    """One ECBF row for a control-affine system: L_f^r h + L_g L_f^(r−1) h · u ≥ −K_α η_b + margin."""

    system: ControlSystem
    f: ca.SX
    g: ca.SX
    h: ca.SX
    relative_degree: int
    lie: tuple[ca.SX, ...]  # L_f^0 h … L_f^r h
    lglf: ca.SX  # L_g L_f^(r−1) h, 1×m
    gains: tuple[float, ...]
    poles: tuple[float, ...]  # magnitudes p_1 ≥ … ≥ p_r of the closed-loop poles
    margin: float = 0.0

    @property
    def eta(self) -> ca.SX:
        return ca.vertcat(*self.lie[: self.relative_degree])

    @property
    def bound(self) -> ca.SX:
        """The row's right-hand side −K_α η_b + margin (units of h / s^r)."""
        return -ca.mtimes(ca.DM(self.gains).T, self.eta) + self.margin

    @property
    def drift(self) -> ca.SX:
        """L_f^r h: the barrier's r-th derivative with zero input."""
        return self.lie[self.relative_degree]

    @cached_property
    def terms(self) -> ca.Function:
        """(x, d, w) -> (h, η_b, bound, L_f^r h, L_g L_f^(r−1) h)."""
        s = self.system
        return ca.Function(
            "ecbf_terms", [s.x, s.d, s.w], [self.h, self.eta, self.bound, self.drift, self.lglf],
            ["x", "d", "w"], ["h", "eta", "bound", "drift", "lglf"],
        )

    @cached_property
    def _eta_function(self) -> ca.Function:
        s = self.system
        return ca.Function("eta", [s.x, s.d, s.w], [self.eta])

    def guarantee_values(self, x, w=None, poles: Sequence[float] | None = None, d=None) -> np.ndarray:
        """ν_0 … ν_(r−1) at a state (the guarantee needs all ≥ 0 at t = 0); `poles`: the same poles in another
        order (any order factors the chain; the default puts the fastest first); d: the lead's acceleration
        (0 unless given; it enters η_b only with a lag, through h'')."""
        if poles is not None and not np.allclose(sorted(poles), sorted(self.poles), rtol=1e-9):
            raise SafetyError(f"poles {tuple(poles)} are not the row's {self.poles}")
        zeros = np.zeros
        eta = self._eta_function(x, zeros(self.system.d.shape) if d is None else d,
                                 zeros(self.system.w.shape) if w is None else w)
        return guarantee_coefficients(self.poles if poles is None else poles) @ np.asarray(eta).ravel()

    def in_guaranteed_set(self, x, w=None, tol: float = 0.0) -> bool:
        """Whether x0 lies where the ECBF guarantees h(x(t)) ≥ 0 (given a feasible row along the way).

        Checked: ν_i(x0) ≥ −tol for i = 0 … r−1 with ν_0 = h, ν_i = ν̇_(i−1) + p_i ν_(i−1), p_1 the fastest
        pole; for h = z − z0: z0 ≤ z and (v_l − v_h) + p_1 (z − z0) ≥ 0.
        """
        return bool(np.all(self.guarantee_values(x, w) >= -tol))


def derive_ecbf(
    system: ControlSystem,
    h: ca.SX,
    gains: Sequence[float] | None = None,
    poles: Sequence[float] | None = None,
    margin: float = 0.0,
    hold_disturbance: bool = False,
) -> Ecbf:
    """The ECBF of barrier h for `system`, with gains K_α given or placed from the desired poles."""
    f, g = control_affine_split(system)
    r, lie, lglf = lie_derivatives(system, f, g, h, hold_disturbance)
    if poles is not None:
        if gains is not None:
            raise SafetyError("give either gains or poles, not both")
        if len(poles) != r:
            raise SafetyError(f"poles {tuple(poles)}: the relative degree is {r}, so {r} poles are needed")
        gains = gains_from_poles(poles)
    if gains is None:
        raise SafetyError("gains or poles are needed")
    p = check_gains(tuple(float(k) for k in gains), r)
    return Ecbf(system, f, g, ca.SX(h), r, tuple(lie), lglf, tuple(float(k) for k in gains), p, float(margin))


def gap_barrier(system: ControlSystem, z0: float = DEFAULT_Z0_M) -> ca.SX:
    """h(x) = z − z0 (the paper's choice)."""
    return system.x[0] - z0


def braking_barrier(system: ControlSystem, z0: float, decel_mps2: float) -> ca.SX:
    """h_b = z − z0 − max(v_h − v_l, 0)² / (2 a_b) (Ames et al. 2014): the gap left after braking the
    closing speed away at a_b. C¹ (the max is squared), relative degree 1 while closing."""
    z, v_h, v_l = system.x[0], system.x[1], system.x[2]
    return z - z0 - ca.fmax(v_h - v_l, 0.0) ** 2 / (2.0 * decel_mps2)


def stopping_barrier(system: ControlSystem, vehicle: Mapping[str, float], z0: float, brake_decel_mps2: float,
                     lead_decel_mps2: float, delay_s: float = 0.0, margin_mps2: float = 0.0) -> ca.SX:
    """h_s = z − z0 − v_h τ + v_l² / (2 a_L) − v_h² / (2 a_b): the gap left when both have stopped, the lead
    braking at a_L from now and the truck at a_b after a delay τ.

    a_b is what the brakes guarantee on this grade: a_brake + g (f cos θ + sin θ) − margin (the drag only
    helps and is left out). a_L is taken as at least a_b: the lead's stopping point is then the
    nearest it can be for any braking up to a_L, and with the lead stopping no later than the truck the
    gap only shrinks once the lead is slower, so the smallest gap is at the start or at the end.
    With the lead's acceleration at its worst (`worst_case_lead`), full braking keeps ḣ_s ≥ 0: the set
    h_s ≥ 0 is invariant for every lead that brakes no harder than a_L."""
    z, v_h, v_l = system.x[0], system.x[1], system.x[2]
    grade = system.w[1]
    g, f = vehicle["gravity"], vehicle["rolling_resistance"]
    a_b = brake_decel_mps2 + g * (f * ca.cos(grade) + ca.sin(grade)) - margin_mps2
    a_lead = ca.fmax(lead_decel_mps2, a_b)
    return z - z0 - v_h * delay_s + v_l**2 / (2.0 * a_lead) - v_h**2 / (2.0 * a_b)


def worst_case_lead(row: Ecbf, lead_decel_mps2: float) -> Ecbf:
    """The row with the lead's acceleration at its worst for it, a_l = −a_L. For a row whose drift is
    linear in a_l with a coefficient ≥ 0 (the stopping row's v_l / a_L), this is the smallest drift over
    every lead braking up to a_L, measured or not; at v_l = 0 the term vanishes whatever a_l."""
    d = row.system.d
    slope = ca.jacobian(row.drift, d)
    if _identically_zero(slope):
        return row
    if not _identically_zero(ca.jacobian(slope, d)):
        raise SafetyError("the row's drift is not linear in the lead's acceleration: its worst case is not at a bound")
    worst = ca.simplify(ca.substitute(row.drift, d, -lead_decel_mps2 * ca.DM.ones(d.shape)))
    return replace(row, lie=(*row.lie[:-1], worst))


def with_actuator_pole(gains: Sequence[float], torque_lag_s: float) -> tuple[float, ...]:
    """K_α for the lagged chain: the paper's poles (those of `gains`) and one more at −1/τ, the actuator's
    own. As τ → 0 the row tends to the lag-free one evaluated at the commanded torque (multiply it by τ)."""
    poles = check_gains(gains, len(gains))
    return gains_from_poles([-p for p in poles] + [-1.0 / torque_lag_s])


def truck_ecbf(
    vehicle: Mapping[str, float],
    z0: float = DEFAULT_Z0_M,
    gains: Sequence[float] | None = None,
    poles: Sequence[float] | None = None,
    margin: float = 0.0,
) -> Ecbf:
    """The paper's ECBF for the truck: h = z − z0, K_α = [0.8, 2] unless gains or poles are given."""
    system = car_following_system(vehicle)
    if gains is None and poles is None:
        gains = DEFAULT_GAINS
    return derive_ecbf(system, gap_barrier(system, z0), gains, poles, margin)
