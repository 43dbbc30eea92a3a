"""Statistics of populations of agents: means with 95% intervals, shares with Wilson intervals,
running means and areas under error curves.

- **Means.** The 95% confidence interval of a mean over ``n`` seeds (agents) is
  ``mean ± t·sd/√n`` with ``t`` the 0.975 quantile of Student's t with ``n − 1`` degrees of
  freedom, computed exactly (:func:`t_quantile`); for ``n = 1`` it is undefined (NaN).
- **Shares.** The 95% interval of a share ``k / n`` (e.g. the agents for which a claim holds) is
  Wilson's score interval (:func:`wilson_interval`), which stays inside ``[0, 1]`` and is
  defined for ``k = 0`` and ``k = n``.
- **Running means** are :func:`selfdev_torch.analysis.running_mean` (the "average" curves).
"""

from __future__ import annotations

import math

import numpy as np

from selfdev_torch.analysis.series import running_mean

__all__ = ["area", "mean_ci", "running_mean", "t_quantile", "tail_rows", "wilson_interval"]

Z_95 = 1.959963984540054  # the 0.975 quantile of the standard normal


def _t_central(t: float, df: int) -> float:
    """``P(|T| < t)`` for Student's t with ``df`` degrees of freedom (Abramowitz & Stegun 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    sin, cos2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 0:  # sinθ · (1 + 1/2 cos²θ + 1·3/(2·4) cos⁴θ + ... up to cos^(df−2)θ)
        total = term = 1.0
        for k in range(2, df - 1, 2):
            term *= (k - 1) / k * cos2
            total += term
        return sin * total
    total = 0.0  # 2/π · (θ + sinθ · (cosθ + 2/3 cos³θ + ... up to cos^(df−2)θ))
    if df > 1:
        total = term = math.cos(theta)
        for k in range(3, df - 1, 2):
            term *= (k - 1) / k * cos2
            total += term
    return 2.0 / math.pi * (theta + sin * total)


def t_quantile(df: int, level: float = 0.975) -> float:
    """The ``level`` quantile of Student's t with ``df >= 1`` degrees of freedom (exact, by bisection)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    central = 2.0 * level - 1.0
    low, high = 0.0, 1.0
    while _t_central(high, df) < central:
        high *= 2.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        if _t_central(mid, df) < central:
            low = mid
        else:
            high = mid
        if high - low < 1e-12 * high:
            break
    return 0.5 * (low + high)


def mean_ci(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95% CI half-width ``t_{0.975, n−1} · sd / √n`` along ``axis`` (NaN for n = 1)."""
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[axis]
    mean = values.mean(axis)
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    return mean, t_quantile(n - 1) * values.std(axis, ddof=1) / math.sqrt(n)


def tail_rows(steps: int) -> int:
    """How many final rows the "final" scores average: the last 10%, at least one (as metrics.json)."""
    return max(1, steps // 10)


def area(errors: np.ndarray) -> np.ndarray:
    """Trapezoidal area under ``errors (..., n)`` along the last axis, step 1."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.shape[-1] < 2:
        return np.zeros(errors.shape[:-1])
    return errors.sum(-1) - 0.5 * (errors[..., 0] + errors[..., -1])


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson's score interval ``(low, high)`` of a binomial share ``successes / trials`` (95% by
    default): ``(p + z²/2n ± z √(p(1 − p)/n + z²/4n²)) / (1 + z²/n)``; ``(nan, nan)`` for n = 0."""
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return float("nan"), float("nan")
    n, p = trials, successes / trials
    centre = p + z * z / (2 * n)
    spread = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    low = 0.0 if successes == 0 else (centre - spread) / scale  # exact at the ends
    high = 1.0 if successes == trials else (centre + spread) / scale
    return low, high
