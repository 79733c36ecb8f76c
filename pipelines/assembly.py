"""Assembling a run from its config: the plant (built-in truck FMU or a foreign FMU through its
signal map), the nominal vehicle spec, the ECBF filter, the policy's adapter, the env and the policy.
Every command that runs a plant goes through here, so all of them accept the same plant options."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecoassist.models.parameters import TruckParameters, load_parameters
from ecoassist.pipelines.config import EcbfSection, ExperimentConfig
from ecoassist.plant import FmuPlant
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import Mode, PolicyAdapter
from ecoassist.world.env import EcoAssistEnv
from ecoassist.world.scenario import ScenarioConfig, scenario


@dataclass
class PlantSetup:
    fmu_path: Path
    map_path: Path | None
    spec: VehicleSpec
    params: TruckParameters | None  # None for a foreign FMU
    step_s: float

    def open(self, instance_name: str = "plant") -> FmuPlant:
        return FmuPlant(self.fmu_path, self.map_path, step_size=self.step_s, instance_name=instance_name)


def plant_setup(cfg: ExperimentConfig) -> PlantSetup:
    spec, params = vehicle_of(cfg)
    p = cfg.plant
    if params is not None:
        from ecoassist.fmu.builder import ensure_fmu

        return PlantSetup(ensure_fmu(params).path, None, spec, params, p.step_s)
    return PlantSetup(Path(p.fmu), Path(p.map) if p.map else None, spec, None, p.step_s)


def vehicle_of(cfg: ExperimentConfig) -> tuple[VehicleSpec, TruckParameters | None]:
    """The plant's nominal model (and, for the built-in truck, its parameter set) without building the FMU."""
    p = cfg.plant
    if p.fmu is None:
        params = load_parameters(p.params)
        return VehicleSpec.from_parameters(params), params
    from ecoassist.vehicle.files import load_vehicle_spec

    if p.vehicle is None:
        from ecoassist.errors import ConfigError

        raise ConfigError("plant.fmu is set but plant.vehicle (the nominal vehicle spec) is missing")
    return load_vehicle_spec(p.vehicle), None


def make_filter(ecbf: EcbfSection, spec: VehicleSpec, step_s: float):
    """The ECBF filter of a config's ecbf section (None when disabled)."""
    if not ecbf.enabled:
        return None
    from ecoassist.safety import EcbfFilter

    return EcbfFilter(spec, ecbf.design(spec, step_s), step_s=step_s)


def training_scenario(cfg: ExperimentConfig) -> ScenarioConfig:
    t = cfg.training
    return scenario("conscientious", cycle=t.cycle, step_s=cfg.plant.step_s, initial_gap_m=t.initial_gap_m)


def residual_dwell(cfg: ExperimentConfig, spec: VehicleSpec) -> float:
    """Dwell of the baseline the policy starts from (residual mode: corrects; plain: is cloned from).
    Unresolved (None), the campaign's continuity dwell; `with_tuned_baseline` resolves it first."""
    from ecoassist.pipelines.tune_baseline import continuity_dwell

    d = cfg.training.policy.baseline_dwell_s
    return continuity_dwell(cfg.campaign, spec) if d is None else d


def with_tuned_baseline(cfg: ExperimentConfig, setup: PlantSetup, run_dir: Path) -> ExperimentConfig:
    """The config with training.policy.baseline_dwell_s resolved: None becomes the dwell tuned on the
    validation episodes (pipelines/tune_baseline.py, stored in the run), so training, validation and
    evaluation all start from the tuned baseline, and the run's config.yaml says which."""
    p = cfg.training.policy
    if p.baseline_dwell_s is not None:
        return cfg
    from ecoassist.pipelines.tune_baseline import tune_baseline

    dwell = float(tune_baseline(cfg, setup, run_dir)["chosen_dwell_s"])
    return cfg.model_copy(update={"training": cfg.training.model_copy(
        update={"policy": p.model_copy(update={"baseline_dwell_s": dwell})})})


def make_adapter(cfg: ExperimentConfig, spec: VehicleSpec, radar_range_m: float = 350.0,
                 mode: Mode | None = None) -> PolicyAdapter:
    """The policy's adapter of this experiment: the same for training, validation and evaluation (`mode`:
    another policy mode than the config's, for a policy trained on it, e.g. the SB3 peer's)."""
    p = cfg.training.policy
    return PolicyAdapter(spec, radar_range_m, cfg.training.agent_period, mode or p.mode, p.residual_scale,
                         residual_dwell(cfg, spec), cfg.plant.step_s, p.dwell_factors)


