"""A small co-simulation master for a flat SSP 1.0 package: fixed communication step, Gauss-Seidel in the
SSD's element order, and each component's direct feedthrough taken from its modelDescription.

Why not fmpy's `simulate_ssp` (fmpy 0.3.32): it is a Jacobi master (every component steps on the values
of the last exchange), so each link in the chain plant -> scenario -> assistant -> plant would add a
communication step of delay that our world loop does not have; it starts every connector at 0.0 (our
plant refuses gear 0); and it does not apply the SSD's own ParameterBindings (only a parameter set
passed to it). tests/ssp/test_master.py holds the first of these.

One sweep at the communication point t, component by component in the SSD's order:
  - its inputs are set from the values the connections carry now;
  - a component whose outputs follow its inputs directly (ModelStructure dependencies, absent meaning
    all) is read at t, then stepped: the scenario gives the radar picture and the driver's demand of
    the truck's state at t;
  - any other is stepped, then read: the assistant's outputs after doStep(t, h) are its command for
    [t, t + h], the plant's are its state at t + h, so a component later in the order gets them within
    the same sweep and one earlier in the order at the next.
With the order scenario, assistant, plant this is the world's step (ecoassist/world/car_following.py):
controller on the state at t, plant step, then lead and driver at t + h.
"""

from __future__ import annotations

import math
import shutil
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from fmpy import extract

from ecoassist.plant.archive import open_fmu
from ecoassist.plant.slave import slave_of
from ecoassist.ssp.ssd import Connector, SspError, SystemStructure, read_ssp

Value = float | int | bool


class Slot(Protocol):
    """One component as the master sees it: an FMU, or a Python stand-in with the same connectors."""

    feedthrough: bool

    def initialize(self, parameters: Mapping[str, Value], start_s: float) -> None: ...

    def set(self, values: Mapping[str, Value]) -> None: ...

    def get(self) -> dict[str, Value]: ...

    def do_step(self, t: float, h: float) -> None: ...

    def close(self) -> None: ...


