"""Tier A of the bound: dynamic programming over gear x shift phase x (speed, gap) with the driver's
IDM in the loop.

The problem, for a tracking weight λ [g per (m/s²)²·s]:

    min  Σ_k  fuel_k + λ (a_k − a_des,k)² Δt  −  f̄ · (extra distance at the end)

over the gear requests and accelerations of the stages k (Δt = 0.5 s, the agent's step), where
a_des,k = IDM(v_k, v_l,k, z_k) (ecoassist/world/driver.py) is the demand of the truck's *own* state, so
falling behind makes the driver ask for more, as in the closed loop. f̄ is the reference's fuel per
metre: the end term makes fuel and distance trade as in MPG.

Model (models/truck.py through `ArrayPowertrain`), and what differs from the FMU:
- each stage holds one wheel torque, computed from the stage's acceleration at the node's speed; the
  acceleration is taken constant over the stage (the FMU integrates the speed-dependent resistance;
  with the paper's C_d = 0.08 the aero term changes by < 0.1 % of the force over a stage);
- the fuel rate is evaluated at the stage's mid speed (the FMU integrates it by RK4 at 25 ms);
- limits: full load per gear at the node's speed and no more than the governor speed by the stage's
  end, the launch-gear rule (no traction above launch_gear_max below the lock
  speed), the braking limit, no rolling backwards; the FMU's shift rule (no over-speed, no lugging
  upshift, any gear reachable) at the node's speed; a shift interrupts traction for two stages
  (= the 1 s shift time), in the target gear at zero engine torque, brakes only;
- shifts start on the 0.5 s grid only (a restriction: controllers may shift at any 0.1 s step);
- safety: the torque is bounded by the filter's own ECBF rows (ecoassist/safety, closed form)
  at each node, with the lead's true mean acceleration over the stage (full preview) in place of
  the filter's radar estimate;
- the state lives on a tube around a reference trajectory (the baseline's): speed ± `speed_halfwidth`,
  and the gap on a logarithmic grid, ln(z + c) within ln(z_ref + c) ± `gap_log_halfwidth` (fine near
  the minimum gap, where the driver's demand and the ECBF row change fastest, coarse far behind);
  leaving the tube is penalised, values between nodes are interpolated bilinearly in (v, ln(z + c));
  the controls are offsets u from the demand, a = clip(a_des + u, limits).

The backward pass gives the value functions; the forward pass (`rollout`) re-decides at the exact
(off-grid) state each stage with those values, so its schedule is one the model can drive, and its
fuel, distance and tracking error are what the front reports.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ecoassist.bound.powertrain import ArrayPowertrain

BIG = 1e6  # value of an infeasible option (finite, so that interpolation stays defined)


class DpSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    stage_s: float = Field(0.5, gt=0, le=2.0, description="stage length; a shift lasts shift_time / stage_s stages")
    speed_halfwidth_mps: float = Field(3.0, gt=0, description="tube half-width in speed around the reference")
    n_speed: int = Field(21, ge=3, description="speed nodes")
    gap_log_halfwidth: float = Field(0.7, gt=0, le=3, description="tube half-width in ln(gap + c)")
    gap_offset_m: float = Field(2.0, gt=0, description="c of the gap grid ln(z + c)")
    n_gap: int = Field(17, ge=3, description="gap nodes")
    offsets_mps2: tuple[float, ...] = Field(
        (-1.0, -0.6, -0.3, -0.15, -0.05, 0.0, 0.05, 0.15, 0.3, 0.6, 1.0),
        description="controls: acceleration offsets from the driver's demand")
    tube_penalty: float = Field(100.0, gt=0, description="cost per m/s (or per 0.1 of ln(gap + c)) outside the tube")


@dataclass(frozen=True)
class Stages:
    """Everything about the episode that does not depend on λ, on the stage grid (K stages)."""

    dt: float
    lead_advance_m: np.ndarray  # (K,) lead travel over each stage
    v_lo: np.ndarray  # (K+1,) lowest speed node of each stage's tube
    dv: float
    y_mid: np.ndarray  # (K+1,) ln(reference gap + c): the tube's centre
    dy: float
    gap_offset_m: float
    a_des: np.ndarray  # (K+1, n_v, n_z) the driver's demand at the nodes
    t_hi: np.ndarray  # (K+1, n_v, n_z) the ECBF's largest wheel torque at the nodes
    fuel_per_m: float  # the reference's fuel per metre (g/m): the end term's price of distance
    shift_stages: int

    @property
    def n_stages(self) -> int:
        return len(self.lead_advance_m)

    def v_grid(self, k: int, n_v: int) -> np.ndarray:
        return self.v_lo[k] + self.dv * np.arange(n_v)

    def y_grid(self, k: int, n_z: int) -> np.ndarray:
        return self.y_mid[k] + self.dy * (np.arange(n_z) - (n_z - 1) / 2)

    def z_grid(self, k: int, n_z: int) -> np.ndarray:
        return np.exp(self.y_grid(k, n_z)) - self.gap_offset_m

    def y_of(self, z: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(z + self.gap_offset_m, 1e-6))


# (k, v, z) -> driver demand, (k, v, z) -> ECBF torque limit, both on arrays of equal shape
Demand = Callable[[int, np.ndarray, np.ndarray], np.ndarray]


def build_stages(settings: DpSettings, n_stages: int, lead_advance_m: np.ndarray, v_ref: np.ndarray,
                 z_ref: np.ndarray, demand: Demand, torque_limit: Demand, fuel_per_m: float,
                 shift_time_s: float) -> Stages:
    """The tube around (v_ref, z_ref) at the K+1 nodes and the demand and ECBF limit at its nodes."""
    s = settings
    shift_stages = int(round(shift_time_s / s.stage_s))
    if shift_stages != 2 or abs(shift_stages * s.stage_s - shift_time_s) > 1e-9:
        raise ValueError(f"the DP models a shift as two stages: shift time {shift_time_s} s needs stage_s = "
                         f"{shift_time_s / 2} s, not {s.stage_s}")
    dv = 2 * s.speed_halfwidth_mps / (s.n_speed - 1)
    dy = 2 * s.gap_log_halfwidth / (s.n_gap - 1)
    v_lo = np.maximum(np.asarray(v_ref, float) - s.speed_halfwidth_mps, 0.0)
    c = s.gap_offset_m
    y_mid = np.log(np.maximum(np.asarray(z_ref, float), 0.0) + c)
    vv = v_lo[:, None, None] + dv * np.arange(s.n_speed)[None, :, None]
    zz = np.exp(y_mid[:, None, None] + dy * (np.arange(s.n_gap) - (s.n_gap - 1) / 2)[None, None, :]) - c
    vv, zz = np.broadcast_arrays(vv, zz)
    a_des = np.empty(vv.shape)
    t_hi = np.empty(vv.shape)
    for k in range(n_stages + 1):
        a_des[k] = demand(k, vv[k], zz[k])
        t_hi[k] = torque_limit(k, vv[k], zz[k])
    return Stages(s.stage_s, np.asarray(lead_advance_m, float), v_lo, dv, y_mid, dy, c, a_des, t_hi,
                  float(fuel_per_m), shift_stages)


# --- one stage, all options (pure) --------------------------------------------------------------------


@dataclass(frozen=True)
class StageOptions:
    """Per option: acceleration, fuel [g], tracking error, next state; shape (G, n_v, n_z, n_u)."""

    accel: np.ndarray
    torque: np.ndarray
    fuel_g: np.ndarray
    err: np.ndarray
    v_next: np.ndarray
    z_next: np.ndarray


def stage_options(pt: ArrayPowertrain, v: np.ndarray, z: np.ndarray, a_des: np.ndarray, t_hi: np.ndarray,
                  offsets: np.ndarray, lead_advance: float, dt: float, engaged: bool) -> StageOptions:
    """All (gear, offset) options of one stage from the states (v[i], z[j]), i.e. a_des, t_hi: (n_v, n_z).

    engaged: the gear's clutch is closed (full load available); else a shift stage in that gear
    (no engine torque, brakes only)."""
    g = np.arange(pt.n_gears)[:, None, None, None]
    vv = v[None, :, None, None]
    brake = -pt.brake_limit_nm
    if engaged:
        # full load at the node's speed, and no more than the governor allows by the stage's end
        # (the full-load curve ends there: a gear cannot drive the truck past its governor speed)
        v_gov = pt.governor_radps * pt.wheel_radius_m / pt.ratios[g]
        t_gov = np.maximum(pt.torque_of_accel(vv, (v_gov - vv) / dt), 0.0)
        t_cap = np.minimum(t_hi[None, :, :, None], np.minimum(pt.max_traction(vv, g), t_gov))
    else:
        t_cap = np.minimum(t_hi[None, :, :, None], 0.0)
    t_cap = np.maximum(t_cap, brake)  # an infeasible row: the filter commands the braking limit
    want = pt.torque_of_accel(vv, a_des[None, :, :, None] + offsets[None, None, None, :])
    shape = (pt.n_gears, len(v), len(z), len(offsets))
    torque = np.broadcast_to(np.clip(want, brake, t_cap), shape)
    accel = np.maximum(pt.accel_of_torque(vv, torque), -vv / dt)  # no rolling backwards
    v_next = vv + accel * dt
    v_mid = 0.5 * (vv + v_next)
    fuel = pt.fuel_rate(v_mid, g, torque, engaged) * dt
    z_next = z[None, None, :, None] + lead_advance - v_mid * dt
    return StageOptions(accel, torque, fuel, accel - a_des[None, :, :, None], v_next, z_next)


@dataclass(frozen=True)
class Interp:
    """Bilinear interpolation weights of next states (shape S, leading axis = gear) on a node grid;
    outside the grid: the edge value plus `penalty` per unit outside. Weights in float32: the gathers
    and sums over every option and λ are the DP's hot loop, and memory-bound."""

    idx: np.ndarray  # flat index of the lower corner into value[g] raveled (G, n_v, n_z)
    w: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # weights of the corners 00, 01, 10, 11
    extra: np.ndarray
    n_z: int

    @classmethod
    def of(cls, grid: tuple[float, float, float, float], n_v: int, n_z: int, v: np.ndarray, yz: np.ndarray,
           penalty: float) -> Interp:
        """grid: (v0, dv, y0, dy); v and yz = ln(gap + c) of the next states."""
        v0, dv, y0, dy = grid
        x, y = (v - v0) / dv, (yz - y0) / dy
        xc, yc = np.clip(x, 0.0, n_v - 1.0), np.clip(y, 0.0, n_z - 1.0)
        i = np.minimum(xc.astype(np.intp), n_v - 2)
        j = np.minimum(yc.astype(np.intp), n_z - 2)
        g = np.arange(v.shape[0]).reshape((-1,) + (1,) * (v.ndim - 1))
        fx, fy = xc - i, yc - j
        w = tuple(a[..., None].astype(np.float32) for a in ((1 - fx) * (1 - fy), (1 - fx) * fy, fx * (1 - fy), fx * fy))
        extra = (penalty * (np.abs(x - xc) * dv + 10.0 * np.abs(y - yc) * dy))[..., None].astype(np.float32)
        return cls((g * n_v + i) * n_z + j, w, extra, n_z)  # type: ignore[arg-type]

    def __call__(self, value: np.ndarray, add: np.ndarray | None = None) -> np.ndarray:
        """value: (G, n_v, n_z, L) -> (*S, L) (λ last: each gather then reads contiguous rows), plus `add`."""
        f = np.ascontiguousarray(value, dtype=np.float32).reshape(-1, value.shape[-1])
        n, i = self.n_z, self.idx
        out = f.take(i, axis=0)
        out *= self.w[0]
        out += self.extra
        if add is not None:
            out += add
        for w, d in zip(self.w[1:], (1, n, n + 1), strict=True):
            c = f.take(i + d, axis=0)
            c *= w
            out += c
        return out


