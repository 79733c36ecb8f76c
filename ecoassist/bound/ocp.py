"""Tier B of the bound: the paper's reward (eq. 1) maximised by direct multiple shooting (CasADi, IPOPT),
with the driver's IDM in the loop, full preview of the lead and the gears relaxed by partial outer
convexification.

Grid: the agent's stages (0.5 s), each with gear weights w_k (w_k,g ≥ 0, Σ_g w_k,g = 1) and one wheel
torque per plant step T_k,j (0.1 s: every controller of the run sets its torque at that rate, the RL
agents through the filter and the residual's baseline, so a torque held over the stage would leave them
outside the bound's class), and the shooting nodes (v_k, z_k) at the stage boundaries; inside a stage
the plant steps are integrated explicitly (v' = a, z' = v_l − v, the lead's true travel per step: full
preview) and each one earns the world's reward (ecoassist/world/reward.py `reward_terms`, the same
weights and normalizers): its acceleration error against the IDM demand of the truck's own state at the
step's start, its fuel rate and power reserve at the step's end, its torque change, and the gear change
at the stage's first step (0 at the others). Convexified are the gear-dependent parts only: the
reward's fuel and power-reserve terms and the fuel are the w-weighted sums of their values in each gear
(their speed-dependent parts evaluated once per stage and gear, at the stage's mean reading time); the
traction limit holds in every gear with weight (w_g (T − e cap_g) ≤ 0, a vanishing constraint); the
dynamics depend on the wheel torque only.

Shifts: s_k = ½ Σ_g |w_k,g − w_k−1,g| (smoothed; 1 at an integer change, 0 without) is the shift starting
in stage k, s_k + s_k−1 ≤ 1 (no shift during a shift); the traction is interrupted for two stages
(the 1 s shift time), the engaged share e_k = 1 − s_k − s_k−1 (a variable with that equality) weighting
the engaged and the shifting (no engine torque, idle fuel) branch. Shift feasibility in the relaxation:
no gear weight above its governor speed; the lugging rule and the shift's start on a stage boundary are left
to the rounding (`rounding.py`), so the relaxation is looser than any integer schedule, as a bound must be.

The ECBF rows (the filter's design, ecoassist/safety/qp.py `FilterEquations.rows`, a·T ≥ c) hold at every
plant step with the lead's true acceleration; the filter itself uses its radar estimate.

Smoothing (stated, the model's kinks): |x| → √(x² + ε²) − ε (exact at 0); max → ½(a + b + √((a−b)² + ε²))
(never below max: an upper approximation, looser for limits); the engine maps as polynomial fits of
the same grid data (`SmoothMaps`; the FMU interpolates bilinearly); the IDM's approach term switched on below
approach_gap by a logistic ramp of 1 m; the launch-gear rule's clutch-open region as a ramp of
LAUNCH_RAMP_RADPS below the lock speed in the relaxation (traction allowed there: looser) and above it with
the gears fixed and in every integer schedule's rollout (tighter: the FMU passes no engine torque below the
lock speed, and a schedule that pulls there falls behind its plan on the FMU). Not modelled: the engine
brake's extra torque beyond the service brakes (a restriction of hard braking only), the fuel cut's
step below the motoring curve (the map runs on to its lowest torque, where its fuel is 0), and the
standstill clamp (holding still takes the rolling resistance's torque; a few N·m at the engine).
The lead is taken in radar range throughout (checked by the caller).

Solving: the nodes scaled to O(1), the objective per plant step, and a continuation on the reward's ε
(EPS_CONTINUATION, each solve from the last one's point). A local optimum of a non-convex NLP is not a
certificate: the bound is the best of the relaxed solves IPOPT reports converged (from the reference and
from the rounded schedule), checked against brute force on a tiny case (tests/bound/test_tier_b.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ecoassist.models.truck import TruckModel, resistance_force
from ecoassist.safety.qp import FilterEquations
from ecoassist.world.driver import MAX_DEMANDED_DECEL_MPS2, DriverParams
from ecoassist.world.reward import RewardScales, RewardTerms

TERM_NAMES = RewardTerms._fields

EPS_ABS = 1e-2  # ε of the smooth |x| in the reward (in each term's normalised units) at the final solve
# the continuation on that ε: IPOPT solves loose (nearly quadratic) |x| first, each solve warm-starting the next;
# a larger ε only raises the smoothed reward (|x| is approximated from below), so every stage is a valid bound
EPS_CONTINUATION = (0.3, 0.1, 0.03, EPS_ABS)
# the vanishing traction rows w_g (T − e cap_g) ≤ 0 relaxed to ≤ this (in units of the braking limit: ~2 N·m at
# the wheel; Scholtes' relaxation): exactly vanishing, they break IPOPT's constraint qualifications where a
# gear's weight goes to 0, and windows where the lead pulls away did not converge (ARTEMIS Urban at 24-39 s:
# 2 900 iterations; relaxed by 1e-4, 654 iterations, 18 s)
VANISHING_SLACK = 1e-4
ROUGH_ITER = 300  # IPOPT's iterations at each of the continuation's steps before the last (the last: 1000)
EPS_SHIFT = 0.05  # ε of the smooth |Δw| that makes the shift share of a stage
LAUNCH_RAMP_RADPS = 10.0
# `Ocp.follow`'s gap feedback: the target speed's offset per metre of gap error (1/s: the error decays in
# ~2 s) and its largest value
FOLLOW_GAP_GAIN = 0.5
FOLLOW_MAX_OFFSET_MPS = 1.0
LN10 = math.log(10.0)


def sabs(x, eps):
    """A smooth |x|, exact at 0, never above |x|."""
    return ca.sqrt(x**2 + eps**2) - eps


def shift_share(w, w_prev):
    """The shift starting in a stage: half the total variation of its gear weights, smoothed and scaled to be
    exact on integer weights (1 at a change, 0 without). An expression, not a variable: a variable s ≥ |Δw|
    makes every unused gear's row active together with its bounds (linearly dependent, IPOPT stalls)."""
    unit = math.sqrt(1.0 + EPS_SHIFT**2) - EPS_SHIFT
    return 0.5 * ca.sum1(sabs(w - w_prev, EPS_SHIFT)) / unit


def smax(a, b, eps: float):
    """A smooth max, never below max(a, b), within ε/2 of it."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + eps**2))


def smin(a, b, eps: float):
    return a + b - smax(a, b, eps)


def decay(x):
    """0.1^x, the reward's shape."""
    return ca.exp(-LN10 * x)


