"""`ecoassist report` (pipelines/report.py): FAIL verdicts are data, an unusable run directory is one line."""

from __future__ import annotations

from ecoassist.pipelines.cli import main
from ecoassist.pipelines.report import report_run
from tests.reporting.fixtures import build_run


def test_cli_returns_zero_on_fail_and_two_on_a_bad_input(tmp_path, monkeypatch, capsys):
    run = build_run(tmp_path, fmu_ok=False, evaluate=False)
    monkeypatch.chdir(tmp_path)
    assert report_run(run) == 0
    out = capsys.readouterr().out
    assert "R8  FAIL" in out and "report.html" in out
    assert (tmp_path / "reports" / run.name / "junit.xml").exists()
    assert main(["report", "--run", str(tmp_path / "nope")]) == 2  # one line, via the CLI
    assert "nope: not a run directory" in capsys.readouterr().err
