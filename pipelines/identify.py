"""`ecoassist identify`: fit the nominal vehicle model of a black-box FMU and write its spec."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from ecoassist.io import check_writable, json_default, write_all_atomic
from ecoassist.models.parameters import load_parameters
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.files import vehicle_spec_files
from ecoassist.vehicle.identify import IdentificationResult, identify
from ecoassist.vehicle.spec import VehicleSpec


def identify_fmu(fmu: Path, signal_map: Path | None, out: Path, mass_kg: float | None = None,
                 mass_range_kg: tuple[float, float] | None = None, air_density: float | None = None
                 ) -> IdentificationResult:
    """`mass_kg` and `air_density` default to the FMU's own (its mapped parameters' start values)."""
    check_writable(out)  # before the experiments, not after them
    with FmuPlant(fmu, signal_map) as plant:
        result = identify(plant, mass_kg, name=f"{fmu.stem} (identified)", air_density=air_density)
    if mass_range_kg:
        result.spec = replace(result.spec, mass_min_kg=mass_range_kg[0], mass_max_kg=mass_range_kg[1])
    spec = result.spec
    summary = result.summary() | {"fmu": str(fmu), "signal_map": str(signal_map) if signal_map else None,
                                  "mass_kg": spec.mass_kg}
    files = vehicle_spec_files(spec, out, result.grids, {"identified from": str(fmu), "robust ECBF margin m/s2":
                                                          round(result.margin_mps2, 4), "given": result.sources})
    write_all_atomic({**files, out.with_suffix(".fit.json"): json.dumps(summary, indent=2, default=json_default) + "\n",
                      out.with_suffix(".fit.png"): _figure(result)})  # the spec and its evidence together
    return result


def true_spec(parameter_set: str) -> VehicleSpec:
    """The spec of one of our own parameter sets (the truth behind its FMU), for `identify --against`."""
    return VehicleSpec.from_parameters(load_parameters(parameter_set))


def _figure(r: IdentificationResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 5, figsize=(20, 3.8))
    c = r.experiments["coast_down"]
    spec = r.spec
    v = np.linspace(0, c["v"].max(), 50)
    ax[0].plot(c["v"], -c["a"], ".", ms=2, label="measured")
    ax[0].plot(v, [spec.resistance(x, spec.mass_kg, 0.0) / spec.mass_kg for x in v], label="fit")
    ax[0].set(title="coast-down: F_r / m", xlabel="speed [m/s]", ylabel="deceleration [m/s²]")
    ax[0].legend()
    t = r.experiments["traction"]
    ax[1].plot(t["torque"], t["force"], ".", ms=2)
    tt = np.linspace(0, t["torque"].max(), 10)
    ax[1].plot(tt, tt / spec.wheel_radius_m)
    ax[1].set(title=f"traction: r_w = {spec.wheel_radius_m:.4f} m", xlabel="wheel torque [N·m]",
              ylabel="m a + F_r [N]")
    f = r.experiments["fuel_points"]
    sc = ax[2].scatter(f["w"] * 30 / np.pi, f["t"], c=f["fuel"], s=3)
    fig.colorbar(sc, ax=ax[2], label="fuel [g/s]")
    ax[2].set(title="fuel map sweep", xlabel="engine speed [rpm]", ylabel="engine torque [N·m]")
    ax[3].hist(r.experiments["validation"]["residual"], bins=60)
    ax[3].axvline(r.margin_mps2, color="r")
    lag = spec.torque_lag
    ax[3].set(title=f"residual of the filter's model; margin {r.margin_mps2:.3f} m/s²",
              xlabel="a_meas - a_nominal [m/s²]")
    s = r.experiments["torque_lag"]
    ax[4].plot(s["t"], s["force"] / 1000, ".", ms=3, label="m a + F_r")
    ax[4].plot(s["t"], s["fitted"] / 1000, label="fit")
    ax[4].set(title=f"torque steps: lag {lag.time_constant_s:.3g} s up, {lag.release_time_constant_s:.3g} s down",
              xlabel="time after the step up [s]", ylabel="wheel force [kN]")
    ax[4].legend()
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=100)
    plt.close(fig)
    return out.getvalue()
