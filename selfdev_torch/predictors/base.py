"""The predictor contract (DESIGN.md §4) and the trivial last-value baseline."""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor


def mean_abs_error(prediction: Tensor, target: Tensor) -> Tensor:
    """The error every predictor reports: mean absolute error over features; ``(A, D)`` → ``(A,)``.

    Inputs and targets are normalised to ``[0, 1]``, so the error lies in ``[0, 1]`` as long as
    the prediction does; it is the ε of eq 4 for Πs.
    """
    return (prediction - target).abs().mean(-1)


class Predictor(ABC):
    """One prediction device (Πm, Πs or Πmotiv) for all ``A`` agents.

    A predictor is built by ``cls(agents, in_dim, out_dim, rng, device, **hyperparameters)``
    (the agent fills the first five; the config gives the rest). Every parameter and buffer has
    a leading agent dimension and no agent's numbers depend on another's (DESIGN.md §3).
    Inputs are ``SM`` normalised to ``[0, 1]``; targets are normalised too.

    A subclass implements:

    - ``initial_state(A)``: the recurrent state before any input (``None`` if stateless);
    - ``predict(x (A, N, D_in), state) -> (y (A, N, D_out), state)`` without learning, where
      ``state`` is the state of each agent ``(A, ...)`` or of each candidate ``(A, N, ...)``
      and the returned state is per candidate;
    - ``learn(x (A, D_in), target (A, D_out), state) -> (error (A,), state)``: one online
      update on the pair just seen; ``error`` is the prediction error *before* the update
      (:func:`mean_abs_error`) and the returned state is the state after ``x``;
    - ``state_dict()`` / ``load_state_dict()``.
    """

    def __init__(self, agents: int, in_dim: int, out_dim: int, rng: AgentRNG, device: torch.device):
        self.agents, self.in_dim, self.out_dim = agents, in_dim, out_dim
        self.device = torch.device(device)

    def initial_state(self, agents: int) -> State:
        return None

    @abstractmethod
    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]: ...

    @abstractmethod
    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]: ...

    @abstractmethod
    def state_dict(self) -> dict: ...

    @abstractmethod
    def load_state_dict(self, state: dict) -> None: ...


class LastValue(Predictor):
    """Baseline: predicts, for any input, the last target it was shown (0.5 before any)."""

    def __init__(self, agents: int, in_dim: int, out_dim: int, rng: AgentRNG, device: torch.device):
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.last = torch.full((agents, out_dim), 0.5, device=self.device)

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        return self.last[:, None, :].expand(x.shape[0], x.shape[1], self.out_dim), state

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        error = mean_abs_error(self.last, target)
        self.last = target.detach().clone()
        return error, state

    def state_dict(self) -> dict:
        return {"last": self.last.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.last = state["last"].clone()
