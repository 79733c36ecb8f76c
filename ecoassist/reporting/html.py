"""The self-contained HTML report: one file, plotly.js inlined once in the head, the feasibility PNG as
base64; nothing fetched from the network."""

from __future__ import annotations

import base64
import re
from collections.abc import Callable
from html import escape

from plotly.offline import get_plotlyjs

from ecoassist.reporting import figures_html, safety_figures
from ecoassist.reporting.content import DWELL_CAPTION, TRAINING_CAPTION, Content, EpisodeFigure, Table
from ecoassist.reporting.requirements import STATUSES
from ecoassist.reporting.style import CSS, STATUS_COLORS

SECTIONS = (("cover", "Provenance"), ("requirements", "Requirements"), ("table2", "Table 2"),
            ("fig3", "Fig. 3"), ("fig4", "Fig. 4"), ("training", "Training"), ("tuning", "Baseline tuning"),
            ("bound", "Bound"), ("ecbf", "ECBF"),
            ("fmu", "FMU check"), ("episodes", "Episodes"), ("inputs", "Inputs"))
FOREIGN = ("foreign", "Foreign FMU")
SAFETY = ("safety", "Safety")


def badge(status: str) -> str:
    fg, bg = STATUS_COLORS.get(status, ("#1f2933", "#eef0f3"))
    return f'<span class="badge" style="color:{fg};background:{bg}">{escape(status)}</span>'


def table(t: Table, cls: str = "", mono_cols: tuple[int, ...] = ()) -> str:
    numeric = t.numeric_columns()
    head = "".join(f'<th class="num">{escape(c)}</th>' if j in numeric else f"<th>{escape(c)}</th>"
                   for j, c in enumerate(t.columns))
    body = []
    for row in t.rows:
        cells = []
        for j, cell in enumerate(row):
            span = len(t.columns) - j if j == len(row) - 1 and len(row) < len(t.columns) else 1
            if span > 1:
                cells.append(f'<td colspan="{span}" class="err">{escape(cell)}</td>')
            elif j == t.status_col:
                cells.append(f"<td>{badge(cell)}</td>")
            elif j in mono_cols:  # long keys and paths: let them break after separators
                cells.append(f'<td class="mono">{_breakable(cell)}</td>')
            elif j in numeric:
                cells.append(f'<td class="num">{escape(cell)}</td>')
            else:
                cells.append(f"<td>{escape(cell)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    cap = f'<p class="caption">{escape(t.caption)}</p>' if t.caption else ""
    return (f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>{cap}')


def _breakable(s: str) -> str:
    return re.sub(r"([_/])", r"\1<wbr>", escape(s))


def kv_table(t: Table) -> str:
    rows = "".join(f"<tr><td>{escape(r[0])}</td><td>{_mono_if_hash(r[1])}</td></tr>" for r in t.rows)
    return f'<table class="kv"><tbody>{rows}</tbody></table>'


def _mono_if_hash(s: str) -> str:
    # hashes and GUIDs read better (and wrap) in a monospace face
    if re.search(r"[0-9a-f]{32,}|\{[0-9a-f-]{36}\}", s):
        return f'<span class="mono">{escape(s)}</span>'
    return escape(s)


def missing(text: str) -> str:
    return f'<div class="missing">{escape(text)}</div>'


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}"><h2>{escape(title)}</h2>{body}</section>'


def _summary(c: Content) -> str:
    counts = c.counts
    cards = "".join(f'<div class="card">{badge(s)}<b>{counts.get(s, 0)}</b></div>' for s in STATUSES)
    return f'<div class="summary">{cards}</div>'


def _guarded(draw: Callable[[], str]) -> str:
    # odd data in one figure must not cost the whole report
    try:
        return draw()
    except Exception as exc:
        return missing(f"ERROR: the figure could not be drawn ({type(exc).__name__}: {exc}).")


def _figure(f: EpisodeFigure) -> str:
    body = missing(f.missing) if f.missing else _guarded(lambda: figures_html.episode_figure(f))
    cap = f'<p class="caption">{escape(f.caption)}</p>' if f.caption else ""
    return body + cap


def _training(c: Content) -> str:
    fig = (missing(c.training_missing) if c.training_missing
           else _guarded(lambda: figures_html.training_figure(c.training, c.training_reference)))
    tab = table(c.training_table) if c.training_table.rows else ""
    cap = f'<p class="caption">{escape(TRAINING_CAPTION)}</p>' if c.training else ""
    abl = "<h3>Ablation of the training recipe</h3>" + table(c.ablation) if c.ablation is not None else ""
    return fig + cap + "<h3>Per seed</h3>" + (tab or missing("MISSING: no training seeds.")) + abl


def _dwell(c: Content) -> str:
    if c.dwell_missing:
        return missing(c.dwell_missing)
    sweep = c.dwell_sweep
    fig = _guarded(lambda: figures_html.dwell_sweep_figure(sweep)) if sweep is not None else ""
    cap = f'<p class="caption">{escape(DWELL_CAPTION)}</p>' if sweep is not None else ""
    return fig + cap + (table(c.dwell_table) if c.dwell_table is not None else "")


def _bound(c: Content) -> str:
    if not c.bound:
        return missing("MISSING: no bound/*.json (run `ecoassist bound --run RUN`).")
    parts = []
    for b in c.bound:
        img = (f'<img class="figure" alt="bound front" src="data:image/png;base64,{base64.b64encode(b.png).decode()}">'
               if b.png else missing("ERROR: the front could not be drawn."))
        parts.append(f"<h3>{escape(b.title)}</h3>{img}<p class='caption'>{escape(b.caption)}</p>{table(b.table)}")
    return "".join(parts)


def _ecbf(c: Content) -> str:
    if c.feasibility_png:
        img = (f'<img class="figure" alt="ECBF feasibility map" '
               f'src="data:image/png;base64,{base64.b64encode(c.feasibility_png).decode()}">')
    else:
        img = missing("MISSING: no feasibility map (ecbf/feasibility.png).")
    summ = kv_table(c.feasibility) if c.feasibility else missing("MISSING: no ecbf/feasibility.json.")
    b2b = kv_table(c.backtoback) if c.backtoback else missing("MISSING: no ecbf/backtoback.json.")
    return (f'<h3>Feasibility map over the operating envelope</h3><div class="grid2"><div>{img}</div>'
            f'<div>{summ}</div></div><h3>Generated C back-to-back</h3>{b2b}')


def _fmu(c: Content) -> str:
    if c.fmu_check is None:
        return missing("MISSING: no fmu_check.json.")
    info = kv_table(c.fmu_check_info) if c.fmu_check_info else ""
    return info + "<h3>Checks</h3>" + table(c.fmu_check)


def _foreign(c: Content) -> str:
    parts = [f"<h3>{escape(head)}</h3>" + (kv_table(t) if t.columns == ["Item", "Value"] else table(t))
             for head, t in c.foreign]
    if c.identification_png:
        parts.append('<h3>Identification experiments</h3><img class="figure" alt="identification fits" '
                     f'src="data:image/png;base64,{base64.b64encode(c.identification_png).decode()}">')
    return "".join(parts)


def _safety(c: Content) -> str:
    s = c.safety
    assert s is not None
    fig = _guarded(lambda: safety_figures.html_figure(s))
    return (f'<p class="envelope">{escape(s.envelope_text)}</p><p class="caption">{escape(s.caption)}</p>'
            f'<h3>Per controller</h3><div class="scroll">{table(s.summary, "wrap")}</div>'
            f'<h3>By lead event</h3><div class="scroll">{table(s.by_event, "wrap")}</div>'
            f'<h3>Z_min and time-to-collision distributions</h3>{fig}'
            f'<p class="caption">{escape(safety_figures.CAPTION)}</p>'
            '<h3>Episodes that collided or were infeasible</h3>'
            + (f'<div class="scroll">{table(s.failures, "episodes failures", mono_cols=(0, 7))}</div>'
               if s.failures.rows else missing(s.failures.caption)))


def _episodes(c: Content) -> str:
    parts = []
    if c.conditions is not None:
        parts.append("<h3>By condition</h3>" + f'<div class="scroll">{table(c.conditions)}</div>')
    if c.episodes.rows:
        parts.append("<h3>Every episode</h3>"
                     f'<div class="scroll">{table(c.episodes, "episodes", mono_cols=(0,))}</div>')
    else:
        parts.append(missing(c.episodes.caption) if not c.episodes_csv else
                     f'<p class="caption">{escape(c.episodes.caption)}</p>')
    if c.errored is not None:
        parts.append("<h3>Failed episodes</h3>" + (table(c.errored, mono_cols=(0,)) if c.errored.rows
                                                   else f'<p class="caption">{escape(c.errored.caption)}</p>'))
    return "".join(parts)


def _inputs(c: Content) -> str:
    rows = "".join(f"<tr><td class='mono'>{escape(p)}</td><td>{badge('OK' if s == 'found' else 'MISSING')}"
                   f" {escape(s)}</td></tr>" for p, s in c.inputs.rows)
    probs = ("<div class='problems'><b>Problems while reading the run</b><ul>"
             + "".join(f"<li>{escape(p)}</li>" for p in c.problems) + "</ul></div>") if c.problems else ""
    return probs + f"<table><thead><tr><th>Input</th><th>State</th></tr></thead><tbody>{rows}</tbody></table>"


def render(c: Content) -> str:
    nav_items = SECTIONS[:2] + ((SAFETY,) if c.safety else ()) + SECTIONS[2:] + ((FOREIGN,) if c.foreign else ())
    nav = "".join(f'<a href="#{sid}">{escape(t)}</a>' for sid, t in nav_items)
    sections = [
        _section("cover", "1. Provenance", _summary(c) + kv_table(c.cover)),
        _section("requirements", "2. Requirements", table(c.requirements, "requirements")),
        *([_section("safety", "2b. Safety at scale", _safety(c))] if c.safety is not None else []),
        _section("table2", "3. Paper Table 2 beside ours", table(c.table2)),
        _section("fig3", f"4a. {c.figures[0].title}", _figure(c.figures[0])),
        _section("fig4", f"4b. {c.figures[1].title}", _figure(c.figures[1])),
        _section("training", "5. Training", _training(c)),
        _section("tuning", "5b. Baseline dwell tuned on the validation episodes", _dwell(c)),
        _section("bound", "5c. Optimal-control bound", _bound(c)),
        _section("ecbf", "6. ECBF safety filter", _ecbf(c)),
        _section("fmu", "7. FMU check", _fmu(c)),
        *([_section("foreign", "7b. Foreign FMU: signal map, identification, robust margin", _foreign(c))]
          if c.foreign else []),
        _section("episodes", "8. Evaluation episodes", _episodes(c)),
        _section("inputs", "9. Inputs read", _inputs(c)),
    ]
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{escape(c.title)}</title>
<style>{CSS}</style>
<script type="text/javascript">{get_plotlyjs()}</script>
</head>
<body>
<header class="top"><h1>{escape(c.title)}</h1>
<div class="sub">Safe RL eco driver assistant (MPO + ECBF) — model-in-the-loop validation.
Generated {escape(c.generated)}.</div></header>
<nav>{nav}</nav>
<main>
{''.join(sections)}
<footer>EcoAssist {escape(_version())} · report generated {escape(c.generated)} ·
self-contained, works offline.</footer>
</main>
</body>
</html>
"""


def _version() -> str:
    import ecoassist

    return ecoassist.__version__
