"""No controller of a run beats the bound: a small run made here through the project's own evaluate
path (the baselines and the shipped policies, filtered and not, on the first 150 s of ARTEMIS Urban),
then the bound's front on the same episode; every controller must lie on or under it."""

import math

from ecoassist.bound.front import bound_at
from ecoassist.models.parameters import DATA_DIR
from ecoassist.pipelines.bound import DpSettings, place_controllers, run_bound
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.pipelines.evaluate import evaluate
from ecoassist.pipelines.run import install_shipped_policies, shipped_dir, with_policy_dwell_of


def test_no_controller_beats_the_bound(tmp_path, truck_fmu):
    lines = (DATA_DIR / "cycles" / "artemis_urban_kmh.csv").read_text().splitlines()
    cycle = tmp_path / "artemis_head_kmh.csv"
    cycle.write_text("\n".join(lines[:152]) + "\n")  # header + 0..150 s
    run = tmp_path / "run"
    cfg = load_experiment(DEFAULT_CONFIG)
    seeds = install_shipped_policies(cfg, run)[:2]
    assert seeds, "the shipped policies are part of the repository"
    cfg = with_policy_dwell_of(cfg, shipped_dir(cfg) / "config.yaml")
    drivers = [d for d in cfg.campaign.drivers if d.name == "conscientious"]
    campaign = cfg.campaign.model_copy(update={
        "cycles": [str(cycle)], "drivers": drivers, "seeds": seeds, "workers": 1,
        "controllers": ["baseline", "baseline_dwell", "baseline_ecbf", "rl_ecbf", "rl"]})
    records = evaluate(cfg, run, campaign, workers=1, progress=False)
    assert len(records) == 3 + 2 * len(seeds) and all(r["status"] == "ok" for r in records)

    result = run_bound(cfg, str(cycle), "conscientious", 7500.0, DpSettings(), (0.1, 1.0, 10.0, 1000.0),
                       tmp_path / "cache", None, progress=False, resim=False, rounds=0)
    placed = place_controllers(result, run)
    assert len(placed) == len(records)
    lowest = min(q["a_rms"] for q in result["front"])
    for c in placed:
        assert c["a_rms"] >= lowest, f"{c['controller']} tracks better than the bound can: {c}"
        assert math.isfinite(c["bound_mpg"]) and not c["beats_bound"], f"{c['controller']} beats the bound: {c}"
        assert c["mpg"] <= bound_at(result["front"], c["a_rms"])
    ref = next(c for c in placed if c["controller"] == "baseline_ecbf")
    assert abs(ref["mpg"] - result["reference"]["mpg"]) < 1e-9  # the bound's reference is the run's baseline_ecbf


def test_resimulated_policy_is_safe_and_close_to_the_dp(tmp_path, truck_fmu):
    """The DP's policy driven on the FMU behind the filter: collision-free, Z_min at the filter's z0, and
    within the stated gap of the DP model (MPG within 5 %, a_rms within 0.05 m/s²; on the whole of
    ARTEMIS Urban the gaps are 2.4 % and 0.04 m/s² at most)."""
    lines = (DATA_DIR / "cycles" / "artemis_urban_kmh.csv").read_text().splitlines()
    cycle = tmp_path / "artemis_head_kmh.csv"
    cycle.write_text("\n".join(lines[:152]) + "\n")
    cfg = load_experiment(DEFAULT_CONFIG)
    result = run_bound(cfg, str(cycle), "conscientious", 7500.0, DpSettings(), (0.3, 3.0), tmp_path / "cache", None,
                       progress=False, resim=True, rounds=0)
    for q in result["front"]:
        sim = q["resim"]
        assert sim["collisions"] == 0 and sim["z_min"] >= cfg.ecbf.z0_m - 0.1, sim
        assert abs(sim["mpg"] / q["mpg"] - 1.0) <= 0.05, (q["mpg"], sim["mpg"])
        assert abs(sim["a_rms"] - q["a_rms"]) <= 0.05, (q["a_rms"], sim["a_rms"])
