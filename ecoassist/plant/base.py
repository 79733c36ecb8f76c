"""The narrow seam at the FMI boundary: everything above the plant sees `Plant` and canonical
signals in SI units (signals.py)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from ecoassist.plant.signals import OUTPUTS, PlantOutputs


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
    # the start values of its mapped parameters (vehicle_mass, air_density, ...), canonical SI
    parameters: Mapping[str, float] = field(default_factory=dict)

    def missing(self, needed: tuple[str, ...]) -> list[str]:
        """Those of `needed` this plant does not provide."""
        return [n for n in needed if n not in self.outputs]


@runtime_checkable
class Plant(Protocol):
    info: PlantInfo

    @property
    def time(self) -> float: ...

    @property
    def outputs(self) -> PlantOutputs:
        """The outputs after the last step or reset."""
        ...

    def reset(self, *, vehicle_mass: float | None = None, road_grade: float = 0.0) -> PlantOutputs:
        """Back to t = 0, standstill, gear 1, with the given mass (the plant's default if None)."""
        ...

    def step(self, wheel_torque_request: float, gear_request: int, road_grade: float = 0.0) -> PlantOutputs:
        """Hold the inputs for one step of `info.step_size_s` and return the outputs at its end."""
        ...

    def close(self) -> None: ...
