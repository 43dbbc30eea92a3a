"""Neural predictors with per-agent batched weights, trained online (paper section 2.4).

Every weight is one tensor with a leading agent dimension, and each agent's loss only reaches
its own slice, so elementwise optimizers (SGD, Adam, RMSprop, ...) keep agents independent
(docs/architecture.md, "The population rule"); optimizers that couple parameters through a
global norm would not.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Callable
from functools import partial

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, detach_state, mean_abs_error, squeeze_state
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor

OptimizerFactory = Callable[..., torch.optim.Optimizer]


def linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Per-agent affine map: ``x (A, N, D_in)``, ``weight (A, D_out, D_in)``, ``bias (A, D_out)``."""
    return torch.baddbmm(bias[:, None], x, weight.transpose(1, 2))


class NeuralPredictor(Predictor):
    """Base of the neural predictors: batched weights, one online update per step.

    A subclass gives ``shapes()`` (name → per-agent shape of each weight), ``initial_state`` and
    ``cell(x (A, N, D_in), state) -> (y (A, N, D_out), state)``: one step of the network.

    Training: each ``learn`` makes one optimizer step on half the mean squared error of the
    current prediction. Recurrent networks backpropagate through the last ``bptt`` steps
    (truncated BPTT): the inputs and the states before them are kept, and the network is
    unrolled from the state ``bptt`` steps back. ``bptt = 1`` treats the previous state as an
    input, the classic online Elman training the paper uses.

    Args:
        hidden: hidden units.
        lr: learning rate of the default SGD optimizer.
        optimizer: a ``torch.optim`` class or partial (Hydra ``_partial_: true``) taking the
            parameter list; overrides ``lr``.
        bptt: truncation window k of backpropagation through time, in steps.
    """

    def __init__(
        self,
        agents: int,
        in_dim: int,
        out_dim: int,
        rng: AgentRNG,
        device: torch.device,
        hidden: int = 12,
        lr: float = 0.1,
        optimizer: OptimizerFactory | None = None,
        bptt: int = 1,
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.hidden = checks.integer("hidden", hidden, 1)
        self.lr = checks.number("lr", lr, 0.0, open_low=True)
        self.bptt = checks.integer("bptt", bptt, 1)
        bound = 1.0 / math.sqrt(self.hidden)  # torch's init for RNN, GRU and LSTM
        self.params = {
            name: rng.uniform(shape, -bound, bound).to(self.device).requires_grad_()
            for name, shape in self.shapes().items()
        }
        factory = optimizer if optimizer is not None else partial(torch.optim.SGD, lr=self.lr)
        self.optimizer = factory(list(self.params.values()))
        self._inputs: deque[Tensor] = deque(maxlen=self.bptt)
        self._states: deque[State] = deque(maxlen=self.bptt)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        raise NotImplementedError

    def cell(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        raise NotImplementedError

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        with torch.no_grad():
            return self.cell(x, state)

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        self._inputs.append(x[:, None].clone())  # a copy: the caller may reuse its buffer
        self._states.append(detach_state(state))
        with torch.enable_grad():
            h = self._states[0]  # the state bptt - 1 steps before x (state itself when bptt = 1)
            for step in self._inputs:
                y, h = self.cell(step, h)
            y = y[:, 0]
            loss = 0.5 * ((y - target) ** 2).mean(-1).sum()  # sum over agents: independent grads
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
        return mean_abs_error(y.detach(), target), detach_state(squeeze_state(h))

    def state_dict(self) -> dict:
        return {
            "params": {k: v.detach().clone() for k, v in self.params.items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),  # a snapshot, not live buffers
            "inputs": [x.clone() for x in self._inputs],
            "states": [detach_state(s) for s in self._states],
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            for name, value in state["params"].items():
                self.params[name].copy_(value)
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self._inputs = deque((x.clone() for x in state.get("inputs", [])), maxlen=self.bptt)
        self._states = deque((detach_state(s) for s in state.get("states", [])), maxlen=self.bptt)


class MLP(NeuralPredictor):
    """Feed-forward baseline: ``y = W_out tanh(... tanh(W_0 x + b_0) ...) + b_out``; stateless.

    Args:
        layers: hidden layers of ``hidden`` tanh units each.
    """

    def __init__(self, *args, layers: int = 1, **kwargs) -> None:
        self.layers = checks.integer("layers", layers, 1)
        super().__init__(*args, **kwargs)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        shapes: dict[str, tuple[int, ...]] = {}
        width = self.in_dim
        for i in range(self.layers):
            shapes[f"weight_{i}"], shapes[f"bias_{i}"] = (self.hidden, width), (self.hidden,)
            width = self.hidden
        shapes["weight_out"], shapes["bias_out"] = (self.out_dim, self.hidden), (self.out_dim,)
        return shapes

    def cell(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        p = self.params
        for i in range(self.layers):
            x = torch.tanh(linear(x, p[f"weight_{i}"], p[f"bias_{i}"]))
        return linear(x, p["weight_out"], p["bias_out"]), None
