"""Experiment configuration: one validated YAML file per experiment (pipelines/configs/paper.yaml).
Unknown keys and out-of-range values are errors naming the key and the file. Each run saves its
resolved config beside its results."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from ecoassist.errors import ConfigError
from ecoassist.models.config_file import checked_on_load, load_yaml_mapping, validate, validated_as
from ecoassist.models.parameters import DEFAULT_MASS_KG, load_parameters
from ecoassist.safety.design import PAPER_ECBF, BrakingRow, EcbfDesign, LeadAccel, StoppingRow
from ecoassist.world.cycles import CycleName
from ecoassist.world.driver import DriverName
from ecoassist.world.reward import RewardConfig
from ecoassist.world.scenario import GapM, GradeRad, MassKg, Randomization

if TYPE_CHECKING:
    from ecoassist.vehicle.spec import VehicleSpec

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _mpo_config() -> type[BaseModel]:
    from ecoassist.agents.mpo.config import MPOConfig  # imports torch (the package's agent): only when needed

    return MPOConfig


class PlantSection(_Strict):
    params: Annotated[str, checked_on_load(load_parameters)] = Field(  # its errors are ValueErrors
        "paper", description="parameter set of the built-in truck (name or YAML)")
    fmu: str | None = Field(None, description="a foreign FMU instead of the built-in truck")
    map: str | None = Field(None, description="signal map of the foreign FMU")
    vehicle: str | None = Field(None, description="vehicle spec (nominal model) of the foreign FMU")
    step_s: float = Field(0.1, gt=0, le=1.0)


class EcbfSection(_Strict):
    """The safety filter of the experiment; `design` resolves it, once, into the EcbfDesign that the loop,
    the C package and the feasibility map all use. Its numbers default to ecoassist/safety/design.py's;
    the section's own choices are the stopping row on, the delay of one plant step and the margin of
    the vehicle spec."""

    enabled: bool = True
    gains: tuple[float, float] = PAPER_ECBF.gains
    z0_m: float = Field(PAPER_ECBF.z0_m, ge=0, le=50)
    lead_accel: LeadAccel = PAPER_ECBF.lead_accel
    braking_row: bool = Field(False, description="add the closing-speed braking-distance barrier (Ames et al. "
                              "2014): safe against a lead that holds its speed, not one that brakes")
    braking_decel_mps2: float = Field(BrakingRow.decel_mps2, gt=0, le=12,
                                      description="deceleration of the braking-distance row")
    stopping_row: bool = Field(True, description="add the stopping barrier: from every admitted state the truck "
                               "can stop behind a lead that brakes up to lead_decel_max_mps2 (safety/derivation.py)")
    lead_decel_max_mps2: float = Field(StoppingRow.lead_decel_mps2, gt=0, le=15, description="the hardest lead "
                                       "braking the stopping row is safe against (taken as at least the truck's own "
                                       "braking limit)")
    delay_s: float | None = Field(None, ge=0, le=2, description="delay of the stopping row (the truck travels "
                                  "v_h·delay before braking); default: one plant step (the filter's sample-and-hold)")
    worst_case_lead_decel_mps2: float = Field(PAPER_ECBF.worst_case_lead_decel_mps2, gt=0, le=15)
    margin_mps2: float | None = Field(
        None, ge=0, le=5, description="robust margin for model mismatch; default: the vehicle spec's identified "
        "acceleration residual (0 for the built-in truck)"
    )

    def design(self, spec: VehicleSpec, step_s: float) -> EcbfDesign:
        """The filter this section describes on a plant of nominal model `spec` stepped every step_s."""
        return EcbfDesign(
            gains=self.gains, z0_m=self.z0_m,
            margin_mps2=spec.acceleration_residual_mps2 if self.margin_mps2 is None else self.margin_mps2,
            braking=BrakingRow(self.braking_decel_mps2) if self.braking_row else None,
            stopping=StoppingRow(self.lead_decel_max_mps2, step_s if self.delay_s is None else self.delay_s)
            if self.stopping_row else None,
            lead_accel=self.lead_accel, worst_case_lead_decel_mps2=self.worst_case_lead_decel_mps2,
        )


class WarmStartSection(_Strict):
    """Behaviour cloning of the anti-chatter baseline, then critic-only updates (pipelines/warm_start.py)."""

    enabled: bool = False
    clone_steps: int = Field(20_000, ge=1, description="agent steps of baseline driving to clone")
    clone_epochs: int = Field(150, ge=1, description="passes of behaviour cloning over those steps")
    critic_steps: int = Field(10_000, ge=0, description="agent steps of critic-only learning after cloning")
    fit_std: bool = Field(False, description="clone the torque's std too (False: the mean only, the std keeps "
                          "its exploring initial value)")
    keep_demos: bool = Field(True, description="keep the baseline's steps as demonstrations in replay "
                             "(sampled with the agent's demo_ratio)")


class ValidationSection(_Strict):
    """Model selection and baseline tuning: randomized episodes of the training cycle (never an
    evaluation cycle), one per mass, drawn from the training randomization with their own seed."""

    masses_kg: list[MassKg] = Field(default_factory=lambda: [5000.0, 7500.0, 10000.0], min_length=1)
    seed: int = Field(1_000_003, ge=0, description="scenario stream of the validation episodes (not a training seed)")
    driver: DriverName | None = Field("conscientious",
                                      description="driver of every validation episode; None: randomized")


class PolicySection(_Strict):
    """How the policy meets the world (ecoassist/world/adapter.py): the paper's plain torque and gear
    steps, or a residual correction of the anti-chatter baseline (Kerbel et al. 2022)."""

    mode: Literal["plain", "residual"] = "plain"
    residual_scale: float = Field(0.2, ge=0, le=2, description="residual mode: |torque correction| <= this x "
                                  "brake limit (0: the policy overrides the gear only)")
    baseline_dwell_s: float | None = Field(
        None, ge=0, le=60, description="dwell of the baseline the policy starts from (residual: corrects, plain: "
        "is cloned from); None: the dwell tuned on the validation episodes")
    dwell_factors: tuple[float, float] = Field((0.5, 2.0), description="residual mode: the short and the long "
                                               "dwell of the gear options, as factors of the baseline's own")
    follow_probability: float = Field(0.9, gt=0, lt=1, description="residual mode: initial probability of the "
                                      "baseline's own dwell where the other options are open")


    @field_validator("dwell_factors")
    @classmethod
    def _short_and_long(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 < v[0] <= 1 <= v[1]:
            raise ValueError("expected (short, long) with 0 < short <= 1 <= long")
        return v


class TrainingSection(_Strict):
    cycle: CycleName = "ftp75"
    total_steps: int = Field(200_000, ge=1, description="agent steps")
    agent_period: int = Field(1, ge=1, le=100, description="plant steps per agent action")
    seed: int = 0
    checkpoint_every: int = Field(20_000, ge=1)
    checkpoint_replay: bool = Field(True, description="keep the replay in each checkpoint, so `--resume` learns "
                                    "from the same experience (False: smaller checkpoints; a resumed run refills it)")
    randomization: Randomization = Randomization()
    initial_gap_m: GapM = 20.0
    warm_start: WarmStartSection = WarmStartSection()
    validate_every: int = Field(0, ge=0, description="episodes between validations; the best policy is kept (0: last)")
    validation: ValidationSection = ValidationSection()
    policy: PolicySection = PolicySection()


class CampaignDriver(_Strict):
    name: DriverName
    initial_gap_m: GapM


Range = tuple[float, float]


def _ordered(obj: _Strict, names: tuple[str, ...]) -> None:
    for name in names:
        lo, hi = getattr(obj, name)
        if lo > hi:
            raise ValueError(f"{name}: lower bound {lo} above upper bound {hi}")


class LeadEventMix(_Strict):
    """What may happen to the lead in a randomized scenario, each with its probability."""

    emergency_brake: float = Field(0.5, ge=0, le=1, description="probability of an emergency stop of the lead")
    brake_decel_mps2: Range = Field((2.0, 8.0), description="its deceleration, uniform [m/s²]")
    brake_at_closest: float = Field(0.5, ge=0, le=1, description="share of the stops triggered where the truck "
                                    "follows closest (time headway below headway_s) instead of at a random time")
    headway_s: Range = (0.8, 2.0)
    cut_in: float = Field(0.15, ge=0, le=1, description="probability of a vehicle cutting in")
    cut_in_gap_m: Range = (5.0, 30.0)
    stop_and_go: float = Field(0.15, ge=0, le=1, description="probability of stop-and-go waves")
    wave_period_s: Range = (10.0, 40.0)
    wave_depth: Range = (0.3, 1.0)

    @model_validator(mode="after")
    def _ranges(self) -> LeadEventMix:
        _ordered(self, ("brake_decel_mps2", "headway_s", "cut_in_gap_m", "wave_period_s", "wave_depth"))
        return self


class RandomizedCampaign(_Strict):
    """Scenarios sampled from distributions instead of a grid (pipelines/campaign.py): each one a
    window of a campaign cycle, starting at a standstill, driven by every campaign controller (the RL
    ones with the seeds in turn). Every episode's sampled parameters are in its record."""

    scenarios: int = Field(ge=1, le=1_000_000)
    seed: int = Field(0, ge=0)
    window_s: float | None = Field(60.0, gt=5, description="episode length; None: from the start to the cycle's end")
    mass_kg: Range = (5000.0, 10000.0)
    grade_rad: Range = (-0.06, 0.06)
    initial_gap_m: Range = (5.0, 80.0)
    drivers: tuple[str, ...] = Field(("conscientious", "distracted"), min_length=1)
    tau_s: Range = (1.0, 2.5)
    a_max_mps2: Range = (0.8, 1.5)
    lead_noise_mps: Range = (0.0, 1.0)
    events: LeadEventMix = LeadEventMix()
    unfiltered_share: float = Field(0.0, ge=0, le=1, description="share of the scenarios also driven without the "
                                    "filter (baseline_ecbf -> baseline_dwell, rl_ecbf -> rl), to show what it prevents")

    @model_validator(mode="after")
    def _ranges(self) -> RandomizedCampaign:
        _ordered(self, ("mass_kg", "grade_rad", "initial_gap_m", "tau_s", "a_max_mps2", "lead_noise_mps"))
        return self


