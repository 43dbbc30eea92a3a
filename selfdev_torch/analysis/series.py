"""Time series helpers on trajectory arrays: running means, correlations, first and sustained steps.

Pure numpy: every function takes ``(A, steps)`` arrays (one row per agent) or ``(steps,)`` arrays
of one agent, as ``trajectory.npz`` holds them (docs/architecture.md, "Outputs").
"""

from __future__ import annotations

import numpy as np

AVERAGE_WINDOW = 50  # steps of the running averages drawn as "average" curves (figs 2-11)


# ---------------------------------------------------------------------------------------------
# time series helpers


def running_mean(x: np.ndarray, window: int = AVERAGE_WINDOW) -> np.ndarray:
    """Trailing mean over the last ``window`` steps along the last axis, same shape as ``x``.

    Entry ``t`` is the mean of ``x[..., max(0, t - window + 1) : t + 1]``: the first
    ``window - 1`` entries average the steps available so far.
    """
    x = np.asarray(x, dtype=np.float64)
    steps = x.shape[-1]
    cumulative = np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(x, axis=-1)], axis=-1)
    t = np.arange(steps)
    low = np.maximum(t - window + 1, 0)
    return (cumulative[..., t + 1] - cumulative[..., low]) / (t - low + 1)


def correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation along the last axis (``(A, steps)`` → ``(A,)``); 0 where one is constant."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a - a.mean(-1, keepdims=True)
    b = b - b.mean(-1, keepdims=True)
    norm = np.sqrt((a * a).sum(-1) * (b * b).sum(-1))
    return np.divide((a * b).sum(-1), norm, out=np.zeros_like(norm), where=norm > 0)


def rolling_correlation(a: np.ndarray, b: np.ndarray, window: int) -> np.ndarray:
    """Correlation of ``a`` and ``b`` over the trailing ``window`` steps; NaN before ``window - 1``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.full(a.shape, np.nan)
    if a.shape[-1] < window:
        return out
    windows_a = np.lib.stride_tricks.sliding_window_view(a, window, axis=-1)
    windows_b = np.lib.stride_tricks.sliding_window_view(b, window, axis=-1)
    out[..., window - 1 :] = correlation(windows_a, windows_b)
    return out


def sustained_from(mask: np.ndarray) -> np.ndarray:
    """Per row, the first step from which ``mask`` holds up to the end; -1 if it fails at the last step.

    ``mask`` is ``(A, steps)`` (or ``(steps,)``) boolean; the result ``(A,)`` (or a scalar array).
    """
    mask = np.asarray(mask, dtype=bool)
    steps = mask.shape[-1]
    failing = ~mask
    last_fail = steps - 1 - np.argmax(failing[..., ::-1], axis=-1)
    first = np.where(failing.any(-1), last_fail + 1, 0)
    return np.where(first >= steps, -1, first)


def first_true(mask: np.ndarray) -> np.ndarray:
    """Per row, the first step where ``mask`` holds; -1 where it never does."""
    mask = np.asarray(mask, dtype=bool)
    return np.where(mask.any(-1), mask.argmax(-1), -1)


def bin_coverage(x: np.ndarray, low: float, high: float, width: float = 5.0) -> np.ndarray:
    """Fraction of the ``width``-wide bins of ``[low, high]`` that each row of ``x`` visits."""
    edges = np.linspace(low, high, round((high - low) / width) + 1)
    rows = np.atleast_2d(x)
    visited = [(np.histogram(np.clip(row, low, high), edges)[0] > 0).mean() for row in rows]
    return np.asarray(visited) if np.ndim(x) > 1 else np.asarray(visited[0])


def valid_median(values: np.ndarray) -> float:
    """Median of the valid (>= 0) entries of a per-agent step index; -1 if there is none."""
    values = np.asarray(values)
    valid = values[values >= 0]
    return float(np.median(valid)) if valid.size else -1.0
