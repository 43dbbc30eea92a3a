"""``compile=true``: the Elman and MLP devices' predictions in the choice's graph with the agents
axis last, so that inductor's kernels vectorise across agents (fast/choice.py).

In the ``(A, N, H)`` layout the products of :func:`selfdev_torch.predictors.neural.linear` sum
over the last, contiguous axis: a kernel vectorises there (a 6- or 12-wide sum), or, as the
choice's graph was compiled before this, not at all, since its rounding then depended on the
population size. Here the agents are padded with zeros to ``W``, a multiple of :data:`LANES`,
and every tensor is ``(B, ..., L)``: ``B = W / L`` blocks of ``L = LANES`` agents, the agents
of a block last (a block's weights stay in cache while its candidates are rolled out: all
agents last, ``(..., W)``, measured twice as slow at 1,024 agents). Each agent is one lane of
a vector: its sums run over the features in the same order at any population size, and the
padding leaves no agent in a partial vector, so agent i of a population is its run alone bit
for bit (tests/test_fast_compiled.py, 3 and 20 agents).

The same arithmetic as the agent's code (eq 15's rollout, :meth:`Actuation.anticipate`; the
devices' standardisation, warm-up tie and clipping to ``[0, 1]``; eq 11's reward), in another
order of the products' terms, so within float32 rounding of it (tests/test_fast_compiled.py).
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import torch
import torch.nn.functional as F

from selfdev_torch.predictors.neural import MLP, SQRT_12
from selfdev_torch.predictors.recurrent import Elman
from selfdev_torch.reward import Reward
from selfdev_torch.types import Tensor

# the agents are padded to a multiple of this: AVX-512's 16 float lanes (AVX2's 8 divide it)
LANES = 16


def applies(agent: Any) -> bool:
    """Whether the choice's devices and reward have a lanes form: Elman or MLP, eq 11's reward."""
    return trains(agent.predictors) and type(agent.actuation.reward) is Reward


def keep_freed_memory() -> None:
    """glibc's malloc set to keep the memory freed in the process (a no-op without glibc): the
    compiled choice allocates its ~40 buffers (0.1-1.2 MB at 1,024 agents) at every call, and with
    glibc's defaults they were mapped, page-faulted in and returned at each step (~28% of the
    plain 1,024-agent compiled step's perf samples in the kernel's page faults); kept, the step's
    CPU time measured 0.8-0.9x (docs/speed.md). Buffers of 32 MB or more (the replay batches)
    are still mapped, as huge pages (selfdev_torch/__init__.py)."""
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is not None:
        mallopt(-3, 32 << 20)  # M_MMAP_THRESHOLD: glibc's largest, buffers below it from the heap
        mallopt(-1, 2**31 - 1)  # M_TRIM_THRESHOLD: the heap's freed top kept


def width(agents: int) -> int:
    """The lanes of ``agents`` agents: the next multiple of :data:`LANES`."""
    return -(-agents // LANES) * LANES


def to_lanes(t: Tensor, w: int) -> Tensor:
    """``t (A, ...)`` in lanes, ``(w / LANES, ..., LANES)``: zeros past the agents."""
    padded = F.pad(t, (0, 0) * (t.dim() - 1) + (0, w - t.shape[0]))
    return padded.view(w // LANES, LANES, *t.shape[1:]).movedim(1, -1)


def agents(t: Tensor | None, count: int) -> Any:
    """:func:`to_lanes` undone (``None`` as it is), contiguous as the agent's own tensors are
    (a state of other strides would fail a guard at the next call: a recompile)."""
    return None if t is None else t.movedim(-1, 1).flatten(0, 1)[:count].contiguous()


class Packed:
    """What the lanes read, made before the graph as one tensor ``(B, n, L)``: each device's
    weights and statistics, the states, ``S(t)``, ``Motiv(t)`` and ``SM(t−1)``, each agent's a
    lane, zeros past them. In the graph its parts are views (:meth:`unpack`); a transpose made in the
    graph was fused into each kernel's loads, strided across agents (measured 2.6× slower)."""

    def __init__(self, agent: Any) -> None:
        self.count, self.width = agent.agents, width(agent.agents)
        sm = torch.empty(agent.agents, agent.predictors.m.in_dim)  # SM(t-1)'s shape
        self.shapes = [t.shape[1:] for t in self.tensors(agent, sm)]

    @staticmethod
    def tensors(agent: Any, previous: Tensor) -> list[Tensor]:
        """The tensors packed, ``(A, ...)`` each, in :meth:`unpack`'s order."""
        out = []
        for p in agent.predictors:
            out += [*p.params.values(), *(t for key in "xy" for t in (p.stats[key].mean, p.stats[key].std))]
        return out + [s for s in agent.states if s is not None] + [agent.s, agent.motiv, previous]

    def __call__(self, agent: Any, previous: Tensor) -> Tensor:
        tensors = self.tensors(agent, previous)
        if self.count == 1:  # the same tensor in one flattening and one pad: ~60 us, not ~130 (CPU time)
            return F.pad(torch._utils._flatten_dense_tensors(tensors).view(1, -1, 1), (0, LANES - 1))
        flat = torch.cat([t.reshape(self.count, -1) for t in tensors], 1)
        return to_lanes(flat, self.width).contiguous()  # (B, n, LANES)

    def unpack(self, packed: Tensor, agent: Any, tied: Any) -> tuple[list[Lane], list, list[Tensor]]:
        """The devices in lanes, their states (``None`` for an MLP) and ``S(t)``, ``Motiv(t)``,
        ``SM(t−1)``, as views of ``packed``."""
        sizes = [math.prod(shape) for shape in self.shapes]
        blocks = packed.shape[0]
        parts = iter(
            p.view(blocks, *shape, LANES)
            for p, shape in zip(packed.split(sizes, 1), self.shapes, strict=True)
        )
        devices = []
        for device in tied:
            weights = {name: next(parts) for name in device.predictor.params}
            stats = {key: (next(parts), next(parts)) for key in "xy"}
            devices.append(Lane(device, weights, stats))
        states = [None if s is None else next(parts) for s in agent.states]
        return devices, states, list(parts)


