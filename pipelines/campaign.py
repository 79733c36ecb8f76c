"""A campaign's episodes (cycles x masses x grades x drivers x controllers x seeds), their keys, and
the check that every one of them can be built before anything runs."""

from __future__ import annotations

import itertools
import json
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ecoassist.errors import ConfigError
from ecoassist.pipelines.config import FMU_CONTROLLER, CampaignSection
from ecoassist.world.trace import EpisodeId

# the stable-baselines3 SAC peers (pipelines/train_sb3.py), with their own seeds: controller -> the stem
# of their files (policies/<stem><k>.pt, train/<stem><k>/), on the paper's action and on the residual one
PEERS = {"sb3_ecbf": "sb3_sac_seed", "sb3_residual_ecbf": "sb3_sac_residual_seed"}
PEER_ACTION = {"sb3_ecbf": "plain", "sb3_residual_ecbf": "residual"}
PEER_OF_ACTION = {a: c for c, a in PEER_ACTION.items()}
RL_CONTROLLERS = ("rl_ecbf", "rl", *PEERS)


def controller_seeds(campaign: CampaignSection, controller: str) -> list[int]:
    """The seeds a controller is driven with: a trained one's all, a deterministic baseline's the first."""
    if controller in PEERS:
        return list(campaign.sb3_seeds or campaign.seeds)
    return list(campaign.seeds) if controller in RL_CONTROLLERS else list(campaign.seeds[:1])


UNFILTERED_TWIN = {"baseline_ecbf": "baseline_dwell", "rl_ecbf": "rl"}


@dataclass(frozen=True)
class EpisodeSpec(EpisodeId):
    """An episode to drive: its identity and the sampled scenario fields of a randomized campaign."""

    scenario: str = ""  # JSON of further ScenarioConfig fields (a randomized campaign's sample), "" for none

    @property
    def extras(self) -> dict:
        return json.loads(self.scenario) if self.scenario else {}

    def record(self) -> dict:
        """The spec as an episode record holds it (the sampled scenario as a mapping)."""
        return {**asdict(self), "scenario": self.extras}


def expand(campaign: CampaignSection) -> list[EpisodeSpec]:
    """All episodes of a campaign; deterministic controllers (the baselines) run once, not per seed."""
    if campaign.randomized is not None:
        return sample_episodes(campaign)
    out = []
    for cyc, m, g, d, c in itertools.product(campaign.cycles, campaign.masses_kg, campaign.grades_rad,
                                             campaign.drivers, campaign.controllers):
        out += [EpisodeSpec(cyc, m, g, d.name, d.initial_gap_m, c, s) for s in controller_seeds(campaign, c)]
    if not out:
        raise ConfigError("the campaign has no episodes")
    return out


def scenario_of(ep: EpisodeSpec, step_s: float):
    """The ScenarioConfig an episode drives (its grid values, then its sampled extras)."""
    from ecoassist.world.driver import driver_preset
    from ecoassist.world.scenario import scenario

    extras = ep.extras
    driver = driver_preset(ep.driver, **extras.pop("driver_params", {}))
    return scenario(ep.driver, cycle=ep.cycle, step_s=step_s, mass_kg=ep.mass_kg, grade_rad=ep.grade_rad,
                    initial_gap_m=ep.initial_gap_m, seed=ep.seed, **extras).model_copy(update={"driver": driver})


