"""The plant demo: build and check the FMU, then drive it over ARTEMIS Urban with a simple
proportional speed-tracking torque and a speed-based gear schedule (no baseline, no agent), and
write a trace, a figure and a summary."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ecoassist.cycles import load_cycle
from ecoassist.io import write_bytes_atomic, write_json_atomic, write_text_atomic
from ecoassist.plant import FmuPlant
from ecoassist.plant.check import check_fmu
from fmu.builder import ensure_fmu
from models.parameters import load_parameters

GALLON_L = 3.785411784
MILE_M = 1609.344


def simple_gear(gear: int, speed_mps: float, ratios: np.ndarray, wheel_radius: float) -> int:
    """One gear up above 1700 rpm, one down below 1000 rpm (a plain hysteresis schedule)."""
    rpm = speed_mps / wheel_radius * ratios[gear - 1] * 30 / np.pi
    if rpm > 1700 and gear < len(ratios):
        return gear + 1
    if rpm < 1000 and gear > 1:
        return gear - 1
    return gear


def run_demo(params_name: str = "paper", out_dir: Path = Path("reports/demo"), cycle: str = "artemis_urban") -> dict:
    params = load_parameters(params_name)
    built = ensure_fmu(params)
    print(f"FMU {built.path} (GUID {built.guid})")
    report = check_fmu(built.path)
    print(report.summary())
    write_json_atomic(out_dir / "fmu_check.json", report.to_json())

    cyc = load_cycle(cycle).resample(0.1)
    ratios = np.asarray(params.transmission.gear_ratios) * params.transmission.final_drive_ratio
    m, rw = params.vehicle.mass_kg, params.vehicle.wheel_radius_m
    rows = []
    with FmuPlant(built.path) as plant:
        o = plant.reset(vehicle_mass=m)
        for k in range(len(cyc.time_s) - 1):
            target = cyc.speed_mps[k + 1]
            torque = m * rw * (2.0 * (target - o.vehicle_speed) + 9.81 * params.vehicle.rolling_resistance)
            gear = simple_gear(o.gear, o.vehicle_speed, ratios, rw)
            o = plant.step(torque, gear)
            rows.append((plant.time, target, o.vehicle_speed, torque, o.wheel_torque, o.gear, o.fuel_rate, o.fuel_mass,
                         o.distance))
    arr = np.array(rows)
    fuel_l = arr[-1, 7] / 1000.0 / params.fuel.diesel_density_kgpl
    dist = arr[-1, 8]
    summary = {
        "fmu": str(built.path),
        "guid": built.guid,
        "sha256": built.sha256,
        "parameter_set": params.name,
        "cycle": cycle,
        "distance_km": dist / 1000.0,
        "fuel_g": arr[-1, 7],
        "l_per_100km": fuel_l / (dist / 1e5),
        "mpg": (dist / MILE_M) / (fuel_l / GALLON_L),
        "speed_rms_error_mps": float(np.sqrt(np.mean((arr[:, 1] - arr[:, 2]) ** 2))),
        "fmu_check_passed": report.passed,
    }
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["time_s", "target_speed_mps", "speed_mps", "torque_request_nm", "wheel_torque_nm", "gear",
                "fuel_rate_gps", "fuel_mass_g", "distance_m"])
    w.writerows(rows)
    write_text_atomic(out_dir / "trace.csv", buf.getvalue())
    write_json_atomic(out_dir / "summary.json", summary)
    write_bytes_atomic(out_dir / "demo.png", _figure(arr, cycle))
    print(f"demo on {cycle}: {summary['distance_km']:.2f} km, {summary['mpg']:.2f} MPG, "
          f"{summary['l_per_100km']:.1f} L/100 km, speed RMS error {summary['speed_rms_error_mps']:.2f} m/s")
    print(f"wrote {out_dir}/trace.csv, summary.json, demo.png, fmu_check.json")
    return summary


def _figure(arr: np.ndarray, cycle: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    ax[0].plot(arr[:, 0], arr[:, 1] * 3.6, label="cycle")
    ax[0].plot(arr[:, 0], arr[:, 2] * 3.6, label="truck", lw=0.8)
    ax[0].set_ylabel("speed [km/h]")
    ax[0].legend()
    ax[1].plot(arr[:, 0], arr[:, 4], lw=0.6)
    ax[1].set_ylabel("wheel torque [N·m]")
    ax[2].step(arr[:, 0], arr[:, 5], where="post")
    ax[2].set_ylabel("gear")
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"Plant demo on {cycle} (proportional speed tracking, no assistant)")
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=110)
    plt.close(fig)
    return out.getvalue()
