"""`extends:` in an experiment config: the base's sections with this file's keys merged over them."""

from __future__ import annotations

import pytest

from ecoassist.errors import ConfigError
from ecoassist.pipelines.config import load_experiment


def test_a_config_extends_another_section_by_section(tmp_path):
    (tmp_path / "base.yaml").write_text("name: base\necbf: {z0_m: 3.0, lead_decel_max_mps2: 6.0}\n"
                                        "training: {total_steps: 123, seed: 4}\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\nname: child\necbf: {z0_m: 4.0}\n")
    cfg = load_experiment(tmp_path / "child.yaml")
    assert (cfg.name, cfg.ecbf.z0_m, cfg.ecbf.lead_decel_max_mps2) == ("child", 4.0, 6.0)
    assert (cfg.training.total_steps, cfg.training.seed) == (123, 4)


def test_the_shipped_safety_config_is_the_paper_experiment_on_a_randomized_campaign():
    paper, safety = load_experiment("pipelines/configs/paper.yaml"), load_experiment("pipelines/configs/safety.yaml")
    assert safety.agent == paper.agent and safety.ecbf == paper.ecbf and safety.training == paper.training
    assert safety.shipped_policies == "paper" and safety.campaign.randomized is not None


@pytest.mark.parametrize(("body", "message"), [
    ("extends: nowhere\n", "extends: no config 'nowhere'"),
    ("extends: [a, b]\n", "extends: expected a config name or path"),
    ("extends: me.yaml\n", "extends itself"),
])
def test_bad_extends(tmp_path, body, message):
    (tmp_path / "me.yaml").write_text(body)
    with pytest.raises(ConfigError, match=message):
        load_experiment(tmp_path / "me.yaml")
