"""What a run records about where its results come from: file digests, the commit and the package
versions (the manifest), and for a foreign FMU its identity, signal map and identification."""

from __future__ import annotations

import hashlib
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path

from ecoassist.pipelines.assembly import PlantSetup
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.vehicle.spec import VehicleSpec

REPO = Path(__file__).resolve().parent.parent


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=REPO, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def versions() -> dict[str, str]:
    import casadi
    import fmpy
    import gymnasium
    import numpy

    import ecoassist

    out = {"python": platform.python_version(), "ecoassist": ecoassist.__version__, "casadi": casadi.__version__,
           "fmpy": fmpy.__version__, "numpy": numpy.__version__, "gymnasium": gymnasium.__version__}
    try:
        import torch

        out["torch"] = torch.__version__
    except ImportError:  # pragma: no cover
        pass
    return out


def manifest(cfg: ExperimentConfig, setup: PlantSetup, extra: dict | None = None) -> dict:
    from fmpy import read_model_description

    md = read_model_description(str(setup.fmu_path))
    out = {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "versions": versions(),
        "config_name": cfg.name,
        "config_sha256": cfg.digest(),
        "parameter_set": setup.params.name if setup.params else None,
        "fmu": {
            "path": str(setup.fmu_path),
            "guid": md.guid,
            "sha256": sha256_file(setup.fmu_path),
            "model_name": md.modelName,
            "generation_tool": md.generationTool,
            "signal_map": str(setup.map_path) if setup.map_path else None,
        },
    }
    out.update(extra or {})
    return out


def write_foreign_plant_record(cfg: ExperimentConfig, setup: PlantSetup, run_dir: Path, reset_strategy: str) -> None:
    """plant/foreign.json (+ identification.png) for the report's foreign-FMU section."""
    from fmpy import read_model_description

    from ecoassist.io import copy_atomic, read_json_or_none, write_json_atomic
    from ecoassist.plant.signal_map import SignalMap

    if setup.params is not None:
        return  # the built-in truck
    md = read_model_description(str(setup.fmu_path))
    smap = SignalMap.load(setup.map_path) if setup.map_path else SignalMap.identity(md)
    variables = smap.resolve(md, setup.fmu_path)
    rows = []
    for name, var in variables.items():
        m = smap.entries[name]
        rows.append({"signal": name, "variable": var.name, "unit": m.unit or "", "declared_unit": var.unit or "",
                     "factor": m.factor, "offset": m.offset, "causality": var.causality, "type": var.type})
    spec_path = Path(cfg.plant.vehicle) if cfg.plant.vehicle else None
    fit = read_json_or_none(spec_path.with_suffix(".fit.json")) if spec_path else None
    if spec_path and spec_path.with_suffix(".fit.png").exists():
        copy_atomic(spec_path.with_suffix(".fit.png"), run_dir / "plant" / "identification.png")
    margin = cfg.ecbf.design(setup.spec, setup.step_s).margin_mps2
    write_json_atomic(run_dir / "plant" / "foreign.json", {
        "identity": {"path": str(setup.fmu_path), "model_name": md.modelName, "fmi_version": md.fmiVersion,
                     "guid": md.guid, "sha256": sha256_file(setup.fmu_path), "generation_tool": md.generationTool,
                     "gears": len(setup.spec.gear_ratios)},
        "signal_map": rows,
        "signal_map_path": str(setup.map_path) if setup.map_path else None,
        "reset_strategy": reset_strategy,
        "vehicle_spec": str(spec_path) if spec_path else None,
        "identified": identified_parameters(setup.spec),
        "identification": fit,
        "margin_mps2": margin,
        "margin_source": "config ecbf.margin_mps2" if cfg.ecbf.margin_mps2 is not None else
        "the vehicle spec's acceleration residual (identification: 99.5 % quantile of |a_FMU - a_nominal|)",
    })


def identified_parameters(spec: VehicleSpec) -> list[dict]:
    """The nominal model's figures for the report (what the ECBF and the baselines assume of the FMU): the
    resistance, the driveline with every gear, the engine's limits and, where the spec has one, its torque lag."""
    rpm = 30.0 / 3.141592653589793
    rows = [("mass (nominal)", spec.mass_kg, "kg"), ("mass range", f"{spec.mass_min_kg:g} .. {spec.mass_max_kg:g}",
                                                      "kg"),
            ("rolling resistance f", spec.rolling_resistance, ""),
            ("C_d·A", spec.frontal_area_m2 * spec.drag_coefficient, "m2"),
            ("air density", spec.air_density_kgpm3, "kg/m3"), ("wheel radius", spec.wheel_radius_m, "m"),
            ("final drive ratio", spec.final_drive_ratio, ""),
            *((f"gear {g} ratio" + (" (total)" if spec.final_drive_ratio == 1.0 else ""), r, "")
              for g, r in enumerate(spec.gear_ratios, start=1)),
            ("driveline efficiency", spec.efficiency, ""), ("shift time", spec.shift_time_s, "s"),
            ("launch gears", f"1 .. {spec.launch_gear_max}", ""),
            ("service-brake deceleration", spec.brake_max_deceleration_mps2, "m/s2"),
            ("idle speed", spec.idle_speed_radps * rpm, "rpm"),
            ("governor speed", spec.governor_speed_radps * rpm, "rpm"),
            ("peak fuel rate", spec.max_fuel_rate_gps, "g/s"),
            ("acceleration residual (robust margin)", spec.acceleration_residual_mps2, "m/s2")]
    rows += _lag_rows(spec)
    return [{"parameter": p, "value": v, "unit": u} for p, v, u in rows]


def _lag_rows(spec: VehicleSpec) -> list[tuple[str, object, str]]:
    """The actuator's lag (time constants, dead time, the fit's quality), or one row saying there is none."""
    lag = spec.torque_lag
    if not lag.lagged:
        return [("torque lag", "none", "")]
    return [("torque lag, rising (time constant)", lag.time_constant_s, "s"),
            ("torque lag, released (time constant)", lag.release_time_constant_s, "s"),
            ("torque dead time", lag.dead_time_s, "s"),
            ("torque-lag fit: residual RMS (of the step)", lag.residual_rms, ""),
            ("torque-lag fit: R²", lag.r2, "")]
