"""``compile=true`` for the neural step: its two pure tensor parts under ``torch.compile``.

- :class:`CompiledRollout`: the anticipation over candidates × horizon (eq 15,
  :meth:`Actuation.anticipate` itself, traced), with the warm-up's tie as a tensor so that one
  graph serves the whole run.
- :class:`CompiledTraining`: the three devices' training of a step (eq 12-14, bptt = 1): a
  graph for the online updates (and the replay draws), then a graph for one replay update,
  called ``replay_updates`` times; each update a forward, the hand gradient of
  :mod:`selfdev_torch.fast.neural` and one Adam(W) update, the devices in lockstep. Its
  arguments are explicit tensors, so a first call on placeholders compiles it in the first
  step (``compile_s``), before Πm has its first pair.

Both are compiled with ``fullgraph=True`` (a graph break is an error) and ``dynamic=False``:
the shapes are those of the run, fixed from its first step. The fused kernels round
differently from the eager ones (about 1e-7 per operation), so a compiled run is not the
eager run bit for bit (tests/test_fast_compiled.py measures how close, and that the
behaviour is the same). The compiled kernels are kept in inductor's persistent cache
(:func:`selfdev_torch.fast.support.cache_dir`), so a later process compiles from it in seconds.
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch

from selfdev_torch.actuation import Actuation
from selfdev_torch.fast.neural import clipped, draws, forward, replays
from selfdev_torch.predictors.base import Devices
from selfdev_torch.predictors.neural import NeuralPredictor, _parts
from selfdev_torch.rng import _mix32_int, draw_bits
from selfdev_torch.types import State, Tensor

# inductor's checks of each input's size, stride and alignment in the graph's wrapper (about 70 a
# call here, a third of a replay update's call) repeat dynamo's guards, which run before it
# (:func:`_checked`); without them one agent's compiled step measured about 9% faster
CPU_OPTIONS: dict[str, Any] = {"size_asserts": False, "alignment_asserts": False}


def _compile(function: Any, device: torch.device) -> Any:
    """``torch.compile`` of one graph, shapes fixed; on CUDA with CUDA graphs (``reduce-overhead``)."""
    if device.type == "cuda":
        return torch.compile(function, fullgraph=True, dynamic=False, mode="reduce-overhead")
    return torch.compile(function, fullgraph=True, dynamic=False, options=CPU_OPTIONS)


def _checked(checked: bool) -> contextlib.AbstractContextManager:
    """The stance of a run's graph calls: with dynamo's guards (each input's size, stride, dtype,
    the constants read) until the run's graphs have been called once with them (``checked``),
    then without (``skip_guard_eval_unsafe``; only guards that tell cached graphs apart run, so
    runs of other shapes in the process still get their own). Safe because nothing a guard
    checks changes during a run: shapes are fixed and the warm-up's tie is a tensor (a test
    runs a compiled run across the warm-up's end with recompiling an error). Measured about 5%
    faster for one agent."""
    if not checked:
        return contextlib.nullcontext()
    return torch.compiler.set_stance(skip_guard_eval_unsafe=True)


class Tied:
    """A neural device as the rollout reads it: :meth:`NeuralPredictor.predict` with the warm-up's
    tie (the mean target seen, 0.5 before any) chosen by the tensors ``tied`` and ``unseen``,
    not by Python (a graph for each would be compiled)."""

    def __init__(self, predictor: NeuralPredictor) -> None:
        self.predictor = predictor
        self.update()

    def update(self) -> None:
        """The tie of this step, from the pairs the device has seen."""
        p = self.predictor
        self.tied = torch.tensor(p.seen < p.warmup, device=p.device)
        self.unseen = torch.tensor(p.seen == 0, device=p.device)

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        p = self.predictor
        y, state = p.forward(x, state)
        tie = torch.where(self.unseen, 0.5, p.stats["y"].mean)[:, None]
        return torch.where(self.tied, tie, p._unscale(y)), state


class CompiledRollout:
    """:meth:`Actuation.anticipate` of the neural devices, compiled; the warm-up's mirrored moves
    (one candidate, only while Πmotiv's predictions tie) run it eagerly, so one graph serves."""

    def __init__(self, actuation: Actuation, predictors: Devices) -> None:
        self.eager = actuation.anticipate
        self.devices = Devices(*(Tied(p) for p in predictors))
        self.compiled = _compile(actuation.anticipate, predictors.m.device)
        self.checked = False  # called once with its guards (_checked)

    def __call__(
        self, commands: Tensor, sensory: Tensor, motiv: Tensor, predictors: Devices, states: Devices
    ) -> Tensor:
        if commands.shape[1] == 1:
            return self.eager(commands, sensory, motiv, predictors, states)
        for device in self.devices:
            device.update()
        with _checked(self.checked):
            values = self.compiled(commands, sensory, motiv, self.devices, states)
        self.checked = True
        return values


class CompiledTraining:
    """The training of Πm, Πs and Πmotiv in a step as compiled graphs (module doc): one for the
    three online updates, which also draws the replay rows, then one per replay update (the
    same graph each time), the devices in lockstep. One graph for all ``1 + U`` updates would
    be faster to call, but its C++ (1.9 MB for the default training) took gcc minutes.

    Per device and update it takes: the pair ``x (A, B, D_in)``, ``target (A, B, D_out)``
    (standardised) and ``state`` (the online update's), or the replay ring and drawn rows
    ``(A, B)``; the weights and Adam's moments, updated in place; Adam's step size and bias
    correction of the update (:func:`_device_args`).
    """

    def __init__(self, predictors: Devices) -> None:
        self.predictors = predictors
        self.hyper = [_hyper(p) for p in predictors]  # constants of the graph, read once
        self.updates = [p.replay_updates if replays(p) else 0 for p in predictors]
        # each update's index as a tensor: a Python int would be a guard, and a graph each
        self.indices = [torch.tensor([u], device=predictors.m.device) for u in range(1 + max(self.updates))]
        self.online = _compile(self._online, predictors.m.device)
        self.replay = _compile(self._replay, predictors.m.device)
        self.checked = False  # called once on the run's tensors with its guards (_checked)

    def _online(self, devices: list[dict[str, Any]]) -> list[list[Tensor]]:
        """The online updates; returns each device's replay rows, one ``(A, B)`` per update."""
        rows = []
        for p, hyper, args in zip(self.predictors, self.hyper, devices, strict=True):
            batch = (args["x"], args["target"], args["state"])
            _update(p, hyper, batch, args, self.indices[0])
            drawn = [] if args["draw"] is None else _rows(p, *args["draw"]).unbind(1)
            rows.append([r.clone() for r in drawn])  # contiguous, so every update's graph is the same
        return rows

    def _replay(
        self, active: tuple[int, ...], devices: list[dict[str, Any]], rows: list[Tensor], update: Tensor
    ) -> None:
        """Replay update ``update`` of the devices ``active`` (those with that many)."""
        for d, row in zip(active, rows, strict=True):
            p, args = self.predictors[d], devices[d]
            _update(p, self.hyper[d], draws(p, row[:, None], args["memory"])[0], args, update)

    def warm(self) -> None:
        """Compiles the graphs on placeholders of the run's shapes (nothing of the run changes)."""
        self._run(list(map(_placeholders, self.predictors)))

    def __call__(self, devices: list[dict[str, Any]]) -> None:
        with _checked(self.checked):
            self._run(devices)
        self.checked = True

    def _run(self, devices: list[dict[str, Any]]) -> None:
        rows = self.online(devices)
        for update in range(max(self.updates)):
            active = tuple(d for d, count in enumerate(self.updates) if update < count)
            self.replay(active, devices, [rows[d][update] for d in active], self.indices[update + 1])

    @staticmethod
    def args(p: NeuralPredictor, x: Tensor, target: Tensor, state: State) -> dict:
        """The arguments for device ``p`` this step (its optimizer's state made and its step
        counts advanced, as ``torch.optim.Adam.step`` would; its replay stream advanced)."""
        return _device_args(p, x, target, state)


def _update(p: NeuralPredictor, hyper: tuple[float, ...], batch: tuple, args: dict, update: Tensor) -> None:
    """Update ``update`` (0: the online one) of device ``p`` on ``batch``: forward, hand
    gradient, clip, Adam(W)."""
    weights = dict(zip(p.params, args["params"], strict=True))
    inputs, targets, before = batch
    grads = clipped(p, forward(p, inputs, before, weights), targets, weights)
    _adam(
        hyper,
        args["params"],
        grads,
        args["avgs"],
        args["squares"],
        args["sizes"].index_select(0, update)[0],  # (not [update]: data-dependent in a graph)
        args["roots"].index_select(0, update)[0],
    )


def _hyper(p: NeuralPredictor) -> tuple[float, float, float, float, float]:
    """Adam(W)'s ``lr, β1, β2, eps, weight_decay`` of device ``p``."""
    group = p.optimizer.param_groups[0]
    (beta1, beta2) = group["betas"]
    return group["lr"], beta1, beta2, group["eps"], group["weight_decay"]


def _device_args(p: NeuralPredictor, x: Tensor, target: Tensor, state: State) -> dict:
    optimizer = p.optimizer
    lr, beta1, beta2, _, _ = _hyper(p)
    params = list(p.params.values())
    states = [optimizer.state[param] for param in params]
    if not states[0]:
        for param, state_ in zip(params, states, strict=True):
            state_.update(step=torch.tensor(0.0), exp_avg=torch.zeros_like(param))
            state_["exp_avg_sq"] = torch.zeros_like(param)
    updates = 1 + (p.replay_updates if replays(p) else 0)
    count = states[0]["step"].item()
    torch._foreach_add_([s["step"] for s in states], float(updates))
    counts = [count + 1 + u for u in range(updates)]
    sizes = torch.tensor([-(lr / (1 - beta1**c)) for c in counts], device=p.device)
    roots = torch.tensor([(1 - beta2**c) ** 0.5 for c in counts], device=p.device)
    return {
        "x": x,
        "target": target,
        "state": state,
        "memory": p.memory if replays(p) else None,
        "draw": _draw(p) if replays(p) else None,
        "params": params,
        "avgs": [s["exp_avg"] for s in states],
        "squares": [s["exp_avg_sq"] for s in states],
        "sizes": sizes,
        "roots": roots,
    }


def _placeholders(p: NeuralPredictor) -> dict:
    """:func:`_device_args` of the run's shapes, on copies: what :meth:`CompiledTraining.warm` reads."""
    agents, replayed = p.agents, replays(p)
    zero = torch.zeros((), dtype=torch.int64, device=p.device)
    draw = (p.rng._key.clone(), zero, zero + 1)
    width = p.in_dim + p.out_dim + sum(part.shape[-1] for part in _parts(p.initial_state(1)))
    params = [w.detach().clone().requires_grad_(w.requires_grad) for w in p.params.values()]
    updates = 1 + (p.replay_updates if replayed else 0)
    return {
        "x": torch.zeros(agents, 1, p.in_dim, device=p.device),
        "target": torch.zeros(agents, 1, p.out_dim, device=p.device),
        "state": p.initial_state(agents),
        "memory": torch.zeros(agents, p.replay, width, device=p.device) if replayed else None,
        "draw": draw if replayed else None,
        "params": params,
        "avgs": [torch.zeros_like(w) for w in params],
        "squares": [torch.zeros_like(w) for w in params],
        "sizes": torch.zeros(updates, device=p.device),
        "roots": torch.ones(updates, device=p.device),
    }


def _draw(p: NeuralPredictor) -> tuple[Tensor, Tensor, Tensor]:
    """What :func:`_rows` needs of the replay stream's next draw: its key, the hash of its
    counter (which advances here) and the pairs kept: :meth:`AgentRNG.bits`' Python half."""
    rng = p.rng
    salt = torch.tensor(_mix32_int(rng._counter), dtype=torch.int64, device=p.device)
    rng._counter += 1
    return rng._key, salt, torch.tensor(min(p.seen + 1, p.replay), dtype=torch.int64, device=p.device)


def _rows(p: NeuralPredictor, key: Tensor, salt: Tensor, kept: Tensor) -> Tensor:
    """The replay's drawn rows ``(A, U, B)``: :meth:`AgentRNG.bits` ``% kept``, in the graph
    (integer hashing: the same numbers as the eager draw)."""
    bits = draw_bits(key, salt, p.replay_updates * p.replay_batch)
    return bits.reshape(p.agents, p.replay_updates, p.replay_batch) % kept


def _adam(
    hyper: tuple[float, ...],
    params: list[Tensor],
    grads: list[Tensor],
    avgs: list[Tensor],
    squares: list[Tensor],
    size: Tensor,
    root: Tensor,
) -> None:
    """One Adam(W) update (``_single_tensor_adam``'s arithmetic) with the step size
    ``size = −lr / (1 − β1^t)`` and ``root = √(1 − β2^t)`` given as tensors (one graph for every t)."""
    lr, beta1, beta2, eps, decay = hyper
    for param, grad, avg, square in zip(params, grads, avgs, squares, strict=True):
        if decay != 0:
            param.mul_(1 - lr * decay)
        avg.lerp_(grad, 1 - beta1)
        square.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        param.add_(size * (avg / (square.sqrt() / root + eps)))
