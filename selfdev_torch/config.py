"""Composing the app's config from override strings, with Hydra's errors made one line.

Used by the app's preflight (``cli.py``) and by the scripts and tests, which build configs
exactly as the command line does: ``compose_config(["experiment=light_stability", "agents=8"])``.
"""

from __future__ import annotations

import difflib
import sysconfig
from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.types import ConfigError


def conf_candidates() -> list[Path]:
    """Where the configs may be: ``conf/`` of the checkout beside the package (a clone, an editable
    install), else the copy a wheel installs as data files, ``<prefix>/share/selfdev_torch/conf``
    (the environment's prefix, or the user's for ``pip install --user``)."""
    places = [Path(__file__).resolve().parent.parent / "conf"]
    schemes = [None] + [s for s in sysconfig.get_scheme_names() if s.endswith("_user")]
    for scheme in schemes:
        try:
            data = sysconfig.get_path("data", scheme) if scheme else sysconfig.get_path("data")
        except KeyError:
            continue
        places.append(Path(data) / "share" / "selfdev_torch" / "conf")
    return list(dict.fromkeys(places))


def find_conf() -> Path:
    """The first of :func:`conf_candidates` holding ``config.yaml`` (the first one if none does)."""
    places = conf_candidates()
    return next((p for p in places if (p / "config.yaml").is_file()), places[0])


CONF = find_conf()


def check_conf() -> None:
    """Raises a :class:`ConfigError` naming where the configs were looked for, if they are absent."""
    if not (CONF / "config.yaml").is_file():
        looked = ", ".join(str(p) for p in conf_candidates())
        message = f"the configs are not installed (no config.yaml in: {looked}); reinstall the package"
        raise ConfigError("conf", message)


def did_you_mean(word: str, allowed: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``allowed`` to a misspelled ``word``, else ``""``."""
    close = difflib.get_close_matches(word, allowed, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def compose_config(overrides: list[str], with_hydra: bool = False) -> DictConfig:
    """The config of the command line ``overrides``; Hydra's errors become a ConfigError.

    ``with_hydra`` keeps the ``hydra`` node (the launcher and its settings).
    """
    check_conf()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=overrides, return_hydra_config=with_hydra)
    except MissingConfigException as error:
        options = error.options or []
        first = str(error).splitlines()[0]
        group = _group_of(first, overrides)
        hint = _launcher_hint(group) or did_you_mean(group.rpartition("=")[2].rpartition("/")[2], options)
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
    parent, _, name = key.rpartition(".")
    with_hydra = key.startswith("hydra.")
    base = _compose_plain([o for o in overrides if not o.lstrip("+~").startswith(key)], with_hydra)
    node = OmegaConf.select(base, parent) if parent and base is not None else base
    if isinstance(node, DictConfig):
        keys = [str(k) for k in node if not str(k).startswith("_")]
        allowed = ", ".join(keys)
        if parent == "hydra.launcher" and base is not None:
            launcher = base.hydra.runtime.choices.get("hydra/launcher")
            choose = ", ".join(f"hydra/launcher={name}" for name in LAUNCHERS)
            allowed = allowed or f"none (launchers with settings: {choose})"
            return ConfigError(key, f"no such key for hydra/launcher={launcher}; allowed: {allowed}")
        hint = "" if "=" in name else did_you_mean(name, keys)  # "seed=0,1": a sweep, not a typo
        hint = hint or f" (add a new key with +{key}=...)"
        return ConfigError(key, f"no such key; allowed here: {allowed}{hint}")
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