def allowed_shifts(pt: ArrayPowertrain, v: np.ndarray) -> np.ndarray:
    """(G_from, G_to, n_v): the FMU accepts a request from gear g to g' at speed v."""
    g_to = np.arange(pt.n_gears)[:, None]
    return np.stack([pt.shift_allowed(v[None, :], g, g_to) for g in range(pt.n_gears)])


# --- backward pass --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Solution:
    lams: np.ndarray  # (L,) the tracking weights solved together
    values: np.ndarray  # (K+1, G, 2, n_v, n_z, L) float32: value at phase 0 (engaged) and 1 (mid-shift)


def terminal_value(st: Stages, n_g: int, n_v: int, n_z: int) -> np.ndarray:
    """Fuel-equivalent of the distance short of the reference at the end (negative when ahead)."""
    z = st.z_grid(st.n_stages, n_z)
    z_ref = np.exp(st.y_mid[-1]) - st.gap_offset_m
    return np.broadcast_to(st.fuel_per_m * (z - z_ref), (n_g, 2, n_v, n_z)).copy()


def _next_grid(st: Stages, k: int, n_z: int) -> tuple[float, float, float, float]:
    return st.v_lo[k + 1], st.dv, st.y_mid[k + 1] - st.dy * (n_z - 1) / 2, st.dy


