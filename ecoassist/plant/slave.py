"""One FMI 2.0 co-simulation instance of an opened FMU over fmpy: the slave object and the callbacks
(fmpy's calloc/free, a logger that hands every message on as "[Status] text"), used by FmuPlant and
by the assistant's runner alike.

fmpy's logger proxy (which formats the variadic message in C) keeps ONE Python logger for the whole
process, the one registered last: a logger per instance would get every instance's messages, and a
freed one would be called (a crash). So one module-level logger is registered, and it dispatches
on the componentEnvironment each instance's callbacks carry; a message of an instance whose
callbacks are gone, or of one instantiated with fmpy's defaults, is printed as fmpy would."""

from __future__ import annotations

import ctypes
import itertools
import weakref
from collections.abc import Callable

from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from ecoassist.plant.archive import OpenedFmu

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

_SINKS: dict[int, Callable[[str], None]] = {}
_KEYS = itertools.count(1)


def status_name(status: int) -> str:
    return STATUS[status] if 0 <= status < len(STATUS) else str(status)


def _dispatch(environment, instance_name, status, category, message) -> None:
    sink = _SINKS.get(environment or 0)
    if sink is None:
        printLogMessage(environment, instance_name, status, category, message)
        return
    text = message.decode("utf-8", "replace") if message else ""
    sink(f"[{status_name(status)}] {text}")


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)  # lives as long as the process, as the proxy needs


def slave_of(opened: OpenedFmu, instance_name: str) -> FMU2Slave:
    """The FMU's binary loaded (not yet instantiated)."""
    md = opened.model_description
    return FMU2Slave(guid=md.guid, unzipDirectory=str(opened.unzipdir),
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)


def callbacks(on_message: Callable[[str], None]) -> fmi2CallbackFunctions:
    """The callbacks to instantiate with; `on_message` gets the instance's messages while the returned
    object lives (keep it as long as the instance). `on_message` must not hold the object's owner
    (a weak reference does), or neither is ever freed."""
    from fmpy import calloc, free
    from fmpy.logging import addLoggerProxy

    key = next(_KEYS)
    _SINKS[key] = on_message
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = ctypes.c_void_p(key)
    addLoggerProxy(ctypes.byref(cb))
    weakref.finalize(cb, _SINKS.pop, key, None)
    return cb
