"""Interactive plotly figures for the HTML report (shared, zoomable x axes). Each returns a `<div>` that
relies on plotly.js being loaded once by the page."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ecoassist.reporting.content import DwellSweep, EpisodeFigure, TrainCurve
from ecoassist.reporting.data import Trace, numeric
from ecoassist.reporting.style import BASE_COLOR, MAIN_COLORS, SEED_COLORS

_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "svg"}}
_FONT = {"family": "Inter, Segoe UI, Helvetica, Arial, sans-serif", "size": 12}


def _col(tr: Trace, name: str) -> np.ndarray:
    # float32 halves the embedded size; plotting precision does not need more
    return numeric(tr, name, len(tr["time_s"])).astype(np.float32)


def _legend(row: int) -> str:
    return "legend" if row == 1 else f"legend{row}"


def _div(fig: go.Figure) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, config=_CONFIG)


def episode_figure(f: EpisodeFigure) -> str:
    assert f.main_trace is not None and f.main is not None
    tr, t = f.main_trace, _col(f.main_trace, "time_s")
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.035,
                        specs=[[{"secondary_y": True}], [{"secondary_y": True}], [{}], [{}]],
                        subplot_titles=("(A) speed and gap", "(B) wheel torque: proposed vs applied (ECBF)",
                                        "(C) gear", "(D) acceleration: demanded vs actual"))

    def line(row: int, x, y, name: str, color: str, *, dash: str = "solid", width: float = 1.6,
             secondary: bool = False, shape: str = "linear") -> None:
        fig.add_trace(go.Scatter(x=x, y=y, name=name, mode="lines", legend=_legend(row),
                                 line={"color": color, "dash": dash, "width": width, "shape": shape}),
                      row=row, col=1, secondary_y=secondary if row <= 2 else None)

    line(1, t, _col(tr, "speed"), "ego speed (rl_ecbf) [m/s]", MAIN_COLORS["speed"])
    line(1, t, _col(tr, "lead_speed"), "lead speed [m/s]", MAIN_COLORS["lead"], dash="dot")
    line(1, t, _col(tr, "gap"), "gap (rl_ecbf) [m]", MAIN_COLORS["gap"], secondary=True)
    fig.add_trace(go.Scatter(x=t, y=_col(tr, "intervened"), name="ECBF intervened", mode="lines",
                             line={"width": 0, "shape": "hv"}, fill="tozeroy",
                             fillcolor="rgba(214, 39, 40, 0.15)", hoverinfo="skip", legend=_legend(2)),
                  row=2, col=1, secondary_y=True)
    line(2, t, _col(tr, "torque_proposed") / 1000.0, "torque proposed [kN·m]", MAIN_COLORS["proposed"], dash="dot")
    line(2, t, _col(tr, "torque_applied") / 1000.0, "torque applied [kN·m]", MAIN_COLORS["applied"])
    line(3, t, _col(tr, "gear"), "gear (rl_ecbf)", MAIN_COLORS["gear"], shape="hv")
    line(4, t, _col(tr, "a_des"), "a demanded [m/s²]", MAIN_COLORS["a_des"], dash="dot")
    line(4, t, _col(tr, "accel"), "a actual (rl_ecbf) [m/s²]", MAIN_COLORS["accel"])
    if f.overlay_trace is not None and f.overlay is not None:
        ot, name = f.overlay_trace, f.overlay.controller
        tb = _col(ot, "time_s")
        kw = {"color": BASE_COLOR, "width": 1.1}
        line(1, tb, _col(ot, "speed"), f"ego speed ({name}) [m/s]", **kw)
        line(1, tb, _col(ot, "gap"), f"gap ({name}) [m]", dash="dash", secondary=True, **kw)
        line(3, tb, _col(ot, "gear"), f"gear ({name})", shape="hv", **kw)
        line(4, tb, _col(ot, "accel"), f"a actual ({name}) [m/s²]", **kw)
    if f.stars:  # one legend entry for all collisions; the hover names the run
        fig.add_trace(go.Scatter(x=[s.time_s for s in f.stars], y=[s.gap_m for s in f.stars],
                                 text=[s.label for s in f.stars], name="collision (unfiltered run)", mode="markers",
                                 legend=_legend(1), hovertemplate="%{text}<br>t = %{x:.1f} s, gap = %{y:.2f} m",
                                 marker={"symbol": "star", "size": 16, "color": "#d62728",
                                         "line": {"color": "#7f0000", "width": 1}}),
                      row=1, col=1, secondary_y=True)
    fig.update_yaxes(title_text="speed (m/s)", row=1, col=1, secondary_y=False)
    fig.update_yaxes(title_text="gap (m)", row=1, col=1, secondary_y=True, showgrid=False, tickmode="auto",
                     rangemode="tozero")
    fig.update_yaxes(title_text="torque (kN·m)", row=2, col=1, secondary_y=False)
    fig.update_yaxes(range=[0, 1], visible=False, row=2, col=1, secondary_y=True, fixedrange=True)
    fig.update_yaxes(title_text="gear", row=3, col=1, dtick=1)
    fig.update_yaxes(title_text="accel. (m/s²)", row=4, col=1)
    fig.update_xaxes(title_text="time (s)", row=4, col=1)
    fig.update_xaxes(domain=[0.0, 0.76])
    # one legend beside each panel, as in the PDF, rather than one long legend under the figure
    fig.update_layout({_legend(r): {"x": 0.85, "xanchor": "left", "y": fig.get_subplot(r, 1).yaxis.domain[1],
                                    "yanchor": "top", "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0)",
                                    "tracegroupgap": 0}
                       for r in range(1, 5)})
    fig.update_layout(height=1040, template="plotly_white", font=_FONT, hovermode="x unified",
                      margin={"l": 70, "r": 20, "t": 40, "b": 50})
    fig.update_annotations(font={"size": 13}, xanchor="left", x=0)
    return _div(fig)


def training_figure(curves: list[TrainCurve], reference: float | None = None) -> str:
    """`reference`: the tuned baseline's validation reward, drawn as a line in the validation panel."""
    fig = make_subplots(rows=4, cols=1, vertical_spacing=0.07,
                        subplot_titles=("episode return", "episode MPG", "cumulative collisions (should stay 0)",
                                        "mean validation reward (deterministic policy); ringed: kept; grey: the "
                                        "tuned baseline"))
    if reference is not None:
        fig.add_hline(y=reference, line={"color": "#777", "width": 1.5}, row=4, col=1)
    for i, c in enumerate(curves):
        color = SEED_COLORS[i % len(SEED_COLORS)]
        mode = "lines+markers" if len(c.episode) <= 60 else "lines"
        for row, y, shape in ((1, c.ret, "linear"), (2, c.mpg, "linear"), (3, c.cum_collisions, "hv")):
            fig.add_trace(go.Scatter(x=c.episode, y=np.asarray(y, dtype=float), name=f"seed {c.seed}", mode=mode,
                                     legendgroup=f"seed{c.seed}", showlegend=row == 1,
                                     line={"color": color, "width": 1.5, "shape": shape}, marker={"size": 4}),
                          row=row, col=1)
        if c.mpo_start is not None:  # the first MPO episode; before it, the warm start
            for row in (1, 2, 3):
                fig.add_vline(x=c.mpo_start - 0.5, line={"color": color, "dash": "dash", "width": 1}, row=row, col=1)
        if len(c.val_steps):
            fig.add_trace(go.Scatter(x=c.val_steps, y=c.val_reward, name=f"seed {c.seed}", mode="lines+markers",
                                     legendgroup=f"seed{c.seed}", showlegend=False,
                                     line={"color": color, "width": 1.5}, marker={"size": 4}), row=4, col=1)
            if c.kept is not None:
                fig.add_trace(go.Scatter(x=[c.kept[0]], y=[c.kept[1]], mode="markers",
                                         name=f"seed {c.seed}: kept", legendgroup=f"seed{c.seed}", showlegend=False,
                                         marker={"size": 12, "color": "rgba(0,0,0,0)",
                                                 "line": {"color": color, "width": 2}}), row=4, col=1)
    fig.update_yaxes(title_text="return", row=1, col=1)
    fig.update_yaxes(title_text="MPG", row=2, col=1)
    fig.update_yaxes(title_text="collisions", row=3, col=1, rangemode="tozero")
    fig.update_xaxes(matches="x", row=2, col=1)
    fig.update_xaxes(matches="x", row=3, col=1)
    fig.update_xaxes(title_text="training episode", row=3, col=1)
    fig.update_xaxes(title_text="agent step", row=4, col=1)
    fig.update_yaxes(title_text="reward", row=4, col=1)
    fig.update_layout(height=940, template="plotly_white", font=_FONT, hovermode="x unified",
                      margin={"l": 70, "r": 30, "t": 40, "b": 50})
    fig.update_annotations(font={"size": 13}, xanchor="left", x=0)
    return _div(fig)


