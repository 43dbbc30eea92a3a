"""What the predictor comparisons (``scripts/evaluate_predictors.py``, ``scripts/compare_predictors.py``)
share: predictor specs, error-curve scores, formatting and finding run folders.

- **Predictor specs.** A predictor is named on the command line as an option of
  ``conf/predictor/`` with optional overrides of its arguments::

      NAME                       e.g. elman
      NAME:KEY=VALUE[,KEY=VALUE] e.g. elman:hidden=24,lr=0.05

  which composes as the Hydra overrides ``predictor=NAME predictor.KEY=VALUE ...``. Values
  are Hydra override values, so lists and dicts work (commas inside brackets or quotes do not
  split): ``"elman:optimizer={_target_:torch.optim.Adam,_partial_:true,lr:0.01}"``. A key
  written ``+KEY=VALUE`` adds an argument the option's file does not set, ``~KEY`` removes one.
  The spec's label (in tables, CSV files and figure legends) is the spec as written, without
  spaces.
- **Statistics** (:mod:`selfdev_torch.stats`): 95% confidence intervals over ``n`` seeds
  (agents) are ``mean ± t·sd/√n``; for ``n = 1`` the half-width is NaN, written ``nan`` in CSV
  files and left out (no ``±``) in tables.
- **Error curves.** Row ``t`` of a trajectory's ``error_*`` arrays is the error made in
  predicting ``M(t)``, ``S(t)``, ``Motiv(t)`` from ``SM(t−1)``; row 0 holds 1 by convention
  (nothing was predicted), so every score here uses rows ``1 … T−1``. The *final* error is the
  mean over the last ``max(1, T // 10)`` rows, as ``metrics.json``'s ``final``; the *area under
  the error curve* (AUC) is the trapezoidal integral over rows ``1 … T−1`` with a step of 1
  (units: error × steps).
"""

from __future__ import annotations

import functools
import re
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.config import CONF, compose_config
from selfdev_torch.predictors.base import DEVICES
from selfdev_torch.runs import load_run
from selfdev_torch.stats import area, mean_ci, tail_rows
from selfdev_torch.types import MOTIVATION, ConfigError

DEVICE_NAMES = {"m": "Πm", "s": "Πs", "motiv": "Πmotiv"}


def options(group: str) -> list[str]:
    """The options of a config group, from the files in ``conf/<group>/``."""
    return sorted(path.stem for path in (CONF / group).glob("*.yaml"))


# --- predictor specs -------------------------------------------------------------------------


@dataclass(frozen=True)
class PredictorSpec:
    """An option of ``conf/predictor/`` and overrides of its arguments (see the module doc)."""

    name: str
    params: tuple[tuple[str, str | None], ...] = ()

    @property
    def label(self) -> str:
        if not self.params:
            return self.name
        return f"{self.name}:{','.join(k if v is None else f'{k}={v}' for k, v in self.params)}"

    def overrides(self, group: str = "predictor") -> list[str]:
        """The Hydra overrides of this spec, e.g. ``predictor=elman predictor.hidden=24``."""
        out = [f"{group}={self.name}"]
        for key, value in self.params:
            sign, bare = (key[0], key[1:]) if key[0] in "+~" else ("", key)
            out.append(f"{sign}{group}.{bare}" + ("" if value is None else f"={value}"))
        return out


