"""Tier B of the bound: the paper's reward (eq. 1) maximised by direct multiple shooting (CasADi, IPOPT),
with the driver's IDM in the loop, full preview of the lead and the gears relaxed by partial outer
convexification.

Grid: the agent's stages (0.5 s), each held torque T_k and gear weights w_k (w_k,g ≥ 0, Σ_g w_k,g = 1),
and the shooting nodes (v_k, z_k) at the stage boundaries; inside a stage the plant steps (0.1 s) are
integrated explicitly (v' = a, z' = v_l − v, the lead's true travel per step: full preview) and each one
earns the world's reward (ecoassist/world/reward.py `reward_terms`, the same weights and normalizers):
its acceleration error against the IDM demand of the truck's own state at the step's start, its
fuel rate at the step's end, the torque and gear change at the stage's first step (0 at the others), and
the power reserve. Convexified are the gear-dependent parts only: the reward's fuel and power-reserve
terms, the fuel and the traction limit are the w-weighted sums of their values in each gear; the
dynamics depend on the wheel torque only.

Shifts: s_k ∈ [0, 1] is a shift starting in stage k, s_k ≥ w_k,g − w_k−1,g for every g (1 at an
integer change), s_k + s_k−1 ≤ 1 (no shift during a shift); the traction is interrupted for two stages
(the 1 s shift time), the engaged share e_k = 1 − s_k − s_k−1 weighting the engaged and the shifting
(no engine torque, idle fuel) branch. Shift feasibility in the relaxation: no gear weight above its
governor speed; the lugging rule and the shift's start on a stage boundary are left to the rounding
(`rounding.py`), so the relaxation is looser than any integer schedule, as a bound must be.

The ECBF rows (the filter's design, ecoassist/safety/qp.py `FilterDesign.rows`, a·T ≥ c) hold at every
plant step with the lead's true acceleration; the filter itself uses its radar estimate.

Smoothing (stated, the model's kinks): |x| → √(x² + ε²) − ε (exact at 0); max → ½(a + b + √((a−b)² + ε²))
(never below max: an upper approximation, looser for limits); the engine maps as cubic B-splines of
the same grid data (the FMU interpolates bilinearly); the IDM's approach term switched on below
approach_gap by a logistic ramp of 1 m; the launch-gear rule's clutch-open region as a ramp of
LAUNCH_RAMP_RADPS below the lock speed (traction allowed there: looser). Not modelled: the engine
brake's extra torque beyond the service brakes (a restriction of hard braking only), the fuel cut's
step below the motoring curve (the map runs on to its lowest torque, where its fuel is 0), and the
standstill clamp (holding still takes the rolling resistance's torque; a few N·m at the engine).
The lead is taken in radar range throughout (checked by the caller).

A local optimum of a non-convex NLP is not a certificate: the bound is the best of the relaxed solves
(from the reference and from the rounded schedule), checked against brute force on a tiny case
(tests/bound/test_tier_b.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ecoassist.models.truck import TruckModel, resistance_force
from ecoassist.world.driver import MAX_DEMANDED_DECEL_MPS2, DriverParams
from ecoassist.world.reward import RewardConfig

EPS_ABS = 1e-2  # ε of the smooth |x| in the reward (in each term's normalised units)
LAUNCH_RAMP_RADPS = 10.0
LN10 = math.log(10.0)


def sabs(x, eps: float = EPS_ABS):
    """A smooth |x|, exact at 0."""
    return ca.sqrt(x**2 + eps**2) - eps


def smax(a, b, eps: float):
    """A smooth max, never below max(a, b), within ε/2 of it."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + eps**2))


def smin(a, b, eps: float):
    return a + b - smax(a, b, eps)


def decay(x):
    """0.1^x, the reward's shape."""
    return ca.exp(-LN10 * x)


@dataclass(frozen=True)
class RewardScales:
    """The world's reward: its config, the normalizers it resolved and the power reserve's a_req(v) fit."""

    cfg: RewardConfig
    fuel_norm_gps: float
    torque_norm_nm: float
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


