"""The run folder, read back: the public way to load a run, ``selfdev_torch.load_run(path)``.

A run folder (written by ``selfdev-run``, docs/architecture.md "Outputs") holds
``.hydra/config.yaml``, ``trajectory.npz`` (``(A, steps)`` arrays), ``metrics.json`` and ``tb/``.
Writing stays with :mod:`selfdev_torch.run` and :mod:`selfdev_torch.outputs`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.analysis import Scene


class NotARunError(FileNotFoundError):
    """A folder that lacks a file every run folder has."""


@dataclass
class Run:
    """One run folder: its config, trajectory and metrics; :attr:`scene` builds its environment once."""

    folder: Path
    cfg: DictConfig
    trajectory: dict[str, np.ndarray]
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The config's ``name`` (the experiment preset), else the folder's name."""
        return str(self.cfg.get("name", self.folder.name))

    @property
    def tensorboard(self) -> Path:
        """The TensorBoard log folder: ``tensorboard --logdir <this>``."""
        return self.folder / "tb"

    @property
    def agents(self) -> int:
        return int(self.trajectory["P"].shape[0])

    @property
    def steps(self) -> int:
        return int(self.trajectory["P"].shape[-1])

    @property
    def seed(self) -> int:
        return int(self.cfg.get("seed", 0))

    @cached_property
    def scene(self) -> Scene:
        """The facts of the run's environment (head limits, true maxima, ...), from its config."""
        return scene_of(self.cfg)


def scene_of(cfg: DictConfig) -> Scene:
    """The :class:`Scene` of a config's environment, by building it as the run did."""
    from selfdev_torch.run import instantiate

    return Scene.of(instantiate(cfg.env, "env"))


def load_run(path: str | Path) -> Run:
    """The run in folder ``path``; raises :class:`NotARunError` naming the missing file."""
    folder = Path(path)
    for needed in (".hydra/config.yaml", "trajectory.npz"):
        if not (folder / needed).is_file():
            raise NotARunError(f"{folder} has no {needed}: not a run folder")
    cfg = OmegaConf.load(folder / ".hydra" / "config.yaml")
    if not isinstance(cfg, DictConfig):
        raise NotARunError(f"{folder}/.hydra/config.yaml is not a mapping")
    with np.load(folder / "trajectory.npz") as data:
        trajectory = {key: data[key] for key in data.files}
    metrics_path = folder / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    return Run(folder, cfg, trajectory, metrics)
