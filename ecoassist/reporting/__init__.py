"""Validation report of a run: interactive offline HTML, PDF and JUnit XML of the requirement verdicts."""

from __future__ import annotations

from ecoassist.reporting.report import ReportResult, write_report
from ecoassist.reporting.requirements import REQUIREMENTS, Requirement, Verdict

__all__ = ["REQUIREMENTS", "ReportResult", "Requirement", "Verdict", "write_report"]
