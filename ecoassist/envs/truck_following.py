"""`EcoAssist/TruckFollowing-v0`: the task we train on, from a few keywords of `gym.make`.

The factory builds the built-in truck's FMU for the parameter set (or reuses it: `ensure_fmu` keys it
by its GUID), opens it, and assembles the nominal spec, the training scenario, the ECBF and the
`EcoAssistEnv` as the experiment configs do (pipelines/assembly.py): with its defaults and
`randomization=True` it is the env `ecoassist train` builds for paper.yaml in the plain mode, step for
step (tests/envs/test_truck_following.py). The env owns the FMU instance it opened: closing it frees
the instance and its extraction directory.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import gymnasium as gym
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ecoassist import TRUCK_FOLLOWING_ID
from ecoassist.envs.box_action import BoxAction
from ecoassist.errors import ConfigError
from ecoassist.fmu.builder import ensure_fmu
from ecoassist.models.config_file import checked_on_load, validate
from ecoassist.models.parameters import load_parameters
from ecoassist.plant import FmuPlant
from ecoassist.safety.design import EcbfDesign, StoppingRow
from ecoassist.safety.filter import EcbfFilter
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.cycles import CycleName
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.reward import RewardConfig
from ecoassist.world.scenario import GapM, Randomization, scenario


class TruckFollowingOptions(BaseModel):
    """The keywords of `gym.make`; an unknown key or a bad value is one ConfigError naming the key."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    params: Annotated[str, checked_on_load(load_parameters)] = Field(
        "paper", description="parameter set of the built-in truck: a name in models/params or a YAML file")
    cycle: CycleName = Field("ftp75", description="the lead's drive cycle: a shipped name or a CSV file")
    safety_filter: bool = Field(True, description="the ECBF projects the torque at every plant step")
    action: Literal["hybrid", "dict", "box"] = Field(
        "hybrid", description="hybrid: Tuple(Box u, Discrete gear option); dict: the same as a Dict; box: one "
        "Box [u, gear command] (BoxAction)")
    randomization: Randomization | None = Field(
        False, validate_default=True, description="True: the paper's training randomization (mass, initial gap, "
        "grade, lead noise, driver), sampled at each reset; or other ranges (Randomization's fields)")
    agent_period: int = Field(5, ge=1, le=100, description="plant steps per agent action (the paper's 0.5 s)")
    initial_gap_m: GapM = Field(20.0, description="gap to the lead at t = 0 (randomized with randomization)")
    step_s: float = Field(0.1, gt=0, le=1.0, description="plant step [s]")
    reward: RewardConfig = Field(RewardConfig(), description="eq. 1's weights and normalizers")

    @field_validator("randomization", mode="before")
    @classmethod
    def _paper_or_none(cls, value: Any) -> Any:
        return Randomization() if value is True else None if value is False else value


def filter_design(spec: VehicleSpec, step_s: float) -> EcbfDesign:
    """The experiment configs' default filter (pipelines/config.py's EcbfSection): the paper's gap row
    and the stopping row, the truck braking one plant step late, with the spec's robust margin."""
    return EcbfDesign(margin_mps2=spec.acceleration_residual_mps2, stopping=StoppingRow(delay_s=step_s))


def make_truck_following(**options: Any) -> gym.Env:
    """The entry point of TRUCK_FOLLOWING_ID (module docstring)."""
    o = validate(TruckFollowingOptions, options, TRUCK_FOLLOWING_ID, ConfigError)
    params = load_parameters(o.params)
    spec = VehicleSpec.from_parameters(params)
    safety_filter = EcbfFilter(spec, filter_design(spec, o.step_s), step_s=o.step_s) if o.safety_filter else None
    plant = FmuPlant(ensure_fmu(params).path, step_size=o.step_s, instance_name="truck-following")
    try:
        env = EcoAssistEnv(plant, spec, scenario(cycle=o.cycle, step_s=o.step_s, initial_gap_m=o.initial_gap_m),
                           randomization=o.randomization, reward=o.reward, safety_filter=safety_filter,
                           agent_period=o.agent_period, action_format="dict" if o.action == "dict" else "tuple",
                           owns_plant=True)
    except BaseException:
        plant.close()
        raise
    return BoxAction(env) if o.action == "box" else env
