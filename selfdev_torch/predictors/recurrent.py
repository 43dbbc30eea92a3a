"""Recurrent predictors: the paper's Elman network, and GRU and LSTM (section 2.4).

Each one's recurrent part equals the corresponding ``torch.nn`` module (``RNN`` with tanh,
``GRU``, ``LSTM``; one layer) given the same weights, laid out as torch lays them out
(``weight_ih`` ``(G·H, D_in)`` with torch's gate order); the readout is linear.
"""

from __future__ import annotations

import torch

from selfdev_torch.predictors.base import per_candidate
from selfdev_torch.predictors.neural import NeuralPredictor, linear
from selfdev_torch.types import State, Tensor


def sigmoid(x: Tensor) -> Tensor:
    """The logistic function as ``(1 + tanh(x / 2)) / 2``.

    ``torch.sigmoid``'s vectorised CPU kernel can round an element differently depending on
    where it sits in the tensor, which would make an agent's numbers depend on the population
    size; ``tanh`` is computed elementwise, so agents stay bit-for-bit independent.
    """
    return 0.5 + 0.5 * torch.tanh(0.5 * x)


class Recurrent(NeuralPredictor):
    """A one-layer recurrent network with ``gates`` blocks of ``hidden`` units and a readout."""

    gates = 1

    def shapes(self) -> dict[str, tuple[int, ...]]:
        size = self.gates * self.hidden
        return {
            "weight_ih": (size, self.in_dim),
            "weight_hh": (size, self.hidden),
            "bias_ih": (size,),
            "bias_hh": (size,),
            "weight_out": (self.out_dim, self.hidden),
            "bias_out": (self.out_dim,),
        }

    def initial_state(self, agents: int) -> State:
        return torch.zeros(agents, self.hidden, device=self.device)

    def cell(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        h = self.recur(x, state)
        out = h[0] if isinstance(h, tuple) else h  # an LSTM's (h, c): the output reads h
        assert isinstance(out, Tensor)
        return linear(out, self.params["weight_out"], self.params["bias_out"]), h

    def recur(self, x: Tensor, state: State) -> State:
        raise NotImplementedError

    def _gates(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        p = self.params
        return linear(x, p["weight_ih"], p["bias_ih"]), linear(h, p["weight_hh"], p["bias_hh"])


class Elman(Recurrent):
    """Elman network (Elman 1990): ``h' = tanh(W_ih x + b_ih + W_hh h + b_hh)``, ``y = W_out h' + b_out``.

    The paper's hidden/context layer has 12 units (the default). ``bptt = 1`` (default) is its
    online training: one update per step with the context copy treated as an input.
    """

    def recur(self, x: Tensor, state: State) -> State:
        gi, gh = self._gates(x, per_candidate(state, x.shape[1]))
        return torch.tanh(gi + gh)


class GRU(Recurrent):
    """Gated recurrent unit, as ``torch.nn.GRU`` (gates r, z, n)."""

    gates = 3

    def recur(self, x: Tensor, state: State) -> State:
        h = per_candidate(state, x.shape[1])
        gi, gh = self._gates(x, h)
        i_r, i_z, i_n = gi.chunk(3, -1)
        h_r, h_z, h_n = gh.chunk(3, -1)
        r = sigmoid(i_r + h_r)
        z = sigmoid(i_z + h_z)
        n = torch.tanh(i_n + r * h_n)
        return (1.0 - z) * n + z * h


class LSTM(Recurrent):
    """Long short-term memory, as ``torch.nn.LSTM`` (gates i, f, g, o); the state is ``(h, c)``."""

    gates = 4

    def initial_state(self, agents: int) -> State:
        zeros = torch.zeros(agents, self.hidden, device=self.device)
        return zeros, zeros.clone()

    def recur(self, x: Tensor, state: State) -> State:
        if not isinstance(state, tuple):
            raise TypeError(f"an LSTM state is (h, c), got {type(state).__name__}")
        h, c = (per_candidate(s, x.shape[1]) for s in state)
        gi, gh = self._gates(x, h)
        i, f, g, o = (gi + gh).chunk(4, -1)
        c = sigmoid(f) * c + sigmoid(i) * torch.tanh(g)
        return sigmoid(o) * torch.tanh(c), c
