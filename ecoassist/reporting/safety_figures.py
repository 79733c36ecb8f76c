"""The safety section's figure, for the HTML (plotly) and the PDF (matplotlib): empirical distribution
functions of the episodes' minimum gap Z_min and minimum time to collision, one line per controller,
filtered solid and unfiltered dashed. Large campaigns are thinned to at most `MAX_POINTS` points a
line, keeping the lowest values (the tail that matters) exactly."""

from __future__ import annotations

import numpy as np

from ecoassist.reporting.safety import Distribution, SafetySection
from ecoassist.reporting.style import SEED_COLORS

MAX_POINTS = 1500
TAIL_POINTS = 200  # the lowest values, always drawn
TTC_MAX_S = 30.0  # the x range of the TTC panel (longer TTCs are not a safety concern)
CAPTION = ("Empirical distribution of the episodes' minimum gap Z_min (left) and minimum time to collision "
           "(right; episodes where the truck never closed in are left out), per controller: ECBF on solid, off "
           "dashed. Red line: a collision (gap 0); grey: z0 − 0.1 m. The fraction of episodes at or left of a "
           "value reads off the y axis.")


def ecdf(values: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(sorted x, fraction ≤ x), thinned to about `max_points` with the lowest TAIL_POINTS kept."""
    x = np.sort(np.asarray(values, dtype=float)[np.isfinite(values)])
    n = len(x)
    y = np.arange(1, n + 1) / n if n else np.zeros(0)
    if n > max_points:
        idx = np.unique(np.r_[np.arange(min(TAIL_POINTS, n)), np.linspace(0, n - 1, max_points - TAIL_POINTS)
                              .astype(int), n - 1])
        x, y = x[idx], y[idx]
    return x, y


def _color(i: int) -> str:
    return SEED_COLORS[i % len(SEED_COLORS)]


def _styles(dists: list[Distribution]) -> list[tuple[Distribution, str, bool]]:
    """Each controller's colour: an unfiltered twin shares its filtered counterpart's colour."""
    twin = {"baseline_dwell": "baseline_ecbf", "baseline": "baseline_ecbf", "rl": "rl_ecbf"}
    colors: dict[str, str] = {}
    for d in dists:
        if d.filtered:
            colors[d.controller] = _color(len(colors))
    for d in dists:
        if not d.filtered:
            colors[d.controller] = colors.get(twin.get(d.controller, ""), _color(len(colors)))
    return [(d, colors[d.controller], d.filtered) for d in dists]


def html_figure(s: SafetySection) -> str:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from ecoassist.reporting.figures_html import _CONFIG, _FONT

    fig = make_subplots(rows=1, cols=2, horizontal_spacing=0.08,
                        subplot_titles=("Z_min per episode (m)", "min time to collision per episode (s)"))
    for d, color, filtered in _styles(s.distributions):
        for col, vals in ((1, d.z_min), (2, d.min_ttc_s)):
            x, y = ecdf(vals)
            if not len(x):
                continue
            fig.add_trace(go.Scatter(x=x.astype(np.float32), y=y.astype(np.float32), mode="lines",
                                     name=f"{d.controller} (n={len(d.z_min)})", legendgroup=d.controller,
                                     showlegend=col == 1, line={"color": color, "width": 1.8, "shape": "hv",
                                                                "dash": "solid" if filtered else "dash"},
                                     hovertemplate="%{x:.3g}: %{y:.2%} of episodes at or below<extra>"
                                                   + d.controller + "</extra>"), row=1, col=col)
    fig.add_vline(x=0.0, line={"color": "#d62728", "width": 1.2}, row=1, col=1)
    fig.add_vline(x=s.z_limit_m, line={"color": "#777", "width": 1, "dash": "dot"}, row=1, col=1)
    fig.update_xaxes(range=[0, TTC_MAX_S], row=1, col=2)
    fig.update_yaxes(title_text="fraction of episodes", range=[0, 1.02], row=1, col=1)
    fig.update_yaxes(range=[0, 1.02], row=1, col=2)
    fig.update_layout(height=430, template="plotly_white", font=_FONT, hovermode="closest",
                      legend={"orientation": "h", "y": -0.18}, margin={"l": 60, "r": 20, "t": 40, "b": 60})
    fig.update_annotations(font={"size": 13})
    return fig.to_html(full_html=False, include_plotlyjs=False, config=_CONFIG)


def pdf_figure(s: SafetySection):
    import matplotlib as mpl
    from matplotlib.figure import Figure

    from ecoassist.reporting.figures_pdf import RC, WIDTH_IN

    with mpl.rc_context(RC):
        fig = Figure(figsize=(WIDTH_IN, 3.6))
        axs = fig.subplots(1, 2, gridspec_kw={"left": 0.07, "right": 0.97, "top": 0.9, "bottom": 0.14,
                                              "wspace": 0.18})
        for d, color, filtered in _styles(s.distributions):
            for ax, vals in zip(axs, (d.z_min, d.min_ttc_s), strict=True):
                x, y = ecdf(vals)
                if len(x):
                    ax.step(x, y, where="post", color=color, ls="-" if filtered else "--", lw=1.3,
                            label=f"{d.controller} (n={len(d.z_min)})")
        axs[0].axvline(0.0, color="#d62728", lw=1)
        axs[0].axvline(s.z_limit_m, color="0.45", lw=0.8, ls=":")
        axs[0].set_xlabel("Z_min (m)")
        axs[0].set_ylabel("fraction of episodes")
        axs[0].set_title("minimum gap per episode", loc="left")
        axs[1].set_xlim(0, TTC_MAX_S)
        axs[1].set_xlabel("min TTC (s)")
        axs[1].set_title("minimum time to collision per episode", loc="left")
        for ax in axs:
            ax.set_ylim(0, 1.02)
        axs[0].legend(loc="lower right", frameon=False)
    return fig
