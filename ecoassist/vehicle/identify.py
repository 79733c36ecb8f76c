"""System identification of a black-box vehicle FMU through its signal map: the nominal model the
ECBF and the baseline need (mass known or set, everything else measured).

Experiments, each on a fresh reset of the plant:
- standstill: idle speed;
- gear sweep: launch and accelerate through every gear -> engine speed / road speed per gear
  (total ratio over wheel radius), shift time (traction interruption), governor speed;
- coast-down from speed with zero torque -> rolling resistance and C_d·A by least squares on
  -a = g f + (rho C_d A / 2m) v²;
- traction at known wheel torques -> wheel radius from m a + F_r = T / r_w (least squares), then
  the gear ratios, and the driveline efficiency from wheel vs engine torque;
- full braking -> service-brake deceleration limit (engine braking subtracted);
- launches: stop in each gear from 2nd up and apply full traction -> the highest gear that
  launches the truck (launch_gear_max; gear 1 is assumed to launch, as in every truck);
- a random operating-point sweep -> full-load and motoring curves and the fuel map on a regular
  grid (cell means, filled by linear interpolation);
- a validation drive (proportional speed tracking on a drive cycle, as in operation) -> the
  acceleration residual of the nominal model, whose 99.5 % quantile is offered as the robust ECBF
  margin.
Samples taken while the torque is still settling (the first 1.5 s after a change) are left out,
so a first-order torque lag does not bias the fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import griddata

from ecoassist.errors import PlantError, SignalMapError
from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.plant.base import Plant
from ecoassist.vehicle.spec import Grid1D, Grid2D, VehicleSpec

SETTLE_S = 1.5
# the experiments read the engine's operating point (speed ratios, governor, fuel map); engine_max_torque
# and wheel_torque are used when the plant has them (else: full-traction samples, and m a + F_r)
NEEDS = ("engine_speed", "engine_torque")


@dataclass
class Fit:
    value: float
    residual_rms: float
    n: int
    unit: str = ""


@dataclass
class IdentificationResult:
    spec: VehicleSpec
    grids: dict[str, np.ndarray]
    fits: dict[str, Fit]
    margin_mps2: float
    experiments: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def summary(self) -> dict:
        return {
            "fits": {k: {"value": f.value, "residual_rms": f.residual_rms, "n": f.n, "unit": f.unit}
                     for k, f in self.fits.items()},
            "gear_ratios_total": [r * self.spec.final_drive_ratio for r in self.spec.gear_ratios],
            "robust_margin_mps2": self.margin_mps2,
        }


class _Recorder:
    """Steps the plant and keeps the canonical outputs, failing with the plant's own clear error."""

    def __init__(self, plant: Plant, mass: float | None) -> None:
        self.plant, self.mass = plant, mass
        self.dt = plant.info.step_size_s

    def reset(self):
        return self.plant.reset(vehicle_mass=self.mass)

    def run(self, torque: float, gear: int, n: int) -> np.ndarray:
        rows = []
        for _ in range(n):
            o = self.plant.step(torque, gear)
            rows.append(o)
        arr = np.array(rows, dtype=float)
        if not np.isfinite(arr[:, [0, 1]]).all():
            raise PlantError(f"{getattr(self.plant, 'path', 'plant')}: vehicle_speed or vehicle_acceleration "
                             "is NaN during identification")
        return arr


# snapshot columns
V, A, DIST, W, TE, TMAX, FUEL, FMASS, TW, GEAR, SHIFT, REFUSED = range(12)


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ coef
    return coef, float(np.sqrt(np.mean(resid**2)))


