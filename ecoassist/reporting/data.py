"""Loading a run directory for the report. Every file is optional: what is absent or unreadable becomes
`None` (or empty) plus a line in `RunData.problems`, so that a partial run still gives a report."""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ecoassist.bound.front import tier_b_path
from ecoassist.safety.design import PAPER_ECBF
from ecoassist.world.trace import EpisodeId, Trace, cell_value, read_trace

CONTROLLERS = ("baseline", "baseline_dwell", "baseline_ecbf", "baseline_tuned_ecbf", "rl_ecbf", "sb3_ecbf",
               "sb3_residual_ecbf", "rl")
FILTERED = ("baseline_ecbf", "baseline_tuned_ecbf", "rl_ecbf", "sb3_ecbf", "sb3_residual_ecbf")
# the SB3 peers' training directories (train/<stem><k>/, pipelines/campaign.py PEERS) -> their controller
PEER_STEMS = {"sb3_sac_seed": "sb3_ecbf", "sb3_sac_residual_seed": "sb3_residual_ecbf"}
UNFILTERED = ("baseline", "baseline_dwell", "rl")
CONTROLLER_LABELS = {
    "baseline": "baseline (IDM only, literal)",
    "baseline_dwell": "baseline_dwell (2 s dwell)",
    "baseline_ecbf": "baseline_ecbf (dwell + ECBF)",
    "baseline_tuned_ecbf": "baseline_tuned_ecbf (dwell tuned on validation + ECBF)",
    "rl_ecbf": "rl_ecbf (MPO + ECBF)",
    "sb3_ecbf": "sb3_ecbf (stable-baselines3 SAC from scratch + ECBF, the peer)",
    "sb3_residual_ecbf": "sb3_residual_ecbf (stable-baselines3 SAC on the residual action + ECBF)",
    "rl": "rl (MPO, no filter)",
}


@dataclass(frozen=True, kw_only=True)
class Episode(EpisodeId):
    """One evaluation record of `eval/episodes.jsonl` (the last line of a key wins): the episode's
    identity and what its run left."""

    status: str
    error: str | None
    metrics: dict[str, float]
    trace: str | None
    wall_s: float
    scenario: dict[str, Any] = field(default_factory=dict, compare=False)  # its sampled extras
    events: tuple[dict[str, Any], ...] = field(default=(), compare=False)  # lead events the world triggered

    @property
    def ok(self) -> bool:
        return self.status == "ok" and bool(self.metrics)

    @property
    def condition(self) -> tuple[str, float, float, float]:
        """What makes two episodes comparable, apart from driver, controller and seed."""
        return (self.cycle_name, self.mass_kg, self.grade_rad, self.initial_gap_m)

    def metric(self, name: str) -> float:
        return self.metrics.get(name, math.nan) if self.metrics else math.nan

    @property
    def collided(self) -> bool:
        return self.ok and (self.metric("collisions") > 0 or self.metric("z_min") <= 0.0)


@dataclass
class TrainSeed:
    seed: int
    episodes: dict[str, np.ndarray] | None  # columns of episodes.csv
    summary: dict[str, Any] | None

    @property
    def n_episodes(self) -> int:
        if self.episodes is not None and "episode" in self.episodes:
            return int(len(self.episodes["episode"]))
        return int((self.summary or {}).get("episodes", 0))

    @property
    def validation(self) -> list[dict[str, Any]]:
        """The model-selection checks of training (FTP-75), each with env_steps and reward_mean."""
        return [v for v in (self.summary or {}).get("validation") or [] if "env_steps" in v and "reward_mean" in v]

    @property
    def kept(self) -> dict[str, Any] | None:
        """The check whose policy was kept (the best so far, so the last one marked)."""
        kept = [v for v in self.validation if v.get("kept")]
        return kept[-1] if kept else None