def _running(o: StageOptions, lams: np.ndarray, dt: float) -> np.ndarray:
    """The stage cost fuel + λ e² Δt of every option for every λ (last axis); a collision is infeasible."""
    base = o.fuel_g + BIG * (o.z_next <= 0.0)
    return (base[..., None] + (o.err**2 * dt)[..., None] * lams).astype(np.float32)


def solve(pt: ArrayPowertrain, st: Stages, settings: DpSettings, lams, progress=None) -> Solution:
    """The backward pass for several λ at once: what does not depend on λ (the options' fuel,
    next states and interpolation weights) is computed once per stage."""
    lams = np.atleast_1d(np.asarray(lams, float))
    n_v, n_z, n_g, n_l = settings.n_speed, settings.n_gap, pt.n_gears, len(lams)
    offsets = np.asarray(settings.offsets_mps2, float)
    K = st.n_stages
    values = np.empty((K + 1, n_g, 2, n_v, n_z, n_l), np.float32)
    values[K] = terminal_value(st, n_g, n_v, n_z)[..., None]
    pen = settings.tube_penalty
    for k in range(K - 1, -1, -1):
        v, z = st.v_grid(k, n_v), st.z_grid(k, n_z)
        nxt = values[k + 1]  # (G, 2, n_v, n_z, L)
        args = (v, z, st.a_des[k], st.t_hi[k], offsets, st.lead_advance_m[k], st.dt)
        grid = _next_grid(st, k, n_z)
        eng = stage_options(pt, *args, engaged=True)
        at = Interp.of(grid, n_v, n_z, eng.v_next, st.y_of(eng.z_next), pen)
        q_stay = at(nxt[:, 0], _running(eng, lams, st.dt)).min(axis=-2)  # (G, n_v, n_z, L)
        dis = stage_options(pt, *args, engaged=False)
        at = Interp.of(grid, n_v, n_z, dis.v_next, st.y_of(dis.z_next), pen)
        run = _running(dis, lams, st.dt)
        q_first = at(nxt[:, 1], run).min(axis=-2)
        q_second = at(nxt[:, 0], run).min(axis=-2)
        ok = allowed_shifts(pt, v)  # (G_from, G_to, n_v)
        q_shift = np.where(ok[:, :, :, None, None], q_first[None], np.inf).min(axis=1)
        values[k, :, 0] = np.minimum(np.minimum(q_stay, q_shift), BIG)
        values[k, :, 1] = np.minimum(q_second, BIG)
        if progress is not None:
            progress(1)
    return Solution(lams, values)


