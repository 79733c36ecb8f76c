"""`FmuPlant`: any FMI 2.0 co-simulation FMU as a `Plant`, over fmpy's low-level calls.

The hot path (`step`) does one setReal, one doStep and one get per output type, on ctypes buffers
allocated once, through the ctypes functions fmpy binds (fmpy's Python wrapper around each call is
skipped there; the status is checked inline). The integer input is only sent when it changes (the
FMU holds its inputs).
Each step returns a fresh `PlantOutputs` record in canonical SI. Unmapped optional outputs follow the
rule declared in `signals.py`: derived from the required ones, False, or absent (None).
"""

from __future__ import annotations

import ctypes
import math
import shutil
import struct
import weakref
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Integer, fmi2Real, fmi2ValueReference

from ecoassist.errors import FmuError, PlantError
from ecoassist.plant.archive import OpenedFmu, open_fmu
from ecoassist.plant.base import PlantInfo
from ecoassist.plant.signal_map import Mapping, SignalMap
from ecoassist.plant.signals import BY_NAME, OUTPUTS, PARAMETERS, PlantOutputs
from ecoassist.plant.slave import STATUS as _STATUS
from ecoassist.plant.slave import callbacks, slave_of
from ecoassist.plant.trace import CallTrace

ResetStrategy = Literal["auto", "state", "reset", "reinstantiate"]
_OUTPUTS_OF_TYPE = {t: tuple(n for n in OUTPUTS if BY_NAME[n].type == t) for t in ("Real", "Integer", "Boolean")}
_new_record = tuple.__new__


def _vr_array(vrs: list[int]):
    return (fmi2ValueReference * max(1, len(vrs)))(*vrs)


class _NonFiniteOutput(ValueError):
    """Outputs that are NaN or infinite (their names and values, for the plant's error)."""


class _OutputReader:
    """Builds the `PlantOutputs` record from the output buffers the FMU writes (one per type, the mapped
    outputs of that type in the table's order): canonical SI units, and the rule of signals.py for an
    optional output the plant does not map (derived from the required outputs and the previous record,
    False, or None)."""

    def __init__(self, buffers: dict[str, ctypes.Array], mapped: dict[str, tuple[float, float]],
                 step_size: float) -> None:
        """`buffers` by signal type; `mapped`: each mapped output's (factor, offset) to canonical SI."""
        in_buffer = {t: [n for n in names if n in mapped] for t, names in _OUTPUTS_OF_TYPE.items()}
        self._real_names = in_buffer["Real"]
        self._real, self._integer, self._boolean = buffers["Real"], buffers["Integer"], buffers["Boolean"]
        # struct reads a whole buffer into a tuple at once (much faster than iterating a ctypes array)
        self._unpack_real = struct.Struct(f"{len(in_buffer['Real'])}d").unpack_from
        self._unpack_integer = struct.Struct(f"{len(in_buffer['Integer'])}i").unpack_from
        self._unpack_boolean = struct.Struct(f"{len(in_buffer['Boolean'])}i").unpack_from
        self._h = step_size
        # where each output comes from: (kind, index in its buffer, factor, offset)
        self._sources: list[tuple[str, int, float, float]] = []
        for name in OUTPUTS:
            signal = BY_NAME[name]
            if name in mapped:
                self._sources.append((signal.type, in_buffer[signal.type].index(name), *mapped[name]))
            else:
                self._sources.append((signal.absent, -1, 1.0, 0.0))  # "derived", "false" or "none"
        self.available: tuple[str, ...] = tuple(n for n, src in zip(OUTPUTS, self._sources, strict=True)
                                                if src[0] != "none")
        # the derived signals' slots in the record, found once (the loop below runs every step)
        self._derived_at = tuple((i, name) for i, (name, src) in enumerate(zip(OUTPUTS, self._sources, strict=True))
                                 if src[0] == "derived")
        self._speed, self._fuel_rate = OUTPUTS.index("vehicle_speed"), OUTPUTS.index("fuel_rate")
        # every output mapped without conversion, and the table lists them type by type: the buffers,
        # one after the other, are the record
        one_after_the_other = tuple(n for names in in_buffer.values() for n in names)
        self._direct = one_after_the_other == OUTPUTS and all(src[2:] == (1.0, 0.0) for src in self._sources)

    def record(self, last: PlantOutputs | None) -> PlantOutputs:
        """The outputs in the buffers now; `last` is the record at the start of the step (None at a
        reset, where derived outputs start from zero). Raises _NonFiniteOutput for NaN or Inf."""
        real = self._unpack_real(self._real)
        if not math.isfinite(sum(real)):
            raise _NonFiniteOutput(", ".join(f"{n}={v}" for n, v in zip(self._real_names, real, strict=True)
                                             if not math.isfinite(v)))
        integer, boolean = self._unpack_integer(self._integer), self._unpack_boolean(self._boolean)
        if self._direct:
            return _new_record(PlantOutputs, (*real, *integer, *map(bool, boolean)))
        values: list = []
        for kind, k, factor, offset in self._sources:
            if kind == "Real":
                values.append(real[k] * factor + offset)
            elif kind == "Integer":
                values.append(integer[k])
            elif kind == "Boolean":
                values.append(bool(boolean[k]))
            else:
                values.append(False if kind == "false" else None)  # derived ones are filled in below
        if self._derived_at:
            derived = self._derived(values[self._speed], values[self._fuel_rate], last)
            for i, name in self._derived_at:
                values[i] = derived[name]
        return _new_record(PlantOutputs, values)

    def _derived(self, v: float, f: float, last: PlantOutputs | None) -> dict[str, float]:
        """The signals with absent="derived": the speed change over the step, and trapezoidal integrals
        of speed and fuel rate from the reset (zero at it)."""
        if last is None:
            return {"vehicle_acceleration": 0.0, "distance": 0.0, "fuel_mass": 0.0}
        h, v0, f0 = self._h, last.vehicle_speed, last.fuel_rate
        return {"vehicle_acceleration": (v - v0) / h, "distance": last.distance + 0.5 * h * (v + v0),
                "fuel_mass": last.fuel_mass + 0.5 * h * (f + f0)}


