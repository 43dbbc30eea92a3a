"""Run outputs (docs/architecture.md, "Outputs"): the recorder behind trajectory.npz, metrics.json and tb/.

A run streams its rows to disk as it goes (:class:`RowStore`), so an interruption, a failed
write or a NaN never loses the steps already done, and memory stays flat however long it runs.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.curiosity import EXTRA
from selfdev_torch.types import MOTIVATION, TRAJECTORY_KEYS, NonFiniteError, Tensor

# TensorBoard tag of each recorded array (means over agents; step = time step)
TB_TAGS = {
    "P": "motivation/P",
    "F": "motivation/F",
    "sigma_idpan": "motivation/sigma_idpan",
    "sigma_idtilt": "motivation/sigma_idtilt",
    "sigma_hpan": "motivation/sigma_hpan",
    "sigma_htilt": "motivation/sigma_htilt",
    "learning_progress": "motivation/learning_progress",  # beyond the paper (docs/curiosity.md)
    "novelty": "motivation/novelty",
    "disagreement": "motivation/disagreement",
    "on_distractor": "environment/on_distractor",  # env=noisy_tv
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


class RowStore:
    """The rows of a run on disk: ``rows/<first step>.npy``, one ``(K, A, n)`` chunk per flush.

    Why chunk files rather than one growing file or an array store: a chunk is written once
    (temp file, rename), so a crash or a full disk can never damage the chunks written
    before it, whereas an append can leave a file half-written; ``.npy`` is numpy's own format,
    so no dependency is added; and a resumed run drops the chunks after its checkpoint by
    deleting files. ``trajectory.npz`` is assembled from the chunks, one array at a time.
    """

    def __init__(self, folder: Path, keys: Sequence[str]) -> None:
        self.folder, self.keys = Path(folder) / "rows", tuple(keys)

    def chunks(self) -> list[tuple[int, Path]]:
        """``(first step, path)`` of every chunk, in order."""
        if not self.folder.is_dir():
            return []
        return sorted((int(p.stem), p) for p in self.folder.glob("*.npy"))

    def append(self, start: int, rows: np.ndarray) -> None:
        """Rows ``(n, K, A)`` of steps ``start, ..., start + n - 1``."""
        self.folder.mkdir(exist_ok=True)
        chunk = np.ascontiguousarray(rows.transpose(1, 2, 0))  # (K, A, n)
        # renamed into place whole, not fsynced: a crashed or killed process loses nothing,
        # and an fsync per flush would cost more than the steps between flushes on a fast
        # machine; after a system crash, covered() tells a resume what is missing
        write_atomic(self.folder / f"{start:012d}.npy", lambda f: np.save(f, chunk), durable=False)

    def covered(self) -> int:
        """The steps the chunks hold, from 0 on; a gap raises ``OSError``."""
        end = 0
        for start, path in self.chunks():
            if start != end:
                raise OSError(f"{self.folder} lacks the rows of steps {end} to {start - 1}")
            end += np.load(path, mmap_mode="r").shape[-1]
        return end

    def truncate(self, steps: int) -> None:
        """Deletes the chunks from step ``steps`` on (a resumed run computes them again)."""
        for start, path in self.chunks():
            if start >= steps:
                path.unlink()

    def array(self, key: str, steps: int, extra: np.ndarray | None = None) -> np.ndarray:
        """``(A, steps)`` of one key from the chunks (then the rows ``extra (n, K, A)``, if any)."""
        index = self.keys.index(key)
        parts = [np.load(path, mmap_mode="r")[index] for _, path in self.chunks()]
        if extra is not None and len(extra):
            parts.append(extra[:, index].T)
        return np.concatenate(parts, axis=1)[:, :steps] if parts else np.zeros((0, 0), np.float32)

    def write_trajectory(self, path: Path, steps: int, extra: np.ndarray | None = None) -> None:
        """``trajectory.npz`` of the first ``steps`` steps, as ``np.savez`` writes it, key by key."""

        def write(handle: Any) -> None:
            with zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
                for key in self.keys:
                    with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, self.array(key, steps, extra))

        write_atomic(path, write)

    def summary(self, steps: int, extra: np.ndarray | None = None) -> dict[str, float]:
        """:func:`summarise` of the first ``steps`` steps, read key by key."""
        return {key: _tail_mean(self.array(key, steps, extra)) for key in self.keys}


class Recorder:
    """Collects one row per step on the run's device and flushes every ``flush_every`` steps.

    A flush checks the rows for NaN/inf, hands the rows before the first bad one to the
    ``store`` (or to the in-memory ``(A, steps)`` arrays without one) and writes their agent
    means to TensorBoard, then raises :class:`NonFiniteError` naming the step, the agent and
    the variable. Holding rows on the device avoids a host sync per step on a GPU. ``done``
    counts the steps flushed, from ``start`` (a resumed run's first step).
    """

    def __init__(
        self,
        agents: int,
        steps: int,
        device: torch.device,
        flush_every: int,
        writer=None,
        keys: Sequence[str] = TRAJECTORY_KEYS,
        store: RowStore | None = None,
        start: int = 0,
    ):
        self.steps, self.writer, self.keys, self.store = steps, writer, tuple(keys), store
        self.flush_every = max(1, min(flush_every, steps - start))  # never a buffer beyond the run
        self.arrays = None if store else np.zeros((len(self.keys), agents, steps), dtype=np.float32)
        self._buffer = torch.zeros(self.flush_every, len(self.keys), agents, device=device)
        self.done = start  # steps flushed
        self._held = 0
        self.unsaved: np.ndarray | None = None  # rows whose write failed, for a rescue

    def record(self, row: dict[str, Tensor] | Tensor) -> None:
        """One step's values, each ``(A,)``, keyed as ``keys`` (others are ignored), or as one
        ``(A, K)`` tensor in ``keys``' order."""
        if isinstance(row, Tensor):
            self._buffer[self._held].copy_(row.T)
        else:
            torch.stack([row[k] for k in self.keys], out=self._buffer[self._held])  # no temporary
        self._held += 1
        if self._held == self.flush_every:
            self.flush()

    def flush(self) -> None:
        if self._held == 0:
            return
        rows = self._buffer[: self._held].float().cpu().numpy()  # (n, K, A)
        self._held = 0
        bad = _first_nonfinite(rows)
        if bad is None:
            self._save(rows)
            return
        step, key, agent = bad
        error = _nonfinite_error(rows[step, key, agent], self.done + step, self.keys[key], agent)
        if step:
            self._save(rows[:step])  # every agent's rows before the failing step
        raise error

    def _save(self, rows: np.ndarray) -> None:
        start, end = self.done, self.done + len(rows)
        if self.store is None:
            self.arrays[:, :, start:end] = rows.transpose(1, 2, 0)  # type: ignore[index]
        else:
            try:
                self.store.append(start, rows)
            except OSError:
                self.unsaved = rows
                raise
        self.done = end
        if self.writer is not None:
            write_means(self.writer, self.keys, rows.mean(-1), start)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The steps done, as ``{key: (A, done)}`` (read from the store, if any)."""
        if self.store is not None:
            return {key: self.store.array(key, self.done) for key in self.keys}
        return {key: self.arrays[i, :, : self.done] for i, key in enumerate(self.keys)}  # type: ignore[index]


def write_means(writer: Any, keys: Sequence[str], means: np.ndarray, start: int) -> None:
    """The agent means ``(n, K)`` of steps ``start, ...`` as TensorBoard scalars (TB_TAGS), one
    event per step holding every key: what ``add_scalar`` per key and step writes, read alike,
    at a sixth of its cost (it was a third of a one-agent run). One summary is filled anew for
    each step (the event copies it): the same bytes as a new one, at a third of the cost."""
    from tensorboard.compat.proto.summary_pb2 import Summary

    fast_checksums()
    tags = [TB_TAGS.get(key, key.replace("_", "/", 1)) for key in keys]  # disagreement_s -> disagreement/s
    summary = Summary(value=[Summary.Value(tag=tag) for tag in tags])
    events = writer._get_file_writer()
    for j, row in enumerate(means.tolist()):
        for value, number in zip(summary.value, row, strict=True):
            value.simple_value = number
        events.add_summary(summary, start + j)


def fast_checksums() -> None:
    """Puts :func:`masked_crc32c` in TensorBoard's record writer, in place of its own (the same
    checksums): without TensorFlow, TensorBoard computes each record's CRC-32C in a Python loop
    over its bytes, some 60 µs of each step of a one-agent run, a tenth of it."""
    from tensorboard.summary.writer import record_writer

    record_writer.masked_crc32c = masked_crc32c


def masked_crc32c(data: bytes) -> int:
    """TensorBoard's ``masked_crc32c`` (each event file record carries two), by google-crc32c's C code."""
    crc = google_crc32c.value(data)
    rotated = (crc >> 15 | crc << 17) & 0xFFFFFFFF  # the mask TensorFlow's records apply
    return (rotated + 0xA282EAD8) & 0xFFFFFFFF


def _first_nonfinite(rows: np.ndarray) -> tuple[int, int, int] | None:
    """``(step, key, agent)`` of the first non-finite value of ``rows (n, K, A)``, if any."""
    bad = np.argwhere(~np.isfinite(rows))
    return None if len(bad) == 0 else tuple(int(i) for i in bad[0])  # type: ignore[return-value]


def _nonfinite_error(value: float, step: int, name: str, agent: int) -> NonFiniteError:
    variables = MOTIVATION + EXTRA
    source = _SOURCE.get(name, "a motivational variable" if name in variables else "the environment")
    error = NonFiniteError(f"non-finite value ({value}) in {name} ({source}) at step {step}, agent {agent}")
    error.step = step  # type: ignore[attr-defined]
    return error


def _tail_mean(array: np.ndarray) -> float:
    tail = max(1, array.shape[1] // 10)
    return float(array[:, -tail:].mean()) if array.size else float("nan")


def summarise(trajectory: dict[str, np.ndarray]) -> dict[str, float]:
    """Each array's mean over the last 10% of steps (at least one) and all agents."""
    return {key: _tail_mean(value) for key, value in trajectory.items()}


