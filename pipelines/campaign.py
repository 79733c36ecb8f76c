"""A campaign's episodes (cycles x masses x grades x drivers x controllers x seeds), their keys, and
the check that every one of them can be built before anything runs."""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ecoassist.errors import ConfigError
from pipelines.config import CampaignSection

RL_CONTROLLERS = ("rl_ecbf", "rl")


@dataclass(frozen=True)
class EpisodeSpec:
    cycle: str
    mass_kg: float
    grade_rad: float
    driver: str
    initial_gap_m: float
    controller: str
    seed: int

    @property
    def key(self) -> str:
        return (f"{Path(self.cycle).stem}_m{self.mass_kg:g}_g{self.grade_rad:g}_{self.driver}_gap{self.initial_gap_m:g}"
                f"_{self.controller}_s{self.seed}")


def expand(campaign: CampaignSection) -> list[EpisodeSpec]:
    """All episodes of a campaign; deterministic controllers (the baselines) run once, not per seed."""
    out = []
    for cyc, m, g, d, c in itertools.product(campaign.cycles, campaign.masses_kg, campaign.grades_rad,
                                             campaign.drivers, campaign.controllers):
        seeds = campaign.seeds if c in RL_CONTROLLERS else campaign.seeds[:1]
        out += [EpisodeSpec(cyc, m, g, d.name, d.initial_gap_m, c, s) for s in seeds]
    if not out:
        raise ConfigError("the campaign has no episodes")
    return out


def check_campaign(campaign: CampaignSection, file: str = "campaign", prefix: str = "") -> list[EpisodeSpec]:
    """The campaign's episodes, after checking what every worker would build from them before it
    drives: each cycle loads, each mass, grade, driver and gap makes a scenario, and no two episodes
    share a key (their records and traces would overwrite each other)."""
    from ecoassist.cycles import load_cycle
    from ecoassist.scenario import scenario

    def check(key: str, build: Callable[[], object]) -> None:
        try:
            build()
        except ConfigError as exc:
            raise ConfigError(f"{file}: {prefix}{key}: {str(exc).removeprefix('scenario: ')}") from None

    names: dict[str, str] = {}
    for i, c in enumerate(campaign.cycles):
        check(f"cycles.{i}", lambda c=c: load_cycle(c))
        name = Path(c).stem
        if name in names and names[name] != c:
            raise ConfigError(f"{file}: {prefix}cycles.{i}: {c} and {names[name]} have the same name {name!r} "
                              "(episodes and report rows are keyed by it); rename one of the files")
        names[name] = c
    for i, m in enumerate(campaign.masses_kg):
        check(f"masses_kg.{i}", lambda m=m: scenario(mass_kg=m))
    for i, g in enumerate(campaign.grades_rad):
        check(f"grades_rad.{i}", lambda g=g: scenario(grade_rad=g))
    for i, d in enumerate(campaign.drivers):
        check(f"drivers.{i}", lambda d=d: scenario(d.name, initial_gap_m=d.initial_gap_m))
    episodes = expand(campaign)
    dup = [k for k, n in Counter(e.key for e in episodes).items() if n > 1]
    if dup:
        raise ConfigError(f"{file}: {prefix.rstrip('.') or 'campaign'}: two episodes would have the key {dup[0]!r} "
                          "(an entry listed twice, or values equal to 6 significant digits); make the entries distinct")
    return episodes