# --- forward pass -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Decision:
    gear: int  # 1-based gear of the stage (the target gear of a shift)
    offset: float  # u: the stage's acceleration offset from the demand
    accel: float
    torque: float
    fuel_g: float
    err: float
    v_next: float
    z_next: float
    phase_next: int


def decide(pt: ArrayPowertrain, st: Stages, settings: DpSettings, lam: float, next_values: np.ndarray, k: int,
           v: float, z: float, gear: int, phase: int, a_des: float, t_hi: float) -> Decision:
    """The best option at an exact state (v, z, gear, phase) of node k, with node k+1's values (G, 2, n_v, n_z)."""
    n_v, n_z = settings.n_speed, settings.n_gap
    offsets = np.asarray(settings.offsets_mps2, float)
    nxt = next_values[..., None].astype(float)  # (G, 2, n_v, n_z, 1)
    grid = _next_grid(st, k, n_z)
    va, za = np.array([v]), np.array([z])
    args = (va, za, np.array([[a_des]]), np.array([[t_hi]]), offsets, st.lead_advance_m[k], st.dt)
    pen, gi = settings.tube_penalty, gear - 1
    cands: list[tuple[float, int, int, StageOptions, int]] = []  # cost, gear idx, offset idx, options, next phase
    dis = stage_options(pt, *args, engaged=False)
    at_dis = Interp.of(grid, n_v, n_z, dis.v_next, st.y_of(dis.z_next), pen)
    run = dis.fuel_g + lam * dis.err**2 * st.dt
    if phase == 1:
        q = run + at_dis(nxt[:, 0])[..., 0]
        j = int(np.argmin(q[gi, 0, 0]))
        cands.append((float(q[gi, 0, 0, j]), gi, j, dis, 0))
    else:
        eng = stage_options(pt, *args, engaged=True)
        at = Interp.of(grid, n_v, n_z, eng.v_next, st.y_of(eng.z_next), pen)
        q = eng.fuel_g + lam * eng.err**2 * st.dt + at(nxt[:, 0])[..., 0]
        j = int(np.argmin(q[gi, 0, 0]))
        cands.append((float(q[gi, 0, 0, j]), gi, j, eng, 0))
        qs = run + at_dis(nxt[:, 1])[..., 0]
        ok = pt.shift_allowed(va, gi, np.arange(pt.n_gears))
        for g2 in np.flatnonzero(ok):
            j = int(np.argmin(qs[g2, 0, 0]))
            cands.append((float(qs[g2, 0, 0, j]) + 1e-9, int(g2), j, dis, 1))  # ties keep the gear
    _, g2, j, o, ph = min(cands, key=lambda c: c[0])
    idx = (g2, 0, 0, j)
    return Decision(g2 + 1, float(offsets[j]), float(o.accel[idx]), float(o.torque[idx]), float(o.fuel_g[idx]),
                    float(o.err[idx]), float(o.v_next[idx]), float(o.z_next[idx]), ph)


