"""The size preflight: the memory a run will need, estimated from its config before anything
is allocated, against the memory available (a run that does not fit is refused in one line).

The estimate counts the large tensors only, per agent: each predictor's weights (with their
gradients and optimizer state) or prototype memory, the candidate rollouts of one step of
actuation (every candidate carries its input, its predictions and, through each predictor,
its hidden units or its distances to every prototype), the motivation windows, the camera
image of ``light_scene`` and the recorder's buffer of ``log.flush_every`` rows. It is meant to
be right within a factor of about two, which is enough to refuse a run that cannot fit.
"""

from __future__ import annotations

import os
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.types import DIM_M, DIM_MOTIV, DIM_S, DIM_SM, TRAJECTORY_KEYS, ConfigError

FLOAT = 4  # bytes
GIB = 2**30
OUT_DIMS = {"m": DIM_M, "s": DIM_S, "motiv": DIM_MOTIV}


def _get(node: Any, key: str, default: Any) -> Any:
    value = node.get(key, default) if isinstance(node, DictConfig) else default
    return value if isinstance(value, int | float) and not isinstance(value, bool) else default


def _kind(node: Any) -> str:
    return str(node.get("_target_", "")).rsplit(".", 1)[-1] if isinstance(node, DictConfig) else ""


def predictor_floats(node: Any, out_dim: int, steps: int) -> tuple[int, int]:
    """``(state, per candidate)``: floats per agent of a predictor, and those its prediction
    for one candidate holds at once (a prototype's distances to the prototypes stored by the
    end of ``steps`` steps, a network's gates)."""
    kind, d = _kind(node), DIM_SM
    if kind == "Prototype":
        capacity, k, every = _get(node, "capacity", 500), _get(node, "k", 3), _get(node, "every", 1)
        stored = min(capacity, -(-steps // max(1, every)))
        return capacity * (d + out_dim), 2 * stored + 4 * k * (d + out_dim + 2)
    if kind in ("Elman", "GRU", "LSTM", "MLP"):
        hidden, bptt = _get(node, "hidden", 12), _get(node, "bptt", 1)
        if kind == "MLP":
            layers = _get(node, "layers", 1)
            weights = hidden * (d + 1) + (layers - 1) * hidden * (hidden + 1) + out_dim * (hidden + 1)
            per_candidate = 2 * layers * hidden + out_dim
        else:
            gates = {"Elman": 1, "GRU": 3, "LSTM": 4}[kind]
            weights = gates * hidden * (d + hidden + 2) + out_dim * (hidden + 1)
            per_candidate = 3 * gates * hidden + 2 * hidden + out_dim
        slots = 2 if node.get("optimizer") is None else 4  # weights, grads (+ e.g. Adam's two)
        return slots * weights + bptt * (d + 2 * hidden), per_candidate
    if kind == "RLS":
        return (d + 1) * (d + 1 + out_dim), 2 * (d + 1) + out_dim
    if kind == "Ensemble":
        members = _get(node, "members", 5)
        state, per_candidate = predictor_floats(node.get("member"), out_dim, steps)
        return members * state, members * (per_candidate + out_dim)
    return out_dim, out_dim  # LastValue, or a predictor this estimate does not know


def _hidden(cfg: DictConfig) -> int:
    node = cfg.predictor
    return _get(node, "hidden", 0) * (_get(node, "members", 1) if _kind(node) == "Ensemble" else 1)


def _pixels(resolution: Any) -> int:
    """``width * height`` of a camera; 0 for a value the environment will refuse itself."""
    values = list(resolution) if isinstance(resolution, list | tuple) or OmegaConf.is_list(resolution) else []
    if len(values) != 2 or not all(isinstance(v, int) and v > 0 for v in values):
        return 0
    return values[0] * values[1]


def estimate(cfg: DictConfig) -> dict[str, int]:
    """Bytes of each part: ``predictors``, ``candidate rollouts``, ``recorder``, ``windows``, ``camera``."""
    agents, steps = int(cfg.agents), int(cfg.steps)
    candidates = _get(cfg.actuation, "candidates", 1)
    state = largest = 0
    for device, out_dim in OUT_DIMS.items():
        node = OmegaConf.select(cfg, f"predictors.{device}") or cfg.predictor
        own, per_candidate = predictor_floats(node, out_dim, steps)
        state, largest = state + own, max(largest, per_candidate)
    # the devices predict one after another: the largest one's temporaries, plus what the
    # rollout carries (inputs, predictions, rewards, recurrent states)
    rollout = largest + 4 * (DIM_SM + DIM_S + DIM_M + 2 * DIM_MOTIV) + 3 * 4 * _hidden(cfg)
    keys = len(TRAJECTORY_KEYS) + 3
    flush = min(_get(cfg.log, "flush_every", 100), steps)
    motivation = cfg.motivation
    windows = 2 * _get(motivation, "familiarity_window", 100) + DIM_S * _get(
        motivation, "stability_window", 10
    )
    extra = OmegaConf.select(cfg, "motivation.extra", default=None) or []
    if "learning_progress" in list(extra):  # IAC's exemplars per region
        iac = motivation.get("learning_progress") or {}
        exemplars = _get(iac, "regions", 16) * _get(iac, "split_threshold", 100)
        windows += exemplars * (DIM_SM + DIM_S + 3)  # SM, S, error and an int64 stamp
    pixels = _pixels(OmegaConf.select(cfg, "env.resolution", default=None))
    return {
        "predictors": FLOAT * agents * state,
        "candidate rollouts": FLOAT * agents * candidates * rollout,
        "recorder": 2 * FLOAT * agents * keys * flush,  # the device buffer and its host copy
        "windows": FLOAT * agents * windows,
        "camera": 4 * FLOAT * agents * pixels,
    }


# the keys that set the size of each part, for the error message
KEYS = {
    "predictors": "agents, predictor",
    "candidate rollouts": "agents, actuation.candidates",
    "recorder": "agents, log.flush_every",
    "windows": "agents, motivation.familiarity_window",
    "camera": "agents, env.resolution",
}


def available(device: torch.device) -> int | None:
    """Bytes free now on ``device`` (host memory for the CPU), None where unknown."""
    if device.type == "cuda":
        return torch.cuda.mem_get_info(device)[0]
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check(cfg: DictConfig, device: torch.device) -> None:
    """Raises :class:`ConfigError` naming the keys if the run's estimate exceeds the memory free."""
    parts = estimate(cfg)
    need, free = sum(parts.values()), available(device)
    if free is None or need <= free:
        return
    largest = max(parts, key=parts.__getitem__)
    shares = ", ".join(f"{name} {size / GIB:.1f}" for name, size in parts.items() if size >= need / 100)
    raise ConfigError(
        KEYS[largest],
        f"the run needs about {need / GIB:.1f} GiB ({shares} GiB) but {free / GIB:.1f} GiB is free "
        f"on {device}; make them smaller",
    )


def disk_bytes(cfg: DictConfig) -> int:
    """Bytes a run writes: its rows twice (``rows/`` and ``trajectory.npz``) and a checkpoint."""
    rows = FLOAT * int(cfg.agents) * int(cfg.steps) * (len(TRAJECTORY_KEYS) + 3)
    return 2 * rows + estimate(cfg)["predictors"]
