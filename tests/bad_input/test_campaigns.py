"""Bad campaigns and drive cycles: `ecoassist evaluate` refuses each with one line naming the file (and
key) and the problem, before it writes anything to the run directory; with 2 workers as with 1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.bad_input.harness import expect_clean_refusal

NO_FILTER = "name: t\necbf: {enabled: false}\n"
GOOD = """cycles: [{cycle}]
masses_kg: [7500]
drivers: [{{name: conscientious, initial_gap_m: 20}}]
controllers: [baseline]
workers: {workers}
"""
CYCLE_HEADER = "time_s,speed_kmh\n"


def _evaluate(tmp_path: Path, campaign: str, capsys, names, extra: tuple[str, ...] = (), config: str = NO_FILTER):
    (tmp_path / "cfg.yaml").write_text(config)
    (tmp_path / "campaign.yaml").write_bytes(campaign.encode("latin-1"))
    run = tmp_path / "run"
    run.mkdir()
    (run / "keep.txt").write_text("the run's earlier work\n")
    argv = ["evaluate", "--run", str(run), "--config", str(tmp_path / "cfg.yaml"),
            "--campaign", str(tmp_path / "campaign.yaml"), *extra]
    return expect_clean_refusal(argv, capsys, names=names, watch=[run])


@pytest.mark.parametrize("body, names", [
    ("cycles: [nycc\n", ["campaign.yaml: line 3, column 1", "not valid YAML"]),
    (b"cycles: [nycc]\n# \xe9t\xe9\n", ["campaign.yaml", "not UTF-8 text"]),
    ("cycles: [artmis_urban]\n", ["campaign.yaml", "cycles[0]", "unknown drive cycle 'artmis_urban'"]),
    ("cycles: [no_such_cycle.csv]\n", ["campaign.yaml", "cycles[0]", "no_such_cycle.csv", "not found"]),
    ("drivers: [{name: sleepy, initial_gap_m: 20}]\n", ["campaign.yaml", "drivers[0]", "got 'sleepy'"]),
    ("drivers: [{name: distracted, initial_gap_m: 0}]\n", ["campaign.yaml", "drivers[0].initial_gap_m"]),
    ("masses_kg: [0]\n", ["campaign.yaml", "masses_kg[0]", "greater than or equal to 1000"]),
    ("masses_kg: [7500, -7500]\n", ["campaign.yaml", "masses_kg[1]", "greater than or equal to 1000"]),
    ("grades_rad: [0.5]\n", ["campaign.yaml", "grades_rad[0]", "less than or equal to 0.15"]),
    ("controllers: [baseline, mpc]\n", ["campaign.yaml", "controllers[1]"]),
    ("masses_kg: [7500, 7500.0]\n", ["campaign.yaml", "two episodes would have the key", "listed twice"]),
    ("cycles: [nycc, nycc]\n", ["campaign.yaml", "two episodes would have the key"]),
])
def test_bad_campaign(tmp_path, capsys, body, names):
    if isinstance(body, bytes):
        body = body.decode("latin-1")  # written back as those bytes by _evaluate
    _evaluate(tmp_path, body if "controllers" in body else "controllers: [baseline]\n" + body, capsys, names)


def test_missing_policy_is_refused_before_anything_is_written(tmp_path, capsys):
    """Before: the baseline sweep and eval/ were written, then the refusal came."""
    _evaluate(tmp_path, "cycles: [nycc]\ncontrollers: [baseline, rl_ecbf]\nseeds: [0, 1]\n", capsys,
              ["missing trained policy", "policies/seed0.pt", "policies/seed1.pt"])


def test_bad_campaign_in_the_experiment_config(tmp_path, capsys):
    (tmp_path / "cfg.yaml").write_text(NO_FILTER + "campaign: {cycles: [nycc], masses_kg: [-1]}\n")
    run = tmp_path / "run"
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(tmp_path / "cfg.yaml")], capsys,
                         names=["cfg.yaml", "campaign.masses_kg[0]"], watch=[run])
    assert not run.exists()


@pytest.mark.parametrize("text, names", [
    (CYCLE_HEADER + "0,0\n1,abc\n", ["bad.csv: line 3", "is not a number"]),
    (CYCLE_HEADER + "0,0\n1,nan\n2,3\n", ["bad.csv", "not a finite number"]),
    (CYCLE_HEADER + "0,0\n2,5\n1,5\n", ["bad.csv", "time must increase strictly"]),
    (CYCLE_HEADER + "0,0\n1,500\n", ["bad.csv", "is outside [0, 70] m/s"]),
    ("", ["bad.csv", "a drive cycle needs at least two"]),
    (CYCLE_HEADER, ["bad.csv", "a drive cycle needs at least two"]),
    ("time,speed\n0,0\n1,5\n", ["bad.csv", "cannot tell the speed unit"]),
    (b"time_s,speed_kmh\n0,0\n1,\xe9\n", ["bad.csv", "not UTF-8 text"]),
])
def test_bad_cycle_file(tmp_path, capsys, text, names):
    """Before: each became a failed episode record (written into the run) and rc 1."""
    p = tmp_path / "cycles" / "bad.csv"
    p.parent.mkdir()
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    _evaluate(tmp_path, GOOD.format(cycle="cycles/bad.csv", workers=1), capsys,
              ["campaign.yaml", "cycles[0]", *names])


def test_two_cycle_files_with_one_name(tmp_path, capsys):
    """Before: both ran under one episode key, the second overwrote the first's record and trace."""
    for d in ("city_a", "city_b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "loop.csv").write_text(CYCLE_HEADER + "0,0\n10,30\n20,0\n")
    camp = GOOD.format(cycle="city_a/loop.csv, city_b/loop.csv", workers=1)
    _evaluate(tmp_path, camp, capsys, ["campaign.yaml", "cycles[1]", "city_a/loop.csv", "city_b/loop.csv",
                                       "same name 'loop'"])


def test_relative_cycle_resolves_from_the_campaign_file(tmp_path, monkeypatch, capsys):
    """Before: from the working directory, so another file of that name was driven silently."""
    from ecoassist.pipelines.config import load_campaign

    (tmp_path / "campaigns").mkdir()
    (tmp_path / "campaigns" / "loop.csv").write_text(CYCLE_HEADER + "0,0\n10,30\n20,0\n")
    (tmp_path / "loop.csv").write_text(CYCLE_HEADER + "0,0\n1,abc\n")  # a different file, beside the cwd
    (tmp_path / "campaigns" / "c.yaml").write_text(GOOD.format(cycle="loop.csv", workers=1))
    monkeypatch.chdir(tmp_path)
    camp = load_campaign("campaigns/c.yaml")
    assert camp.cycles == [str(tmp_path / "campaigns" / "loop.csv")]


@pytest.fixture(scope="module")
def paper_fmu_and_spec(tmp_path_factory):
    """The built-in truck as a 'foreign' FMU, with its nominal spec written as a vehicle spec file."""
    from ecoassist.fmu.builder import ensure_fmu
    from ecoassist.models.parameters import load_parameters
    from ecoassist.vehicle.files import save_vehicle_spec
    from ecoassist.vehicle.spec import VehicleSpec

    params = load_parameters("paper")
    spec = VehicleSpec.from_parameters(params)
    fm = spec.fuel_map
    speed = fm.x0 + fm.dx * np.arange(fm.nx)
    grids = {"speed_radps": speed, "torque_nm": fm.y0 + fm.dy * np.arange(fm.ny),
             "fuel_gps": np.array(fm.values).reshape(fm.nx, fm.ny),
             "full_load_nm": np.array([spec.full_load(w) for w in speed]),
             "motoring_nm": np.array([spec.motoring(w) for w in speed])}
    path = tmp_path_factory.mktemp("spec") / "truck.yaml"
    save_vehicle_spec(spec, path, grids)
    return ensure_fmu(params).path, path


@pytest.mark.parametrize("workers", [1, 2])
def test_missing_vehicle_is_one_line_with_any_number_of_workers(tmp_path, capsys, paper_fmu_and_spec, workers):
    """Before, with 2 workers: a BrokenProcessPool traceback (the error came from the pool's initializer)."""
    fmu, _ = paper_fmu_and_spec
    _evaluate(tmp_path, GOOD.format(cycle="nycc", workers=workers) + "grades_rad: [0, 0.01]\n", capsys,
              ["plant.vehicle"], extra=("--fmu", str(fmu)))


@pytest.mark.parametrize("workers", [1, 2])
def test_bad_signal_map_is_one_line_with_any_number_of_workers(tmp_path, capsys, paper_fmu_and_spec, workers):
    fmu, spec = paper_fmu_and_spec
    smap = tmp_path / "map.yaml"
    smap.write_text("signals:\n  vehicle_speed: {variable: VehSpd, unit: km/h}\n")
    _evaluate(tmp_path, GOOD.format(cycle="nycc", workers=workers) + "grades_rad: [0, 0.01]\n", capsys,
              ["map.yaml", "wheel_torque_request", "not mapped"],
              extra=("--fmu", str(fmu), "--map", str(smap), "--vehicle", str(spec)))


def test_run_directory_that_is_a_file(tmp_path, capsys):
    """Before: a FileExistsError traceback."""
    (tmp_path / "cfg.yaml").write_text(NO_FILTER)
    (tmp_path / "campaign.yaml").write_text(GOOD.format(cycle="nycc", workers=1))
    (tmp_path / "run").write_text("not a directory\n")
    expect_clean_refusal(["evaluate", "--run", str(tmp_path / "run"), "--config", str(tmp_path / "cfg.yaml"),
                          "--campaign", str(tmp_path / "campaign.yaml")], capsys,
                         names=[str(tmp_path / "run"), "cannot open the run directory"], watch=[tmp_path])
