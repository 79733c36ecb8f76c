"""The scenario FMU: the world's lead vehicle, radar, road grade and driver as an FMI 2.0
co-simulation FMU, built by the plant's machinery (fmu/builder.py's package_fmu over fmu/runtime/:
fmi2_cosim.c with scenario_runtime.c).

The lead's trajectory is the world's own (`lead_trajectory`: cycle, start, end, noise, stop-and-go
waves, timed emergency stops), written as constants on the plant step; the initial gap, the radar,
the grade and the driver's IDM parameters are FMU parameters. Events that the truck's state triggers
(`lead_brakes` with `headway_s`, `cut_ins`) are not reproduced: such a scenario is refused.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecoassist.errors import ConfigError
from ecoassist.fmu.builder import (
    RUNTIME_DIR,
    BuildResult,
    _c_array,
    _c_double,
    fmi2_model_description,
    guid_of,
    package_fmu,
    variable_slots_c,
    variable_tables_c,
)
from ecoassist.io import check_writable
from ecoassist.models.variables import Variable
from ecoassist.world.driver import MAX_DEMANDED_DECEL_MPS2
from ecoassist.world.scenario import ScenarioConfig, lead_trajectory

MODEL_IDENTIFIER = "EcoAssistScenario"
RUNTIME_SOURCES = ("fmi2_cosim.c", "scenario_runtime.c")
RUNTIME_HEADERS = ("runtime.h", "scenario_state.h")
# the world's default radar low-pass (CarFollowingWorld(lead_accel_filter_s=...))
DEFAULT_LEAD_ACCEL_FILTER_S = 0.5

# each output and the inputs it follows at once (the lead itself moves with time only)
DEPENDENCIES: dict[str, tuple[str, ...]] = {
    "radar_gap": ("ego_distance",), "lead_speed": (), "lead_accel": ("ego_distance",),
    "a_des": ("ego_distance", "ego_speed"), "lead_position": (), "road_grade": ("ego_distance",),
    "lead_visible": ("ego_distance",), "collided": ("ego_distance",),
}


@dataclass(frozen=True)
class ScenarioFmu:
    """What the build made: the file, its GUID and sha256, and the episode's length on the plant step."""

    build: BuildResult
    step_s: float
    n_steps: int


def scenario_variables(cfg: ScenarioConfig, lead_accel_filter_s: float = DEFAULT_LEAD_ACCEL_FILTER_S) -> list[Variable]:
    d = cfg.driver
    P = lambda name, unit, desc, start, lo=None, hi=None: Variable(  # noqa: E731
        name, "Real", "parameter", "fixed", unit, desc, float(start), lo, hi)
    return [
        P("initial_gap", "m", "Gap to the lead at t = 0", cfg.initial_gap_m, 0.0, 2000.0),
        P("radar_range", "m", "The radar sees the lead up to this gap", cfg.radar_range_m, 0.0, 1000.0),
        P("lead_accel_filter_time", "s", "Time constant of the radar's low-pass on the lead acceleration",
          lead_accel_filter_s, 0.0, 60.0),
        P("grade", "rad", "Constant road grade (unused with a grade profile)", cfg.grade_rad, -0.15, 0.15),
        P("idm_a_max", "m/s2", "Driver IDM: maximum acceleration a_max", d.a_max_mps2, 0.0, 5.0),
        P("idm_b", "m/s2", "Driver IDM: comfortable deceleration b", d.b_mps2, 0.0, 10.0),
        P("idm_v0", "m/s", "Driver IDM: desired speed v0", d.v0_mps, 0.0, 60.0),
        P("idm_z0", "m", "Driver IDM: minimum gap z0", d.z0_m, 0.0, 50.0),
        P("idm_tau", "s", "Driver IDM: time headway tau", d.tau_s, 0.0, 5.0),
        P("idm_approach_gap", "m", "Driver IDM: the approach term is used only below this gap",
          d.approach_gap_m, 0.0, 1e6),
        P("idm_delta", "1", "Driver IDM: free-road exponent", d.delta, 0.0, 10.0),
        Variable("ego_distance", "Real", "input", "continuous", "m", "Distance the truck has travelled", 0.0),
        Variable("ego_speed", "Real", "input", "continuous", "m/s", "Truck speed", 0.0),
        Variable("radar_gap", "Real", "output", "continuous", "m",
                 "Gap to the lead (the true gap; the radar reports it while lead_visible)"),
        Variable("lead_speed", "Real", "output", "continuous", "m/s", "Lead vehicle speed"),
        Variable("lead_accel", "Real", "output", "continuous", "m/s2",
                 "Radar estimate of the lead acceleration (low-passed speed difference; 0 while not visible)"),
        Variable("a_des", "Real", "output", "continuous", "m/s2", "Driver's demanded acceleration (IDM)"),
        Variable("lead_position", "Real", "output", "continuous", "m", "Lead position on the truck's distance axis"),
        Variable("road_grade", "Real", "output", "continuous", "rad", "Road grade at the truck (uphill > 0)"),
        Variable("lead_visible", "Boolean", "output", "discrete", None, "The lead is within radar range"),
        Variable("collided", "Boolean", "output", "discrete", None, "The gap has reached 0 (latched)"),
    ]


