"""What the report says, independent of its format: tables as strings and the data behind each figure.
The HTML and the PDF renderers both draw from one `Content`, so the two cannot disagree."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ecoassist.reporting.data import (
    CONTROLLER_LABELS,
    CONTROLLERS,
    UNFILTERED,
    Episode,
    RunData,
    Trace,
    chosen_dwell_row,
    numeric,
)
from ecoassist.reporting.fmt import count, gnum, num, pct, short_hash, value
from ecoassist.reporting.requirements import Verdict
from ecoassist.reporting.safety import SafetySection, episodes_csv, safety_section
from ecoassist.reporting.stats import (
    Condition,
    condition_label,
    conditions,
    first_ok,
    pct_change,
    pick_condition,
    pick_note,
    stat,
)
from ecoassist.reporting.table import Table

PARAMETER_SETS = {
    "paper": "paper — the paper's Table 1 as printed (C_d = 0.08)",
    "realistic": "realistic — Table 1 with a realistic truck drag coefficient (C_d = 0.63)",
}

# Identification fits whose key would read as a parameter they are not
FIT_LABELS = {"fuel_map_gps": "fuel map: mean fuel rate of the sweep (residual: of the map's fit)"}

# The paper's Table 2 (conscientious driver, ARTEMIS Urban): IDM only, IDM with RL-ECBF assist.
PAPER_TABLE2 = {
    "mpg": ("6.875", "7.31"),
    "a_rms": ("0.38", "0.17"),
    "z_mean": ("15.5", "16.7"),
    "z_min": ("2", "2"),
}
TABLE2_ROWS = (("mpg", "MPG"), ("a_rms", "a_rms (m/s²)"), ("z_mean", "Z_mean (m)"), ("z_min", "Z_min (m)"))

# Columns of the episode table: (metric key, heading, formatter)
EPISODE_METRICS: tuple[tuple[str, str, Any], ...] = (
    ("distance_km", "dist. (km)", num), ("mpg", "MPG", num), ("l_per_100km", "L/100 km", num),
    ("a_rms", "a_rms (m/s²)", num), ("z_mean", "Z_mean (m)", num), ("z_min", "Z_min (m)", num),
    ("collisions", "coll.", count), ("min_ttc_s", "min TTC (s)", num), ("shifts_per_km", "shifts/km", num),
    ("interventions", "interv.", count), ("infeasible_steps", "infeas.", count), ("jerk_rms", "jerk (m/s³)", num),
)
EPISODE_TABLE_MAX = 100  # more episodes than this are not listed in the body, only in episodes.csv
ERROR_ROWS = 25  # rows of the table of errored episodes
TRAINING_CAPTION = ("Per training seed: episode return, MPG and cumulative collisions (the ECBF is on during "
                    "training). Dashed: the first MPO episode; before it the warm start (baseline driving for "
                    "cloning, then the starting policy with critic-only updates). Bottom: mean validation reward "
                    "(randomized training-cycle episodes, deterministic policy) over agent steps; ringed: the "
                    "policy kept.")
DWELL_CAPTION = "Ringed: the chosen dwell; dotted line: baseline_ecbf's dwell."
RANDOMIZED_NOTE = ("a randomized campaign has no paper condition (ARTEMIS Urban at one mass, grade and gap): "
                   "see the safety section")


@dataclass
class Star:
    label: str
    time_s: float
    gap_m: float


@dataclass
class EpisodeFigure:
    """One of the paper's Fig. 3/4: rl_ecbf (first seed) with a baseline overlaid."""

    title: str
    driver: str
    caption: str
    main: Episode | None = None
    main_trace: Trace | None = None
    overlay: Episode | None = None
    overlay_trace: Trace | None = None
    stars: list[Star] = field(default_factory=list)
    missing: str = ""  # why there is nothing to draw (MISSING/ERROR text), empty when drawable


@dataclass
class TrainCurve:
    seed: int
    episode: np.ndarray
    ret: np.ndarray
    mpg: np.ndarray
    cum_collisions: np.ndarray
    mpo_start: float | None = None  # first episode MPO drove (before it: the warm start), if logged
    val_steps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # model selection: agent step,
    val_reward: np.ndarray = field(default_factory=lambda: np.zeros(0))  # mean validation reward there
    kept: tuple[float, float] | None = None  # (agent step, validation reward) of the policy kept


@dataclass
class DwellSweep:
    """The anti-chatter baseline's dwell swept on the validation episodes (baseline_tuning.json): means
    over the episodes per dwell; `chosen_s` the dwell baseline_tuned_ecbf runs with."""

    dwell_s: np.ndarray
    reward: np.ndarray
    mpg: np.ndarray
    a_rms: np.ndarray
    chosen_s: float | None
    continuity_s: float | None
    caption: str