def write_atomic(path: Path, write, durable: bool = True) -> None:
    """Calls ``write(file)`` on a temporary file beside ``path``, then renames it to ``path``.

    ``durable``: the file is fsynced before the rename and the folder after it, so even after
    a system crash ``path`` holds either its old content or the whole new one.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # e.g. a platform without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_trajectory(path: Path, trajectory: dict[str, np.ndarray]) -> None:
    write_atomic(path, lambda f: np.savez(f, **trajectory))  # type: ignore[arg-type]


def save_json(path: Path, data: dict[str, Any]) -> None:
    write_atomic(path, lambda f: f.write((json.dumps(data, indent=2) + "\n").encode()))


def log_hparams(writer: Any, cfg: DictConfig, metrics: dict[str, Any]) -> None:
    """The run's row in TensorBoard's HPARAMS tab, written into its own event folder.

    Hyperparameters: the resolved config, flattened (:func:`flat_config`). Metrics:
    ``final/<array>`` (metrics.json's ``final``) and ``agent_steps_per_s``, as scalars at step
    ``steps``. (``SummaryWriter.add_hparams`` would write them into a sub-folder, a second run.)
    """
    from torch.utils.tensorboard.summary import hparams

    values = {f"final/{key}": value for key, value in metrics["final"].items()}
    values["agent_steps_per_s"] = metrics["agent_steps_per_s"]
    events = writer._get_file_writer()
    for summary in hparams(flat_config(cfg), values):  # experiment, session start, session end
        events.add_summary(summary)
    for tag, value in values.items():
        writer.add_scalar(tag, value, metrics["steps"])


def flat_config(cfg: DictConfig) -> dict[str, bool | int | float | str]:
    """The resolved config as ``{"predictor.k": 3, ...}``; lists become strings, nulls are left out."""
    flat: dict[str, bool | int | float | str] = {}

    def visit(node: Any, key: str) -> None:
        if isinstance(node, dict):
            for name, value in node.items():
                visit(value, f"{key}.{name}" if key else str(name))
        elif isinstance(node, list):
            flat[key] = str(node)
        elif isinstance(node, bool | int | float | str):
            flat[key] = node

    visit(OmegaConf.to_container(cfg, resolve=True), "")
    return flat


def as_markdown(text: str) -> str:
    """YAML as a TensorBoard text block (Markdown: indented lines keep their layout)."""
    return "\n".join("    " + line for line in text.splitlines())


def png_bytes(fig: Any) -> bytes:
    """A matplotlib figure as PNG bytes, for :func:`write_bytes`."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def write_bytes(path: Path, data: bytes) -> None:
    """``data`` into ``path`` atomically, its folder made if needed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda f: f.write(data))


def machine() -> dict[str, str]:
    """The CPU model and torch version a report is computed on, for its ``meta``: the slow tests
    reproduce a report's counts exactly on the same CPU and torch, within a margin elsewhere
    (another CPU's vector kernels round near-ties apart)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpu": cpu, "torch": torch.__version__}


def same_machine(meta: dict[str, Any]) -> bool:
    """Whether ``meta`` (a report's) was written on this machine's CPU model and torch version."""
    return all(meta.get(key) == value for key, value in machine().items())
