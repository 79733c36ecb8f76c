"""The PDF report, typeset by Typst: the content model (content.py, the HTML's source too) as a list of
blocks (headings, paragraphs, tables, figures) in JSON, laid out by one template (report.typ): title page,
table of contents and bookmarks from the headings, running headers, tables that break across pages under
their repeated heading row, figures as SVG, every episode as an appendix and episodes.csv attached."""

from __future__ import annotations

import json
import math
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import matplotlib
import typst
from matplotlib.figure import Figure

from ecoassist.reporting import figures_pdf, safety_figures
from ecoassist.reporting.content import DWELL_CAPTION, TRAINING_CAPTION, Content, EpisodeFigure, Table
from ecoassist.reporting.requirements import STATUSES
from ecoassist.reporting.style import STATUS_COLORS

TEMPLATE = "report.typ"
# DejaVu Sans ships with matplotlib: the PDF looks the same on every machine, with no system fonts
FONTS = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
WIDE_TABLE = 10  # columns from which a table is set in a smaller size
EVERY_EPISODE = "every-episode"  # the appendix's label


@dataclass
class Document:
    """Blocks in reading order and the files they refer to (figures, attachments), by name."""

    blocks: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, bytes] = field(default_factory=dict)

    def heading(self, text: str, level: int = 1, label: str | None = None, numbering: str = "1.1") -> None:
        self.blocks.append({"kind": "heading", "text": text, "level": level, "label": label, "numbering": numbering})

    def para(self, text: str, link: str | None = None) -> None:
        self.blocks.append({"kind": "para", "text": breakable(text), "link": link})

    def text(self, kind: str, text: str) -> None:
        """A caption, a note or a MISSING/ERROR box (kind "caption", "note", "missing")."""
        if text:
            self.blocks.append({"kind": kind, "text": breakable(text)})

    def table(self, t: Table, mono: tuple[int, ...] = (), kv: bool = False) -> None:
        numeric = t.numeric_columns()
        self.blocks.append({
            "kind": "table", "columns": t.columns, "rows": [[breakable(c) for c in r] for r in t.rows],
            "widths": widths(t, kv), "align": ["right" if j in numeric else "left" for j in range(len(t.columns))],
            "status_col": t.status_col, "mono": list(mono), "kv": kv, "caption": breakable(t.caption),
            "size": 6.5 if len(t.columns) >= WIDE_TABLE else 7.5,
        })

    def figure(self, name: str, draw: Callable[[], Figure], caption: str = "") -> None:
        # odd data in one figure must not cost the whole report
        try:
            svg = figures_pdf.svg(draw())
        except Exception as exc:
            self.text("missing", f"ERROR: the figure could not be drawn ({type(exc).__name__}: {exc}).")
            return
        self.image(f"{name}.svg", svg, caption)

    def image(self, name: str, data: bytes, caption: str = "", height_cm: float | None = None) -> None:
        self.files[name] = data
        self.blocks.append({"kind": "figure", "file": name, "caption": breakable(caption), "height_cm": height_cm})

    def kind(self, kind: str, **fields: Any) -> None:
        self.blocks.append({"kind": kind, **fields})


def breakable(s: str) -> str:
    """Break opportunities (zero-width spaces) in long identifiers, paths and hashes, which would otherwise
    run out of their table cell: after separators, and every 24 characters of a run without one."""
    def split(m: re.Match[str]) -> str:
        word = re.sub(r"([_/.:,;=])(?=[^\s])", "\\1\u200b", m.group(0))
        return re.sub(r"[^\s\u200b]{24}(?=[^\s\u200b])", lambda r: r.group(0) + "\u200b", word)

    return re.sub(r"\S{20,}", split, s)


