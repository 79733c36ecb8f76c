"""Colours and the HTML style sheet, shared so that the HTML and PDF look alike."""

from __future__ import annotations

MAIN_COLORS = {
    "speed": "#1f77b4", "lead": "#2ca02c", "gap": "#ff7f0e",
    "proposed": "#9467bd", "applied": "#1f77b4",
    "gear": "#1f77b4", "a_des": "#2ca02c", "accel": "#1f77b4",
}
BASE_COLOR = "#7f7f7f"
SEED_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
STATUS_COLORS = {  # (text, background)
    "PASS": ("#0b6b2e", "#d8f3e0"), "OK": ("#0b6b2e", "#d8f3e0"),
    "FAIL": ("#a01212", "#fbdada"), "ERROR": ("#8a4b00", "#ffe6c7"),
    "MISSING": ("#4b5563", "#e5e7eb"),
}

CSS = """
:root { --ink: #1f2933; --muted: #5f6b7a; --line: #d9dee5; --head: #f3f5f8; --accent: #1f4e79; }
* { box-sizing: border-box; }
body { margin: 0; color: var(--ink); background: #fff;
       font: 14px/1.5 "Inter", "Segoe UI", "Helvetica Neue", Helvetica, Arial, sans-serif; }
header.top { background: var(--accent); color: #fff; padding: 22px 40px 18px; }
header.top h1 { margin: 0 0 4px; font-size: 24px; font-weight: 600; }
header.top .sub { opacity: .85; font-size: 13px; }
nav { position: sticky; top: 0; z-index: 10; background: #fff; border-bottom: 1px solid var(--line);
      padding: 8px 40px; font-size: 13px; }
nav a { color: var(--accent); text-decoration: none; margin-right: 16px; white-space: nowrap; }
nav a:hover { text-decoration: underline; }
main { max-width: 1280px; margin: 0 auto; padding: 10px 40px 60px; }
section { margin-top: 28px; }
h2 { font-size: 19px; font-weight: 600; color: var(--accent); border-bottom: 2px solid var(--accent);
     padding-bottom: 4px; margin: 0 0 12px; }
h3 { font-size: 15px; font-weight: 600; margin: 18px 0 8px; }
p.caption { color: var(--muted); font-size: 12.5px; margin: 6px 0 0; }
table { border-collapse: collapse; width: 100%; font-size: 13px; }
th, td { border: 1px solid var(--line); padding: 5px 8px; text-align: left; vertical-align: top; }
th { background: var(--head); font-weight: 600; white-space: nowrap; }
tbody tr:nth-child(even) td { background: #fafbfc; }
th.num { text-align: right; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.mono, span.mono { font-family: "SFMono-Regular", Menlo, Consolas, monospace; font-size: 12px;
                     word-break: break-all; }
td.err { color: #8a4b00; font-family: "SFMono-Regular", Menlo, Consolas, monospace; font-size: 12px; }
table.kv td:first-child { width: 210px; font-weight: 600; background: var(--head); }
.scroll { overflow-x: auto; }
table.requirements td:nth-child(1) { width: 44px; font-weight: 600; }
table.requirements td:nth-child(2) { width: 32%; }
table.requirements td:nth-child(3) { width: 90px; }
table.episodes { font-size: 12px; }
table.episodes td:first-child { font-family: "SFMono-Regular", Menlo, Consolas, monospace; font-size: 11px;
                                max-width: 250px; word-break: normal; overflow-wrap: anywhere; }
table.episodes th { white-space: normal; }
table.wrap th { white-space: normal; }
table.failures td:last-child { word-break: normal; overflow-wrap: anywhere; min-width: 320px; }
.badge { display: inline-block; padding: 1px 8px; border-radius: 10px; font-weight: 700; font-size: 12px;
         letter-spacing: .02em; }
.summary { display: flex; gap: 12px; margin: 14px 0 4px; flex-wrap: wrap; }
.summary .card { border: 1px solid var(--line); border-radius: 6px; padding: 8px 16px; min-width: 110px; }
.summary .card b { display: block; font-size: 22px; }
p.envelope { border-left: 4px solid var(--accent); background: #f3f7fb; padding: 8px 14px; margin: 8px 0; }
.missing { border: 1px dashed #9ca3af; background: #f6f7f9; color: #4b5563; padding: 14px 18px;
           border-radius: 6px; margin: 8px 0; }
.problems { border-left: 4px solid #d97706; background: #fff8eb; padding: 8px 14px; margin: 10px 0; }
.grid2 { display: grid; grid-template-columns: minmax(0, 3fr) minmax(0, 2fr); gap: 20px; align-items: start; }
img.figure { max-width: 100%; border: 1px solid var(--line); }
footer { color: var(--muted); font-size: 12px; border-top: 1px solid var(--line); margin-top: 40px;
         padding-top: 10px; }
@media print { nav { display: none; } section { break-inside: avoid-page; } }
"""