@dataclass
class Content:
    title: str
    run_name: str
    generated: str
    cover: Table
    inputs: Table
    problems: list[str]
    verdicts: list[Verdict]
    requirements: Table
    table2: Table
    figures: list[EpisodeFigure]
    training: list[TrainCurve]
    training_table: Table
    training_missing: str
    feasibility_png: bytes | None
    feasibility: Table | None
    fmu_check: Table | None
    fmu_check_info: Table | None
    backtoback: Table | None
    episodes: Table
    foreign: list[tuple[str, Table]] = field(default_factory=list)  # (subheading, table) for a foreign FMU
    identification_png: bytes | None = None
    dwell_sweep: DwellSweep | None = None
    dwell_table: Table | None = None
    dwell_missing: str = ""  # why there is no sweep to show, empty when there is one
    ablation: Table | None = None  # the training recipe's ablation, when the run has one
    training_reference: float | None = None  # the tuned baseline's validation reward
    safety: SafetySection | None = None  # randomized campaigns, or many episodes
    conditions: Table | None = None  # a grid campaign's summary by condition
    errored: Table | None = None  # the episodes that failed (capped), when the episodes are not listed
    episodes_csv: str = ""  # every episode, written beside the report
    bound: list[BoundPanel] = field(default_factory=list)  # the optimal-control bound, one per episode

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.verdicts:
            out[v.status] = out.get(v.status, 0) + 1
        return out


@dataclass
class BoundPanel:
    """The bound's front with the run's controllers on it (a PNG from ecoassist/reporting/bound_panel.py)."""

    title: str
    png: bytes | None  # for the HTML
    table: Table
    caption: str
    svg: bytes | None = None  # the same figure as vector graphics, for the PDF


# -- sections -------------------------------------------------------------------------------------------


def _cover(run: RunData) -> Table:
    m = run.manifest or {}
    fmu = m.get("fmu") if isinstance(m.get("fmu"), dict) else {}
    ecbf = m.get("ecbf") if isinstance(m.get("ecbf"), dict) else {}
    ps = run.parameter_set
    rows = [
        ["Run", run.name],
        ["Run directory", str(run.run_dir)],
        ["Created", str(m.get("created", "MISSING"))],
        ["Git commit", str(m.get("git_commit") or "MISSING")],
        ["Config", f"{run.config_name or 'MISSING'} (sha256 {m.get('config_sha256') or 'MISSING'})"],
        *_plant_rows(run, fmu, ps),
        ["ECBF code sha256", str(ecbf.get("code_sha256") or "MISSING")],
        ["ECBF gains K_α, z0", _gains(run, ecbf)],
    ]
    ckpts = m.get("checkpoints") if isinstance(m.get("checkpoints"), dict) else {}
    for name, c in ckpts.items():
        rows.append([f"Checkpoint {name}", f"sha256 {c.get('sha256', '?')} ({c.get('path', '?')})"
                     if isinstance(c, dict) else str(c)])
    for s in run.train:
        if s.summary and s.summary.get("policy_sha256"):
            rows.append([f"Policy seed {s.seed}", f"sha256 {s.summary['policy_sha256']}"])
    for peer, s in run.peer_train:
        if s.summary and s.summary.get("policy_sha256"):
            rows.append([f"Policy {peer} (SAC) seed {s.seed}", f"sha256 {s.summary['policy_sha256']}"])
    if not ckpts and not any(s.summary and s.summary.get("policy_sha256") for s in run.train):
        rows.append(["Checkpoints / policies", "MISSING"])
    for e in run.exports:  # an assistant FMU exported from this run's policies
        rows.append([f"Exported assistant {Path(str(e.get('fmu', '?'))).name}",
                     f"GUID {e.get('guid', 'MISSING')}, sha256 {e.get('sha256', 'MISSING')} (policy sha256 "
                     f"{short_hash(e.get('policy_sha256'))})"])
    versions = m.get("versions") if isinstance(m.get("versions"), dict) else {}
    rows.append(["Versions", ", ".join(f"{k} {v}" for k, v in versions.items()) or "MISSING"])
    return Table(["Item", "Value"], rows)


