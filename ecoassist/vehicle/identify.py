"""System identification of a black-box vehicle FMU through its signal map: the nominal model the
ECBF and the baseline need (the mass, air density and axle ratio given or declared, everything else
measured).

One function per experiment, each from a fresh reset of the plant and each returning what it
measured; `identify` runs them in turn, each using what the earlier ones found:
- standstill -> idle speed;
- full load in 1st until the engine speed holds still -> governor speed;
- gear sweep -> engine speed over road speed per gear, shift time;
- coast-down -> rolling resistance and C_d·A;
- traction -> wheel radius, total ratios (gearbox x axle), driveline efficiency;
- braking -> the service brake's deceleration limit;
- launches -> the highest gear that launches the truck (launch_gear_max);
- operating-point sweep -> full-load curve, fuel map;
- motoring sweeps, braking from near the governor in each gear -> the motoring curve over the whole range;
- torque steps up and down at constant gear -> the actuator lag (time constants, dead time, fit quality);
- validation drive -> the nominal model's acceleration residual (lag included) and the robust ECBF margin.
Samples taken while the torque is still settling (SETTLE_S after a change) are left out, so a
first-order torque lag does not bias the fits.

Speeds alone give each gear's total ratio, not the axle's share of it: the final drive is taken from the
FMU when its map declares one (else 1, the totals standing as the gear ratios). The air density is not
observable either (the drag force gives rho·C_d·A): the caller's value, else the FMU's, else ISA sea level.
The mass is the caller's, else the FMU's start value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import griddata

from ecoassist.errors import PlantError, SignalMapError
from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.plant.base import Plant
from ecoassist.plant.signals import OUTPUTS, PlantOutputs
from ecoassist.vehicle.spec import ActuatorLag, Grid1D, Grid2D, VehicleSpec

SETTLE_S = 1.5
ISA_AIR_DENSITY = 1.225  # kg/m3, sea level at 15 degC
# the governed engine speed holds within this band over this window (a torque lag's overshoot does not)
STEADY_WINDOW_S, STEADY_BAND = 3.0, 0.002
# the motoring sweeps ask the engine for this share of its peak torque as braking: more than any engine's
# drag, so it sits on its motoring curve, yet little enough that the truck slows gently in the high gears
MOTORING_REQUEST = 0.3
TRACTION_SAMPLES = 30  # samples the traction fit wants at least
TORQUE_FALL_S = 5.0  # the longest a lagging engine may take to reach its motoring curve
# the final drive's source when the FMU declares none (speeds give only the products of gearbox and axle)
TOTALS_ONLY = "not declared: the gear ratios are the totals"
EXTEND_CELLS = 4  # the motoring curve's end cells (100 rpm each) whose line continues it to idle and governor
# the experiments read the engine's operating point (speed ratios, governor, fuel map); engine_max_torque
# and wheel_torque are used when the plant has them (else: full-traction samples, and m a + F_r)
NEEDS = ("engine_speed", "engine_torque")
# a step response whose first sample already covers this share of the step has no lag the sampling resolves
# (tau < dt / ln(1 / (1 - share)), 0.026 s at 0.1 s): reported as 0, not as a fitted noise figure
NO_LAG_SHARE = 0.98
LAG_RECORD_S = 2.5  # each torque step is followed this long (> 5 tau for tau up to 0.5 s)
# samples of consecutive steps: one row per step, one column per output, named as in the signal table
SAMPLE = np.dtype([(name, float) for name in OUTPUTS])


@dataclass
class Fit:
    value: float
    residual_rms: float
    n: int
    unit: str = ""
    r2: float | None = None  # where the fit is a regression that has one


@dataclass
class IdentificationResult:
    spec: VehicleSpec
    grids: dict[str, np.ndarray]
    fits: dict[str, Fit]
    margin_mps2: float
    margin_former_mps2: float  # the estimate before the lag and the one-sided margin (for comparison)
    experiments: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    # what was given rather than measured (mass, air density, final drive) -> where it came from
    sources: dict[str, str] = field(default_factory=dict)

    def summary(self) -> dict:
        return {
            "fits": {k: {"value": f.value, "residual_rms": f.residual_rms, "n": f.n, "unit": f.unit,
                         **({"r2": f.r2} if f.r2 is not None else {})} for k, f in self.fits.items()},
            "gear_ratios_total": [self.spec.total_ratio(g) for g in range(1, self.spec.n_gears + 1)],
            "final_drive_ratio": self.spec.final_drive_ratio,
            "robust_margin_mps2": self.margin_mps2,
            "robust_margin_former_estimate_mps2": self.margin_former_mps2,
            "given": self.sources,
        }


class _Recorder:
    """Steps the plant, refusing NaN speed or acceleration with a clear error; holds what every
    experiment shares."""

    def __init__(self, plant: Plant, mass_kg: float, gravity: float) -> None:
        self.plant = plant
        self.mass = mass_kg if plant.info.has_mass_parameter else None  # the mass set at each reset
        self.dt = plant.info.step_size_s
        self.n_gears = plant.info.n_gears
        self.settle = int(math.ceil(SETTLE_S / self.dt))  # steps left out after a torque change
        self.traction_nm = 0.12 * mass_kg * gravity * 0.5  # ~1 m/s² for a half-metre wheel: gentle for any truck

    def has(self, output: str) -> bool:
        return output in self.plant.info.outputs

    def reset(self) -> PlantOutputs:
        return self.plant.reset(vehicle_mass=self.mass)

    def step(self, torque: float, gear: int) -> PlantOutputs:
        o = self.plant.step(torque, gear)
        if not (math.isfinite(o.vehicle_speed) and math.isfinite(o.vehicle_acceleration)):
            raise PlantError(f"{getattr(self.plant, 'path', 'plant')}: vehicle_speed or vehicle_acceleration "
                             "is NaN during identification")
        return o

    def run(self, torque: float, gear: int, n: int) -> list[PlantOutputs]:
        return [self.step(torque, gear) for _ in range(n)]


def _samples(records: list[PlantOutputs]) -> np.ndarray:
    """Records as SAMPLE rows (absent outputs read NaN)."""
    return np.array(records, dtype=float).reshape(len(records), len(OUTPUTS)).view(SAMPLE)[:, 0]


def _columns(samples: np.ndarray, *names: str) -> np.ndarray:
    return np.column_stack([samples[n] for n in names])


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ coef
    return coef, float(np.sqrt(np.mean(resid**2)))


# -- the experiments, each from a fresh reset of the plant ---------------------------------------------


def _idle_speed(rec: _Recorder) -> float:
    """Standstill in 1st without torque: the engine idles."""
    rec.reset()
    return float(np.median(_samples(rec.run(0.0, 1, 10))["engine_speed"]))


def steady_value(series: np.ndarray, window: int, band: float) -> Fit | None:
    """The median of the first `window` consecutive samples that stay within `band` (relative) of it,
    with their spread; None if the series never holds still that long."""
    for i in range(len(series) - window + 1):
        w = series[i:i + window]
        mid = float(np.median(w))
        if np.ptp(w) <= band * abs(mid):
            return Fit(mid, float(np.std(w)), window)
    return None


def _governor(rec: _Recorder) -> Fit:
    """Full traction in 1st until the engine speed holds still. In 1st the road load is a few N·m at the
    engine, so the steady state sits where the full-load curve falls to zero: the governor, at any mass;
    the peak of a lagging engine's overshoot before it would not be."""
    rec.reset()
    window = int(math.ceil(STEADY_WINDOW_S / rec.dt))
    speeds = np.empty(0)
    while speeds.size * rec.dt < 120.0:
        speeds = np.append(speeds, _samples(rec.run(1e6, 1, window))["engine_speed"])
        found = steady_value(speeds, window, STEADY_BAND)
        if found is not None:
            return replace(found, value=found.value / RPM_TO_RADPS, residual_rms=found.residual_rms / RPM_TO_RADPS,
                           unit="rpm")
    raise PlantError("identification: the engine speed never held still at full load in 1st (no governor found)")