def split_top_level(text: str, separator: str = ",") -> list[str]:
    """``text`` split at ``separator`` outside brackets, braces, parentheses and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "[{(":
            depth += 1
        elif char in "]})":
            depth -= 1
        elif char == separator and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_spec(text: str, allowed: Sequence[str] | None = None) -> PredictorSpec:
    """``"elman:hidden=24,lr=0.05"`` → ``PredictorSpec("elman", (("hidden", "24"), ("lr", "0.05")))``."""
    allowed = options("predictor") if allowed is None else allowed
    name, _, rest = text.strip().partition(":")
    if name not in allowed:
        raise ConfigError(f"--predictors {text}", f"no such option {name!r}; allowed: {', '.join(allowed)}")
    params = []
    for item in split_top_level(rest) if rest.strip() else []:
        key, equals, value = item.strip().partition("=")
        key = key.strip()
        if not re.fullmatch(r"[+~]?[A-Za-z_][\w.]*", key) or (not equals and not key.startswith("~")):
            raise ConfigError(
                f"--predictors {text}", f"cannot parse {item!r}: expected KEY=VALUE (or +KEY=VALUE, ~KEY)"
            )
        params.append((key, value.strip() if equals else None))
    return PredictorSpec(name, tuple(params))


def folder_name(label: str) -> str:
    """A predictor label as a folder name: characters other than ``A-Za-z0-9._=-`` become ``_``."""
    return re.sub(r"[^A-Za-z0-9._=-]", "_", label)


# --- formatting ------------------------------------------------------------------------------


def number(value: float, digits: int = 9) -> str:
    """A float for a CSV file: ``digits`` significant digits (9 round-trips float32), or ``nan``."""
    return "nan" if not np.isfinite(value) else f"{float(value):.{digits}g}"


def with_ci(mean: float, ci: float, decimals: int = 4) -> str:
    """``"0.0123 ± 0.0045"``; without the ``±`` when the CI is undefined (one seed)."""
    if not np.isfinite(ci):
        return f"{mean:.{decimals}f}"
    return f"{mean:.{decimals}f} ± {ci:.{decimals}f}"


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured markdown table (``|`` in cells escaped)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(cell).replace("|", "\\|") for cell in row) + " |")
    return "\n".join(lines) + "\n"


# --- run folders -----------------------------------------------------------------------------


def run_folders(paths: Iterable[Path], require_trajectory: bool = True) -> list[Path]:
    """The run folders in ``paths``: each path is a run folder, a ``trajectory.npz``, or a folder
    searched recursively for run folders (holding ``.hydra/config.yaml``, and ``trajectory.npz``
    when ``require_trajectory``). In the order given, each folder's finds sorted by path."""
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_file() and path.suffix == ".npz":
            found.append(path.parent)
        elif (path / ".hydra" / "config.yaml").is_file() or (path / "trajectory.npz").is_file():
            found.append(path)
        elif path.is_dir():
            if require_trajectory:
                hits = [p.parent for p in path.rglob("trajectory.npz")]
            else:
                hits = [p.parent.parent for p in path.rglob("config.yaml") if p.parent.name == ".hydra"]
            found.extend(sorted(hits, key=lambda p: p.as_posix()))
        else:
            raise ConfigError(str(path), "no such run folder or trajectory.npz")
    unique = list(dict.fromkeys(found))
    if not unique:
        raise ConfigError(", ".join(map(str, paths)), "no run folder (with trajectory.npz) found")
    return unique


# --- reading and grouping run folders ----------------------------------------------------------

DEFAULT_EXPERIMENT = "default"  # a run of the root config alone, no preset
IGNORED = {"agents", "seed", "device", "threads", "name"}  # do not change what a run computes


@dataclass
class RunInfo:
    """What a run folder says about itself."""

    folder: Path
    experiment: str
    predictor: str
    setting: str  # the overrides that are neither predictor, experiment nor seeds
    cfg: DictConfig
    trajectory: dict[str, np.ndarray] | None = None
    metrics: dict | None = None


def describe(overrides: list[str] | None, cfg: DictConfig) -> tuple[str, str, str]:
    """``(experiment, predictor label, other overrides)`` of a run, from its overrides and config."""
    experiment: str | None = None
    name: str | None = None
    params: list[tuple[str, str | None]] = []
    rest: list[str] = []
    own: dict[str, list] = defaultdict(lambda: [None, []])  # device -> [name, params]
    for line in overrides or []:
        sign = line[0] if line[:1] in ("+", "~") else ""
        key, equals, text = line[len(sign) :].partition("=")
        value = text if equals else None
        if key == "experiment":
            experiment = value
        elif key == "predictor":
            name = value
        elif key.startswith("predictor."):
            params.append((sign + key.removeprefix("predictor."), value))
        elif key.startswith("predictor@predictors."):
            own[key.removeprefix("predictor@predictors.")][0] = value
        elif key.startswith("predictors."):
            device, _, argument = key.removeprefix("predictors.").partition(".")
            own[device][1].append((sign + argument, value))
        elif key in IGNORED or key == "steps" or key.startswith(("log.", "hydra")):
            continue
        else:
            rest.append(line)
    if experiment is None:
        known = overrides is None and cfg.get("name") in options("experiment")
        experiment = cfg.get("name") if known else DEFAULT_EXPERIMENT
    label = PredictorSpec(name or _option_of(cfg.predictor, params), tuple(params)).label
    for device in DEVICES:
        if device in own:
            device_name = own[device][0] or _option_of(cfg.predictors[device], own[device][1])
            label += f" [{device}: {PredictorSpec(device_name, tuple(own[device][1])).label}]"
    return experiment, label, " ".join(rest)