def _plant_rows(run: RunData, fmu: dict[str, Any], ps: str | None) -> list[list[str]]:
    """What was run: the built-in truck's parameter set, or the foreign FMU, its map and its identified spec."""
    fr = run.foreign or {}
    ident = fr.get("identity") if isinstance(fr.get("identity"), dict) else {}
    fmu = {**{k: ident.get(k) for k in ("path", "guid", "sha256", "model_name", "generation_tool")}, **fmu} \
        if run.foreign_plant else fmu
    rows = []
    if run.foreign_plant:
        rows += [["Plant", f"foreign FMU {fmu.get('path') or run.cfg('plant', 'fmu') or 'MISSING'}"],
                 ["Vehicle spec (nominal model)", str(fr.get("vehicle_spec") or run.cfg("plant", "vehicle")
                                                      or "MISSING")]]
        smap = fmu.get("signal_map") or fr.get("signal_map_path") or run.cfg("plant", "map")
        map_row = str(smap) if smap else "none: the FMU's own variable names are the canonical ones"
    else:
        rows.append(["Parameter set", PARAMETER_SETS.get(ps or "", f"{ps} (custom parameter set)" if ps
                                                         else "MISSING")])
        map_row = "canonical names (the built-in truck)"
    return rows + [
        ["FMU", f"{fmu.get('model_name', 'MISSING')} — {fmu.get('generation_tool') or ''}".rstrip(" —")],
        ["FMU GUID", str(fmu.get("guid") or "MISSING")],
        ["FMU sha256", str(fmu.get("sha256") or "MISSING")],
        ["FMU signal map", map_row],
    ]


def _gains(run: RunData, ecbf: dict[str, Any]) -> str:
    gains = ecbf.get("gains", run.cfg("ecbf", "gains"))
    z0 = ecbf.get("z0_m", run.cfg("ecbf", "z0_m"))
    return (f"K_α = [{value(gains)}]" if gains else "K_α MISSING") + \
        (f"; z0 = {gnum(z0)} m" if z0 is not None else f"; z0 = {gnum(run.z0_m)} m (default)")


def _requirements(verdicts: list[Verdict]) -> Table:
    return Table(["ID", "Requirement", "Verdict", "Evidence"],
                 [[v.id, v.text, v.status, v.evidence] for v in verdicts], status_col=2)


def _table2(run: RunData) -> Table:
    cond = pick_condition(run, "conscientious")
    # the SB3 SAC peers' columns, where the campaign drove them
    peers = [c for c in ("sb3_ecbf", "sb3_residual_ecbf") if run.select(controller=c)]
    cols = ["Metric", "Paper: IDM only", "Paper: RL-ECBF", "Ours: baseline", "Ours: baseline_dwell",
            "Ours: baseline_tuned_ecbf", "Ours: rl_ecbf"] + [f"Peer: {c}" for c in peers]
    if cond is None or run.randomized:
        rows = [[label, *PAPER_TABLE2[k], *["MISSING"] * (len(cols) - 3)] for k, label in TABLE2_ROWS]
        why = RANDOMIZED_NOTE if run.randomized and cond is not None else "no evaluation episodes"
        return Table(cols, rows, caption=f"Conscientious driver: {why} (MISSING).")
    rows = []
    n_seeds, n_peer = 0, dict.fromkeys(peers, 0)
    for k, label in TABLE2_ROWS:
        b, d, t, r = (stat(run, c, "conscientious", cond, k)
                      for c in ("baseline", "baseline_dwell", "baseline_tuned_ecbf", "rl_ecbf"))
        qs = [stat(run, c, "conscientious", cond, k) for c in peers]
        n_seeds = max(n_seeds, r.n)
        n_peer = {c: max(n_peer[c], q.n) for c, q in zip(peers, qs, strict=True)}
        rows.append([label, *PAPER_TABLE2[k], b.text(), d.text(), t.text(), r.text(), *(q.text() for q in qs)])
        if k == "mpg":  # the paper quotes the MPG change; ours against the baselines
            rows.append(["MPG change", "–", "+6.34 % vs IDM only", "–",
                         f"{pct(pct_change(d.mean, b.mean))} vs baseline",
                         f"{pct(pct_change(t.mean, b.mean))} vs baseline",
                         f"{pct(pct_change(r.mean, b.mean))} vs baseline, {pct(pct_change(r.mean, d.mean))} vs "
                         f"baseline_dwell, {pct(pct_change(r.mean, t.mean))} vs baseline_tuned_ecbf",
                         *(f"{pct(pct_change(q.mean, b.mean))} vs baseline, {pct(pct_change(q.mean, t.mean))} vs "
                           "baseline_tuned_ecbf" for q in qs)])
    ps = run.parameter_set
    note = {"paper": " Parameter set `paper` (C_d = 0.08 as printed), as in the paper.",
            "realistic": " Parameter set `realistic` (C_d = 0.63): absolute MPG is not comparable with the paper's."}
    chosen = (run.baseline_tuning or {}).get("chosen_dwell_s")
    tuned = (f" baseline_tuned_ecbf: the dwell chosen on the validation episodes ({gnum(chosen)} s), behind the "
             "ECBF." if isinstance(chosen, int | float) else "")
    why = pick_note(run, "conscientious", cond)
    what = {"sb3_ecbf": "from scratch on the paper's action", "sb3_residual_ecbf": "on the residual action"}
    cap = (f"Conscientious driver, {condition_label(cond)}{' (' + why + ')' if why else ''}. rl_ecbf: mean ± "
           f"sample std over {n_seeds} seed(s); "
           f"baselines are deterministic (one episode).{tuned}{note.get(ps or '', '')}"
           + "".join(f" {c}: stable-baselines3 SAC {what[c]}, trained on the same task, budget and validation, "
                     f"behind the same ECBF; mean ± sample std over {n_peer[c]} seed(s)." for c in peers)
           + (" Plant: a foreign FMU, not the paper's truck: the paper's columns are there for reference only."
              if run.foreign_plant else ""))
    return Table(cols, rows, caption=cap)


