"""`ecoassist report`: the validation report of a run directory, written where the user asked."""

from __future__ import annotations

from pathlib import Path

from ecoassist.errors import ConfigError
from ecoassist.io import check_writable
from ecoassist.reporting import write_report
from ecoassist.reporting.data import run_name


def report_run(run_dir: Path, out_dir: Path | None = None) -> int:
    """0 whenever a report was written, FAIL verdicts included (they are data); a ConfigError when the
    run directory is unusable (the command's exit 2)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise ConfigError(f"{run}: not a run directory")
    out = Path(out_dir) if out_dir else Path("reports") / run_name(run)
    check_writable(out, directory=True)
    result = write_report(run, out)
    print(f"report: {result.html}\n        {result.pdf}\n        {result.junit}"
          + (f"\n        {result.episodes_csv}" if result.episodes_csv else ""))
    print(result.summary())
    for p in result.problems:
        print(f"note: {p}")
    return 0
