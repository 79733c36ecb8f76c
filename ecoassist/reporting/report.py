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
    episodes_csv: Path | None = None  # every episode, one row each (absent for a run without episodes)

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
    files = {  # they agree, or the previous ones stay
        out_dir / "report.html": html.render(content),
        out_dir / "report.pdf": pdf.render(content),
        out_dir / "junit.xml": junit.render(verdicts, run.name),
    }
    csv_path = out_dir / "episodes.csv"
    if content.episodes_csv:
        files[csv_path] = content.episodes_csv
    written = write_all_atomic(files)
    if not content.episodes_csv:
        csv_path.unlink(missing_ok=True)  # a previous run's list must not pass for this one's
    return ReportResult(written[0], written[1], written[2], verdicts, list(content.problems),
                        csv_path if content.episodes_csv else None)