@dataclass(frozen=True)
class GearSweep:
    engine_per_road_speed: tuple[float, ...]  # per gear, rad/s per m/s: the total ratio over the wheel radius
    shift_time: Fit
    governor_radps: float
    samples: dict[str, np.ndarray]


def _gear_sweep(rec: _Recorder, idle: float, governor: float) -> GearSweep:
    """Launch and accelerate through every gear: engine speed over road speed with the clutch locked, the
    steps without traction per upshift."""
    rec.reset()
    torque = rec.traction_nm
    k_per_gear, shifts, rows = [], [], []
    for gear in range(1, rec.n_gears + 1):
        seg = rec.run(torque, gear, 1)
        while seg[-1].shift_in_progress or seg[-1].gear != gear:
            seg += rec.run(torque, gear, 1)
            if len(seg) > 200:
                break
        shifts.append(sum(o.shift_in_progress for o in seg) + 1)
        steady = rec.run(torque, gear, 1)
        while steady[-1].engine_speed < 2.2 * idle and len(steady) < 600:  # up to ~1300 rpm, then the next gear
            steady += rec.run(torque, gear, 1)
        s = _samples(steady)
        rows.append(s)
        locked = s[(s["engine_speed"] > 1.1 * idle) & (s["vehicle_speed"] > 0.3)]
        if len(locked) < 3:
            raise PlantError(f"identification: gear {gear} never locked the clutch (engine speed stayed at idle)")
        w, v = locked["engine_speed"], locked["vehicle_speed"]
        k_per_gear.append(float(np.sum(w * v) / np.sum(v**2)))
    shift_steps = shifts[1:] if len(shifts) > 1 else shifts
    shift_time = Fit(float(np.median(shift_steps)) * rec.dt, float(np.std(shift_steps)) * rec.dt, len(shift_steps),
                     "s")
    samples = {"v": np.concatenate([r["vehicle_speed"] for r in rows]),
               "w": np.concatenate([r["engine_speed"] for r in rows])}
    return GearSweep(tuple(k_per_gear), shift_time, governor, samples)


@dataclass(frozen=True)
class CoastDown:
    rolling_resistance: Fit
    cda_m2: Fit
    mass_kg: float
    gravity: float
    air_density: float
    samples: dict[str, np.ndarray]

    def resistance_n(self, v):
        """The road load F_r at speed v on the flat, as fitted."""
        return (self.mass_kg * self.gravity * self.rolling_resistance.value
                + 0.5 * self.air_density * self.cda_m2.value * v**2)