def refuse_triggered_events(cfg: ScenarioConfig, where: str) -> None:
    triggered = [b for b in cfg.lead_brakes if b.headway_s is not None]
    if triggered or cfg.cut_ins:
        raise ConfigError(
            f"{where}: the scenario FMU does not reproduce events the truck's state triggers "
            f"({len(triggered)} lead_brakes with headway_s, {len(cfg.cut_ins)} cut_ins); use timed lead_brakes")


def lead_offsets(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """The lead's travelled distance and speed on the plant step, such that position = initial_gap + offset
    is the world's `lead_trajectory(cfg).position_m` bit for bit (checked)."""
    lead = lead_trajectory(cfg)
    v = lead.speed_mps
    offset = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * cfg.step_s)])
    if not np.array_equal(cfg.initial_gap_m + offset, lead.position_m):
        raise AssertionError("the lead's offsets do not reproduce the world's positions")  # a changed _trajectory
    return offset, v


def scenario_data_header(cfg: ScenarioConfig, offset: np.ndarray, v: np.ndarray) -> str:
    profile = cfg.grade_profile or []
    text = "/* Generated by ecoassist/ssp/scenario_fmu.py from the scenario: do not edit. */\n"
    text += "#ifndef SCENARIO_DATA_H\n#define SCENARIO_DATA_H\n"
    text += f"#define N_LEAD {len(v)}\n#define N_GRADE_POINTS {len(profile)}\n"
    text += f"#define MAX_DEMANDED_DECEL {_c_double(MAX_DEMANDED_DECEL_MPS2)}\n"
    text += f"/* lead: {cfg.cycle} from {cfg.start_s:g} s, {len(v) - 1} steps of {cfg.step_s:g} s */\n"
    text += _c_array("double", "LEAD_OFFSET", list(offset), _c_double)
    text += _c_array("double", "LEAD_SPEED", list(v), _c_double)
    text += _c_array("double", "GRADE_DISTANCE", [d for d, _ in profile], _c_double)
    text += _c_array("double", "GRADE_VALUE", [g for _, g in profile], _c_double)
    return text + "#endif\n"


def model_config_header(variables: list[Variable], cfg: ScenarioConfig, guid: str) -> str:
    lines = [
        "/* Generated by ecoassist/ssp/scenario_fmu.py: do not edit. */",
        "#ifndef MODEL_CONFIG_H",
        "#define MODEL_CONFIG_H",
        "#include <math.h>",
        f'#define MODEL_IDENTIFIER "{MODEL_IDENTIFIER}"',
        f'#define MODEL_GUID "{guid}"',
        *variable_slots_c(variables),
        f"#define INTEGRATION_STEP {cfg.step_s!r}",
        "#define CAN_GET_SET_STATE 1",
        '#define MODEL_STATE_HEADER "scenario_state.h"',
        "#define MODEL_FEEDTHROUGH 1",
    ]
    return "\n".join(lines) + "\n" + variable_tables_c(variables) + "#endif\n"


def _guid(variables: list[Variable], data: str) -> str:
    h = hashlib.sha256()
    for name in RUNTIME_SOURCES + RUNTIME_HEADERS:
        h.update((RUNTIME_DIR / name).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(repr([v.__dict__ for v in variables]).encode())
    h.update(data.encode())
    return guid_of(h.hexdigest())


def build_scenario_fmu(cfg: ScenarioConfig, out: Path,
                       lead_accel_filter_s: float = DEFAULT_LEAD_ACCEL_FILTER_S) -> ScenarioFmu:
    """Build the scenario FMU of `cfg` into `out` (written atomically; reproducible bytes)."""
    refuse_triggered_events(cfg, str(out))
    variables = scenario_variables(cfg, lead_accel_filter_s)
    offset, v = lead_offsets(cfg)
    data = scenario_data_header(cfg, offset, v)
    guid = _guid(variables, data)
    n_steps = len(v) - 1
    check_writable(out)

    def generate(src: Path) -> None:
        (src / "scenario_data.h").write_text(data)
        (src / "model_config.h").write_text(model_config_header(variables, cfg, guid))

    md = fmi2_model_description(
        variables, guid=guid, model_identifier=MODEL_IDENTIFIER, model_name="EcoAssist scenario",
        description=(f"Lead on {cfg.cycle} with radar and the {cfg.driver_name} driver's IDM "
                     f"(EcoAssist car-following scenario)"),
        source_files=RUNTIME_SOURCES, can_get_and_set_state=True,
        stop_time_s=n_steps * cfg.step_s, step_size_s=cfg.step_s,
        output_dependencies=DEPENDENCIES,
    )
    package_fmu(out, model_identifier=MODEL_IDENTIFIER, runtime_files=RUNTIME_SOURCES + RUNTIME_HEADERS,
                generate=generate, c_sources=RUNTIME_SOURCES, model_description=md)
    sha = hashlib.sha256(out.read_bytes()).hexdigest()
    return ScenarioFmu(BuildResult(out, guid, sha), cfg.step_s, n_steps)
