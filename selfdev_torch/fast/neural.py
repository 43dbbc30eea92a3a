"""The fast step of the neural loop (Elman, GRU, LSTM with ``bptt = 1``; MLP): eager training, no autograd.

Profile of the eager Elman loop (N=25, T=5, default training; cProfile, 60 steps, 2 busy cores):
80-85% of a step is the training (:meth:`NeuralPredictor._replay` alone 79% for 1 agent, 84% for
256), made of 27 optimizer steps a step (3 devices × (1 + 8 replay)), each an autograd backward
pass (16-18%) and ``torch.optim.Adam``'s per-parameter loop (23% for 1 agent); the rollout over
candidates is the rest. So here, per step and for the three devices at once:

- each device's gradient is written by hand (the backward of ``baddbmm``, ``tanh``, the gates'
  products and ``chunk`` as autograd computes it: the same kernels in the same order, so the
  same numbers);
- the three devices' 27 optimizer steps are 9 steps in lockstep, each one Adam(W) update over
  the 18 weight tensors of the three devices with ``torch._foreach_*`` ops, which are
  ``torch.optim.Adam``'s own single-tensor ops looped in C++ (elementwise: agents stay
  independent);
- Πm's learn (eq 12) moves from :meth:`Agent.act` to the end of the step, beside Πs's and
  Πmotiv's: it changes nothing the step reads afterwards.

Everything else (generation, rollout, selection, motivation, standardisation, the replay ring
and its draws) is the predictors' and the agent's own code, and the weights, optimizer moments
and statistics are the predictors' own tensors, updated in place: checkpoints and outputs are
those of the eager run (tests/test_fast_neural.py measures how close).

With ``compile=true`` the choice (generation to selection) and the learn (the errors and the
motivation of eqs 4-7 where it has no extra variables, statistics, ring, updates) run as two
compiled graphs instead (:mod:`selfdev_torch.fast.choice`,
:mod:`selfdev_torch.fast.compiled`), the same arithmetic within float32 rounding.
"""

from __future__ import annotations

import contextlib
import functools
from typing import TYPE_CHECKING, Any

import torch

from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.fast import lanes
from selfdev_torch.fast.cells import Grads, Weights, forward, gradients
from selfdev_torch.predictors.base import detach_state, mean_abs_error, squeeze_state
from selfdev_torch.predictors.neural import (
    MLP,
    SQRT_12,
    NeuralPredictor,
    RunningMoments,
    _from_parts,
    clip_scale,
)
from selfdev_torch.run import Simulation
from selfdev_torch.types import State, Tensor

if TYPE_CHECKING:
    from selfdev_torch.fast.choice import Ahead, CompiledChoice
    from selfdev_torch.fast.compiled import CompiledTraining

Pairs = tuple[Tensor, Tensor, State]  # standardised inputs (A, B, D_in), targets (A, B, D_out), states
Observed = tuple[Tensor, Tensor, Tensor, Tensor | None]  # Motiv(t+1), the errors of Πs, Πmotiv, Πm
Pending = tuple[Tensor, Tensor, State]  # Πm's pair of the step: SM(t-1), M(t), the state before them


