"""`write_report`: load a run, judge the requirements, write report.html, report.pdf and junit.xml."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecoassist.io import write_all_atomic
from ecoassist.reporting import html, junit, pdf
from ecoassist.reporting.content import build
from ecoassist.reporting.data import load_run
from ecoassist.reporting.requirements import STATUSES, Verdict, evaluate


@dataclass(frozen=True)
class ReportResult:
    html: Path
    pdf: Path
    junit: Path
    verdicts: list[Verdict]
    problems: list[str]  # what could not be read from the run

    @property
    def counts(self) -> dict[str, int]:
        return {s: sum(v.status == s for v in self.verdicts) for s in STATUSES}

    def summary(self) -> str:
        lines = [f"{v.id:<4}{v.status:<8}{v.evidence}" for v in self.verdicts]
        lines.append(", ".join(f"{n} {s}" for s, n in self.counts.items()))
        return "\n".join(lines)


def write_report(run_dir: Path, out_dir: Path) -> ReportResult:
    """Never fails on partial results: what is absent shows as MISSING, failed episodes as ERROR."""
    run = load_run(Path(run_dir))
    verdicts = evaluate(run)
    content = build(run, verdicts)
    out_dir = Path(out_dir)
    html_path, pdf_path, junit_path = write_all_atomic({  # the three agree, or the previous three stay
        out_dir / "report.html": html.render(content),
        out_dir / "report.pdf": pdf.render(content),
        out_dir / "junit.xml": junit.render(verdicts, run.name),
    })
    return ReportResult(html_path, pdf_path, junit_path, verdicts, list(content.problems))
