"""`ecoassist results`: the README's results tables, generated from runs so they cannot drift.

- The results of one run: per cycle and driver, every controller's MPG, a_rms, Z_min, shifts, refused
  gear requests and collisions (RL: mean ± std over seeds, and whether every seed dominates the tuned
  baseline);
  the training table (per seed: the kept policy's validation reward against the tuned baseline's).
- The ablation of several runs (`--ablation label=RUN ...`): per run, validation reward and ARTEMIS
  Urban MPG / a_rms of rl_ecbf over its seeds.

With `--readme FILE` the tables replace what stands between `<!-- results:begin -->` and
`<!-- results:end -->` (and the `ablation` markers) in that file, written atomically."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecoassist.errors import ConfigError
from ecoassist.io import write_json_atomic, write_text_atomic
from ecoassist.pipelines.campaign import PEER_ACTION, PEERS
from ecoassist.pipelines.evaluate import load_records
from ecoassist.reporting.data import chosen_dwell_row

BASELINES = ("baseline", "baseline_dwell", "baseline_ecbf", "baseline_tuned_ecbf")
RL = ("rl_ecbf", *PEERS, "rl")
TUNED = "baseline_tuned_ecbf"
REFERENCE_CYCLE = "artemis_urban"


def _pm(values: Sequence[float], digits: int) -> str:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return "–"
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{np.mean(v):.{digits}f} ± {np.std(v, ddof=1):.{digits}f}"


def _ok(records: list[dict]) -> list[dict]:
    return [r for r in records if r.get("status") == "ok" and r.get("metrics")]


def _summaries(run_dir: Path, prefix: str = "seed") -> dict[int, dict]:
    """The training summaries of the MPO's seeds (train/seed<k>), or with prefix "sb3_sac_seed" the SB3 peer's."""
    out = {}
    for p in sorted((run_dir / "train").glob(f"{prefix}*/summary.json")):
        s = _read(p)
        if not isinstance(s, dict) or not isinstance(s.get("seed"), int):
            raise ConfigError(f"{p}: not a training summary (no seed)")
        out[s["seed"]] = s
    return out


def _kept(summary: dict) -> dict | None:
    kept = [v for v in summary.get("validation") or [] if v.get("kept")]
    return kept[-1] if kept else None


def _read(path: Path) -> Any:
    """A run's JSON file; one clear error naming it if it is not JSON."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: unreadable ({exc})") from None


def tuned_validation(run_dir: Path) -> dict | None:
    """The tuned baseline's row of the dwell sweep (validation episodes), if the run has one."""
    p = run_dir / "baseline_tuning.json"
    return chosen_dwell_row(_read(p)) if p.exists() else None