def check_campaign(campaign: CampaignSection, file: str = "campaign", prefix: str = "") -> list[EpisodeSpec]:
    """The campaign's episodes, after checking what every worker would build from them before it
    drives: each cycle loads, each mass, grade, driver and gap makes a scenario, and no two episodes
    share a key (their records and traces would overwrite each other)."""
    from ecoassist.world.cycles import load_cycle
    from ecoassist.world.scenario import scenario

    def check(key: str, build: Callable[[], object]) -> None:
        try:
            build()
        except ConfigError as exc:
            raise ConfigError(f"{file}: {prefix}{key}: {str(exc).removeprefix('scenario: ')}") from None

    names: dict[str, str] = {}
    for i, c in enumerate(campaign.cycles):
        check(f"cycles[{i}]", lambda c=c: load_cycle(c))
        name = Path(c).stem
        if name in names and names[name] != c:
            raise ConfigError(f"{file}: {prefix}cycles[{i}]: {c} and {names[name]} have the same name {name!r} "
                              "(episodes and report rows are keyed by it); rename one of the files")
        names[name] = c
    for i, m in enumerate(campaign.masses_kg):
        check(f"masses_kg[{i}]", lambda m=m: scenario(mass_kg=m))
    for i, g in enumerate(campaign.grades_rad):
        check(f"grades_rad[{i}]", lambda g=g: scenario(grade_rad=g))
    for i, d in enumerate(campaign.drivers):
        check(f"drivers[{i}]", lambda d=d: scenario(d.name, initial_gap_m=d.initial_gap_m))
    for i, c in enumerate(campaign.controllers):
        if c.startswith(FMU_CONTROLLER) and not Path(c[len(FMU_CONTROLLER):]).is_file():
            raise ConfigError(f"{file}: {prefix}controllers[{i}]: {c[len(FMU_CONTROLLER):]}: no such assistant FMU "
                              "(write one with `ecoassist export-controller`)")
    episodes = expand(campaign)
    if campaign.randomized is not None:  # each sampled scenario once (its controllers share it)
        for ep in {e.index: e for e in episodes}.values():
            check(f"randomized: scenario {ep.index}", lambda ep=ep: scenario_of(ep, 0.1))
    dup = [k for k, n in Counter(e.key for e in episodes).items() if n > 1]
    if dup:
        raise ConfigError(f"{file}: {prefix.rstrip('.') or 'campaign'}: two episodes would have the key {dup[0]!r} "
                          "(an entry listed twice, or values equal to 6 significant digits); make the entries distinct")
    return episodes


def _standstill_starts(cycle: str, window_s: float | None) -> np.ndarray:
    """Times (s, on 1 s) where the cycle stands still and, where possible, a whole window remains."""
    from ecoassist.world.cycles import load_cycle

    c = load_cycle(cycle).resample(1.0)
    t, v = np.arange(len(c.speed_mps)), c.speed_mps
    stands = t[(v <= 0.0) & (t < t[-1])]
    if window_s is not None:
        whole = stands[stands <= t[-1] - window_s]
        stands = whole if len(whole) else stands[:1]
    return stands if len(stands) else np.array([0])


def sample_episodes(campaign: CampaignSection) -> list[EpisodeSpec]:
    """The episodes of a randomized campaign: `scenarios` samples (seeded), each driven by every
    controller (RL ones with the campaign's seeds in turn), a share also by the unfiltered twins."""
    r = campaign.randomized
    assert r is not None
    rng = np.random.default_rng(r.seed)
    u = lambda lo_hi: float(rng.uniform(*lo_hi))  # noqa: E731
    starts = {c: _standstill_starts(c, r.window_s) for c in campaign.cycles}
    ev = r.events
    out: list[EpisodeSpec] = []
    for i in range(r.scenarios):
        cycle = campaign.cycles[int(rng.integers(len(campaign.cycles)))]
        start = float(rng.choice(starts[cycle]))
        window = r.window_s
        extras: dict = {"start_s": start, "end_s": window, "lead_noise_mps": u(r.lead_noise_mps),
                        "driver_params": {"tau_s": u(r.tau_s), "a_max_mps2": u(r.a_max_mps2)}}
        span = window if window is not None else 300.0
        if rng.uniform() < ev.emergency_brake:
            brake = {"decel_mps2": u(ev.brake_decel_mps2)}
            if rng.uniform() < ev.brake_at_closest:
                brake |= {"time_s": 5.0, "headway_s": u(ev.headway_s)}
            else:
                brake |= {"time_s": u((5.0, max(5.0, span - 25.0)))}
            extras["lead_brakes"] = [brake]
        if rng.uniform() < ev.cut_in:
            extras["cut_ins"] = [{"time_s": u((5.0, max(5.0, span - 20.0))), "gap_m": u(ev.cut_in_gap_m)}]
        if rng.uniform() < ev.stop_and_go:
            period = u(ev.wave_period_s)
            extras["stop_and_go"] = [{"time_s": u((0.0, span / 2)), "period_s": period, "depth": u(ev.wave_depth),
                                      "waves": int(rng.integers(1, 4))}]
        driver = r.drivers[int(rng.integers(len(r.drivers)))]
        base = (cycle, u(r.mass_kg), u(r.grade_rad), driver, u(r.initial_gap_m))
        unfiltered = rng.uniform() < r.unfiltered_share
        controllers = list(campaign.controllers) + ([UNFILTERED_TWIN[c] for c in campaign.controllers
                                                     if c in UNFILTERED_TWIN] if unfiltered else [])
        sample = json.dumps(extras, sort_keys=True)
        out += [EpisodeSpec(*base, c, (s := controller_seeds(campaign, c))[i % len(s)], index=i, scenario=sample)
                for c in dict.fromkeys(controllers)]
    return out
