"""Composing the app's config from override strings, with Hydra's errors made one line.

Used by the app's preflight (``cli.py``) and by the scripts and tests, which build configs
exactly as the command line does: ``compose_config(["experiment=light_stability", "agents=8"])``.
"""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.types import ConfigError

CONF = Path(__file__).resolve().parent.parent / "conf"


def compose_config(overrides: list[str], with_hydra: bool = False) -> DictConfig:
    """The config of the command line ``overrides``; Hydra's errors become a ConfigError.

    ``with_hydra`` keeps the ``hydra`` node (the launcher and its settings).
    """
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=overrides, return_hydra_config=with_hydra)
    except MissingConfigException as error:
        options = error.options or []
        first = str(error).splitlines()[0]
        group = _group_of(first, overrides)
        hint = _launcher_hint(group)
        raise ConfigError(group, f"no such option; allowed: {', '.join(options)}{hint}") from None
    except OverrideParseException as error:
        raise ConfigError("command line", f"cannot parse: {str(error).splitlines()[0]}") from None
    except HydraException as error:
        cause = error.__cause__
        if str(error).startswith("Error merging override") and getattr(cause, "full_key", None):
            # a typed key (e.g. hydra.launcher.n_jobs=x): the schema says what is wrong
            raise ConfigError(cause.full_key, str(cause).splitlines()[0]) from None  # type: ignore[union-attr]
        raise _unknown_key(error, overrides) from None


LAUNCHERS = ("joblib", "submitit_local", "submitit_slurm")  # the sweep extra's Hydra plugins


def _launcher_hint(group: str) -> str:
    """Where the launchers that Hydra lacks come from."""
    if group.startswith("hydra/launcher=") and group.partition("=")[2] in LAUNCHERS:
        return " (the joblib and submitit launchers come with: pip install -e '.[sweep]')"
    return ""


def _group_of(message: str, overrides: list[str]) -> str:
    """The override named in "Could not find 'predictor/nope'", as the user wrote it."""
    missing = message.split("'")[-2] if message.count("'") >= 2 else message
    group, _, option = missing.rpartition("/")
    for line in overrides:
        key, _, value = line.lstrip("+~").partition("=")
        if key.split("@")[0] == group and option in value.split(","):
            return f"{key}={option}"
    return missing


def _unknown_key(error: HydraException, overrides: list[str]) -> ConfigError:
    """Turns "Could not override 'a.b'" into a line naming the key and the keys allowed beside it."""
    text = str(error).splitlines()[0]
    key = text.split("'")[1] if text.count("'") >= 2 else ""
    if not key:
        return ConfigError("command line", text)
    parent, _, _ = key.rpartition(".")
    with_hydra = key.startswith("hydra.")
    base = _compose_plain([o for o in overrides if not o.lstrip("+~").startswith(key)], with_hydra)
    node = OmegaConf.select(base, parent) if parent and base is not None else base
    if isinstance(node, DictConfig):
        allowed = ", ".join(str(k) for k in node if not str(k).startswith("_"))
        if parent == "hydra.launcher" and base is not None:
            launcher = base.hydra.runtime.choices.get("hydra/launcher")
            choose = ", ".join(f"hydra/launcher={name}" for name in LAUNCHERS)
            allowed = allowed or f"none (launchers with settings: {choose})"
            return ConfigError(key, f"no such key for hydra/launcher={launcher}; allowed: {allowed}")
        return ConfigError(key, f"no such key; allowed here: {allowed} (add a new key with +{key}=...)")
    return ConfigError(key, f"no such key{f' ({parent} is not set)' if parent else ''}")


def _compose_plain(overrides: list[str], with_hydra: bool = False) -> DictConfig | None:
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=overrides, return_hydra_config=with_hydra)
    except HydraException:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", return_hydra_config=with_hydra)


def sweep_points(overrides: list[str]) -> list[list[str]]:
    """Override lists covering every value of every swept key (not the whole product)."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    fixed = [str(o.input_line) for o in parsed if not o.is_sweep_override()]
    sweeps = [(o, list(o.sweep_string_iterator())) for o in parsed if o.is_sweep_override()]
    first = [f"{o.get_key_element()}={values[0]}" for o, values in sweeps]
    points = [fixed + first]
    for i, (override, values) in enumerate(sweeps):
        for value in values[1:]:
            others = first[:i] + first[i + 1 :]
            points.append(fixed + others + [f"{override.get_key_element()}={value}"])
    return points
