"""Child process of cosim_harness.run_libcosim: runs a system description (JSON) with libcosim.

Usage: python libcosim_worker.py system.json result.json. Exits non-zero with one line on stderr when
libcosim refuses a call; a crash inside libcosim ends the process, which the parent reports.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from libcosimpy import CosimConstants
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

NS_PER_S = 1_000_000_000


def main(spec_path: Path, out_path: Path) -> None:
    spec = json.loads(spec_path.read_text())
    log_output_level(CosimLogLevel.WARNING)
    step_ns = round(spec["step_size"] * NS_PER_S)  # libcosim's time is integer nanoseconds
    execution = CosimExecution.from_step_size(step_size=step_ns)
    # libcosimpy 0.0.6's connect_integer_variables calls a wrapper by a name it never defined
    # (it stored it as __connect_int_variables): point the one at the other
    if not hasattr(execution, "_CosimExecution__connect_integer_variables"):
        execution._CosimExecution__connect_integer_variables = execution._CosimExecution__connect_int_variables
    slaves, index, variables = [], {}, {}
    for name, path in spec["fmus"].items():
        slaves.append(CosimLocalSlave(fmu_path=path, instance_name=name))  # kept alive: libcosim holds its pointer
        index[name] = execution.add_local_slave(slaves[-1])
        if index[name] < 0:
            sys.exit(f"libcosim could not add {path} as {name!r}")
        variables[name] = {
            v.name.decode(): (CosimVariableType(v.type), v.reference) for v in execution.slave_variables(index[name])
        }

    def ref(signal: str) -> tuple[int, CosimVariableType, int]:
        instance, _, variable = signal.partition(".")
        if variable not in variables[instance]:
            sys.exit(f"{instance!r} has no variable {variable!r}")
        kind, vr = variables[instance][variable]
        return index[instance], kind, vr

    for signal, value in spec["start_values"].items():
        i, kind, vr = ref(signal)
        setter = {CosimVariableType.REAL: execution.real_initial_value,
                  CosimVariableType.INTEGER: execution.integer_initial_value,
                  CosimVariableType.BOOLEAN: execution.boolean_initial_value}[kind]  # fmt: skip
        if not setter(i, vr, value):
            sys.exit(f"libcosim refused the start value {signal}={value!r}")
    for src, dst in spec["connections"]:
        (i_out, kind, vr_out), (i_in, kind_in, vr_in) = ref(src), ref(dst)
        if kind != kind_in:
            sys.exit(f"connection {src} -> {dst} joins a {kind.name} to a {kind_in.name}")
        connect = {CosimVariableType.REAL: execution.connect_real_variables,
                   CosimVariableType.INTEGER: execution.connect_integer_variables,
                   CosimVariableType.BOOLEAN: execution.connect_boolean_variables}[kind]  # fmt: skip
        if connect(i_out, vr_out, i_in, vr_in) != CosimConstants.success:  # a status code, not a bool
            sys.exit(f"libcosim refused the connection {src} -> {dst}")

    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    override = CosimManipulator.create_override()  # the input schedule: values held over the next step
    execution.add_manipulator(override)
    inputs = [(ref(s), values) for s, values in spec["inputs"].items()]
    outputs = [(s, ref(s)) for s in spec["outputs"]]
    recorded: dict[str, list] = {s: [] for s in spec["outputs"]}
    for k in range(spec["n_steps"]):
        for (i, kind, vr), values in inputs:
            ok = {CosimVariableType.REAL: override.slave_real_values,
                  CosimVariableType.INTEGER: override.slave_integer_values,
                  CosimVariableType.BOOLEAN: override.slave_boolean_values}[kind](i, [vr], [values[k]])  # fmt: skip
            if not ok:
                sys.exit(f"libcosim refused the input value at step {k}")
        if not execution.step(1):
            sys.exit(f"libcosim failed at step {k} (t = {k * spec['step_size']:g} s)")
        for signal, (i, kind, vr) in outputs:
            last = {CosimVariableType.REAL: observer.last_real_values,
                    CosimVariableType.INTEGER: observer.last_integer_values,
                    CosimVariableType.BOOLEAN: observer.last_boolean_values}[kind]  # fmt: skip
            recorded[signal].append(last(i, [vr])[0])
    out_path.write_text(json.dumps(recorded))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