def campaign_tables(run_dir: Path) -> str:
    recs = _ok(load_records(run_dir))
    if not recs:
        raise ConfigError(f"{run_dir}: no evaluated episodes (run `ecoassist evaluate --run {run_dir}`)")
    parts = []
    groups = sorted({(Path(r["cycle"]).stem, r["driver"], r["mass_kg"]) for r in recs},
                    key=lambda g: (g[0] != REFERENCE_CYCLE, g))
    for cyc, drv, mass in groups:
        rows = [r for r in recs if (Path(r["cycle"]).stem, r["driver"], r["mass_kg"]) == (cyc, drv, mass)]
        by = {c: [r["metrics"] for r in rows if r["controller"] == c] for c in BASELINES + RL}
        lines = [f"**{cyc}, {drv} driver, {mass / 1000:g} t**", "",
                 "| controller | MPG | a_rms (m/s²) | Z_min (m) | shifts | gears refused | collisions |",
                 "|---|---|---|---|---|---|---|"]
        for c in BASELINES + RL:
            ms = by[c]
            if not ms:
                continue
            d = 1 if c in RL else 2
            lines.append(f"| {c} | {_pm([m['mpg'] for m in ms], d + 1)} | {_pm([m['a_rms'] for m in ms], 3)} | "
                         f"{_pm([m['z_min'] for m in ms], d)} | {_pm([m['shifts'] for m in ms], 0)} | "
                         f"{_pm([m.get('gear_refusals') for m in ms], 0)} | "
                         f"{sum(int(m['collisions']) for m in ms)} of {len(ms)} |")
        tuned = by[TUNED]
        for c, paper in (("rl_ecbf", " (paper: +6.34 % over its baseline)"), *((p, "") for p in PEERS)):
            rl = by[c]
            if tuned and rl:
                t = tuned[0]
                dom = sum(m["mpg"] >= t["mpg"] and m["a_rms"] <= t["a_rms"] for m in rl)
                gain = [100.0 * (m["mpg"] / t["mpg"] - 1.0) for m in rl]
                lines += ["", f"{c} vs {TUNED}: MPG {_pm(gain, 2)} %{paper}; "
                              f"{dom} of {len(rl)} seeds have MPG ≥ and a_rms ≤ the tuned baseline's."]
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def training_table(run_dir: Path, prefix: str = "seed") -> str:
    sums = _summaries(run_dir, prefix)
    if not sums:
        return "(no training summaries in this run)"
    tv = tuned_validation(run_dir)
    ref = f"{tv['reward_mean']:.4f} (dwell {tv['dwell_s']:g} s)" if tv else "–"
    lines = [f"Validation reward of {TUNED} on the same validation episodes: {ref}", "",
             "| seed | agent steps | kept at step | kept val. reward | > tuned baseline | val. MPG | val. a_rms | "
             "training episodes | collisions | wall (min) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for seed, s in sums.items():
        k = _kept(s) or {}
        better = "yes" if tv and k and k["reward_mean"] > tv["reward_mean"] else "no"
        lines.append(f"| {seed} | {s['total_steps']} | {k.get('env_steps', '–')} | "
                     f"{k.get('reward_mean', math.nan):.4f} | {better} | {k.get('mpg', math.nan):.2f} | "
                     f"{k.get('a_rms', math.nan):.3f} | {s['episodes']} | {s['collisions']} | "
                     f"{s['wall_time_s'] / 60:.1f} |")
    return "\n".join(lines)


ABLATION_COLUMNS = ["recipe", "seeds", "kept val. reward", "val. reward − tuned baseline", "ARTEMIS MPG",
                    "ARTEMIS a_rms", "training collisions"]


def ablation_rows(runs: Sequence[tuple[str, Path]]) -> list[list[str]]:
    rows = []
    for label, run_dir in runs:
        sums = _summaries(run_dir)
        if not sums:
            raise ConfigError(f"{run_dir}: no training summaries (train/seed*/summary.json) for ablation '{label}'")
        kept = [k for s in sums.values() if (k := _kept(s))]
        tv = tuned_validation(run_dir)
        art = [r["metrics"] for r in _ok(load_records(run_dir)) if r["controller"] == "rl_ecbf"
               and Path(r["cycle"]).stem == REFERENCE_CYCLE and r["driver"] == "conscientious"]
        delta = [k["reward_mean"] - tv["reward_mean"] for k in kept] if tv else []
        rows.append([label, str(len(sums)), _pm([k["reward_mean"] for k in kept], 4), _pm(delta, 4),
                     _pm([m["mpg"] for m in art], 2), _pm([m["a_rms"] for m in art], 3),
                     str(sum(s["collisions"] for s in sums.values()))])
    return rows


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    return "\n".join(["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns),
                      *("| " + " | ".join(r) + " |" for r in rows)])


def ablation_runs(out: Path) -> list[tuple[str, Path]]:
    """The (label, run directory) pairs an `ecoassist ablation` wrote into `out`/ablation.json."""
    listing = out / "ablation.json"
    if not listing.exists():
        raise ConfigError(f"{listing}: no ablation here (run `ecoassist ablation --out {out}`)")
    rows = _read(listing)
    if not isinstance(rows, list) or not all(isinstance(r, list) and len(r) == 2 and all(isinstance(x, str) for x in r)
                                             for r in rows):
        raise ConfigError(f"{listing}: expected a list of [label, run directory] pairs")
    return [(label, Path(p)) for label, p in rows]


def replace_between(text: str, name: str, body: str, path: Path) -> str:
    pattern = re.compile(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)", re.S)
    if not pattern.search(text):
        raise ConfigError(f"{path}: no '<!-- {name}:begin -->' ... '<!-- {name}:end -->' markers")
    return pattern.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(2), text)


def safety_tables(run_dir: Path) -> str:
    """The safety campaign's summary (the report's safety section) as Markdown: the envelope, collisions
    per controller, and by what happened to the lead."""
    from ecoassist.reporting.data import load_run
    from ecoassist.reporting.safety import safety_section

    sec = safety_section(load_run(run_dir))
    if sec is None:
        raise ConfigError(f"{run_dir}: no safety section (a randomized campaign, or at least 50 episodes, is needed)")
    # controller, ECBF, episodes, collisions, Z_min min, TTC 5th percentile, interventions, infeasible
    keep = (0, 1, 2, 4, 6, 8, 10, 11)
    summary = markdown_table([sec.summary.columns[i] for i in keep], [[r[i] for i in keep] for r in sec.summary.rows])
    return (f"{sec.caption} {sec.envelope_text}\n\n{summary}\n\n{sec.by_event.caption}\n\n"
            f"{markdown_table(sec.by_event.columns, sec.by_event.rows)}\n")


def results(run_dir: Path, ablation: Sequence[tuple[str, Path]] = (), readme: Path | None = None,
            safety: Path | None = None) -> str:
    """The Markdown tables; an ablation is also stored in the run (ablation.json) for its report."""
    body = f"{campaign_tables(run_dir)}\n\n**Training** (`{run_dir}`)\n\n{training_table(run_dir)}\n"
    for peer, stem in PEERS.items():
        if _summaries(run_dir, stem):
            body += (f"\n**Training of the peer {peer}** (stable-baselines3 SAC, `train --agent sb3-sac --sb3-action "
                     f"{PEER_ACTION[peer]}`; the same validation episodes and budget; wall from the start of the "
                     f"seed's training)\n\n{training_table(run_dir, stem)}\n")
    abl = ""
    if ablation:
        rows = ablation_rows(ablation)
        write_json_atomic(run_dir / "ablation.json", {"columns": ABLATION_COLUMNS, "rows": rows,
                                                      "runs": {label: str(p) for label, p in ablation}})
        abl = markdown_table(ABLATION_COLUMNS, rows) + "\n"
    saf = safety_tables(safety) if safety is not None else ""
    if readme is not None:
        text = replace_between(readme.read_text(), "results", body, readme)
        if abl:
            text = replace_between(text, "ablation", abl, readme)
        if saf:
            text = replace_between(text, "safety", saf, readme)
        write_text_atomic(readme, text)
    return body + ("\n" + abl if abl else "") + ("\n" + saf if saf else "")