def _coast_down(rec: _Recorder, sweep: GearSweep, mass_kg: float, gravity: float, air_density: float) -> CoastDown:
    """From speed with zero torque: rolling resistance and C_d·A by least squares on
    -a = g f + (rho C_d A / 2m) v²."""
    rec.reset()
    governor = sweep.governor_radps
    v_target = min(25.0, 0.9 * governor / sweep.engine_per_road_speed[-1])
    gear, n = 1, 0
    while True:
        o = rec.step(2.5 * rec.traction_nm, gear)
        n += 1
        if o.engine_speed > 0.7 * governor and gear < rec.n_gears and not o.shift_in_progress:
            gear += 1
        if o.vehicle_speed >= v_target or n > 3000:
            break
    coast = rec.run(0.0, gear, 10)
    while coast[-1].vehicle_speed > 2.0 and len(coast) < 4000:
        coast += rec.run(0.0, gear, 10)
    c = _samples(coast)[rec.settle:]
    c = c[c["vehicle_speed"] > 1.0]
    v, a = c["vehicle_speed"], c["vehicle_acceleration"]
    (gf, aero), rms = _lstsq(np.column_stack([np.ones(len(c)), v**2]), -a)
    f_roll = Fit(float(gf / gravity), rms, len(c))
    cda = Fit(float(aero * 2 * mass_kg / air_density), rms, len(c), "m2")
    return CoastDown(f_roll, cda, mass_kg, gravity, air_density, {"v": v, "a": a})


@dataclass(frozen=True)
class Traction:
    wheel_radius: Fit
    efficiency: Fit
    gear_ratios: tuple[float, ...]  # total, engine to wheel
    samples: dict[str, np.ndarray]


def _traction(rec: _Recorder, idle: float, sweep: GearSweep, road: CoastDown) -> Traction:
    """Known wheel torques in the low gears: the wheel radius from m a + F_r = T / r_w (least squares),
    then the gear ratios, and the driveline efficiency from wheel vs engine torque."""
    runs, requested = [], []
    for gear in range(1, rec.n_gears + 1):
        # the low gears, at least three, and more while they leave too few samples: in a short first gear a
        # lagging engine reaches the governor before its torque has settled
        if gear > 3 and sum(len(r) for r in runs) >= TRACTION_SAMPLES:
            break
        for frac in (1.0, 1.8, 2.6):
            torque = frac * rec.traction_nm
            rec.reset()
            o = rec.step(torque, 1)
            for _ in range(2000):  # up one gear at a time (a jump would lug the engine and be refused)
                if o.gear == gear and not o.shift_in_progress:
                    break
                o = rec.step(torque, o.gear + 1 if o.engine_speed > 1.8 * idle and o.gear < gear else o.gear)
            else:
                raise PlantError(f"identification: could not reach gear {gear} (traction experiment)")
            run = _samples(rec.run(torque, gear, rec.settle + 40))[rec.settle:]
            run = run[(run["engine_speed"] > 1.1 * idle) & (run["engine_speed"] < 0.9 * sweep.governor_radps)]
            runs.append(run)
            requested.append(np.full(len(run), torque))
    tr = np.concatenate(runs)
    torque_used = tr["wheel_torque"] if rec.has("wheel_torque") else np.concatenate(requested)
    m = road.mass_kg
    y = m * tr["vehicle_acceleration"] + road.resistance_n(tr["vehicle_speed"])
    inv_r, rms = _lstsq(torque_used[:, None], y)
    r_w = 1.0 / float(inv_r[0])
    ratios = tuple(k * r_w for k in sweep.engine_per_road_speed)
    eta_s = torque_used / (tr["engine_torque"] * np.array([ratios[int(g) - 1] for g in tr["gear"]]))
    return Traction(Fit(r_w, rms / m, len(tr), "m"), Fit(float(np.median(eta_s)), float(np.std(eta_s)), len(eta_s)),
                    ratios, {"torque": torque_used, "force": y})


def _braking(rec: _Recorder, sweep: GearSweep, road: CoastDown, driveline: Traction) -> Fit:
    """Full braking from 8 m/s: the service brake's deceleration limit (engine braking subtracted)."""
    o = rec.reset()
    for _ in range(3000):
        if o.vehicle_speed >= 8.0:
            break
        up = o.engine_speed > 0.7 * sweep.governor_radps and o.gear < rec.n_gears and not o.shift_in_progress
        o = rec.step(2.5 * rec.traction_nm, o.gear + 1 if up else o.gear)
    else:
        raise PlantError("identification: the braking experiment could not reach 8 m/s")
    brake = _samples(rec.run(-1e7, o.gear, 8))[2:]
    brake = brake[brake["vehicle_speed"] > 0.5]
    ratios, eta = driveline.gear_ratios, driveline.efficiency.value
    m, r_w = road.mass_kg, driveline.wheel_radius.value
    # the driveline's loss runs the engine's way: a lagging engine still drives (te > 0) early in the stop
    engine_at_wheel = np.array([te * ratios[int(g) - 1] * (eta if te >= 0 else 1 / eta)
                                for te, g in zip(brake["engine_torque"], brake["gear"], strict=True)])
    if rec.has("wheel_torque"):
        wheel = brake["wheel_torque"]
    else:
        wheel = (m * brake["vehicle_acceleration"] + road.resistance_n(brake["vehicle_speed"])) * r_w
    a_brake = -(wheel - engine_at_wheel) / (m * r_w)
    return Fit(float(np.median(a_brake)), float(np.std(a_brake)), len(a_brake), "m/s2")