def identify(plant: Plant, mass_kg: float, name: str = "identified", air_density: float = 1.225,
             gravity: float = 9.81, fuel_density: float = 0.85, validation_speeds: np.ndarray | None = None,
             seed: int = 0) -> IdentificationResult:
    missing = plant.info.missing(NEEDS)
    if missing:
        raise SignalMapError(f"{plant.info.signal_map or plant.info.name}: identification needs {', '.join(missing)}, "
                             "which the plant does not provide; map them")
    has_tw, has_tmax = (n in plant.info.outputs for n in ("wheel_torque", "engine_max_torque"))
    rec = _Recorder(plant, mass_kg if plant.info.has_mass_parameter else None)
    n_gears = plant.info.n_gears
    dt = rec.dt
    settle = int(math.ceil(SETTLE_S / dt))
    fits: dict[str, Fit] = {}
    exp: dict[str, dict[str, np.ndarray]] = {}
    m, g = mass_kg, gravity
    traction_nm = 0.12 * m * g * 0.5  # ~1 m/s² for a half-metre wheel: gentle for any truck

    # -- standstill: idle --------------------------------------------------------------------------
    rec.reset()
    idle = float(np.median(rec.run(0.0, 1, 10)[:, W]))

    # -- gear sweep: speed ratios, shift time, governor -------------------------------------------
    rec.reset()
    k_per_gear, shifts, rows = [], [], []
    for gear in range(1, n_gears + 1):
        seg = rec.run(traction_nm, gear, 1)
        while seg[-1, SHIFT] or seg[-1, GEAR] != gear:
            seg = np.vstack([seg, rec.run(traction_nm, gear, 1)])
            if len(seg) > 200:
                break
        shifts.append(int(np.sum(seg[:, SHIFT])) + 1)
        steady = rec.run(traction_nm, gear, 1)
        while steady[-1, W] < 2.2 * idle and len(steady) < 600:  # up to ~1300 rpm, then the next gear
            steady = np.vstack([steady, rec.run(traction_nm, gear, 1)])
        rows.append(steady)
        locked = steady[(steady[:, W] > 1.1 * idle) & (steady[:, V] > 0.3)]
        if len(locked) < 3:
            raise PlantError(f"identification: gear {gear} never locked the clutch (engine speed stayed at idle)")
        k_per_gear.append(float(np.sum(locked[:, W] * locked[:, V]) / np.sum(locked[:, V] ** 2)))
    shift_steps = shifts[1:] if len(shifts) > 1 else shifts
    shift_time = float(np.median(shift_steps)) * dt
    exp["gear_sweep"] = {"v": np.concatenate([r[:, V] for r in rows]), "w": np.concatenate([r[:, W] for r in rows])}
    # governor: full traction in 1st until the engine stops accelerating
    rec.reset()
    top = rec.run(1e6, 1, 400)
    governor = float(top[:, W].max())

    # -- coast-down: f and C_d A ------------------------------------------------------------------
    rec.reset()
    top_gear = n_gears
    v_target = min(25.0, 0.9 * governor / k_per_gear[-1])
    gear = 1
    drive = []
    while True:
        seg = rec.run(2.5 * traction_nm, gear, 1)
        drive.append(seg)
        if seg[-1, W] > 0.7 * governor and gear < top_gear and not seg[-1, SHIFT]:
            gear += 1
        if seg[-1, V] >= v_target or len(drive) > 3000:
            break
    coast = rec.run(0.0, gear, 10)
    while coast[-1, V] > 2.0 and len(coast) < 4000:
        coast = np.vstack([coast, rec.run(0.0, gear, 10)])
    c = coast[settle:]
    c = c[c[:, V] > 1.0]
    (gf, aero), rms = _lstsq(np.column_stack([np.ones(len(c)), c[:, V] ** 2]), -c[:, A])
    f_roll = float(gf / g)
    cda = float(aero * 2 * m / air_density)
    fits["rolling_resistance"] = Fit(f_roll, rms, len(c))
    fits["cda_m2"] = Fit(cda, rms, len(c), "m2")
    exp["coast_down"] = {"v": c[:, V], "a": c[:, A]}

    def resistance(v):
        return m * g * f_roll + 0.5 * air_density * cda * v**2

    # -- traction: wheel radius and efficiency ---------------------------------------------------
    samples = []
    for gear in range(1, min(3, n_gears) + 1):
        for frac in (1.0, 1.8, 2.6):
            rec.reset()
            seg = rec.run(frac * traction_nm, 1, 1)
            for _ in range(2000):  # up one gear at a time (a jump would lug the engine and be refused)
                if seg[-1, GEAR] == gear and not seg[-1, SHIFT]:
                    break
                now = int(seg[-1, GEAR])
                seg = rec.run(frac * traction_nm, now + 1 if seg[-1, W] > 1.8 * idle and now < gear else now, 1)
            else:
                raise PlantError(f"identification: could not reach gear {gear} (traction experiment)")
            run = rec.run(frac * traction_nm, gear, settle + 40)[settle:]
            run = run[(run[:, W] > 1.1 * idle) & (run[:, W] < 0.9 * governor)]
            samples.append(np.column_stack([run, np.full(len(run), frac * traction_nm)]))
    tr = np.vstack(samples)
    torque_used = tr[:, TW] if has_tw else tr[:, -1]
    y = m * tr[:, A] + resistance(tr[:, V])
    inv_r, rms = _lstsq(torque_used[:, None], y)
    r_w = 1.0 / float(inv_r[0])
    fits["wheel_radius_m"] = Fit(r_w, rms / m, len(tr), "m")
    ratios = [k * r_w for k in k_per_gear]
    ratio_of = {g_: ratios[g_ - 1] for g_ in range(1, n_gears + 1)}
    eta_s = torque_used / (tr[:, TE] * np.array([ratio_of[int(gg)] for gg in tr[:, GEAR]]))
    eta = float(np.median(eta_s))
    fits["efficiency"] = Fit(eta, float(np.std(eta_s)), len(eta_s))
    exp["traction"] = {"torque": torque_used, "force": y}

    # -- braking --------------------------------------------------------------------------------
    rec.reset()
    for _ in range(3000):
        o = rec.plant.outputs
        if o.vehicle_speed >= 8.0:
            break
        up = o.engine_speed > 0.7 * governor and o.gear < n_gears and not o.shift_in_progress
        rec.run(2.5 * traction_nm, o.gear + 1 if up else o.gear, 1)
    else:
        raise PlantError("identification: the braking experiment could not reach 8 m/s")
    brake = rec.run(-1e7, int(rec.plant.outputs.gear), 8)[2:]
    brake = brake[brake[:, V] > 0.5]
    engine_at_wheel = np.array([te * ratios[int(gg) - 1] / eta for te, gg in zip(brake[:, TE], brake[:, GEAR],
                                                                                  strict=True)])
    wheel = brake[:, TW] if has_tw else (m * brake[:, A] + resistance(brake[:, V])) * r_w
    a_brake = -(wheel - engine_at_wheel) / (m * r_w)
    fits["brake_max_deceleration_mps2"] = Fit(float(np.median(a_brake)), float(np.std(a_brake)), len(a_brake),
                                              "m/s2")

    launch_max = _launch_gear_max(rec, n_gears, idle)
    fits["launch_gear_max"] = Fit(float(launch_max), 0.0, min(launch_max + 1, n_gears) - 1)

    # -- operating-point sweep: curves and fuel map ---------------------------------------------
    rng = np.random.default_rng(seed)
    pts = []
    full_pts, drag_pts = [], []
    for _ in range(6):
        rec.reset()
        gear, v_goal = 1, rng.uniform(4, 22)
        for _ in range(140):
            o = rec.plant.outputs
            if o.engine_speed > 0.75 * governor and gear < n_gears:
                gear += 1
            elif o.engine_speed < 1.4 * idle and gear > 1:
                gear -= 1
            frac = rng.choice([-2.0, -0.5, 0.0, 0.3, 0.6, 1.0, 1.5, 2.5, 50.0])
            if o.vehicle_speed > v_goal and frac > 0:
                frac = -frac
            seg = rec.run(frac * traction_nm, gear, settle + 4)[settle:]
            seg = seg[~seg[:, SHIFT].astype(bool)]
            # the full-load curve: every sample tells it when the FMU reports engine_max_torque
            if has_tmax:
                full_pts.append(seg[:, [W, TMAX]])
            elif frac >= 50:
                full_pts.append(seg[:, [W, TE]])
            seg = seg[seg[:, W] > 1.05 * idle]  # fuel and drag only with the clutch locked
            if len(seg) == 0:
                continue
            pts.append(seg[:, [W, TE, FUEL]])
            if frac <= -2.0:
                drag_pts.append(seg[:, [W, TE]])
            if rec.plant.outputs.vehicle_speed < 0.5 and frac < 0:
                gear = 1
    # motoring curve: full braking in each gear from speeds across the engine's range (clutch locked)
    for gear in range(1, n_gears + 1):
        for w_frac in (0.5, 0.75, 0.97):
            o = rec.reset()
            for _ in range(3000):  # accelerate, one gear up at a time, to w_frac of the governor in `gear`
                if o.gear == gear and not o.shift_in_progress and o.engine_speed >= w_frac * governor:
                    break
                up = o.gear < gear and o.engine_speed > 1.8 * idle and not o.shift_in_progress
                o = rec.plant.step(5 * traction_nm, o.gear + 1 if up else o.gear)
            else:
                continue
            # a moderate braking request: more than the engine's drag, so the engine sits on its
            # motoring curve, yet gentle enough that the engine speed stays high while the lag settles
            seg = rec.run(-1.5 * traction_nm, gear, settle + 3)[settle:]
            seg = seg[(seg[:, W] > 1.05 * idle) & ~seg[:, SHIFT].astype(bool)]
            drag_pts.append(seg[:, [W, TE]])
    pts_a = np.vstack(pts)
    speed_grid = np.arange(idle, governor + 1e-9, 100 * RPM_TO_RADPS)
    if speed_grid[-1] < governor - 1e-9:
        speed_grid = np.append(speed_grid, speed_grid[-1] + 100 * RPM_TO_RADPS)
    full_curve = _curve(np.vstack(full_pts), speed_grid, np.median)
    drag_curve = _curve(np.vstack(drag_pts) if drag_pts else pts_a[:, :2], speed_grid, np.median)
    full_curve[-1] = 0.0  # governed: no torque at the governor speed
    t_lo = math.floor(drag_curve.min() / 20) * 20
    t_hi = math.ceil(full_curve.max() / 20) * 20
    torque_grid = np.arange(t_lo, t_hi + 1e-9, 20.0)
    fuel = _fuel_grid(pts_a, speed_grid, torque_grid)
    pred = np.array([Grid2D.of(speed_grid, torque_grid, fuel)(w, t) for w, t in pts_a[:, :2]])
    fits["fuel_map_gps"] = Fit(float(np.mean(pts_a[:, 2])), float(np.sqrt(np.mean((pred - pts_a[:, 2]) ** 2))),
                               len(pts_a), "g/s")
    exp["fuel_points"] = {"w": pts_a[:, 0], "t": pts_a[:, 1], "fuel": pts_a[:, 2]}

    spec = VehicleSpec(
        name=name, mass_kg=m, mass_min_kg=m, mass_max_kg=m, wheel_radius_m=r_w, frontal_area_m2=cda,
        drag_coefficient=1.0, rolling_resistance=f_roll, air_density_kgpm3=air_density, gravity_mps2=g,
        gear_ratios=tuple(ratios), final_drive_ratio=1.0, efficiency=eta,
        brake_max_deceleration_mps2=fits["brake_max_deceleration_mps2"].value, shift_time_s=shift_time,
        idle_speed_radps=idle, governor_speed_radps=governor, fuel_density_kgpl=fuel_density,
        full_load=Grid1D.of(speed_grid, full_curve), motoring=Grid1D.of(speed_grid, drag_curve),
        fuel_map=Grid2D.of(speed_grid, torque_grid, fuel),
        max_fuel_rate_gps=float(np.max(pts_a[:, 2])), launch_gear_max=launch_max,
    )
    fits["idle_speed_rpm"] = Fit(idle / RPM_TO_RADPS, 0.0, 10, "rpm")
    fits["governor_speed_rpm"] = Fit(governor / RPM_TO_RADPS, 0.0, 1, "rpm")
    fits["shift_time_s"] = Fit(shift_time, float(np.std(shift_steps)) * dt, len(shift_steps), "s")
    margin, resid = validation_residual(rec, spec, validation_speeds)
    spec = replace(spec, acceleration_residual_mps2=margin)
    exp["validation"] = {"residual": resid}
    grids = {"speed_radps": speed_grid, "torque_nm": torque_grid, "fuel_gps": fuel, "full_load_nm": full_curve,
             "motoring_nm": drag_curve}
    return IdentificationResult(spec, grids, fits, margin, exp)


