"""The report's safety section for campaigns at scale (randomized ones above all): collisions per
controller with Wilson confidence bounds, the same split by the lead event the world triggered, the
Z_min and time-to-collision distributions, intervention and infeasibility rates, the episodes that
collided or were infeasible (each with its replay command), and the envelope in which the filter's
guarantee holds, stated against what the campaign tested. Pure functions of the loaded run."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ecoassist.reporting.data import CONTROLLERS, FILTERED, Episode, RunData
from ecoassist.reporting.fmt import count, gnum, num
from ecoassist.reporting.table import Table
from ecoassist.safety.design import StoppingRow
from ecoassist.world.metrics import GAP_TOL_M

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
MIN_EPISODES = 50  # a grid campaign this large gets the section too
FAILURE_ROWS = 25  # rows of the table of episodes that collided or were infeasible

# lead-event classes of an episode, from what the world triggered (an episode may have several)
NONE, WITHIN, BEYOND, CUT_IN, STOP_AND_GO = "none", "stop within limit", "stop beyond limit", "cut-in", "stop-and-go"
EVENT_CLASSES = (NONE, WITHIN, BEYOND, CUT_IN, STOP_AND_GO)


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (two-sided, z = 1.96 for 95 %); (0, 1) for n = 0.
    Unlike the normal interval it stays inside [0, 1] and is not degenerate at k = 0: its upper bound is
    then z²/(n + z²) (about 3.84/n, the 'rule of three' at 95 %)."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def rate_text(k: int, n: int) -> str:
    """'k/n = r % (95 % CI lo–hi %)'."""
    if n == 0:
        return "—"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {_pct(k / n)} (95 % CI {_pct(lo)}–{_pct(hi)})"


def short_rate(k: int, n: int) -> str:
    """'k/n (≤ hi %)', hi the upper bound of the 95 % Wilson interval."""
    return "—" if n == 0 else f"{k}/{n} (≤ {_pct(wilson_interval(k, n)[1])})"


def _pct(x: float) -> str:
    v = 100.0 * x
    if v in (0.0, 100.0):
        return f"{v:.0f} %"
    return f"{v:.3g} %" if v < 10 else f"{v:.1f} %"


# -- the filter's stated envelope -----------------------------------------------------------------------


@dataclass(frozen=True)
class Envelope:
    """The lead braking the filter is stated to be safe against (None: the filter has no stopping row)."""

    lead_decel_max_mps2: float | None
    source: str  # where the value comes from
    delay_s: float | None = None


def envelope(run: RunData) -> Envelope:
    ecbf = (run.manifest or {}).get("ecbf")
    if isinstance(ecbf, dict) and "stopping_row" in ecbf:
        if not ecbf.get("stopping_row"):
            return Envelope(None, "the run manifest's ecbf entry (no stopping row)")
        lim = _float(ecbf.get("lead_decel_max_mps2"))
        if math.isfinite(lim):
            return Envelope(lim, "the run manifest's ecbf entry", _float_or_none(ecbf.get("delay_s")))
    if run.cfg("ecbf", "stopping_row", default=True) is False:
        return Envelope(None, "the run's config (ecbf.stopping_row: false)")
    lim = _float(run.cfg("ecbf", "lead_decel_max_mps2"))
    if math.isfinite(lim):
        return Envelope(lim, "the run's config (ecbf.lead_decel_max_mps2)")
    return Envelope(StoppingRow.lead_decel_mps2, "the ecbf section's default (the run's manifest and config, "
                    "where present, do not record the stopping row)")


def _float(x: object) -> float:
    try:
        return float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def _float_or_none(x: object) -> float | None:
    v = _float(x)
    return v if math.isfinite(v) else None


# -- lead events ----------------------------------------------------------------------------------------


def _happened(time_s: object, ep: Episode) -> bool:
    """A scheduled event happened if the episode lasted until its time (unknown duration: assume it did)."""
    t, dur = _float(time_s), ep.metric("duration_s")
    return not (math.isfinite(t) and math.isfinite(dur)) or t < dur


def lead_brakes(ep: Episode) -> list[float]:
    """Decelerations (m/s²) of the lead's emergency stops that happened: the timed ones of the scenario
    that the episode lasted to, and the triggered ones (headway) the world fired."""
    out = [_float(b.get("decel_mps2")) for b in ep.scenario.get("lead_brakes") or ()
           if isinstance(b, dict) and b.get("headway_s") is None and _happened(b.get("time_s"), ep)]
    out += [_float(e.get("decel_mps2")) for e in ep.events if e.get("event") == "lead_brake"]
    return [d for d in out if math.isfinite(d)]


def lead_events(ep: Episode, limit_mps2: float | None) -> frozenset[str]:
    """The episode's lead-event classes (EVENT_CLASSES). With no stated limit every stop is 'beyond'."""
    out = set()
    brakes = lead_brakes(ep)
    if brakes:
        out.add(WITHIN if limit_mps2 is not None and max(brakes) <= limit_mps2 + 1e-9 else BEYOND)
    if any(e.get("event") == "cut_in" for e in ep.events):
        out.add(CUT_IN)
    if any(isinstance(w, dict) and _happened(w.get("time_s"), ep) for w in ep.scenario.get("stop_and_go") or ()):
        out.add(STOP_AND_GO)
    return frozenset(out or {NONE})