def _star(ep: Episode, tr: Trace | None) -> Star | None:
    if not ep.collided:
        return None
    if tr is not None and "gap" in tr and len(tr["gap"]):
        return Star(f"collision: {ep.controller}", float(tr["time_s"][-1]), float(tr["gap"][-1]))
    return Star(f"collision: {ep.controller}", ep.metric("duration_s"), min(ep.metric("z_min"), 0.0))


def _episode_figure(run: RunData, driver: str, title: str) -> EpisodeFigure:
    fig = EpisodeFigure(title=title, driver=driver, caption="")
    cond = pick_condition(run, driver)
    if cond is None:
        fig.missing = f"MISSING: no {driver}-driver evaluation episodes."
        return fig
    if run.randomized:
        fig.missing = f"MISSING: {RANDOMIZED_NOTE}."
        return fig
    fig.main = first_ok(run, "rl_ecbf", driver, cond)
    if fig.main is None:
        errs = [e for e in run.select(controller="rl_ecbf", driver=driver, condition=cond) if not e.ok]
        fig.missing = (f"ERROR: every rl_ecbf episode failed ({errs[0].key}: {errs[0].error})" if errs
                       else f"MISSING: no rl_ecbf episode for the {driver} driver.")
        return fig
    fig.main_trace = run.trace(fig.main)
    if fig.main_trace is None:
        fig.missing = f"MISSING: trace of {fig.main.key} is absent or unreadable."
        return fig
    # conscientious: the baseline the agent is judged against; distracted: the unfiltered one, which
    # shows the collision the filter prevents (the literal scheme chatters in low gears: last resort)
    order = ("baseline_dwell", "baseline") if driver == "distracted" else ("baseline_tuned_ecbf", "baseline_dwell",
                                                                           "baseline")
    for ctl in order:
        ov = first_ok(run, ctl, driver, cond)
        if ov is not None and (tr := run.trace(ov)) is not None:
            fig.overlay, fig.overlay_trace = ov, tr
            break
    # the unfiltered runs' collisions (the paper's red star), and the shown run's own, should it collide
    for ep in [first_ok(run, ctl, driver, cond) for ctl in UNFILTERED] + [fig.main]:
        if ep is not None and (st := _star(ep, run.trace(ep))) is not None:
            fig.stars.append(st)
    ov = f"; overlaid: {CONTROLLER_LABELS[fig.overlay.controller]}" if fig.overlay else "; no baseline to overlay"
    stars = (" Red stars: where a run ended in a collision (gap ≤ 0): "
             + ", ".join(s.label.split(": ")[1] for s in fig.stars) + ".") if fig.stars else ""
    why = pick_note(run, driver, cond)
    fig.caption = (f"{driver.capitalize()} driver, {condition_label(cond)}{' (' + why + ')' if why else ''}; "
                   f"rl_ecbf seed {fig.main.seed} "
                   f"(the seed that validated best in training){ov}. "
                   f"(A) ego and lead speed, gap; (B) torque proposed by the agent and applied after the ECBF "
                   f"(shaded: the filter intervened); (C) gear; (D) driver's demanded vs actual acceleration."
                   + stars)
    return fig


