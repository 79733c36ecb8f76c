"""The ECBF design as one value: everything that fixes the filter apart from the vehicle — the gap
row's gains and z0, the robust margin, which further rows are on with their parameters, and how the
lead's acceleration enters. A run resolves it once from its config (pipelines/config.py,
`EcbfSection.design`) and hands the same value to the filter, the C package and the feasibility map,
so that all of them describe the filter that runs. The defaults here are the only ones. Plain values:
this module loads without CasADi (the config and the report read it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from ecoassist.errors import EcoAssistError

DEFAULT_GAINS: tuple[float, float] = (0.8, 2.0)  # the paper's K_α
DEFAULT_Z0_M = 2.0  # the paper's minimum gap z0
LeadAccel = Literal["radar", "worst_case"]
LEAD_ACCEL_MODES: tuple[LeadAccel, ...] = ("radar", "worst_case")


class SafetyError(EcoAssistError):
    """A design, model, barrier or gain vector from which no ECBF with a guarantee can be built."""


@dataclass(frozen=True)
class BrakingRow:
    """The closing-speed braking-distance row (Ames et al. 2014, derivation.braking_barrier): safe
    against a lead that holds its speed, not one that brakes."""

    decel_mps2: float = 3.5
    gain: float = 1.0

    def __post_init__(self) -> None:
        if not (self.decel_mps2 > 0 and self.gain > 0):
            raise SafetyError("the braking-distance row needs a positive deceleration and gain")


@dataclass(frozen=True)
class StoppingRow:
    """The stopping row (derivation.stopping_barrier): from every admitted state the truck can stop
    behind a lead that brakes up to lead_decel_mps2, braking itself after delay_s (a sampled filter
    holds its torque for one plant step)."""

    lead_decel_mps2: float = 8.0
    delay_s: float = 0.0
    gain: float = 1.0

    def __post_init__(self) -> None:
        if not (self.lead_decel_mps2 > 0 and self.gain > 0 and self.delay_s >= 0):
            raise SafetyError("the stopping row needs a positive lead deceleration and gain and a delay >= 0")


@dataclass(frozen=True)
class EcbfDesign:
    """The filter's design: the paper's gap row h = z − z0 with gains K_α (place them from poles with
    derivation.gains_from_poles), a margin [m/s²] added to every row's right-hand side (robustness to
    model mismatch), the optional braking-distance and stopping rows, and the lead's acceleration a_l
    from the radar estimate or as the worst case (braking at worst_case_lead_decel_mps2 while it moves).

    The default is the paper's filter: the gap row alone, K_α = [0.8, 2], z0 = 2 m, no margin.
    """

    gains: tuple[float, ...] = DEFAULT_GAINS
    z0_m: float = DEFAULT_Z0_M
    margin_mps2: float = 0.0
    braking: BrakingRow | None = None
    stopping: StoppingRow | None = None
    lead_accel: LeadAccel = "radar"
    worst_case_lead_decel_mps2: float = 5.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", tuple(float(k) for k in self.gains))  # equal designs compare equal
        if self.z0_m < 0:
            raise SafetyError(f"z0 = {self.z0_m} m: the minimum gap cannot be negative")
        if self.lead_accel not in LEAD_ACCEL_MODES:
            raise SafetyError(f"lead_accel must be 'radar' or 'worst_case', got {self.lead_accel!r}")
        if not self.worst_case_lead_decel_mps2 > 0:
            raise SafetyError(f"worst_case_lead_decel must be positive, got {self.worst_case_lead_decel_mps2}")

    def gap_row_only(self) -> EcbfDesign:
        """The same design without the braking and stopping rows: the paper's single row (eq. 13-16)."""
        return replace(self, braking=None, stopping=None)


PAPER_ECBF = EcbfDesign()