def dwell_sweep_figure(sw: DwellSweep) -> str:
    panels = (("reward", "validation reward"), ("mpg", "MPG"), ("a_rms", "a_rms (m/s²)"))
    fig = make_subplots(rows=1, cols=3, horizontal_spacing=0.08, subplot_titles=[t for _, t in panels])
    chosen = np.isclose(sw.dwell_s, sw.chosen_s) if sw.chosen_s is not None else np.zeros(len(sw.dwell_s), bool)
    for j, (attr, label) in enumerate(panels, start=1):
        y = np.asarray(getattr(sw, attr), dtype=float)
        fig.add_trace(go.Scatter(x=sw.dwell_s, y=y, name=label, mode="lines+markers", showlegend=False,
                                 line={"color": MAIN_COLORS["speed"], "width": 1.5}, marker={"size": 6},
                                 hovertemplate="dwell %{x:g} s: %{y:.4g}<extra></extra>"), row=1, col=j)
        if chosen.any():
            fig.add_trace(go.Scatter(x=sw.dwell_s[chosen], y=y[chosen], mode="markers",
                                     name=f"chosen: {sw.chosen_s:g} s", showlegend=j == 1, hoverinfo="skip",
                                     marker={"size": 14, "color": "rgba(0,0,0,0)",
                                             "line": {"color": "#d62728", "width": 2}}), row=1, col=j)
        if sw.continuity_s is not None:
            fig.add_vline(x=sw.continuity_s, line={"color": BASE_COLOR, "dash": "dot", "width": 1}, row=1, col=j)
        fig.update_xaxes(title_text="dwell (s)", row=1, col=j)
    fig.update_layout(height=380, template="plotly_white", font=_FONT, hovermode="closest",
                      legend={"orientation": "h", "y": -0.25}, margin={"l": 60, "r": 20, "t": 40, "b": 60})
    fig.update_annotations(font={"size": 13}, xanchor="left")
    return _div(fig)