@dataclass
class RunData:
    run_dir: Path
    config: dict[str, Any] | None = None
    manifest: dict[str, Any] | None = None
    fmu_check: dict[str, Any] | None = None
    backtoback: dict[str, Any] | None = None
    feasibility: dict[str, Any] | None = None
    feasibility_png: bytes | None = None
    foreign: dict[str, Any] | None = None  # plant/foreign.json: only for a foreign (OEM) FMU
    identification_png: bytes | None = None
    baseline_tuning: dict[str, Any] | None = None  # baseline_tuning.json: the dwell sweep on validation episodes
    ablation: dict[str, Any] | None = None  # ablation.json: the training recipe's ablation (`ecoassist results`)
    bound: list[dict[str, Any]] = field(default_factory=list)  # bound/*.json: `ecoassist bound` results
    exports: list[dict[str, Any]] = field(default_factory=list)  # exports/*.json: `ecoassist export-controller`
    train: list[TrainSeed] = field(default_factory=list)
    peer_train: list[tuple[str, TrainSeed]] = field(default_factory=list)  # the SB3 peers': (controller, seed)
    episodes: list[Episode] = field(default_factory=list)
    torn_lines: int = 0
    problems: list[str] = field(default_factory=list)  # what could not be read, for the report
    inputs: list[tuple[str, str]] = field(default_factory=list)  # (relative path, found/missing/unreadable)
    _traces: dict[str, Trace | None] = field(default_factory=dict, repr=False)
    _index: tuple[tuple[int, int], dict[tuple, list[Episode]]] | None = field(default=None, repr=False)
    _randomized: tuple[tuple[int, int], bool] | None = field(default=None, repr=False)

    # -- derived ----------------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return _name(self.manifest, self.run_dir)

    @property
    def config_name(self) -> str | None:
        name = (self.config or {}).get("name") or (self.manifest or {}).get("config_name")
        return str(name) if name else None

    def cfg(self, *keys: str, default: Any = None) -> Any:
        node: Any = self.config or {}
        for k in keys:
            if not isinstance(node, dict) or k not in node:
                return default
            node = node[k]
        return node

    @property
    def z0_m(self) -> float:
        try:
            return float(self.cfg("ecbf", "z0_m", default=PAPER_ECBF.z0_m))
        except (TypeError, ValueError):
            return PAPER_ECBF.z0_m

    @property
    def foreign_plant(self) -> bool:
        """The run's plant is a foreign FMU (its record, or a config naming one), not the built-in truck."""
        return bool(self.foreign) or bool(self.cfg("plant", "fmu"))

    @property
    def parameter_set(self) -> str | None:
        """The built-in truck's parameter set; None on a foreign FMU (whose config still carries the default)."""
        if self.foreign_plant:
            return None
        p = (self.manifest or {}).get("parameter_set") or self.cfg("plant", "params")
        return str(p) if p else None

    @property
    def randomized(self) -> bool:
        """A randomized campaign (sampled scenarios, each its own condition) rather than a grid."""
        stamp = (id(self.episodes), len(self.episodes))
        if self._randomized is None or self._randomized[0] != stamp:
            self._randomized = (stamp, bool(self.cfg("campaign", "randomized"))
                                or any(e.index is not None for e in self.episodes))
        return self._randomized[1]

    def select(self, *, controller: str | None = None, driver: str | None = None,
               condition: tuple | None = None) -> list[Episode]:
        if controller is not None and driver is not None and condition is not None:
            stamp = (id(self.episodes), len(self.episodes))  # rebuilt when the episodes change
            if self._index is None or self._index[0] != stamp:
                index: dict[tuple, list[Episode]] = {}
                for e in self.episodes:
                    index.setdefault((e.controller, e.driver, e.condition), []).append(e)
                self._index = (stamp, index)
            return list(self._index[1].get((controller, driver, condition), ()))
        return [e for e in self.episodes
                if (controller is None or e.controller == controller)
                and (driver is None or e.driver == driver)
                and (condition is None or e.condition == condition)]

    def trace(self, ep: Episode) -> Trace | None:
        """The episode's trace, read once; None when absent or unreadable (noted in `problems`)."""
        if not ep.trace:
            return None
        if ep.trace not in self._traces:
            path = self.run_dir / "eval" / ep.trace
            try:
                tr = read_trace(path)
                self._traces[ep.trace] = tr if tr and "time_s" in tr and len(tr["time_s"]) else None
                if self._traces[ep.trace] is None:
                    self.problems.append(f"eval/{ep.trace}: empty or without a time_s column")
            except (OSError, ValueError, csv.Error) as exc:
                self.problems.append(f"eval/{ep.trace}: {getattr(exc, 'strerror', None) or exc}")
                self._traces[ep.trace] = None
        return self._traces[ep.trace]


# -- readers --------------------------------------------------------------------------------------------