def _launch_gear_max(rec: _Recorder, n_gears: int, idle: float) -> int:
    """The highest gear in which the truck launches from standstill: for gears 2, 3, ... drive up
    into the gear, brake to a stop holding it, then ask full traction for 2 s. Launch gears are the
    lowest ones, so the first gear that does not move the truck ends the search."""
    launch = 1
    for gear in range(2, n_gears + 1):
        o = rec.reset()
        for _ in range(3000):  # up one gear at a time, each once the clutch has locked
            if o.gear == gear and not o.shift_in_progress and o.engine_speed > 1.5 * idle:
                break
            up = o.gear < gear and o.engine_speed > 1.8 * idle and not o.shift_in_progress
            o = rec.plant.step(1e6, o.gear + 1 if up else o.gear)
        else:
            break
        for _ in range(600):
            if o.vehicle_speed <= 0.0:
                break
            o = rec.plant.step(-1e7, gear)
        run = rec.run(1e6, gear, int(math.ceil(2.0 / rec.dt)))
        if run[-1, V] < 0.05 or (run[:, GEAR] != gear).any():  # did not move, or the plant changed gear
            break
        launch = gear
    return launch


def _curve(points: np.ndarray, grid: np.ndarray, pick) -> np.ndarray:
    """A torque curve from (speed, torque) points: per grid speed, `pick` of the points within a
    quarter cell (narrow, so the slope within a cell does not bias it); empty cells filled linearly."""
    out = np.full(grid.size, np.nan)
    half = 0.25 * (grid[1] - grid[0])
    for i, w in enumerate(grid):
        sel = points[np.abs(points[:, 0] - w) <= half, 1]
        if sel.size:
            out[i] = pick(sel)
    good = np.isfinite(out)
    return np.interp(grid, grid[good], out[good])


