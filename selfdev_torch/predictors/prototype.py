"""The paper's prototype-based prediction system (section 2.4)."""

from __future__ import annotations

import functools
from typing import Any

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, mean_abs_error
from selfdev_torch.predictors.nearest import nearest
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor


class Prototype(Predictor):
    """A bounded set of ``(SM, target)`` prototypes; predicts by combining the k nearest.

    Section 2.4: "a set of vectors associating a static sensory-motor context SM(t−1) with the
    predicted vector ... New prototypes are regularly learned in order to cover most of the
    sensory-motor space. The prediction is made by combining the results of the k closest
    prototypes." The paper gives no more detail; our choices:

    - every ``every`` steps the pair just seen becomes a new prototype. While the memory has
      room it is added; once ``capacity`` prototypes are stored it replaces, with
      ``replace = "oldest"``, the oldest one (the memory is then the last ``capacity`` pairs),
      or with ``"nearest"`` the stored prototype nearest to it. ``nearest`` keeps the memory
      spread over the visited space, but where the agent repeats one command (at a head limit)
      it overwrites the same prototype every step, so the memory there holds nothing but the
      command just taken and no other command is ever predicted from experience of that place
      (docs/robustness.md);
    - between insertions the nearest prototype's target moves toward the observed one by
      ``rate``;
    - the prediction combines the ``k`` nearest prototypes (Euclidean distance in the
      normalised input space) with inverse-distance weights. With ``ridge = None`` it is their
      weighted mean; otherwise it is a locally weighted linear fit around the query (ridge
      penalty ``ridge`` on the slopes), which "extrapolates the result for unknown regions": a
      command never tried is predicted from the trend of its neighbours, not copied from them.
      Before any prototype is stored every prediction is 0.5, so all candidates tie.

    Stateless: the state is ``None``.
    """

    def __init__(
        self,
        agents: int,
        in_dim: int,
        out_dim: int,
        rng: AgentRNG,
        device: torch.device,
        capacity: int = 1000,
        k: int = 3,
        every: int = 1,
        rate: float = 0.5,
        ridge: float | None = None,
        replace: str = "oldest",
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.capacity = checks.integer("capacity", capacity, 1)
        self.k = checks.integer("k", k, 1)
        self.every = checks.integer("every", every, 1)
        self.rate = checks.number("rate", rate, 0.0, 1.0)
        self.ridge = None if ridge is None else checks.number("ridge", ridge, 0.0, open_low=True)
        self.targets = torch.full((agents, self.capacity, out_dim), 0.5, device=self.device)
        self.replace = checks.choice("replace", replace, ("nearest", "oldest"))
        # the memory as search keys: [x, 1, |x|²] of each slot (|x|² = inf while empty), for
        # the squared distances by one batched matmul (_nearest), laid out as torch.cdist's;
        # the inputs x are a view of them, so one write stores both
        self.keys = torch.zeros(agents, self.capacity, in_dim + 2, device=self.device)
        self.keys[..., in_dim] = 1.0
        self.keys[..., in_dim + 1] = torch.inf
        self.inputs = self.keys[..., :in_dim]
        self.count = 0  # prototypes stored: the same for every agent (one insertion per step)
        self.inserted = 0  # insertions so far; with replace=oldest, the next slot is inserted % capacity
        self.steps = 0

    def _nearest(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Distances and indices of the k nearest prototypes; ``x (A, N, D)`` → ``(A, N, k)``.

        ``torch.cdist`` then ``topk``, bit for bit: beyond 25 points cdist computes
        ``|x|² − 2x·y + |y|²`` by one matmul, made here with the memory's stored keys
        ``[y, 1, |y|²]`` rather than building them again at each search; its square root and
        ``topk`` are :func:`~selfdev_torch.predictors.nearest.nearest`'s one pass.
        """
        k = min(self.k, self.count)
        if x.shape[1] <= CDIST_DIRECT and self.count <= CDIST_DIRECT:  # cdist's own direct sums
            return torch.topk(torch.cdist(x, self.inputs[:, : self.count]), k, dim=-1, largest=False)
        query = torch.cat([x * -2.0, _norm2(x, keepdim=True), _ones(x.shape[:-1], x.device)], dim=-1)
        squared = torch.bmm(query, self.keys[:, : self.count].mT)  # what matmul calls, fewer ops
        return nearest(squared, k)  # topk of squared.clamp_min_(0).sqrt_(), by the native kernel

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        if self.count == 0:
            return torch.full((*x.shape[:2], self.out_dim), 0.5, device=x.device), state
        return self._combine(x, *self._nearest(x)), state

    def _combine(self, x: Tensor, distance: Tensor, index: Tensor) -> Tensor:
        """The prediction at ``x (A, N, D_in)`` from its k nearest prototypes ``(A, N, k)``."""
        return self._mix(x, weights(distance), index)

    def _mix(self, x: Tensor, weight: Tensor, index: Tensor) -> Tensor:
        """:meth:`_combine` given the neighbours' :func:`weights` (one search can serve several
        memories); ``x (A, N, D_in)`` and ``(A, N, k)``, or ``(A, D_in)`` and ``(A, k)``."""
        neighbours = _rows(self.targets, index)  # (A, N, k, D_out)
        if self.ridge is None or index.shape[-1] < 2:
            return (weight * neighbours).sum(-2)
        offsets = _rows(self.inputs, index) - x.unsqueeze(-2)  # (A, N, k, D_in)
        return _local_linear(offsets, neighbours, weight, self.ridge)

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        return self.learn_from(x, target, self.search(x)), state

    def search(self, x: Tensor) -> tuple[Tensor, Tensor] | None:
        """The k nearest prototypes of ``x (A, D_in)``: their :func:`weights` and indices ``(A, k)``;
        None while the memory is empty. Πs and Πmotiv learn on the same input from memories
        holding the same inputs, so one search can serve both (selfdev_torch/fast does so)."""
        if self.count == 0:
            return None
        distance, index = self._nearest(x[:, None])
        return weights(distance[:, 0]), index[:, 0]

    def learn_from(
        self, x: Tensor, target: Tensor, found: tuple[Tensor, Tensor] | None, key: Tensor | None = None
    ) -> Tensor:
        """:meth:`learn` given :meth:`search`'s result on this memory and, if made already, ``x``'s
        :func:`search_key`; returns the error before it."""
        index = None  # the k nearest prototypes of each agent; one search serves both uses
        if found is None:
            prediction = torch.full_like(target, 0.5)
        else:
            weight, index = found
            prediction = self._mix(x, weight, index)
        error = mean_abs_error(prediction, target)
        if self.steps % self.every == 0:
            self._insert(search_key(x) if key is None else key, target, index)
        elif index is not None:
            agent, nearest = torch.arange(x.shape[0], device=x.device), index[:, 0]
            self.targets[agent, nearest] += self.rate * (target - self.targets[agent, nearest])
        self.steps += 1
        return error

    def _insert(self, key: Tensor, target: Tensor, index: Tensor | None) -> None:
        """Stores the pair of :func:`search_key` ``key (A, D_in + 2)`` and ``target (A, D_out)``: in
        the next slot (the same for every agent) while there is room or with ``replace=oldest``,
        else over each agent's nearest prototype (the first of the k nearest, ``index (A, k)``)."""
        if self.count < self.capacity or self.replace == "oldest":
            slot = self.inserted % self.capacity
            self.count = min(self.count + 1, self.capacity)
            rows: tuple[Any, ...] = (slice(None), slot)
        else:  # full, so not empty: the nearest prototype exists
            assert index is not None
            rows = (torch.arange(key.shape[0], device=key.device), index[:, 0])
        self.inserted += 1
        self.keys[rows] = key  # the input too: its first columns
        self.targets[rows] = target

    def state_dict(self) -> dict:
        return {
            "inputs": self.inputs.clone(),
            "targets": self.targets.clone(),
            "count": self.count,
            "inserted": self.inserted,
            "steps": self.steps,
        }

    def load_state_dict(self, state: dict) -> None:
        self.targets = state["targets"].clone()
        self.count, self.inserted, self.steps = state["count"], state["inserted"], state["steps"]
        self.inputs[:] = state["inputs"]
        self.keys[..., -1] = torch.inf
        for slot in range(self.count):  # as stored: one (A, D) row at a time, so bit for bit
            self.keys[:, slot, -1] = _norm2(state["inputs"][:, slot].contiguous())


CDIST_DIRECT = 25  # torch.cdist sums the squared differences up to 25 points a side, else a matmul


def _rows(memory: Tensor, index: Tensor) -> Tensor:
    """``memory[a, index[a, ...]]`` of ``memory (A, C, D)``: ``(*index.shape, D)``, by one gather."""
    if index.dim() == 2:  # (A, k): no flattening
        return memory.gather(1, index[..., None].expand(-1, -1, memory.shape[-1]))
    flat = index.reshape(index.shape[0], -1, 1).expand(-1, -1, memory.shape[-1])
    return memory.gather(1, flat).view(*index.shape, -1)


def weights(distance: Tensor) -> Tensor:
    """The inverse-distance weights of the k nearest prototypes ``(..., k)``, summing to 1, as a
    column ``(..., k, 1)`` (the shape their products with the neighbours' rows take)."""
    weight = torch.reciprocal(distance + 1e-6).unsqueeze(-1)
    return weight / weight.sum(-2, keepdim=True)


def search_key(x: Tensor) -> Tensor:
    """The memory's key ``[x, 1, |x|²]`` of inputs ``x (A, D_in)``: ``(A, D_in + 2)``."""
    return torch.cat([x, _ones(x.shape[:-1], x.device), _norm2(x, keepdim=True)], dim=-1)


@functools.cache
def _ones(shape: tuple[int, ...], device: torch.device) -> Tensor:
    """A column of ones ``(*shape, 1)``, made once per shape: read only."""
    return torch.ones(*shape, 1, device=device)


def _norm2(x: Tensor, keepdim: bool = False) -> Tensor:
    """``|x|²`` over the last dimension, as ``torch.cdist`` computes it."""
    return x.pow(2).sum(-1, keepdim=keepdim)


def _local_linear(offsets: Tensor, targets: Tensor, weight: Tensor, ridge: float) -> Tensor:
    """Weighted ridge fit ``y ≈ b + β·(x_j − x)`` over the neighbours; returns ``b (A, N, D_out)``.

    ``offsets (A, N, k, D_in)`` are the neighbours' inputs minus the query, so the intercept
    ``b`` is the prediction at the query. Only the slopes are penalised: with few or
    clustered neighbours the fit falls back to their weighted mean.
    """
    ones = torch.ones_like(offsets[..., :1])
    design = torch.cat([ones, offsets], dim=-1)  # (A, N, k, 1 + D_in)
    weighted = design * weight
    gram = weighted.transpose(-1, -2) @ design  # (A, N, 1 + D_in, 1 + D_in)
    penalty = torch.full((design.shape[-1],), ridge, device=design.device)
    penalty[0] = 1e-9  # intercept: unpenalised (tiny jitter keeps the system definite)
    gram = gram + torch.diag(penalty)
    rhs = weighted.transpose(-1, -2) @ targets  # (A, N, 1 + D_in, D_out)
    factor, _ = torch.linalg.cholesky_ex(gram)
    return torch.cholesky_solve(rhs, factor)[..., 0, :]