def numeric(cols: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    """A column as floats; NaN where it is absent or text."""
    col = cols.get(name)
    if col is None or col.dtype == object or len(col) != n:
        return np.full(n, np.nan)
    return col.astype(float)


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    """CSV to numeric columns (True/False as 1/0, text as NaN, except columns that are all text).
    Rows with the wrong field count (a torn last line) are skipped."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        raw = [r[j] for r in body]
        vals = np.array([cell_value(s) for s in raw], dtype=float)
        if raw and np.isnan(vals).all() and not all(s.lower() in ("nan", "") for s in raw):
            out[name] = np.array(raw, dtype=object)  # a text column such as `driver`
        else:
            out[name] = vals
    return out


def chosen_dwell_row(tuning: dict[str, Any] | None) -> dict[str, Any] | None:
    """The row of the chosen dwell in a dwell sweep (baseline_tuning.json), if there is one."""
    t = tuning or {}
    chosen = t.get("chosen_dwell_s")
    if not isinstance(chosen, int | float):
        return None
    rows = [r for r in t.get("rows", []) if isinstance(r.get("dwell_s"), int | float)
            and math.isclose(r["dwell_s"], chosen)]
    return rows[0] if rows else None


def _num(x: Any, default: float = math.nan) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return default


def _episode(rec: dict[str, Any]) -> Episode:
    metrics = rec.get("metrics")
    m = {str(k): _num(v) for k, v in metrics.items()} if isinstance(metrics, dict) else {}
    status = str(rec.get("status") or "error")
    err = rec.get("error")
    if status == "ok" and not m:
        status, err = "error", "recorded as ok, but without metrics"
    return Episode(
        cycle=str(rec.get("cycle", "?")), mass_kg=_num(rec.get("mass_kg")),
        grade_rad=_num(rec.get("grade_rad")), driver=str(rec.get("driver", "?")),
        initial_gap_m=_num(rec.get("initial_gap_m")), controller=str(rec.get("controller", "?")),
        seed=int(_num(rec.get("seed"), 0)), status=status,
        error=str(err) if err is not None else (None if status == "ok" else "no error message recorded"),
        metrics=m, trace=rec.get("trace") if isinstance(rec.get("trace"), str) else None,
        wall_s=_num(rec.get("wall_s")),
        index=int(rec["index"]) if isinstance(rec.get("index"), int) else None,
        scenario=rec["scenario"] if isinstance(rec.get("scenario"), dict) else {},
        events=tuple(e for e in rec.get("events") or () if isinstance(e, dict)) if isinstance(
            rec.get("events"), list) else (),
    )


def read_episodes(path: Path) -> tuple[list[Episode], int]:
    """Records in first-seen order of their key, the last record of a key winning; lines that do not
    parse (a torn last line of an interrupted campaign) are counted and skipped."""
    out: dict[str, Episode] = {}
    bad = 0
    for line in Path(path).read_text(errors="replace").splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            ep = _episode(rec)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError):
            bad += 1
            continue
        out[ep.key] = ep
    return list(out.values()), bad


def _seed_of(path: Path, prefix: str = "seed") -> int | None:
    m = re.fullmatch(rf"{prefix}(\d+)", path.name)
    return int(m.group(1)) if m else None


def _name(manifest: dict[str, Any] | None, run_dir: Path) -> str:
    run = (manifest or {}).get("run")
    return str(run) if isinstance(run, str) and run else run_dir.resolve().name


def run_name(run_dir: Path) -> str:
    """The run's name (manifest `run`, else the directory name), without loading the rest."""
    try:
        manifest = json.loads((Path(run_dir) / "manifest.json").read_text())
    except (OSError, ValueError):
        manifest = None
    return _name(manifest if isinstance(manifest, dict) else None, Path(run_dir))


def load_run(run_dir: Path) -> RunData:
    run_dir = Path(run_dir)
    run = RunData(run_dir=run_dir)

    def read(rel: str, parse):
        path = run_dir / rel
        if not path.exists():
            run.inputs.append((rel, "missing"))
            return None
        try:
            value = parse(path)
        except (OSError, ValueError, yaml.YAMLError, csv.Error) as exc:
            run.inputs.append((rel, "unreadable"))
            run.problems.append(f"{rel}: {type(exc).__name__}: {exc}")
            return None
        run.inputs.append((rel, "found"))
        return value

    def json_dict(path: Path) -> dict[str, Any]:
        obj = json.loads(path.read_text())
        if not isinstance(obj, dict):
            raise ValueError("expected a JSON object")
        return obj

    def tier_b_dict(path: Path) -> dict[str, Any]:
        """A Tier B result: what the report reads of it (the figure and R11) present, or one clear error."""
        obj = json_dict(path)
        for key in ("relaxed", "rounded_fmu"):  # "relaxed" is null where no relaxed solve converged
            if key not in obj or not isinstance(obj[key], dict | None) or (key == "rounded_fmu" and obj[key] is None):
                raise ValueError(f"not a Tier B result: no {key!r} object")
        if not all(isinstance(c, dict) and "kind" in c and "way_pct" in c for c in obj.get("controllers") or []):
            raise ValueError("not a Tier B result: a controller without 'kind' and 'way_pct'")
        return obj

    def yaml_dict(path: Path) -> dict[str, Any]:
        obj = yaml.safe_load(path.read_text())
        if not isinstance(obj, dict):
            raise ValueError("expected a YAML mapping")
        return obj

    run.config = read("config.yaml", yaml_dict)
    run.manifest = read("manifest.json", json_dict)
    run.fmu_check = read("fmu_check.json", json_dict)
    run.backtoback = read("ecbf/backtoback.json", json_dict)
    run.feasibility = read("ecbf/feasibility.json", json_dict)
    run.feasibility_png = read("ecbf/feasibility.png", lambda p: p.read_bytes())
    if (run_dir / "plant" / "foreign.json").exists():  # the built-in truck has no such section
        run.foreign = read("plant/foreign.json", json_dict)
        if (run_dir / "plant" / "identification.png").exists():
            run.identification_png = read("plant/identification.png", lambda p: p.read_bytes())

    run.baseline_tuning = read("baseline_tuning.json", json_dict)
    if (run_dir / "ablation.json").exists():
        run.ablation = read("ablation.json", json_dict)

    for path in sorted((run_dir / "bound").glob("*.json")) if (run_dir / "bound").is_dir() else []:
        if path.stem.endswith("_tier_b"):  # goes with its episode's Tier A result, below
            continue
        res = read(f"bound/{path.name}", json_dict)
        if res is not None and "at_target" in res and "front" in res and "reference" in res:
            tier_b = tier_b_path(path)
            if "tier_b" not in res and tier_b.exists():
                res["tier_b"] = read(f"bound/{tier_b.name}", tier_b_dict)
            run.bound.append(res)

    for path in sorted((run_dir / "exports").glob("*.json")) if (run_dir / "exports").is_dir() else []:
        res = read(f"exports/{path.name}", json_dict)
        if res is not None:
            run.exports.append(res)

    train_dir = run_dir / "train"
    seed_dirs = sorted((p for p in train_dir.glob("seed*") if p.is_dir() and _seed_of(p) is not None),
                       key=lambda p: _seed_of(p) or 0) if train_dir.is_dir() else []
    if not seed_dirs:
        run.inputs.append(("train/seed*/", "missing"))
    for d in seed_dirs:
        rel = f"train/{d.name}"
        cols = read(f"{rel}/episodes.csv", read_csv_columns)
        summary = read(f"{rel}/summary.json", json_dict)
        run.train.append(TrainSeed(seed=_seed_of(d) or 0, episodes=cols, summary=summary))
    for stem, peer in PEER_STEMS.items():  # optional: a run without the peers lacks nothing
        peer_dirs = sorted((p for p in train_dir.glob(f"{stem}*") if p.is_dir() and _seed_of(p, stem) is not None),
                           key=lambda p: _seed_of(p, stem) or 0) if train_dir.is_dir() else []
        for d in peer_dirs:
            rel = f"train/{d.name}"
            cols = read(f"{rel}/episodes.csv", read_csv_columns)
            summary = read(f"{rel}/summary.json", json_dict)
            run.peer_train.append((peer, TrainSeed(seed=_seed_of(d, stem) or 0, episodes=cols, summary=summary)))

    parsed = read("eval/episodes.jsonl", read_episodes)
    if parsed is not None:
        run.episodes, run.torn_lines = parsed
        if run.torn_lines:
            run.problems.append(f"eval/episodes.jsonl: {run.torn_lines} unparsable line(s) ignored (torn write)")
    return run
