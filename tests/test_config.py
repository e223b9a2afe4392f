"""Config round trip: config.yaml reproduces the experiment and reads like one."""

import pytest
import yaml

from riskrl.base.config import dump_yaml, load_experiment, validate
from tests.conftest import ROOT


@pytest.mark.parametrize("name", ["paper-grid", "paper-continuous", "continuous-tiles8"])
def test_resolved_config_round_trips(name):
    exp = load_experiment(ROOT / "experiments" / f"{name}.yaml")
    text = dump_yaml(exp)
    assert validate(yaml.safe_load(text), "config.yaml") == exp
    if exp.env.type == "grid":
        assert "layout: |" in text and "\n    #.S....#\n" in text  # a readable block, not one string