def _fuel_basis(omega, torque, degree: int = FUEL_DEGREE) -> list:
    """Monomials of the scaled engine speed and torque (scaling keeps the fit well conditioned)."""
    ws, ts = (omega - 170.0) / 100.0, torque / 500.0
    return [ws**i * ts**j for i in range(degree + 1) for j in range(degree + 1 - i)]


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


def stage_model(truck: Truck, case: OcpCase, driver: DriverParams, rew: RewardScales, rows: ca.Function) -> StageModel:
    """(v, z, T, T_prev, w, w_prev, e, lead advance, speed, accel) -> (v_end, z_end, reward, fuel, distance,
    squared tracking error, inequalities ≤ 0). `rows`: (x = [z, v, v_l], d = a_l, w = [m, θ]) -> (a, c)."""
    c = truck.constants()
    maps, smooth = truck.model.maps, truck.maps
    idle, gov = maps.idle_speed_radps, maps.governor_speed_radps
    ratios = truck.ratios
    G, n, h = truck.n_gears, case.steps_per_stage, case.step_s
    m, grade = case.mass_kg, case.grade_rad
    launch_max = truck.model.launch_gear_max
    cfg = rew.cfg
    k1, k2, k3 = rew.a_req

    v, z, T, Tp, e = (ca.SX.sym(s) for s in ("v", "z", "T", "T_prev", "e"))
    w, wp = ca.SX.sym("w", G), ca.SX.sym("w_prev", G)
    adv, vl, al = ca.SX.sym("adv", n), ca.SX.sym("vl", n), ca.SX.sym("al", n)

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

    # the engine torque of a wheel torque: T/(i η) in traction, T η/i in braking (smooth blend of 5 N·m)
    t_pos, t_neg = smax(T, 0.0, 5.0), smin(T, 0.0, 5.0)

    def engine(vv, g: int):
        """(engine speed, full-load torque, engine torque, fuel rate engaged, fuel rate shifting) in gear g."""
        ratio = float(ratios[g])
        _, omega = engine_speed(vv, g)
        t_max = smooth.full_load_torque(omega)
        t_e = (t_pos / c["eta"] + t_neg * c["eta"]) / ratio
        t_fuel = smax(t_e, smooth.motoring_torque(omega), 5.0)  # below the motoring curve: fuel cut
        f_eng = smax(smooth.fuel_rate(omega, t_fuel), 0.0, 0.02)
        f_shift = smax(smooth.fuel_rate(omega, 0.0), 0.0, 0.02)
        return omega, t_max, t_e, f_eng, f_shift

    def traction_cap(vv):
        """Σ_g w_g · (largest wheel torque in gear g at speed vv)."""
        cap = 0
        for g in range(G):
            ratio = float(ratios[g])
            sync, omega = engine_speed(vv, g)
            t_full = smooth.full_load_torque(omega) * ratio * c["eta"]
            if g + 1 > launch_max:  # the clutch is open below its lock speed: a ramp of LAUNCH_RAMP below it
                t_full = t_full * smin(smax((sync - idle) / LAUNCH_RAMP_RADPS + 1.0, 0.0, 0.05), 1.0, 0.05)
            cap += w[g] * t_full
        return cap

    def p_req(vv):
        return m * vv * smax(k1 / (1.0 + k2 * k3 ** (-vv)), 0.0, 0.01)

    def power_reserve(p_res, preq):
        return cfg.w_pr * decay(smax((preq - p_res) / (preq + 1.0), 0.0, 0.01))

    reward = dist = err2 = 0
    ineq = []
    vv, zz = v, z
    speeds = [v]
    fuel_norm, torque_norm = rew.fuel_norm_gps, rew.torque_norm_nm
    gear_no = ca.DM(np.arange(1, G + 1))
    # delivered wheel torque: the engaged share passes T, the shifting share the brakes' part of it only
    t_wheel = e * T + (1 - e) * t_neg
    for j in range(n):
        a_des = demand(vv, zz, vl[j])
        a_rows, c_rows = rows(ca.vertcat(zz, vv, vl[j]), al[j], ca.vertcat(m, grade))
        ineq.append(c_rows - a_rows * t_wheel)  # the ECBF rows a·T ≥ c, in m/s²
        v_next = smax(vv + h * accel(vv, t_wheel), 0.0, 0.01)  # no rolling backwards (the FMU's clamp)
        a = (v_next - vv) / h
        zz = zz + adv[j] - 0.5 * h * (vv + v_next)
        reward += cfg.w_a * decay(sabs((a - a_des) / cfg.accel_norm_mps2))
        dist += 0.5 * h * (vv + v_next)
        err2 += (a - a_des) ** 2
        vv = v_next
        speeds.append(vv)
    for speed in (v, vv):  # the traction limit at the stage's start and end
        ineq.append((T - e * traction_cap(speed)) / truck.brake_limit_nm)
    # the gear-dependent terms once per stage, at the speed of its mean reward time (the fuel rate and the
    # power reserve are read after each plant step: at 1..n steps, on average after (n + 1) / 2)
    v_mid = speeds[(n + 1) // 2]
    r_f = r_pr = f_rate = 0
    preq = p_req(v_mid)
    for g in range(G):
        omega, t_max, t_e, f_eng, f_shift = engine(v_mid, g)
        f_rate += w[g] * (e * f_eng + (1 - e) * f_shift)
        r_f += w[g] * cfg.w_f * (e * decay(f_eng / fuel_norm) + (1 - e) * decay(f_shift / fuel_norm))
        r_pr += w[g] * (e * power_reserve(smax(t_max - t_e, 0.0, 5.0) * omega, preq)
                        + (1 - e) * power_reserve(t_max * omega, preq))
    r_t = cfg.w_T * decay(sabs((T - Tp) / torque_norm, 1e-3))  # the torque and gear change: the first step
    r_g = cfg.w_g * decay(sabs(ca.dot(gear_no, w - wp) / cfg.gear_norm))
    reward += n * (r_f + r_pr) + r_t + r_g + (n - 1) * (cfg.w_T + cfg.w_g)
    fuel_g = n * h * f_rate
    for g in range(G):  # no gear weight beyond its governor speed (at the stage's start and end)
        for speed in (v, vv):
            ineq.append(w[g] * (speed / c["r"] * float(ratios[g]) - gov) / gov)
    g_vec = ca.vertcat(*ineq)
    fn = ca.Function("stage", [v, z, T, Tp, w, wp, e, adv, vl, al],
                     [vv, zz, reward, fuel_g, dist, err2, g_vec],
                     ["v", "z", "T", "T_prev", "w", "w_prev", "e", "adv", "vl", "al"],
                     ["v_end", "z_end", "reward", "fuel_g", "distance_m", "err2", "ineq"])
    return StageModel(fn, g_vec.numel())


@dataclass
class OcpSolution:
    """A solve's trajectory: nodes (K+1), stages (K), and what the objective and the metrics need."""

    speed: np.ndarray
    gap: np.ndarray
    torque: np.ndarray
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
        from ecoassist.world.metrics import GALLON_L, MILE_M

        litres = self.fuel_g / 1000.0 / fuel_density_kgpl
        return (self.distance_m / MILE_M) / (litres / GALLON_L) if litres > 0 else math.nan

    def as_dict(self, fuel_density_kgpl: float) -> dict:
        return {"reward_mean": self.reward_mean, "reward_sum": self.reward, "mpg": self.mpg(fuel_density_kgpl),
                "a_rms": self.a_rms, "fuel_g": self.fuel_g, "distance_m": self.distance_m,
                "z_min": float(np.min(self.gap)), "shifts": int(np.count_nonzero(np.diff(np.r_[self.gears[:1],
                                                                                              self.gears]))),
                "integrality_gap": self.integrality_gap, "status": self.status, "iterations": self.iterations,
                "solve_wall_s": self.wall_s}


@dataclass(frozen=True)
class Guess:
    """An initial trajectory (e.g. the reference's, or a previous solve's)."""

    speed: np.ndarray  # (K+1,)
    gap: np.ndarray  # (K+1,)
    torque: np.ndarray  # (K,)
    weights: np.ndarray  # (K, G)
    shift: np.ndarray  # (K,)


def one_hot(gears: np.ndarray, n_gears: int) -> np.ndarray:
    return np.eye(n_gears)[np.asarray(gears, int) - 1]


def shift_starts(gears: np.ndarray, gear0: int) -> np.ndarray:
    return (np.diff(np.r_[gear0, gears]) != 0).astype(float)


class Ocp:
    """The NLP over one case: built once, solved relaxed or with the gears fixed."""

    def __init__(self, truck: Truck, case: OcpCase, driver: DriverParams, rew: RewardScales, rows: ca.Function,
                 ipopt: dict | None = None) -> None:
        self.truck, self.case = truck, case
        K, G = case.n_stages, truck.n_gears
        self.stage = stage_model(truck, case, driver, rew, rows)
        V, Z = ca.MX.sym("V", 1, K + 1), ca.MX.sym("Z", 1, K + 1)
        tau, W, S = ca.MX.sym("tau", 1, K), ca.MX.sym("W", G, K), ca.MX.sym("S", 1, K)
        self.torque_scale = truck.brake_limit_nm  # the torque is a variable in units of the braking limit
        T = tau * self.torque_scale
        w0 = ca.DM(one_hot(np.array([case.gear0]), G).T)
        W_prev = ca.horzcat(w0, W[:, :-1])
        S_prev = ca.horzcat(ca.DM.zeros(1, 1), S[:, :-1])
        T_prev = ca.horzcat(ca.DM.zeros(1, 1), T[:, :-1])
        E = 1 - S - S_prev
        F = self.stage.function.map(K)
        out = F(V[:, :-1], Z[:, :-1], T, T_prev, W, W_prev, E, case.lead_advance_m.T, case.lead_speed_mps.T,
                case.lead_accel_mps2.T)
        v_end, z_end, rew_k, fuel_k, dist_k, err_k, ineq = out
        self.n_steps = K * case.steps_per_stage
        x = ca.veccat(V, Z, tau, W, S)
        self._layout = (K, G)
        g = [V[:, 1:] - v_end, Z[:, 1:] - z_end, ca.vec(ineq), ca.sum1(W) - 1,
             ca.vec(ca.repmat(S, G, 1) - (W - W_prev)), S + S_prev]
        n_cont = 2 * K
        n_ineq = self.stage.n_ineq * K
        inf = np.inf
        self.lbg = np.r_[np.zeros(n_cont), -inf * np.ones(n_ineq), np.zeros(K), np.zeros(G * K), -inf * np.ones(K)]
        self.ubg = np.r_[np.zeros(n_cont), np.zeros(n_ineq), np.zeros(K), np.inf * np.ones(G * K), np.ones(K)]
        scale = self.n_steps  # the objective per plant step: O(1) for IPOPT
        nlp = {"x": x, "f": -ca.sum2(rew_k) / scale, "g": ca.veccat(*g)}
        self._g = ca.Function("g", [x], [nlp["g"]])
        opts = {"expand": True, "ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": 600, "ipopt.tol": 1e-5,
                "ipopt.acceptable_tol": 1e-3, "ipopt.acceptable_iter": 5, "ipopt.mu_strategy": "adaptive"}
        opts.update(ipopt or {})
        self.solver = ca.nlpsol("tier_b", "ipopt", nlp, opts)
        self._outputs = ca.Function("outputs", [x], [rew_k, fuel_k, dist_k, err_k])

    def _bounds(self, fixed: Guess | None) -> tuple[np.ndarray, np.ndarray]:
        K, G = self._layout
        c, t = self.case, self.truck
        inf = np.inf
        lo = [np.r_[c.v0, np.zeros(K)], np.r_[c.z0, np.zeros(K)], -t.brake_limit_nm / self.torque_scale * np.ones(K)]
        hi = [np.r_[c.v0, inf * np.ones(K)], np.r_[c.z0, inf * np.ones(K)], inf * np.ones(K)]
        if fixed is None:
            lo += [np.zeros(G * K), np.zeros(K)]
            hi += [np.ones(G * K), np.ones(K)]
        else:
            wf, sf = fixed.weights.ravel(), fixed.shift
            lo += [wf, sf]
            hi += [wf, sf]
        return np.concatenate(lo), np.concatenate(hi)

    def solve(self, guess: Guess, fixed: Guess | None = None) -> OcpSolution:
        """Relaxed (fixed None) or with the gear weights and shift starts of `fixed`."""
        import time

        K, G = self._layout
        x0 = self._pack(guess)
        lbx, ubx = self._bounds(fixed)
        x0 = np.clip(x0, lbx, ubx)
        t0 = time.perf_counter()
        res = self.solver(x0=x0, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        st = self.solver.stats()
        x = np.asarray(res["x"]).ravel()
        return self._solution(x, st.get("return_status", "?"), int(st.get("iter_count", -1)), wall)

    def _pack(self, g: Guess) -> np.ndarray:
        return np.concatenate([g.speed, g.gap, g.torque / self.torque_scale, g.weights.ravel(), g.shift])

    def _split(self, x: np.ndarray):
        K, G = self._layout
        i = np.cumsum([K + 1, K + 1, K, G * K])
        V, Z, tau, W, S = np.split(x, i)
        return V, Z, tau * self.torque_scale, W.reshape(K, G), S

    def _solution(self, x: np.ndarray, status: str, iters: int, wall: float) -> OcpSolution:
        V, Z, T, W, S = self._split(x)
        rew_k, fuel_k, dist_k, err_k = (np.asarray(o).ravel() for o in self._outputs(x))
        return OcpSolution(V, Z, T, W, S, float(rew_k.sum()), float(fuel_k.sum()), float(dist_k.sum()),
                           float(err_k.sum()), self.n_steps, status, iters, wall, rew_k)

    def rollout(self, torque: np.ndarray, gears: np.ndarray) -> tuple[OcpSolution, float]:
        """A schedule (stage torques, integer gears) simulated on the NLP's own model from the start:
        its solution and its largest constraint violation (≤ 0 within tolerance: feasible)."""
        K, G = self._layout
        c, f = self.case, self.stage.function
        w = one_hot(gears, G)
        s = shift_starts(gears, c.gear0)
        e = 1.0 - s - np.r_[0.0, s[:-1]]
        v, z = [c.v0], [c.z0]
        worst = 0.0
        for k in range(K):
            out = f(v[-1], z[-1], torque[k], torque[k - 1] if k else 0.0, w[k], w[k - 1] if k else one_hot(
                np.array([c.gear0]), G)[0], e[k], c.lead_advance_m[k], c.lead_speed_mps[k], c.lead_accel_mps2[k])
            v.append(float(out[0]))
            z.append(float(out[1]))
            worst = max(worst, float(np.max(np.asarray(out[6]))))
        sol = self.evaluate(Guess(np.array(v), np.array(z), np.asarray(torque, float), w, s))
        worst = max(worst, float(np.max(np.r_[0.0, s[1:] + s[:-1] - 1.0])), -float(np.min(e)), -min(z),
                    float(np.max(-self.truck.brake_limit_nm - np.asarray(torque))))
        return sol, worst

    def evaluate(self, guess: Guess) -> OcpSolution:
        """The objective and metrics of a trajectory as given (its nodes need not be consistent)."""
        return self._solution(self._pack(guess), "evaluated", 0, 0.0)

    def constraint_violation(self, sol: OcpSolution) -> float:
        g = np.asarray(self._g(self._pack(as_guess(sol)))).ravel()
        return float(np.max(np.r_[0.0, self.lbg - g, g - self.ubg]))


def as_guess(sol: OcpSolution) -> Guess:
    return Guess(sol.speed, sol.gap, sol.torque, sol.weights, sol.shift)


def ecbf_rows(design) -> ca.Function:
    """(x = [z, v, v_l], d = a_l, w = [m, θ]) -> (a, c) of the filter design's rows a·T ≥ c
    (ecoassist/safety/qp.py `FilterDesign.rows`)."""
    s = design.system
    return ca.Function("ecbf_rows", [s.x, s.d, s.w], [ca.vertcat(*(r.lglf for r in design.rows)),
                                                       ca.vertcat(*(r.bound - r.drift for r in design.rows))])