class FastNeuralSimulation(Simulation):
    """:class:`Simulation` whose step trains the three neural devices by hand (module doc)."""

    step_kind = "fast"

    def __init__(self, agent: Agent, env: Environment, compiled: bool = False) -> None:
        super().__init__(agent, env)
        self.training: CompiledTraining | None = None
        self.choice: CompiledChoice | None = None
        self.stance: Any = contextlib.nullcontext  # the step's graph calls' (compiled.stance)
        if compiled:  # compile=true: choice and training under torch.compile (fast/choice.py, compiled.py)
            from selfdev_torch.fast import observed
            from selfdev_torch.fast.choice import CompiledChoice
            from selfdev_torch.fast.compiled import CompiledTraining, stance

            self.step_kind, counts = "compiled", threads_of(agent)
            self.most_threads = None if len(counts) > 1 else 1
            self.choice = CompiledChoice(agent, counts)
            motivation = agent.motivation if observed.applies(agent.motivation) else None
            self.training = CompiledTraining(agent.predictors, motivation, counts)
            self.stance = functools.partial(stance, self.choice, self.training)

    def step(self) -> dict[str, Tensor]:
        with torch.no_grad(), self.stance():
            command, expected, pending_m, ahead = self._act()
            row = self._row(command, expected, torch.ones(self.agent.agents, device=self.agent.device))
            self.sensory, self.light = self.env.step(command)
            observed = self._observe(self.sensory, pending_m, ahead)
            self.motiv, self.error_s, self.error_motiv, error_m = observed
        if error_m is not None:
            row["error_m"] = error_m
        return row

    def _act(self) -> tuple[Tensor, Tensor, Pending | None, Ahead | None]:
        """:meth:`Agent.act` without Πm's learn, which is returned as a pair to learn later; with
        ``compile=true``, also the devices' predictions of the step's pairs, made in the choice's
        graph (:data:`selfdev_torch.fast.choice.Ahead`; ``None`` where the choice ran eagerly)."""
        a = self.agent
        command, expected, ahead = (*choose(a), None) if self.choice is None else self.choice()
        pending = None if a.sm_previous is None else (a.sm_previous, command, a.states.m)
        a.sm = torch.cat([command, a.s], dim=-1)
        return a.normalisation.motor_units(command), expected, pending, ahead

    def _observe(self, sensory: Tensor, pending_m: Pending | None, ahead: Ahead | None = None) -> Observed:
        """:meth:`Agent.observe` and Πm's pending learn, the three trained together (:func:`learn`).
        ``ahead``: the pairs' predictions (:meth:`_act`), used where the step's learn is the
        training graph's (it makes the forward the gradient needs itself)."""
        a = self.agent
        pm, ps, pmotiv = a.predictors
        if pending_m is None or self.training is None:  # the eager learn needs each pair's forward
            ahead = None
        m, s, motiv_ahead = [None] * 3 if ahead is None else ahead
        s_next = a.normalisation.sensory(sensory)
        pair_s = Pair(ps, a.sm, s_next, a.states.s, s)
        if pending_m is not None and self.training is not None and self.training.motivation is not None:
            # the errors and the motivation in the training graph (fast/observed.py)
            pair_motiv = Pair(pmotiv, a.sm, None, a.states.motiv, motiv_ahead)  # type: ignore[arg-type]
            pairs = [Pair(pm, *pending_m, m), pair_s, pair_motiv]  # Πmotiv's target made in the graph
            predicted = [pair.predicted() for pair in pairs]
            motiv, error_s, error_motiv, error_m = learn(pairs, self.training, predicted)
            return self._handed(pairs, s_next, motiv), error_s, error_motiv, error_m
        error_s = pair_s.error()
        motiv = a.motivation.update(a.sm, s_next, error_s)
        pair_motiv = Pair(pmotiv, a.sm, motiv, a.states.motiv, motiv_ahead)
        pairs = [pair_s, pair_motiv]
        if pending_m is not None:
            pairs.insert(0, Pair(pm, *pending_m, m))
        error_m = pairs[0].error() if pending_m is not None else None
        error_motiv = pair_motiv.error()
        learn(pairs, self.training)
        return self._handed(pairs, s_next, motiv), error_s, error_motiv, error_m

    def _handed(self, pairs: list[Pair], s_next: Tensor, motiv: Tensor) -> Tensor:
        """The agent's states after the learned ``pairs`` (Πm's where it has one), ``S(t+1)``,
        ``Motiv(t+1)`` and ``SM(t)`` handed on to the next step; returns ``motiv``."""
        a = self.agent
        *pair_m, pair_s, pair_motiv = pairs
        a.states = a.states._replace(s=pair_s.state, motiv=pair_motiv.state)
        if pair_m:
            a.states = a.states._replace(m=pair_m[0].state)
        a.s, a.motiv, a.sm_previous = s_next, motiv, a.sm
        return motiv


def threads_of(agent: Agent) -> tuple[int, ...]:
    """The thread counts a compiled run's graphs are compiled for, in its first step: 1 and the
    run's ``threads`` (the thread tuner's two choices, fast/threads.py) where the choice and the
    training run in lanes, whose kernels split an agent's sums over no threads (all agents bit
    for bit the same at 1 and 2 threads: tests/test_fast_compiled.py); else 1 alone: the GRU's
    and LSTM's scalar ``(A, N, H)`` choice did split them (2 agents at 1 and 2 threads differed
    by 1e-5 within 60 steps)."""
    return tuple(sorted({1, torch.get_num_threads()})) if lanes.applies(agent) else (1,)


def choose(a: Agent) -> tuple[Tensor, Tensor]:
    """:meth:`Agent.choose` after Πm's advance over ``SM(t−1)`` (:meth:`Agent.act`'s)."""
    states = a.states
    if a.sm_previous is not None:
        _, advanced = a.predictors.m.predict(a.sm_previous[:, None], states.m)
        states = states._replace(m=_squeeze(advanced))
    return a.choose(states)


