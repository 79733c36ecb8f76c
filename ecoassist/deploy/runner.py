"""`AssistantFmu`: one instance of an exported assistant FMU over fmpy, stepped with one set and one
get per variable type on ctypes buffers allocated once (fmpy's ctypes bindings, the status checked
inline), so that what is timed is the FMU, not the wrapper."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

from ecoassist.deploy.interface import variables
from ecoassist.errors import FmuError
from ecoassist.plant.archive import open_fmu
from ecoassist.plant.slave import callbacks, slave_of


def _names(var_type: str, causality: str) -> tuple[str, ...]:
    """The interface's variables of one type and causality, in the table's order (names do not depend on
    the table's arguments)."""
    return tuple(v.name for v in variables(1, 0.0, 0.0, 1) if v.type == var_type and v.causality == causality)


REAL_IN, INT_IN, BOOL_IN = _names("Real", "input"), _names("Integer", "input"), _names("Boolean", "input")
REAL_OUT, INT_OUT, BOOL_OUT = _names("Real", "output"), _names("Integer", "output"), _names("Boolean", "output")


@dataclass(frozen=True)
class AssistantInputs:
    radar_gap: float
    lead_speed: float
    lead_accel: float
    ego_speed: float
    ego_accel: float
    a_des: float
    mass: float
    grade: float
    gear: int
    lead_visible: bool
    shifting: bool


@dataclass(frozen=True)
class AssistantOutputs:
    wheel_torque_request: float
    wheel_torque_proposed: float
    h: float
    gear_request: int
    intervened: bool
    infeasible: bool


def _buffer(ctype, n: int):
    return (ctype * max(n, 1))()


class AssistantFmu:
    """reset() then step(inputs) per communication step; close() at the end (or use `with`)."""

    def __init__(self, path: str | Path, instance_name: str = "assistant", agent_period: int | None = None) -> None:
        self.path = Path(path)
        self._opened = open_fmu(self.path)
        self._messages: list[str] = []
        try:
            md = self._opened.model_description
            self.guid, self.sha256 = md.guid, self._opened.sha256
            by_name = {v.name: v for v in md.modelVariables}
            missing = [n for n in (*REAL_IN, *INT_IN, *BOOL_IN, *REAL_OUT, *INT_OUT, *BOOL_OUT, "agent_period")
                       if n not in by_name]
            if missing:
                raise FmuError(f"{self.path}: not an EcoAssist assistant FMU (no {', '.join(missing)})")
            self.step_s = float(md.defaultExperiment.stepSize)
            gear = by_name["gear"]
            self.n_gears = int(gear.max) if gear.max is not None else 0
            self.agent_period = int(by_name["agent_period"].start) if agent_period is None else int(agent_period)
            self._fmu = slave_of(self._opened, instance_name)
            self._cb = callbacks(self._messages.append)
            self._fmu.instantiate(callbacks=self._cb)
        except BaseException:
            self._opened.close()
            raise
        c = self._fmu.component

        def vrs(names):
            return (fmi2ValueReference * len(names))(*(by_name[n].valueReference for n in names))

        self._vr = {k: vrs(n) for k, n in (("ri", REAL_IN), ("ii", INT_IN), ("bi", BOOL_IN), ("ro", REAL_OUT),
                                           ("io", INT_OUT), ("bo", BOOL_OUT))}
        self._period_vr = vrs(("agent_period",))
        ctypes_of = {"ri": fmi2Real, "ii": fmi2Integer, "bi": fmi2Boolean, "ro": fmi2Real, "io": fmi2Integer,
                     "bo": fmi2Boolean}
        buffers = {k: _buffer(ctypes_of[k], len(v)) for k, v in self._vr.items()}
        self._ri, self._ii, self._bi = buffers["ri"], buffers["ii"], buffers["bi"]
        self._ro, self._io, self._bo = buffers["ro"], buffers["io"], buffers["bo"]
        dll = self._fmu.dll

        def raw(name: str):
            # a function object of our own (dll[name] is not cached): no argtypes, so ctypes converts
            # nothing per call; the step passes the prebuilt buffers and ctypes scalars below
            fn = dll[name]
            fn.restype, fn.argtypes = ctypes.c_int, None
            return fn

        self._set_real, self._set_int, self._set_bool = raw("fmi2SetReal"), raw("fmi2SetInteger"), raw("fmi2SetBoolean")
        self._get_real, self._get_int, self._get_bool = raw("fmi2GetReal"), raw("fmi2GetInteger"), raw("fmi2GetBoolean")
        self._do_step = raw("fmi2DoStep")
        self._cptr = ctypes.c_void_p(c)
        self._n = {k: ctypes.c_size_t(len(v)) for k, v in self._vr.items()}
        self._one = ctypes.c_size_t(1)
        self._step = ctypes.c_double(self.step_s)
        self._t = 0.0
        self._k = 0
        self._initialized = False

    def _fail(self, what: str) -> FmuError:
        detail = "; ".join(self._messages)
        self._messages.clear()
        return FmuError(f"{self.path}: {what}" + (f": {detail}" if detail else ""))

    def reset(self) -> None:
        """Back to the start (fmi2Reset after the first run), agent_period set, initialized at t = 0."""
        f = self._fmu
        if self._initialized:
            f.reset()
        period = (fmi2Integer * 1)(self.agent_period)
        if self._set_int(self._cptr, self._period_vr, self._one, period) != 0:
            raise self._fail(f"agent_period = {self.agent_period} refused")
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        self._initialized = True
        self._t, self._k = 0.0, 0

    def step_raw(self, real_in: tuple[float, ...], gear: int, lead_visible: bool, shifting: bool) -> None:
        """Set the inputs (REAL_IN's order), one doStep; the outputs stay in the buffers (outputs())."""
        self._ri[:] = real_in
        self._ii[0] = gear
        self._bi[0], self._bi[1] = lead_visible, shifting
        c, vr, n = self._cptr, self._vr, self._n
        t = self._k * self.step_s
        if (self._set_real(c, vr["ri"], n["ri"], self._ri) | self._set_int(c, vr["ii"], n["ii"], self._ii)
                | self._set_bool(c, vr["bi"], n["bi"], self._bi)):
            raise self._fail(f"setting the inputs at t = {t:.3f} s failed")
        if self._do_step(c, ctypes.c_double(t), self._step, 1) != 0:
            raise self._fail(f"fmi2DoStep at t = {t:.3f} s failed")
        self._k += 1
        if (self._get_real(c, vr["ro"], n["ro"], self._ro) | self._get_int(c, vr["io"], n["io"], self._io)
                | self._get_bool(c, vr["bo"], n["bo"], self._bo)):
            raise self._fail(f"reading the outputs at t = {t:.3f} s failed")

    def outputs(self) -> AssistantOutputs:
        r = self._ro
        return AssistantOutputs(r[0], r[1], r[2], self._io[0], bool(self._bo[0]), bool(self._bo[1]))

    def step(self, x: AssistantInputs) -> AssistantOutputs:
        self.step_raw((x.radar_gap, x.lead_speed, x.lead_accel, x.ego_speed, x.ego_accel, x.a_des, x.mass, x.grade),
                      x.gear, x.lead_visible, x.shifting)
        return self.outputs()

    def close(self) -> None:
        try:
            if self._initialized:
                self._fmu.terminate()
            self._fmu.freeInstance()
        except Exception:  # noqa: BLE001 - closing must not mask the error that led here
            pass
        finally:
            self._opened.close()

    def __enter__(self) -> AssistantFmu:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