def widths(t: Table, kv: bool = False) -> list[float]:
    """Column shares: what a column holds, not what its longest cell says (long texts wrap)."""
    if kv:
        return [1.0, 4.0]
    out = []
    for j, head in enumerate(t.columns):
        cells = [r[j] for r in t.rows if j < len(r) and not (j == len(r) - 1 and len(r) < len(t.columns))]
        longest = max((len(c) for c in cells), default=0)
        mean = sum(len(c) for c in cells) / len(cells) if cells else 0.0
        word = max((len(w) for w in head.split()), default=1)
        out.append(max(float(word), min(longest, 16) + 2.0 * math.sqrt(max(mean - 16, 0.0))))
    return out


# -- sections, in the HTML's order ----------------------------------------------------------------------


def _figure(d: Document, name: str, f: EpisodeFigure) -> None:
    d.heading(f.title)
    if f.missing:
        d.text("missing", f.missing)
    else:
        d.figure(name, lambda: figures_pdf.episode_figure(f))
    d.text("caption", f.caption)


def _safety(d: Document, c: Content) -> None:
    s = c.safety
    assert s is not None
    d.heading("Safety at scale")
    d.text("note", s.envelope_text)
    d.text("caption", s.caption)
    d.heading("Per controller", 2)
    d.table(s.summary)
    d.heading("By lead event", 2)
    d.table(s.by_event)
    d.heading("Z_min and time-to-collision distributions", 2)
    d.figure("safety", lambda: safety_figures.pdf_figure(s), safety_figures.CAPTION)
    d.heading("Episodes that collided or were infeasible", 2)
    if s.failures.rows:
        d.table(s.failures, mono=(0, 7))
    else:
        d.text("missing", s.failures.caption)


def _training(d: Document, c: Content) -> None:
    d.heading("Training")
    if c.training_missing:
        d.text("missing", c.training_missing)
    else:
        d.figure("training", lambda: figures_pdf.training_figure(c.training, c.training_reference), TRAINING_CAPTION)
    d.heading("Per seed", 2)
    if c.training_table.rows:
        d.table(c.training_table, mono=(8,))
    else:
        d.text("missing", "MISSING: no training seeds.")
    if c.ablation is not None:
        d.heading("Ablation of the training recipe", 2)
        d.table(c.ablation)


def _dwell(d: Document, c: Content) -> None:
    d.heading("Baseline dwell tuned on the validation episodes")
    sweep = c.dwell_sweep
    if c.dwell_missing or sweep is None:
        d.text("missing", c.dwell_missing)
        return
    d.figure("dwell", lambda: figures_pdf.dwell_sweep_figure(sweep), DWELL_CAPTION)
    if c.dwell_table is not None:
        d.table(c.dwell_table)


def _bound(d: Document, c: Content) -> None:
    d.heading("Optimal-control bound")
    if not c.bound:
        d.text("missing", "MISSING: no bound/*.json (run `ecoassist bound --run RUN`).")
    for i, b in enumerate(c.bound):
        d.heading(b.title, 2)
        if b.svg:
            d.image(f"bound{i}.svg", b.svg, b.caption, height_cm=9.0)
        else:
            d.text("missing", "ERROR: the front could not be drawn.")
            d.text("caption", b.caption)
        d.table(b.table)


def _ecbf(d: Document, c: Content) -> None:
    d.heading("ECBF safety filter")
    d.heading("Feasibility map over the operating envelope", 2)
    if c.feasibility_png:
        d.image("feasibility.png", c.feasibility_png, height_cm=11.0)
    else:
        d.text("missing", "MISSING: no feasibility map (ecbf/feasibility.png).")
    if c.feasibility:
        d.table(c.feasibility, kv=True)
    else:
        d.text("missing", "MISSING: no ecbf/feasibility.json.")
    d.heading("Generated C back-to-back", 2)
    if c.backtoback:
        d.table(c.backtoback, kv=True)
    else:
        d.text("missing", "MISSING: no ecbf/backtoback.json.")


def _fmu(d: Document, c: Content) -> None:
    d.heading("FMU check")
    if c.fmu_check is None:
        d.text("missing", "MISSING: no fmu_check.json.")
        return
    if c.fmu_check_info:
        d.table(c.fmu_check_info, kv=True)
    d.heading("Checks", 2)
    d.table(c.fmu_check)


