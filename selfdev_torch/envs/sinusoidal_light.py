"""The simulated light of the paper's section 3.1 (eqs 16–23)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from selfdev_torch import checks
from selfdev_torch.envs.base import Environment
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError, Tensor


class SinusoidalLight(Environment):
    """A light moving as ``(K sin p, L sin(p + β))``, ``p ← p + δ``, seen from a pan–tilt head.

    Args:
        K, L: pan and tilt amplitudes of the light (eqs 16–17), ``L < K`` in the paper.
        beta: phase of the tilt oscillation relative to the pan one (eq 17), radians.
        delta: phase increment per step (eq 18), radians.
        pan_limits, tilt_limits: ``[min, max]`` head positions (eq 23).
        motor_limits: ``[[min, max] pan, [min, max] tilt]`` of a relative command (eq 2).
        initial_head: ``[pan, tilt]`` head position at ``t = 0``.
        initial_phase: ``p(0)`` in radians.
        random_phase: draw ``p(0)`` uniformly in ``[0, 2π)`` per agent instead.
    """

    def __init__(
        self,
        K: float,
        L: float,
        beta: float,
        delta: float,
        pan_limits: Sequence[float],
        tilt_limits: Sequence[float],
        motor_limits: Sequence[Sequence[float]],
        initial_head: Sequence[float] = (0.0, 0.0),
        initial_phase: float = 0.0,
        random_phase: bool = False,
    ) -> None:
        self.K = checks.number("K", K, 0.0)
        self.L = checks.number("L", L, 0.0)
        self.beta = checks.number("beta", beta)
        self.delta = checks.number("delta", delta)
        # steps of one period of the light, for the analysis (fig 9's rolling correlation)
        self.light_period = max(2, round(2 * math.pi / abs(self.delta))) if self.delta else None
        self.pan_limits = checks.interval("pan_limits", pan_limits)
        self.tilt_limits = checks.interval("tilt_limits", tilt_limits)
        if not isinstance(motor_limits, Sequence) or len(motor_limits) != 2:
            raise ConfigError("motor_limits", f"must be [[min, max], [min, max]], got {motor_limits!r}")
        motor = [checks.interval(f"motor_limits[{i}]", r) for i, r in enumerate(motor_limits)]
        pan0, tilt0 = checks.numbers("initial_head", initial_head, 2)
        for key, value, (low, high) in (
            ("initial_head[0]", pan0, self.pan_limits),
            ("initial_head[1]", tilt0, self.tilt_limits),
        ):
            if not low <= value <= high:
                raise ConfigError(key, f"must lie within the head limits [{low}, {high}], got {value}")
        self.initial_head = (pan0, tilt0)
        self.initial_phase = checks.number("initial_phase", initial_phase)
        self.random_phase = bool(random_phase)
        (pmin, pmax), (tmin, tmax) = self.pan_limits, self.tilt_limits
        # i = light - h (eqs 19-20) spans [-amplitude - h_max, amplitude - h_min]
        self.sensory_ranges = torch.tensor(
            [
                [-self.K - pmax, self.K - pmin],
                [-self.L - tmax, self.L - tmin],
                [pmin, pmax],
                [tmin, tmax],
            ]
        )
        self.motor_ranges = torch.tensor(motor)
        self._phase = torch.zeros(0)
        self._head = torch.zeros(0, 2)
        self._limits_to(torch.device("cpu"))

    def light(self) -> Tensor:
        """``(light_pan, light_tilt)`` at the current phase, eqs 16–17; shape ``(A, 2)``."""
        pan = self.K * torch.sin(self._phase)
        tilt = self.L * torch.sin(self._phase + self.beta)
        return torch.stack([pan, tilt], dim=-1)

    def perceive(self) -> Tensor:
        """``S = (i_dpan, i_dtilt, h_pan, h_tilt)``: the light relative to the head, eqs 19–20."""
        return self._relative(self.light())

    def _relative(self, light: Tensor) -> Tensor:
        """``S`` of the light ``(A, 2)`` at the head's position (eqs 19–20)."""
        return torch.cat([light - self._head, self._head], dim=-1)

    def reset(self, agents: int, rng: AgentRNG, device: torch.device) -> Tensor:
        self.sensory_ranges = self.sensory_ranges.to(device)
        self.motor_ranges = self.motor_ranges.to(device)
        if self.random_phase:
            self._phase = rng.uniform((), 0.0, 2 * torch.pi).to(device)
        else:
            self._phase = torch.full((agents,), self.initial_phase, device=device)
        self._head = torch.tensor(self.initial_head, device=device).expand(agents, 2).clone()
        self._limits_to(device)
        return self.perceive()

    def _limits_to(self, device: torch.device) -> None:
        """The head and command limits as tensors on the run's device, made once rather than every step."""
        ranges = self.motor_ranges.to(device)
        self._command_low, self._command_high = ranges[:, 0], ranges[:, 1]
        self._head_low = torch.tensor([self.pan_limits[0], self.tilt_limits[0]], device=device)
        self._head_high = torch.tensor([self.pan_limits[1], self.tilt_limits[1]], device=device)

    def step(self, command: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Move the head (eqs 21–23) and the light (eq 18); returns ``S(t+1)``."""
        command = torch.clamp(command, self._command_low, self._command_high)  # max, then min: one op
        goal = self._head + command  # g(t+1), eqs 21-22
        self._head = torch.clamp(goal, self._head_low, self._head_high)  # eq 23
        self._phase = self._phase + self.delta  # eq 18
        light = self.light()  # once: S and the truth both read it
        return self._relative(light), {"light_pan": light[:, 0], "light_tilt": light[:, 1]}

    def state_dict(self) -> dict[str, Tensor]:
        return {"phase": self._phase.clone(), "head": self._head.clone()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self._phase = state["phase"].clone()
        self._head = state["head"].clone()
        self._limits_to(self._head.device)