class Pair:
    """One device's pair ``x (A, D_in) → target (A, D_out)`` seen in ``state``, to be learned;
    ``ahead``: the device's prediction of it and its state after it, made already (the
    compiled choice's), else the forward is made here (and kept for the eager learn)."""

    def __init__(
        self, predictor: NeuralPredictor, x: Tensor, target: Tensor, state: State, ahead: tuple | None = None
    ) -> None:
        self.predictor, self.x, self.target, self.before = predictor, x, target, state
        self.params = list(predictor.params.values())
        self.ahead = ahead
        if ahead is None:  # the network on x from the state it was seen in, before any update
            self.cache = forward(predictor, _inputs(predictor, x[:, None]), state)
        after = ahead[1] if ahead is not None else squeeze_state(self.cache[-1])
        self.state = None if isinstance(predictor, MLP) else detach_state(after)

    def refresh(self) -> None:
        """``context: refreshed``: the state handed on, computed again with the updated weights."""
        p = self.predictor
        self.state = detach_state(squeeze_state(forward(p, _inputs(p, self.x[:, None]), self.before)[-1]))

    def predicted(self) -> Tensor:
        """The prediction ``(A, 1, D_out)`` before the update (the eager learn's), warm-up ties included."""
        if self.ahead is not None:
            return self.ahead[0]
        p, y = self.predictor, self.cache[0]
        return (p._tied(y) if p.seen < p.warmup else p._unscale(y)).contiguous()  # as the choice's

    def error(self) -> Tensor:
        """The error of :meth:`predicted` (eq 4's ε for Πs)."""
        return mean_abs_error(self.predicted()[:, 0], self.target)


def learn(pairs: list[Pair], training: CompiledTraining | None = None, predicted: Any = None) -> Any:
    """:meth:`NeuralPredictor.learn` (bptt = 1) of every pair: one update on the pair, then
    ``replay_updates`` on pairs drawn from the ring, the devices' updates made in lockstep;
    with ``training`` (``compile=true``), all of them in its one compiled graph (compiled on
    the first step, which is eager: Πm has no pair yet), and where it makes the motivation,
    that too from the choice's ``predicted`` pairs (returned: the training's)."""
    outputs = None
    for pair in pairs:
        pair.predictor._inputs.append(pair.x[:, None].clone())
        pair.predictor._states.append(pair.before)
    if training is not None and len(pairs) == len(training.predictors):
        outputs = training(pairs, predicted)  # the statistics and the ring too
    else:
        for pair in pairs:
            p = pair.predictor
            p.stats["x"].add(pair.x)
            p.stats["y"].add(pair.target)
        targets = [_targets(pair.predictor, pair.target[:, None]) for pair in pairs]
        for pair in pairs:
            pair.predictor._remember(pair.x, pair.target, pair.before)
        if training is not None:
            training.warm()
        _learn_eager(pairs, targets)
    for pair in pairs:
        pair.predictor.seen += 1
        if pair.predictor.context == "refreshed" and pair.state is not None:
            pair.refresh()
    return outputs


def _learn_eager(pairs: list[Pair], targets: list[Tensor]) -> None:
    """:func:`learn`'s updates as eager ops, bit for bit the eager step's."""
    adam([(pair, clipped(pair.predictor, pair.cache, t)) for pair, t in zip(pairs, targets, strict=True)])
    batches = [draws(p, _rows(p)) if replays(p) else [] for p in (pair.predictor for pair in pairs)]
    for update in range(max(len(b) for b in batches)):
        step = []
        for pair, drawn in zip(pairs, batches, strict=True):
            if update < len(drawn):
                x, target, state = drawn[update]
                cache = forward(pair.predictor, x, state)
                step.append((pair, clipped(pair.predictor, cache, target)))
        adam(step)


def clipped(p: NeuralPredictor, cache: tuple[Any, ...], target: Tensor, w: Weights | None = None) -> Grads:
    """:func:`gradients`, each agent's scaled down to norm ``p.clip`` where longer
    (:meth:`NeuralPredictor._clip`'s ops, in the same order)."""
    grads = gradients(p, cache, target, w)
    if p.clip > 0.0:
        scale = clip_scale(grads, p.clip)
        for g in grads:
            g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return grads


def replays(p: NeuralPredictor) -> bool:
    """Whether ``p`` makes replay updates."""
    return p.replay > 0 and p.replay_updates > 0


def _rows(p: NeuralPredictor) -> Tensor:
    """The rows of the ring :meth:`NeuralPredictor._replay` draws, ``(A, U, B)``, from its stream."""
    kept = min(p.seen + 1, p.replay)
    return p.rng.bits((p.replay_updates, p.replay_batch)) % kept


