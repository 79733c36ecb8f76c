"""The assistant FMU's variables: one table, read by the modelDescription and the C variable tables
(both written by fmu/builder.py from `fmu_variables`), the Controller that drives the FMU and the
README's interface table, so they cannot disagree.

Value references are per type, in table order (the builder's slots)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ecoassist.models.variables import Variable as FmuVariable

Causality = Literal["input", "output", "parameter"]
VarType = Literal["Real", "Integer", "Boolean"]


@dataclass(frozen=True)
class Variable:
    name: str
    type: VarType
    causality: Causality
    unit: str
    description: str
    start: float | int | bool | None = None  # inputs and parameters have one (FMI 2.0 requires it)
    min: int | None = None  # Integer variables only
    max: int | None = None


def variables(agent_period: int, mass_kg: float, radar_range_m: float, n_gears: int) -> tuple[Variable, ...]:
    """The table; the starts of inputs are a truck at rest with no lead in radar range."""
    return (
        Variable("radar_gap", "Real", "input", "m", "gap to the lead vehicle (radar; read when lead_visible)",
                 radar_range_m),
        Variable("lead_speed", "Real", "input", "m/s", "lead vehicle speed (radar)", 0.0),
        Variable("lead_accel", "Real", "input", "m/s2",
                 "lead vehicle acceleration, radar estimate (ignored by a worst-case ECBF design)", 0.0),
        Variable("ego_speed", "Real", "input", "m/s", "own speed", 0.0),
        Variable("ego_accel", "Real", "input", "m/s2", "own acceleration", 0.0),
        Variable("a_des", "Real", "input", "m/s2", "the driver's demanded acceleration", 0.0),
        Variable("mass", "Real", "input", "kg", "vehicle mass", mass_kg),
        Variable("grade", "Real", "input", "rad", "road grade (uphill > 0)", 0.0),
        Variable("wheel_torque_request", "Real", "output", "N.m",
                 "wheel torque to apply (traction > 0, braking < 0), after the ECBF filter"),
        Variable("wheel_torque_proposed", "Real", "output", "N.m",
                 "the assistant's wheel torque before the ECBF filter (what the filter was given)"),
        Variable("h", "Real", "output", "m", "barrier value h = gap - z0 (NaN without a lead in radar range)"),
        Variable("gear", "Integer", "input", "", "engaged gear (the target gear while shifting)", 1, 1, n_gears),
        Variable("gear_request", "Integer", "output", "", "requested absolute gear", None, 1, n_gears),
        Variable("agent_period", "Integer", "parameter", "",
                 "communication steps between two decisions of the policy (held in between)", agent_period, 1),
        Variable("lead_visible", "Boolean", "input", "", "a lead vehicle is in radar range", False),
        Variable("shifting", "Boolean", "input", "", "a shift's traction interruption is under way", False),
        Variable("intervened", "Boolean", "output", "", "the ECBF changed the policy's torque this step"),
        Variable("infeasible", "Boolean", "output", "",
                 "no torque within the limits met the ECBF rows (the braking limit is applied)"),
    )


def value_references(table: tuple[Variable, ...]) -> dict[str, int]:
    counters = {"Real": 0, "Integer": 0, "Boolean": 0}
    out = {}
    for v in table:
        out[v.name] = counters[v.type]
        counters[v.type] += 1
    return out


def markdown_table(table: tuple[Variable, ...]) -> str:
    """The interface as a Markdown table (the README's)."""
    rows = ["| name | causality | type | unit | start | range | meaning |", "|---|---|---|---|---|---|---|"]
    for v in table:
        start = "" if v.start is None else str(v.start).lower() if isinstance(v.start, bool) else f"{v.start:g}"
        span = "" if v.min is None else f"{v.min}..{'' if v.max is None else v.max}"
        rows.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit} | {start} | {span} | {v.description} |")
    return "\n".join(rows)


def _variability(v: Variable) -> str:
    if v.causality == "parameter":
        return "fixed"
    return "continuous" if v.type == "Real" and v.causality == "input" else "discrete"


def fmu_variables(table: tuple[Variable, ...]) -> list[FmuVariable]:
    """The table as the builder's variables (fmu/builder.py writes the modelDescription and the C
    tables from them): SI values, no scaling; an Integer's range is its declared min/max."""
    return [FmuVariable(v.name, v.type, v.causality, _variability(v), v.unit or None, v.description, v.start,
                        v.min, v.max) for v in table]
