"""The paper's sinusoidal light with a "noisy TV" beside it: an unlearnable distractor."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from selfdev_torch import checks
from selfdev_torch.envs.sinusoidal_light import SinusoidalLight
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import Tensor


class NoisyTV(SinusoidalLight):
    """:class:`SinusoidalLight` plus a brighter light drawn at a new random position every step.

    The distractor is drawn uniformly in the box ``distractor_pan × distractor_tilt`` (world
    degrees) from each agent's own stream (``distractor``, a child of the environment's), once at
    reset and once per step. The head perceives the brightest point in its view, as in the paper:
    the distractor when it lies within ``view`` (half-widths, degrees) of the head's direction,
    else the sinusoidal light. Where it is perceived nothing about the next ``S`` can be learned;
    elsewhere the world is the paper's. ``light_pan``, ``light_tilt`` stay the sinusoidal light's;
    ``on_distractor`` is 1.0 on the steps whose ``S`` is the distractor, else 0.0.

    Args:
        distractor_pan, distractor_tilt: ``[min, max]`` of the distractor's world position.
        view: ``[pan, tilt]`` half-widths of the head's view, degrees.
        other arguments: those of :class:`SinusoidalLight`.
    """

    extra_truth = ("on_distractor",)

    def __init__(
        self,
        *args,
        distractor_pan: Sequence[float] = (50.0, 90.0),
        distractor_tilt: Sequence[float] = (-20.0, 20.0),
        view: Sequence[float] = (20.0, 20.0),
        **kwargs,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.distractor_pan = checks.interval("distractor_pan", distractor_pan)
        self.distractor_tilt = checks.interval("distractor_tilt", distractor_tilt)
        self.view = tuple(checks.numbers("view", view, 2, low=0.0))
        self._distractor = torch.zeros(0, 2)
        self._seen = torch.zeros(0)

    def reset(self, agents: int, rng: AgentRNG, device: torch.device) -> Tensor:
        self._rng = rng.child("distractor")
        self._draw()  # before the light's reset, which perceives
        return super().reset(agents, rng, device)

    def _draw(self) -> None:
        """A new distractor position ``(A, 2)`` per agent."""
        unit = self._rng.uniform((2,))
        low = torch.tensor([self.distractor_pan[0], self.distractor_tilt[0]], device=unit.device)
        high = torch.tensor([self.distractor_pan[1], self.distractor_tilt[1]], device=unit.device)
        self._distractor = low + (high - low) * unit

    def perceive(self) -> Tensor:
        """``S``: the brightest point in view relative to the head (eqs 19–20), and the head."""
        view = torch.tensor(self.view, device=self._head.device)
        in_view = ((self._distractor - self._head).abs() <= view).all(-1)
        self._seen = in_view.to(self._head.dtype)
        target = torch.where(in_view[:, None], self._distractor, self.light())
        return torch.cat([target - self._head, self._head], dim=-1)

    def step(self, command: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Moves the head and the light (eqs 18, 21–23), draws a new distractor; returns ``S(t+1)``."""
        _, truth = super().step(command)  # the paper's world; its S is recomputed below
        self._draw()
        sensory = self.perceive()
        return sensory, {**truth, "on_distractor": self._seen}

    def truth(self) -> dict[str, Tensor]:
        return {**super().truth(), "on_distractor": self._seen}

    def state_dict(self) -> dict[str, Tensor]:
        state = super().state_dict()
        state.update(distractor=self._distractor.clone(), seen=self._seen.clone())
        return {**state, "distractor_draws": torch.tensor(self._rng.state_dict()["counter"])}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        super().load_state_dict(state)
        self._distractor, self._seen = state["distractor"].clone(), state["seen"].clone()
        self._rng.load_state_dict({"counter": int(state["distractor_draws"])})
