"""A Tier B figure on a part of the cycle is compared with the run's controllers driven on that part:
driven again in the process (`evaluate.drive_here`), as the campaign drove them, writing nothing into
the run."""

import pytest

from ecoassist.models.parameters import DATA_DIR
from ecoassist.pipelines.bound_cli import on_the_part
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.pipelines.evaluate import evaluate
from ecoassist.pipelines.run import install_shipped_policies, shipped_dir, with_policy_dwell_of


def test_the_run_s_controllers_on_a_part_of_the_episode(tmp_path, truck_fmu):
    lines = (DATA_DIR / "cycles" / "artemis_urban_kmh.csv").read_text().splitlines()
    cycle = tmp_path / "artemis_head_kmh.csv"
    cycle.write_text("\n".join(lines[:42]) + "\n")  # header + 0..40 s
    run = tmp_path / "run"
    cfg = load_experiment(DEFAULT_CONFIG)
    seeds = install_shipped_policies(cfg, run)[:1]
    cfg = with_policy_dwell_of(cfg, shipped_dir(cfg) / "config.yaml")
    drivers = [d for d in cfg.campaign.drivers if d.name == "conscientious"]
    campaign = cfg.campaign.model_copy(update={"cycles": [str(cycle)], "drivers": drivers, "seeds": seeds,
                                               "workers": 1, "controllers": ["baseline", "baseline_ecbf", "rl_ecbf"]})
    cfg = cfg.model_copy(update={"campaign": campaign})
    records = evaluate(cfg, run, campaign, workers=1, progress=False)
    before = sorted(p.relative_to(run) for p in run.rglob("*"))
    result = {"cycle": str(cycle), "driver": "conscientious", "mass_kg": 7500.0}
    # the whole episode driven again: the campaign's records, exactly (the same controllers, built the same way)
    again = {r["controller"]: r["metrics"] for r in on_the_part(cfg, run, result, records, 40.0)}
    assert again == {r["controller"]: r["metrics"] for r in records}
    part = {r["controller"]: r["metrics"] for r in on_the_part(cfg, run, result, records, 20.0)}
    assert set(part) == {"baseline", "baseline_ecbf", "rl_ecbf"}
    for name, m in part.items():
        assert m["distance_km"] < again[name]["distance_km"]
        assert m["reward_mean"] != pytest.approx(again[name]["reward_mean"], abs=1e-9)
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == before  # nothing written into the run
