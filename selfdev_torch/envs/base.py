"""The environment contract (docs/architecture.md, "Parts and contracts")."""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import Tensor


class Environment(ABC):
    """A batch of ``A`` independent environments, one per agent.

    A subclass declares

    - ``sensory_ranges (4, 2)``: ``[min, max]`` of ``i_dpan, i_dtilt, h_pan, h_tilt``; the agent
      normalises ``S`` by them and motivations are computed on the normalised values;
    - ``motor_ranges (2, 2)``: ``[min, max]`` of ``m_dpan, m_dtilt``, used to normalise ``M`` and
      to generate candidate commands;

    and implements ``reset``, ``step``, ``state_dict`` and ``load_state_dict``. Positions and
    commands are in the environment's own units (degrees here).
    """

    sensory_ranges: Tensor  # (4, 2)
    motor_ranges: Tensor  # (2, 2)
    pan_limits: tuple[float, float]
    tilt_limits: tuple[float, float]
    initial_head: tuple[float, float]
    light_period: int | None = None
    extra_truth: tuple[str, ...] = ()  # ground truth beyond the light's position, in step's dict

    def truth(self) -> dict[str, Tensor]:
        """The ground truth now, ``{key: (A,)}``, as ``step`` reports it."""
        light = self.light()
        return {"light_pan": light[:, 0], "light_tilt": light[:, 1]}

    def maxima(self) -> Tensor | None:
        """The true local light maxima ``(K, 2)`` (world pan, tilt) of a scene, for fig 13; ``None``
        for an environment without fixed maxima (a moving light)."""
        return None

    @abstractmethod
    def reset(self, agents: int, rng: AgentRNG, device: torch.device) -> Tensor:
        """Start ``agents`` environments; returns ``S(0)`` of shape ``(A, 4)``."""

    @abstractmethod
    def step(self, command: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Apply ``M(t) (A, 2)``; returns ``S(t+1) (A, 4)`` and ground truth for logging.

        The ground truth holds at least ``light_pan`` and ``light_tilt`` ``(A,)``: the true light
        position (or, in a scene, the world position of the brightest point perceived).
        """

    @abstractmethod
    def light(self) -> Tensor:
        """The ground truth ``(light_pan, light_tilt)`` now, ``(A, 2)``, as ``step`` reports it."""

    @abstractmethod
    def state_dict(self) -> dict[str, Tensor]: ...

    @abstractmethod
    def load_state_dict(self, state: dict[str, Tensor]) -> None: ...
