"""One FMI 2.0 co-simulation instance of an opened FMU over fmpy: the slave object and the callbacks
(fmpy's calloc/free, a logger that hands every message on as "[Status] text"), used by FmuPlant and
by the assistant's runner alike."""

from __future__ import annotations

import ctypes
from collections.abc import Callable

from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from ecoassist.plant.archive import OpenedFmu

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


def status_name(status: int) -> str:
    return STATUS[status] if 0 <= status < len(STATUS) else str(status)


def slave_of(opened: OpenedFmu, instance_name: str) -> FMU2Slave:
    """The FMU's binary loaded (not yet instantiated)."""
    md = opened.model_description
    return FMU2Slave(guid=md.guid, unzipDirectory=str(opened.unzipdir),
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)


def callbacks(on_message: Callable[[str], None]) -> fmi2CallbackFunctions:
    """The callbacks to instantiate with; keep the object alive as long as the instance."""
    from fmpy import calloc, free
    from fmpy.logging import addLoggerProxy

    def logger(component, instance_name, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        on_message(f"[{status_name(status)}] {text}")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb
