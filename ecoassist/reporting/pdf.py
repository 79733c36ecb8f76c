"""The PDF report: the same content as the HTML, as A4 landscape pages (text and tables laid out with
matplotlib text, figures with matplotlib), written to memory and returned as bytes."""

from __future__ import annotations

import io
import textwrap
from collections.abc import Callable

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ecoassist.reporting import figures_pdf, safety_figures
from ecoassist.reporting.content import Content, EpisodeFigure, Table
from ecoassist.reporting.requirements import STATUSES
from ecoassist.reporting.style import STATUS_COLORS

W, H = figures_pdf.PAGE
MARGIN = 0.55  # inches
ACCENT = "#1f4e79"
MUTED = "#5f6b7a"
LINE = "#d9dee5"
HEAD_BG = "#f3f5f8"
LINESPACING = 1.3


def _chars(width_in: float, size: float, mono: bool = False, bold: bool = False) -> int:
    # average glyph advance of DejaVu Sans (~0.52 em in mixed text, more in bold) / Sans Mono (0.602 em),
    # with a margin
    em = 0.61 if mono else (0.62 if bold else 0.55)
    return max(4, int(width_in * 72 / (size * em)))


def _wrap(text: str, width_in: float, size: float, mono: bool = False, bold: bool = False) -> list[str]:
    n = _chars(width_in, size, mono, bold)
    out: list[str] = []
    for para in str(text).split("\n"):
        # identifiers and paths: break after underscores and slashes rather than anywhere
        para = para.replace("_", "_\0").replace("/", "/\0")
        lines = textwrap.wrap(para.replace("\0", " "), n, break_long_words=True, break_on_hyphens=False)
        out += [ln.replace("_ ", "_").replace("/ ", "/") for ln in lines] or [""]
    return out


