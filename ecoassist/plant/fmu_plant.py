"""`FmuPlant`: any FMI 2.0 co-simulation FMU as a `Plant`, over fmpy's low-level calls.

The hot path (`step`) does one setReal, one doStep and one get per output type, on ctypes buffers
allocated once, through the ctypes functions fmpy binds (fmpy's Python wrapper around each call is
skipped there; the status is checked inline). The integer input is only sent when it changes (the
FMU holds its inputs).
Conversions to canonical SI are applied lazily, when an output is read. Unmapped optional outputs
follow the rule declared in `signals.py`: derived from the required ones, False, or absent (None).
"""

from __future__ import annotations

import ctypes
import math
import shutil
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)

from ecoassist.errors import FmuError, PlantError
from ecoassist.plant.archive import OpenedFmu, open_fmu
from ecoassist.plant.base import PlantInfo
from ecoassist.plant.signal_map import Mapping, SignalMap
from ecoassist.plant.signals import BY_NAME
from ecoassist.plant.trace import CallTrace

ResetStrategy = Literal["auto", "state", "reset", "reinstantiate"]
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
_REAL_OUT = (
    "vehicle_speed",
    "vehicle_acceleration",
    "distance",
    "engine_speed",
    "engine_torque",
    "engine_max_torque",
    "fuel_rate",
    "fuel_mass",
    "wheel_torque",
)
_BOOL_OUT = ("shift_in_progress", "gear_refused")
SNAPSHOT = _REAL_OUT + ("gear",) + _BOOL_OUT
_DERIVED = ("vehicle_acceleration", "distance", "fuel_mass")  # signals.py: absent="derived", in this order


def _vr_array(vrs: list[int]):
    return (fmi2ValueReference * max(1, len(vrs)))(*vrs)