def _training(run: RunData) -> tuple[list[TrainCurve], Table, str]:
    curves, rows = [], []
    for s in run.train:
        sm = s.summary or {}
        cols = s.episodes
        n = len(cols["episode"]) if cols is not None and "episode" in cols else 0
        val, kept = s.validation, s.kept  # model selection on FTP-75
        if cols is not None and n:
            mpg = numeric(cols, "mpg", n)
            episode = numeric(cols, "episode", n)
            phase = cols.get("phase")
            mpo = np.flatnonzero(phase == "mpo") if phase is not None and phase.dtype == object else []
            curves.append(TrainCurve(s.seed, episode, numeric(cols, "return", n), mpg,
                                     np.cumsum(np.nan_to_num(numeric(cols, "collision", n)) > 0),
                                     float(episode[mpo[0]]) if len(mpo) and phase[0] != "mpo" else None,
                                     np.array([float(v["env_steps"]) for v in val]),
                                     np.array([float(v["reward_mean"]) for v in val]),
                                     (float(kept["env_steps"]), float(kept["reward_mean"])) if kept else None))
            last_mpg = mpg[-10:]
            mpg10 = float(np.nanmean(last_mpg)) if np.isfinite(last_mpg).any() else math.nan
            coll_n = int(curves[-1].cum_collisions[-1])
        else:
            mpg10, coll_n = math.nan, sm.get("collisions")
        rows.append([str(s.seed), count(s.n_episodes), count(sm.get("total_steps")), count(coll_n),
                     num(mpg10), count(kept["env_steps"]) if kept else "–",
                     num(kept["reward_mean"]) if kept else "–", num(sm.get("wall_time_s")),
                     short_hash(sm.get("policy_sha256"))])
    for peer, s in run.peer_train:  # the SB3 peers' seeds: rows only (the curves are the MPO's)
        sm, kept = s.summary or {}, s.kept
        n = len(s.episodes["episode"]) if s.episodes is not None and "episode" in s.episodes else 0
        last = numeric(s.episodes, "mpg", n)[-10:] if n else np.array([])
        rows.append([f"{peer} (SAC) {s.seed}", count(s.n_episodes), count(sm.get("total_steps")),
                     count(sm.get("collisions")), num(float(np.nanmean(last)) if np.isfinite(last).any() else math.nan),
                     count(kept["env_steps"]) if kept else "–", num(kept["reward_mean"]) if kept else "–",
                     num(sm.get("wall_time_s")), short_hash(sm.get("policy_sha256"))])
    tuned = _tuned_validation_reward(run)
    ref = (f" The tuned baseline (baseline_tuned_ecbf) scores {tuned:.4f} on the same validation episodes."
           if tuned is not None else "")
    table = Table(["Seed", "Episodes", "Agent steps", "Collisions", "MPG (last 10 ep.)", "Kept at step",
                   "Validation reward", "Wall time (s)", "Policy sha256"], rows,
                  caption="The evaluated policy of each seed is the one with the best mean validation reward on "
                          "the validation episodes (randomized episodes of the training cycle, never an "
                          "evaluation cycle, one per mass of training.validation; ECBF on), checked after "
                          "every training episode." + ref)
    missing = "" if curves else "MISSING: no training episode logs (train/seed*/episodes.csv)."
    return curves, table, missing


def _tuned_validation_reward(run: RunData) -> float | None:
    row = chosen_dwell_row(run.baseline_tuning)
    return float(row["reward_mean"]) if row else None


def _ablation(run: RunData) -> Table | None:
    a = run.ablation
    if not a or not a.get("rows"):
        return None
    return Table(list(a["columns"]), [[str(x) for x in r] for r in a["rows"]],
                 caption="Ablation of the training recipe (ecoassist results --ablation): each row one recipe, "
                         "mean ± std over its seeds of the kept policy's validation reward, its margin over "
                         "the tuned baseline's, and rl_ecbf on ARTEMIS Urban (conscientious, 7.5 t).")


def _fmu_check(run: RunData) -> tuple[Table | None, Table | None]:
    fc = run.fmu_check
    if fc is None:
        return None, None
    rows = [[str(c.get("name")), "PASS" if c.get("passed") else "FAIL", str(c.get("detail", "")),
             num(c.get("value"))] for c in fc.get("checks") or [] if isinstance(c, dict)]
    rows += [["static check", "FAIL", p, "—"] for p in fc.get("static_problems") or []]
    info = Table(["Item", "Value"], [[k, value(fc.get(k))] for k in
                                     ("fmu", "model_name", "generation_tool", "guid", "sha256", "signal_map",
                                      "reset_strategy", "n_gears", "passed") if k in fc])
    return Table(["Check", "Result", "Detail", "Value"], rows, status_col=1), info


def _kv(d: dict[str, Any] | None) -> Table | None:
    if d is None:
        return None
    return Table(["Key", "Value"], [[str(k), value(v)] for k, v in d.items()])