class Flow:
    """Top-to-bottom layout over pages: headings, paragraphs and tables that continue on the next page."""

    def __init__(self, pdf: PdfPages, doc_title: str) -> None:
        self.pdf, self.doc_title = pdf, doc_title
        self.fig: Figure | None = None
        self.y = 0.0
        self.pages = 0

    # -- pages ------------------------------------------------------------------------------------------

    def _decorate(self, fig: Figure) -> None:
        self.pages += 1
        if self.pages > 1:  # the cover has its own title band
            fig.text(MARGIN / W, 1 - 0.3 / H, self.doc_title, fontsize=7, color=MUTED, va="top")
        fig.text(1 - MARGIN / W, 0.25 / H, f"page {self.pages}", fontsize=7, color=MUTED, ha="right")

    def flush(self) -> None:
        if self.fig is not None:
            self.pdf.savefig(self.fig)
            self.fig = None

    def new_page(self) -> None:
        self.flush()
        self.fig = Figure(figsize=(W, H))
        self._decorate(self.fig)
        self.y = H - 0.6

    def figure_page(self, fig: Figure) -> None:
        self.flush()
        self._decorate(fig)
        self.pdf.savefig(fig)

    def ensure(self, h: float) -> None:
        if self.fig is None or self.y - h < MARGIN:
            self.new_page()

    # -- drawing ----------------------------------------------------------------------------------------

    def text(self, x: float, y: float, s: str, size: float, **kw) -> None:
        assert self.fig is not None
        self.fig.text(x / W, y / H, s, fontsize=size, va="top", linespacing=LINESPACING, **kw)

    def rect(self, x: float, y: float, w: float, h: float, color: str, **kw) -> None:
        assert self.fig is not None
        self.fig.add_artist(Rectangle((x / W, (y - h) / H), w / W, h / H, transform=self.fig.transFigure,
                                      facecolor=color, edgecolor=kw.pop("edgecolor", "none"), lw=kw.pop("lw", 0.5),
                                      **kw))

    def hline(self, x: float, y: float, w: float, color: str = LINE, lw: float = 0.6) -> None:
        self.rect(x, y, w, 0.0, "none", edgecolor=color, lw=lw)

    def heading(self, s: str, size: float = 14) -> None:
        self.ensure(1.2)  # keep a heading with the first lines after it
        self.text(MARGIN, self.y, s, size, weight="bold", color=ACCENT)
        self.y -= size * 1.3 / 72 + 0.02
        self.hline(MARGIN, self.y, W - 2 * MARGIN, ACCENT, 1.2)
        self.y -= 0.14

    def para(self, s: str, size: float = 8.5, color: str = "#1f2933", width: float | None = None,
             x: float = MARGIN, **kw) -> None:
        lines = _wrap(s, width or (W - 2 * MARGIN), size)
        h = len(lines) * size * LINESPACING / 72
        self.ensure(h)
        self.text(x, self.y, "\n".join(lines), size, color=color, **kw)
        self.y -= h + 0.08

    def table(self, t: Table, weights: list[float], size: float = 7.5, x: float = MARGIN,
              width: float | None = None, mono_cols: tuple[int, ...] = (), kv: bool = False) -> None:
        width = width or (W - 2 * MARGIN)
        if len(weights) != len(t.columns):
            raise ValueError(f"table {t.columns[:2]}…: {len(weights)} column weights for {len(t.columns)} columns")
        ws = [width * w / sum(weights) for w in weights]
        pad = 0.05
        line_h = size * LINESPACING / 72

        def layout(cells: list[str], bold: bool = False) -> tuple[list[list[str]], float]:
            wrapped = []
            for j, cell in enumerate(cells):
                cw = sum(ws[j:]) if j == len(cells) - 1 and len(cells) < len(ws) else ws[j]
                wrapped.append(_wrap(cell, cw - 2 * pad, size, mono=j in mono_cols and not bold,
                                     bold=bold or (kv and j == 0)))
            return wrapped, max(len(c) for c in wrapped) * line_h + 2 * pad

        numeric = t.numeric_columns()

        def header() -> None:
            if kv:
                return
            wrapped, h = layout(t.columns, bold=True)
            self.rect(x, self.y, width, h, HEAD_BG)
            cx = x
            for j, lines in enumerate(wrapped):
                if j in numeric:
                    self.text(cx + ws[j] - pad, self.y - pad, "\n".join(lines), size, weight="bold", ha="right",
                              multialignment="right")
                else:
                    self.text(cx + pad, self.y - pad, "\n".join(lines), size, weight="bold")
                cx += ws[j]
            self.y -= h
            self.hline(x, self.y, width, "#9aa5b1", 0.8)

        _, head_h = layout(t.columns, bold=True)
        self.ensure(head_h + 3 * line_h)
        header()
        for i, row in enumerate(t.rows):
            wrapped, h = layout(row)
            if self.y - h < MARGIN:
                self.new_page()
                self.text(x, self.y, "(continued)", size, color=MUTED, style="italic")
                self.y -= line_h + 0.05
                header()
            if kv:
                self.rect(x, self.y, ws[0], h, HEAD_BG)
            elif i % 2:
                self.rect(x, self.y, width, h, "#fafbfc")
            cx = x
            for j, lines in enumerate(wrapped):
                cw = sum(ws[j:]) if j == len(row) - 1 and len(row) < len(ws) else ws[j]
                s = "\n".join(lines)
                kw: dict = {}
                if j == t.status_col and row[j] in STATUS_COLORS:
                    fg, bg = STATUS_COLORS[row[j]]
                    self.rect(cx + 0.02, self.y - 0.02, cw - 0.04, h - 0.04, bg)
                    kw = {"color": fg, "weight": "bold"}
                elif cw != ws[j]:
                    kw = {"color": STATUS_COLORS["ERROR"][0], "family": "monospace"}
                elif j in mono_cols:
                    kw = {"family": "monospace"}
                elif kv and j == 0:
                    kw = {"weight": "bold"}
                if j in numeric and cw == ws[j] and len(lines) == 1:
                    self.text(cx + cw - pad, self.y - pad, s, size, ha="right", **kw)
                else:
                    self.text(cx + pad, self.y - pad, s, size, **kw)
                cx += cw
            self.y -= h
            self.hline(x, self.y, width)
        if t.caption:
            self.y -= 0.05
            self.para(t.caption, size=7.5, color=MUTED, width=width, x=x)
        self.y -= 0.12

    def missing(self, s: str) -> None:
        lines = _wrap(s, W - 2 * MARGIN - 0.3, 9)
        h = len(lines) * 9 * LINESPACING / 72 + 0.2
        self.ensure(h)
        self.rect(MARGIN, self.y, W - 2 * MARGIN, h, "#f6f7f9", edgecolor="#9ca3af", lw=0.6)
        self.text(MARGIN + 0.15, self.y - 0.1, "\n".join(lines), 9, color="#4b5563")
        self.y -= h + 0.15


