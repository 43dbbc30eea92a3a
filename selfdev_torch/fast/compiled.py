"""``compile=true`` for the neural step: its two pure tensor parts under ``torch.compile``.

- :class:`CompiledRollout`: the anticipation over candidates × horizon (eq 15,
  :meth:`Actuation.anticipate` itself, traced), with the warm-up's tie as a tensor so that one
  graph serves the whole run.
- :class:`CompiledTraining`: the three devices' training of a step (eq 12-14, bptt = 1) as
  one graph: the online updates, then the ``replay_updates`` replay updates as a loop in the
  graph (``scan``); each update a forward, the hand gradient of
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
import math
from typing import Any

import torch
from torch._higher_order_ops.scan import scan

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
# inductor's persistent caches skip a graph with a loop (scan, lowered to while_loop) as a
# precaution, although the loop's body is a subgraph hashed into the key as other subgraphs
# (invoke_subgraph's) are: without this, every process compiled the training anew (60-90 s)
CPU_OPTIONS["unsafe_marked_cacheable_functions"] = {
    f"torch.ops.higher_order.{name}": torch.__version__ for name in ("scan", "while_loop")
}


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
    """The training of Πm, Πs and Πmotiv in a step as one compiled graph (module doc): the three
    online updates (in place), the replay draws, then the ``replay_updates`` replay updates
    as a loop in the graph (``scan``: its body is compiled once, not unrolled), the devices in
    lockstep. The loop carries the replaying devices' weights and Adam's moments as one tensor
    ``(3, A, n)`` (:func:`_flat`; the body allocates each output, and a carry of 54 weight
    tensors made the allocations its largest cost); they are written back in place at the end.

    Per device it takes: the pair ``x (A, B, D_in)``, ``target (A, B, D_out)`` (standardised)
    and ``state`` of the online update, the replay ring and what its draw needs; the weights
    and Adam's moments, updated in place; Adam's step size and bias correction of each update
    (:func:`_device_args`).
    """

    def __init__(self, predictors: Devices) -> None:
        self.predictors = predictors
        self.hyper = [_hyper(p) for p in predictors]  # constants of the graph, read once
        self.updates = [p.replay_updates if replays(p) else 0 for p in predictors]
        # the weights' shapes (the graph reads the weights from its arguments alone: read through
        # p.params too, they would be inputs twice, and a graph apart from the placeholders')
        self.shapes = [[tuple(w.shape) for w in p.params.values()] for p in predictors]
        # on CUDA the loop is unrolled: a graph with a loop is not captured as a CUDA graph
        self.unrolled = predictors.m.device.type == "cuda"
        self.train = _compile(self._train, predictors.m.device)
        self.checked = False  # called once on the run's tensors with its guards (_checked)

    def _train(self, devices: list[dict[str, Any]]) -> None:
        """The step's updates of the three devices, made in their tensors."""
        replayed = {}
        longest = max(self.updates)
        for d, (p, args) in enumerate(zip(self.predictors, devices, strict=True)):
            weights = dict(zip(p.params, args["params"], strict=True))
            grads = clipped(p, forward(p, args["x"], args["state"], weights), args["target"], weights)
            _adam_(self.hyper[d], args, grads, args["sizes"][0], args["roots"][0])
            if args["draw"] is not None:  # each device's updates as many as the longest's (repeated)
                replay = (_rows(p, *args["draw"]).movedim(1, 0), args["sizes"][1:], args["roots"][1:])
                replayed[d] = [_padded(x, longest) for x in replay]
        if not replayed:
            return
        index = torch.arange(longest, device=self.predictors.m.device)
        carry = [torch.stack([_flat(devices[d][key]) for key in MOMENTS]) for d in replayed]
        widths = [c.shape[-1] for c in carry]
        final = _loop(
            lambda c, x: self._replay(devices, list(replayed), widths, c, x),
            torch.cat(carry, -1),
            (index, list(replayed.values())),
            unrolled=self.unrolled,
        )
        for d, moments in zip(replayed, final.split(widths, -1), strict=True):
            for key, flat in zip(MOMENTS, moments, strict=True):
                torch._foreach_copy_(devices[d][key], _unflat(flat, self.shapes[d]))

    def _replay(
        self, devices: list[dict[str, Any]], active: list[int], widths: list[int], carry: Tensor, x: tuple
    ) -> tuple[Tensor, Tensor]:
        """One replay update of the devices ``active``: ``scan``'s body (pure: new tensors).
        A device with fewer replay updates than the longest keeps its weights past its own."""
        index, per_device = x
        moments = []
        for d, before, (row, size, root) in zip(active, carry.split(widths, -1), per_device, strict=True):
            batch = draws(self.predictors[d], row[:, None], devices[d]["memory"])[0]
            after = self._update(d, batch, before, size, root)
            if self.updates[d] < max(self.updates):
                after = torch.where(index >= self.updates[d], before, after)
            moments.append(after)
        return torch.cat(moments, -1), index.clone()

    def _update(self, d: int, batch: tuple, moments: Tensor, size: Tensor, root: Tensor) -> Tensor:
        """One update of device ``d`` on ``batch``: forward, hand gradient, clip, Adam(W), on
        its weights and moments ``(3, A, n)``; returns the new ones."""
        p = self.predictors[d]
        weights = dict(zip(p.params, _unflat(moments[0], self.shapes[d]), strict=True))
        inputs, targets, before = batch
        grads = clipped(p, forward(p, inputs, before, weights), targets, weights)
        return _adam(self.hyper[d], moments, _flat(grads), size, root)

    def warm(self) -> None:
        """Compiles the graph on placeholders of the run's shapes (nothing of the run changes)."""
        self.train(list(map(_placeholders, self.predictors)))

    def __call__(self, devices: list[dict[str, Any]]) -> None:
        with _checked(self.checked):
            self.train(devices)
        self.checked = True

    @staticmethod
    def args(p: NeuralPredictor, x: Tensor, target: Tensor, state: State) -> dict:
        """The arguments for device ``p`` this step (its optimizer's state made and its step
        counts advanced, as ``torch.optim.Adam.step`` would; its replay stream advanced)."""
        return _device_args(p, x, target, state)


