"""Argument checks that raise :class:`ConfigError` naming the key and what is allowed.

Every pluggable class checks its own arguments with these, so a wrong value from the command
line ends with one line such as ``actuation.horizon: must be an integer >= 1, got 0``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from selfdev_torch.types import ConfigError


def integer(key: str, value: Any, minimum: int | None = None) -> int:
    """An ``int`` (not a bool, not a float) of at least ``minimum``."""
    bound = f" >= {minimum}" if minimum is not None else ""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(key, f"must be an integer{bound}, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(key, f"must be an integer{bound}, got {value!r}")
    return value


def number(
    key: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
) -> float:
    """A finite real number in ``[low, high]`` (``(low, high]`` with ``open_low``)."""
    allowed = _range(low, high, open_low)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(key, f"must be {allowed}, got {value!r}")
    too_low = low is not None and (value <= low if open_low else value < low)
    if too_low or (high is not None and value > high):
        raise ConfigError(key, f"must be {allowed}, got {value!r}")
    return float(value)


def _range(low: float | None, high: float | None, open_low: bool) -> str:
    """What :func:`number` allows, in words; never an "inf" bound, which is not allowed itself."""
    if low is not None and high is not None:
        return f"a number in {'(' if open_low else '['}{low}, {high}]"
    if low is not None:
        return f"a finite number {'>' if open_low else '>='} {low}"
    return "a finite number" if high is None else f"a finite number <= {high}"


def interval(key: str, value: Any) -> tuple[float, float]:
    """A pair ``[min, max]`` of finite numbers with ``min < max``."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ConfigError(key, f"must be a pair [min, max], got {value!r}")
    low, high = (number(f"{key}[{i}]", v) for i, v in enumerate(value))
    if not low < high:
        raise ConfigError(key, f"must be a pair [min, max] with min < max, got {list(value)!r}")
    return low, high


def numbers(key: str, value: Any, length: int, low: float | None = None) -> list[float]:
    """A list of exactly ``length`` finite numbers, each at least ``low``."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != length:
        raise ConfigError(key, f"must be a list of {length} numbers, got {value!r}")
    return [number(f"{key}[{i}]", v, low) for i, v in enumerate(value)]


def choice(key: str, value: Any, allowed: Sequence[str]) -> str:
    """One of ``allowed``."""
    if value not in allowed:
        raise ConfigError(key, f"must be one of {', '.join(allowed)}; got {value!r}")
    return str(value)


def boolean(key: str, value: Any) -> bool:
    """``true`` or ``false`` (not 0/1, not a string)."""
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {value!r}")
    return value
