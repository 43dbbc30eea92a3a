"""The ``selfdev-run`` app (also ``python -m selfdev_torch``): a Hydra app with a preflight.

Before Hydra creates a run folder, the preflight composes the config from the command line
(each value of each swept key, for ``-m``), builds every part and checks every value, so a
mistake ends with one line naming the key and what is allowed, exit status 2, and no files.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import hydra
from hydra import compose, initialize_config_dir
from hydra._internal.utils import get_args_parser
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.types import ConfigError, NonFiniteError

CONF = Path(__file__).resolve().parent.parent / "conf"
EXIT_CONFIG, EXIT_NONFINITE = 2, 3


def fail(message: str, status: int) -> None:
    """Ends the program with one line on stderr."""
    sys.stderr.write(f"selfdev-run: error: {message}\n")
    sys.exit(status)


def compose_config(overrides: list[str]) -> DictConfig:
    """The config of the command line ``overrides``; Hydra's errors become a ConfigError."""
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=overrides)
    except MissingConfigException as error:
        options = ", ".join(error.options or [])
        first = str(error).splitlines()[0]
        raise ConfigError(_group_of(first, overrides), f"no such option; allowed: {options}") from None
    except OverrideParseException as error:
        raise ConfigError("command line", f"cannot parse: {str(error).splitlines()[0]}") from None
    except HydraException as error:
        raise _unknown_key(error, overrides) from None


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
    base = _compose_plain([o for o in overrides if not o.lstrip("+~").startswith(key)])
    node = OmegaConf.select(base, parent) if parent and base is not None else base
    if isinstance(node, DictConfig):
        allowed = ", ".join(str(k) for k in node if not str(k).startswith("_"))
        return ConfigError(key, f"no such key; allowed here: {allowed} (add a new key with +{key}=...)")
    return ConfigError(key, f"no such key{f' ({parent} is not set)' if parent else ''}")


def _compose_plain(overrides: list[str]) -> DictConfig | None:
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=overrides)
    except HydraException:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config")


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


def preflight(overrides: list[str], multirun: bool) -> None:
    """Composes and builds the config(s) of the command line; exits with one line if wrong."""
    from selfdev_torch.run import build

    try:
        points = sweep_points(overrides) if multirun else [overrides]
    except OverrideParseException as error:
        fail(f"command line: cannot parse: {str(error).splitlines()[0]}", EXIT_CONFIG)
    for point in points:
        try:
            build(compose_config(point))
        except ConfigError as error:
            fail(str(error), EXIT_CONFIG)


@hydra.main(version_base="1.3", config_path=str(CONF), config_name="config")
def task(cfg: DictConfig) -> float:
    """One Hydra job: one run in its own folder. Returns the final mean reward."""
    from selfdev_torch.run import run

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = run(cfg, out_dir)
    except ConfigError as error:
        _remove_run_folder(out_dir)
        fail(str(error), EXIT_CONFIG)
    except NonFiniteError as error:
        fail(f"{error} (run folder kept for inspection: {out_dir})", EXIT_NONFINITE)
    print(f"outputs: {out_dir}")
    return metrics["final"]["reward"]


def _remove_run_folder(out_dir: Path) -> None:
    """Deletes a run folder that holds nothing but what Hydra wrote before the run started."""
    if out_dir.is_dir() and {p.name for p in out_dir.iterdir()} <= {".hydra", "tb"}:
        shutil.rmtree(out_dir)
        parent = out_dir.parent
        while parent.name not in ("outputs", "multirun", "") and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    args, _ = get_args_parser().parse_known_args(argv)
    asks_info = args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
    if not asks_info and args.config_dir is None and args.config_path is None:
        preflight(args.overrides, bool(args.multirun))
    sys.argv = [sys.argv[0], *argv]
    try:
        task()
    except BrokenPipeError:  # e.g. `selfdev-run --help | head`
        sys.stderr.close()
