"""The predictor contract (docs/architecture.md, "Parts and contracts"), the three devices, the
helpers on recurrent states, and the trivial last-value baseline."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import torch

from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor


class Devices(NamedTuple):
    """The three prediction devices of section 2.4, or one item for each (e.g. their states)."""

    m: Any
    s: Any
    motiv: Any


DEVICES = Devices._fields  # ("m", "s", "motiv"): the names of Πm, Πs, Πmotiv


def per_candidate(state: State, candidates: int) -> Tensor:
    """A per-agent state tensor ``(A, H)`` broadcast to ``(A, N, H)``; a per-candidate one as it is."""
    if not isinstance(state, Tensor):
        raise TypeError(f"per_candidate takes a state tensor, got {type(state).__name__}")
    return state[:, None].expand(-1, candidates, -1) if state.dim() == 2 else state


def detach_state(state: State) -> State:
    """The state cut from the autograd graph (each tensor of a tuple state too)."""
    if state is None:
        return None
    if isinstance(state, tuple):
        return tuple(detach_state(s) for s in state)
    return state.detach()


def squeeze_state(state: State) -> State:
    """The state of a single candidate ``(A, 1, ...)`` as a per-agent state ``(A, ...)``."""
    if state is None:
        return None
    if isinstance(state, tuple):
        return tuple(squeeze_state(s) for s in state)
    return state[:, 0]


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
    a leading agent dimension and no agent's numbers depend on another's (docs/architecture.md,
    "The population rule").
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

    def warmup_step(self) -> int | None:
        """While the device's predictions are tied (a neural device's warm-up), the number of
        pairs it has learned; ``None`` once they are used (at once for the other devices)."""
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
