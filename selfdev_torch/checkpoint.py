"""Checkpoints: everything a run's next step depends on, written atomically into its folder.

A checkpoint holds the ``state_dict()`` of every stateful part (each predictor's weights,
optimizer state, prototype memory and truncated-BPTT history, the motivation windows, the
environment with its random streams), the loop's own tensors (the recurrent states, the last
perception and motivation), the actuation stream's position and the recorder's position. Each
part saves itself, so a buffer added to a part only needs to be in its ``state_dict``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from selfdev_torch.outputs import write_atomic

FILE = "checkpoint.pt"


def save(folder: Path, state: dict[str, Any]) -> None:
    """Writes ``state`` to ``folder/checkpoint.pt``: temp file, fsync, rename.

    The previous checkpoint stays in place until the new one is complete, so a crash while
    writing leaves the previous one.
    """
    write_atomic(Path(folder) / FILE, lambda f: torch.save(state, f))


def load(folder: Path, device: torch.device) -> dict[str, Any]:
    """The checkpoint of ``folder``, its tensors on ``device`` (tensors and plain values only)."""
    return torch.load(Path(folder) / FILE, map_location=device, weights_only=True)


def exists(folder: Path) -> bool:
    return (Path(folder) / FILE).is_file()


def steps_done(folder: Path) -> int:
    """The steps the checkpoint of ``folder`` holds, read without loading its tensors."""
    return int(
        torch.load(Path(folder) / FILE, map_location="cpu", weights_only=True, mmap=True)["steps_done"]
    )
