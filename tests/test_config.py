"""Composing configs: "did you mean" for misspelled keys and options, and where the configs are
found (the checkout's conf/, or the copy a wheel installs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from selfdev_torch import config
from selfdev_torch.config import compose_config, did_you_mean
from selfdev_torch.types import ConfigError

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(
    "override, key, hint",
    [
        ("predictor=elmann", "predictor=elmann", "(did you mean 'elman'?)"),
        ("experiment=light_stabilty", "experiment=light_stabilty", "(did you mean 'light_stability'?)"),
        (
            "motivation.familiarity_binz=3",
            "motivation.familiarity_binz",
            "(did you mean 'familiarity_bins'?)",
        ),
        ("actuation.horizn=2", "actuation.horizn", "(did you mean 'horizon'?)"),
    ],
)
def test_misspelled_keys_and_options_get_a_suggestion(override, key, hint):
    with pytest.raises(ConfigError) as raised:
        compose_config([override])
    assert raised.value.key == key
    assert str(raised.value).endswith(hint)


def test_a_new_key_gets_no_suggestion_but_the_plus_syntax():
    with pytest.raises(ConfigError) as raised:
        compose_config(["motivation.something_else=3"])
    assert str(raised.value).endswith("(add a new key with +motivation.something_else=...)")


def test_did_you_mean():
    assert did_you_mean("elmann", ["elman", "gru"]) == " (did you mean 'elman'?)"
    assert did_you_mean("zzz", ["elman", "gru"]) == ""


def test_configs_found_in_the_checkout_first():
    assert config.CONF == ROOT / "conf" == config.conf_candidates()[0]
    assert any(p.parts[-3:] == ("share", "selfdev_torch", "conf") for p in config.conf_candidates())


def test_missing_configs_say_where_they_were_looked_for(monkeypatch, tmp_path):
    monkeypatch.setattr(config, "CONF", tmp_path)
    with pytest.raises(ConfigError) as raised:
        compose_config([])
    assert raised.value.key == "conf" and "the configs are not installed" in str(raised.value)


def test_the_wheel_carries_every_config_folder():
    """pyproject's data-files name every folder of conf/ with every file in it."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    data_files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    shipped = set()
    for destination, patterns in data_files.items():
        assert destination.startswith("share/selfdev_torch/conf")
        for pattern in patterns:
            shipped |= {p.relative_to(ROOT) for p in ROOT.glob(pattern)}
    files = {p.relative_to(ROOT) for p in (ROOT / "conf").rglob("*") if p.is_file()}
    assert files == shipped