BUILT_IN_CONTROLLERS = ("baseline", "baseline_dwell", "baseline_ecbf", "baseline_tuned_ecbf", "rl_ecbf", "rl",
                        "sb3_ecbf", "sb3_residual_ecbf")
FMU_CONTROLLER = "fmu:"  # fmu:<path>: an exported assistant FMU (`ecoassist export-controller`), filtering itself


def _controller_name(name: str) -> str:
    if name in BUILT_IN_CONTROLLERS or (name.startswith(FMU_CONTROLLER) and len(name) > len(FMU_CONTROLLER)):
        return name
    raise ValueError(f"unknown controller {name!r}: one of {', '.join(BUILT_IN_CONTROLLERS)}, or fmu:<path> of an "
                     "exported assistant FMU")


ControllerName = Annotated[str, AfterValidator(_controller_name)]


class CampaignSection(_Strict):
    cycles: list[CycleName] = Field(default_factory=lambda: ["artemis_urban"], min_length=1)
    masses_kg: list[MassKg] = Field(default_factory=lambda: [DEFAULT_MASS_KG], min_length=1)
    grades_rad: list[GradeRad] = Field(default_factory=lambda: [0.0], min_length=1)
    drivers: list[CampaignDriver] = Field(
        default_factory=lambda: [
            CampaignDriver(name="conscientious", initial_gap_m=20.0),
            CampaignDriver(name="distracted", initial_gap_m=350.0),
        ],
        min_length=1,
    )
    controllers: list[ControllerName] = Field(
        default_factory=lambda: ["baseline", "baseline_dwell", "baseline_ecbf", "rl_ecbf", "rl"], min_length=1,
        description="baseline_tuned_ecbf: the dwell chosen on the validation episodes (`ecoassist tune-baseline`), "
        "behind the ECBF; sb3_ecbf, sb3_residual_ecbf: the stable-baselines3 SAC peer (`train --agent sb3-sac`, on "
        "the paper's action or the residual one) behind the ECBF; fmu:<path>: an exported assistant FMU, with its "
        "own ECBF",
    )
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    sb3_seeds: list[int] | None = Field(None, min_length=1, description="seeds of sb3_ecbf and sb3_residual_ecbf "
                                        "(policies/sb3_sac[_residual]_seed<k>.pt); default: the campaign's seeds")
    baseline_dwell_s: float | None = Field(
        None, ge=0, le=20, description="minimum dwell of the anti-chatter baseline (baseline_dwell, baseline_ecbf); "
        "default max(2 s, 2 x shift time). baseline_tuned_ecbf's dwell is chosen on the validation episodes instead"
    )
    workers: int = Field(2, ge=1, le=64)
    randomized: RandomizedCampaign | None = Field(None, description="sampled scenarios instead of the grid of "
                                                  "cycles x masses x grades x drivers")
    allow_other_plant: bool = Field(False, description="evaluate policies trained on another plant (their "
                                    "fingerprint differs) instead of refusing them")
    traces: Literal["all", "failures"] = Field("all", description="write every episode's trace, or only those that "
                                               "collide, brake infeasibly or fail (any one is re-created by "
                                               "`evaluate --only KEY`)")