def _launch_gear_max(rec: _Recorder, idle: float) -> int:
    """The highest gear in which the truck launches from standstill: for gears 2, 3, ... drive up
    into the gear, brake to a stop holding it, then ask full traction for 2 s. Launch gears are the
    lowest ones, so the first gear that does not move the truck ends the search (gear 1 is assumed
    to launch, as in every truck)."""
    launch = 1
    for gear in range(2, rec.n_gears + 1):
        o = rec.reset()
        for _ in range(3000):  # up one gear at a time, each once the clutch has locked
            if o.gear == gear and not o.shift_in_progress and o.engine_speed > 1.5 * idle:
                break
            up = o.gear < gear and o.engine_speed > 1.8 * idle and not o.shift_in_progress
            o = rec.step(1e6, o.gear + 1 if up else o.gear)
        else:
            break
        for _ in range(600):
            if o.vehicle_speed <= 0.0:
                break
            o = rec.step(-1e7, gear)
        run = rec.run(1e6, gear, int(math.ceil(2.0 / rec.dt)))
        if run[-1].vehicle_speed < 0.05 or any(r.gear != gear for r in run):  # did not move, or it changed gear
            break
        launch = gear
    return launch


@dataclass(frozen=True)
class OperatingPoints:
    fuel: np.ndarray  # rows (engine speed, engine torque, fuel rate), clutch locked
    full_load: np.ndarray  # rows (engine speed, the most torque there)


def _operating_points(rec: _Recorder, idle: float, governor: float, seed: int) -> OperatingPoints:
    """A random sweep of torques (gears following the engine speed) in six drives to random speeds."""
    rng = np.random.default_rng(seed)
    fuel_pts, full_pts = [], []
    for _ in range(6):
        o = rec.reset()
        gear, v_goal = 1, rng.uniform(4, 22)
        for _ in range(140):
            if o.engine_speed > 0.75 * governor and gear < rec.n_gears:
                gear += 1
            elif o.engine_speed < 1.4 * idle and gear > 1:
                gear -= 1
            frac = rng.choice([-2.0, -0.5, 0.0, 0.3, 0.6, 1.0, 1.5, 2.5, 50.0])
            if o.vehicle_speed > v_goal and frac > 0:
                frac = -frac
            records = rec.run(frac * rec.traction_nm, gear, rec.settle + 4)
            o = records[-1]
            seg = _samples(records)[rec.settle:]
            seg = seg[~seg["shift_in_progress"].astype(bool)]
            # the full-load curve: every sample tells it when the FMU reports engine_max_torque
            if rec.has("engine_max_torque"):
                full_pts.append(_columns(seg, "engine_speed", "engine_max_torque"))
            elif frac >= 50:
                full_pts.append(_columns(seg, "engine_speed", "engine_torque"))
            seg = seg[seg["engine_speed"] > 1.05 * idle]  # fuel only with the clutch locked
            if len(seg):
                fuel_pts.append(_columns(seg, "engine_speed", "engine_torque", "fuel_rate"))
            if o.vehicle_speed < 0.5 and frac < 0:
                gear = 1
    return OperatingPoints(np.vstack(fuel_pts), np.vstack(full_pts))


def _motoring_points(rec: _Recorder, idle: float, governor: float, driveline: Traction, peak_nm: float
                     ) -> np.ndarray:
    """In each gear: full traction until the engine speed stops rising (at the governor, or where the
    full-load torque meets the road load), then ask the engine for more braking than its drag
    (MOTORING_REQUEST of its peak torque, the brakes adding the rest) and hold the gear while the truck
    slows. The engine speed falls through the range on the motoring curve, slowly in the high gears,
    where the top of the range is; starting from a small torque near the governor, the lag settles fast.
    Rows (engine speed, engine torque) where the engine gave less braking than asked: on its curve."""
    ratios, eta = driveline.gear_ratios, driveline.efficiency.value
    asked = -MOTORING_REQUEST * peak_nm
    rising = int(math.ceil(1.0 / rec.dt))  # the engine speed still rises over the last second
    points = []
    for gear in range(1, rec.n_gears + 1):
        o = rec.reset()
        speeds: list[float] = []
        for _ in range(3000):  # up one gear at a time near the governor, to `gear`; then on until steady
            up = o.gear < gear and o.engine_speed > 0.9 * governor and not o.shift_in_progress
            o = rec.step(1e6, o.gear + 1 if up else o.gear)
            if o.gear == gear and not o.shift_in_progress:
                speeds.append(o.engine_speed)
                if len(speeds) > rising and speeds[-1] <= speeds[-1 - rising] * (1 + STEADY_BAND):
                    break
        wheel = asked * ratios[gear - 1] / eta
        sweep = rec.run(wheel, gear, rec.settle)
        while len(sweep) < 3000 and sweep[-1].engine_speed > 1.1 * idle:
            sweep += rec.run(wheel, gear, 10)
        seg = _samples(sweep)
        # a lagging engine falls from its traction torque onto the curve, and the curve rises as the speed
        # falls: the samples from the lowest torque of the first seconds on are on the curve
        first = seg["engine_torque"][rec.settle:rec.settle + int(math.ceil(TORQUE_FALL_S / rec.dt))]
        seg = seg[rec.settle + (int(np.argmin(first)) if len(first) else 0):]
        seg = seg[(seg["gear"] == gear) & ~seg["shift_in_progress"].astype(bool) & (seg["engine_speed"] > 1.05 * idle)
                  & (seg["engine_torque"] > 0.9 * asked)]
        points.append(_columns(seg, "engine_speed", "engine_torque"))
    return np.vstack(points)


