"""The car-following system as an SSP package: the scenario FMU (built here from a scenario), an
assistant FMU and the plant FMU, connected as our world connects them, with the episode's values
(mass, initial gap, radar, driver) in the package's parameter set.

The element order is the master's Gauss-Seidel order (ecoassist/ssp/master.py): scenario, assistant,
plant."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

from ecoassist.ssp.controller_slot import INPUTS, OUTPUTS
from ecoassist.ssp.scenario_fmu import DEFAULT_LEAD_ACCEL_FILTER_S, ScenarioFmu, build_scenario_fmu
from ecoassist.ssp.ssd import ComponentSpec, Connection, Connector, SspError, write_ssp
from ecoassist.world.scenario import ScenarioConfig

SCENARIO, ASSISTANT, PLANT = "Scenario", "Assistant", "Plant"
STOP_ON = f"{SCENARIO}.collided"  # the world ends an episode at a collision

# (from component, output) -> (to component, input): what the world hands from one to the other
CONNECTIONS = tuple(Connection(*a, *b) for a, b in (
    ((PLANT, "distance"), (SCENARIO, "ego_distance")),
    ((PLANT, "vehicle_speed"), (SCENARIO, "ego_speed")),
    ((SCENARIO, "radar_gap"), (ASSISTANT, "radar_gap")),
    ((SCENARIO, "lead_speed"), (ASSISTANT, "lead_speed")),
    ((SCENARIO, "lead_accel"), (ASSISTANT, "lead_accel")),
    ((SCENARIO, "lead_visible"), (ASSISTANT, "lead_visible")),
    ((SCENARIO, "a_des"), (ASSISTANT, "a_des")),
    ((SCENARIO, "road_grade"), (ASSISTANT, "grade")),
    ((SCENARIO, "road_grade"), (PLANT, "road_grade")),
    ((PLANT, "vehicle_speed"), (ASSISTANT, "ego_speed")),
    ((PLANT, "vehicle_acceleration"), (ASSISTANT, "ego_accel")),
    ((PLANT, "gear"), (ASSISTANT, "gear")),
    ((PLANT, "shift_in_progress"), (ASSISTANT, "shifting")),
    ((ASSISTANT, "wheel_torque_request"), (PLANT, "wheel_torque_request")),
    ((ASSISTANT, "gear_request"), (PLANT, "gear_request")),
))

_UNITS = {"radar_gap": "m", "lead_speed": "m/s", "lead_accel": "m/s2", "ego_speed": "m/s", "ego_accel": "m/s2",
          "a_des": "m/s2", "mass": "kg", "grade": "rad", "wheel_torque_request": "N.m", "wheel_torque_proposed": "N.m",
          "h": "m"}
_TYPES = {"lead_visible": "Boolean", "shifting": "Boolean", "intervened": "Boolean", "infeasible": "Boolean",
          "gear": "Integer", "gear_request": "Integer"}
# the assistant's connectors by the interface alone, for a system run with a stand-in in its slot
ASSISTANT_INTERFACE = tuple(Connector(n, kind, _TYPES.get(n, "Real"), _UNITS.get(n))
                            for kind, names in (("input", INPUTS), ("output", OUTPUTS)) for n in names)


@dataclass(frozen=True)
class SystemExport:
    path: Path
    scenario: ScenarioFmu
    n_steps: int
    step_s: float


def plant_variables(plant_fmu: Path, plant_map: Path | None) -> dict[str, tuple[str, float, float]]:
    """Canonical plant signal -> (the FMU's variable, factor, offset: canonical SI = factor * value + offset):
    the identity for our own FMUs, the signal map's entries for a foreign one."""
    from fmpy import read_model_description

    from ecoassist.plant.signal_map import SignalMap

    md = read_model_description(str(plant_fmu), validate=False)
    smap = SignalMap.load(plant_map) if plant_map else SignalMap.identity(md)
    resolved = smap.resolve(md, plant_fmu)
    return {n: (v.name, smap.entries[n].factor, smap.entries[n].offset) for n, v in resolved.items()}


def episode_parameters(cfg: ScenarioConfig, lead_accel_filter_s: float = DEFAULT_LEAD_ACCEL_FILTER_S,
                       plant: dict[str, tuple[str, float, float]] | None = None) -> dict:
    """The package's parameter set: the episode's values by hierarchical name (the plant's mass in its
    FMU's unit)."""
    d = cfg.driver
    plant = plant or {"vehicle_mass": ("vehicle_mass", 1.0, 0.0)}
    mass = {}
    if "vehicle_mass" in plant:
        var, factor, offset = plant["vehicle_mass"]
        mass[f"{PLANT}.{var}"] = (cfg.mass_kg - offset) / factor
    return {
        **mass,
        f"{ASSISTANT}.mass": cfg.mass_kg,  # an input's start value: the mass is a constant of the episode
        f"{SCENARIO}.initial_gap": cfg.initial_gap_m,
        f"{SCENARIO}.radar_range": cfg.radar_range_m,
        f"{SCENARIO}.lead_accel_filter_time": lead_accel_filter_s,
        f"{SCENARIO}.grade": cfg.grade_rad,
        f"{SCENARIO}.idm_a_max": d.a_max_mps2, f"{SCENARIO}.idm_b": d.b_mps2, f"{SCENARIO}.idm_v0": d.v0_mps,
        f"{SCENARIO}.idm_z0": d.z0_m, f"{SCENARIO}.idm_tau": d.tau_s,
        f"{SCENARIO}.idm_approach_gap": d.approach_gap_m, f"{SCENARIO}.idm_delta": d.delta,
    }


def export_system(out: Path, cfg: ScenarioConfig, plant_fmu: Path, assistant_fmu: Path | None,
                  lead_accel_filter_s: float = DEFAULT_LEAD_ACCEL_FILTER_S,
                  plant_map: Path | None = None) -> SystemExport:
    """Write the SSP package of one episode. Without `assistant_fmu` the package names the assistant by
    its interface only (resources/assistant.fmu absent): it runs with a stand-in in that slot. A foreign
    plant comes with its signal map: its connectors are the FMU's variables in the FMU's units, and the
    importing tool converts units across the connections (SSP 1.0), as our master does."""
    plant = plant_variables(plant_fmu, plant_map)
    needed = {k.start_connector for k in CONNECTIONS if k.start_element == PLANT} | \
        {k.end_connector for k in CONNECTIONS if k.end_element == PLANT}
    missing = sorted(needed - set(plant))
    if missing:
        raise SspError(f"{plant_fmu}: the system needs the plant signals {', '.join(missing)}; map them")

    def named(k: Connection) -> Connection:
        rename = lambda el, c: plant[c][0] if el == PLANT else c  # noqa: E731
        return Connection(k.start_element, rename(k.start_element, k.start_connector), k.end_element,
                          rename(k.end_element, k.end_connector))

    with tempfile.TemporaryDirectory(prefix="ecoassist-ssp-") as tmp:
        scen = build_scenario_fmu(cfg, Path(tmp) / "scenario.fmu", lead_accel_filter_s)
        assistant: ComponentSpec = (ASSISTANT, assistant_fmu) if assistant_fmu else (ASSISTANT, ASSISTANT_INTERFACE)
        components: list[ComponentSpec] = [(SCENARIO, scen.build.path), assistant, (PLANT, plant_fmu)]
        write_ssp(out, "EcoAssistCarFollowing", components, [named(k) for k in CONNECTIONS],
                  episode_parameters(cfg, lead_accel_filter_s, plant), scen.n_steps * cfg.step_s,
                  f"Truck with the EcoAssist assistant behind a lead on {cfg.cycle}, {cfg.driver_name} driver")
    return SystemExport(out, scen, scen.n_steps, cfg.step_s)