def _cover(f: Flow, c: Content) -> None:
    f.new_page()
    assert f.fig is not None
    f.rect(0, H, W, 1.25, ACCENT)
    f.text(MARGIN, H - 0.3, "EcoAssist validation report", 20, weight="bold", color="white")
    f.text(MARGIN, H - 0.72, f"Run {c.run_name} · safe RL eco driver assistant (MPO + ECBF) · model in the loop",
           10, color="white")
    f.text(MARGIN, H - 0.98, f"Generated {c.generated}", 8, color="#dbe7f3")
    f.y = H - 1.45
    counts = c.counts
    x = MARGIN
    for s in STATUSES:
        fg, bg = STATUS_COLORS[s]
        f.rect(x, f.y, 1.45, 0.55, bg)
        f.text(x + 0.1, f.y - 0.06, s, 8, color=fg, weight="bold")
        f.text(x + 0.1, f.y - 0.22, str(counts.get(s, 0)), 15, color=fg, weight="bold")
        x += 1.6
    f.y -= 0.75
    f.text(MARGIN, f.y, "Provenance", 12, weight="bold", color=ACCENT)
    f.y -= 0.3
    f.table(c.cover, [1.3, 8.0], size=7.5, kv=True)


def _figure_page(f: Flow, title: str, draw: Callable[[], Figure]) -> None:
    # odd data in one figure must not cost the whole report
    try:
        fig = draw()
    except Exception as exc:
        f.heading(title)
        f.missing(f"ERROR: the figure could not be drawn ({type(exc).__name__}: {exc}).")
        return
    f.figure_page(fig)


def _figure_or_missing(f: Flow, fc: EpisodeFigure) -> None:
    if fc.missing:  # a short note, on the current page if it fits
        f.heading(fc.title)
        f.missing(fc.missing)
        return
    _figure_page(f, fc.title, lambda: figures_pdf.episode_figure(fc))


def _safety(f: Flow, c: Content) -> None:
    s = c.safety
    assert s is not None
    f.new_page()
    f.heading("Safety at scale")
    f.para(s.envelope_text, size=8.5)
    f.para(s.caption, size=7.5, color=MUTED)
    f.table(s.summary, [1.1, 0.4, 0.6, 0.5, 1.9, 0.7, 0.6, 0.6, 0.7, 0.7, 0.9, 1.9], size=6.5)
    f.heading("Safety: by lead event", size=11)
    n = len(s.by_event.columns)
    f.table(s.by_event, [1.3] + [1.2] * (n - 4) + [1.0, 1.0, 1.2], size=7)
    title = "Safety: Z_min and time-to-collision distributions"
    _figure_page(f, title, lambda: safety_figures.pdf_figure(s, title))
    f.heading("Safety: episodes that collided or were infeasible", size=11)
    if s.failures.rows:
        f.table(s.failures, [2.2, 0.9, 1.2, 2.2, 0.8, 0.65, 0.75, 4.0], size=6, mono_cols=(0, 7))
    else:
        f.missing(s.failures.caption)


def _episodes(f: Flow, c: Content) -> None:
    if c.conditions is not None:
        f.new_page()
        f.heading("Evaluation episodes by condition")
        f.table(c.conditions, [1.3, 0.75, 0.7, 0.6, 1.0, 1.3, 0.6, 0.55, 1.0, 1.0, 1.0, 0.75, 0.75, 0.65, 0.65],
                size=6.2)
    if c.episodes.rows:
        f.new_page()
        f.heading("Evaluation episodes")
        f.table(c.episodes, [3.0, 0.7, 1.25, 1.35, 0.45] + [0.8] * 12, size=6.5, mono_cols=(0,))
    else:
        f.heading("Evaluation episodes")
        if c.episodes_csv:
            f.para(c.episodes.caption, size=8.5)
        else:
            f.missing(c.episodes.caption)
    if c.errored is not None:
        f.heading("Failed episodes", size=11)
        if c.errored.rows:
            f.table(c.errored, [2.5, 1.0, 6.0], size=7, mono_cols=(0,))
        else:
            f.para(c.errored.caption, size=8.5)