def plant_fingerprint(spec: VehicleSpec) -> dict:
    """What a policy was trained on, as far as it shapes what the policy learnt: the vehicle's name,
    gears and driveline (a residual policy of a 10-gear truck has the same spaces as one of a 6-gear one)."""
    return {"vehicle": spec.name, "gears": spec.n_gears, "gear_ratios": [round(r, 9) for r in spec.gear_ratios],
            "final_drive": round(spec.final_drive_ratio, 9), "wheel_radius_m": round(spec.wheel_radius_m, 9)}


def _describe_plant(fp: dict) -> str:
    return f"'{fp.get('vehicle')}', {fp.get('gears')} gears, ratios {fp.get('gear_ratios')}"


def load_policy(path: Path, cfg: ExperimentConfig, spec: VehicleSpec, state: dict | None = None,
                allow_other_plant: bool = False):
    """The MPO agent of a policy file or checkpoint (or its `state`, already read), refused with one line
    naming the file unless it fits this experiment's adapter (its observation, so its policy mode, and
    its action) and was trained on this plant (its fingerprint; a file without one, from before the
    fingerprints, is taken as it is), unless `allow_other_plant`."""
    from ecoassist.agents.mpo import MPOAgent
    from ecoassist.agents.mpo.checkpoint import SpaceMismatch, read_checkpoint
    from ecoassist.errors import CheckpointError
    from ecoassist.world.adapter import action_space, observation_names

    adapter = make_adapter(cfg, spec)
    state = read_checkpoint(path) if state is None else state
    trained_on = (state.get("extra") or {}).get("plant") if isinstance(state.get("extra"), dict) else None
    if trained_on is not None and trained_on != plant_fingerprint(spec) and not allow_other_plant:
        raise CheckpointError(f"{path}: trained on another plant ({_describe_plant(trained_on)}), not on this one "
                              f"({_describe_plant(plant_fingerprint(spec))}): evaluate it on its own plant, train one "
                              "for this plant, or pass --allow-other-plant")
    try:
        return MPOAgent.from_checkpoint(state, path, observation_space=adapter.observation_space,
                                        action_space=action_space())
    except SpaceMismatch as exc:
        n = exc.found.shape[0] if exc.part == "observation" and exc.found.shape else None
        other = [m for m in ("plain", "residual") if m != adapter.mode and len(observation_names(m)) == n]
        if not other:
            raise
        raise CheckpointError(f"{path}: a policy of the {other[0]} mode ({n} observations), but the config's training."
                              f"policy.mode is {adapter.mode} ({len(adapter.obs_names)} observations)") from None


def load_sb3_policy(path: Path, cfg: ExperimentConfig, spec: VehicleSpec, allow_other_plant: bool = False):
    """The SB3 SAC peer's policy file (ecoassist/agents/sb3_actor.py, read with weights_only; a pickle is
    refused) as (a hybrid-action policy, its policy mode): the experiment's adapter drives it in the mode its
    observation has (the peer trains on the plain action by default, the MPO on the residual one); refused
    with one line naming the file if it fits neither mode or was trained on another plant."""
    from ecoassist.agents.sb3_actor import read_sac_actor
    from ecoassist.envs.box_action import BoxPolicy
    from ecoassist.errors import CheckpointError
    from ecoassist.world.adapter import observation_names

    actor, extra = read_sac_actor(path)
    trained_on = extra.get("plant")
    if trained_on is not None and trained_on != plant_fingerprint(spec) and not allow_other_plant:
        raise CheckpointError(f"{path}: trained on another plant ({_describe_plant(trained_on)}), not on this one "
                              f"({_describe_plant(plant_fingerprint(spec))}): evaluate it on its own plant, train one "
                              "for this plant, or pass --allow-other-plant")
    n_obs = actor.observation_space.shape[0] if actor.observation_space.shape else None
    modes = [m for m in ("plain", "residual") if len(observation_names(m)) == n_obs]
    if not modes or actor.action_space.shape != (2,):
        raise CheckpointError(f"{path}: a SAC actor of {n_obs} observations and action shape "
                              f"{actor.action_space.shape}: not a policy of this task (plain: "
                              f"{len(observation_names('plain'))} observations, residual: "
                              f"{len(observation_names('residual'))}; action [u, gear command])")
    return BoxPolicy(actor), modes[0]


def make_env(cfg: ExperimentConfig, plant: FmuPlant, spec: VehicleSpec, safety_filter, train: bool = True):
    p = cfg.training.policy
    return EcoAssistEnv(
        plant,
        spec,
        scenario=training_scenario(cfg),
        randomization=cfg.training.randomization if train else None,
        reward=cfg.reward,
        safety_filter=safety_filter,
        agent_period=cfg.training.agent_period,
        mode=p.mode,
        residual_scale=p.residual_scale,
        baseline_dwell_s=residual_dwell(cfg, spec),
        dwell_factors=p.dwell_factors,
    )