def in_envelope(classes: Iterable[str]) -> bool:
    """The guarantee covers lead braking up to the limit from the admitted set: not a stop beyond the
    limit, nor a cut-in (which puts a new lead at a gap the filter did not admit)."""
    c = set(classes)
    return BEYOND not in c and CUT_IN not in c


PRIMARY_ORDER = (BEYOND, CUT_IN, WITHIN, STOP_AND_GO, NONE)  # outside the envelope first


def primary_event(classes: Iterable[str]) -> str:
    """One class per episode, for a split whose rows add up: a stop beyond the limit, else a cut-in (both
    outside the envelope), else a stop within the limit, else stop-and-go waves, else none."""
    c = set(classes)
    return next(x for x in PRIMARY_ORDER if x in c or x == NONE)


def describe_events(ep: Episode) -> str:
    parts = []
    for b in ep.scenario.get("lead_brakes") or ():
        if isinstance(b, dict) and b.get("headway_s") is None and _happened(b.get("time_s"), ep):
            parts.append(f"stop {gnum(_float(b.get('decel_mps2')), 3)} m/s² at {gnum(_float(b.get('time_s')), 3)} s")
    for e in ep.events:
        if e.get("event") == "lead_brake":
            parts.append(f"stop {gnum(_float(e.get('decel_mps2')), 3)} m/s² at {gnum(_float(e.get('time_s')), 3)} s "
                         f"(truck {gnum(_float(e.get('speed_mps')), 3)} m/s, gap {gnum(_float(e.get('gap_m')), 3)} m)")
        elif e.get("event") == "cut_in":
            parts.append(f"cut-in to {gnum(_float(e.get('gap_m')), 3)} m at {gnum(_float(e.get('time_s')), 3)} s")
    if any(isinstance(w, dict) and _happened(w.get("time_s"), ep) for w in ep.scenario.get("stop_and_go") or ()):
        parts.append("stop-and-go")
    return "; ".join(parts) or "none"


# -- the section ----------------------------------------------------------------------------------------


@dataclass
class Distribution:
    """Per-episode Z_min and min-TTC of one controller (finished episodes), for the ECDF figure."""

    controller: str
    filtered: bool
    z_min: np.ndarray
    min_ttc_s: np.ndarray  # finite values only
    ttc_never: int  # episodes where the truck never closed in on the lead (TTC infinite)


@dataclass
class SafetySection:
    envelope_text: str
    summary: Table
    by_event: Table
    failures: Table
    distributions: list[Distribution] = field(default_factory=list)
    z_limit_m: float = 1.9
    caption: str = ""


def wants_section(run: RunData) -> bool:
    return bool(run.episodes) and (run.randomized or len(run.episodes) >= MIN_EPISODES)


def _controllers(run: RunData) -> list[str]:
    seen = dict.fromkeys(e.controller for e in run.episodes)
    order = [c for c in CONTROLLERS if c in seen and c in FILTERED] + [c for c in CONTROLLERS if c in seen
                                                                      and c not in FILTERED]
    return order + [c for c in seen if c not in order]


def _infeasible(e: Episode) -> bool:
    v = e.metric("infeasible_steps")
    return math.isfinite(v) and v > 0


