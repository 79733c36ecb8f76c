"""`ecoassist export-ssp` and `ecoassist run-ssp` from the command line: a short episode with the
baseline in the assistant's slot, and the one-line errors."""

from __future__ import annotations

import csv

from ecoassist.pipelines.cli import main


def test_export_then_run_with_the_baseline(tmp_path, truck_fmu, capsys):
    ssp, out = tmp_path / "system.ssp", tmp_path / "run.csv"
    assert main(["export-ssp", "--plant", str(truck_fmu), "--cycle", "artemis_urban", "--driver", "distracted",
                 "--mass", "8000", "--initial-gap", "60", "--end-s", "30", "-o", str(ssp)]) == 0
    assert "SSP 1.0 schema: valid" in capsys.readouterr().out
    assert main(["run-ssp", str(ssp), "--baseline", "--csv", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "300 sweeps" in printed and "no collision" in printed
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 300 and float(rows[-1]["Plant.distance"]) > 50.0


def test_a_missing_assistant_is_one_line(tmp_path, capsys):
    assert main(["export-ssp", "--assistant", str(tmp_path / "nope.fmu"), "-o", str(tmp_path / "s.ssp")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.fmu" in err and not (tmp_path / "s.ssp").exists()