def _episodes(run: RunData) -> Table:
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    conds: list[Condition] = []
    for drv in ("conscientious", "distracted"):
        conds += conditions(run, drv)

    def key(e: Episode) -> tuple:
        ci = conds.index(e.condition) if e.condition in conds else len(conds)
        return (e.driver, ci, order.get(e.controller, len(order)), e.seed)

    rows = []
    listed = len(run.episodes) <= EPISODE_TABLE_MAX
    for e in sorted(run.episodes, key=key) if listed else ():
        head = [e.key, "OK" if e.ok else "ERROR", e.controller, e.driver, str(e.seed)]
        if e.ok:
            rows.append(head + [f(e.metric(k)) for k, _, f in EPISODE_METRICS])
        else:
            rows.append(head + [str(e.error)])  # spans the metric columns
    cap = f"{len(run.episodes)} episode(s)" + ("; every one also in episodes.csv beside this report" if listed else
                                                 f": more than {EPISODE_TABLE_MAX}, so not listed here; every one is "
                                                 "in episodes.csv beside this report")
    if run.torn_lines:
        cap += f"; {run.torn_lines} torn line(s) of episodes.jsonl ignored"
    if not run.episodes:
        cap = "MISSING: no evaluation episodes (eval/episodes.jsonl)."
    return Table(["Key", "Status", "Controller", "Driver", "Seed", *(h for _, h, _ in EPISODE_METRICS)], rows,
                 status_col=1, caption=cap)


def _errored(run: RunData) -> Table | None:
    """The failed episodes with their messages (capped), for a run whose episodes are not listed."""
    if len(run.episodes) <= EPISODE_TABLE_MAX:
        return None
    bad = [e for e in run.episodes if not e.ok]
    cap = (f"{len(bad)} of {len(run.episodes)} episode(s) failed" + (f"; the first {ERROR_ROWS} shown, all of "
                                                                     "them in episodes.csv" if len(bad) > ERROR_ROWS
                                                                     else "") + ".")
    return Table(["Key", "Controller", "Error"], [[e.key, e.controller, str(e.error)] for e in bad[:ERROR_ROWS]],
                 caption=cap if bad else "No episode failed.")


CONDITION_METRICS: tuple[tuple[str, str], ...] = (("mpg", "MPG"), ("a_rms", "a_rms (m/s²)"), ("z_min", "Z_min (m)"),
                                                  ("interventions", "interv."), ("gear_refusals", "gears refused"))


CONDITION_ROWS_MAX = 240  # beyond this many groups, the table is by cycle × driver × controller


def _span(vals: list[float]) -> str:
    lo, hi = min(vals), max(vals)
    return gnum(lo) if math.isclose(lo, hi, rel_tol=0, abs_tol=1e-12) else f"{gnum(lo)}–{gnum(hi)}"


def _conditions(run: RunData) -> Table | None:
    """A grid campaign by condition (cycle × mass × grade × gap × driver × controller): means ± std over
    seeds, collisions and infeasible episodes summed; a grid too large for that (more than
    CONDITION_ROWS_MAX groups) by cycle × driver × controller, over its masses, grades and gaps. None for a
    randomized campaign (each scenario is its own condition: the safety section summarises it) or a run
    without episodes."""
    if run.randomized or not run.episodes:
        return None
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    groups: dict[tuple, list[Episode]] = {}
    for e in run.episodes:
        groups.setdefault((e.condition, e.driver, e.controller), []).append(e)
    n_full = len(groups)
    coarse = n_full > CONDITION_ROWS_MAX
    if coarse:
        groups = {}
        for e in run.episodes:
            groups.setdefault(((e.cycle_name,), e.driver, e.controller), []).append(e)
    rows = []
    for (cond, drv, ctl), eps in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0][0], kv[0][0][1:],
                                                                        order.get(kv[0][2], len(order)))):
        ok = [e for e in eps if e.ok]
        cells = []
        for k, _ in CONDITION_METRICS:
            vals = [e.metric(k) for e in ok]
            cells.append(stat_text(vals, 3 if k in ("interventions", "gear_refusals") else 4))
        where = ([_span([e.mass_kg for e in eps]), _span([e.grade_rad for e in eps]),
                  _span([e.initial_gap_m for e in eps])] if coarse else [gnum(cond[1]), gnum(cond[2]), gnum(cond[3])])
        rows.append([cond[0], *where, drv, ctl, str(len(ok)), str(len(eps) - len(ok)), *cells,
                     count(sum(e.collided for e in ok)), count(sum(e.metric("infeasible_steps") > 0 for e in ok))])
    over = ("seeds (one value for the deterministic baselines)" if not coarse else
            f"the group's episodes (its masses, grades and gaps pooled: the {n_full} condition × controller groups "
            f"are more than {CONDITION_ROWS_MAX} rows; episodes.csv has every episode)")
    return Table(["Cycle", "Mass (kg)", "Grade (rad)", "Gap₀ (m)", "Driver", "Controller", "Episodes", "Errored",
                  *(h for _, h in CONDITION_METRICS), "Collisions", "Infeasible ep."], rows,
                 caption=f"{len(groups)} group(s) of {len(run.episodes)} episode(s): mean ± sample std over {over}; "
                         "Z_min the mean of the episodes' minimum gaps.")


