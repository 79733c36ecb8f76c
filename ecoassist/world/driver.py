"""The driver: the intelligent driver model (IDM) of the paper's eq. 10-12, whose demanded
acceleration a_des the assistant must meet.

    a_des = a_max (1 - (v/v0)^4 - (z*/z)^2),   z* = z0 + tau v - z_app,   z_app = v_rel v / (2 sqrt(a_max b))

with v_rel = v_lead - v (the paper's sign: negative while closing in, so -z_app adds to the gap
wanted), and z* kept at or above z0 as in Treiber's IDM. The approach term is used only below
`approach_gap_m`: a conscientious driver at 100 m, a distracted one later. Without a lead in radar
range the driver sees a free road.

The paper's distracted driver uses 50 m (`distracted_50m`). On our plant that is still enough
warning: the truck cannot build a closing speed that its brakes cannot absorb within 48 m, so that
driver never collides on ARTEMIS Urban from 350 m. The `distracted` preset therefore notices the
approach only within 25 m (tau = 2 s), which reproduces the collision of the paper's Fig. 3A
(tests/world/test_closed_loop.py holds that collision, without the filter).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

# IDM's demand grows without bound as the gap closes; a driver cannot ask for more than a full
# brake application, so the demand is clipped here (above any truck's brake limit).
MAX_DEMANDED_DECEL_MPS2 = 10.0


class DriverParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    a_max_mps2: float = Field(1.0, gt=0, le=5, description="maximum acceleration a_max")
    b_mps2: float = Field(1.5, gt=0, le=10, description="comfortable deceleration b")
    v0_mps: float = Field(25.0, gt=0, le=60, description="desired speed v0")
    z0_m: float = Field(2.0, ge=0, le=50, description="minimum gap z0")
    tau_s: float = Field(1.5, gt=0, le=5, description="time headway tau")
    approach_gap_m: float = Field(100.0, ge=0, description="z_app is used only below this gap")
    delta: float = Field(4.0, gt=0, le=10, description="free-road exponent")


PRESETS: dict[str, DriverParams] = {
    "conscientious": DriverParams(approach_gap_m=100.0, tau_s=1.5),
    "distracted": DriverParams(approach_gap_m=25.0, tau_s=2.0),
    "distracted_50m": DriverParams(approach_gap_m=50.0, tau_s=2.0),
}

DriverName = Literal["conscientious", "distracted", "distracted_50m"]


def driver_preset(name: str, **overrides) -> DriverParams:
    if name not in PRESETS:
        from ecoassist.errors import ConfigError

        raise ConfigError(f"unknown driver {name!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[name].model_copy(update=overrides) if overrides else PRESETS[name]


def idm_acceleration(p: DriverParams, v: float, v_rel: float, gap: float, lead_visible: bool) -> float:
    """Demanded acceleration a_des (m/s²) for ego speed v, v_rel = v_lead - v, and the gap."""
    free = p.a_max_mps2 * (1.0 - (v / p.v0_mps) ** p.delta)
    if not lead_visible:
        return free
    z_app = v_rel * v / (2.0 * math.sqrt(p.a_max_mps2 * p.b_mps2)) if gap < p.approach_gap_m else 0.0
    z_star = max(p.z0_m + p.tau_s * v - z_app, p.z0_m)
    gap = max(gap, 1e-3)
    return max(free - p.a_max_mps2 * (z_star / gap) ** 2, -MAX_DEMANDED_DECEL_MPS2)
