"""An SSP package run by a third-party master: the Open Simulation Platform's libcosim (libcosimpy),
which reads the SSD, its parameter set and its connections itself. Its fixed-step algorithm steps every
component and then passes the values on (a step of delay on each link of plant -> scenario -> assistant
-> plant), so it is not our world's step; it shows that the package stands on its own.

libcosim aborts the process on some FMU errors, so `run_libcosim` runs it in a child process
(`python -m ecoassist.ssp.libcosim_run PACKAGE STEPS`), which prints one JSON line."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ecoassist.ssp.ssd import SspError


def _run(directory: Path, n_steps: int, step_s: float, plant: dict[str, str], stop_on: tuple[str, str]) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    ex = CosimExecution.from_ssp_file(ssp_path=str(directory), step_size=int(round(step_s * 1e9)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    index = {name: ex.slave_index_from_instance_name(name) for name in ("Plant", stop_on[0])}
    refs = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for name, i in index.items()}
    reals = [refs["Plant"][plant[k]] for k in ("distance", "fuel_mass")]
    steps, stopped = 0, False
    while steps < n_steps and not stopped:
        if not ex.step():
            raise SspError(f"{directory}: libcosim failed at step {steps + 1}")
        steps += 1
        stopped = bool(obs.last_boolean_values(index[stop_on[0]], [refs[stop_on[0]][stop_on[1]]])[0])
    distance, fuel = obs.last_real_values(index["Plant"], reals)
    return {"steps": steps, "distance": distance, "fuel_mass": fuel, "stopped": stopped}


def run_libcosim(ssp: Path, n_steps: int, step_s: float, plant: dict[str, str] | None = None,
                 stop_on: str = "Scenario.collided", timeout_s: float = 600.0) -> dict:
    """libcosim's run of a package: steps made, the plant's last distance and fuel_mass (in the plant's
    own variables and units: `plant` maps distance and fuel_mass to them), whether `stop_on` fired."""
    plant = plant or {"distance": "distance", "fuel_mass": "fuel_mass"}
    with tempfile.TemporaryDirectory(prefix="ecoassist-libcosim-") as tmp:
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(tmp)  # libcosim reads an SSD directory
        cmd = [sys.executable, "-m", "ecoassist.ssp.libcosim_run", tmp, str(n_steps), repr(step_s),
               json.dumps(plant), stop_on]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        errors = [ln for ln in proc.stdout.splitlines() + proc.stderr.splitlines() if "error" in ln.lower()]
        raise SspError(f"{ssp}: libcosim's run failed (exit {proc.returncode}): {errors[-1] if errors else ''}")
    return json.loads(lines[-1])


if __name__ == "__main__":
    directory, n, h, names, stop = sys.argv[1:6]
    comp, _, var = stop.partition(".")
    print(json.dumps(_run(Path(directory), int(n), float(h), json.loads(names), (comp, var))), flush=True)