def _foreign(d: Document, c: Content) -> None:
    d.heading("Foreign FMU: signal map, identification, robust margin")
    for head, t in c.foreign:
        d.heading(head, 2)
        d.table(t, kv=t.columns == ["Item", "Value"])
    if c.identification_png:
        d.heading("Identification experiments", 2)
        d.image("identification.png", c.identification_png, height_cm=14.0)


def _episodes(d: Document, c: Content) -> None:
    d.heading("Evaluation episodes")
    if c.conditions is not None:
        d.heading("By condition", 2)
        d.table(c.conditions)
    if c.episodes.rows:
        d.para(f"Every episode: Appendix A ({len(c.episodes.rows)} rows; also episodes.csv, attached to this PDF).",
               link=EVERY_EPISODE)
    elif c.episodes_csv:
        d.text("caption", c.episodes.caption + " (attached to this PDF too).")
    else:
        d.text("missing", c.episodes.caption)
    if c.errored is not None:
        d.heading("Failed episodes", 2)
        if c.errored.rows:
            d.table(c.errored, mono=(0,))
        else:
            d.text("caption", c.errored.caption)


def _inputs(d: Document, c: Content) -> None:
    d.heading("Inputs read")
    if c.problems:
        d.kind("problems", items=[breakable(p) for p in c.problems])
    d.table(Table(["Input", "Status", "State"], [[p, "OK" if s == "found" else "MISSING", s]
                                                  for p, s in c.inputs.rows], status_col=1), mono=(0,))


def document(c: Content) -> Document:
    d = Document()
    d.heading("Provenance")
    d.table(c.cover, kv=True)
    d.heading("Requirements")
    d.table(c.requirements)
    if c.safety is not None:
        _safety(d, c)
    d.heading("Paper Table 2 beside ours")
    d.table(c.table2)
    _figure(d, "fig3", c.figures[0])
    _figure(d, "fig4", c.figures[1])
    _training(d, c)
    _dwell(d, c)
    _bound(d, c)
    _ecbf(d, c)
    _fmu(d, c)
    if c.foreign:
        _foreign(d, c)
    _episodes(d, c)
    _inputs(d, c)
    if c.episodes.rows:
        d.kind("appendix")
        d.heading("Every episode", label=EVERY_EPISODE, numbering="A.1")
        d.table(c.episodes, mono=(0,))
        d.text("caption", c.episodes.caption)
    if c.episodes_csv:
        d.files["episodes.csv"] = c.episodes_csv.encode()
    return d


def render(c: Content) -> bytes:
    import ecoassist

    d = document(c)
    counts = c.counts
    companions = [("report.html", "the same report, interactive"), ("junit.xml", "the verdicts for CI")]
    attached = [{"name": "episodes.csv", "text": "every episode, one row each (attached to this PDF)",
                 "mime": "text/csv"}] if "episodes.csv" in d.files else []
    data = {
        "title": c.title, "run_name": c.run_name, "generated": c.generated, "version": ecoassist.__version__,
        "counts": [{"status": s, "n": counts.get(s, 0), "fg": STATUS_COLORS[s][0], "bg": STATUS_COLORS[s][1]}
                   for s in STATUSES],
        "status_colors": STATUS_COLORS,
        "files": [{"name": n, "text": t} for n, t in companions] + [{"name": a["name"], "text": a["text"]}
                                                                    for a in attached],
        "attachments": attached,
        "blocks": d.blocks,
    }
    with tempfile.TemporaryDirectory(prefix="ecoassist-pdf-") as tmp:
        root = Path(tmp)
        (root / TEMPLATE).write_bytes(files("ecoassist.reporting").joinpath(TEMPLATE).read_bytes())
        (root / "report.json").write_text(json.dumps(data, ensure_ascii=False), encoding="utf-8")
        for name, blob in d.files.items():
            (root / name).write_bytes(blob)
        return typst.compile(str(root / TEMPLATE), root=str(root), font_paths=[str(FONTS)], ignore_system_fonts=True)