class FmuSlot:
    """An FMI 2.0 co-simulation FMU over fmpy, its outputs read by type in one call each."""

    def __init__(self, name: str, fmu_path: Path, connectors: tuple[Connector, ...]) -> None:
        self.name = name
        self._opened = open_fmu(fmu_path)
        md = self._opened.model_description
        # the FMU's proposed communication step, if any
        proposed = md.defaultExperiment.stepSize if md.defaultExperiment is not None else None
        self.step_s = float(proposed) if proposed else None
        if md.coSimulation is None:
            self._opened.close()
            raise SspError(f"{fmu_path}: {name} is not a co-simulation FMU")
        self._vars = {v.name: v for v in md.modelVariables}
        missing = [c.name for c in connectors if c.name not in self._vars]
        if missing:
            self._opened.close()
            raise SspError(f"{fmu_path}: {name} has no variables {', '.join(missing)} that the SSD names")
        outputs = md.outputs
        self.feedthrough = any(u.dependencies is None or len(u.dependencies) > 0 for u in outputs)
        self._out = {t: [u.variable.name for u in outputs if u.variable.type == t]
                     for t in ("Real", "Integer", "Boolean")}
        self._out_vr = {t: [self._vars[n].valueReference for n in names] for t, names in self._out.items()}
        self._fmu = slave_of(self._opened, name)
        self._fmu.instantiate()

    def _set_one(self, name: str, value: Value) -> None:
        v = self._vars.get(name)
        if v is None:
            raise SspError(f"{self.name}: no variable {name!r}")
        if v.type == "Real":
            self._fmu.setReal([v.valueReference], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self._fmu.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self._fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            raise SspError(f"{self.name}.{name}: type {v.type} is not supported")

    def initialize(self, parameters: Mapping[str, Value], start_s: float) -> None:
        self._fmu.setupExperiment(startTime=start_s)
        for name, value in parameters.items():  # before initialization mode, as SSP 1.0 says for FMI 2.0
            self._set_one(name, value)
        self._fmu.enterInitializationMode()
        self._fmu.exitInitializationMode()

    def set(self, values: Mapping[str, Value]) -> None:
        for name, value in values.items():
            self._set_one(name, value)

    def get(self) -> dict[str, Value]:
        out: dict[str, Value] = {}
        f = self._fmu
        for t, read in (("Real", f.getReal), ("Integer", f.getInteger), ("Boolean", f.getBoolean)):
            if self._out[t]:
                vals = read(self._out_vr[t])
                out.update(zip(self._out[t], (bool(x) for x in vals) if t == "Boolean" else vals, strict=True))
        return out

    def do_step(self, t: float, h: float) -> None:
        self._fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        try:
            self._fmu.terminate()
        finally:
            self._fmu.freeInstance()
            self._opened.close()


@dataclass
class MasterResult:
    """What each sweep read, by "Component.output": column k holds a feedthrough output at t_k and a
    stepped one after its step from t_k (the plant at t_k + h, the assistant's command for that step).
    `initial` holds every output after initialization."""

    time_s: np.ndarray
    columns: dict[str, np.ndarray]
    initial: dict[str, Value]
    stopped_by: str | None = None  # the stop condition that ended the run early, if any
    order: tuple[str, ...] = field(default=())

    @property
    def n_stepped(self) -> int:
        """Sweeps in which the plant stepped: a stop condition's sweep ends before it steps."""
        return len(self.time_s) - (1 if self.stopped_by else 0)


Route = tuple[str, str, str, tuple[float, float, float, float] | None]


def _conversion(system: SystemStructure, ca: Connector, cb: Connector, where: str):
    """(factor_a, offset_a, factor_b, offset_b) for a Real connection between two units of one dimension
    (SSP 1.0: the importing tool converts), None where no conversion is needed."""
    if ca.unit == cb.unit or ca.type != "Real":
        return None
    ua, ub = system.units.get(ca.unit or ""), system.units.get(cb.unit or "")
    if ua is None or ub is None or ua.exponents != ub.exponents:
        raise SspError(f"{system.name}: connection {where} joins units {ca.unit} and {cb.unit}, which "
                       f"{'are not both in the SSD Units' if ua is None or ub is None else 'differ in dimension'}")
    return ua.factor, ua.offset, ub.factor, ub.offset


def _convert(value: Value, conv) -> Value:
    if conv is None:
        return value
    fa, oa, fb, ob = conv
    return ((fa * value + oa) - ob) / fb  # through SI, as the FMUs' own conversions (signal maps) do


def _routes(system: SystemStructure) -> dict[str, list[Route]]:
    """Per component: (its input, the start component, its output, the unit conversion) of each
    connection into it."""
    by_name = {c.name: c for c in system.components}
    routes: dict[str, list[Route]] = {c.name: [] for c in system.components}
    for k in system.connections:
        a, b = by_name.get(k.start_element), by_name.get(k.end_element)
        if a is None or b is None:
            raise SspError(f"{system.name}: connection {k} names a component that is not in the system")
        ca = {c.name: c for c in a.connectors}.get(k.start_connector)
        cb = {c.name: c for c in b.connectors}.get(k.end_connector)
        if ca is None or cb is None or ca.kind != "output" or cb.kind != "input":
            raise SspError(f"{system.name}: connection {k.start_element}.{k.start_connector} -> {k.end_element}."
                           f"{k.end_connector} is not from an output connector to an input connector")
        where = f"{k.start_element}.{k.start_connector} -> {k.end_element}.{k.end_connector}"
        routes[b.name].append((k.end_connector, a.name, k.start_connector, _conversion(system, ca, cb, where)))
    return routes


def _check_order(system: SystemStructure, slots: dict[str, Slot], routes) -> None:
    """A feedthrough component must not read a feedthrough output of one after it: that value would not
    be the one at t yet (the chain would need another pass, which this master does not make)."""
    order = [c.name for c in system.components]
    for i, name in enumerate(order):
        if not slots[name].feedthrough:
            continue
        for _, src, out, _ in routes[name]:
            if slots[src].feedthrough and order.index(src) >= i:
                raise SspError(f"{system.name}: {name} reads {src}.{out} directly, but {src} comes at or after it "
                               "in the element order; put it before")


def run_system(system: SystemStructure, slots: dict[str, Slot], step_s: float, stop_s: float | None = None,
               stop_on: str | None = None) -> MasterResult:
    """Run already-instantiated slots as `system` connects them; `stop_on` ("Component.output") names a
    Boolean output that ends the run at the first sweep it reads true, before anything steps after it."""
    order = tuple(c.name for c in system.components)
    if set(slots) != set(order):
        raise SspError(f"{system.name}: slots {sorted(slots)} are not the components {sorted(order)}")
    routes = _routes(system)
    _check_order(system, slots, routes)
    stop = system.stop_s if stop_s is None else stop_s
    if stop is None:
        raise SspError(f"{system.name}: no stop time (DefaultExperiment stopTime, or stop_s)")
    per_component: dict[str, dict[str, Value]] = {n: {} for n in order}
    for p, v in system.parameters.items():
        comp, _, var = p.partition(".")
        if comp not in per_component or not var:
            raise SspError(f"{system.name}: parameter {p!r} names no component of the system")
        per_component[comp][var] = v
    for name in order:
        slots[name].initialize(per_component[name], system.start_s)
    values = {(name, k): v for name in order for k, v in slots[name].get().items()}
    initial = {f"{c}.{k}": v for (c, k), v in values.items()}
    n = int(math.floor((stop - system.start_s) / step_s + 1e-9))
    rows: list[dict[str, Value]] = []
    stopped_by = None
    for k in range(n):
        t = system.start_s + k * step_s
        row: dict[str, Value] = {}
        for name in order:
            slot = slots[name]
            slot.set({inp: _convert(values[(src, out)], conv) for inp, src, out, conv in routes[name]})
            if slot.feedthrough:
                got = slot.get()
                values.update(((name, o), v) for o, v in got.items())
                row.update((f"{name}.{o}", v) for o, v in got.items())
                if stop_on is not None and stop_on in row and row[stop_on]:
                    stopped_by = stop_on
                    break
                slot.do_step(t, step_s)
            else:
                slot.do_step(t, step_s)
                got = slot.get()
                values.update(((name, o), v) for o, v in got.items())
                row.update((f"{name}.{o}", v) for o, v in got.items())
        rows.append(row)
        if stopped_by:
            break
    names = list(initial)
    columns = {c: np.asarray([r.get(c, np.nan) for r in rows]) for c in names}
    time_s = system.start_s + step_s * np.arange(len(rows))
    return MasterResult(time_s, columns, initial, stopped_by, order)


def run_ssp(path: Path, step_s: float | None = None, stop_s: float | None = None, stop_on: str | None = None,
            replace: Mapping[str, Slot] | None = None) -> MasterResult:
    """Run an SSP package. `replace` puts Python stand-ins in the slots of the components it names (e.g. a
    controller in the assistant's place); `step_s` defaults to the largest of the FMUs' default steps."""
    system, zf = read_ssp(path)
    replace = dict(replace or {})
    slots: dict[str, Slot] = {}
    tmp = Path(extract(str(path)))  # the package's files; each FMU is extracted again by open_fmu
    try:
        steps = []
        for comp in system.components:
            if comp.name in replace:
                slots[comp.name] = replace.pop(comp.name)
                continue
            fmu = tmp / comp.source
            if not fmu.is_file() or not zipfile.is_zipfile(fmu):
                raise SspError(f"{path}: component {comp.name}'s source {comp.source} is not an FMU in the package")
            slot = slots[comp.name] = FmuSlot(comp.name, fmu, comp.connectors)
            if slot.step_s:
                steps.append(slot.step_s)
        if replace:
            raise SspError(f"{path}: no components {', '.join(replace)} to replace")
        h = step_s if step_s is not None else max(steps, default=None)
        if h is None:
            raise SspError(f"{path}: no communication step given and no FMU proposes one")
        return run_system(system, slots, h, stop_s, stop_on)
    finally:
        for s in slots.values():
            s.close()
        zf.close()
        shutil.rmtree(tmp, ignore_errors=True)