class FmuOutputs:
    """Live view on the last step's outputs in canonical SI units (read lazily). An absent optional
    output reads None; a derived one is kept here, advanced once per step by the plant."""

    __slots__ = ("_real", "_int", "_bool", "_where", "_dense", "_derived", "_prev", "available")

    def __init__(self, real, integer, boolean, where: dict[str, tuple[str, int, float, float]]):
        self._real, self._int, self._bool = real, integer, boolean
        self._where = where  # signal -> (buffer kind, index, factor, offset); kind "derived" indexes _derived
        # every real output mapped, in order, without conversion: the buffer is the snapshot
        self._dense = all(
            where.get(n, ("", -1, 0.0, 0.0)) == ("real", k, 1.0, 0.0) for k, n in enumerate(_REAL_OUT)
        )
        self._derived = [0.0, 0.0, 0.0]  # acceleration, distance, fuel mass (signals.py's "derived" rule)
        self._prev = (0.0, 0.0)  # speed and fuel rate at the start of the step
        self.available: tuple[str, ...] = tuple(n for n in SNAPSHOT if n in where or n == "gear"
                                                or BY_NAME[n].absent == "false")

    def _get(self, name: str) -> float | None:
        w = self._where.get(name)
        if w is None:
            return None
        if w[0] == "derived":
            return self._derived[w[1]]
        return self._real[w[1]] * w[2] + w[3]

    def _restart(self) -> None:
        """At a reset: derived outputs from zero."""
        self._derived[:] = [0.0, 0.0, 0.0]
        self._prev = (self._get("vehicle_speed"), self._get("fuel_rate"))

    def _advance(self, h: float) -> None:
        """After a step of h seconds: the speed change over the step, trapezoidal distance and fuel."""
        v0, f0 = self._prev
        v, f = self._get("vehicle_speed"), self._get("fuel_rate")
        d = self._derived
        d[0] = (v - v0) / h
        d[1] += 0.5 * h * (v + v0)
        d[2] += 0.5 * h * (f + f0)
        self._prev = (v, f)

    def snapshot(self) -> tuple:
        """All outputs at once, in SNAPSHOT order (canonical SI; None for absent signals)."""
        if self._dense:
            r = tuple(self._real)
        else:
            r = tuple(self._get(n) for n in _REAL_OUT)
        return r + (int(self._int[0]), self.shift_in_progress, self.gear_refused)

    def as_dict(self) -> dict[str, float]:
        """The outputs this plant has (absent ones left out)."""
        out: dict[str, float] = {name: self._get(name) for name in _REAL_OUT if name in self._where}
        out["gear"] = self.gear
        out["shift_in_progress"] = self.shift_in_progress
        out["gear_refused"] = self.gear_refused
        return out

    vehicle_speed = property(lambda self: self._get("vehicle_speed"))
    vehicle_acceleration = property(lambda self: self._get("vehicle_acceleration"))
    distance = property(lambda self: self._get("distance"))
    engine_speed = property(lambda self: self._get("engine_speed"))
    engine_torque = property(lambda self: self._get("engine_torque"))
    engine_max_torque = property(lambda self: self._get("engine_max_torque"))
    fuel_rate = property(lambda self: self._get("fuel_rate"))
    fuel_mass = property(lambda self: self._get("fuel_mass"))
    wheel_torque = property(lambda self: self._get("wheel_torque"))

    @property
    def gear(self) -> int:
        return int(self._int[0])

    @property
    def shift_in_progress(self) -> bool:
        w = self._where.get("shift_in_progress")
        return bool(self._bool[w[1]]) if w else False

    @property
    def gear_refused(self) -> bool:
        w = self._where.get("gear_refused")
        return bool(self._bool[w[1]]) if w else False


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
            outputs=self.outputs.available,
            signal_map=self.signal_map.source,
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
        where: dict[str, tuple[str, int, float, float]] = {}
        real_out = [n for n in _REAL_OUT if n in self._vars]
        for k, n in enumerate(real_out):
            m = self._conv(n)
            where[n] = ("real", k, m.factor, m.offset)
        bool_out = [n for n in _BOOL_OUT if n in self._vars]
        for k, n in enumerate(bool_out):
            where[n] = ("bool", k, 1.0, 0.0)
        self._derives = [n for n in _DERIVED if n not in self._vars]
        for n in self._derives:
            where[n] = ("derived", _DERIVED.index(n), 1.0, 0.0)
        self._real_out_vr = _vr_array([self._vars[n].valueReference for n in real_out])
        self._real_out = (fmi2Real * max(1, len(real_out)))()
        self._n_real_out = len(real_out)
        self._int_out_vr = _vr_array([self._vars["gear"].valueReference])
        self._int_out = (fmi2Integer * 1)()
        self._bool_out_vr = _vr_array([self._vars[n].valueReference for n in bool_out])
        self._bool_out = (ctypes.c_int * max(1, len(bool_out)))()
        self._n_bool_out = len(bool_out)
        self._real_out_names = real_out
        real_in = ["wheel_torque_request"] + (["road_grade"] if "road_grade" in self._vars else [])
        self._real_in_vr = _vr_array([self._vars[n].valueReference for n in real_in])
        self._real_in = (fmi2Real * len(real_in))()
        self._n_real_in = len(real_in)
        self._in_conv = [(self._conv(n).factor, self._conv(n).offset) for n in real_in]
        self._identity_in = all(c == (1.0, 0.0) for c in self._in_conv)
        self._int_in_vr = _vr_array([self._vars["gear_request"].valueReference])
        self._int_in = (fmi2Integer * 1)()
        self._last_gear_request: int | None = None
        self.outputs = FmuOutputs(self._real_out, self._int_out, self._bool_out, where)

    def _logger(self, component, instance_name, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self._messages.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}")
        if self._logging:
            print(f"{self.path.name}: {self._messages[-1]}")

    def _callbacks(self) -> fmi2CallbackFunctions:
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(cb))
        return cb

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
        md = self._opened.model_description
        try:
            if self._trace is not None:
                self._trace.enter("loading the binary", self.time)
            self._fmu = FMU2Slave(
                guid=md.guid,
                unzipDirectory=str(self._opened.unzipdir),
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=self._instance_name,
            )
            if self._trace is not None:
                self._trace.attach(self._fmu, lambda: self.time)
            self._cb = self._callbacks()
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
        self._read_outputs()
        self.outputs._restart()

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
                self._read_outputs()
                self.outputs._restart()
        elif strategy == "reset":
            self._call("fmi2Reset", self._fmu.reset)
            self._initialize(vehicle_mass)
        else:
            self._reinit(vehicle_mass)

    def _reinit(self, vehicle_mass: float | None) -> None:
        self._free()
        self._instantiate()
        self._initialize(vehicle_mass)

    def reset(self, *, vehicle_mass: float | None = None, road_grade: float = 0.0) -> FmuOutputs:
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

    def step(self, wheel_torque_request: float, gear_request: int, road_grade: float = 0.0) -> FmuOutputs:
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
        self._read_outputs()
        if self._derives:
            self.outputs._advance(self.step_size)
        return self.outputs

    def _read_outputs(self) -> None:
        c = self._component
        status = max(
            self._get_real(c, self._real_out_vr, self._n_real_out, self._real_out),
            self._get_integer(c, self._int_out_vr, 1, self._int_out),
            self._get_boolean(c, self._bool_out_vr, self._n_bool_out, self._bool_out) if self._n_bool_out else 0,
        )
        if status > 1:
            raise self._error(f"reading outputs returned {_STATUS[status].lower() if status < 6 else status}")
        s = sum(self._real_out)
        if not math.isfinite(s):
            bad = [f"{n}={v}" for n, v in zip(self._real_out_names, self._real_out, strict=False)
                   if not math.isfinite(v)]
            raise PlantError(f"{self.path}: non-finite output(s) {', '.join(bad)} at t={self.time:.3f} s")

    # -- state (for users that branch simulations) ------------------------------------------------------

    def get_state(self):
        o = self.outputs
        return (self._call("fmi2GetFMUstate", self._fmu.getFMUstate), self._t_steps, self._last_gear_request,
                list(o._derived), o._prev)

    def set_state(self, state) -> None:
        fmu_state, self._t_steps, self._last_gear_request, derived, prev = state
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, fmu_state)
        self._read_outputs()
        self.outputs._derived[:], self.outputs._prev = derived, prev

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