@dataclass(frozen=True)
class StepResponse:
    time_constant_s: float
    dead_time_s: float
    residual_rms: float  # of the fit, as a fraction of the step
    r2: float
    n: int
    fitted: np.ndarray  # the model's samples, y0 + Δ · shape


def _lag_shape(t: np.ndarray, dt: float, tau: float, td: float, mean: bool) -> np.ndarray:
    """The unit step response of a lag τ after a dead time t_d, at the sample times t (end of each step), or
    averaged over each step when `mean` (a plant that reports its acceleration as Δv / Δt does that)."""
    if not mean:
        s = np.clip(t - td, 0.0, None)
        return (s > 0).astype(float) if tau == 0.0 else 1.0 - np.exp(-s / tau)
    a, b = np.clip(t - dt - td, 0.0, None), np.clip(t - td, 0.0, None)
    area = b - a if tau == 0.0 else (b - a) - tau * (np.exp(-a / tau) - np.exp(-b / tau))
    return area / dt


def fit_step_response(t: np.ndarray, y: np.ndarray, y0: float, mean: bool = False) -> StepResponse:
    """A first-order lag after a dead time, y(t) = y0 + Δ (1 − exp(−(t − t_d)/τ)) for t > t_d (else y0),
    fitted to samples y at the ends of the steps t = dt, 2 dt, … after a step at t = 0, read as the value at
    the end of each step or, with `mean`, as the mean over it (`_lag_shape`): τ and t_d on a grid, then on
    a finer one around the best, Δ by least squares for each. The two readings differ by a dead time
    alone (a mean over the step looks like the value ~dt / 2 later), so which one the plant uses must be
    known, not fitted. A first sample already NO_LAG_SHARE of the way is no lag (τ = t_d = 0). R² is over
    the samples with the level before the step."""
    dt = float(t[0])
    dy = y - y0
    first = dy[0] / np.median(dy[-max(3, len(y) // 5):])
    if first >= NO_LAG_SHARE:
        grids = [(np.zeros(1), np.zeros(1))]
    else:
        grids = [(np.concatenate([[0.0], np.geomspace(0.01, 3.0, 120)]), np.arange(0.0, 1.0 + 1e-9, dt / 5))]
    best = (np.inf, 0.0, 0.0, 0.0)
    for refine in range(3):
        taus, delays = grids[-1]
        for td in delays:
            for tau in taus:
                shape = _lag_shape(t, dt, tau, td, mean)
                gain = float(shape @ dy / max(shape @ shape, 1e-12))
                sse = float(np.sum((dy - gain * shape) ** 2))
                if sse < best[0] * (1.0 - 1e-9):  # ties keep the shorter lag and delay
                    best = (sse, tau, td, gain)
        if best[1] == 0.0 and best[2] == 0.0:
            break
        width = 0.05 / 4**refine
        grids.append((best[1] * np.linspace(1 - width, 1 + width, 41),
                      np.clip(best[2] + dt * np.linspace(-width, width, 21), 0.0, None)))
    sse, tau, td, gain = best
    with_level = np.concatenate([[0.0], dy])
    sst = float(np.sum((with_level - np.mean(with_level)) ** 2))
    return StepResponse(float(tau), float(td), math.sqrt(sse / len(y)) / abs(gain), 1.0 - sse / sst, len(y),
                        y0 + gain * _lag_shape(t, dt, tau, td, mean))


def reports_mean_acceleration(samples: np.ndarray, dt: float) -> bool:
    """Whether the plant's acceleration is its speed change over the step (Δv / Δt), as our FMUs report it,
    rather than the value at the step's end."""
    a, v = samples["vehicle_acceleration"][1:], samples["vehicle_speed"]
    return bool(np.allclose(a, np.diff(v) / dt, rtol=1e-6, atol=1e-6))


def _torque_steps(rec: _Recorder, gear: int, idle: float, governor: float, driveline: Traction,
                  full_load_nm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """The settled low request, the step up and the step down of `_torque_lag` in `gear` (samples), or
    None when they reach the governor or leave the gear."""
    ratio, eta = driveline.gear_ratios[gear - 1], driveline.efficiency.value
    low = 0.15 * rec.traction_nm
    high = min(low + 0.6 * rec.traction_nm, 0.6 * full_load_nm * ratio * eta)
    o = rec.reset()
    for _ in range(3000):  # up one gear at a time, each once the clutch has locked
        if o.gear == gear and not o.shift_in_progress and o.engine_speed > 1.3 * idle:
            break
        up = o.gear < gear and o.engine_speed > 1.8 * idle and not o.shift_in_progress
        o = rec.step(2.0 * rec.traction_nm, o.gear + 1 if up else o.gear)
    else:
        raise PlantError(f"identification: could not lock the clutch in gear {gear} (torque-lag experiment)")
    before = _samples(rec.run(low, gear, 2 * rec.settle))[-rec.settle:]
    n = int(math.ceil(LAG_RECORD_S / rec.dt))
    up = _samples(rec.run(high, gear, n))
    down = _samples(rec.run(low, gear, n))
    if np.any(up["engine_speed"] > 0.95 * governor) or np.any(np.concatenate([up, down])["gear"] != gear):
        return None
    return before, up, down, n


def _torque_lag(rec: _Recorder, idle: float, governor: float, road: CoastDown, driveline: Traction,
                full_load_nm: float) -> tuple[ActuatorLag, dict[str, np.ndarray]]:
    """Torque steps at constant gear: drive up to 3rd (or the top gear, if lower), hold a small traction
    torque until the response has settled, then step the request up by about 0.8 m/s² and, LAG_RECORD_S
    later, back down. The wheel force is what the acceleration says, m a + F_r(v) (the road load moves
    with the speed during the step); each step's response is fitted by `fit_step_response`, as a mean over
    the step where the plant's acceleration is Δv / Δt. The step stays within 60 % of the engine's full
    load, so the engine gives what is asked and only its dynamics show. A truck whose 3rd gear is too
    short for the steps (a light one on a deep gearbox reaches the governor in them) takes the next
    gear up that holds them."""
    for gear in range(min(3, rec.n_gears), rec.n_gears + 1):
        steps = _torque_steps(rec, gear, idle, governor, driveline, full_load_nm)
        if steps is not None:
            break
    else:
        raise PlantError("identification: the torque-lag steps reached the governor or left the gear in every "
                         f"gear from {min(3, rec.n_gears)} up")
    before, up, down, n = steps
    m = road.mass_kg

    def force(s: np.ndarray) -> np.ndarray:
        return m * s["vehicle_acceleration"] + road.resistance_n(s["vehicle_speed"])

    t = rec.dt * np.arange(1, n + 1)
    f_low, f_up, f_down = float(np.median(force(before))), force(up), force(down)
    mean = reports_mean_acceleration(np.concatenate([up, down]), rec.dt)
    rise = fit_step_response(t, f_up, f_low, mean)
    fall = fit_step_response(t, f_down, float(np.median(f_up[-rec.settle:])), mean)
    lag = ActuatorLag(time_constant_s=rise.time_constant_s, release_time_constant_s=fall.time_constant_s,
                      dead_time_s=rise.dead_time_s, residual_rms=max(rise.residual_rms, fall.residual_rms),
                      r2=min(rise.r2, fall.r2))
    samples = {"t": np.concatenate([t, t + t[-1]]), "force": np.concatenate([f_up, f_down]),
               "fitted": np.concatenate([rise.fitted, fall.fitted]), "rise_n": rise.n, "fall_n": fall.n}
    return lag, samples


@dataclass(frozen=True)
class EngineMaps:
    speed_grid: np.ndarray
    torque_grid: np.ndarray
    fuel: np.ndarray  # g/s on (speed_grid, torque_grid)
    full_load: np.ndarray  # N.m on speed_grid
    motoring: np.ndarray  # N.m on speed_grid
    fuel_fit: Fit


def _engine_maps(points: OperatingPoints, motoring: np.ndarray, idle: float, governor: float) -> EngineMaps:
    """Full-load and motoring curves and the fuel map on a regular grid (100 rpm by 20 N.m)."""
    speed_grid = np.arange(idle, governor + 1e-9, 100 * RPM_TO_RADPS)
    if speed_grid[-1] < governor - 1e-9:
        speed_grid = np.append(speed_grid, speed_grid[-1] + 100 * RPM_TO_RADPS)
    fuel_pts = points.fuel
    full_curve = _curve(points.full_load, speed_grid)
    drag_curve = _curve(motoring, speed_grid, extend=True)
    full_curve[-1] = 0.0  # governed: no torque at the governor speed
    t_lo = math.floor(drag_curve.min() / 20) * 20
    t_hi = math.ceil(full_curve.max() / 20) * 20
    torque_grid = np.arange(t_lo, t_hi + 1e-9, 20.0)
    fuel = _fuel_grid(fuel_pts, speed_grid, torque_grid)
    pred = np.array([Grid2D.of(speed_grid, torque_grid, fuel)(w, t) for w, t in fuel_pts[:, :2]])
    fit = Fit(float(np.mean(fuel_pts[:, 2])), float(np.sqrt(np.mean((pred - fuel_pts[:, 2]) ** 2))), len(fuel_pts),
              "g/s")
    return EngineMaps(speed_grid, torque_grid, fuel, full_curve, drag_curve, fit)


def _curve(points: np.ndarray, grid: np.ndarray, extend: bool = False) -> np.ndarray:
    """A torque curve from (speed, torque) points: per grid speed, the median of the points within a
    quarter cell (narrow, so the slope within a cell does not bias it); empty cells filled linearly
    between measured ones and held beyond them, or with `extend` continued along the line through the
    EXTEND_CELLS measured cells at that end (the motoring curve, which no experiment measures right up to
    the governor, where the engine speed falls while the torque settles, nor down to idle)."""
    out = np.full(grid.size, np.nan)
    half = 0.25 * (grid[1] - grid[0])
    for i, w in enumerate(grid):
        sel = points[np.abs(points[:, 0] - w) <= half, 1]
        if sel.size:
            out[i] = np.median(sel)
    good = np.flatnonzero(np.isfinite(out))
    filled = np.interp(grid, grid[good], out[good])
    if extend and good.size >= 2:
        ends = ((good[:EXTEND_CELLS], slice(0, good[0])), (good[-EXTEND_CELLS:], slice(good[-1] + 1, None)))
        for cells, beyond in ends:
            slope, intercept = np.polyfit(grid[cells], out[cells], 1)
            filled[beyond] = slope * grid[beyond] + intercept
    return filled


def _fuel_grid(pts: np.ndarray, speed_grid: np.ndarray, torque_grid: np.ndarray) -> np.ndarray:
    """Fuel rate on the grid: linear interpolation of the scattered points, nearest outside their hull."""
    ww, tt = np.meshgrid(speed_grid, torque_grid, indexing="ij")
    lin = griddata(pts[:, :2], pts[:, 2], (ww, tt), method="linear")
    near = griddata(pts[:, :2], pts[:, 2], (ww, tt), method="nearest")
    return np.maximum(np.where(np.isfinite(lin), lin, near), 0.0)


@dataclass(frozen=True)
class Validation:
    """The validation drive's residuals a_measured − a_nominal, the nominal acceleration from the torque
    the filter's model of the actuator delivers (`ActuatorLag.safety_relevant` followed from the applied
    requests) or, for comparison, from the request itself; and the robust margin."""

    residual: np.ndarray  # the filter's model, lag included where it has one, every step with the truck moving
    residual_lag_free: np.ndarray  # the request as delivered at once, shift steps left out (the former estimate)

    @property
    def margin_mps2(self) -> float:
        """The 99.5 % quantile of the residual's positive part: the rows bound the truck's acceleration from
        above (every row is violated by more acceleration than modelled, never by less), so only a plant
        that accelerates more than the model eats into h. A traction interruption and the step in which
        traction resumes only take traction away (the brakes, which are not interrupted, deliver negative
        requests), so shift steps are kept, and contribute nothing."""
        return _quantile(np.maximum(self.residual, 0.0))

    @property
    def two_sided_lag_free_mps2(self) -> float:
        """The former estimate: 99.5 % of |a − a_nominal| for a lag-free model, shift steps left out."""
        return _quantile(np.abs(self.residual_lag_free))


def _quantile(x: np.ndarray) -> float:
    return float(np.quantile(x, 0.995)) if x.size else 0.0


def _validation(rec: _Recorder, spec: VehicleSpec, speeds: np.ndarray | None) -> Validation:
    """Drive a speed trace with proportional tracking, as in operation: the residuals of the nominal model."""
    if speeds is None:
        t = np.arange(0, 240, rec.dt)
        speeds = np.clip(8 + 7 * np.sin(2 * np.pi * t / 60) + 3 * np.sin(2 * np.pi * t / 17), 0, None)
    m = rec.mass or spec.mass_kg
    o = rec.reset()
    resid, resid_free = [], []
    gear = 1
    lag = spec.torque_lag.safety_relevant  # the filter's model of the actuator
    delivered = 0.0  # the lag's state, followed from the requests as the filter's observer does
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
        o = rec.step(applied, gear)
        acting = lag.mean_over(delivered, applied, rec.dt)
        delivered = lag.follow(delivered, applied, rec.dt)
        if v0 > 0.5:
            resist = spec.resistance(v0, m, 0.0)
            resid.append(o.vehicle_acceleration - (acting / spec.wheel_radius_m - resist) / m)
            if not o.shift_in_progress:
                resid_free.append(o.vehicle_acceleration - (applied / spec.wheel_radius_m - resist) / m)
    return Validation(np.asarray(resid), np.asarray(resid_free))


def identify(plant: Plant, mass_kg: float | None = None, name: str = "identified", air_density: float | None = None,
             gravity: float = 9.81, fuel_density: float = 0.85, validation_speeds: np.ndarray | None = None,
             seed: int = 0) -> IdentificationResult:
    """The nominal vehicle of `plant` from the experiments above in turn. `mass_kg` and `air_density`
    default to the FMU's own values where its map declares them (the air density then to ISA)."""
    where = plant.info.signal_map or plant.info.name
    missing = plant.info.missing(NEEDS)
    if missing:
        raise SignalMapError(f"{where}: identification needs {', '.join(missing)}, which the plant does not provide; "
                             "map them")
    declared = plant.info.parameters
    mass_kg, mass_from = _given(mass_kg, declared.get("vehicle_mass"), None, "vehicle_mass", "")
    if mass_kg is None:
        raise SignalMapError(f"{where}: the vehicle mass is not mapped (vehicle_mass) and none was given: "
                             "identification needs the mass the FMU runs at (identify --mass)")
    air_density, air_from = _given(air_density, declared.get("air_density"), ISA_AIR_DENSITY, "air_density",
                                   "ISA sea level (not mapped)")
    final_drive, final_from = _given(None, declared.get("final_drive_ratio"), 1.0, "final_drive_ratio", TOTALS_ONLY)
    rec = _Recorder(plant, mass_kg, gravity)
    idle = _idle_speed(rec)
    governor_fit = _governor(rec)
    governor = governor_fit.value * RPM_TO_RADPS
    sweep = _gear_sweep(rec, idle, governor)
    road = _coast_down(rec, sweep, mass_kg, gravity, air_density)
    driveline = _traction(rec, idle, sweep, road)
    brake = _braking(rec, sweep, road, driveline)
    launch_max = _launch_gear_max(rec, idle)
    points = _operating_points(rec, idle, governor, seed)
    motoring = _motoring_points(rec, idle, governor, driveline, float(points.full_load[:, 1].max()))
    maps = _engine_maps(points, motoring, idle, governor)
    lag, lag_samples = _torque_lag(rec, idle, governor, road, driveline, float(np.max(maps.full_load)))
    spec = VehicleSpec(
        name=name, mass_kg=mass_kg, mass_min_kg=mass_kg, mass_max_kg=mass_kg,
        wheel_radius_m=driveline.wheel_radius.value, frontal_area_m2=road.cda_m2.value, drag_coefficient=1.0,
        rolling_resistance=road.rolling_resistance.value, air_density_kgpm3=air_density, gravity_mps2=gravity,
        gear_ratios=tuple(r / final_drive for r in driveline.gear_ratios), final_drive_ratio=final_drive,
        efficiency=driveline.efficiency.value,
        brake_max_deceleration_mps2=brake.value, shift_time_s=sweep.shift_time.value, idle_speed_radps=idle,
        governor_speed_radps=governor, fuel_density_kgpl=fuel_density,
        full_load=Grid1D.of(maps.speed_grid, maps.full_load), motoring=Grid1D.of(maps.speed_grid, maps.motoring),
        fuel_map=Grid2D.of(maps.speed_grid, maps.torque_grid, maps.fuel),
        max_fuel_rate_gps=float(np.max(points.fuel[:, 2])), launch_gear_max=launch_max, torque_lag=lag,
    )
    validation = _validation(rec, spec, validation_speeds)
    margin = validation.margin_mps2
    fits = {
        "rolling_resistance": road.rolling_resistance, "cda_m2": road.cda_m2,
        "wheel_radius_m": driveline.wheel_radius, "efficiency": driveline.efficiency,
        "brake_max_deceleration_mps2": brake,
        "launch_gear_max": Fit(float(launch_max), 0.0, min(launch_max + 1, rec.n_gears) - 1),
        "fuel_map_gps": maps.fuel_fit,
        "idle_speed_rpm": Fit(idle / RPM_TO_RADPS, 0.0, 10, "rpm"),
        "governor_speed_rpm": governor_fit,
        "shift_time_s": sweep.shift_time,
        "torque_lag_s": Fit(lag.time_constant_s, lag.residual_rms, int(lag_samples["rise_n"]), "s", lag.r2),
        "torque_release_lag_s": Fit(lag.release_time_constant_s, lag.residual_rms, int(lag_samples["fall_n"]), "s",
                                    lag.r2),
        "torque_dead_time_s": Fit(lag.dead_time_s, lag.residual_rms, int(lag_samples["rise_n"]), "s", lag.r2),
    }
    experiments = {"gear_sweep": sweep.samples, "coast_down": road.samples, "traction": driveline.samples,
                   "fuel_points": {"w": points.fuel[:, 0], "t": points.fuel[:, 1], "fuel": points.fuel[:, 2]},
                   "motoring": {"w": motoring[:, 0], "t": motoring[:, 1]},
                   "torque_lag": {k: np.asarray(lag_samples[k]) for k in ("t", "force", "fitted")},
                   "validation": {"residual": validation.residual,
                                  "residual_lag_free": validation.residual_lag_free}}
    grids = {"speed_radps": maps.speed_grid, "torque_nm": maps.torque_grid, "fuel_gps": maps.fuel,
             "full_load_nm": maps.full_load, "motoring_nm": maps.motoring}
    sources = {"mass_kg": mass_from, "air_density_kgpm3": air_from, "final_drive_ratio": final_from}
    return IdentificationResult(replace(spec, acceleration_residual_mps2=margin), grids, fits, margin,
                                validation.two_sided_lag_free_mps2, experiments, sources)


def _given(value: float | None, declared: float | None, default: float | None, signal: str, default_is: str
           ) -> tuple[float | None, str]:
    """A quantity identification cannot measure: the caller's value, else the FMU's (the mapped parameter's
    start value), else the default; and where it came from."""
    if value is not None:
        return value, "given"
    if declared is not None:
        return declared, f"the FMU's {signal} parameter"
    return default, default_is
