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
from typing import Any

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, detach_state, mean_abs_error, squeeze_state
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError, State, Tensor

OptimizerFactory = Callable[..., torch.optim.Optimizer]
# The paper's training: one step per pair on raw values (with optimizer=SGD at lr). Tests that
# compare with torch.nn and autograd use it; the README gives it as overrides.
INPUT_SCALES = ("range", "running")  # how standardise scales inputs (NeuralPredictor's inputs)
SQRT_12 = math.sqrt(12.0)  # 1 / the standard deviation of a uniform spread over [0, 1]
PLAIN = {"standardise": False, "replay": 0, "replay_updates": 0, "warmup": 0}
CONTEXTS = ("kept", "refreshed")  # which recurrent state learn hands on (NeuralPredictor's context)


def linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Per-agent affine map: ``x (A, N, D_in)``, ``weight (A, D_out, D_in)``, ``bias (A, D_out)``."""
    if torch.compiler.is_compiling():  # compile=true (fast/compiled.py): a sum inductor fuses, no bmm call
        return bias[:, None] + (x[..., None, :] * weight[:, None]).sum(-1)
    return torch.baddbmm(bias[:, None], x, weight.transpose(1, 2))


class NeuralPredictor(Predictor):
    """Base of the neural predictors: batched weights, trained online on the stream of pairs.

    A subclass gives ``shapes()`` (name → per-agent shape of each weight), ``initial_state`` and
    ``cell(x (A, N, D_in), state) -> (y (A, N, D_out), state)``: one step of the network.

    Training: each ``learn`` makes one optimizer step on half the mean squared error of the
    current prediction. Recurrent networks backpropagate through the last ``bptt`` steps
    (truncated BPTT): the inputs and the states before them are kept, and the network is
    unrolled from the state ``bptt`` steps back. ``bptt = 1`` treats the previous state as an
    input, the classic online Elman training the paper uses. On top of it, by default: Adam,
    standardisation (targets by moving moments), a replay window with extra updates and a
    warm-up (the README's "Neural predictors" gives the measurements behind each default).
    ``PLAIN`` switches them off: the paper's one SGD step per pair on raw values.

    Args:
        hidden: hidden units.
        lr: learning rate of the default optimizer, Adam.
        weight_decay: decoupled weight decay of the default optimizer (AdamW's; 0: Adam): each
            step shrinks every weight by ``lr · weight_decay`` of itself, so a slope over
            commands the data stopped showing decays instead of staying where the random
            initial weights or old data put it.
        betas: Adam(W)'s decay rates of its gradient's running mean and square (default
            optimizer only).
        eps: Adam(W)'s term added to the root of the running square (default optimizer only).
        clip: the largest norm of one agent's gradient (over all its weights) in a step; a
            larger one is scaled down to it, each agent's by its own norm (so agents stay
            independent, unlike ``torch.nn.utils.clip_grad_norm_`` over the whole population).
            0: no clipping.
        context: the recurrent state ``learn`` returns, which the next candidates are predicted
            from. ``"kept"``: the one computed on the pair before this step's updates (with the
            weights before them). ``"refreshed"``: computed again from the same earlier state
            after the updates, so the context the candidates see comes from the weights that
            read it.
        moments_window: 0: the running moments weigh every pair seen alike (Welford). ``n > 0``:
            past ``n`` pairs they are exponential moving moments of rate ``1/n`` (the same
            recurrence with ``1/count`` frozen at ``1/n``), so the target scale follows the
            recent stream: an agent that tracks shrinks its σ targets' spread, and their
            contrast between commands then weighs more in the loss (100, the default: the
            Elman tracks the light in 30 of 32 agents, 16 of 32 with 0).
        std_floor: the smallest standard deviation the running moments scale by. A feature that
            stays constant (σ_hpan of a head held still) is centred rather than blown up, and
            its first change after a long stillness weighs at most ``change / std_floor``.
        optimizer: a ``torch.optim`` class or partial (Hydra ``_partial_: true``) taking the
            parameter list; overrides ``lr`` and ``weight_decay``. ``None``: Adam(W) at ``lr``.
        bptt: truncation window k of backpropagation through time, in steps.
        standardise: the network sees standardised inputs and targets, and its output is
            mapped back. Targets are standardised by their running mean and standard deviation
            (per agent and feature, over all pairs seen): the motivation targets vary by ~0.01
            around ~0.99, and raw, their differences between commands are below the noise of
            online SGD. Inputs as ``inputs`` says.
        inputs: how inputs are standardised (with ``standardise``). ``"range"``: by their known
            range, ``(x − 0.5)·√12`` (inputs are normalised to ``[0, 1]``: zero mean and unit
            variance for a uniform spread over the range). ``"running"``: by their running
            moments, like targets; an agent that repeats one command then shrinks that
            feature's variance, and the small differences between candidates become large
            inputs on which the network extrapolates.
        replay: the last ``replay`` pairs (with the recurrent state each was seen in) are kept;
            0 keeps none.
        replay_updates: extra optimizer steps per ``learn``, each on ``replay_batch`` pairs
            drawn uniformly from the kept ones with the agent's own random stream (none when
            ``replay`` is 0).
        replay_batch: pairs per extra step.
        warmup: until this many pairs were learned, every prediction is the mean target seen
            (0.5 before any), so all candidates tie and the actuation's random tie-breaking
            explores, instead of following the slope of the random initial weights.
    """

    def __init__(
        self,
        agents: int,
        in_dim: int,
        out_dim: int,
        rng: AgentRNG,
        device: torch.device,
        hidden: int = 12,
        lr: float = 0.01,
        weight_decay: float = 0.0,
        betas: Any = (0.9, 0.999),
        eps: float = 1e-8,
        clip: float = 0.0,
        context: str = "kept",
        moments_window: int = 100,
        std_floor: float = 1e-3,
        optimizer: OptimizerFactory | None = None,
        bptt: int = 1,
        standardise: bool = True,
        inputs: str = "range",
        replay: int = 500,
        replay_updates: int = 8,
        replay_batch: int = 64,
        warmup: int = 300,
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.hidden = checks.integer("hidden", hidden, 1)
        self.lr = checks.number("lr", lr, 0.0, open_low=True)
        self.weight_decay = checks.number("weight_decay", weight_decay, 0.0)
        self.betas = _betas(betas)
        self.eps = checks.number("eps", eps, 0.0)
        self.clip = checks.number("clip", clip, 0.0)
        self.context = checks.choice("context", context, CONTEXTS)
        self.moments_window = checks.integer("moments_window", moments_window, 0)
        self.std_floor = checks.number("std_floor", std_floor, 0.0, open_low=True)
        self.bptt = checks.integer("bptt", bptt, 1)
        self.standardise = checks.boolean("standardise", standardise)
        self.inputs = checks.choice("inputs", inputs, INPUT_SCALES)
        self.replay = checks.integer("replay", replay, 0)
        self.replay_updates = checks.integer("replay_updates", replay_updates, 0)
        self.replay_batch = checks.integer("replay_batch", replay_batch, 1)
        self.warmup = checks.integer("warmup", warmup, 0)
        bound = 1.0 / math.sqrt(self.hidden)  # torch's init for RNN, GRU and LSTM
        self.params = {
            name: rng.uniform(shape, -bound, bound).to(self.device).requires_grad_()
            for name, shape in self.shapes().items()
        }
        factory = optimizer if optimizer is not None else self._default_optimizer()
        self.optimizer = factory(list(self.params.values()))
        self._inputs: deque[Tensor] = deque(maxlen=self.bptt)
        self._states: deque[State] = deque(maxlen=self.bptt)
        self.rng = rng.child("replay")  # drawn after the weights: their values do not change
        self.seen = 0  # pairs learned, the same for every agent
        self.stats = {
            "x": RunningMoments(agents, in_dim, self.device, self.moments_window, self.std_floor),
            "y": RunningMoments(agents, out_dim, self.device, self.moments_window, self.std_floor),
        }
        self.memory = torch.zeros(0)  # the replay ring (A, replay, features), made on the first learn

    def _default_optimizer(self) -> OptimizerFactory:
        options: dict[str, Any] = {"lr": self.lr, "betas": self.betas, "eps": self.eps}
        if self.weight_decay == 0.0:
            return partial(torch.optim.Adam, **options)
        return partial(torch.optim.AdamW, weight_decay=self.weight_decay, **options)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        raise NotImplementedError

    def cell(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        raise NotImplementedError

    def forward(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        """``cell`` on standardised inputs; its output is in standardised target units."""
        if self.standardise:
            x = self.stats["x"].scale(x) if self.inputs == "running" else (x - 0.5) * SQRT_12
        return self.cell(x, state)

    def warmup_step(self) -> int | None:
        return self.seen if self.seen < self.warmup else None

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        with torch.no_grad():
            y, state = self.forward(x, state)
            if self.seen < self.warmup:
                return self._tied(y), state
            return self._unscale(y), state

    def _tied(self, y: Tensor) -> Tensor:
        """The warm-up prediction: the mean target seen, the same for every input."""
        mean = self.stats["y"].mean if self.seen > 0 else torch.full_like(self.stats["y"].mean, 0.5)
        return mean[:, None].expand_as(y)

    def _unscale(self, y: Tensor) -> Tensor:
        return self.stats["y"].unscale(y) if self.standardise else y

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        self._inputs.append(x[:, None].clone())  # a copy: the caller may reuse its buffer
        self._states.append(detach_state(state))
        with torch.enable_grad():
            h = self._states[0]  # the state bptt - 1 steps before x (state itself when bptt = 1)
            for step in self._inputs:
                y, h = self.forward(step, h)
            with torch.no_grad():  # the prediction before this pair counts in the statistics
                prediction = (self._tied(y) if self.seen < self.warmup else self._unscale(y)).detach()
            self.stats["x"].add(x)
            self.stats["y"].add(target)
            self._step(y, target[:, None])
        self._remember(x, target, state)
        if self.replay > 0 and self.replay_updates > 0:
            self._replay()
        self.seen += 1
        if self.context == "refreshed" and h is not None:
            with torch.no_grad():
                h = self._states[0]
                for step in self._inputs:
                    _, h = self.forward(step, h)
        return mean_abs_error(prediction[:, 0], target), detach_state(squeeze_state(h))

    def _step(self, y: Tensor, target: Tensor) -> None:
        """One optimizer step on half the mean squared error of ``y (A, B, D_out)``."""
        if self.standardise:
            target = self.stats["y"].scale(target)
        loss = 0.5 * ((y - target) ** 2).mean((1, 2)).sum()  # sum over agents: independent grads
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.clip > 0.0:
            self._clip()
        self.optimizer.step()

    def _clip(self) -> None:
        """Scales each agent's gradient down to norm ``clip`` where it is longer."""
        grads = {name: p.grad for name, p in self.params.items() if p.grad is not None}
        scale = clip_scale(list(grads.values()), self.clip)
        for name, grad in grads.items():  # not in place: autograd gives an Elman's two biases one tensor
            self.params[name].grad = grad * scale.view(-1, *([1] * (grad.dim() - 1)))

    def _remember(self, x: Tensor, target: Tensor, state: State) -> None:
        """Writes the pair and the state it was seen in into the replay ring ``(A, replay, F)``."""
        if self.replay == 0:
            return
        row = torch.cat([x, target, *_parts(detach_state(state))], dim=-1)
        if self.memory.numel() == 0:
            self.memory = row.new_zeros(row.shape[0], self.replay, row.shape[1])
        self.memory[:, self.seen % self.replay] = row

    def _replay(self) -> None:
        """``replay_updates`` optimizer steps on pairs drawn from the ring (one draw for all)."""
        kept = min(self.seen + 1, self.replay)
        draws = self.rng.bits((self.replay_updates, self.replay_batch)) % kept  # (A, U, B)
        agent = torch.arange(self.agents, device=self.device)[:, None]
        for index in draws.unbind(1):
            batch = self.memory[agent, index]  # (A, B, F)
            x, target = batch[..., : self.in_dim], batch[..., self.in_dim : self.in_dim + self.out_dim]
            state = _from_parts(batch[..., self.in_dim + self.out_dim :], self.initial_state(1))
            with torch.enable_grad():
                y, _ = self.forward(x, state)
                self._step(y, target)

    def state_dict(self) -> dict:
        return {
            "params": {k: v.detach().clone() for k, v in self.params.items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),  # a snapshot, not live buffers
            "inputs": [x.clone() for x in self._inputs],
            "states": [detach_state(s) for s in self._states],
            "seen": self.seen,
            "stats": {k: v.state_dict() for k, v in self.stats.items()},
            "memory": self.memory.clone(),
            "rng": {**self.rng.state_dict(), "key": self.rng._key.clone()},  # the stream itself too
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            for name, value in state["params"].items():
                self.params[name].copy_(value)
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self._inputs = deque((x.clone() for x in state.get("inputs", [])), maxlen=self.bptt)
        self._states = deque((detach_state(s) for s in state.get("states", [])), maxlen=self.bptt)
        self.seen = state.get("seen", 0)
        for key, moments in state.get("stats", {}).items():
            self.stats[key].load_state_dict(moments)
        self.memory = state.get("memory", torch.zeros(0)).clone()
        stream = state.get("rng", {"counter": 0})
        self.rng.load_state_dict(stream)
        if "key" in stream:
            self.rng._key = stream["key"].clone()


class RunningMoments:
    """Running mean and variance of a stream ``(A, D)``, per agent and feature (Welford); past
    ``window`` values (``window > 0``), exponential moving moments of rate ``1 / window``."""

    def __init__(self, agents: int, features: int, device: torch.device, window: int, floor: float) -> None:
        self.window = window
        self.floor = floor  # smallest standard deviation used: a constant feature is centred, not blown up
        self.count = 0
        self.mean = torch.zeros(agents, features, device=device)
        self.m2 = torch.zeros(agents, features, device=device)  # count × the variance
        self.std = torch.ones(agents, features, device=device)

    def add(self, value: Tensor) -> None:
        self.count += 1
        delta = value.detach() - self.mean
        if self.window and self.count > self.window:  # Welford's step with 1/count held at 1/window
            rate = 1.0 / self.window
            self.mean = self.mean + delta * rate
            variance = (1.0 - rate) * (self.m2 / (self.count - 1) + rate * delta * delta)
            self.m2 = variance * self.count
        else:
            self.mean = self.mean + delta / self.count
            self.m2 = self.m2 + delta * (value.detach() - self.mean)
        self._update_std()

    def _update_std(self) -> None:
        """The population standard deviation (1 before any value), kept for every use."""
        if self.count > 0:
            self.std = torch.sqrt(self.m2 / self.count).clamp_min(self.floor)

    def scale(self, value: Tensor) -> Tensor:
        """``(value − mean) / std`` for ``value (A, N, D)``."""
        return (value - self.mean[:, None]) / self.std[:, None]

    def unscale(self, value: Tensor) -> Tensor:
        return value * self.std[:, None] + self.mean[:, None]

    def state_dict(self) -> dict:
        return {"count": self.count, "mean": self.mean.clone(), "m2": self.m2.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.count, self.mean, self.m2 = state["count"], state["mean"].clone(), state["m2"].clone()
        self._update_std()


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


def clip_scale(grads: list[Tensor], clip: float) -> Tensor:
    """``min(1, clip / |g|)`` of each agent's gradient ``g`` over ``grads`` (each ``(A, ...)``)."""
    squares = grads[0].flatten(1).square().sum(1)
    for grad in grads[1:]:
        squares = squares + grad.flatten(1).square().sum(1)
    return (clip / (squares.sqrt() + 1e-12)).clamp_max(1.0)


def _betas(value: Any) -> tuple[float, float]:
    """Adam's two decay rates, each in [0, 1)."""
    low, high = checks.numbers("betas", value, 2, 0.0)
    if low >= 1.0 or high >= 1.0:
        raise ConfigError("betas", f"must be two numbers in [0, 1), got {list(value)!r}")
    return low, high


def _parts(state: State) -> list[Tensor]:
    """A state as a list of ``(A, H)`` tensors: none, one, or the tuple's."""
    if state is None:
        return []
    return [part for part in state if isinstance(part, Tensor)] if isinstance(state, tuple) else [state]


def _from_parts(flat: Tensor, like: State) -> State:
    """The inverse of :func:`_parts` on ``flat (A, B, n·H)``, shaped as the state ``like``."""
    if like is None:
        return None
    if isinstance(like, tuple):
        return tuple(flat.chunk(len(like), -1))
    return flat
