"""Validation report of a run: interactive offline HTML, PDF and JUnit XML of the requirement verdicts."""

from __future__ import annotations

from pathlib import Path

from ecoassist.errors import ConfigError
from ecoassist.io import check_writable
from ecoassist.reporting.report import ReportResult, write_report
from ecoassist.reporting.requirements import REQUIREMENTS, Requirement, Verdict

__all__ = ["REQUIREMENTS", "ReportResult", "Requirement", "Verdict", "report_cli", "write_report"]


def report_cli(run_dir: str, out_dir: str | None = None) -> int:
    """`ecoassist report`: 0 whenever a report was written, FAIL verdicts included (they are data);
    2 when the run directory is unusable."""
    run = Path(run_dir)
    if not run.is_dir():
        raise ConfigError(f"{run}: not a run directory")
    from ecoassist.reporting.data import run_name

    out = Path(out_dir) if out_dir else Path("reports") / run_name(run)
    check_writable(out, directory=True)
    result = write_report(run, out)
    print(f"report: {result.html}\n        {result.pdf}\n        {result.junit}")
    print(result.summary())
    for p in result.problems:
        print(f"note: {p}")
    return 0