def _resolve_cycles(raw: dict, path: Path) -> dict:
    """A campaign mapping with its cycle files resolved from its file's directory, not from wherever
    the command runs (before validation, which loads them)."""
    from ecoassist.world.cycles import NAMED_CYCLES

    base = path.parent.absolute()

    def resolve(c: object) -> object:
        if not isinstance(c, str):
            return c
        p = Path(c).expanduser()
        is_file = p.suffix or len(p.parts) > 1  # a bare word is a cycle name, looked up as such
        return c if c in NAMED_CYCLES or p.is_absolute() or not is_file else str(base / p)

    cycles = raw.get("cycles")
    return {**raw, "cycles": [resolve(c) for c in cycles]} if isinstance(cycles, list) else raw


class ExperimentConfig(_Strict):
    name: str = "paper"
    description: str = ""
    shipped_policies: str | None = Field(None, description="the shipped policy set `ecoassist run` evaluates "
                                         "(pipelines/policies/<this>); default: the config's name")
    plant: PlantSection = PlantSection()
    reward: RewardConfig = RewardConfig()
    ecbf: EcbfSection = EcbfSection()
    agent: Annotated[dict[str, Any], validated_as(_mpo_config)] = Field(
        default_factory=dict, description="MPO hyperparameters (MPOConfig fields)")
    training: TrainingSection = TrainingSection()
    campaign: CampaignSection = CampaignSection()

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()