@dataclass(frozen=True)
class Rollout:
    """The DP's schedule driven on its own model from the initial state."""

    lam: float
    fuel_g: float
    distance_m: float
    a_rms: float
    shifts: int
    z_min: float
    gear: np.ndarray  # (K,) gear of each stage
    offset: np.ndarray  # (K,)
    accel: np.ndarray
    speed: np.ndarray  # (K+1,)
    gap: np.ndarray  # (K+1,)
    fuel: np.ndarray = field(default_factory=lambda: np.empty(0))  # (K,) g per stage

    def mpg(self, fuel_density_kgpl: float) -> float:
        from ecoassist.world.metrics import mpg

        return mpg(self.distance_m, self.fuel_g, fuel_density_kgpl)


def rollout(pt: ArrayPowertrain, st: Stages, settings: DpSettings, sol: Solution, which: int, v0: float, z0: float,
            gear0: int, demand: Demand, torque_limit: Demand) -> Rollout:
    """The schedule of λ = sol.lams[which] from (v0, z0, gear0), re-decided at the exact state each stage."""
    K = st.n_stages
    lam = float(sol.lams[which])
    v, z, g, ph = v0, z0, gear0, 0
    gears, offs, accs, speeds, gaps, fuels = [], [], [], [v], [z], []
    fuel = dist = err2 = 0.0
    for k in range(K):
        a_des = float(demand(k, np.array([v]), np.array([z]))[0])
        t_hi = float(torque_limit(k, np.array([v]), np.array([z]))[0])
        d = decide(pt, st, settings, lam, sol.values[k + 1, ..., which], k, v, z, g, ph, a_des, t_hi)
        fuel += d.fuel_g
        fuels.append(d.fuel_g)
        dist += 0.5 * (v + d.v_next) * st.dt
        err2 += d.err**2
        gears.append(d.gear)
        offs.append(d.offset)
        accs.append(d.accel)
        v, z, g, ph = d.v_next, d.z_next, d.gear, d.phase_next
        speeds.append(v)
        gaps.append(z)
    gear_arr = np.asarray(gears)
    shifts = int(np.count_nonzero(np.diff(np.append(gear0, gear_arr))))
    return Rollout(lam, fuel, dist, float(np.sqrt(err2 / K)), shifts,
                   float(np.min(gaps)), gear_arr, np.asarray(offs), np.asarray(accs), np.asarray(speeds),
                   np.asarray(gaps), np.asarray(fuels))
