"""Matplotlib versions of the report figures for the PDF, drawn as SVG and placed by the typesetter
(ecoassist/reporting/pdf.py), which also sets their titles and captions. Figures are made with
`matplotlib.figure.Figure` directly, not pyplot, so no GUI backend or global figure registry is involved."""

from __future__ import annotations

import io
import textwrap

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

from ecoassist.reporting.content import DwellSweep, EpisodeFigure, TrainCurve
from ecoassist.reporting.data import Trace, numeric
from ecoassist.reporting.style import BASE_COLOR, MAIN_COLORS, SEED_COLORS

WIDTH_IN = 10.4  # the text width of the PDF's A4 landscape page: figures are placed at their own size
RC = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7, "xtick.labelsize": 7,
      "ytick.labelsize": 7, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
      "axes.spines.right": False, "lines.linewidth": 1.1}


def _col(tr: Trace, name: str) -> np.ndarray:
    return numeric(tr, name, len(tr["time_s"])).astype(float)


def svg(fig: Figure) -> bytes:
    """Vector graphics, text as outlines (the typesetter needs no matplotlib fonts to place it); cropped to
    what is drawn, so that legends beside the axes are never cut off."""
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight", pad_inches=0.04)
    return buf.getvalue()


def episode_figure(f: EpisodeFigure) -> Figure:
    assert f.main_trace is not None and f.main is not None
    with mpl.rc_context(RC):
        fig = Figure(figsize=(WIDTH_IN, 6.0))
        axs = fig.subplots(4, 1, sharex=True, gridspec_kw={"left": 0.07, "right": 0.8, "top": 0.96,
                                                            "bottom": 0.08, "hspace": 0.38})
        tr, t = f.main_trace, _col(f.main_trace, "time_s")
        ov = f.overlay_trace
        name = f.overlay.controller if f.overlay else ""
        tb = _col(ov, "time_s") if ov is not None else None

        a = axs[0]
        a.plot(t, _col(tr, "speed"), color=MAIN_COLORS["speed"], label="ego speed (rl_ecbf)")
        a.plot(t, _col(tr, "lead_speed"), color=MAIN_COLORS["lead"], ls=":", label="lead speed")
        if ov is not None:
            a.plot(tb, _col(ov, "speed"), color=BASE_COLOR, lw=0.8, label=f"ego speed ({name})")
        a.set_ylabel("speed (m/s)")
        g = a.twinx()
        g.spines["right"].set_visible(True)
        g.grid(False)
        g.plot(t, _col(tr, "gap"), color=MAIN_COLORS["gap"], label="gap (rl_ecbf)")
        if ov is not None:
            g.plot(tb, _col(ov, "gap"), color=BASE_COLOR, lw=0.8, ls="--", label=f"gap ({name})")
        if f.stars:
            g.plot([s.time_s for s in f.stars], [s.gap_m for s in f.stars], marker="*", ms=14, color="#d62728",
                   mec="#7f0000", ls="none", zorder=5,
                   label="collision: " + ", ".join(s.label.split(": ")[-1] for s in f.stars))
        g.set_ylabel("gap (m)")
        h1, l1 = a.get_legend_handles_labels()
        h2, l2 = g.get_legend_handles_labels()
        a.legend(h1 + h2, ["\n".join(textwrap.wrap(x, 34)) for x in l1 + l2], loc="upper left",
                 bbox_to_anchor=(1.07, 1.0), frameon=False)
        a.set_title("(A) speed and gap", loc="left")

        b = axs[1]
        iv = _col(tr, "intervened") > 0.5
        b.fill_between(t, 0, 1, where=iv, transform=b.get_xaxis_transform(), color="#d62728", alpha=0.15,
                       lw=0, step="mid", label="ECBF intervened")
        b.plot(t, _col(tr, "torque_proposed") / 1e3, color=MAIN_COLORS["proposed"], ls=":", label="proposed")
        b.plot(t, _col(tr, "torque_applied") / 1e3, color=MAIN_COLORS["applied"], label="applied")
        b.set_ylabel("torque (kN·m)")
        b.set_title("(B) wheel torque: proposed vs applied (ECBF)", loc="left")
        b.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)

        c = axs[2]
        c.step(t, _col(tr, "gear"), where="post", color=MAIN_COLORS["gear"], label="gear (rl_ecbf)")
        if ov is not None:
            c.step(tb, _col(ov, "gear"), where="post", color=BASE_COLOR, lw=0.8, label=f"gear ({name})")
        c.set_ylabel("gear")
        c.yaxis.get_major_locator().set_params(integer=True)
        c.set_title("(C) gear", loc="left")
        c.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)

        d = axs[3]
        d.plot(t, _col(tr, "a_des"), color=MAIN_COLORS["a_des"], ls=":", label="demanded")
        d.plot(t, _col(tr, "accel"), color=MAIN_COLORS["accel"], label="actual (rl_ecbf)")
        if ov is not None:
            d.plot(tb, _col(ov, "accel"), color=BASE_COLOR, lw=0.8, label=f"actual ({name})")
        d.set_ylabel("accel. (m/s²)")
        d.set_xlabel("time (s)")
        d.set_title("(D) acceleration: demanded vs actual", loc="left")
        d.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        tf = t[np.isfinite(t)]
        if len(tf) > 1 and tf.max() > tf.min():
            axs[0].set_xlim(float(tf.min()), float(tf.max()))  # shared: sets all four
    return fig


