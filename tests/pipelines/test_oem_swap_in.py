"""The OEM swap-in path end to end, through a signal map only: a variant FMU of our builder with
other names and units (km/h, %, kg/h, rpm), 6 gears, an engine-torque lag and no FMU state runs
through check-fmu, identify, a short train, evaluate and report."""

from __future__ import annotations

import json

import pytest

from ecoassist.fmu.builder import variant_fmu
from ecoassist.models.signal_maps import OEM_DEMO_MAP
from ecoassist.pipelines.cli import main

TINY_AGENT = "{hidden_sizes: [32, 32], batch_size: 32, num_samples: 4, learning_starts: 100, retrace_steps: 5}"


@pytest.fixture(scope="module")
def oem_fmu():
    return variant_fmu("oem_demo").path


def test_oem_fmu_end_to_end_through_a_map(oem_fmu, tmp_path, capsys):
    fmu, smap = str(oem_fmu), str(OEM_DEMO_MAP)
    assert main(["check-fmu", fmu, "--map", smap, "--json", str(tmp_path / "check.json")]) == 0
    check = json.loads((tmp_path / "check.json").read_text())
    assert check["reset_strategy"] == "reset" and check["n_gears"] == 6  # no FMU state: fmi2Reset

    spec = tmp_path / "oem.yaml"
    assert main(["identify", "--fmu", fmu, "--map", smap, "-o", str(spec), "--mass-range", "5000", "10000"]) == 0
    assert spec.exists() and spec.with_suffix(".fit.png").exists()

    cfg = tmp_path / "oem_cfg.yaml"
    cfg.write_text(f"""name: oem
plant: {{fmu: {fmu}, map: {smap}, vehicle: {spec}}}
agent: {TINY_AGENT}
training: {{cycle: nycc, total_steps: 300, agent_period: 5, checkpoint_every: 150}}
campaign:
  cycles: [nycc]
  drivers: [{{name: distracted, initial_gap_m: 100}}]
  controllers: [baseline_dwell, baseline_ecbf, rl_ecbf]
  seeds: [0]
  workers: 1
""")
    run = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(run)]) == 0
    assert (run / "policies" / "seed0.pt").exists() and (run / "train" / "seed0" / "summary.json").exists()
    report = tmp_path / "report"
    assert main(["run", "--config", str(cfg), "--out", str(run), "--report", str(report)]) == 0  # the run's policy
    records = [json.loads(x) for x in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    assert {r["controller"] for r in records} == {"baseline_dwell", "baseline_ecbf", "rl_ecbf"}
    assert all(r["status"] == "ok" for r in records), [r["error"] for r in records]
    filtered = [r for r in records if r["controller"] != "baseline_dwell"]
    assert all(r["metrics"]["collisions"] == 0 for r in filtered)  # the robust ECBF on the foreign FMU
    foreign = json.loads((run / "plant" / "foreign.json").read_text())
    assert foreign["margin_mps2"] > 0 and foreign["reset_strategy"] == "reset"
    assert {r["variable"] for r in foreign["signal_map"]} >= {"VehSpd", "TqWhlReq", "FuelFlow", "EngSpd"}
    html = (report / "report.html").read_text()
    assert "Foreign FMU" in html and "VehSpd" in html and "Identification fits" in html
    assert (report / "report.pdf").read_bytes().startswith(b"%PDF") and (report / "junit.xml").exists()