def _linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """:func:`linear` in lanes: ``x (B, N, D_in, L)``, ``weight (B, D_out, D_in, L)``, ``bias (B, D_out, L)``
    → ``(B, N, D_out, L)``."""
    return bias[:, None] + (x[:, :, None] * weight[:, None]).sum(3)


def _tanh(x: Tensor) -> Tensor:
    """``tanh x = 2 / (1 + e^{−2x}) − 1``, within 1.8e-7 of float64's tanh (measured over
    [−50, 50]; ``torch.tanh`` 3e-8; ``e^{−2x}`` overflows to ``inf`` below −44, giving −1).
    inductor calls Sleef's ``tanhf`` (u10) per vector, ~27% of the plain 1,024-agent compiled
    step; this costs 0.4x of it (docs/speed.md). One ``exp`` read once, so that inductor keeps
    the whole expression, a heavy op, realized where it is reused (its ``should_realize_on_reuse``);
    the ``|x|``, ``copysign`` form's ``exp`` read twice was realized alone and the rest recomputed
    in each reader (the choice measured 1.7x slower)."""
    return 2.0 / (1.0 + torch.exp(-2.0 * x)) - 1.0


class Lane:
    """A device of the choice (:class:`selfdev_torch.fast.choice.Tied`) in lanes: its weights and
    statistics as ``(B, ..., L)``, its :meth:`Tied.predict` on ``x (B, N, D_in, L)``."""

    def __init__(
        self, tied: Any, weights: dict[str, Tensor], stats: dict[str, tuple[Tensor, Tensor]]
    ) -> None:
        self.predictor, self.w, self.stats = tied.predictor, weights, stats
        self.tie = torch.where(tied.unseen, 0.5, stats["y"][0])  # the warm-up's tie (O, W)
        self.tied = tied.tied

    def predict(self, x: Tensor, state: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """``x (B, N, D_in, L)``, a state ``(B, H, L)`` or ``(B, N, H, L)`` → the prediction
        ``(B, N, D_out, L)`` (the warm-up's tie where tied) and the new state."""
        p, w = self.predictor, self.w
        if p.standardise and p.inputs == "running":
            x = (x - self.stats["x"][0][:, None]) / self.stats["x"][1][:, None]
        elif p.standardise:
            x = (x - 0.5) * SQRT_12
        h0 = None if state is None else state if state.dim() == 4 else state[:, None]
        y, *cache = forward(p, x, h0, w, _tanh)  # the rollout's tanh: the cheaper one
        state = cache[-1] if isinstance(p, Elman) else None  # the new hidden state
        if p.standardise:
            y = y * self.stats["y"][1][:, None] + self.stats["y"][0][:, None]
        return torch.where(self.tied, self.tie[:, None], y), state


def anticipate(  # noqa: PLR0913 (Actuation.anticipate's arguments, and the actuation's two)
    commands: Tensor,
    sensory: Tensor,
    motiv: Tensor,
    devices: list[Lane],
    states: list,
    reward: Reward,
    horizon: int,
) -> Tensor:
    """:meth:`Actuation.anticipate` (eq 15) of ``commands (A, N, 2)`` in lanes: ``(A, N)``;
    ``sensory (4, W)``, ``motiv (6, W)`` and ``states`` in lanes; ``reward``, ``horizon``: the
    actuation's."""
    count, w = commands.shape[0], sensory.shape[0] * LANES
    x = to_lanes(commands, w)  # (B, N, 2, L)
    x = torch.cat([x, sensory[:, None].expand(-1, x.shape[1], -1, -1)], 2)
    previous = motiv[:, None]
    alpha, inc = reward.alpha[:, None], reward.use_inc[:, None]
    (m, s, motiv_device), (state_m, state_s, state_motiv) = devices, states
    total = torch.zeros(x.shape[:2] + x.shape[3:], device=x.device)
    for _ in range(horizon):
        s_hat, state_s = s.predict(x, state_s)
        m_hat, state_m = m.predict(x, state_m)
        motiv_hat, state_motiv = motiv_device.predict(x, state_motiv)
        s_hat, m_hat, motiv_hat = (y.clamp(0.0, 1.0) for y in (s_hat, m_hat, motiv_hat))
        total = total + (torch.where(inc, (motiv_hat - previous).clamp(min=0.0), motiv_hat) * alpha).sum(2)
        previous = motiv_hat
        x = torch.cat([m_hat, s_hat], 2)
    return agents(total, count)


def ahead(device: Lane, x: Tensor, state: Tensor | None) -> tuple[Tensor, Tensor | None]:
    """``device``'s prediction of one pair ``x (B, D_in, L)`` from ``state (B, H, L)``, as
    :meth:`Tied.predict` makes it, and the state after it, in lanes: ``(B, 1, D_out, L)`` and
    ``(B, H, L)``."""
    y, after = device.predict(x[:, None], state)
    return y, None if after is None else after[:, 0]


# ---- the training's replay updates in lanes (fast/compiled.py's loop) ----


def trains(predictors: Any) -> bool:
    """Whether the training's replay updates have a lanes form: Elman or MLP devices."""
    return {type(p) for p in predictors} <= {Elman, MLP}


def forward(
    p: Any, x: Tensor, state: Tensor | None, w: dict[str, Tensor], tanh: Any = torch.tanh
) -> tuple[Tensor, ...]:
    """:func:`selfdev_torch.fast.cells.forward` in lanes: ``x (B, N, D_in, L)``, the state
    ``(B, N, H, L)`` (an MLP's ``None``), the weights ``(B, ..., L)``; ``(y, inputs, ...)``.
    ``tanh``: the choice's is :func:`_tanh`, the training's ``torch.tanh`` (tanh_backward's)."""
    if isinstance(p, Elman):
        assert state is not None
        pre = _linear(x, w["weight_ih"], w["bias_ih"]) + _linear(state, w["weight_hh"], w["bias_hh"])
        h = tanh(pre)
        return _linear(h, w["weight_out"], w["bias_out"]), x, state, h
    activations = [x]
    for i in range(p.layers):
        activations.append(tanh(_linear(activations[-1], w[f"weight_{i}"], w[f"bias_{i}"])))
    return _linear(activations[-1], w["weight_out"], w["bias_out"]), *activations


def gradients(p: Any, cache: tuple[Tensor, ...], target: Tensor, w: dict[str, Tensor]) -> list[Tensor]:
    """:func:`selfdev_torch.fast.cells.gradients` (``½·mean((y − target)²)``'s, by hand) in
    lanes, each agent's clipped to norm ``p.clip`` as :func:`selfdev_torch.fast.neural.clipped`
    does: ``(B, ..., L)`` per weight, in ``p.params``' order."""
    y = cache[0]
    dy = (y - target) * (1.0 / (y.shape[1] * y.shape[2]))
    grads = {"weight_out": _weight(cache[-1], dy), "bias_out": dy.sum(1)}
    delta = _back(dy, w["weight_out"])
    if isinstance(p, Elman):
        _, x, h0, h = cache
        delta = torch.ops.aten.tanh_backward(delta, h)
        grads.update(weight_ih=_weight(x, delta), weight_hh=_weight(h0, delta))
        grads.update(bias_ih=delta.sum(1), bias_hh=delta.sum(1))
    else:
        for i in reversed(range(p.layers)):
            delta = torch.ops.aten.tanh_backward(delta, cache[i + 2])
            grads[f"weight_{i}"], grads[f"bias_{i}"] = _weight(cache[i + 1], delta), delta.sum(1)
            if i > 0:
                delta = _back(delta, w[f"weight_{i}"])
    out = [grads[name] for name in w]
    if p.clip > 0.0:  # neural.clip_scale's, per lane
        squares = sum(g.flatten(1, -2).square().sum(1) for g in out)
        scale = (p.clip / (squares.sqrt() + 1e-12)).clamp_max(1.0)  # type: ignore[union-attr]
        out = [g * scale.view(scale.shape[0], *[1] * (g.dim() - 2), LANES) for g in out]
    return out


def _weight(x: Tensor, delta: Tensor) -> Tensor:
    """``∂W`` of :func:`_linear` for ``delta (B, N, D_out, L)``: ``(B, D_out, D_in, L)``."""
    return (delta[:, :, :, None] * x[:, :, None]).sum(1)


def _back(delta: Tensor, weight: Tensor) -> Tensor:
    """``∂x`` of :func:`_linear`: ``delta (B, N, D_out, L)`` through ``weight (B, D_out, D_in, L)``."""
    return (delta[:, :, :, None] * weight[:, None]).sum(2)
