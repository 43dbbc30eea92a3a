"""A claim of the paper tested on a run, the environment facts the claims need, and JSON numbers.

A claim function takes a trajectory (``dict`` of ``(A, steps)`` arrays, as ``trajectory.npz``
holds them) and a :class:`Scene`, and returns one :class:`Claim`: the numbers that test it, the
criterion in words, and its verdict for the population. :func:`per_agent` applies the same
function to each agent alone, for a verdict per agent.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Trajectory = dict[str, np.ndarray]


@dataclass
class Claim:
    """One claim of the paper tested on a run.

    ``key`` names it (``fig03_explores_around_zero``, the name of the function that measures it);
    ``figure`` and ``section`` place it; ``paper`` quotes or closely paraphrases it; ``criterion``
    states, in words, the test on ``numbers`` that decides ``holds``; ``note`` adds what the
    numbers show beyond the verdict.
    """

    key: str
    figure: str
    section: str
    paper: str
    criterion: str
    numbers: dict[str, Any]
    holds: bool
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "figure": self.figure,
            "section": self.section,
            "paper": self.paper,
            "criterion": self.criterion,
            "numbers": jsonable(self.numbers),
            "holds": bool(self.holds),
            "note": self.note,
        }


def jsonable(value: Any) -> Any:
    """JSON-friendly numbers: 4 significant decimals, numpy scalars and arrays as Python types."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        array = np.asarray(value)
        return [jsonable(v) for v in array] if array.ndim else jsonable(array.item())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return None if not np.isfinite(value) else float(f"{float(value):.4g}")
    return value


@dataclass
class Scene:
    """What the claims need to know of the environment: head limits, initial head, true maxima."""

    pan_limits: tuple[float, float] = (-90.0, 90.0)
    tilt_limits: tuple[float, float] = (-45.0, 45.0)
    initial_head: tuple[float, float] = (0.0, 0.0)
    maxima: np.ndarray | None = None  # (K, 2) true light maxima of a scene, world pan/tilt
    light_period: int = 126  # steps of one period of a moving light (2 pi / delta)

    @property
    def pan_range(self) -> float:
        return float(self.pan_limits[1] - self.pan_limits[0])

    @classmethod
    def of(cls, env: Any) -> Scene:
        """The facts an :class:`~selfdev_torch.envs.Environment` declares (``pan_limits``,
        ``tilt_limits``, ``initial_head``, ``light_period``, ``maxima()``)."""
        maxima = env.maxima()
        return cls(
            pan_limits=(float(env.pan_limits[0]), float(env.pan_limits[1])),
            tilt_limits=(float(env.tilt_limits[0]), float(env.tilt_limits[1])),
            initial_head=(float(env.initial_head[0]), float(env.initial_head[1])),
            maxima=None if maxima is None else np.asarray(maxima.cpu(), dtype=np.float64).reshape(-1, 2),
            light_period=env.light_period or cls.light_period,
        )


ClaimFunction = Callable[[Trajectory, Scene], Claim]


def per_agent(measure: ClaimFunction, t: Trajectory, scene: Scene) -> np.ndarray:
    """``(A,)`` booleans: the verdict of ``measure`` on each agent's rows alone (a population of one)."""
    agents = next(iter(t.values())).shape[0]
    return np.array([measure({k: v[a : a + 1] for k, v in t.items()}, scene).holds for a in range(agents)])


def halves(t: Trajectory) -> tuple[int, slice]:
    """The run's steps and the slice of its second half."""
    steps = t["P"].shape[-1]
    return steps, slice(steps // 2, None)
