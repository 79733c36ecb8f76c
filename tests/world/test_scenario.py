from __future__ import annotations

import numpy as np
import pytest

from ecoassist.errors import ConfigError
from ecoassist.world.scenario import (
    Randomization,
    ScenarioConfig,
    lead_trajectory,
    load_scenario,
    scenario,
    smooth_bounded_noise,
)


def test_lead_follows_the_cycle_from_the_initial_gap():
    lead = lead_trajectory(ScenarioConfig(cycle="artemis_urban", initial_gap_m=30.0))
    assert lead.n_steps == 9930
    assert lead.position_m[0] == 30.0
    assert lead.position_m[-1] - 30.0 == pytest.approx(4870, abs=3)


def test_noise_is_smooth_bounded_and_never_makes_speed_negative():
    rng = np.random.default_rng(1)
    n = smooth_bounded_noise(rng, 20000, 0.1, 1.5, 10.0)
    assert np.abs(n).max() <= 1.5 and np.abs(n).max() > 0.5
    assert np.abs(np.diff(n)).max() / 0.1 <= 2 * np.pi * 1.5 / 10.0  # |dn/dt| bound of the construction
    lead = lead_trajectory(ScenarioConfig(lead_noise_mps=1.5, seed=3))
    clean = lead_trajectory(ScenarioConfig())
    assert (lead.speed_mps >= 0).all()
    assert np.abs(lead.speed_mps - clean.speed_mps).max() > 0.3
    assert (lead.speed_mps[clean.speed_mps == 0] == 0).all()  # still at standstill


def test_randomization_is_seeded():
    r = Randomization()
    a = r.sample(np.random.default_rng(7), ScenarioConfig())
    b = r.sample(np.random.default_rng(7), ScenarioConfig())
    assert a == b
    assert 5000 <= a.mass_kg <= 10000 and 10 <= a.initial_gap_m <= 350
    assert a.driver_name in ("conscientious", "distracted")


def test_grade_profile():
    cfg = ScenarioConfig(grade_profile=[(0.0, 0.0), (100.0, 0.02), (200.0, -0.01)])
    assert cfg.grade_at(50.0) == pytest.approx(0.01)
    assert cfg.grade_at(1000.0) == -0.01


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mass_kg": 100.0}, r"mass_kg: Input should be greater than or equal to 1000"),
        ({"initial_gap_m": -1.0}, r"initial_gap_m"),
        ({"grade_profile": [(0.0, 0.0)]}, r"grade_profile needs >= 2 points"),
        ({"speed": 3}, r"speed: unknown key"),
    ],
)
def test_bad_scenario_values_name_their_key(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        scenario(**kwargs)


def test_scenario_file_errors(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("cycle: artemis_urban\ndriver: {tau_s: -1}\n")
    with pytest.raises(ConfigError, match=r"s\.yaml: driver\.tau_s"):
        load_scenario(p)


def test_randomization_bounds_checked():
    with pytest.raises(ValueError, match="mass_kg: lower bound"):
        Randomization(mass_kg=(9000.0, 5000.0))