def _loop(body: Any, carry: Tensor, xs: Any, unrolled: bool) -> Tensor:
    """``carry`` after ``body(carry, x)`` for each ``x`` of ``xs`` along its first dimension:
    ``scan`` (one body in the graph) or, ``unrolled``, a Python loop (one body per ``x``)."""
    if not unrolled:
        return scan(body, carry, xs)[0]
    index = xs[0]
    for u in range(len(index)):
        carry = body(carry, torch.utils._pytree.tree_map(lambda x, u=u: x[u], xs))[0]
    return carry


MOMENTS = ("params", "avgs", "squares")  # a device's weights and Adam's moments, as _device_args names them


def _flat(tensors: list[Tensor]) -> Tensor:
    """Per-agent tensors ``(A, ...)`` as one ``(A, n)``, each agent's values in a row."""
    return torch.cat([t.detach().reshape(t.shape[0], -1) for t in tensors], -1)


def _unflat(flat: Tensor, shapes: list[tuple[int, ...]]) -> list[Tensor]:
    """:func:`_flat` undone: views of ``flat (A, n)`` of the ``shapes`` ``(A, ...)``."""
    parts = flat.split([math.prod(shape[1:]) for shape in shapes], -1)
    return [part.view(shape) for part, shape in zip(parts, shapes, strict=True)]


def _padded(x: Tensor, length: int) -> Tensor:
    """``x`` along its first dimension to ``length``, its last entry repeated."""
    return x if len(x) == length else torch.cat([x, x[-1:].expand(length - len(x), *x.shape[1:])])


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


def _adam_(hyper: tuple[float, ...], args: dict, grads: list[Tensor], size: Tensor, root: Tensor) -> None:
    """:func:`_adam` in place, on a device's weights and moments ``args`` (the online update,
    outside the loop: no copies)."""
    lr, beta1, beta2, eps, decay = hyper
    for param, grad, avg, square in zip(args["params"], grads, args["avgs"], args["squares"], strict=True):
        if decay != 0:
            param.mul_(1 - lr * decay)
        avg.lerp_(grad, 1 - beta1)
        square.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        param.add_(size * (avg / (square.sqrt() / root + eps)))


def _adam(hyper: tuple[float, ...], moments: Tensor, grad: Tensor, size: Tensor, root: Tensor) -> Tensor:
    """One Adam(W) update (``_single_tensor_adam``'s arithmetic, out of place) of the weights,
    averages and squares ``moments (3, ...)`` with the step size ``size = −lr / (1 − β1^t)`` and
    ``root = √(1 − β2^t)`` given as tensors (one graph for every t); returns the new ones."""
    lr, beta1, beta2, eps, decay = hyper
    param, avg, square = moments
    if decay != 0:
        param = param * (1 - lr * decay)
    avg = avg.lerp(grad, 1 - beta1)
    square = (square * beta2).addcmul(grad, grad, value=1 - beta2)
    return torch.stack([param + size * (avg / (square.sqrt() / root + eps)), avg, square])
