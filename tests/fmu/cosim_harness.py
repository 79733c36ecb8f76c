"""Two independent co-simulation masters over the same system description, for interoperability tests.

A `CoSimSystem` names FMU instances, the connections between them (output -> input), start values, an
input schedule and the signals to record; `run_libcosim` runs it with the Open Simulation Platform's
libcosim (in a subprocess: libcosim aborts the process on some FMU errors, and that must fail a test,
not pytest), `run_fmpy` with a small fixed-step master over fmpy's FMU2Slave. Both follow one
semantics, libcosim's fixed-step algorithm:

- start values are set after instantiation, before fmi2SetupExperiment (start time 0);
- step k goes from t_k = k h to t_k+1; the scheduled inputs for step k are set before it, and every
  connected input holds the source's output at t_k (Jacobi: all instances step on the same values);
- the recorded signals are read after every step (t_1 ... t_n).

Signals are named "instance.variable". Nothing here knows the truck: a system of the plant and the
assistant FMU is one more `CoSimSystem`, e.g. (the assistant's variable names are its own)

    CoSimSystem(
        fmus={"plant": truck_fmu, "assistant": assistant_fmu}, step_size=0.1, n_steps=n,
        connections=[("plant.vehicle_speed", "assistant.ego_speed"), ("plant.gear", "assistant.gear"),
                     ("assistant.wheel_torque_request", "plant.wheel_torque_request"),
                     ("assistant.gear_request", "plant.gear_request"), ...],
        inputs={"assistant.radar_gap": gaps, "assistant.lead_speed": lead_speeds, ...},  # the scenario
        outputs=["plant.vehicle_speed", "plant.fuel_mass", "assistant.barrier_h", ...])

and `run_libcosim(system, tmp_path)` must equal `run_fmpy(system)`. At t_0 libcosim passes values
along the connections in initialization mode, so an FMU's outputs must already be its initial ones
there (FMI 2.0's InitialUnknowns); fmpy's master reads them after fmi2ExitInitializationMode. An FMU
that gets this wrong shows as a difference at the first step.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Value = float | int | bool
WORKER = Path(__file__).with_name("libcosim_worker.py")


@dataclass(frozen=True)
class CoSimSystem:
    fmus: Mapping[str, Path]
    step_size: float
    n_steps: int
    outputs: Sequence[str]
    connections: Sequence[tuple[str, str]] = ()
    start_values: Mapping[str, Value] = field(default_factory=dict)
    inputs: Mapping[str, Sequence[Value]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in [*self.outputs, *self.start_values, *self.inputs, *(s for c in self.connections for s in c)]:
            instance, _, variable = name.partition(".")
            if instance not in self.fmus or not variable:
                raise ValueError(f"signal {name!r} is not 'instance.variable' of one of {sorted(self.fmus)}")
        for name, values in self.inputs.items():
            if len(values) != self.n_steps:
                raise ValueError(f"input schedule {name!r} has {len(values)} values for {self.n_steps} steps")

    def to_json(self) -> dict:
        return {
            "fmus": {k: str(Path(v).resolve()) for k, v in self.fmus.items()},
            "step_size": self.step_size,
            "n_steps": self.n_steps,
            "outputs": list(self.outputs),
            "connections": [list(c) for c in self.connections],
            "start_values": dict(self.start_values),
            "inputs": {k: [v.item() if hasattr(v, "item") else v for v in vs] for k, vs in self.inputs.items()},
        }


class MasterFailed(AssertionError):
    """A master did not run the system to the end; the message carries its status and log tail."""


def run_libcosim(system: CoSimSystem, workdir: Path, timeout_s: float = 120.0) -> dict[str, np.ndarray]:
    """The system through libcosim, in a child process with its own TMPDIR (libcosim unpacks FMUs there
    and leaves them behind when it crashes); raises MasterFailed on any non-zero exit, a crash included."""
    workdir.mkdir(parents=True, exist_ok=True)
    spec, out, tmp = workdir / "system.json", workdir / "result.json", workdir / "tmp"
    tmp.mkdir(exist_ok=True)
    spec.write_text(json.dumps(system.to_json()))
    env = {**os.environ, "TMPDIR": str(tmp)}
    try:
        proc = subprocess.run(
            [sys.executable, str(WORKER), str(spec), str(out)],
            capture_output=True, text=True, timeout=timeout_s, env=env,
        )  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
        raise MasterFailed(f"libcosim exited with status {proc.returncode}:\n{tail}")
    return {k: np.asarray(v) for k, v in json.loads(out.read_text()).items()}


def run_fmpy(system: CoSimSystem) -> dict[str, np.ndarray]:
    """The same system through fmpy's FMU2Slave, in this process."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    slaves, variables, dirs = {}, {}, []
    try:
        for name, path in system.fmus.items():
            md = read_model_description(str(path))
            unzipped = extract(str(path))
            dirs.append(unzipped)
            slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=unzipped,
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=name,
            )
            slave.instantiate()
            slaves[name] = slave
            variables[name] = {v.name: v for v in md.modelVariables}

        def ref(signal: str):
            instance, _, variable = signal.partition(".")
            v = variables[instance][variable]
            return slaves[instance], v.type, v.valueReference

        def set_value(signal: str, value: Value) -> None:
            slave, kind, vr = ref(signal)
            {"Real": lambda: slave.setReal([vr], [float(value)]),
             "Integer": lambda: slave.setInteger([vr], [int(value)]),
             "Boolean": lambda: slave.setBoolean([vr], [bool(value)])}[kind]()  # fmt: skip

        def get_value(signal: str) -> Value:
            slave, kind, vr = ref(signal)
            return {"Real": slave.getReal, "Integer": slave.getInteger, "Boolean": slave.getBoolean}[kind]([vr])[0]

        for signal, value in system.start_values.items():
            set_value(signal, value)
        for slave in slaves.values():
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
        recorded: dict[str, list[Value]] = {s: [] for s in system.outputs}
        for k in range(system.n_steps):
            held = {dst: get_value(src) for src, dst in system.connections}  # sources at t_k, before anyone steps
            for signal, values in system.inputs.items():
                set_value(signal, values[k])
            for signal, value in held.items():
                set_value(signal, value)
            for slave in slaves.values():
                slave.doStep(currentCommunicationPoint=k * system.step_size, communicationStepSize=system.step_size)
            for signal in system.outputs:
                recorded[signal].append(get_value(signal))
        for slave in slaves.values():
            slave.terminate()
    finally:
        for slave in slaves.values():
            slave.freeInstance()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
    return {k: np.asarray(v) for k, v in recorded.items()}