def _option_of(node: DictConfig, params: list) -> str:
    """The option of conf/predictor/ that, with ``params``, composes to ``node`` (else the first
    with the same ``_target_``, else the target's class name)."""
    return _option_of_yaml(OmegaConf.to_yaml(node), tuple(params))


@functools.cache
def _option_of_yaml(text: str, params: tuple) -> str:
    node = OmegaConf.create(text)
    assert isinstance(node, DictConfig)
    wanted, same_target = OmegaConf.to_container(node), []
    for option in options("predictor"):
        try:
            composed = compose_config(PredictorSpec(option, tuple(params)).overrides()).predictor
        except ConfigError:
            continue
        if OmegaConf.to_container(composed) == wanted:
            return option
        if composed.get("_target_") == node.get("_target_"):
            same_target.append(option)
    return same_target[0] if same_target else str(node.get("_target_", "unknown")).rsplit(".", 1)[-1]


def read_run(folder: Path) -> RunInfo:
    """A run folder's description; its trajectory and metrics when complete (:func:`load_run`)."""
    overrides_file = folder / ".hydra" / "overrides.yaml"
    overrides = list(OmegaConf.load(overrides_file)) if overrides_file.is_file() else None
    if (folder / "trajectory.npz").is_file() and (folder / "metrics.json").is_file():
        run = load_run(folder)
        if run.metrics.get("status", "complete") == "complete":  # failed or interrupted: incomplete
            return RunInfo(folder, *describe(overrides, run.cfg), run.cfg, run.trajectory, run.metrics)
    cfg = OmegaConf.load(folder / ".hydra" / "config.yaml")
    assert isinstance(cfg, DictConfig)
    return RunInfo(folder, *describe(overrides, cfg), cfg)


@dataclass
class Group:
    """The runs of one experiment, predictor, setting and length: their agents are its seeds."""

    experiment: str
    predictor: str
    setting: str
    steps: int
    seeds: list[int] = field(default_factory=list)
    arrays: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    agent_steps: int = 0
    wall_s: float = 0.0

    def add(self, run: RunInfo) -> None:
        assert run.trajectory is not None and run.metrics is not None
        agents = run.trajectory["h_pan"].shape[0]
        keep = []
        for i in range(agents):
            seed = int(run.cfg.seed) + i
            if seed in self.seeds:
                print(f"warning: {run.folder}: seed {seed} met twice; counted once", file=sys.stderr)
            else:
                self.seeds.append(seed)
                keep.append(i)
        for key in (*MOTIVATION, *(f"error_{d}" for d in DEVICES)):
            self.arrays[key].append(run.trajectory[key][keep])
        self.agent_steps += run.metrics["agents"] * run.metrics["steps"]
        self.wall_s += run.metrics["wall_s"]

    def array(self, key: str) -> np.ndarray:
        return np.concatenate(self.arrays[key])  # (seeds, steps)


def group_runs(runs: list[RunInfo]) -> list[Group]:
    groups: dict[tuple, Group] = {}
    for run in runs:
        if run.trajectory is None:
            continue
        steps = run.trajectory["h_pan"].shape[1]
        key = (run.experiment, run.predictor, run.setting, steps)
        groups.setdefault(key, Group(*key)).add(run)
    return [groups[key] for key in sorted(groups)]


def statistics(group: Group) -> dict:
    """Final error and AUC per device, final motivation values: mean and CI over seeds."""
    tail = tail_rows(group.steps)
    out: dict = {"devices": {}, "motivation": {}, "seeds": len(group.seeds)}
    for device in DEVICES:
        errors = group.array(f"error_{device}")
        out["devices"][device] = {
            "final": mean_ci(errors[:, -tail:].mean(1)),
            "auc": mean_ci(area(errors[:, 1:])),
        }
    for key in MOTIVATION:
        out["motivation"][key] = mean_ci(group.array(key)[:, -tail:].mean(1))
    out["agent_steps_per_s"] = group.agent_steps / group.wall_s if group.wall_s > 0 else float("nan")
    return out
