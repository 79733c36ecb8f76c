"""The report's table: rows of strings, shared by the content, the safety section and both renderers."""

from __future__ import annotations

from dataclasses import dataclass

from ecoassist.reporting.fmt import looks_numeric


@dataclass
class Table:
    """Rows of strings; a row shorter than `columns` has its last cell span the remaining columns
    (used for error messages). `status_col` names the column whose PASS/FAIL/... value is coloured."""

    columns: list[str]
    rows: list[list[str]]
    status_col: int | None = None
    caption: str = ""

    def numeric_columns(self) -> set[int]:
        """Columns whose every (non-spanning) cell is a number: right-aligned, heading included."""
        out = set()
        for j in range(len(self.columns)):
            cells = [r[j] for r in self.rows if j < len(r) and not (j == len(r) - 1 and len(r) < len(self.columns))]
            if cells and j != self.status_col and all(looks_numeric(c) for c in cells):
                out.add(j)
        return out
