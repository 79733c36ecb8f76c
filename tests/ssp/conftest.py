from __future__ import annotations

from pathlib import Path

import pytest

from ecoassist.pipelines.export_controller import export_controller
from ecoassist.ssp.scenario_fmu import build_scenario_fmu
from ecoassist.ssp.system import export_system
from ecoassist.world.scenario import ScenarioConfig, scenario

# ARTEMIS Urban with every feature the scenario FMU carries: out of radar range at the start, a grade
# profile, lead noise, a stop-and-go wave and a timed emergency stop
RICH = scenario("conscientious", cycle="artemis_urban", initial_gap_m=420.0, lead_noise_mps=1.0, seed=3,
                grade_profile=[(0.0, 0.0), (1500.0, 0.02), (3000.0, -0.015), (4500.0, 0.01)],
                stop_and_go=[{"time_s": 300.0, "period_s": 40.0, "depth": 0.6, "waves": 2}],
                lead_brakes=[{"time_s": 600.0, "decel_mps2": 4.0, "hold_s": 5.0}])
# the paper's Fig. 3A: the distracted driver closes in from 350 m and, without a filter, collides
DISTRACTED = scenario("distracted", cycle="artemis_urban", initial_gap_m=350.0)
POLICIES = Path(__file__).resolve().parents[2] / "pipelines" / "policies" / "paper"


@pytest.fixture(scope="session")
def scenario_fmus(tmp_path_factory) -> dict[str, tuple[ScenarioConfig, Path]]:
    d = tmp_path_factory.mktemp("scenario_fmus")
    return {name: (cfg, build_scenario_fmu(cfg, d / f"{name}.fmu").build.path)
            for name, cfg in (("rich", RICH), ("distracted", DISTRACTED))}


@pytest.fixture(scope="session")
def system(tmp_path_factory, truck_fmu) -> tuple[Path, Path]:
    """The shipped policy (seed 0) exported as the assistant FMU, and the package of DISTRACTED with it."""
    d = tmp_path_factory.mktemp("assistant_system")
    assistant = Path(export_controller(POLICIES / "seed0.pt", d / "assistant.fmu", check=False)["fmu"])
    return assistant, export_system(d / "system.ssp", DISTRACTED, truck_fmu, assistant).path
