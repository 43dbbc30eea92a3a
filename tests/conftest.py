"""Shared fixtures: the real config of conf/, composed with Hydra's compose API and shrunk."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF = Path(__file__).resolve().parent.parent / "conf"


def compose_config(*overrides: str, steps: int = 20, agents: int = 2) -> DictConfig:
    """The config of ``conf/`` with command-line ``overrides``, shrunk to ``steps`` and ``agents``.

    The sizes are set after composing, so they win over any experiment preset.
    """
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    cfg.steps, cfg.agents = steps, agents
    return cfg


@pytest.fixture
def make_cfg() -> Callable[..., DictConfig]:
    """``make_cfg("predictor=elman", steps=50, agents=1)``: a small real config."""
    return compose_config
