"""The shipped config files load, and configs/default.yaml is exactly the defaults."""

from __future__ import annotations

from pathlib import Path

import pytest

from motlee_graph.config import Config, load_config

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_default_yaml_is_the_defaults():
    assert load_config(CONFIGS / "default.yaml") == Config()


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_every_shipped_config_loads(name):
    assert isinstance(load_config(CONFIGS / name), Config)
