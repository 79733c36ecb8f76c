"""`ecoassist init`: from an FMU and its map to a config that `ecoassist run` takes as it is. On the
oem_demo variant: identified, masses from the FMU's declared range, cycles it can drive, validated on
the way out, never over an existing file without --force; a tiny run over it gives a report with the
foreign-FMU section and without paper wording."""

from __future__ import annotations

import json
import re

import pytest

from ecoassist.fmu.builder import variant_fmu
from ecoassist.models.signal_maps import BOX_DEMO_MAP, OEM_DEMO_MAP
from ecoassist.pipelines.cli import main
from ecoassist.pipelines.config import load_experiment
from tests.pipelines.tiny_training import AGENT


@pytest.fixture(scope="module")
def oem_fmu():
    return variant_fmu("oem_demo").path


def test_init_writes_a_config_for_the_fmu_and_run_gives_a_report(oem_fmu, tmp_path, capsys):
    cfg_path = tmp_path / "my.yaml"
    assert main(["init", "--fmu", str(oem_fmu), "--map", str(OEM_DEMO_MAP), "-o", str(cfg_path)]) == 0
    cfg = load_experiment(cfg_path)
    spec_path = tmp_path / "my.vehicle.yaml"
    assert cfg.plant.fmu == str(oem_fmu) and cfg.plant.vehicle == str(spec_path) and spec_path.exists()
    assert spec_path.with_suffix(".fit.png").exists()
    assert cfg.campaign.masses_kg == [5000.0, 7500.0, 10000.0]  # the FMU's declared min, start, max
    assert cfg.training.randomization.mass_kg == (5000.0, 10000.0)
    assert cfg.ecbf.margin_mps2 is None and "m/s2 for this FMU" in cfg_path.read_text()
    assert 1000 <= cfg.training.total_steps and "measured" in cfg_path.read_text()

    # an existing file is kept unless --force (and then the given spec is reused, not identified again)
    before = cfg_path.read_text()
    assert main(["init", "--fmu", str(oem_fmu), "--map", str(OEM_DEMO_MAP), "-o", str(cfg_path)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err and cfg_path.read_text() == before
    assert main(["init", "--fmu", str(oem_fmu), "--map", str(OEM_DEMO_MAP), "-o", str(cfg_path), "--force",
                 "--vehicle", str(spec_path)]) == 0
    assert load_experiment(cfg_path) == cfg

    # the same config, made tiny for the test: a 40 s cycle, one driver, one mass, a tiny agent
    cycle = tmp_path / "hump.csv"
    cycle.write_text("time_s,speed_kmh\n" + "".join(f"{t},{min(t, 40 - t) * 2.5:.3f}\n" for t in range(41)))
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(f"""extends: {cfg_path}
name: tiny
agent: {AGENT[:-1]}, compile: false}}
training:
  cycle: {cycle}
  agent_period: 10
  validation: {{masses_kg: [7500]}}
  policy: {{baseline_dwell_s: 2.0}}
campaign:
  cycles: [{cycle}]
  masses_kg: [7500]
  drivers: [{{name: conscientious, initial_gap_m: 20}}]
  controllers: [baseline_ecbf, rl_ecbf]
  seeds: [0]
  workers: 1
""")
    run, report = tmp_path / "run", tmp_path / "report"
    assert main(["run", "--config", str(tiny), "--train", "--steps", "40", "--out", str(run), "--report",
                 str(report)]) == 0
    summary = json.loads((run / "train" / "seed0" / "summary.json").read_text())
    assert summary["total_steps"] == 40 and summary["warm_start"]["clone_steps"] < 10  # shortened with --steps
    html = (report / "report.html").read_text()
    assert "Foreign FMU" in html and "TqWhlReq" in html and str(spec_path) in html
    assert "Table 1 as printed" not in html and "as in the paper" not in html and "canonical names" not in html
    assert "Identified parameters" in html and "gear 6 ratio" in html and "mean fuel rate of the sweep" in html

    # a plain `evaluate` into a fresh run records its plant too: `report` keeps the foreign-FMU section
    campaign = tmp_path / "campaign.yaml"
    campaign.write_text(f"cycles: [{cycle}]\nmasses_kg: [7500]\ndrivers: [{{name: distracted, initial_gap_m: 60}}]\n"
                        "controllers: [baseline_ecbf]\nworkers: 1\n")
    plain = tmp_path / "plain"
    assert main(["evaluate", "--run", str(plain), "--config", str(tiny), "--campaign", str(campaign)]) == 0
    assert main(["report", "--run", str(plain), "--out", str(tmp_path / "plain_report")]) == 0
    html = (tmp_path / "plain_report" / "report.html").read_text()
    assert "Foreign FMU" in html and str(OEM_DEMO_MAP) in html and str(spec_path) in html
    assert "canonical names" not in html and "Table 1 as printed" not in html


def test_init_takes_the_masses_the_fmu_declares(tmp_path):
    """box_demo declares 5000..7200 kg around 6500 kg, and tops at 92 km/h: cycles faster than that are left
    out and said so."""
    fmu = variant_fmu("box_demo").path
    out = tmp_path / "box.yaml"
    assert main(["init", "--fmu", str(fmu), "--map", str(BOX_DEMO_MAP), "-o", str(out)]) == 0
    cfg = load_experiment(out)
    assert cfg.campaign.masses_kg == [5000.0, 6500.0, 7200.0]
    assert "wltc3b" not in cfg.campaign.cycles and "artemis_urban" in cfg.campaign.cycles
    comments = re.sub(r"\s*\n\s*#\s*", " ", out.read_text())  # the wrapped comment lines as one
    assert re.search(r"left out: [a-z0-9_, ]*wltc3b", comments)


def test_wide_variable_limits_are_not_taken_for_a_loading_range(truck_fmu, tmp_path):
    """The built-in truck declares vehicle_mass 1..60 t (any truck's limits): its start value is taken."""
    out = tmp_path / "truck.yaml"
    assert main(["init", "--fmu", str(truck_fmu), "-o", str(out)]) == 0
    assert load_experiment(out).campaign.masses_kg == [7500.0]
    assert main(["init", "--fmu", str(truck_fmu), "-o", str(out), "--force", "--vehicle",
                 str(tmp_path / "truck.vehicle.yaml"), "--mass-range", "6000", "9000"]) == 0
    assert load_experiment(out).campaign.masses_kg == [6000.0, 7500.0, 9000.0]


def test_init_refuses_a_missing_fmu_with_one_line(tmp_path, capsys):
    assert main(["init", "--fmu", str(tmp_path / "nope.fmu"), "-o", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err
    assert "nope.fmu: no such FMU" in err and not (tmp_path / "x.yaml").exists()


def test_the_identified_parameters_have_every_gear_and_the_lag_where_the_spec_has_one():
    from ecoassist.models.parameters import load_parameters
    from ecoassist.pipelines.provenance import identified_parameters
    from ecoassist.vehicle.spec import VehicleSpec

    box = {r["parameter"]: r["value"] for r in identified_parameters(VehicleSpec.from_parameters(
        load_parameters("box_demo")))}
    assert box["final drive ratio"] == 4.11 and box["gear 10 ratio"] == 1.0 and "gear 11 ratio" not in box
    assert box["torque lag, rising (time constant)"] == 0.45  # box_demo's engine lags
    truck = {r["parameter"]: r["value"] for r in identified_parameters(VehicleSpec.from_parameters(
        load_parameters("paper")))}
    assert "gear 10 ratio" in truck and truck["torque lag"] == "none"  # the built-in truck has none