def stat_text(vals: list[float], digits: int = 4) -> str:
    vals = [v for v in vals if math.isfinite(v)]
    if not vals:
        return "—"
    s = num(float(np.mean(vals)), digits)
    return s + (f" ± {num(float(np.std(vals, ddof=1)), 3)}" if len(vals) > 1 else "")


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _dwell_sweep(run: RunData) -> tuple[DwellSweep | None, Table | None, str]:
    bt = run.baseline_tuning
    if bt is None:
        return None, None, ("MISSING: no baseline dwell sweep (baseline_tuning.json; `ecoassist tune-baseline` "
                            "or `ecoassist run`).")
    rows = sorted((r for r in bt.get("rows") or [] if isinstance(r, dict) and math.isfinite(_num(r.get("dwell_s")))),
                  key=lambda r: _num(r["dwell_s"]))
    if not rows:
        return None, None, "ERROR: baseline_tuning.json holds no sweep rows."
    chosen, cont = _num(bt.get("chosen_dwell_s")), _num(bt.get("continuity_dwell_s"))
    chosen_s = chosen if math.isfinite(chosen) else None
    cont_s = cont if math.isfinite(cont) else None

    def col(k: str) -> np.ndarray:
        return np.array([_num(r.get(k)) for r in rows])

    dwell = col("dwell_s")
    val = bt.get("validation") if isinstance(bt.get("validation"), dict) else {}
    masses = ", ".join(gnum(_num(m)) for m in val.get("masses_kg") or []) or "?"
    caption = (f"The anti-chatter baseline behind the ECBF, each dwell driving the validation episodes "
               f"({val.get('cycle', '?')}, randomized, {masses} kg, driver {val.get('driver') or 'randomized'}, "
               f"seed {val.get('seed', '?')}; never an evaluation cycle); means over the episodes. Chosen: "
               f"{gnum(chosen_s) + ' s' if chosen_s is not None else 'MISSING'} (best mean validation reward), "
               f"evaluated as baseline_tuned_ecbf; baseline_ecbf keeps "
               f"{gnum(cont_s) + ' s' if cont_s is not None else 'its dwell'} for continuity.")
    table_rows = []
    for r, d in zip(rows, dwell, strict=True):
        note = [x for x, v in (("chosen", chosen_s), ("baseline_ecbf", cont_s))
                if v is not None and math.isclose(d, v)]
        table_rows.append([gnum(float(d)), num(_num(r.get("reward_mean")), 4), num(_num(r.get("mpg"))),
                           num(_num(r.get("a_rms")), 3), count(r.get("collisions")), ", ".join(note) or "–"])
    table = Table(["Dwell (s)", "Validation reward", "MPG", "a_rms (m/s²)", "Collisions", "Note"], table_rows,
                  caption=caption)
    sweep = DwellSweep(dwell, col("reward_mean"), col("mpg"), col("a_rms"), chosen_s, cont_s, caption)
    return sweep, table, ""


def _foreign(run: RunData) -> list[tuple[str, Table]]:
    """A foreign FMU: its identity, the signal map, the identification fits and the robust margin."""
    fr = run.foreign
    if not fr:
        return []
    out = [("Identity", Table(["Item", "Value"], [[k, value(v)] for k, v in (fr.get("identity") or {}).items()]))]
    rows = [[str(r.get(k, "")) if k not in ("factor", "offset") else num(r.get(k)) for k in
             ("signal", "variable", "unit", "declared_unit", "factor", "offset", "causality", "type")]
            for r in fr.get("signal_map") or [] if isinstance(r, dict)]
    out.append(("Signal map", Table(["Canonical signal", "FMU variable", "Map unit", "FMU unit", "Factor", "Offset",
                                     "Causality", "Type"], rows)))
    ident = [[str(r.get("parameter", "")), num(r["value"]) if isinstance(r.get("value"), int | float)
              else str(r.get("value", "")), str(r.get("unit", ""))]
             for r in fr.get("identified") or [] if isinstance(r, dict)]
    if ident:
        out.append(("Identified parameters", Table(["Parameter", "Value", "Unit"], ident,
                                                   caption="The nominal model the ECBF and the baselines use "
                                                   "(the vehicle spec).")))
    fits = fr.get("identification") or {}
    fit_rows = [[FIT_LABELS.get(k, k), num(v.get("value")), str(v.get("unit", "")), num(v.get("residual_rms")),
                 value(v.get("n"))]
                for k, v in (fits.get("fits") or {}).items() if isinstance(v, dict)]
    if fit_rows:
        out.append(("Identification fits", Table(["Fit", "Value", "Unit", "Residual RMS", "Samples"],
                                                 fit_rows)))
    out.append(("Robust ECBF", Table(["Item", "Value"], [[k, value(fr.get(k))] for k in
                                                         ("reset_strategy", "vehicle_spec", "margin_mps2",
                                                          "margin_source") if k in fr])))
    return out