@dataclass(frozen=True)
class OcpReward:
    """The world's reward for the NLP: its scales (weights and normalizers) and the power reserve's
    a_req(v) fit as a fresh world starts with it."""

    scales: RewardScales
    a_req: tuple[float, float, float]  # (k1, k2, k3) of a_req(v) = k1 / (1 + k2 k3^(-v))


@dataclass(frozen=True)
class OcpCase:
    """One episode on the stage grid: the lead per plant step (K stages of n steps) and the start."""

    step_s: float
    lead_advance_m: np.ndarray  # (K, n) the lead's travel in each plant step
    lead_speed_mps: np.ndarray  # (K, n) at each step's start
    lead_accel_mps2: np.ndarray  # (K, n) over each step
    v0: float
    z0: float
    gear0: int
    mass_kg: float
    grade_rad: float
    # the stage before the case (a receding window's last committed stage; the episode's start: none)
    w_prev: np.ndarray | None = None  # its gear weights (None: gear0's one-hot)
    torque_prev: float = 0.0
    shift_prev: float = 0.0  # the shift share that started in it (a shift lasts two stages)
    # the largest gap of the nodes: the radar's range, where the NLP's driver model (the IDM with the lead)
    # holds; beyond it the world's driver sees no lead (and the IDM's logistic ramp's derivatives overflow)
    gap_max_m: float = math.inf
    # per node (K + 1, 4): the lowest and highest speed and gap, a tube around the reference as Tier A's (a
    # receding chain without one derails: eq. 1 over a short window prefers stopping once far behind)
    tube: np.ndarray | None = None

    @property
    def n_stages(self) -> int:
        return self.lead_advance_m.shape[0]

    @property
    def steps_per_stage(self) -> int:
        return self.lead_advance_m.shape[1]

    @classmethod
    def of(cls, position_m: np.ndarray, speed_mps: np.ndarray, step_s: float, steps_per_stage: int, z0: float,
           mass_kg: float, grade_rad: float = 0.0, v0: float = 0.0, gear0: int = 1) -> OcpCase:
        """From the lead on the plant step (N + 1 points; the last partial stage is dropped)."""
        n = steps_per_stage
        k = (len(position_m) - 1) // n
        adv = np.diff(position_m)[: k * n].reshape(k, n)
        vl = np.asarray(speed_mps)[: k * n].reshape(k, n)
        al = (np.diff(speed_mps) / step_s)[: k * n].reshape(k, n)
        return cls(step_s, adv, vl, al, v0, z0, gear0, mass_kg, grade_rad)


FUEL_DEGREE = 3  # total degree of the fuel map's polynomial fit
FULL_LOAD_DEGREE = 5


def _fuel_powers(degree: int = FUEL_DEGREE) -> list[tuple[int, int]]:
    return [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]


def _fuel_basis(omega, torque, degree: int = FUEL_DEGREE) -> list:
    """Monomials of the scaled engine speed and torque (scaling keeps the fit well conditioned)."""
    ws, ts = (omega - 170.0) / 100.0, torque / 500.0
    return [ws**i * ts**j for i, j in _fuel_powers(degree)]


@dataclass(frozen=True)
class SmoothMaps:
    """The engine maps as smooth fits of the same grid data (models/engine.py): the fuel map a cubic
    polynomial of (ω, T_e) on its region between the motoring and the full-load curve, the full-load
    curve a polynomial up to the last grid speed before the governor, then its linear drop to 0 at the
    governor (soft minimum of the two), the motoring curve a line. `*_rms` say how close they are."""

    fuel: np.ndarray
    full_load: np.ndarray
    motoring: np.ndarray
    drop: tuple[float, float]  # (speed where the drop starts, torque there)
    governor_radps: float
    fuel_rms_gps: float
    full_load_rms_nm: float

    @classmethod
    def of(cls, model: TruckModel) -> SmoothMaps:
        m = model.maps
        w, t, f = m.grid_speed_radps, m.grid_torque_nm, m.fuel_gps
        W, T = np.meshgrid(w, t, indexing="ij")
        region = (T <= m.full_load_nm[:, None] + 1e-9) & (T >= m.motoring_nm[:, None] - 20.0)
        A = np.stack([b[region] for b in _fuel_basis(W, T)], axis=1)
        fuel, *_ = np.linalg.lstsq(A, f[region], rcond=None)
        x = (w[:-1] - 170.0) / 100.0
        full = np.polyfit(x, m.full_load_nm[:-1], FULL_LOAD_DEGREE)
        mot = np.polyfit(w, m.motoring_nm, 1)
        return cls(fuel, full, mot, (float(w[-2]), float(m.full_load_nm[-2])), float(m.governor_speed_radps),
                   float(np.sqrt(np.mean((A @ fuel - f[region]) ** 2))),
                   float(np.sqrt(np.mean((np.polyval(full, x) - m.full_load_nm[:-1]) ** 2))))

    def fuel_rate(self, omega, torque):
        return sum(float(c) * b for c, b in zip(self.fuel, _fuel_basis(omega, torque), strict=True))

    def fuel_in_torque(self, omega):
        """The fuel map at engine speed omega as a cubic in the engine torque: its coefficients, highest power
        first (for `casadi.polyval`)."""
        ws = (omega - 170.0) / 100.0
        coef = [0] * (FUEL_DEGREE + 1)
        for c, (i, j) in zip(self.fuel, _fuel_powers(), strict=True):
            coef[j] = coef[j] + float(c) * ws**i / 500.0**j
        return ca.vertcat(*reversed(coef))

    def full_load_torque(self, omega):
        x = (omega - 170.0) / 100.0
        poly = 0
        for c in self.full_load:
            poly = poly * x + float(c)
        w0, t0 = self.drop
        ramp = t0 * (self.governor_radps - omega) / (self.governor_radps - w0)
        return smin(poly, ramp, 5.0)

    def motoring_torque(self, omega):
        return float(self.motoring[0]) * omega + float(self.motoring[1])


@dataclass(frozen=True)
class Truck:
    """The symbolic truck's data the NLP needs: the model (ratios, launch gears, constants), its smooth
    maps, the braking limit at the case's mass and the stages a shift lasts."""

    model: TruckModel
    brake_limit_nm: float
    shift_stages: int

    @property
    def ratios(self) -> np.ndarray:
        return self.model.total_ratios()

    @property
    def n_gears(self) -> int:
        return len(self.ratios)

    @cached_property
    def maps(self) -> SmoothMaps:
        return SmoothMaps.of(self.model)

    def constants(self) -> dict:
        p = self.model.params
        v = p.vehicle
        return {"r": v.wheel_radius_m, "eta": p.transmission.efficiency, "A": v.frontal_area_m2,
                "cd": v.drag_coefficient, "rho": v.air_density_kgpm3, "f": v.rolling_resistance,
                "g": v.gravity_mps2}


