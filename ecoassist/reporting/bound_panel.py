"""The bound's panel: the MPG vs a_rms front of the optimal-control bound (ecoassist/bound) with a run's
controllers placed on it, and the paper's claimed gain drawn relative to the reference baseline.
Made from the result dict of `ecoassist bound` only (data first, pictures second)."""

from __future__ import annotations

import matplotlib as mpl
from matplotlib.figure import Figure

from ecoassist.reporting.style import BASE_COLOR, SEED_COLORS

PAPER_GAIN = 0.0634  # the paper's MPG gain of its agent over its baseline (+6.34 %)
RC = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7, "axes.grid": True,
      "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False}


def front_figure(result: dict, figsize: tuple[float, float] = (8.0, 4.8)) -> Figure:
    front = sorted(result["front"], key=lambda q: q["a_rms"])
    ref = result["reference"]
    with mpl.rc_context(RC):
        fig = Figure(figsize=figsize)
        ax = fig.subplots(gridspec_kw={"left": 0.08, "right": 0.68, "top": 0.9, "bottom": 0.12})
        ax.plot([q["a_rms"] for q in front], [q["mpg"] for q in front], "-o", color="#1f4e79", ms=3,
                label="bound, Tier A (DP model)")
        sims = [q["resim"] for q in front if q.get("resim")]
        if sims:
            ax.plot([r["a_rms"] for r in sims], [r["mpg"] for r in sims], "s", color="#1f4e79", mfc="none", ms=4,
                    label="its policies on the FMU")
        ax.axhline(ref["mpg"] * (1 + PAPER_GAIN), color="#a01212", ls="--", lw=0.9,
                   label=f"paper's +{100 * PAPER_GAIN:.2f} % on {ref['controller']}")
        literal = [c for c in result.get("controllers", []) if c.get("kind") == "baseline"]
        if literal:  # the paper's own comparison: its agent against IDM only
            ax.axhline(literal[0]["mpg"] * (1 + PAPER_GAIN), color="#a01212", ls=":", lw=0.9,
                       label=f"paper's +{100 * PAPER_GAIN:.2f} % on IDM only")
        ax.plot([ref["a_rms"]], [ref["mpg"]], "D", color=BASE_COLOR, ms=5, label=f"{ref['controller']} (reference)")
        markers = {"baseline": ("v", "#4b5563"), "baseline_dwell": ("^", "#9ca3af"),
                   "baseline_tuned_ecbf": ("s", "#111827")}
        for c in result.get("controllers", []):
            kind = c.get("kind", c["controller"])
            if kind == ref["controller"]:
                continue
            if kind.startswith("rl"):
                color = SEED_COLORS[int(c.get("seed", 0)) % len(SEED_COLORS)]
                marker = "o" if kind == "rl_ecbf" else "x"
            else:
                marker, color = markers.get(kind, ("^", BASE_COLOR))
            ax.plot([c["a_rms"]], [c["mpg"]], marker, color=color, ms=4, label=c["controller"])
        tier_b = result.get("tier_b")
        if tier_b:  # the reward's optimum (Tier B) on the same episode: relaxed, and rounded on the FMU
            b, f = tier_b["relaxed"], tier_b["rounded_fmu"]
            if b:  # None where no relaxed solve converged: no bound to draw
                ax.plot([b["a_rms"]], [b["mpg"]], "P", color="#7c3aed", ms=6,
                        label=f"Tier B relaxed optimum (reward {b['reward_mean']:.3f})")
            ax.plot([f["a_rms"]], [f["mpg"]], "X", color="#7c3aed", ms=6,
                    label=f"Tier B rounded, on the FMU (reward {f['reward_mean']:.3f})")
        tgt = result["at_target"]
        ax.plot([tgt["a_rms"]], [tgt["mpg"]], "*", color="#1f4e79", ms=9, label="bound at the reference's a_rms")
        ax.set_xlabel("a_rms (m/s²)")
        ax.set_ylabel("MPG")
        coarse = " (coarse grid)" if result.get("coarse") else ""
        ax.set_title(f"Optimal-control bound{coarse}: {result['cycle']}, {result['driver']}, {result['mass_kg']:g} kg")
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    return fig


def tier_b_front_figure(result: dict, figsize: tuple[float, float] = (8.0, 4.8)) -> Figure:
    """Tier B's points (eq. 1 maximised at scaled tracking weights, labelled by the factor): the relaxed optima
    on the NLP's model, their rounded schedules on the FMU, the reference and the run's controllers on the
    same episode (one legend entry per controller kind, the seeds in their colours). Not joined by a line:
    eq. 1's optima need not be ordered in a_rms (its tracking term saturates, a_rms does not)."""
    front = sorted(result["front"], key=lambda q: q["factor"])
    ref = result["reference"]
    part = f"first {result['end_s']:g} s of " if result.get("end_s") else ""
    with mpl.rc_context(RC):
        fig = Figure(figsize=figsize)
        ax = fig.subplots(gridspec_kw={"left": 0.08, "right": 0.7, "top": 0.88, "bottom": 0.12})
        relaxed = [q for q in front if q["relaxed"]]
        ax.plot([q["relaxed"]["a_rms"] for q in relaxed], [q["relaxed"]["mpg"] for q in relaxed], "P",
                color="#7c3aed", ms=6, ls="none", label="Tier B relaxed optima (NLP model)")
        for q in relaxed:
            ax.annotate(f"F={q['factor']:g}", (q["relaxed"]["a_rms"], q["relaxed"]["mpg"]), fontsize=6,
                        xytext=(4, 3), textcoords="offset points", color="#7c3aed")
        ax.plot([q["schedule_fmu"]["a_rms"] for q in front], [q["schedule_fmu"]["mpg"] for q in front], "X",
                color="#7c3aed", mfc="none", ms=5, ls="none", label="their rounded schedules on the FMU")
        ax.plot([ref["a_rms"]], [ref["mpg"]], "D", color=BASE_COLOR, ms=5, label=f"{ref['controller']} (reference)")
        seen: set[str] = set()
        for c in sorted(result.get("controllers", []), key=lambda c: (c["kind"], c.get("seed", 0))):
            kind = c["kind"]
            if kind == ref["controller"]:
                continue
            seeded = kind.startswith(("rl", "sb3"))
            color = SEED_COLORS[int(c.get("seed", 0)) % len(SEED_COLORS)] if seeded else "#4b5563"
            marker = "x" if c.get("outside_class") else "o" if seeded else "s"
            label = kind + (" (unfiltered)" if c.get("outside_class") else "") + (", seeds" if seeded else "")
            ax.plot([c["a_rms"]], [c["mpg"]], marker, color=color, ms=4, ls="none",
                    label="_nolegend_" if kind in seen else label)
            seen.add(kind)
        ax.set_xlabel("a_rms (m/s²)")
        ax.set_ylabel("MPG")
        ax.set_title(f"Tier B at eq. 1's tracking weight x F\n{part}{result['cycle']}, {result['driver']}, "
                     f"{result['mass_kg']:g} kg")
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    return fig
