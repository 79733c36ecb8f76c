"""The narrow seam at the FMI boundary: everything above the plant sees `Plant` and canonical
signals in SI units (DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from ecoassist.plant.signals import OUTPUTS


@dataclass(frozen=True)
class PlantInfo:
    """What a plant tells its users about itself."""

    name: str
    n_gears: int
    step_size_s: float
    guid: str = ""
    sha256: str = ""
    has_mass_parameter: bool = True
    reset_strategy: str = ""
    outputs: tuple[str, ...] = OUTPUTS  # the outputs it has (mapped or derived); the others read None
    signal_map: str = ""  # where its signals come from (a map file), for messages

    def missing(self, needed: tuple[str, ...]) -> list[str]:
        """Those of `needed` this plant does not provide."""
        return [n for n in needed if n not in self.outputs]


class PlantOutputs(Protocol):
    """Canonical outputs after the last step (SI units). An optional output a plant lacks follows
    its rule in signals.py: derived, False, or None (absent; `PlantInfo.outputs` lists what exists)."""

    @property
    def vehicle_speed(self) -> float: ...
    @property
    def vehicle_acceleration(self) -> float: ...
    @property
    def distance(self) -> float: ...
    @property
    def engine_speed(self) -> float | None: ...
    @property
    def engine_torque(self) -> float | None: ...
    @property
    def engine_max_torque(self) -> float | None: ...
    @property
    def fuel_rate(self) -> float: ...
    @property
    def fuel_mass(self) -> float: ...
    @property
    def wheel_torque(self) -> float | None: ...
    @property
    def gear(self) -> int: ...
    @property
    def shift_in_progress(self) -> bool: ...
    @property
    def gear_refused(self) -> bool: ...

    def snapshot(self) -> tuple:
        """(speed, acceleration, distance, engine speed, engine torque, engine max torque, fuel rate,
        fuel mass, wheel torque, gear, shift_in_progress, gear_refused) in one call (the hot path)."""
        ...


@runtime_checkable
class Plant(Protocol):
    info: PlantInfo

    @property
    def time(self) -> float: ...

    @property
    def outputs(self) -> PlantOutputs: ...

    def reset(self, *, vehicle_mass: float | None = None, road_grade: float = 0.0) -> PlantOutputs:
        """Back to t = 0, standstill, gear 1, with the given mass (the plant's default if None)."""
        ...

    def step(self, wheel_torque_request: float, gear_request: int, road_grade: float = 0.0) -> PlantOutputs:
        """Hold the inputs for one step of `info.step_size_s` and return the outputs at its end."""
        ...

    def close(self) -> None: ...
