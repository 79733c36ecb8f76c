"""The exported assistant's checks: fmpy's validation of the archive and its modelDescription, then
at run time, on a fixed synthetic drive that makes the policy decide, the baseline shift and the
ECBF act (a lead braking hard in front of the truck): reset equivalence (fmi2Reset, then the same
inputs again give the same outputs) and determinism (a second instance gives the same outputs).
Outputs are compared bitwise (NaN equal to NaN): the C has no state outside its instance."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ecoassist.deploy.runner import AssistantFmu, AssistantInputs, AssistantOutputs
from ecoassist.errors import FmuError
from ecoassist.models.parameters import DEFAULT_MASS_KG

DRIVE_STEPS = 600  # 60 s at the plant step


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    detail: str


def synthetic_drive(n_gears: int, n: int = DRIVE_STEPS, mass: float = DEFAULT_MASS_KG) -> list[AssistantInputs]:
    """A truck accelerating through the gears behind a lead that cruises, then brakes hard (the ECBF
    intervenes), then leaves radar range. A crude kinematic sketch, not a plant: it only has to reach
    every branch of the assistant."""
    out, v, gear, gap, v_lead = [], 0.0, 1, 25.0, 8.0
    for k in range(n):
        t = 0.1 * k
        a_lead = -6.0 if 30.0 <= t < 31.5 else 0.0
        a = 1.0 if t < 30.0 else -1.0 if t < 40.0 else 0.3
        v_lead = max(v_lead + 0.1 * a_lead, 0.0)
        v = max(v + 0.1 * a, 0.0)
        gap += 0.1 * (v_lead - v)
        if k % 50 == 49:
            gear = min(gear + 1, n_gears) if t < 30.0 else max(gear - 1, 1)
        visible = t < 50.0
        out.append(AssistantInputs(gap if visible else 400.0, v_lead, a_lead, v, a, a, mass, 0.01 * math.sin(0.1 * t),
                                   gear, visible, k % 50 in (0, 1)))
    return out


def _run(fmu: AssistantFmu, drive: list[AssistantInputs]) -> list[AssistantOutputs]:
    fmu.reset()
    return [fmu.step(x) for x in drive]


def _bits(outs: list[AssistantOutputs]) -> list[tuple]:
    return [(struct.pack("<dd", o.wheel_torque_request, o.h), o.gear_request, o.intervened, o.infeasible)
            for o in outs]


def check_assistant(path: str | Path) -> list[Check]:
    """Every check's result; raises FmuError when the FMU cannot be loaded at all."""
    path = Path(path)
    checks = []
    problems = validate_fmu(str(path))
    checks.append(Check("fmpy validation", not problems, "; ".join(problems) or "modelDescription and archive valid"))
    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:  # fmpy raises plain exceptions with the schema's message
        raise FmuError(f"{path}: modelDescription does not validate: {exc}") from None
    n_gears = _n_gears(md)
    drive = synthetic_drive(n_gears)
    with AssistantFmu(path, "check-a") as a, AssistantFmu(path, "check-b") as b:
        first = _bits(_run(a, drive))
        again = _bits(_run(a, drive))
        other = _bits(_run(b, drive))
    diff = next((k for k, (x, y) in enumerate(zip(first, again, strict=True)) if x != y), None)
    checks.append(Check("reset equivalence", diff is None,
                        f"{len(drive)} steps, fmi2Reset then the same inputs: identical outputs" if diff is None
                        else f"outputs differ after fmi2Reset from step {diff}"))
    diff = next((k for k, (x, y) in enumerate(zip(first, other, strict=True)) if x != y), None)
    checks.append(Check("determinism", diff is None,
                        f"{len(drive)} steps, two instances: identical outputs" if diff is None
                        else f"two instances differ from step {diff}"))
    # the lead's hard brake must make the ECBF act, or the drive did not reach the filter
    acted = {o[1] for o in first}
    checks.append(Check("the drive reaches the ECBF", any(o[2] for o in first),
                        f"ECBF interventions {sum(o[2] for o in first)}, gear requests {sorted(acted)}"))
    return checks


def _n_gears(md) -> int:
    gear = next((v for v in md.modelVariables if v.name == "gear"), None)
    if gear is None or gear.max is None:
        raise FmuError(f"{md.modelName}: no input 'gear' with a max (the number of gears)")
    return int(gear.max)