def _pctile(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if len(x) else math.nan


def _lowest(values: Iterable[float]) -> str:
    finite = [v for v in values if math.isfinite(v)]
    return num(min(finite)) if finite else "—"


def safety_section(run: RunData) -> SafetySection | None:
    if not wants_section(run):
        return None
    env = envelope(run)
    lim = env.lead_decel_max_mps2
    z_limit = run.z0_m - GAP_TOL_M
    classes = {e.key: lead_events(e, lim) for e in run.episodes}
    ctls = _controllers(run)
    by_ctl: dict[str, list[Episode]] = {c: [] for c in ctls}
    for e in run.episodes:
        by_ctl[e.controller].append(e)

    rows, dists = [], []
    for c in ctls:
        eps = by_ctl[c]
        ok = [e for e in eps if e.ok]
        hit = sum(e.collided for e in ok)
        z = np.array([e.metric("z_min") for e in ok], dtype=float)
        ttc_all = np.array([e.metric("min_ttc_s") for e in ok], dtype=float)
        ttc = ttc_all[np.isfinite(ttc_all)]
        share = np.array([e.metric("intervention_share") for e in ok], dtype=float)
        infeas = sum(_infeasible(e) for e in ok)
        filtered = c in FILTERED
        dists.append(Distribution(c, filtered, z[np.isfinite(z)], ttc, int(np.sum(np.isposinf(ttc_all)))))
        rows.append([c, "on" if filtered else "off", count(len(ok)), count(len(eps) - len(ok)), rate_text(hit, len(ok)),
                     count(int(np.sum(~(z >= z_limit)))), _lowest(z.tolist()),
                     num(_pctile(z[np.isfinite(z)], 5)), num(_pctile(ttc, 5)), num(_pctile(ttc, 50)),
                     (num(float(np.mean(share[np.isfinite(share)])) * 100.0, 3) + " %")
                     if filtered and np.isfinite(share).any() else "—",
                     rate_text(infeas, len(ok)) if filtered else "—"])
    summary = Table(["Controller", "ECBF", "Episodes", "Errored", "Collisions (rate, 95 % Wilson CI)",
                     f"Z_min < {gnum(z_limit)} m", "Z_min min (m)", "Z_min 5th pct (m)", "min TTC 5th pct (s)",
                     "min TTC median (s)", "Interventions (mean share of steps)", "Infeasible episodes"], rows,
                    caption="Finished episodes per controller; a collision is a gap ≤ 0. The confidence interval "
                            "is Wilson's score interval: with 0 collisions in n episodes its upper bound is about "
                            "3.84/n. min TTC over the episodes where the truck closed in on the lead.")

    ev_rows = []
    for cls in EVENT_CLASSES:
        cells, z_on, z_off, inf_k, inf_n = [], [], [], 0, 0
        for c in ctls:
            ok = [e for e in by_ctl[c] if e.ok and primary_event(classes[e.key]) == cls]
            cells.append(short_rate(sum(e.collided for e in ok), len(ok)))
            (z_on if c in FILTERED else z_off).extend(e.metric("z_min") for e in ok)
            if c in FILTERED:
                inf_k, inf_n = inf_k + sum(_infeasible(e) for e in ok), inf_n + len(ok)
        if not any(c != "—" for c in cells):
            continue
        ev_rows.append([cls, *cells, _lowest(z_on), _lowest(z_off),
                        short_rate(inf_k, inf_n)])
    lim_txt = f"{gnum(lim)} m/s²" if lim is not None else "none stated"
    by_event = Table(["Lead event", *(f"{c}: collisions" for c in ctls), "lowest Z_min, ECBF on (m)",
                      "lowest Z_min, ECBF off (m)", "infeasible episodes, ECBF on"], ev_rows,
                     caption=f"By what happened to the lead (the world's triggered events), each episode in one "
                             f"row: an emergency stop beyond the stated limit ({lim_txt}), else a cut-in (both "
                             "outside the guarantee's envelope), else a stop within the limit, else stop-and-go "
                             "waves, else none of these (episodes.csv lists every event of each). Each cell: "
                             "collisions / episodes and, after ≤, the upper bound of the rate's 95 % Wilson "
                             "interval.")
    return SafetySection(envelope_text=_envelope_text(run, env, classes), summary=summary, by_event=by_event,
                         failures=_failures(run, classes), distributions=dists, z_limit_m=z_limit,
                         caption=f"{len(run.episodes)} episode(s) of {len(ctls)} controller(s)"
                                 + (" (a randomized campaign)" if run.randomized else "") + ".")


def _envelope_text(run: RunData, env: Envelope, classes: dict[str, frozenset[str]]) -> str:
    filt = [e for e in run.episodes if e.controller in FILTERED and e.ok]
    brakes = [d for e in filt for d in lead_brakes(e)]
    n_cut = sum(CUT_IN in classes[e.key] for e in filt)
    n_sg = sum(STOP_AND_GO in classes[e.key] for e in filt)
    inside = [e for e in filt if in_envelope(classes[e.key])]
    outside = [e for e in filt if not in_envelope(classes[e.key])]
    hit_in, hit_out = sum(e.collided for e in inside), sum(e.collided for e in outside)
    if env.lead_decel_max_mps2 is None:
        claim = (f"The run's filter has no stopping row ({env.source}): it states no lead deceleration it is safe "
                 "against, so every emergency stop below counts as beyond its envelope.")
    else:
        lim = env.lead_decel_max_mps2
        delay = f", with an actuator delay of {gnum(env.delay_s)} s" if env.delay_s else ""
        claim = (f"Guarantee: from every state the filter admits (stopping barrier h_s ≥ 0), the truck can stop "
                 f"behind a lead that brakes at any deceleration up to {gnum(lim)} m/s² (taken as at least the "
                 f"truck's own braking authority{delay}). It does not cover a lead braking harder, nor a cut-in, "
                 f"which puts a new lead at a gap the filter never admitted. The limit is from {env.source}"
                 + ("; the feasibility map (section ECBF) draws the stopping row's edge." if run.feasibility_png
                    else "."))
    n_within = sum(1 for d in brakes if env.lead_decel_max_mps2 is not None and d <= env.lead_decel_max_mps2 + 1e-9)
    tested = (f"Tested with the filter: {len(filt)} episode(s); {len(brakes)} emergency stop(s) of the lead"
              + (f" at {gnum(min(brakes), 3)}–{gnum(max(brakes), 3)} m/s² ({n_within} within the limit, "
                 f"{len(brakes) - n_within} beyond)" if brakes else "")
              + f", {n_cut} cut-in(s), {n_sg} with stop-and-go waves. Inside the envelope: {hit_in} collision(s) "
                f"in {len(inside)} episode(s) ({rate_text(hit_in, len(inside))}); outside it: {hit_out} in "
                f"{len(outside)}.")
    return claim + " " + tested


def _replay_source(run: RunData) -> tuple[str, str]:
    """The replay command's config argument, and what a caption must say about a placeholder in it."""
    cfg = run.run_dir / "config.yaml"
    if cfg.exists():
        return f"--config {cfg}", ""
    if run.manifest is not None:  # an `ecoassist run`, whose config the run directory does not hold
        name = f" ({run.config_name})" if run.config_name else ""
        return "--config CONFIG.yaml", f"CONFIG.yaml: the experiment config the run was made with{name}"
    return "--campaign CAMPAIGN.yaml", "CAMPAIGN.yaml: the campaign file the run was evaluated with"


def replay_command(run: RunData, key: str) -> str:
    return f"ecoassist evaluate --run {run.run_dir} {_replay_source(run)[0]} --only {key}"


def _failures(run: RunData, classes: dict[str, frozenset[str]]) -> Table:
    def rank(e: Episode) -> tuple:
        filt = e.controller in FILTERED
        return (not filt, not e.collided, not in_envelope(classes[e.key]), not _infeasible(e), e.key)

    bad = sorted((e for e in run.episodes if e.ok and (e.collided or _infeasible(e))), key=rank)
    rows = [[e.key, e.controller, ", ".join(sorted(classes[e.key])), describe_events(e),
             f"yes, at {num(e.metric('duration_s'))} s" if e.collided else "no",
             num(e.metric("z_min")), count(e.metric("infeasible_steps")), replay_command(run, e.key)]
            for e in bad[:FAILURE_ROWS]]
    n_coll = sum(e.collided for e in bad)
    cap = (f"{len(bad)} episode(s) collided or had infeasible filter steps ({n_coll} collided)"
           + (f"; the first {FAILURE_ROWS} shown (filtered collisions inside the envelope first), all of them in "
              "episodes.csv beside this report" if len(bad) > FAILURE_ROWS else "")
           + ". Each replays alone, with its trace, by the command in its row"
           + (f" ({note}; the run directory does not record it)" if (note := _replay_source(run)[1]) else "") + ".")
    if not bad:
        cap = "No episode collided or had an infeasible filter step."
    return Table(["Key", "Controller", "Lead events", "What happened", "Collision", "Z_min (m)", "Infeasible steps",
                  "Replay"], rows, caption=cap)


# -- the full list, as a file beside the report ---------------------------------------------------------

CSV_METRICS = ("duration_s", "distance_km", "mpg", "l_per_100km", "a_rms", "z_mean", "z_min", "collisions",
               "min_ttc_s", "shifts_per_km", "gear_refusals", "interventions", "intervention_share", "infeasible_steps",
               "jerk_rms", "reward_mean")


def episodes_csv(run: RunData, episodes: Sequence[Episode] | None = None) -> str:
    """Every episode, one row each: its key, condition, sampled scenario's lead events, status and metrics."""
    lim = envelope(run).lead_decel_max_mps2
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["key", "index", "controller", "seed", "cycle", "driver", "mass_kg", "grade_rad", "initial_gap_m",
                "status", "lead_events", "in_envelope", "lead_brakes_mps2", *CSV_METRICS, "trace", "error"])
    for e in run.episodes if episodes is None else episodes:
        cls = lead_events(e, lim)
        w.writerow([e.key, "" if e.index is None else e.index, e.controller, e.seed, e.cycle_name, e.driver,
                    repr(e.mass_kg), repr(e.grade_rad), repr(e.initial_gap_m), e.status, ";".join(sorted(cls)),
                    int(in_envelope(cls)), ";".join(f"{d:g}" for d in lead_brakes(e)),
                    *(repr(e.metric(k)) if e.ok else "" for k in CSV_METRICS), e.trace or "", e.error or ""])
    return buf.getvalue()
