"""The FMI call in progress, recorded where it survives the process: check-fmu runs an FMU in a child
process, and when the FMU's binary crashes (segfault, abort) the parent reads from shared memory
which call, at which simulation time and in which check."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

# what can be in progress; "loading the binary" covers the shared library's own initialisers
CALLS: tuple[str, ...] = (
    "loading the binary", "fmi2Instantiate", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Reset", "fmi2DoStep", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2Terminate", "fmi2FreeInstance", "a step (timing loop, calls not traced)",
)
_NONE = -1.0


class CallTrace:
    """Writes (check, call, time) into `shared` (3 doubles in shared memory) before each FMI call."""

    def __init__(self, shared: Any, checks: Sequence[str]) -> None:
        self.shared, self.checks = shared, tuple(checks)
        shared[0] = shared[1] = _NONE
        shared[2] = 0.0

    def check(self, name: str) -> None:
        self.shared[0] = float(self.checks.index(name))

    def enter(self, call: str, time_s: float) -> None:
        self.shared[1], self.shared[2] = float(CALLS.index(call)), time_s

    def wrap(self, call: str, fn: Callable, clock: Callable[[], float]) -> Callable:
        k, shared = float(CALLS.index(call)), self.shared

        def traced(*args):
            shared[1], shared[2] = k, clock()
            return fn(*args)

        return traced

    def attach(self, fmu: Any, clock: Callable[[], float]) -> None:
        """Trace fmpy's bound FMI functions of one instance (the calls outside the hot path)."""
        for call in CALLS:
            fn = getattr(fmu, call, None)
            if callable(fn):
                setattr(fmu, call, self.wrap(call, fn, clock))


def describe(shared: Sequence[float], checks: Sequence[str]) -> tuple[str, str, float | None]:
    """(check, call, time) as last recorded; '' (None for the time) where nothing was."""
    check = checks[int(shared[0])] if shared[0] >= 0 else ""
    call = CALLS[int(shared[1])] if shared[1] >= 0 else ""
    return check, call, (shared[2] if call and shared[2] >= 0 else None)