def training_figure(curves: list[TrainCurve], reference: float | None = None) -> Figure:
    """`reference`: the tuned baseline's validation reward, drawn as a line in the validation panel."""
    with mpl.rc_context(RC):
        fig = Figure(figsize=(WIDTH_IN, 5.6))
        gs = fig.add_gridspec(4, 1, left=0.07, right=0.88, top=0.97, bottom=0.08, hspace=0.3,
                              height_ratios=[1, 1, 0.6, 1])
        axs = [fig.add_subplot(gs[0])]
        axs += [fig.add_subplot(gs[i], sharex=axs[0]) for i in (1, 2)]
        val_ax = fig.add_subplot(gs[3])
        for i, c in enumerate(curves):
            col = SEED_COLORS[i % len(SEED_COLORS)]
            mk = "o" if len(c.episode) <= 60 else None
            axs[0].plot(c.episode, c.ret, color=col, marker=mk, ms=2.5, label=f"seed {c.seed}")
            axs[1].plot(c.episode, c.mpg, color=col, marker=mk, ms=2.5)
            axs[2].step(c.episode, c.cum_collisions, where="post", color=col)
            if c.mpo_start is not None:
                for ax in axs:
                    ax.axvline(c.mpo_start - 0.5, color=col, ls="--", lw=0.8)
            if len(c.val_steps):
                val_ax.plot(c.val_steps, c.val_reward, color=col, marker=".", ms=4, lw=1)
                if c.kept is not None:
                    val_ax.plot(*c.kept, "o", mfc="none", mec=col, ms=9, mew=1.3)
        axs[0].set_ylabel("return")
        axs[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        axs[1].set_ylabel("MPG")
        axs[2].set_ylabel("cum. collisions")
        axs[2].set_ylim(bottom=0, top=max(1.0, max((float(c.cum_collisions.max()) for c in curves if
                                                    len(c.cum_collisions)), default=0.0) * 1.1))
        axs[2].set_xlabel("training episode")
        for ax in axs[:2]:
            ax.tick_params(labelbottom=False)
        if reference is not None:
            val_ax.axhline(reference, color="0.45", lw=1.2, ls="-", zorder=0)
            val_ax.annotate("tuned baseline", (1.0, reference), xycoords=("axes fraction", "data"),
                            xytext=(4, 0), textcoords="offset points", va="center", fontsize=7, color="0.35")
        val_ax.set_ylabel("validation reward")
        val_ax.set_xlabel("agent step")
    return fig


SWEEP_PANELS = (("reward", "validation reward"), ("mpg", "MPG"), ("a_rms", "a_rms (m/s²)"))


def dwell_sweep_figure(sw: DwellSweep) -> Figure:
    """Validation reward, MPG and a_rms against the baseline's dwell; ringed: the chosen dwell, dotted:
    baseline_ecbf's (continuity)."""
    with mpl.rc_context(RC):
        fig = Figure(figsize=(WIDTH_IN, 3.2))
        axs = fig.subplots(1, 3, gridspec_kw={"left": 0.07, "right": 0.97, "top": 0.9, "bottom": 0.16,
                                              "wspace": 0.3})
        chosen = np.isclose(sw.dwell_s, sw.chosen_s) if sw.chosen_s is not None else np.zeros(len(sw.dwell_s), bool)
        for ax, (attr, label) in zip(axs, SWEEP_PANELS, strict=True):
            y = getattr(sw, attr)
            ax.plot(sw.dwell_s, y, color=MAIN_COLORS["speed"], marker="o", ms=4)
            if chosen.any():
                ax.plot(sw.dwell_s[chosen], y[chosen], "o", mfc="none", mec="#d62728", ms=11, mew=1.5,
                        label=f"chosen: {sw.chosen_s:g} s")
            if sw.continuity_s is not None:
                ax.axvline(sw.continuity_s, color=BASE_COLOR, ls=":", lw=1,
                           label=f"baseline_ecbf: {sw.continuity_s:g} s")
            ax.set_xlabel("dwell (s)")
            ax.set_title(label, loc="left")
        axs[0].legend(loc="best", frameon=False)
    return fig
