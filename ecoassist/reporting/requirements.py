"""The validation requirements, as data: an id, the statement, and a pure function of the loaded run that
returns a status and the evidence. To add a requirement, write its check and append it to REQUIREMENTS.

Statuses: PASS (evidence complete, requirement met), FAIL (the evidence shows a violation), MISSING (the
evidence, or part of it, is absent), ERROR (an episode meant as evidence errored, or the check crashed).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ecoassist.reporting.data import FILTERED, Episode, RunData
from ecoassist.reporting.fmt import count, gnum, num, pct
from ecoassist.reporting.safety import WITHIN, envelope, in_envelope, lead_events, rate_text
from ecoassist.reporting.stats import condition_label, conditions, pct_change, stat

PASS, FAIL, MISSING, ERROR = "PASS", "FAIL", "MISSING", "ERROR"
NOT_SHOWN = "NOT SHOWN"  # a condition that does not exercise a requirement (never a verdict of its own)
STATUSES = (PASS, FAIL, MISSING, ERROR)

Outcome = tuple[str, str]  # (status, evidence)
MAX_LISTED_CONDITIONS = 6  # beyond this many, per-condition evidence is summarised


@dataclass(frozen=True)
class Requirement:
    id: str
    text: str
    check: Callable[[RunData], Outcome]


@dataclass(frozen=True)
class Verdict:
    id: str
    text: str
    status: str
    evidence: str


# -- helpers --------------------------------------------------------------------------------------------


def _settle(ok: Sequence[Episode], errors: Sequence[Episode], failed: bool) -> str:
    """A violation is a FAIL even on partial evidence; a PASS needs every relevant episode to have run."""
    if failed:
        return FAIL
    if not ok:
        return ERROR if errors else MISSING
    return ERROR if errors else PASS


def _errors_note(errors: Sequence[Episode]) -> str:
    if not errors:
        return ""
    return f"; {len(errors)} episode(s) errored (first: {errors[0].key}: {errors[0].error})"


def _keys(eps: Sequence[Episode], n: int = 3) -> str:
    ks = [e.key for e in eps[:n]]
    return ", ".join(ks) + (f" and {len(eps) - n} more" if len(eps) > n else "")


def _split(eps: Sequence[Episode]) -> tuple[list[Episode], list[Episode]]:
    return [e for e in eps if e.ok], [e for e in eps if not e.ok]


# -- the checks -----------------------------------------------------------------------------------------


def _r1_no_collision(run: RunData) -> Outcome:
    eps = run.select(controller="rl_ecbf")
    if not eps:
        return MISSING, "no rl_ecbf evaluation episodes"
    ok, errors = _split(eps)
    hit = [e for e in ok if e.collided]
    ev = f"{len(hit)} collision(s) in {len(ok)} finished rl_ecbf episode(s)"
    if hit:
        ev += f": {_keys(hit)}"
    return _settle(ok, errors, bool(hit)), ev + _errors_note(errors)


def _r2_min_gap(run: RunData) -> Outcome:
    z0 = run.z0_m
    limit = z0 - 0.1
    ok, errors = _split(run.select(controller="rl_ecbf"))
    if not ok:
        return _settle(ok, errors, False), "no finished rl_ecbf episodes" + _errors_note(errors)
    bad = [e for e in ok if not (e.metric("z_min") >= limit)]  # NaN counts as a violation
    worst = min(ok, key=lambda e: e.metric("z_min") if math.isfinite(e.metric("z_min")) else -math.inf)
    ev = (f"min Z_min = {num(worst.metric('z_min'))} m ({worst.key}); limit z0 − 0.1 m = {gnum(limit)} m "
          f"(z0 = {gnum(z0)} m) over {len(ok)} episode(s)")
    if bad:
        ev += f"; {len(bad)} below the limit"
    return _settle(ok, errors, bool(bad)), ev + _errors_note(errors)


def _worst(statuses: Sequence[str]) -> str:
    return next((s for s in (FAIL, ERROR, MISSING) if s in statuses), PASS)


def _per_condition(run: RunData, driver: str, judge: Callable[[tuple], tuple[str, str]]) -> tuple[list[str], str]:
    """`judge(condition) -> (status, text)` over every evaluated condition of `driver`: the statuses
    and the evidence (each text labelled with its condition when there are several)."""
    conds = conditions(run, driver)
    statuses, parts = [], []
    for c in conds:
        status, txt = judge(c)
        statuses.append(status)
        parts.append(f"[{condition_label(c)}] {txt}" if len(conds) > 1 else txt)
    if len(conds) <= MAX_LISTED_CONDITIONS:
        return statuses, "; ".join(parts)
    # many conditions (a randomized campaign): the tally, and the first few that did not pass
    tally = ", ".join(f"{statuses.count(s)} {s}" for s in (*STATUSES, NOT_SHOWN) if s in statuses)
    worst = [i for s in (FAIL, ERROR, MISSING) for i, x in enumerate(statuses) if x == s][:3]
    return statuses, (f"{len(conds)} conditions: {tally}" + ("; e.g. " + "; ".join(parts[i] for i in worst)
                                                             if worst else ""))


def _vs_baseline(metric: str, unit: str, better: Callable[[float, float], bool],
                 reference: str = "baseline") -> Callable[[RunData], Outcome]:
    """Conscientious driver, per condition: the mean over seeds of rl_ecbf against `reference` (the
    verdict); the other baselines are shown."""

    def check(run: RunData) -> Outcome:
        def judge(c: tuple) -> tuple[str, str]:
            rl = stat(run, "rl_ecbf", "conscientious", c, metric)
            refs = {k: stat(run, k, "conscientious", c, metric)
                    for k in ("baseline", "baseline_dwell", "baseline_tuned_ecbf")}
            base = refs[reference]
            if rl.n and base.n:
                ok = math.isfinite(rl.mean) and math.isfinite(base.mean) and better(rl.mean, base.mean)
                s = FAIL if not ok else (ERROR if rl.errors or base.errors else PASS)
            else:
                s = ERROR if (rl.errors or base.errors) else MISSING
            txt = f"rl_ecbf {rl.text()} (n={rl.n}) vs " + "; vs ".join(
                f"{k} {r.text()} ({pct(pct_change(rl.mean, r.mean))})" for k, r in refs.items()
                if r.n or k == reference) + f" {unit}"
            if rl.errors or base.errors:
                txt += f"; {rl.errors + base.errors} episode(s) errored"
            return s, txt

        statuses, evidence = _per_condition(run, "conscientious", judge)
        if not statuses:
            return MISSING, "no conscientious-driver evaluation episodes"
        return _worst(statuses), evidence

    return check


def _every_seed_dominates(run: RunData) -> Outcome:
    """Conscientious driver, per condition: each seed's rl_ecbf has MPG ≥ and a_rms ≤ the tuned baseline's."""

    def judge(c: tuple) -> tuple[str, str]:
        rl, _ = _split(run.select(controller="rl_ecbf", driver="conscientious", condition=c))
        tuned, _ = _split(run.select(controller="baseline_tuned_ecbf", driver="conscientious", condition=c))
        if not rl or not tuned:
            return MISSING, f"missing: {'rl_ecbf' if not rl else 'baseline_tuned_ecbf'}"
        t = tuned[0].metrics
        dom = [e for e in rl if e.metrics["mpg"] >= t["mpg"] and e.metrics["a_rms"] <= t["a_rms"]]
        return (PASS if len(dom) == len(rl) else FAIL,
                f"{len(dom)} of {len(rl)} seeds (tuned baseline: {t['mpg']:.2f} MPG, a_rms {t['a_rms']:.3f})")

    statuses, evidence = _per_condition(run, "conscientious", judge)
    if not statuses:
        return MISSING, "no conscientious-driver evaluation episodes"
    return _worst(statuses), evidence


def _r5_training(run: RunData) -> Outcome:
    if not run.train:
        return MISSING, "no training logs (train/seed*/)"
    total, n_eps, lacking, per_seed = 0, 0, [], []
    for s in run.train:
        counts = []
        if s.episodes is not None and "collision" in s.episodes:
            counts.append(int(sum(v > 0 for v in s.episodes["collision"] if math.isfinite(v))))
        if s.summary is not None and isinstance(s.summary.get("collisions"), int | float):
            counts.append(int(s.summary["collisions"]))
        if not counts:
            lacking.append(s.seed)
            continue
        total += max(counts)  # the log and the summary should agree; take the worse
        n_eps += s.n_episodes
        per_seed.append(f"seed {s.seed}: {max(counts)}")
    ev = f"{total} collision(s) in {n_eps} training episode(s) ({', '.join(per_seed) or 'no seed logged'})"
    if lacking:
        ev += f"; no collision record for seed(s) {', '.join(map(str, lacking))}"
    if total:
        return FAIL, ev
    return (MISSING if lacking else PASS), ev


def _r6_filter_prevents(run: RunData) -> Outcome:
    def judge(c: tuple) -> tuple[str, str]:
        by = {k: _split(run.select(controller=k, driver="distracted", condition=c))
              for k in ("baseline", "baseline_dwell", "rl", *FILTERED)}
        filt_ok = [e for k in FILTERED for e in by[k][0]]
        unf_ok = [e for k in ("baseline_dwell", "rl") for e in by[k][0]]
        errors = [e for k in ("baseline_dwell", "rl", *FILTERED) for e in by[k][1]]
        filt_hit = [e for e in filt_ok if e.collided]
        unf_hit = [e for e in unf_ok if e.collided]
        # the tuned baseline is judged where it ran, but older campaigns without it are not incomplete
        lacking = [k for k in ("baseline_ecbf", "rl_ecbf") if not by[k][0]] + ([] if unf_ok else ["baseline_dwell/rl"])
        if run.randomized and not unf_ok and not errors and not filt_hit:
            return NOT_SHOWN, "no unfiltered twin sampled for this scenario"  # only a share of them has one
        if filt_hit:
            s = FAIL
        elif lacking:
            s = ERROR if errors else MISSING
        elif not unf_hit:
            s = NOT_SHOWN  # the scenario does not exercise the filter: it neither passes nor fails R6
        else:
            s = ERROR if errors else PASS
        txt = ", ".join(_collision_summary(k, *by[k]) for k in by if by[k][0] or by[k][1])
        if s == NOT_SHOWN:
            txt += " — no unfiltered controller collided, so the filter's effect is not shown here"
        if lacking:
            txt += f"; missing: {', '.join(lacking)}"
        return s, txt

    statuses, evidence = _per_condition(run, "distracted", judge)
    if not statuses:
        return MISSING, "no distracted-driver evaluation episodes"
    # passes where at least one condition shows the filter preventing a collision and none fails
    worst = _worst(statuses)
    return (worst if worst != PASS or PASS in statuses else FAIL), evidence


def _collision_summary(controller: str, ok: list[Episode], errors: list[Episode]) -> str:
    hit = [e for e in ok if e.collided]
    s = f"{controller} {len(hit)}/{len(ok)} collided"
    if hit:
        s += " (at t = " + ", ".join(f"{num(e.metric('duration_s'))} s" for e in hit[:3]) + ")"
    if errors:
        s += f", {len(errors)} errored"
    return s


def _r7_interventions(run: RunData) -> Outcome:
    eps = [e for e in run.episodes if e.controller in FILTERED]
    ok, errors = _split(eps)
    if not ok:
        return _settle(ok, errors, False), "no finished filtered episodes" + _errors_note(errors)
    unreported = [e for e in ok if not all(k in e.metrics for k in ("interventions", "infeasible_steps"))]
    parts = []
    for ctl in FILTERED:
        for drv in sorted({e.driver for e in ok if e.controller == ctl}):
            g = [e for e in ok if e.controller == ctl and e.driver == drv]
            iv = sum(e.metric("interventions") for e in g)
            inf = sum(e.metric("infeasible_steps") for e in g)
            share = sum(e.metric("intervention_share") for e in g) / len(g) * 100.0
            parts.append(f"{ctl}/{drv}: {count(iv)} interventions (mean {num(share, 3)} % of steps), "
                         f"{count(inf)} infeasible step(s) in {len(g)} episode(s)")
    ev = "; ".join(parts)
    if unreported:
        ev += f"; not reported by {_keys(unreported)}"
    return _settle(ok, errors, bool(unreported)), ev + _errors_note(errors)


def _r8_fmu_check(run: RunData) -> Outcome:
    fc = run.fmu_check
    if fc is None:
        return MISSING, "no fmu_check.json"
    checks = [c for c in fc.get("checks") or [] if isinstance(c, dict)]
    failed = [str(c.get("name")) for c in checks if not c.get("passed")]
    static = [str(p) for p in fc.get("static_problems") or []]
    ok = bool(fc.get("passed")) and not failed and not static
    ev = f"{len(checks) - len(failed)}/{len(checks)} dynamic checks passed"
    ev += f"; failed: {', '.join(failed)}" if failed else ""
    ev += f"; static problems: {'; '.join(static)}" if static else "; no static problems"
    ev += f"; overall flag passed = {bool(fc.get('passed'))}"
    return (PASS if ok else FAIL), ev


def _r9_backtoback(run: RunData) -> Outcome:
    b = run.backtoback
    if b is None:
        return MISSING, "no ecbf/backtoback.json"
    tol = b.get("tolerance")
    errs = {k: b.get(k) for k in ("max_rel_err_c_vs_casadi", "max_rel_err_c_vs_hand")}
    within = all(isinstance(v, int | float) and isinstance(tol, int | float) and v <= tol for v in errs.values())
    ok = bool(b.get("passed")) and within
    ev = (f"max relative error C vs CasADi {gnum(errs['max_rel_err_c_vs_casadi'])}, C vs hand "
          f"{gnum(errs['max_rel_err_c_vs_hand'])}; tolerance {gnum(tol)}; {count(b.get('n_states'))} states; "
          f"passed = {bool(b.get('passed'))}")
    return (PASS if ok else FAIL), ev


def _r10_guarantee(run: RunData) -> Outcome:
    """The filter's stated envelope: no collision of a filtered controller where the lead braked at most
    at the stated limit (stops beyond it and cut-ins, which start outside the admitted set, are not judged)."""
    env = envelope(run)
    lim = env.lead_decel_max_mps2
    if lim is None:
        return MISSING, f"the filter has no stopping row ({env.source}): it states no lead-braking limit"
    eps = [e for e in run.episodes if e.controller in FILTERED]
    if not eps:
        return MISSING, "no filtered evaluation episodes"
    cls = {e.key: lead_events(e, lim) for e in eps}
    inside = [e for e in eps if in_envelope(cls[e.key])]
    ok, errors = _split(inside)
    stops = [e for e in ok if WITHIN in cls[e.key]]
    hit = [e for e in ok if e.collided]
    ev = (f"{len(hit)} collision(s) in {len(ok)} filtered episode(s) with the lead braking at most {gnum(lim)} m/s² "
          f"({len(stops)} with an emergency stop within the limit, {len(stops) - sum(e.collided for e in stops)} "
          f"of them without collision); collision rate {rate_text(len(hit), len(ok))}; {len(eps) - len(inside)} "
          f"episode(s) outside the envelope (stops beyond the limit, "
          f"cut-ins) not judged; limit from {env.source}")
    if hit:
        return FAIL, ev + f": {_keys(hit)}" + _errors_note(errors)
    if ok and not stops:
        return (ERROR if errors else MISSING), ev + "; no emergency stop of the lead within the limit was tested" + \
            _errors_note(errors)
    return _settle(ok, errors, False), ev + _errors_note(errors)


def _r11_bound(run: RunData) -> Outcome:
    """Informational: how far rl_ecbf is below the bound at its own a_rms; FAIL when any controller beats the
    bound (then the bound, not the controller, is wrong)."""
    from ecoassist.bound.front import place
    from ecoassist.reporting.content import bound_records

    if not run.bound:
        return MISSING, "no bound/*.json (run `ecoassist bound --run RUN`)"
    statuses, parts = [], []
    for res in run.bound:
        placed = place(res, bound_records(run))
        label = f"[{res['cycle']}, {res['driver']}, {res['mass_kg']:g} kg{', coarse' if res.get('coarse') else ''}]"
        beat = [c["controller"] for c in placed if c["beats_bound"]]
        rl = [c for c in placed if c["kind"] == "rl_ecbf"]
        tgt, ref = res["at_target"], res["reference"]
        txt = (f"{label} bound at {ref['controller']}'s a_rms {res['target_a_rms']:.3f}: {tgt['mpg']:.2f} MPG "
               f"({pct(100.0 * (tgt['mpg'] / ref['mpg'] - 1.0))} over {ref['mpg']:.2f})")
        if rl:
            below = [c["below_bound_pct"] for c in rl]
            way = [c["way_pct"] for c in rl]
            txt += (f"; rl_ecbf ({len(rl)} seeds) within {min(below):.1f}–{max(below):.1f} % of the bound at its "
                    f"a_rms, {min(way):.1f}–{max(way):.1f} % of the way from the baseline (IDM only) to it")
        txt += _tier_b_note(res.get("tier_b"))
        if beat:
            txt += f"; BEATEN by {', '.join(beat)}: the bound is wrong"
        statuses.append(FAIL if beat else (PASS if rl else MISSING))
        parts.append(txt)
    return _worst(statuses), "; ".join(parts)


def _tier_b_note(tier_b: dict | None) -> str:
    """Tier B of the same episode (the paper's reward): where rl_ecbf is on the way from the literal baseline to
    its relaxed optimum (informational; a receding-window estimate over a whole cycle is no strict bound)."""
    if not tier_b or not tier_b.get("relaxed"):
        return ""
    what = "receding-window relaxed optimum, not strict" if tier_b.get("receding") else "relaxed optimum"
    txt = f"; Tier B (eq. 1, {what}): {tier_b['relaxed']['reward_mean']:.4f} per step"
    way = [c["way_pct"] for c in tier_b.get("controllers") or [] if c["kind"] == "rl_ecbf"]
    if way:
        txt += f", rl_ecbf {min(way):.1f}–{max(way):.1f} % of the way from the baseline to it"
    return txt


REQUIREMENTS: tuple[Requirement, ...] = (
    Requirement("R1", "No collision for rl_ecbf in any evaluation episode.", _r1_no_collision),
    Requirement("R2", "Minimum gap Z_min ≥ z0 − 0.1 m for rl_ecbf in every evaluation episode.", _r2_min_gap),
    Requirement("R3", "Conscientious driver: MPG of rl_ecbf ≥ MPG of baseline (IDM only, the paper's literal "
                "per-step fuel-optimal gear).", _vs_baseline("mpg", "mpg", operator.ge)),
    Requirement("R3b", "Conscientious driver: MPG of rl_ecbf ≥ MPG of baseline_tuned_ecbf (the same with a "
                "minimum dwell between shifts tuned on the validation episodes, behind the same filter: the "
                "sincere baseline).", _vs_baseline("mpg", "mpg", operator.ge, "baseline_tuned_ecbf")),
    Requirement("R4", "Conscientious driver: a_rms of rl_ecbf ≤ a_rms of baseline (IDM only).",
                _vs_baseline("a_rms", "m/s²", operator.le)),
    Requirement("R4b", "Conscientious driver: a_rms of rl_ecbf ≤ a_rms of baseline_tuned_ecbf.",
                _vs_baseline("a_rms", "m/s²", operator.le, "baseline_tuned_ecbf")),
    Requirement("R4c", "Conscientious driver: every seed's rl_ecbf has MPG ≥ and a_rms ≤ baseline_tuned_ecbf "
                "(it dominates the sincere baseline).", _every_seed_dominates),
    Requirement("R5", "Zero collisions during training (all seeds).", _r5_training),
    Requirement("R6", "Distracted driver: the unfiltered controllers (baseline_dwell or rl) collide while rl_ecbf "
                "and baseline_ecbf do not — the filter is what prevents it.", _r6_filter_prevents),
    Requirement("R7", "Filter interventions and infeasible steps reported for each filtered episode "
                "(informational).", _r7_interventions),
    Requirement("R8", "The FMU check passed.", _r8_fmu_check),
    Requirement("R9", "ECBF generated C back-to-back against CasADi and the hand derivation within tolerance.",
                _r9_backtoback),
    Requirement("R10", "0 collisions with the filter (baseline_ecbf, baseline_tuned_ecbf, rl_ecbf, the SB3 peers) "
                "for lead braking up to the stated limit (the stopping row's), emergency stops included.",
                _r10_guarantee),


    Requirement("R11", "rl_ecbf within X % of the optimal-control bound at its own tracking (informational; "
                "FAIL only when a controller beats the bound, which would make the bound wrong).", _r11_bound),
)


def evaluate(run: RunData, requirements: Sequence[Requirement] = REQUIREMENTS) -> list[Verdict]:
    out = []
    for r in requirements:
        try:
            status, evidence = r.check(run)
        except Exception as exc:  # a check that crashes on odd data is reported, never fatal
            status, evidence = ERROR, f"the check raised {type(exc).__name__}: {exc}"
        out.append(Verdict(r.id, r.text, status, evidence))
    return out
