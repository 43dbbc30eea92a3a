"""``compile=true`` for the neural step: its two pure tensor parts under ``torch.compile``.

- :class:`selfdev_torch.fast.choice.CompiledChoice`: the choice of ``M(t)`` (generation,
  clipping, the anticipation over candidates × horizon of eq 15, selection) as one graph, with
  each device's prediction of the step's pair, whose error the motivation reads (eq 4).
- :class:`CompiledTraining`: the three devices' learn of a step (eq 12-14, bptt = 1) as
  one graph: the standardisation statistics and the replay ring, the online updates, then the
  ``replay_updates`` replay updates as a loop in the graph (``scan``); each update a forward,
  the hand gradient of :mod:`selfdev_torch.fast.neural` and one Adam(W) update, the devices in
  lockstep. Its arguments are explicit tensors, so a first call on placeholders compiles it in
  the first step (``compile_s``), before Πm has its first pair. Its wrapper (the loop, the
  buffers' allocations) is C++ (:data:`TRAINING_OPTIONS`). Where the motivation has no extra
  variables, the graph first makes the errors and eqs 4-7 too (:mod:`selfdev_torch.fast.observed`).

Both are compiled with ``fullgraph=True`` (a graph break is an error) and ``dynamic=False``:
the shapes are those of the run, fixed from its first step. The fused kernels round differently
from the eager ones (about 1e-7 per operation), so a compiled run is not the eager run bit for
bit (tests/test_fast_compiled.py measures how close, and that the behaviour is the same). The
kernels are kept in inductor's persistent cache (:func:`selfdev_torch.fast.support.cache_dir`).
On CPU, after its first call at a thread count, a graph is called without dynamo (fast/direct.py).
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, NamedTuple

import torch
from torch._higher_order_ops.scan import scan

from selfdev_torch.fast import adam, direct, lanes, observed
from selfdev_torch.fast.cells import forward
from selfdev_torch.fast.neural import Pair, _inputs, _targets, clipped, draws, replays
from selfdev_torch.motivation import Motivation
from selfdev_torch.predictors.base import Devices
from selfdev_torch.predictors.neural import NeuralPredictor, _parts
from selfdev_torch.rng import _mix32_int, draw_bits
from selfdev_torch.types import Tensor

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

# the training graph's wrapper in C++ (inductor's cpp_wrapper): the Python wrapper allocated each
# replay update's buffers (about 50 allocations and views an update) and ran the loop in Python;
# measured for one agent's compiled step 1.25-1.3x faster (two alternating pairs, load 3), the
# same kernels (so the same numbers)
TRAINING_OPTIONS: dict[str, Any] = {"cpp_wrapper": True}


# dynamo keeps a code object's graphs, one per run's shapes and objects and per thread count, up to
# its recompile limit (8), then raises under fullgraph: two thread counts a run made a process's
# fifth compiled run (a sweep's jobs in one process, the slow tests) fail; the accumulated limit
# (256, all of a code object's) as high
RECOMPILE_LIMIT = 1024


def _compile(function: Any, device: torch.device, **options: Any) -> Any:
    """``torch.compile`` of one graph, shapes fixed; on CUDA with CUDA graphs (``reduce-overhead``)."""
    config = torch._dynamo.config
    name = "recompile_limit" if hasattr(config, "recompile_limit") else "cache_size_limit"  # torch < 2.6
    for key in (name, "accumulated_recompile_limit"):
        if hasattr(config, key):
            setattr(config, key, max(getattr(config, key), RECOMPILE_LIMIT))
    if device.type == "cuda":
        return torch.compile(function, fullgraph=True, dynamic=False, mode="reduce-overhead")
    return direct.compiled(function, {**CPU_OPTIONS, **options})  # without dynamo after its first call


def _checked(checked: set[int]) -> contextlib.AbstractContextManager:
    """The stance of a run's graph calls: with dynamo's guards (each input's size, stride, dtype,
    the constants read, the thread count) until the run's graphs have been called once with them
    at the present thread count (``checked``: the thread counts of those calls), then without
    (``skip_guard_eval_unsafe``; only guards that tell cached graphs apart run, and the thread
    count is always checked, so the graph compiled for the present count is the one called, and
    runs of other shapes in the process still get their own). Safe because nothing a guard
    checks changes during a run but the thread count, whose graphs are all compiled in the first
    step (:func:`at_counts`; a count not yet called runs with the guards, so it would compile
    instead of failing): shapes are fixed and the warm-up's tie is a tensor (a test runs a
    compiled run across the warm-up's end and the tuner's thread changes with recompiling an
    error). Measured about 5% faster for one agent."""
    if torch.get_num_threads() not in checked:
        return contextlib.nullcontext()
    return torch.compiler.set_stance(skip_guard_eval_unsafe=True)


def stance(*graphs: Any) -> contextlib.AbstractContextManager:
    """The stance of a step's calls of ``graphs``, set once for them all (:func:`_checked`:
    without the guards once each was called with them; each stance set and reset costs about as
    much as a small op's call, in Python): the graphs' calls themselves set none."""
    return _checked(set.intersection(*(graph.checked for graph in graphs)))


def at_counts(counts: tuple[int, ...], call: Any) -> None:
    """``call()`` at each thread count of ``counts``, the present count restored after: dynamo
    guards the thread count (inductor's kernels are compiled for one), so each count the thread
    tuner may choose is compiled here, in the first step, and none inside the timed steps."""
    present = torch.get_num_threads()
    try:
        for count in counts:
            torch.set_num_threads(count)
            call()
    finally:
        torch.set_num_threads(present)


class CompiledTraining:
    """The learn of Πm, Πs and Πmotiv in a step as one compiled graph (module doc): each pair
    added to its device's statistics (returned, and set as the device's) and replay ring (in
    place), the three online updates (in place), the replay draws, then the ``replay_updates``
    replay updates as a loop in the graph (``scan``: its body is compiled once, not unrolled),
    the devices in lockstep. The loop carries the replaying devices' weights and Adam's moments
    as one tensor ``(3, A, n)`` (:func:`_flat`; the body allocates each output, and a carry of
    54 weight tensors made the allocations its largest cost); they are written back in place at
    the end. With Elman or MLP devices the loop runs in lanes (:mod:`selfdev_torch.fast.lanes`:
    each agent a vector lane; the carry ``(3, A / L, n, L)``, the batches gathered before it).

    Per device it takes (:func:`_device_args`): the pair's standardised input ``x (A, 1, D_in)``
    (the eager forward's), its raw input and target and its ``state``, the statistics' mean and
    ``m2``, the replay ring, the weights and Adam's moments; and for the three devices one
    tensor of the counts the eager learn keeps in Python (:func:`_numbers`).
    """

    def __init__(
        self, predictors: Devices, motivation: Motivation | None = None, counts: tuple[int, ...] = (1,)
    ) -> None:
        self.predictors = predictors
        self.motivation = motivation  # made in the graph (fast/observed.py), where given
        self.hyper = [adam.hyper(p) for p in predictors]  # constants of the graph, read once
        self.updates = [p.replay_updates if replays(p) else 0 for p in predictors]
        # the weights' shapes (the graph reads the weights from its arguments alone: read through
        # p.params too, they would be inputs twice, and a graph apart from the placeholders')
        self.shapes = [[tuple(w.shape) for w in p.params.values()] for p in predictors]
        # on CUDA the loop is unrolled: a graph with a loop is not captured as a CUDA graph
        self.unrolled = predictors.m.device.type == "cuda"
        # Elman or MLP devices: the replay loop's carry and batches in lanes (fast/lanes.py), each
        # agent a vector lane
        self.lanes = lanes.width(predictors.m.agents) if lanes.trains(predictors) else 0
        self.train = _compile(self._train, predictors.m.device, **TRAINING_OPTIONS)
        self.counts = counts  # the thread counts compiled in the first step (at_counts)
        self.checked: set[int] = set()  # threads of its calls with its guards on the run's tensors (_checked)
        # Adam's step counts, one 0-d tensor per weight as torch.optim.Adam keeps them, as views of
        # one tensor (:meth:`_count`): one op advances them (a _foreach_add_ over the 18 measured
        # about 10% of one agent's plain compiled step, ~15 us per 0-d tensor)
        self.steps = torch.zeros(sum(map(len, self.shapes)))
        each = [
            float(1 + updates)
            for updates, shape in zip(self.updates, self.shapes, strict=True)
            for _ in shape
        ]
        self.increments = torch.tensor(each)

    def _train(self, devices: list[dict], numbers: Tensor, factors: Tensor, seen: Any = None) -> tuple:
        """The step's learn of the three devices, made in their tensors: each pair added to the
        statistics and the replay ring, then the updates; returns the statistics after the pairs
        and, with ``seen`` (:func:`observed.observe`'s), the motivation and errors first.
        ``numbers (3 or 4, 5)``: each device's :func:`_numbers`, then the motivation's cursors;
        ``factors (3, 2, 1 + U)``: each device's :func:`adam.step_sizes` (:meth:`_factors`)."""
        outputs = None
        if seen is not None:
            devices, outputs = observed.observe(self.motivation, devices, numbers[3, :3], seen)  # type: ignore[arg-type]
        replayed, stats = {}, []
        longest = max(self.updates)
        for d, (p, args) in enumerate(zip(self.predictors, devices, strict=True)):
            count, slot, kept, salt, _ = numbers[d].unbind()
            stats.append(_recorded(p, args, count, slot))
            target = _targets(p, args["value"][1][:, None], stats[-1][1])
            sizes, roots = factors[d, :, : 1 + self.updates[d]]
            weights = dict(zip(p.params, args["params"], strict=True))
            scale = Moments(args["moments"][0], args["moments"][1], args["std"])  # the inputs', before
            x = _inputs(p, args["value"][0][:, None], scale)  # standardised, as the eager forward's
            grads = clipped(p, forward(p, x, args["state"], weights), target, weights)
            adam.update_(self.hyper[d], args, grads, sizes[0], roots[0])
            if args["memory"] is not None:  # each device's updates as many as the longest's (repeated)
                rows = _rows(p, p.rng._key, salt, kept)
                batches: tuple[Tensor, ...] = (rows.movedim(1, 0),)  # in lanes: the batches (_batches)
                batches = self._batches(p, rows, args["memory"], stats[-1]) if self.lanes else batches
                replayed[d] = [_padded(x, longest) for x in (*batches, sizes[1:], roots[1:])]
        if replayed:
            self._replays(devices, stats, replayed, longest)
        return stats, outputs

    def _replays(self, devices: list[dict[str, Any]], stats: list, replayed: dict, longest: int) -> None:
        """The replay updates of the devices ``replayed``, a loop in the graph (class doc)."""
        index = torch.arange(longest, device=self.predictors.m.device)
        carry = [torch.stack([self._in(_flat(devices[d][key])) for key in MOMENTS]) for d in replayed]
        widths = [c.shape[2] for c in carry]  # (3, A, n), or in lanes (3, A / L, n, L)
        final = _loop(
            lambda c, x: self._replay(devices, stats, list(replayed), widths, c, x),
            torch.cat(carry, 2),
            (index, list(replayed.values())),
            unrolled=self.unrolled,
        )
        for d, moments in zip(replayed, final.split(widths, 2), strict=True):
            for key, flat in zip(MOMENTS, moments, strict=True):
                flat = lanes.agents(flat, self.predictors.m.agents) if self.lanes else flat
                torch._foreach_copy_(devices[d][key], _unflat(flat, self.shapes[d]))

    def _in(self, t: Tensor) -> Tensor:
        """``t (A, ...)`` as the replay loop holds it: in lanes where they apply (a copy)."""
        return lanes.to_lanes(t, self.lanes).contiguous() if self.lanes else t

    def _batches(self, p: NeuralPredictor, rows: Tensor, memory: Tensor, stats: Any) -> tuple[Tensor, ...]:
        """The replay batches at ``rows (A, U, B)`` of the ring, standardised (:func:`draws`), in
        lanes, the updates first: inputs, targets (and states) ``(U, A / L, B, D, L)``. Gathered
        before the loop: gathered in the loop's body, each update's batch to lanes, the training
        graph measured 1.5x slower at 1,024 agents."""
        batches = draws(p, rows, memory, stats)
        parts = [torch.stack(part, 1) for part in list(zip(*batches, strict=True)) if part[0] is not None]
        return tuple(self._in(part).movedim(1, 0).contiguous() for part in parts)

    def _replay(
        self, devices: list, stats: list, active: list[int], widths: list[int], carry: Tensor, x: tuple
    ) -> tuple[Tensor, Tensor]:
        """One replay update of the devices ``active``: ``scan``'s body (pure: new tensors).
        A device with fewer replay updates than the longest keeps its weights past its own."""
        index, per_device = x
        moments = []
        for d, before, (*batch, size, root) in zip(active, carry.split(widths, 2), per_device, strict=True):
            if not self.lanes:  # the update's batch gathered here (in lanes, before the loop)
                batch = draws(self.predictors[d], batch[0][:, None], devices[d]["memory"], stats[d])[0]
            after = self._update(d, batch, before, size, root)
            if self.updates[d] < max(self.updates):
                after = torch.where(index >= self.updates[d], before, after)
            moments.append(after)
        return torch.cat(moments, 2), index.clone()

    def _update(self, d: int, batch: tuple, moments: Tensor, size: Tensor, root: Tensor) -> Tensor:
        """One update of device ``d`` on ``batch``: forward, hand gradient, clip, Adam(W), on
        its weights and moments ``(3, A, n)``; returns the new ones."""
        p = self.predictors[d]
        if not self.lanes:
            weights = dict(zip(p.params, _unflat(moments[0], self.shapes[d]), strict=True))
            inputs, targets, before = batch
            grads = clipped(p, forward(p, inputs, before, weights), targets, weights)
            return adam.update(self.hyper[d], moments, _flat(grads), size, root)
        shapes = [(moments.shape[1], *shape[1:], lanes.LANES) for shape in self.shapes[d]]
        weights = dict(zip(p.params, _unflat(moments[0], shapes, 1), strict=True))
        inputs, targets, *before = batch
        cache = lanes.forward(p, inputs, before[0] if before else None, weights)
        grads = lanes.gradients(p, cache, targets, weights)
        flat = torch.cat([g.reshape(g.shape[0], -1, lanes.LANES) for g in grads], 1)
        return adam.update(self.hyper[d], moments, flat, size, root)

    def warm(self) -> None:
        """Compiles the graph on placeholders of the run's shapes, at each of its thread counts
        (nothing of the run changes)."""
        devices, device = list(map(_placeholders, self.predictors)), self.predictors.m.device
        numbers = torch.ones(len(devices) + bool(self.motivation), 5, dtype=torch.int64, device=device)
        seen = None
        if self.motivation is not None:  # Πmotiv's target made in the graph: None among the inputs
            predicted = [d["value"][1][:, None].clone() for d in devices]
            devices[2]["value"] = (devices[2]["value"][0], None)
            seen = ((self.motivation._keys.clone(), self.motivation._history.clone()), predicted)
            numbers[3] = 0  # cursors within any window
        factors = torch.ones(len(devices), 2, 1 + max(self.updates), device=device)
        at_counts(self.counts, lambda: self.train(devices, numbers, factors, seen))

    def _count(self) -> None:
        """Adam's step counts advanced by the step's updates of each device, in one op on
        :attr:`steps`, whose views they are (a count that is not, as after a checkpoint's load,
        is copied in and replaced by its view first: the same value)."""
        owners = ((p, param) for p in self.predictors for param in p.params.values())
        for i, (p, param) in enumerate(owners):
            state = p.optimizer.state[param]
            if state["step"]._base is not self.steps:
                self.steps[i] = state["step"]
                state["step"] = self.steps[i]
        self.steps.add_(self.increments)

    def _factors(self, steps: list[int]) -> Tensor:
        """Each device's Adam step sizes and roots (:func:`adam.step_sizes`) of its updates after
        its ``steps``, ``(3, 2, 1 + U)`` (a shorter device's padded, read only to its own)."""
        longest = 1 + max(self.updates)
        rows = []
        for hyper, updates, t in zip(self.hyper, self.updates, steps, strict=True):
            sizes = adam.step_sizes(hyper, t, 1 + updates)
            rows.append([row + [row[-1]] * (longest - len(row)) for row in sizes])
        return torch.tensor(rows, device=self.predictors.m.device)

    def __call__(self, pairs: list[Pair], predicted: list[Tensor] | None = None) -> tuple | None:
        """The learn of the step's pairs, one per device (its counts advanced here); with the
        motivation (:attr:`motivation`), the choice's ``predicted`` pairs first (Πmotiv's pair
        without its target): returns ``(Motiv(t+1), ε_s, ε_motiv, ε_m)`` (fast/observed.py)."""
        rows, seen = [_numbers(pair.predictor) for pair in pairs], None
        if self.motivation is not None:
            rows.append([*self.motivation.advance(), 0, 0])
            seen = ((self.motivation._keys, self.motivation._history), predicted)
        numbers = torch.tensor(rows, device=self.predictors.m.device)
        self._count()
        factors = self._factors([row[4] for row in rows[:3]])  # the graph called in the step's stance
        stats, outputs = self.train(list(map(_device_args, pairs)), numbers, factors, seen)
        self.checked.add(torch.get_num_threads())
        if self.unrolled:  # on CUDA: CUDA graphs' outputs are overwritten by the next call
            stats, outputs = torch.utils._pytree.tree_map(torch.clone, (stats, outputs))
        # new tensors, as RunningMoments.add makes: copied into the old ones inside the graph,
        # the compiled step's m2 came out wrong (a quarter of the eager one at the second step)
        for pair, new in zip(pairs, stats, strict=True):
            for moments, (mean, m2, std) in zip(pair.predictor.stats.values(), new, strict=True):
                moments.mean, moments.m2, moments.std = mean, m2, std
        return outputs


def _loop(body: Any, carry: Tensor, xs: Any, unrolled: bool) -> Tensor:
    """``carry`` after ``body(carry, x)`` for each ``x`` of ``xs`` along its first dimension:
    ``scan`` (one body in the graph) or, ``unrolled``, a Python loop (one body per ``x``)."""
    if not unrolled:
        return scan(body, carry, xs)[0]
    index = xs[0]
    for u in range(len(index)):
        carry = body(carry, torch.utils._pytree.tree_map(lambda x, u=u: x[u], xs))[0]
    return carry


class Moments(NamedTuple):
    """A :class:`RunningMoments`' tensors, as the graph computes them."""

    mean: Tensor
    m2: Tensor
    std: Tensor


MOMENTS = ("params", "avgs", "squares")  # a device's weights and Adam's moments, as _device_args names them


def _flat(tensors: list[Tensor]) -> Tensor:
    """Per-agent tensors ``(A, ...)`` as one ``(A, n)``, each agent's values in a row."""
    return torch.cat([t.detach().reshape(t.shape[0], -1) for t in tensors], -1)


def _unflat(flat: Tensor, shapes: list[tuple[int, ...]], axis: int = -1) -> list[Tensor]:
    """:func:`_flat` undone: views of ``flat (A, n)`` of the ``shapes`` ``(A, ...)``; in lanes,
    ``flat (A / L, n, L)`` split on ``axis`` 1 into ``(A / L, ..., L)``."""
    parts = flat.split([math.prod(shape[1:]) // (shape[-1] if axis == 1 else 1) for shape in shapes], axis)
    return [part.view(shape) for part, shape in zip(parts, shapes, strict=True)]


def _padded(x: Tensor, length: int) -> Tensor:
    """``x`` along its first dimension to ``length``, its last entry repeated."""
    return x if len(x) == length else torch.cat([x, x[-1:].expand(length - len(x), *x.shape[1:])])


def _numbers(p: NeuralPredictor) -> list[int]:
    """What the graph needs of device ``p``'s counts this step: the statistics' count after the
    pair, the ring's slot for it and the pairs kept then, the hash of the replay draw's
    counter, Adam's steps before it (:meth:`AgentRNG.bits`' and ``torch.optim.Adam``'s Python
    halves); each advanced here, as the eager learn advances it, but Adam's
    (:meth:`CompiledTraining._count`)."""
    states = [p.optimizer.state[param] for param in p.params.values()]
    if not states[0]:
        for param, state in zip(p.params.values(), states, strict=True):
            state.update(step=torch.tensor(0.0), exp_avg=torch.zeros_like(param))
            state["exp_avg_sq"] = torch.zeros_like(param)
    steps = int(states[0]["step"].item())
    for moments in p.stats.values():
        moments.count += 1
    counter = p.rng._counter
    p.rng._counter += replays(p)
    replay = max(p.replay, 1)
    return [p.stats["y"].count, p.seen % replay, min(p.seen + 1, replay), _mix32_int(counter), steps]


def _device_args(pair: Pair) -> dict:
    """The tensors of ``pair``'s device the graph reads and writes (its ring made on its first pair)."""
    p = pair.predictor
    if p.replay > 0 and p.memory.numel() == 0:
        p.memory = torch.zeros(p.agents, p.replay, _width(p), device=p.device)
    states = [p.optimizer.state[param] for param in p.params.values()]
    # the pair's input as the learn keeps it (its own copy): Πs and Πmotiv learn the same SM(t),
    # and the same tensor twice among the inputs would compile a second graph
    x = p._inputs[-1]
    return {
        "value": (x[:, 0], pair.target),
        "state": pair.before,
        "memory": p.memory if p.replay > 0 else None,
        "moments": [getattr(p.stats[k], name) for k in ("x", "y") for name in ("mean", "m2")],
        "std": p.stats["x"].std if p.inputs == "running" else None,  # read only then
        "params": list(p.params.values()),
        "avgs": [s["exp_avg"] for s in states],
        "squares": [s["exp_avg_sq"] for s in states],
    }


def _width(p: NeuralPredictor) -> int:
    """The features of a row of ``p``'s replay ring: the pair and the state it was seen in."""
    return p.in_dim + p.out_dim + sum(part.shape[-1] for part in _parts(p.initial_state(1)))


def _placeholders(p: NeuralPredictor) -> dict:
    """:func:`_device_args` of the run's shapes, on copies: what :meth:`CompiledTraining.warm` reads."""
    agents = p.agents
    params = [w.detach().clone().requires_grad_(w.requires_grad) for w in p.params.values()]
    return {
        "value": (
            torch.zeros(agents, p.in_dim, device=p.device),
            torch.zeros(agents, p.out_dim, device=p.device),
        ),
        "state": p.initial_state(agents),
        "memory": torch.zeros(agents, p.replay, _width(p), device=p.device) if p.replay > 0 else None,
        "moments": [torch.ones(agents, dim, device=p.device) for dim in (p.in_dim,) * 2 + (p.out_dim,) * 2],
        "std": torch.ones(agents, p.in_dim, device=p.device) if p.inputs == "running" else None,
        "params": params,
        "avgs": [torch.zeros_like(w) for w in params],
        "squares": [torch.zeros_like(w) for w in params],
    }


def _recorded(p: NeuralPredictor, args: dict, count: Tensor, slot: Tensor) -> tuple[Moments, Moments]:
    """The pair of ``args`` added to the statistics of its inputs and targets (returned) and
    written into the replay ring at ``slot`` (:meth:`NeuralPredictor.learn`'s
    ``stats[...].add`` and ``_remember``)."""
    x, target = args["value"]
    if args["memory"] is not None:
        row = torch.cat([x, target, *_parts(args["state"])], dim=-1)
        args["memory"].index_copy_(1, slot.view(1), row[:, None])
    window, floor = p.moments_window, p.std_floor
    moments = args["moments"]
    return _added(moments[:2], x, count, window, floor), _added(moments[2:], target, count, window, floor)


def _added(moments: list[Tensor], value: Tensor, count: Tensor, window: int, floor: float) -> Moments:
    """:meth:`RunningMoments.add` of ``value (A, D)`` to ``(mean, m2)``, ``count`` the values
    after it (a tensor: one graph for every count): the new ``(mean, m2, std)``."""
    mean, m2 = moments
    count = count.to(mean.dtype)
    delta = value - mean
    new_mean = mean + delta / count
    new_m2 = m2 + delta * (value - new_mean)
    if window:  # past the window, Welford's step with 1/count held at 1/window
        rate = 1.0 / window
        late = count > window
        variance = (1.0 - rate) * (m2 / (count - 1) + rate * delta * delta)
        new_mean = torch.where(late, mean + delta * rate, new_mean)
        new_m2 = torch.where(late, variance * count, new_m2)
    return Moments(new_mean, new_m2, torch.sqrt(new_m2 / count).clamp_min(floor))


def _rows(p: NeuralPredictor, key: Tensor, salt: Tensor, kept: Tensor) -> Tensor:
    """The replay's drawn rows ``(A, U, B)``: :meth:`AgentRNG.bits` ``% kept``, in the graph
    (integer hashing: the same numbers as the eager draw)."""
    bits = draw_bits(key, salt, p.replay_updates * p.replay_batch)
    return bits.reshape(p.agents, p.replay_updates, p.replay_batch) % kept
