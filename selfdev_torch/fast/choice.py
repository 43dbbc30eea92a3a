"""``compile=true``: the neural step's choice of ``M(t)`` as one compiled graph.

:meth:`Agent.choose` (generate, clip to reach, anticipate over candidates × horizon, evaluate,
select: eq 15 and section 2.5) and Πm's advance over ``SM(t−1)`` before it, traced from the
agent's own code, so the graph is :meth:`Actuation.act` itself. What changes from step to step
in Python becomes tensors, so one graph serves the run: the devices' warm-up ties (from the
pairs each has seen), whether there is an ``SM(t−1)`` to advance over, and the actuation
stream's draws, made in the graph from its key and the hashes of its counters
(:func:`selfdev_torch.rng.draw_bits`: the numbers :meth:`AgentRNG.uniform` gives). After the
choice, the graph also makes each device's prediction of the pair it learns at the end of the
step, before its update (:data:`Ahead`; their errors are eq 4's ε and the rows' errors):
Πm's of ``M(t)`` is its advance over ``SM(t−1)``, Πs's and Πmotiv's read ``SM(t)``, and the
weights and statistics they read change only in the learn. The warm-up's mirrored moves (one
candidate) run eagerly. With Elman or MLP devices every device prediction is made with the
agents axis last, vectorised across agents (:mod:`selfdev_torch.fast.lanes`; the rollout there is
:meth:`Actuation.anticipate`'s arithmetic); with GRU or LSTM devices it is the agent's code,
compiled without SIMD (:data:`SCALAR`). Compiled as :mod:`selfdev_torch.fast.compiled`'s
graphs are (``fullgraph``, shapes fixed, called without dynamo after the first call on CPU).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import torch
from torch.utils._pytree import tree_map

from selfdev_torch.actuation import GridCandidates, RandomCandidates
from selfdev_torch.agent import Agent
from selfdev_torch.fast import lanes
from selfdev_torch.fast.compiled import _compile, at_counts
from selfdev_torch.fast.neural import choose
from selfdev_torch.predictors.base import Devices, squeeze_state
from selfdev_torch.predictors.neural import NeuralPredictor
from selfdev_torch.rng import _MASK32, _mix32, draw_bits, to_uniform
from selfdev_torch.types import State, Tensor

# the traced choice's kernels (GRU, LSTM) unvectorised: vectorised in the (A, N, H) layout, their
# rounding depended on the population size
# (agent 1 of 3 got a reward 1 ulp from its run alone's, at step 25 of the test); one agent's
# compiled step measured as fast either way (549 and 550 against 538 and 436 steps/s)
# (its wrapper in C++, as the training graph's, measured 0.88x in one process beside main's code)
SCALAR = {"cpp.simdlen": 1}
# each device's prediction of its pair of the step before its update (A, 1, D_out) and its
# state after it (A, H): Πm's of M(t) from SM(t-1) (its advance), Πs's and Πmotiv's from SM(t)
Ahead = list[tuple[Tensor, State]]


class Tied:
    """A neural device as the rollout reads it: :meth:`NeuralPredictor.predict` with the warm-up's
    tie (the mean target seen, 0.5 before any) chosen by the tensor ``seen`` (the pairs it has
    learned), not by Python (a graph for each would be compiled)."""

    def __init__(self, predictor: NeuralPredictor, seen: Tensor) -> None:
        self.predictor = predictor
        self.tied, self.unseen = seen < predictor.warmup, seen == 0

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        p = self.predictor
        y, state = p.forward(x, state)
        tie = torch.where(self.unseen, 0.5, p.stats["y"].mean)[:, None]
        return torch.where(self.tied, tie, p._unscale(y)), state


class Salted:
    """:meth:`AgentRNG.uniform` in the graph: draw ``i`` of the step is that of counter
    ``counter + i`` of the stream ``key``, the same numbers."""

    def __init__(self, key: Tensor, counter: Tensor) -> None:
        self.key, self.counter, self.drawn = key, counter, 0
        self.device = key.device

    def uniform(self, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0) -> Tensor:
        salt = _mix32((self.counter + self.drawn) & _MASK32)
        self.drawn += 1
        bits = draw_bits(self.key, salt, math.prod(shape))
        return to_uniform(bits.reshape(self.key.shape[0], *shape), low, high)


def draws(agent: Agent) -> int:
    """The actuation stream's draws in a choice: random candidates, the lottery, epsilon's."""
    actuation = agent.actuation
    return (type(actuation.generator) is RandomCandidates) + 1 + (actuation.epsilon > 0.0)


class CompiledChoice:
    """Πm's advance and :meth:`Agent.choose` as one graph (module doc); returns the normalised
    ``M(t)`` and its ``R``, as :meth:`Agent.choose` does."""

    def __init__(self, agent: Agent, counts: tuple[int, ...] = (1,)) -> None:
        self.agent, self.draws, self.counts = agent, draws(agent), counts
        generator = agent.actuation.generator
        if isinstance(generator, GridCandidates):  # moved once, here: the graph then reads it
            generator.grid = generator.grid.to(agent.device)
        # Elman or MLP devices: their predictions with the agents last, vectorised (fast/lanes.py)
        self.packed = lanes.Packed(agent) if lanes.applies(agent) else None
        if self.packed is not None:
            lanes.keep_freed_memory()
        self.compiled = _compile(self._choose, agent.device, **({} if self.packed else SCALAR))
        self.checked: set[int] = set()  # the threads of its calls with its guards (compiled._checked, stance)

    def __call__(self) -> tuple[Tensor, Tensor, Ahead | None]:
        a = self.agent
        if a._undo() is not None:  # a mirrored move: one candidate, eagerly
            return (*choose(a), None)
        first = a.sm_previous is None
        previous = a.sm if first else a.sm_previous  # read only when there is one
        seen = torch.tensor([p.seen for p in a.predictors] + [a.rng._counter, first], device=a.device)
        a.rng._counter += self.draws
        with warnings.catch_warnings():  # in the step's stance (compiled.stance)
            # clip_to_reach's cached mask is traced as a plain function: the same tensor
            warnings.filterwarnings("ignore", "Dynamo detected a call to a `functools.lru_cache`")
            packed = None if self.packed is None else self.packed(a, previous)  # type: ignore[arg-type]
            args = (a.s, a.motiv, previous, seen, tuple(a.states), a.rng._key, packed)
            if not self.checked:  # the first step: compiled at the other thread counts too (a pure graph)
                at_counts(self.counts, lambda: self.compiled(*args))
                self.checked.update(self.counts)
            chosen = self.compiled(*args)
        self.checked.add(torch.get_num_threads())
        if a.device.type == "cuda":  # CUDA graphs' outputs are overwritten by the next call
            chosen = tree_map(torch.clone, chosen)
        return chosen

    def _choose(
        self,
        s: Tensor,
        motiv: Tensor,
        previous: Tensor,
        seen: Tensor,
        states: tuple,
        key: Tensor,
        packed: Any,
    ) -> tuple[Tensor, Tensor, Ahead]:
        """The traced choice; ``seen``: each device's pairs, the stream's counter, whether this is
        the first step (no ``SM(t−1)``: Πm's state is not advanced). Also returns each device's
        prediction of the step's pair and its state after it (:data:`Ahead`). ``packed``:
        :class:`lanes.Packed`'s tensor, where the lanes apply."""
        a = self.agent
        devices = Devices(*(Tied(p, seen[d]) for d, p in enumerate(a.predictors)))
        if packed is not None:
            return self._choose_lanes(s, seen, key, devices, packed)
        predicted_m, advanced = devices.m.predict(previous[:, None], states[0])
        state_m = states[0]
        if state_m is not None:
            keep = seen[4] > 0  # the first step: no SM(t-1) to advance over
            state_m = tree_map(lambda new, old: torch.where(keep, old, new), squeeze_state(advanced), state_m)
        bounds = a.normalisation.reach(s) if a.actuation.reachable else None
        states = Devices(state_m, *states[1:])
        command, expected = a.actuation.act(s, motiv, devices, states, Salted(key, seen[3]), bounds)  # type: ignore[arg-type]
        sm = torch.cat([command, s], dim=-1)[:, None]  # SM(t), the pair Πs and Πmotiv learn next
        ahead = [(predicted_m, state_m)]
        for device, state in zip(devices[1:], states[1:], strict=True):
            predicted, after = device.predict(sm, state)
            ahead.append((predicted, squeeze_state(after)))
        return command, expected, ahead

    def _choose_lanes(
        self, s: Tensor, seen: Tensor, key: Tensor, tied: Any, packed: Tensor
    ) -> tuple[Tensor, Tensor, Ahead]:
        """:meth:`_choose` with the devices' predictions in lanes (fast/lanes.py), from ``packed``
        (:class:`lanes.Packed`)."""
        a, count = self.agent, self.agent.agents
        assert self.packed is not None
        devices, states, (s_lanes, motiv, previous) = self.packed.unpack(packed, a, tied)
        predicted_m, state_m = lanes.ahead(devices[0], previous, states[0])
        if state_m is not None:
            state_m = torch.where(seen[4] > 0, states[0], state_m)  # the first step: no SM(t-1)
        bounds = a.normalisation.reach(s) if a.actuation.reachable else None
        states = [state_m, *states[1:]]
        actuation, rng = a.actuation, Salted(key, seen[3])  # Actuation.act, the rollout in lanes:
        commands, copies = actuation.within_reach(actuation.generator.generate(count, rng), bounds)  # type: ignore[arg-type]
        returns = lanes.anticipate(
            commands, s_lanes, motiv, devices, states, actuation.reward, actuation.horizon
        )
        choice = actuation.select(returns, rng, copies)
        agent = torch.arange(count, device=s.device)
        command, expected = commands[agent, choice], returns[agent, choice]
        sm = torch.cat([lanes.to_lanes(command, self.packed.width), s_lanes], 1)  # SM(t), learned next
        ahead = [(predicted_m, state_m)]
        ahead += [lanes.ahead(lane, sm, state) for lane, state in zip(devices[1:], states[1:], strict=True)]
        return command, expected, [(lanes.agents(y, count), lanes.agents(after, count)) for y, after in ahead]