def load_experiment(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    if not path.suffix and not path.exists():
        named = CONFIG_DIR / f"{path}.yaml"
        if not named.exists():
            available = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.yaml")))
            raise ConfigError(f"unknown config {str(path)!r}; available: {available} (or a YAML path)")
        path = named
    raw = _with_base(load_yaml_mapping(path, "config", ConfigError), path, ())
    if isinstance(raw.get("campaign"), dict):
        raw = {**raw, "campaign": _resolve_cycles(raw["campaign"], path)}
    return validate(ExperimentConfig, raw, path, ConfigError)


def _with_base(raw: dict, path: Path, seen: tuple[Path, ...]) -> dict:
    """`extends: <config>` (a name in pipelines/configs or a path beside this file): that config's
    mapping with this one's sections merged over it, key by key; lists and values replace."""
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ConfigError(f"{path}: extends: expected a config name or path, got {base!r}")
    p = Path(base)
    p = p if p.suffix else CONFIG_DIR / f"{base}.yaml"
    p = p if p.is_absolute() or not (path.parent / p).exists() else path.parent / p
    if p.resolve() in seen or p.resolve() == path.resolve():
        raise ConfigError(f"{path}: extends: {base} extends itself (a cycle)")
    if not p.exists():
        raise ConfigError(f"{path}: extends: no config {base!r} ({p} not found)")
    return _merged(_with_base(load_yaml_mapping(p, "config", ConfigError), p, (*seen, path.resolve())), raw)


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_campaign(path: str | Path) -> CampaignSection:
    path = Path(path)
    raw = load_yaml_mapping(path, "campaign", ConfigError)
    if not raw:
        raise ConfigError(f"{path}: empty campaign")
    from ecoassist.pipelines.campaign import check_campaign

    campaign = validate(CampaignSection, _resolve_cycles(raw, path), path, ConfigError)
    check_campaign(campaign, str(path))
    return campaign


def dump_config(cfg: ExperimentConfig) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
