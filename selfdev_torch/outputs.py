"""Run outputs (docs/architecture.md, "Outputs"): the recorder behind trajectory.npz, metrics.json and tb/."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from selfdev_torch.types import MOTIVATION, TRAJECTORY_KEYS, NonFiniteError, Tensor

# TensorBoard tag of each recorded array (means over agents; step = time step)
TB_TAGS = {
    "P": "motivation/P",
    "F": "motivation/F",
    "sigma_idpan": "motivation/sigma_idpan",
    "sigma_idtilt": "motivation/sigma_idtilt",
    "sigma_hpan": "motivation/sigma_hpan",
    "sigma_htilt": "motivation/sigma_htilt",
    "reward": "reward/total",
    "h_pan": "head/pan",
    "h_tilt": "head/tilt",
    "light_pan": "light/pan",
    "light_tilt": "light/tilt",
    "error_m": "error/m",
    "error_s": "error/s",
    "error_motiv": "error/motiv",
    "m_dpan": "command/m_dpan",
    "m_dtilt": "command/m_dtilt",
    "i_dpan": "perception/i_dpan",
    "i_dtilt": "perception/i_dtilt",
}

# what a non-finite value in each array means, for the error message
_SOURCE = {
    "error_m": "the error of predictor Πm",
    "error_s": "the error of predictor Πs",
    "error_motiv": "the error of predictor Πmotiv",
    "reward": "the reward anticipated through the predictors",
}


class Recorder:
    """Collects one row per step on the run's device and flushes every ``flush_every`` steps.

    A flush checks the rows for NaN/inf (raising :class:`NonFiniteError` naming the step, the
    agent and the variable), copies them into the ``(A, steps)`` arrays of the trajectory and
    writes the agent means to TensorBoard. Holding rows on the device avoids a host sync per
    step on a GPU.
    """

    def __init__(
        self,
        agents: int,
        steps: int,
        device: torch.device,
        flush_every: int,
        writer=None,
        keys: Sequence[str] = TRAJECTORY_KEYS,
    ):
        self.steps, self.flush_every, self.writer, self.keys = steps, flush_every, writer, tuple(keys)
        self.arrays = np.zeros((len(self.keys), agents, steps), dtype=np.float32)
        self._buffer = torch.zeros(flush_every, len(self.keys), agents, device=device)
        self._start = 0  # first step held in the buffer
        self._held = 0

    def record(self, row: dict[str, Tensor]) -> None:
        """One step's values, each ``(A,)``, keyed as ``keys`` (others are ignored)."""
        self._buffer[self._held] = torch.stack([row[k] for k in self.keys])
        self._held += 1
        if self._held == self.flush_every:
            self.flush()

    def flush(self) -> None:
        if self._held == 0:
            return
        rows = self._buffer[: self._held].float().cpu().numpy()  # (n, K, A)
        _check_finite(rows, self._start, self.keys)
        end = self._start + self._held
        self.arrays[:, :, self._start : end] = rows.transpose(1, 2, 0)
        if self.writer is not None:
            means = rows.mean(-1)  # (n, K)
            for i, key in enumerate(self.keys):
                tag = TB_TAGS.get(key, key.replace("_", "/", 1))  # disagreement_s -> disagreement/s
                for j in range(self._held):
                    self.writer.add_scalar(tag, means[j, i], self._start + j)
        self._start, self._held = end, 0

    def trajectory(self) -> dict[str, np.ndarray]:
        return {key: self.arrays[i] for i, key in enumerate(self.keys)}


def _check_finite(rows: np.ndarray, start: int, keys: Sequence[str]) -> None:
    bad = np.argwhere(~np.isfinite(rows))
    if len(bad) == 0:
        return
    step, key, agent = bad[0]
    name = keys[key]
    source = _SOURCE.get(name, "a motivational variable" if name in MOTIVATION else "the environment")
    raise NonFiniteError(
        f"non-finite value ({rows[step, key, agent]}) in {name} ({source}) "
        f"at step {start + step}, agent {agent}"
    )


def summarise(trajectory: dict[str, np.ndarray]) -> dict[str, float]:
    """Each array's mean over the last 10% of steps (at least one) and all agents."""
    steps = next(iter(trajectory.values())).shape[1]
    tail = max(1, steps // 10)
    return {key: float(value[:, -tail:].mean()) for key, value in trajectory.items()}


def write_atomic(path: Path, write) -> None:
    """Calls ``write(file)`` on a temporary file beside ``path``, then renames it to ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_trajectory(path: Path, trajectory: dict[str, np.ndarray]) -> None:
    write_atomic(path, lambda f: np.savez(f, **trajectory))  # type: ignore[arg-type]


def save_json(path: Path, data: dict[str, Any]) -> None:
    write_atomic(path, lambda f: f.write((json.dumps(data, indent=2) + "\n").encode()))