def _fuel_grid(pts: np.ndarray, speed_grid: np.ndarray, torque_grid: np.ndarray) -> np.ndarray:
    """Fuel rate on the grid: linear interpolation of the scattered points, nearest outside their hull."""
    ww, tt = np.meshgrid(speed_grid, torque_grid, indexing="ij")
    lin = griddata(pts[:, :2], pts[:, 2], (ww, tt), method="linear")
    near = griddata(pts[:, :2], pts[:, 2], (ww, tt), method="nearest")
    return np.maximum(np.where(np.isfinite(lin), lin, near), 0.0)


def validation_residual(rec: _Recorder, spec: VehicleSpec, speeds: np.ndarray | None) -> tuple[float, np.ndarray]:
    """Drive a speed trace with proportional tracking; residual = measured - nominal acceleration."""
    if speeds is None:
        t = np.arange(0, 240, rec.dt)
        speeds = np.clip(8 + 7 * np.sin(2 * np.pi * t / 60) + 3 * np.sin(2 * np.pi * t / 17), 0, None)
    m = rec.mass or spec.mass_kg
    o = rec.reset()
    resid = []
    gear = 1
    for v_ref in speeds[1:]:
        a_cmd = float(np.clip(1.0 * (v_ref - o.vehicle_speed), -3.0, 1.5))
        torque = spec.wheel_torque_for(a_cmd, o.vehicle_speed, m, 0.0)
        w = o.engine_speed
        if w > 0.7 * spec.governor_speed_radps and gear < spec.n_gears:
            gear += 1
        elif w < 1.3 * spec.idle_speed_radps and gear > 1:
            gear -= 1
        lo, hi = -spec.brake_limit_nm(m), spec.max_traction_nm(o.vehicle_speed, o.gear)
        applied = min(max(torque, lo), hi)
        v0 = o.vehicle_speed
        o = rec.plant.step(applied, gear)
        if not o.shift_in_progress and v0 > 0.5:
            nominal = (applied / spec.wheel_radius_m - spec.resistance(v0, m, 0.0)) / m
            resid.append(o.vehicle_acceleration - nominal)
    r = np.asarray(resid)
    return float(np.quantile(np.abs(r), 0.995)) if r.size else 0.0, r