def bound_records(run: RunData) -> list[dict[str, Any]]:
    """The run's episodes as the records ecoassist/bound/front.py places."""
    return [{"cycle": e.cycle, "driver": e.driver, "mass_kg": e.mass_kg, "grade_rad": e.grade_rad,
             "initial_gap_m": e.initial_gap_m, "controller": e.controller, "seed": e.seed, "status": e.status,
             "metrics": e.metrics}
            for e in run.episodes]


def _bound(run: RunData) -> list[BoundPanel]:
    from ecoassist.bound.front import place
    from ecoassist.reporting.bound_panel import front_figure

    panels = []
    for res in run.bound:
        placed = place(res, bound_records(run))
        ref, tgt = res["reference"], res["at_target"]
        rows = [[c["controller"], f"{c['mpg']:.3f}", f"{c['a_rms']:.3f}", f"{c['bound_mpg']:.3f}",
                 pct(-c["below_bound_pct"]), f"{c['way_pct']:.1f} %", f"{c['way_from_ref_pct']:.1f} %"]
                for c in placed]
        try:
            fig = front_figure({**res, "controllers": placed})
            png: bytes | None = _saved(fig, format="png", dpi=110)
            svg: bytes | None = _saved(fig, format="svg", metadata={"Date": None}, bbox_inches="tight")
        except Exception:  # odd data in one figure must not cost the whole report
            png = svg = None
        sim = tgt.get("resim") or {}
        caption = (f"Tier A bound (DP over gear, shift phase, speed and gap on 0.5 s stages, the driver's IDM in "
                   f"the loop, the ECBF rows; ecoassist/bound/dp.py): at {ref['controller']}'s a_rms "
                   f"{res['target_a_rms']:.3f} m/s² the most fuel-efficient schedule gives {tgt['mpg']:.3f} MPG "
                   f"({pct(100.0 * (tgt['mpg'] / ref['mpg'] - 1.0))} over {ref['mpg']:.3f})"
                   + (f"; its policy re-simulated on the FMU behind the filter: {sim['mpg']:.3f} MPG at a_rms "
                      f"{sim['a_rms']:.3f}" if sim else "")
                   + ". Way to the bound at the controller's own a_rms: 100 (MPG − MPG_0) / (bound − MPG_0), "
                     "from MPG_0 = the literal baseline's (IDM only, the paper's baseline) and from "
                     f"MPG_0 = {ref['controller']}'s."
                   + (" Coarse grid." if res.get("coarse") else ""))
        panels.append(BoundPanel(f"{res['cycle']}, {res['driver']}, {res['mass_kg']:g} kg", png,
                                 Table(["controller", "MPG", "a_rms (m/s²)", "bound MPG at its a_rms",
                                        "vs bound", "way from baseline", f"way from {ref['controller']}"], rows),
                                 caption, svg))
    return panels


def _saved(fig: Any, **kw: Any) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, **kw)
    return buf.getvalue()


def build(run: RunData, verdicts: list[Verdict]) -> Content:
    curves, train_table, train_missing = _training(run)
    fmu_rows, fmu_info = _fmu_check(run)
    sweep, sweep_table, sweep_missing = _dwell_sweep(run)
    figures = [_episode_figure(run, "distracted", "Fig. 3 — distracted driver"),
               _episode_figure(run, "conscientious", "Fig. 4 — conscientious driver")]
    return Content(
        title=f"EcoAssist validation report — {run.name}",
        run_name=run.name,
        generated=datetime.now(UTC).isoformat(timespec="seconds"),
        cover=_cover(run),
        inputs=Table(["Input", "State"], [[p, s] for p, s in run.inputs]),
        problems=list(run.problems),
        verdicts=verdicts,
        requirements=_requirements(verdicts),
        table2=_table2(run),
        figures=figures,
        training=curves,
        training_table=train_table,
        training_missing=train_missing,
        feasibility_png=run.feasibility_png,
        feasibility=_kv(run.feasibility),
        fmu_check=fmu_rows,
        fmu_check_info=fmu_info,
        backtoback=_kv(run.backtoback),
        episodes=_episodes(run),
        foreign=_foreign(run),
        identification_png=run.identification_png,
        dwell_sweep=sweep,
        dwell_table=sweep_table,
        dwell_missing=sweep_missing,
        ablation=_ablation(run),
        training_reference=_tuned_validation_reward(run),
        safety=safety_section(run),
        conditions=_conditions(run),
        errored=_errored(run),
        episodes_csv=episodes_csv(run) if run.episodes else "",
        bound=_bound(run),
    )