class FmuPlant:
    """A co-simulation FMU behind the `Plant` interface.

    `signal_map` adapts a foreign FMU (a `SignalMap` or the path of a map file); without one the
    FMU's variables must carry the canonical names. The reset strategy is chosen by a self-test
    ("auto"): the cheapest of state restore, fmi2Reset and re-instantiation that reproduces a fresh
    instance's trajectory bitwise.
    """

    def __init__(
        self,
        path: str | Path,
        signal_map: SignalMap | str | Path | None = None,
        *,
        step_size: float = 0.1,
        reset_strategy: ResetStrategy = "auto",
        logging: bool = False,
        instance_name: str = "plant",
        workdir: Path | None = None,
        call_trace: CallTrace | None = None,
    ) -> None:
        self._fmu: FMU2Slave | None = None
        self._trace = call_trace  # check-fmu's child process: every FMI call recorded before it is made
        self._saved_state = None
        if isinstance(signal_map, str | Path):
            signal_map = SignalMap.load(signal_map)  # before extracting anything
        self._opened: OpenedFmu = open_fmu(path, workdir)
        try:
            self._open(path, signal_map, step_size, reset_strategy, logging, instance_name)
        except BaseException:
            self.close()  # a failed open leaves no instance and no extraction directory behind
            raise

    def _open(self, path, signal_map: SignalMap | None, step_size: float, reset_strategy: ResetStrategy,
              logging: bool, instance_name: str) -> None:
        md = self._opened.model_description
        self.signal_map = signal_map or SignalMap.identity(md)
        self._vars = self.signal_map.resolve(md, path)
        self.path = Path(path)
        self.step_size = float(step_size)
        self._logging = logging
        self._instance_name = instance_name
        self._messages: deque[str] = deque(maxlen=20)
        self._build_buffers()
        gear_var = self._vars["gear_request"]
        n_gears = int(gear_var.max) if gear_var.max is not None else 0
        self._default_mass = self._start_value("vehicle_mass")
        self._t_steps = 0
        self._instantiate()
        self._initialize(self._default_mass)
        strategy = self._choose_reset_strategy() if reset_strategy == "auto" else reset_strategy
        if strategy == "state" and not md.coSimulation.canGetAndSetFMUstate:
            raise FmuError(f"{path}: reset strategy 'state' needs canGetAndSetFMUstate")
        self._reset_strategy = strategy
        self.info = PlantInfo(
            name=md.modelName,
            n_gears=n_gears,
            step_size_s=self.step_size,
            guid=md.guid,
            sha256=self._opened.sha256,
            has_mass_parameter="vehicle_mass" in self._vars,
            reset_strategy=strategy,
            outputs=self._reader.available,
            signal_map=self.signal_map.source,
            parameters={n: v for n in PARAMETERS if (v := self._start_value(n)) is not None},
        )
        self.reset()

    # -- set-up ------------------------------------------------------------------------------------------

    def _conv(self, name: str) -> Mapping:
        return self.signal_map.entries[name]

    def _start_value(self, name: str) -> float | None:
        var = self._vars.get(name)
        if var is None or var.start is None:
            return None
        m = self._conv(name)
        return float(var.start) * m.factor + m.offset

    def _build_buffers(self) -> None:
        """One ctypes buffer per output type, holding the mapped outputs of that type in the table's order."""
        out = {t: [n for n in names if n in self._vars] for t, names in _OUTPUTS_OF_TYPE.items()}
        real_out, int_out, bool_out = out["Real"], out["Integer"], out["Boolean"]
        self._real_out_vr = _vr_array([self._vars[n].valueReference for n in real_out])
        self._real_out = (fmi2Real * max(1, len(real_out)))()
        self._n_real_out = len(real_out)
        self._int_out_vr = _vr_array([self._vars[n].valueReference for n in int_out])
        self._int_out = (fmi2Integer * max(1, len(int_out)))()
        self._n_int_out = len(int_out)
        self._bool_out_vr = _vr_array([self._vars[n].valueReference for n in bool_out])
        self._bool_out = (ctypes.c_int * max(1, len(bool_out)))()
        self._n_bool_out = len(bool_out)
        mapped = {n: (self._conv(n).factor, self._conv(n).offset) if n in real_out else (1.0, 0.0)
                  for names in out.values() for n in names}  # only Real outputs are converted
        self._reader = _OutputReader({"Real": self._real_out, "Integer": self._int_out, "Boolean": self._bool_out},
                                     mapped, self.step_size)
        real_in = ["wheel_torque_request"] + (["road_grade"] if "road_grade" in self._vars else [])
        self._real_in_vr = _vr_array([self._vars[n].valueReference for n in real_in])
        self._real_in = (fmi2Real * len(real_in))()
        self._n_real_in = len(real_in)
        self._in_conv = [(self._conv(n).factor, self._conv(n).offset) for n in real_in]
        self._identity_in = all(c == (1.0, 0.0) for c in self._in_conv)
        self._int_in_vr = _vr_array([self._vars["gear_request"].valueReference])
        self._int_in = (fmi2Integer * 1)()
        self._last_gear_request: int | None = None

    def _log(self, line: str) -> None:
        self._messages.append(line)
        if self._logging:
            print(f"{self.path.name}: {line}")

    def _error(self, what: str, exc: Exception | None = None) -> PlantError:
        detail = "; ".join(self._messages) or (str(exc) if exc else "")
        self._messages.clear()
        return PlantError(f"{self.path}: {what}" + (f": {detail}" if detail else ""))

    def _call(self, what: str, fn: Callable, *args):
        try:
            return fn(*args)
        except FMICallException as exc:
            raise self._error(f"{what} returned {_STATUS[exc.status].lower()}", exc) from None

    def _instantiate(self) -> None:
        try:
            if self._trace is not None:
                self._trace.enter("loading the binary", self.time)
            self._fmu = slave_of(self._opened, self._instance_name)
            if self._trace is not None:
                self._trace.attach(self._fmu, lambda: self.time)
            me = weakref.ref(self)  # the callbacks must not keep the plant alive
            self._cb = callbacks(lambda line: (p := me()) is not None and p._log(line))
            self._fmu.instantiate(callbacks=self._cb, loggingOn=self._logging)
        except Exception as exc:
            raise FmuError(f"{self.path}: cannot instantiate: {exc}; {'; '.join(self._messages)}") from None
        self._component = self._fmu.component
        self.trace_calls(True)

    def trace_calls(self, on: bool) -> None:
        """Bind the hot path's FMI functions: fmpy's ctypes bindings (argument types set by fmpy; the
        status is checked inline), wrapped by the call trace if there is one and `on`."""
        dll = self._fmu.dll
        hot = {n: getattr(dll, n) for n in ("fmi2SetReal", "fmi2SetInteger", "fmi2DoStep", "fmi2GetReal",
                                            "fmi2GetInteger", "fmi2GetBoolean")}
        if self._trace is not None:
            if on:
                hot = {n: self._trace.wrap(n, fn, lambda: self.time) for n, fn in hot.items()}
            else:
                self._trace.enter("a step (timing loop, calls not traced)", -1.0)  # no one time
        self._set_real, self._set_integer = hot["fmi2SetReal"], hot["fmi2SetInteger"]
        self._do_step = hot["fmi2DoStep"]
        self._get_real, self._get_integer, self._get_boolean = (hot["fmi2GetReal"], hot["fmi2GetInteger"],
                                                                 hot["fmi2GetBoolean"])

    def _set_mass(self, vehicle_mass: float | None) -> None:
        if vehicle_mass is None or "vehicle_mass" not in self._vars:
            return
        m = self._conv("vehicle_mass")
        vr = _vr_array([self._vars["vehicle_mass"].valueReference])
        val = (fmi2Real * 1)((vehicle_mass - m.offset) / m.factor)
        self._call("fmi2SetReal(vehicle_mass)", self._fmu.fmi2SetReal, self._component, vr, 1, val)

    def _initialize(self, vehicle_mass: float | None) -> None:
        f = self._fmu
        self._set_mass(vehicle_mass)
        self._call("fmi2SetupExperiment", f.setupExperiment, None, 0.0, None)
        self._call("fmi2EnterInitializationMode", f.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", f.exitInitializationMode)
        self._last_gear_request = None
        self._t_steps = 0
        self.outputs = self._read_outputs(None)

    # -- reset ------------------------------------------------------------------------------------------

    def _choose_reset_strategy(self) -> str:
        """Cheapest strategy whose trajectory matches a fresh instance's bitwise."""
        probe_mass = self._default_mass
        reference = self._probe_trajectory()
        candidates = ["reset", "reinstantiate"]
        if self._opened.model_description.coSimulation.canGetAndSetFMUstate:
            candidates.insert(0, "state")
        for strategy in candidates:
            try:
                self._reset_with(strategy, probe_mass)
                if self._probe_trajectory() == reference:
                    return strategy
            except PlantError:
                continue
        raise FmuError(f"{self.path}: no reset strategy reproduces a fresh instance (state, reset, reinstantiate)")

    def _probe_trajectory(self) -> list[tuple]:
        traj = []
        for k in range(30):
            self.step(2000.0 if k < 20 else -1000.0, 1 if k < 10 else 2, 0.0)
            traj.append(tuple(self._real_out) + (self._int_out[0],) + tuple(self._bool_out))
        return traj

    def _reset_with(self, strategy: str, vehicle_mass: float | None) -> None:
        if strategy == "state":
            if self._saved_state is None:
                self._reinit(vehicle_mass)
                self._saved_state = self._call("fmi2GetFMUstate", self._fmu.getFMUstate)
            else:
                self._call("fmi2SetFMUstate", self._fmu.setFMUstate, self._saved_state)
                self._set_mass(vehicle_mass)
                self._last_gear_request = None
                self._t_steps = 0
                self.outputs = self._read_outputs(None)
        elif strategy == "reset":
            self._call("fmi2Reset", self._fmu.reset)
            self._initialize(vehicle_mass)
        else:
            self._reinit(vehicle_mass)

    def _reinit(self, vehicle_mass: float | None) -> None:
        self._free()
        self._instantiate()
        self._initialize(vehicle_mass)

    def reset(self, *, vehicle_mass: float | None = None, road_grade: float = 0.0) -> PlantOutputs:
        mass = self._default_mass if vehicle_mass is None else vehicle_mass
        self._reset_with(self._reset_strategy, mass)
        self._vehicle_mass = mass
        return self.outputs

    # -- stepping ---------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._t_steps * self.step_size

    @property
    def vehicle_mass(self) -> float | None:
        return self._vehicle_mass

    def step(self, wheel_torque_request: float, gear_request: int, road_grade: float = 0.0) -> PlantOutputs:
        if not math.isfinite(wheel_torque_request + road_grade):  # not every FMU refuses NaN itself
            raise PlantError(f"{self.path}: non-finite input: wheel_torque_request={wheel_torque_request}, "
                             f"road_grade={road_grade} at t={self.time:.3f} s (refused before it reached the FMU)")
        c, buf = self._component, self._real_in
        if self._identity_in:
            buf[0] = wheel_torque_request
            if self._n_real_in > 1:
                buf[1] = road_grade
        else:
            (f0, o0) = self._in_conv[0]
            buf[0] = (wheel_torque_request - o0) / f0
            if self._n_real_in > 1:
                (f1, o1) = self._in_conv[1]
                buf[1] = (road_grade - o1) / f1
        status = self._set_real(c, self._real_in_vr, self._n_real_in, buf)
        if gear_request != self._last_gear_request and status <= 1:
            self._int_in[0] = gear_request
            status = self._set_integer(c, self._int_in_vr, 1, self._int_in)
            self._last_gear_request = gear_request
        if status <= 1:
            status = self._do_step(c, self._t_steps * self.step_size, self.step_size, 1)
        if status > 1:
            self._last_gear_request = None
            raise self._error(
                f"step at t={self.time:.3f} s (torque {wheel_torque_request:.6g} N.m, gear {gear_request}) "
                f"returned {_STATUS[status].lower() if status < 6 else status}"
            )
        self._t_steps += 1
        self.outputs = self._read_outputs(self.outputs)
        return self.outputs

    def _read_outputs(self, last: PlantOutputs | None) -> PlantOutputs:
        """The outputs now, given the record at the start of the step (None at a reset)."""
        c = self._component
        status = max(
            self._get_real(c, self._real_out_vr, self._n_real_out, self._real_out),
            self._get_integer(c, self._int_out_vr, self._n_int_out, self._int_out),
            self._get_boolean(c, self._bool_out_vr, self._n_bool_out, self._bool_out) if self._n_bool_out else 0,
        )
        if status > 1:
            raise self._error(f"reading outputs returned {_STATUS[status].lower() if status < 6 else status}")
        try:
            return self._reader.record(last)
        except _NonFiniteOutput as exc:
            raise PlantError(f"{self.path}: non-finite output(s) {exc} at t={self.time:.3f} s") from None

    # -- state (for users that branch simulations) ------------------------------------------------------

    def get_state(self):
        """The FMU's state and the outputs record (which carries the derived outputs on)."""
        return (self._call("fmi2GetFMUstate", self._fmu.getFMUstate), self._t_steps, self._last_gear_request,
                self.outputs)

    def set_state(self, state) -> None:
        fmu_state, self._t_steps, self._last_gear_request, self.outputs = state
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, fmu_state)

    # -- teardown ---------------------------------------------------------------------------------------

    def _free(self) -> None:
        if self._fmu is None:
            return
        if not getattr(self._fmu, "component", None):
            self._fmu.freeLibrary()
            self._fmu = None
            return
        if self._saved_state is not None:
            try:
                self._fmu.freeFMUstate(self._saved_state)
            except Exception:
                pass
            self._saved_state = None
        try:
            self._fmu.terminate()
        except Exception:
            pass
        try:
            self._fmu.freeInstance()
        except Exception:
            pass
        self._fmu = None

    def close(self) -> None:
        self._free()
        opened = getattr(self, "_opened", None)
        if opened is not None:
            shutil.rmtree(opened.unzipdir, ignore_errors=True)

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