def draws(p: NeuralPredictor, rows: Tensor, memory: Tensor | None = None, stats: Any = None) -> list[Pairs]:
    """The replay batches of :meth:`NeuralPredictor._replay` at ``rows (A, U, B)`` of the ring
    (``memory``, default ``p.memory``), inputs and targets standardised by ``stats`` (those of
    the inputs and targets, default ``p.stats``'): gathered from the ring and standardised at
    once (the statistics do not change during the replay)."""
    agent = torch.arange(p.agents, device=p.device)[:, None, None]
    batch = (p.memory if memory is None else memory)[agent, rows]  # (A, U, B, F)
    x, target = batch[..., : p.in_dim], batch[..., p.in_dim : p.in_dim + p.out_dim]
    state = _from_parts(batch[..., p.in_dim + p.out_dim :], p.initial_state(1))
    states: list[Any] = [None] * rows.shape[1]
    if isinstance(state, tuple):  # an LSTM's (h, c)
        states = list(zip(*(part.unbind(1) for part in state if isinstance(part, Tensor)), strict=True))
    elif isinstance(state, Tensor):
        states = list(state.unbind(1))
    moments = (p.stats["x"], p.stats["y"]) if stats is None else stats
    x, target = _inputs(p, x, moments[0]), _targets(p, target, moments[1])
    return list(zip(x.unbind(1), target.unbind(1), states, strict=True))


def _inputs(p: NeuralPredictor, x: Tensor, moments: Any = None) -> Tensor:
    """``NeuralPredictor.forward``'s standardisation of ``x (A, ..., D_in)``, any leading shape
    (``moments``: the inputs' statistics, default ``p.stats["x"]``)."""
    if not p.standardise:
        return x
    if p.inputs == "running":
        return _scale(p.stats["x"] if moments is None else moments, x)
    return (x - 0.5) * SQRT_12


def _targets(p: NeuralPredictor, target: Tensor, moments: Any = None) -> Tensor:
    """``NeuralPredictor._step``'s standardisation of ``target (A, ..., D_out)`` (``moments``:
    the targets' statistics, default ``p.stats["y"]``)."""
    if not p.standardise:
        return target
    return _scale(p.stats["y"] if moments is None else moments, target)


def _scale(moments: RunningMoments, value: Tensor) -> Tensor:
    """:meth:`RunningMoments.scale` (the same two ops) for ``value`` of any leading shape."""
    shape = (value.shape[0], *[1] * (value.dim() - 2), value.shape[-1])
    return (value - moments.mean.view(shape)) / moments.std.view(shape)


def adam(step: list[tuple[Pair, Grads]]) -> None:
    """One ``torch.optim.Adam``/``AdamW`` step (its single-tensor arithmetic, ``_single_tensor_adam``)
    of every device in ``step``, as ``_foreach`` ops over the weights of the devices that share
    ``betas`` and ``eps`` at once."""
    groups: dict[tuple, list[tuple[Pair, Grads]]] = {}
    for pair, grads in step:
        group = pair.predictor.optimizer.param_groups[0]
        groups.setdefault((tuple(group["betas"]), group["eps"]), []).append((pair, grads))
    for shared in groups.values():
        _adam(shared)


def _adam(step: list[tuple[Pair, Grads]]) -> None:
    """:func:`adam` for devices of the same ``betas`` and ``eps``."""
    params, grads, avgs, squares, steps, denominators, sizes = [], [], [], [], [], [], []
    for pair, g in step:
        optimizer = pair.predictor.optimizer
        group = optimizer.param_groups[0]
        lr, (beta1, beta2) = group["lr"], group["betas"]
        states = [optimizer.state[param] for param in pair.params]
        if not states[0]:
            for param, state in zip(pair.params, states, strict=True):
                state.update(step=torch.tensor(0.0), exp_avg=torch.zeros_like(param))
                state["exp_avg_sq"] = torch.zeros_like(param)
        count = states[0]["step"].item() + 1  # the same for all of a device's weights
        n = len(states)
        steps += [state["step"] for state in states]
        avgs += [state["exp_avg"] for state in states]
        squares += [state["exp_avg_sq"] for state in states]
        denominators += [(1 - beta2**count) ** 0.5] * n
        sizes += [-(lr / (1 - beta1**count))] * n
        params += pair.params
        grads += g
        if group["weight_decay"] != 0:  # AdamW: decoupled decay first
            torch._foreach_mul_(pair.params, 1 - lr * group["weight_decay"])
    torch._foreach_add_(steps, 1)
    torch._foreach_lerp_(avgs, grads, 1 - beta1)
    torch._foreach_mul_(squares, beta2)
    torch._foreach_addcmul_(squares, grads, grads, 1 - beta2)
    denom = torch._foreach_sqrt(squares)
    torch._foreach_div_(denom, denominators)
    torch._foreach_add_(denom, group["eps"])
    torch._foreach_addcdiv_(params, avgs, denom, sizes)


def _squeeze(state: State) -> State:
    """A single candidate's Elman state ``(A, 1, H)`` as ``(A, H)``."""
    return state[:, 0] if isinstance(state, Tensor) else state