@dataclass(frozen=True)
class StageModel:
    """One stage as a CasADi Function (mapped over the stages by the NLP) and its output layout."""

    function: ca.Function
    n_ineq: int
    step: ca.Function  # one plant step: (v, z, T, w, e, adv, vl, al) -> (v_next, z_next, largest row ≤ 0); strict limit


def stage_model(truck: Truck, case: OcpCase, driver: DriverParams, rew: OcpReward, rows: ca.Function) -> StageModel:
    """(v, z, T (n,), T_prev, w, w_prev, e, lead advance, speed, accel, ε of the reward's |x|, strict: the
    traction limit's side of the lock speed, `traction_cap`) -> (v_end, z_end,
    reward, fuel, distance, squared tracking error, inequalities ≤ 0); and the plant step alone (`step`).
    `rows`: (x = [z, v, v_l], d = a_l, w = [m, θ]) -> (a, c)."""
    c = truck.constants()
    maps, smooth = truck.model.maps, truck.maps
    idle, gov = maps.idle_speed_radps, maps.governor_speed_radps
    ratios = truck.ratios
    G, n, h = truck.n_gears, case.steps_per_stage, case.step_s
    m, grade = case.mass_kg, case.grade_rad
    launch_max = truck.model.launch_gear_max
    cfg = rew.scales.cfg
    k1, k2, k3 = rew.a_req
    fuel_norm, torque_norm = rew.scales.fuel_norm_gps, rew.scales.torque_norm_nm

    def accel(vv, tt):
        fr = resistance_force(vv, m, grade, c["A"], c["cd"], c["rho"], c["f"], c["g"])
        return (tt / c["r"] - fr) / m

    def demand(vv, zz, vlead):
        d = driver
        free = d.a_max_mps2 * (1.0 - (vv / d.v0_mps) ** d.delta)
        near = 1.0 / (1.0 + ca.exp(zz - d.approach_gap_m))
        z_app = near * (vlead - vv) * vv / (2.0 * math.sqrt(d.a_max_mps2 * d.b_mps2))
        z_star = smax(d.z0_m + d.tau_s * vv - z_app, d.z0_m, 0.05)
        gap = smax(zz, 0.1, 0.05)
        return smax(free - d.a_max_mps2 * (z_star / gap) ** 2, -MAX_DEMANDED_DECEL_MPS2, 0.05)

    def engine_speed(vv, g: int):
        sync = vv / c["r"] * float(ratios[g])
        return sync, smax(sync, idle, 2.0)

    def engine_at(vv, g: int):
        """Gear g's engine at speed vv: (engine speed, full-load torque, motoring torque, the fuel map as a
        cubic in the engine torque (its coefficients), the fuel rate while shifting)."""
        _, omega = engine_speed(vv, g)
        return (omega, smooth.full_load_torque(omega), smooth.motoring_torque(omega), smooth.fuel_in_torque(omega),
                smax(smooth.fuel_rate(omega, 0.0), 0.0, 0.02))

    def engine_torque(tt, g: int):
        """T/(i η) in traction, T η/i in braking (smooth blend of 5 N·m)."""
        return (smax(tt, 0.0, 5.0) / c["eta"] + smin(tt, 0.0, 5.0) * c["eta"]) / float(ratios[g])

    def traction_cap(vv, g: int, strict):
        """The largest wheel torque in gear g at speed vv. Above the launch gears the clutch is open below its
        lock speed: a ramp of LAUNCH_RAMP_RADPS below it (strict 0: looser than the plant, as the relaxation
        must be) or above it (strict 1: tighter, so that an integer schedule passes its torque on the FMU)."""
        ratio = float(ratios[g])
        sync, omega = engine_speed(vv, g)
        t_full = smooth.full_load_torque(omega) * ratio * c["eta"]
        if g + 1 > launch_max:
            t_full = t_full * smin(smax((sync - idle) / LAUNCH_RAMP_RADPS + 1.0 - strict, 0.0, 0.05), 1.0, 0.05)
        return t_full

    def p_req(vv):
        return m * vv * smax(k1 / (1.0 + k2 * k3 ** (-vv)), 0.0, 0.01)

    def power_reserve(p_res, preq):
        return cfg.w_pr * decay(smax((preq - p_res) / (preq + 1.0), 0.0, 0.01))

    def plant_step(vv, zz, tt, w, e, adv, vl, al, strict):
        """One plant step: (v_next, z_next, a, the rows and the traction limits ≤ 0). The engaged share e
        passes the wheel torque, the shifting share the brakes' part of it only; the rows a·T ≥ c in m/s²;
        the traction limit at the step's start speed in units of the braking limit, per gear and vanishing
        with its weight (w_g (T − e cap_g) ≤ VANISHING_SLACK): a limit of the mixture instead would let a
        fractional gear deliver another gear's torque at its own fuel (measured: gear 10 half-weighted at
        0.5 m/s)."""
        t_wheel = e * tt + (1 - e) * smin(tt, 0.0, 5.0)
        a_rows, c_rows = rows(ca.vertcat(zz, vv, vl), al, ca.vertcat(m, grade))
        caps = [w[g] * (tt - e * traction_cap(vv, g, strict)) / truck.brake_limit_nm - VANISHING_SLACK
                for g in range(G)]
        ineq = ca.vertcat(c_rows - a_rows * t_wheel, *caps)
        v_next = smax(vv + h * accel(vv, t_wheel), 0.0, 0.01)  # no rolling backwards (the FMU's clamp)
        return v_next, zz + adv - 0.5 * h * (vv + v_next), (v_next - vv) / h, ineq

    v, z, Tp, e, eps, strict = (ca.SX.sym(s) for s in ("v", "z", "T_prev", "e", "eps", "strict"))
    T = ca.SX.sym("T", n)
    w, wp = ca.SX.sym("w", G), ca.SX.sym("w_prev", G)
    adv, vl, al = ca.SX.sym("adv", n), ca.SX.sym("vl", n), ca.SX.sym("al", n)
    r_a = r_t = r_f = r_pr = dist = err2 = fuel_g = 0
    ineq = []
    vv, zz, t_before = v, z, Tp
    gear_no = ca.DM(np.arange(1, G + 1))
    speeds = [v]
    for j in range(n):
        a_des = demand(vv, zz, vl[j])
        v_next, zz, a, step_ineq = plant_step(vv, zz, T[j], w, e, adv[j], vl[j], al[j], strict)
        ineq.append(step_ineq)
        r_a += cfg.w_a * decay(sabs((a - a_des) / cfg.accel_norm_mps2, eps))
        r_t += cfg.w_T * decay(sabs((T[j] - t_before) / torque_norm, eps))
        dist += 0.5 * h * (vv + v_next)
        err2 += (a - a_des) ** 2
        vv, t_before = v_next, T[j]
        speeds.append(vv)
    # the fuel rate and the power reserve at each step's torque, read (as the world reads them) at the step's
    # end; their speed-dependent parts once per stage in each gear, at the speed of its mean reading time
    # (after (n + 1) / 2 steps): the engine speed, the full-load and motoring torque, the fuel map's cubic in
    # the engine torque (a 0.5 s stage changes the speed little; the torque may change at every step)
    v_mid = speeds[(n + 1) // 2]
    preq = p_req(v_mid)
    for g in range(G):
        omega, t_max, t_mot, fuel_poly, f_shift = engine_at(v_mid, g)
        # while shifting: no engine torque, the engine's fuel at its speed, the whole full-load reserve
        f_shift_r = (1 - e) * cfg.w_f * decay(f_shift / fuel_norm)
        pr_shift = (1 - e) * power_reserve(t_max * omega, preq)
        for j in range(n):
            t_e = engine_torque(T[j], g)
            t_fuel = smax(t_e, t_mot, 5.0)  # below the motoring curve: fuel cut
            f_eng = smax(ca.polyval(fuel_poly, t_fuel), 0.0, 0.02)
            fuel_g += h * w[g] * (e * f_eng + (1 - e) * f_shift)
            r_f += w[g] * (e * cfg.w_f * decay(f_eng / fuel_norm) + f_shift_r)
            r_pr += w[g] * (e * power_reserve(smax(t_max - t_e, 0.0, 5.0) * omega, preq) + pr_shift)
    # the gear change at the stage's first step (0 at the others)
    r_g = cfg.w_g * decay(sabs(ca.dot(gear_no, w - wp) / cfg.gear_norm, eps)) + (n - 1) * cfg.w_g
    terms = ca.vertcat(r_a, r_f, r_t, r_g, r_pr)  # eq. 1's terms summed over the stage, as RewardTerms orders them
    for g in range(G):  # no gear weight beyond its governor speed (at the stage's start and end)
        for speed in (v, vv):
            ineq.append(w[g] * (speed / c["r"] * float(ratios[g]) - gov) / gov)
    g_vec = ca.vertcat(*ineq)
    fn = ca.Function("stage", [v, z, T, Tp, w, wp, e, adv, vl, al, eps, strict],
                     [vv, zz, ca.sum1(terms), fuel_g, dist, err2, g_vec, terms, ca.vertcat(*speeds[1:])],
                     ["v", "z", "T", "T_prev", "w", "w_prev", "e", "adv", "vl", "al", "eps", "strict"],
                     ["v_end", "z_end", "reward", "fuel_g", "distance_m", "err2", "ineq", "terms", "speeds"])
    sv, sz, st, se, sa, sl, sal = (ca.SX.sym(s) for s in ("v", "z", "T", "e", "adv", "vl", "al"))
    v1, z1, _, si = plant_step(sv, sz, st, w, se, sa, sl, sal, 1.0)  # integer schedules: the strict limit
    step = ca.Function("plant_step", [sv, sz, st, w, se, sa, sl, sal], [v1, z1, ca.mmax(si)])
    return StageModel(fn, g_vec.numel(), step)


@dataclass
class OcpSolution:
    """A solve's trajectory: nodes (K+1), stages (K), and what the objective and the metrics need."""

    speed: np.ndarray
    gap: np.ndarray
    torque: np.ndarray  # (K, n): one wheel torque per plant step
    weights: np.ndarray  # (K, G)
    shift: np.ndarray  # (K,)
    reward: float  # Σ over the plant steps
    fuel_g: float
    distance_m: float
    err2: float  # Σ (a − a_des)² over the plant steps
    n_steps: int
    status: str
    iterations: int
    wall_s: float
    stage_reward: np.ndarray = field(default_factory=lambda: np.empty(0))
    stage_fuel_g: np.ndarray = field(default_factory=lambda: np.empty(0))
    stage_distance_m: np.ndarray = field(default_factory=lambda: np.empty(0))
    stage_err2: np.ndarray = field(default_factory=lambda: np.empty(0))
    stage_terms: np.ndarray = field(default_factory=lambda: np.empty((0, 5)))  # (K, 5): eq. 1's terms per stage
    step_speed: np.ndarray = field(default_factory=lambda: np.empty(0))  # (K·n + 1,): the speed at every plant step

    @property
    def terms_mean(self) -> dict[str, float]:
        """Eq. 1's terms, each its mean per plant step (they sum to `reward_mean`)."""
        return dict(zip(TERM_NAMES, (np.sum(self.stage_terms, axis=0) / self.n_steps).tolist(), strict=True))

    @property
    def reward_mean(self) -> float:
        return self.reward / self.n_steps

    @property
    def a_rms(self) -> float:
        return math.sqrt(self.err2 / self.n_steps)

    @property
    def gears(self) -> np.ndarray:
        return np.argmax(self.weights, axis=1) + 1

    @property
    def integrality_gap(self) -> float:
        """Largest distance of a gear weight from 0 or 1 (0: the relaxation chose integer gears)."""
        return float(np.max(np.minimum(self.weights, 1.0 - self.weights))) if self.weights.size else 0.0

    def mpg(self, fuel_density_kgpl: float) -> float:
        from ecoassist.world.metrics import mpg

        return mpg(self.distance_m, self.fuel_g, fuel_density_kgpl)

    def as_dict(self, fuel_density_kgpl: float) -> dict:
        return {"reward_mean": self.reward_mean, "reward_sum": self.reward, "mpg": self.mpg(fuel_density_kgpl),
                "a_rms": self.a_rms, "fuel_g": self.fuel_g, "distance_m": self.distance_m,
                "z_min": float(np.min(self.gap)), "shifts": int(np.count_nonzero(np.diff(np.r_[self.gears[:1],
                                                                                              self.gears]))),
                "terms": self.terms_mean, "integrality_gap": self.integrality_gap, "status": self.status,
                "iterations": self.iterations, "solve_wall_s": self.wall_s}


@dataclass(frozen=True)
class Guess:
    """An initial trajectory (e.g. the reference's, or a previous solve's)."""

    speed: np.ndarray  # (K+1,)
    gap: np.ndarray  # (K+1,)
    torque: np.ndarray  # (K, n)
    weights: np.ndarray  # (K, G)


def one_hot(gears: np.ndarray, n_gears: int) -> np.ndarray:
    return np.eye(n_gears)[np.asarray(gears, int) - 1]


SPEED_SCALE_MPS, GAP_SCALE_M = 10.0, 20.0  # the nodes as NLP variables in these units: O(1) for IPOPT
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
WARM_START = {"ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
              "ipopt.slack_bound_push": 1e-8, "ipopt.slack_bound_frac": 1e-8}
IPOPT_TIMES = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g", "t_wall_nlp_hess_l")


@dataclass(frozen=True)
class Build:
    """How the NLP's functions are built (measured on a 15 s window, `pipelines/bound_profile.py`):
    `expand` the whole NLP into one SX graph (the first version) or keep the stage function `map`ped
    over the stages (an MX graph of one SX stage: its derivatives are built once, not per stage);
    `jit` compiles the NLP's functions to C with gcc (`jit_flags`) before solving."""

    expand: bool = False
    jit: bool = False
    jit_flags: tuple[str, ...] = ("-O1",)
    # the Lagrangian's Hessian assembled from one stage's, compiled (stage_hessian.py), not CasADi's own
    stage_hessian: bool = False
    library_dir: str | None = None  # where the compiled NLPs are kept, by a hash of their C code (None: not kept)


def compiled_nlp(nlp: dict, build: Build, ipopt: dict) -> str:
    """The NLP's functions (f, g, their derivatives, the Lagrangian's Hessian) as C (CasADi's code generator),
    compiled by gcc into a shared library that `nlpsol` loads; kept under `build.library_dir` by a hash of the
    code, so the same NLP shape compiles once."""
    import os
    import tempfile
    from pathlib import Path

    from ecoassist.bound.stage_hessian import gcc_library

    hessian = {k: v for k, v in ipopt.items() if k in ("ipopt.hessian_approximation", "hess_lag")}
    gen = ca.nlpsol("tier_b_gen", "ipopt", nlp, {"print_time": False, **hessian})
    with tempfile.TemporaryDirectory() as tmp:
        here = os.getcwd()
        os.chdir(tmp)  # the code generator writes into the working directory
        try:
            gen.generate_dependencies("tier_b_nlp.c")
        finally:
            os.chdir(here)
        return gcc_library(Path(tmp) / "tier_b_nlp.c", build.jit_flags, build.library_dir, "tier_b_nlp")


class Ocp:
    """The NLP over one window shape (K stages of n plant steps, one mass and grade): built (and compiled)
    once, solved relaxed or with the gears fixed for any case of that shape (`with_case`: the lead and the
    start are parameters, so a receding horizon reuses one compiled solver). The variables are the nodes
    (scaled to O(1)), the torques in units of the braking limit, the gear weights and the engaged shares (a
    variable held by its equality: each stage's rows then read one variable, not three stages' weights, and
    CasADi's Hessian of them took a fifth of the time); the parameters the
    reward's ε (the continuation), the stage before the window (its torque, gear weights and shift share)
    and the lead per plant step."""

    def __init__(self, truck: Truck, case: OcpCase, driver: DriverParams, rew: OcpReward, rows: ca.Function,
                 ipopt: dict | None = None, build: Build = Build()) -> None:
        import time

        t0 = time.perf_counter()
        self.truck, self.case, self.build = truck, case, build
        K, G, n = case.n_stages, truck.n_gears, case.steps_per_stage
        self.stage = stage_model(truck, case, driver, rew, rows)
        Vs, Zs = ca.MX.sym("V", 1, K + 1), ca.MX.sym("Z", 1, K + 1)
        tau, W = ca.MX.sym("tau", n, K), ca.MX.sym("W", G, K)
        eps, strict = ca.MX.sym("eps"), ca.MX.sym("strict")  # strict: 1 with the gears fixed (traction_cap)
        E = ca.MX.sym("E", 1, K)  # the engaged share: a variable, so a stage's rows read it, not 3 stages' weights
        tp0, sp0, wp0 = ca.MX.sym("T_prev0"), ca.MX.sym("s_prev0"), ca.MX.sym("w_prev0", G)
        ADV, VL, AL = (ca.MX.sym(s, n, K) for s in ("adv", "vl", "al"))
        V, Z = Vs * SPEED_SCALE_MPS, Zs * GAP_SCALE_M
        self.torque_scale = truck.brake_limit_nm  # the torque is a variable in units of the braking limit
        T = tau * self.torque_scale
        W_prev = ca.horzcat(wp0, W[:, :-1])
        w_sym, wp_sym = ca.SX.sym("w", G), ca.SX.sym("w_prev", G)
        S = ca.Function("shift", [w_sym, wp_sym], [shift_share(w_sym, wp_sym)]).map(K)(W, W_prev)
        S_prev = ca.horzcat(sp0, S[:, :-1])
        T_prev = ca.horzcat(tp0, T[n - 1, :-1])  # the plant step before each stage's first
        self._engaged_share = ca.Function("engaged_share", [W, wp0, sp0], [1 - S - S_prev])
        out = self.stage.function.map(K)(V[:, :-1], Z[:, :-1], T, T_prev, W, W_prev, E, ADV, VL, AL,
                                         ca.repmat(eps, 1, K), ca.repmat(strict, 1, K))
        v_end, z_end, rew_k, fuel_k, dist_k, err_k, ineq, terms_k, speeds_k = out
        self.n_steps = K * n
        x = ca.veccat(Vs, Zs, tau, W, E)
        p = ca.veccat(eps, strict, tp0, sp0, wp0, ADV, VL, AL)
        self._layout = (K, G)
        # groups: continuity (scaled), the stage rows ≤ 0, Σ_g w = 1, the engaged share, no shift during a shift
        g = [(V[:, 1:] - v_end) / SPEED_SCALE_MPS, (Z[:, 1:] - z_end) / GAP_SCALE_M, ca.vec(ineq), ca.sum1(W) - 1,
             E - (1 - S - S_prev), S + S_prev]
        self.groups = {"continuity": 2 * K, "stage rows": self.stage.n_ineq * K, "weights sum": K,
                       "engaged share": K, "one shift": K}
        n_ineq = self.stage.n_ineq * K
        self.lbg = np.r_[np.zeros(2 * K), -np.inf * np.ones(n_ineq), np.zeros(2 * K), -np.inf * np.ones(K)]
        self.ubg = np.r_[np.zeros(2 * K), np.zeros(n_ineq), np.zeros(2 * K), np.ones(K)]
        f = -ca.sum2(rew_k) / self.n_steps  # per plant step: O(1)
        self._g = ca.Function("g", [x, p], [ca.veccat(*g)])
        if build.expand:  # the first version: one SX graph of the whole NLP
            fg = ca.Function("fg", [x, p], [f, ca.veccat(*g)]).expand()
            xs, ps = ca.SX.sym("x", x.numel()), ca.SX.sym("p", p.numel())
            fs, gs = fg(xs, ps)
            nlp = {"x": xs, "p": ps, "f": fs, "g": gs}
        else:
            nlp = {"x": x, "p": p, "f": f, "g": ca.veccat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": 1000,
                "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 10,
                "ipopt.mu_strategy": "adaptive", "ipopt.linear_solver": "mumps"}
        opts.update(ipopt or {})
        if build.stage_hessian:
            y = ca.vertcat(V[:, :-1], Z[:, :-1], T, T_prev, W, W_prev, E)  # the stage inputs the variables give
            opts["hess_lag"] = self._lagrangian_hessian(x, p, y, (ADV, VL, AL, ca.repmat(eps, 1, K),
                                                                   ca.repmat(strict, 1, K)), S + S_prev)
        source = compiled_nlp(nlp, build, opts) if build.jit else nlp  # both solvers load the one library
        self.solver = ca.nlpsol("tier_b", "ipopt", source, opts)
        # from a point already near the optimum (a feasible schedule, a previous solve): start the barrier
        # small and leave the point where it is, so IPOPT does not first push it into the interior and
        # away into another local optimum
        self.warm_solver = ca.nlpsol("tier_b_warm", "ipopt", source, {**opts, **WARM_START})
        # the continuation's loose-ε steps only lead the way to the last one: a few hundred iterations each, so a
        # window where IPOPT cycles at every ε (ARTEMIS Urban at 96-111 s: 4 x 1000 iterations, 11 min) costs less
        self.rough_solver = ca.nlpsol("tier_b_rough", "ipopt", source, {**opts, "ipopt.max_iter": ROUGH_ITER})
        self._outputs = ca.Function("outputs", [x, p], [rew_k, fuel_k, dist_k, err_k, S, terms_k, speeds_k])
        self.build_s = time.perf_counter() - t0
        self.times: dict[str, float] = {}  # IPOPT's function-evaluation times summed over the solves

    def _lagrangian_hessian(self, x: ca.MX, p: ca.MX, y: ca.MX, stage_params: tuple, shifts: ca.MX) -> ca.Function:
        """The Hessian of the Lagrangian (its upper triangle, as IPOPT takes it) assembled from one stage's,
        compiled (`stage_hessian.py`), plus the shift rows' part (the engaged share's and no-shift-during-a-
        shift's: Σ_k c_k (s_k + s_k−1), in the weights only)."""
        from ecoassist.bound import stage_hessian as sh

        K = self._layout[0]
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", sum(self.groups.values()))
        # the groups' multipliers, in the order of `groups`: continuity (v, z), the stage rows, Σ w = 1, the
        # engaged share, one shift
        lam_cont, lam_rows, _, lam_e, lam_shift = ca.vertsplit(lam_g, [0, *np.cumsum(list(self.groups.values()))])
        # the stage's Lagrangian: −reward / N (the objective), −v_end / scale (continuity), its rows
        hess = sh.compiled(sh.stage_hessian(self.stage.function, 7), self.build.jit_flags, self.build.library_dir)
        blocks = hess.map(K)(y, *stage_params, ca.repmat(-lam_f / self.n_steps, 1, K),
                             -lam_cont[:K].T / SPEED_SCALE_MPS, -lam_cont[K:].T / GAP_SCALE_M,
                             ca.reshape(lam_rows, self.stage.n_ineq, K))
        index, scale = self._stage_inputs()
        sp, m = sh.scatter(hess.sparsity_out(0), index, scale, x.numel())
        h_stages = ca.MX(sp, ca.mtimes(m, blocks.nz[:]))
        c = ca.MX.sym("c", 1, K)
        xs, ps, cs = ca.SX.sym("x", x.numel()), ca.SX.sym("p", p.numel()), ca.SX.sym("c", 1, K)
        lag_shift = ca.Function("shift_lagrangian", [x, p, c], [ca.dot(c, shifts)]).expand()(xs, ps, cs)
        h_shift = ca.Function("shift_hessian", [xs, ps, cs], [ca.triu(ca.hessian(lag_shift, xs)[0])])
        h = h_stages + h_shift(x, p, (lam_e + lam_shift).T)
        return ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [h], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])

    def _stage_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Per stage, the variable each of its inputs (v, z, T (n), T_prev, w, w_prev, e) reads (−1: a
        parameter, the stage before the window) and its scale."""
        K, G = self._layout
        n = self.case.steps_per_stage
        o_t, o_w = 2 * (K + 1), 2 * (K + 1) + n * K
        o_e = o_w + G * K
        index, scale = [], []
        for k in range(K):
            prev_t = o_t + n * (k - 1) + n - 1 if k else -1
            prev_w = list(range(o_w + G * (k - 1), o_w + G * k)) if k else [-1] * G
            index.append([k, K + 1 + k, *range(o_t + n * k, o_t + n * (k + 1)), prev_t,
                          *range(o_w + G * k, o_w + G * (k + 1)), *prev_w, o_e + k])
            scale.append([SPEED_SCALE_MPS, GAP_SCALE_M, *[self.torque_scale] * (n + 1), *[1.0] * (2 * G + 1)])
        return np.array(index), np.array(scale)

    def with_case(self, case: OcpCase) -> Ocp:
        """The same NLP (and compiled solvers) on another case: of the same shape to solve it (a receding
        window), of any number of stages to roll a schedule out on it (`rollout`, `follow`)."""
        import copy

        if case.steps_per_stage != self.case.steps_per_stage:
            raise ValueError(f"a case of {case.steps_per_stage} steps per stage for an NLP of "
                             f"{self.case.steps_per_stage}")
        other = copy.copy(self)
        other.case = case
        return other

    def _params(self, eps: float, strict: bool) -> np.ndarray:
        c, K = self.case, self._layout[0]
        if c.n_stages != K:
            raise ValueError(f"a case of {c.n_stages} stages for an NLP of {K}")
        return np.concatenate([[eps, float(strict), c.torque_prev, c.shift_prev], self._w_prev(),
                               c.lead_advance_m.ravel(),
                               c.lead_speed_mps.ravel(), c.lead_accel_mps2.ravel()])

    def _w_prev(self) -> np.ndarray:
        """The gear weights of the stage before the case (its gear's, unless given)."""
        c = self.case
        return one_hot(np.array([c.gear0]), self.truck.n_gears)[0] if c.w_prev is None else np.asarray(c.w_prev, float)

    def _bounds(self, fixed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        K, G = self._layout
        c, t, n = self.case, self.truck, self.case.steps_per_stage
        inf = np.inf
        lo = [np.r_[c.v0 / SPEED_SCALE_MPS, np.zeros(K)], np.r_[c.z0 / GAP_SCALE_M, np.zeros(K)],
              -t.brake_limit_nm / self.torque_scale * np.ones(K * n)]
        hi = [np.r_[c.v0 / SPEED_SCALE_MPS, inf * np.ones(K)],
              np.r_[c.z0 / GAP_SCALE_M, c.gap_max_m / GAP_SCALE_M * np.ones(K)], inf * np.ones(K * n)]
        lo.append(np.zeros(G * K) if fixed is None else fixed.ravel())
        hi.append(np.ones(G * K) if fixed is None else fixed.ravel())
        if c.tube is not None:  # the nodes after the first (fixed at the start) inside the tube
            lo[0][1:] = np.maximum(c.tube[1:, 0], 0.0) / SPEED_SCALE_MPS
            hi[0][1:] = c.tube[1:, 1] / SPEED_SCALE_MPS
            lo[1][1:] = np.maximum(c.tube[1:, 2], 0.0) / GAP_SCALE_M
            hi[1][1:] = np.minimum(c.tube[1:, 3], c.gap_max_m) / GAP_SCALE_M
        if fixed is not None:  # the plant's lugging rule: an upshift only where the new gear keeps idle speed
            gears = np.r_[c.gear0, np.argmax(fixed, axis=1) + 1]
            up = np.flatnonzero(gears[2:] > gears[1:-1]) + 1  # stage k ≥ 1 upshifts: its start node k
            idle = t.model.maps.idle_speed_radps * t.model.params.vehicle.wheel_radius_m
            lo[0][up] = np.maximum(lo[0][up], idle / t.ratios[gears[up + 1] - 1] / SPEED_SCALE_MPS)
        lo.append(-inf * np.ones(K))  # the engaged share: held by its equality
        hi.append(inf * np.ones(K))
        return np.concatenate(lo), np.concatenate(hi)

    def solve(self, guess: Guess, gears: np.ndarray | None = None, warm: bool = False,
              steps: tuple[float, ...] | None = None) -> OcpSolution:
        """Relaxed (gears None) or with these integer gears. From a rough guess: through the continuation on
        the reward's ε, each solve from the last one's point (the status is the last solve's, the iterations
        the sum; `steps`: another continuation); warm (the guess near an optimum): one solve at the final ε
        that keeps the point."""
        import time

        K, G = self._layout
        fixed = None if gears is None else one_hot(gears, G)
        lbx, ubx = self._bounds(fixed)
        x = np.clip(self._pack(guess), lbx, ubx)
        iters, t0 = 0, time.perf_counter()
        # the continuation's later solves start cold too: a barrier kept small from a loose-ε optimum stays
        # in its basin, and the tight-ε optimum it ends in is a worse bound
        eps = steps or EPS_CONTINUATION
        plan = [(self.warm_solver, EPS_ABS)] if warm else \
            [(self.rough_solver, e) for e in eps[:-1]] + [(self.solver, eps[-1])]
        for solver, e in plan:
            res = solver(x0=x, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, p=self._params(e, gears is not None))
            st = solver.stats()
            iters += int(st.get("iter_count", 0))
            for name in IPOPT_TIMES:
                self.times[name] = self.times.get(name, 0.0) + float(st.get(name, 0.0))
            x = np.asarray(res["x"]).ravel()
        return self._solution(x, st.get("return_status", "?"), iters, time.perf_counter() - t0)

    def violation_by_group(self, sol: OcpSolution, strict: bool) -> dict[str, float]:
        """The largest violation of each constraint group (continuity in scaled units, the stage rows in
        theirs) of the relaxed NLP, or (strict) of the one with the gears fixed: where an unsolved NLP is
        infeasible."""
        g = np.asarray(self._g(self._pack(as_guess(sol)), self._params(EPS_ABS, strict))).ravel()
        viol = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        ends = np.cumsum(list(self.groups.values()))
        return {name: float(np.max(viol[end - size:end], initial=0.0))
                for (name, size), end in zip(self.groups.items(), ends, strict=True)}

    def constraint_violation(self, sol: OcpSolution, strict: bool) -> float:
        return max(self.violation_by_group(sol, strict).values())

    def bound_violation(self, guess: Guess, gears: np.ndarray | None = None) -> float:
        """How far a point lies outside the variables' bounds (the tube, the limits), in the NLP's units."""
        lbx, ubx = self._bounds(None if gears is None else one_hot(gears, self.truck.n_gears))
        x = self._pack(guess)
        return float(np.max(np.maximum(np.maximum(lbx - x, x - ubx), 0.0), initial=0.0))

    def _pack(self, g: Guess) -> np.ndarray:
        c = self.case
        e = np.asarray(self._engaged_share(np.asarray(g.weights, float).T, self._w_prev(), c.shift_prev)).ravel()
        return np.concatenate([g.speed / SPEED_SCALE_MPS, g.gap / GAP_SCALE_M, np.ravel(g.torque) / self.torque_scale,
                               g.weights.ravel(), e])

    def _split(self, x: np.ndarray):
        K, G = self._layout
        n = self.case.steps_per_stage
        V, Z, tau, W, _ = np.split(x, np.cumsum([K + 1, K + 1, K * n, G * K]))
        return V * SPEED_SCALE_MPS, Z * GAP_SCALE_M, tau.reshape(K, n) * self.torque_scale, W.reshape(K, G)

    def _solution(self, x: np.ndarray, status: str, iters: int, wall: float) -> OcpSolution:
        V, Z, T, W = self._split(x)
        *outs, terms, speeds = self._outputs(x, self._params(EPS_ABS, False))  # strict: the rows only
        rew_k, fuel_k, dist_k, err_k, S = (np.asarray(o).ravel() for o in outs)
        return OcpSolution(V, Z, T, W, S, float(rew_k.sum()), float(fuel_k.sum()), float(dist_k.sum()),
                           float(err_k.sum()), self.n_steps, status, iters, wall, rew_k, fuel_k, dist_k, err_k,
                           np.asarray(terms).T, np.r_[V[0], np.asarray(speeds).T.ravel()])

    def _engaged(self, gears: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The one-hot weights (K + 1, G; the case's gear first) and each stage's engaged share of an integer
        schedule."""
        c = self.case
        shift = (np.diff(np.r_[c.gear0, gears]) != 0).astype(float)
        return one_hot(np.r_[c.gear0, gears], self.truck.n_gears), 1.0 - shift - np.r_[c.shift_prev, shift[:-1]]

    def rollout(self, torque: np.ndarray, gears: np.ndarray) -> tuple[OcpSolution, float]:
        """A schedule (torques per plant step (K, n), integer gears; any number of stages of the case) simulated
        on the NLP's own model from the case's start: its solution and its largest constraint violation (≤ 0
        within tolerance: feasible; a shift started during a shift counts 1), the traction limit the strict one
        (`traction_cap`) an integer schedule keeps on the plant."""
        c, G = self.case, self.truck.n_gears
        torque, gears = np.asarray(torque, float), np.asarray(gears, int)
        K = len(torque)
        w, e = self._engaged(gears)
        v, z = [c.v0], [c.z0]
        per, terms, speeds = np.zeros((K, 4)), np.zeros((K, 5)), [c.v0]
        worst = -np.inf
        for k in range(K):
            prev = torque[k - 1, -1] if k else c.torque_prev
            out = self.stage.function(v[-1], z[-1], torque[k], prev, w[k + 1], w[k], e[k], c.lead_advance_m[k],
                                      c.lead_speed_mps[k], c.lead_accel_mps2[k], EPS_ABS, 1.0)
            v.append(float(out[0]))
            z.append(float(out[1]))
            per[k] = [float(out[i]) for i in (2, 3, 4, 5)]
            terms[k] = np.asarray(out[7]).ravel()
            speeds.extend(np.asarray(out[8]).ravel())
            worst = max(worst, float(np.max(np.asarray(out[6]))))
        shift = (np.diff(np.r_[c.gear0, gears]) != 0).astype(float)
        worst = max(worst, float(np.max(shift + np.r_[c.shift_prev, shift[:-1]], initial=0.0)) - 1.0, -min(z),
                    float(np.max(-self.truck.brake_limit_nm - torque)))
        sol = OcpSolution(np.array(v), np.array(z), torque, one_hot(gears, G), shift, float(per[:, 0].sum()),
                          float(per[:, 1].sum()), float(per[:, 2].sum()), float(per[:, 3].sum()), torque.size,
                          "evaluated", 0, 0.0, per[:, 0], per[:, 1], per[:, 2], per[:, 3], terms, np.array(speeds))
        return sol, worst

    def follow(self, speed: np.ndarray, gears: np.ndarray, torque: np.ndarray,
               gap: np.ndarray | None = None) -> np.ndarray:
        """Torques per plant step (K, n) that drive the NLP's model along a profile per plant step (K·n + 1
        speeds, e.g. the reference's) in these gears, each the one reaching the next step's target speed
        (secant steps from `torque`, (K, n)) or the largest below it that keeps the step's rows and strict
        traction limit (bisection), never below the braking limit: a consistent start for the NLP (its
        continuity holds), feasible wherever the profile's own controls allow. With the profile's gaps (K·n + 1)
        the target is the profile's speed plus FOLLOW_GAP_GAIN times the gap's error: the model then keeps the
        profile's position too (without it, the speed lost where the model's traction or shift timing differs
        from the plant's was never made up: 9.8 m behind the reference after 1 000 s of ARTEMIS Urban, and the
        IDM's demand of that gap is not the reference's)."""
        c, step = self.case, self.stage.step
        K, n = np.shape(torque)
        lo_t = -self.truck.brake_limit_nm
        w, e = self._engaged(gears)
        v, z = c.v0, c.z0
        out = np.empty((K, n))
        for k in range(K):
            for j in range(n):
                i = k * n + j
                args = (w[k + 1], e[k], c.lead_advance_m[k, j], c.lead_speed_mps[k, j], c.lead_accel_mps2[k, j])

                def run(t: float, v=v, z=z, args=args):
                    return step(v, z, t, *args)

                t = float(torque[k, j])
                target = float(speed[i + 1])
                if gap is not None:
                    target += float(np.clip(FOLLOW_GAP_GAIN * (z - gap[i]), -FOLLOW_MAX_OFFSET_MPS,
                                            FOLLOW_MAX_OFFSET_MPS))
                    target = max(target, 0.0)
                for _ in range(3):
                    a, b = float(run(t)[0]), float(run(t + 50.0)[0])
                    if abs(b - a) < 1e-9:
                        break
                    t = max(t + 50.0 * (target - a) / (b - a), lo_t)
                if float(run(t)[2]) > 0.0 and float(run(lo_t)[2]) <= 0.0:
                    lo, hi = lo_t, t
                    for _ in range(30):
                        mid = 0.5 * (lo + hi)
                        lo, hi = (mid, hi) if float(run(mid)[2]) <= 0.0 else (lo, mid)
                    t = lo
                o = run(t)
                v, z = float(o[0]), float(o[1])
                out[k, j] = t
        return out

    def evaluate(self, guess: Guess) -> OcpSolution:
        """The objective and metrics of a trajectory as given (its nodes need not be consistent)."""
        return self._solution(self._pack(guess), "evaluated", 0, 0.0)


def step_gaps(case: OcpCase, step_speed: np.ndarray) -> np.ndarray:
    """The gaps per plant step (K·n + 1) of a trajectory of speeds per plant step on the case, integrated as
    the model integrates them (the trapezoid, as the FMU's distance)."""
    v = np.asarray(step_speed, float)
    travel = case.lead_advance_m.ravel()[: len(v) - 1] - 0.5 * case.step_s * (v[:-1] + v[1:])
    return case.z0 + np.r_[0.0, np.cumsum(travel)]


def as_guess(sol: OcpSolution) -> Guess:
    return Guess(sol.speed, sol.gap, sol.torque, sol.weights)


def ecbf_rows(equations: FilterEquations) -> ca.Function:
    """(x = [z, v, v_l], d = a_l, w = [m, θ]) -> (a, c) of the filter's rows a·T ≥ c
    (ecoassist/safety/qp.py `FilterEquations.rows`)."""
    s = equations.system
    return ca.Function("ecbf_rows", [s.x, s.d, s.w], [ca.vertcat(*(r.lglf for r in equations.rows)),
                                                       ca.vertcat(*(r.bound - r.drift for r in equations.rows))])
