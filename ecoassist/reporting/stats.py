"""Grouping evaluation episodes into comparable conditions and summarising a metric over seeds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecoassist.reporting.data import Episode, RunData
from ecoassist.reporting.fmt import gnum, num

Condition = tuple[str, float, float, float]  # (cycle name, mass_kg, grade_rad, initial_gap_m)


@dataclass(frozen=True)
class Stat:
    """A metric over the seeds of one controller in one condition; `errors` counts episodes that failed."""

    values: tuple[float, ...]
    errors: int

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return float(np.mean(self.values)) if self.values else math.nan

    @property
    def std(self) -> float:
        # sample std over seeds; undefined for a single episode
        return float(np.std(self.values, ddof=1)) if self.n > 1 else math.nan

    def text(self, digits: int = 4) -> str:
        if not self.values:
            return "ERROR" if self.errors else "MISSING"
        s = num(self.mean, digits)
        if self.n > 1:
            s += f" ± {num(self.std, 3)}"
        return s


def stat(run: RunData, controller: str, driver: str, condition: Condition, metric: str) -> Stat:
    eps = run.select(controller=controller, driver=driver, condition=condition)
    return Stat(tuple(e.metric(metric) for e in eps if e.ok), sum(not e.ok for e in eps))


def conditions(run: RunData, driver: str) -> list[Condition]:
    """The driver's conditions in campaign order (first appearance in the results)."""
    return list(dict.fromkeys(e.condition for e in run.episodes if e.driver == driver))


def condition_label(c: Condition) -> str:
    cycle, mass, grade, gap = c
    return f"{cycle}, {gnum(mass)} kg, grade {gnum(grade)} rad, initial gap {gnum(gap)} m"


def _first(x: object) -> float | None:
    if isinstance(x, list) and x:
        try:
            return float(x[0])
        except (TypeError, ValueError):
            return None
    return None


def is_paper_cycle(cycle_name: str) -> bool:
    name = cycle_name.lower()
    return "artemis" in name and "urban" in name


def pick_condition(run: RunData, driver: str) -> Condition | None:
    """The paper's setting for a driver: ARTEMIS Urban, the campaign's first mass and grade (see
    `pick_note` for what a caption says when the campaign lacks it)."""
    cands = conditions(run, driver)
    if not cands:
        return None
    pref_mass = _first(run.cfg("campaign", "masses_kg"))
    pref_grade = _first(run.cfg("campaign", "grades_rad"))

    def score(c: Condition) -> tuple[int, int, int]:
        name = c[0].lower()
        return (0 if is_paper_cycle(name) else 1,
                0 if pref_mass is None or math.isclose(c[1], pref_mass) else 1,
                0 if pref_grade is None or math.isclose(c[2], pref_grade, abs_tol=1e-12) else 1)

    return min(cands, key=score)  # min is stable: the first of equally good candidates


def pick_note(run: RunData, driver: str, condition: Condition) -> str:
    """Why a figure or table shows `condition`, so that a campaign without the paper's condition is not
    silently represented by its first one."""
    n = len(conditions(run, driver))
    if is_paper_cycle(condition[0]):
        return f"the paper's cycle (1 of {n} {driver}-driver condition(s) evaluated)" if n > 1 else ""
    return (f"the campaign has no ARTEMIS Urban condition: shown is the first of its {n} {driver}-driver "
            "condition(s); the condition table gives them all") if n > 1 else ""


def first_ok(run: RunData, controller: str, driver: str, condition: Condition) -> Episode | None:
    """The episode to show for a controller (the paper's figures show one run): of the seeds that
    finished, the one whose policy had the best validation reward in training (selection on the
    training cycle, never on these results), else the lowest seed."""
    eps = [e for e in run.select(controller=controller, driver=driver, condition=condition) if e.ok]
    validation = {s.seed: s.kept["reward_mean"] if s.kept else -math.inf for s in run.train}
    eps.sort(key=lambda e: (-validation.get(e.seed, -math.inf), e.seed))
    return eps[0] if eps else None


def pct_change(new: float, ref: float) -> float:
    return (new - ref) / ref * 100.0 if math.isfinite(new) and math.isfinite(ref) and ref != 0 else math.nan