def render(c: Content) -> bytes:
    """Sections with substantial content start a page; MISSING notes flow on, so that a partial run does
    not give a stack of nearly empty pages."""
    buf = io.BytesIO()
    with PdfPages(buf, metadata={"Title": c.title, "Creator": "EcoAssist", "Subject": "validation report"}) as pdf:
        f = Flow(pdf, c.title)
        _cover(f, c)

        f.new_page()
        f.heading("Requirements")
        f.table(c.requirements, [0.35, 3.0, 0.7, 6.0], size=7.5)
        if c.safety is not None:
            _safety(f, c)
        f.heading("Paper Table 2 beside ours")
        f.table(c.table2, [1.1, 1.1, 1.1, 1.2, 1.3, 1.3, 2.9], size=8)

        for fc in c.figures:
            _figure_or_missing(f, fc)

        if c.training:
            _figure_page(f, "Training", lambda: figures_pdf.training_figure(c.training, "Training",
                                                                         c.training_reference))
        f.heading("Training summary")
        if c.training_missing:
            f.missing(c.training_missing)
        if c.training_table.rows:
            f.table(c.training_table, [0.5, 0.9, 1.0, 0.9, 1.1, 1.0, 1.1, 1.0, 2.0], mono_cols=(8,))
        if c.ablation is not None:
            f.heading("Ablation of the training recipe")
            f.table(c.ablation, [2.6] + [1.2] * (len(c.ablation.columns) - 1), size=7)

        sweep = c.dwell_sweep
        if sweep is not None:
            title = "Baseline dwell tuned on the validation episodes"
            _figure_page(f, title, lambda: figures_pdf.dwell_sweep_figure(sweep, title))
        f.heading("Baseline dwell sweep")
        if c.dwell_missing:
            f.missing(c.dwell_missing)
        if c.dwell_table is not None:
            f.table(c.dwell_table, [0.8, 1.2, 0.8, 1.0, 0.8, 1.6])

        for b in c.bound:
            f.new_page()
            f.heading(f"Optimal-control bound: {b.title}")
            assert f.fig is not None
            if b.png:
                figures_pdf.image_axes(f.fig, b.png, (MARGIN / W, (f.y - 4.6) / H, 6.6 / W, 4.5 / H))
                f.y -= 4.7
            f.para(b.caption)
            f.table(b.table, [2.0, 0.8, 0.9, 1.4, 0.9, 1.2, 1.4])
        if not c.bound:
            f.heading("Optimal-control bound")
            f.missing("MISSING: no bound/*.json (run `ecoassist bound --run RUN`).")

        if c.feasibility_png:
            f.new_page()
            f.heading("ECBF safety filter: feasibility map")
            assert f.fig is not None
            figures_pdf.image_axes(f.fig, c.feasibility_png, (MARGIN / W, 0.9 / H, 6.6 / W, (f.y - 0.9) / H))
            if c.feasibility:
                f.table(c.feasibility, [1.4, 1.6], x=MARGIN + 6.8, width=W - 2 * MARGIN - 6.8, kv=True)
            else:
                f.para("MISSING: no ecbf/feasibility.json.", x=MARGIN + 6.8, width=3.5)
            f.new_page()
        else:
            f.heading("ECBF safety filter: feasibility map")
            f.missing("MISSING: no feasibility map (ecbf/feasibility.png).")
            if c.feasibility:
                f.table(c.feasibility, [1.4, 3], kv=True)

        f.heading("ECBF generated C back-to-back")
        if c.backtoback:
            f.table(c.backtoback, [1.4, 4], kv=True)
        else:
            f.missing("MISSING: no ecbf/backtoback.json.")
        f.heading("FMU check")
        if c.fmu_check is None:
            f.missing("MISSING: no fmu_check.json.")
        else:
            if c.fmu_check_info:
                f.table(c.fmu_check_info, [1.4, 6], kv=True)
            f.table(c.fmu_check, [1.6, 0.6, 5.5, 0.9])

        if c.foreign:
            f.new_page()
            f.heading("Foreign FMU: signal map, identification, robust margin")
            for head, t in c.foreign:
                f.para(head, size=9, weight="bold")
                kv = t.columns == ["Item", "Value"]
                f.table(t, [1.6, 6] if kv else [1.0] * len(t.columns), kv=kv)
            if c.identification_png:
                _figure_page(f, "Identification experiments",
                             lambda: figures_pdf.image_figure(c.identification_png, "Identification experiments"))

        _episodes(f, c)

        f.heading("Inputs read")
        if c.problems:
            f.para("Problems while reading the run:", size=8.5, weight="bold")
            for p in c.problems:
                f.para("• " + p, size=8, color="#8a4b00")
        f.table(Table(["Input", "State"], c.inputs.rows), [4, 2], mono_cols=(0,))
        f.flush()
    return buf.getvalue()
