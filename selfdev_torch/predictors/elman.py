"""The paper's Elman network (section 2.4; Elman 1990), one per agent, trained online."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from functools import partial

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, mean_abs_error
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor

OptimizerFactory = Callable[..., torch.optim.Optimizer]


class Elman(Predictor):
    """Elman RNN: ``h' = tanh(W_ih x + b_ih + W_hh h + b_hh)``, ``y = W_out h' + b_out``.

    The hidden layer and its context copy have ``hidden`` units (12 in the paper). Its
    recurrent part equals ``torch.nn.RNN(in_dim, hidden, nonlinearity="tanh")`` with the same
    weights (initialised like it, uniform in ``±1/sqrt(hidden)``); the readout is linear.

    Training is the paper's one online update per step: the context ``h`` is treated as an
    input (truncated backpropagation over one step), the loss is half the mean squared error
    over the outputs, and the optimizer (SGD by default) updates each agent's weights from its
    own loss only. The weights are batched tensors with a leading agent dimension, so elementwise
    optimizers (SGD, Adam, RMSprop) keep agents independent.

    Args:
        hidden: hidden/context units.
        lr: learning rate of the default SGD optimizer.
        optimizer: a ``torch.optim`` class or partial taking the parameter list (overrides lr).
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
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.hidden = checks.integer("hidden", hidden, 1)
        self.lr = checks.number("lr", lr, 0.0, open_low=True)
        bound = 1.0 / math.sqrt(self.hidden)
        shapes = {
            "weight_ih": (self.hidden, in_dim),
            "weight_hh": (self.hidden, self.hidden),
            "bias_ih": (self.hidden,),
            "bias_hh": (self.hidden,),
            "weight_out": (out_dim, self.hidden),
            "bias_out": (out_dim,),
        }
        self.params = {
            name: rng.uniform(shape, -bound, bound).to(self.device).requires_grad_()
            for name, shape in shapes.items()
        }
        factory = optimizer if optimizer is not None else partial(torch.optim.SGD, lr=self.lr)
        self.optimizer = factory(list(self.params.values()))

    def initial_state(self, agents: int) -> State:
        return torch.zeros(agents, self.hidden, device=self.device)

    def forward(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        """One step; ``x (A, N, D_in)``, ``h (A, H)`` or ``(A, N, H)`` → ``y (A, N, D_out)``, ``h'``."""
        p = self.params
        if h.dim() == 2:
            h = h[:, None, :].expand(x.shape[0], x.shape[1], self.hidden)
        pre = torch.baddbmm(p["bias_ih"][:, None], x, p["weight_ih"].transpose(1, 2))
        pre = pre + torch.baddbmm(p["bias_hh"][:, None], h, p["weight_hh"].transpose(1, 2))
        h_next = torch.tanh(pre)  # (A, N, H)
        y = torch.baddbmm(p["bias_out"][:, None], h_next, p["weight_out"].transpose(1, 2))
        return y, h_next

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        with torch.no_grad():
            return self.forward(x, state)

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        with torch.enable_grad():
            y, h_next = self.forward(x[:, None], state)
            y = y[:, 0]
            loss = 0.5 * ((y - target) ** 2).mean(-1).sum()  # sum over agents: independent grads
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
        return mean_abs_error(y.detach(), target), h_next[:, 0].detach()

    def state_dict(self) -> dict:
        return {
            "params": {k: v.detach().clone() for k, v in self.params.items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),  # a snapshot, not live buffers
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            for name, value in state["params"].items():
                self.params[name].copy_(value)
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
