"""Motivational variables beyond the paper: the curiosity lineage (docs/curiosity.md).

Each is an optional variable of Motiv, appended after the paper's six when named in
``motivation.extra`` (:data:`EXTRA`), and rewarded through ``reward.alpha`` /
``reward.functions`` like the six. All lie in ``[0, 1]``, the range Πmotiv's predictions are
clipped to.

- ``learning_progress``: Intelligent Adaptive Curiosity (Oudeyer, Kaplan & Hafner 2007, "Intrinsic
  motivation systems for autonomous mental development", IEEE TEC 11(2)): the decrease of Πs's
  mean error in the region of SM(t−1), regions split as their exemplars accumulate.
- ``novelty``: Πs's prediction error itself, the signal behind ICM (Pathak et al. 2017) and RND
  (Burda et al. 2019).
- ``disagreement``: the spread of an ensemble Πs's members (Pathak, Gandhi & Gupta 2019).
"""

from __future__ import annotations

import torch

from selfdev_torch import checks
from selfdev_torch.types import DIM_S, DIM_SM, Tensor

EXTRA = ("learning_progress", "novelty", "disagreement")


def novelty(error: Tensor) -> Tensor:
    """``novelty(t) = ε(SM(t−1), S(t))``, Πs's error clipped to ``[0, 1]``; ``(A,)`` → ``(A,)``.

    The prediction-error reward of ICM and RND; maximised with ``r_max`` (eq 9) it seeks what Πs
    predicts worst, learnable or not.
    """
    return torch.clamp(error, 0.0, 1.0)


def disagreement(spread: Tensor) -> Tensor:
    """``disagreement(t)``: the members' spread (std, mean over ``S``) clipped to ``[0, 1]``.

    Pathak, Gandhi & Gupta 2019, "Self-supervised exploration via disagreement": the variance of an
    ensemble's predictions stands for the error without needing the outcome; here it is the
    spread an ensemble Πs reports for the SM(t−1) it has just learned from.
    """
    return torch.clamp(spread, 0.0, 1.0)


def progress(errors: Tensor, count: Tensor, window: int, delay: int) -> Tensor:
    """IAC's learning progress of one region per agent, mapped to ``[0, 1]``.

    ``errors (A, C)``: the region's exemplar errors, newest first; ``count (A,)`` how many are
    held. With ``<e>_k`` the mean of the ``window`` errors ending ``k`` exemplars ago,
    ``LP = <e>_delay − <e>_0`` (Oudeyer, Kaplan & Hafner 2007: the decrease
    of the mean error between two sliding windows ``delay`` exemplars apart). Errors lie in
    ``[0, 1]`` so ``LP ∈ [−1, 1]``; the variable is ``(1 + LP) / 2`` (0.5: no progress; an
    affine map, so maximising it maximises LP). A region holding fewer than
    ``window + delay`` exemplars has no estimate yet: 0.5.
    """
    recent = errors[:, :window].mean(-1)
    earlier = errors[:, delay : delay + window].mean(-1)
    lp = torch.where(count >= window + delay, earlier - recent, torch.zeros_like(recent))
    return 0.5 * (1.0 + lp)


def best_split(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The 2007 paper's splitting rule (criterion C2) for a full region per agent.

    ``x (A, C, D)`` the exemplars' inputs SM, ``y (A, C, DIM_S)`` their outcomes S. The cut is
    the dimension and value that minimise ``|S1| σ²(S1) + |S2| σ²(S2)``, the outcomes' variances
    in the two halves weighted by their sizes (the sum of squared deviations, computed for every
    cut at once from prefix sums over the exemplars sorted along each dimension); cuts lie halfway
    between distinct neighbouring values. Returns the dimension ``(A,)``, the cut ``(A,)`` and
    whether a cut exists ``(A,)`` (not when every exemplar has the same input).
    """
    agents, c, d = x.shape
    xs, order = x.sort(dim=1)  # (A, C, D)
    ys = torch.gather(
        y[:, :, None, :].expand(-1, -1, d, -1), 1, order[..., None].expand(-1, -1, -1, y.shape[-1])
    )
    total, squares = ys.sum(1), (ys**2).sum(1)  # (A, D, DIM_S)
    left = ys.cumsum(1)[:, :-1]  # (A, C-1, D, DIM_S): the first k+1 exemplars
    left_sq = (ys**2).cumsum(1)[:, :-1]
    n_left = torch.arange(1, c, device=x.device, dtype=x.dtype)[None, :, None, None]
    sse_left = left_sq - left**2 / n_left
    sse_right = (squares[:, None] - left_sq) - (total[:, None] - left) ** 2 / (c - n_left)
    cost = (sse_left + sse_right).sum(-1)  # (A, C-1, D)
    distinct = xs[:, 1:] > xs[:, :-1]
    cost = torch.where(distinct, cost, torch.full_like(cost, torch.inf)).reshape(agents, -1)
    best = cost.argmin(-1)
    k, dim = best // d, best % d
    agent = torch.arange(agents, device=x.device)
    cut = 0.5 * (xs[agent, k, dim] + xs[agent, k + 1, dim])
    return dim, cut, torch.isfinite(cost[agent, best])


class LearningProgress:
    """IAC's regions and learning progress per agent, in a fixed-capacity layout.

    Each agent holds up to ``regions`` boxes of the normalised SM space, the first one the whole
    space, each with up to ``split_threshold`` exemplars ``(SM(t−1), S(t), ε, t)``. An exemplar
    joins the box holding its SM(t−1); when a box holds ``split_threshold`` exemplars it is
    split in two by :func:`best_split` (criterion C1 of the 2007 paper) and each half keeps its
    exemplars, in order. Once ``regions`` boxes exist a full box forgets its oldest exemplar
    instead. The value is :func:`progress` of the box the new exemplar joined.

    Tensors ``(A, R, C, ...)`` with a count per box: agents share nothing, no loop over agents.

    Args:
        regions: R, the most boxes per agent.
        split_threshold: C, the exemplars at which a box splits (the 2007 paper: C1 = 250).
        window: the exemplars averaged in each sliding window (θ).
        delay: the exemplars between the two windows (τ); ``window + delay <= split_threshold``.
    """

    def __init__(self, regions: int = 16, split_threshold: int = 100, window: int = 20, delay: int = 20):
        self.regions = checks.integer("regions", regions, 1)
        self.capacity = checks.integer("split_threshold", split_threshold, 2)
        self.window = checks.integer("window", window, 1)
        self.delay = checks.integer("delay", delay, 1)
        if self.window + self.delay > self.capacity:
            message = (
                f"window + delay must be at most split_threshold ({self.capacity}), got {window} + {delay}"
            )
            raise checks.ConfigError("window", message)

    def reset(self, agents: int, device: torch.device) -> None:
        r, c = self.regions, self.capacity
        self.low = torch.full((agents, r, DIM_SM), -torch.inf, device=device)
        self.high = torch.full((agents, r, DIM_SM), torch.inf, device=device)
        self.active = torch.zeros(agents, r, dtype=torch.bool, device=device)
        self.active[:, 0] = True
        self.x = torch.zeros(agents, r, c, DIM_SM, device=device)
        self.y = torch.zeros(agents, r, c, DIM_S, device=device)
        self.error = torch.zeros(agents, r, c, device=device)
        self.stamp = torch.full((agents, r, c), -1, dtype=torch.int64, device=device)  # -1: empty
        self.count = torch.zeros(agents, r, dtype=torch.int64, device=device)  # exemplars ever added
        self.t = 0

    def region(self, x: Tensor) -> Tensor:
        """The box holding ``x (A, 6)``, ``(A,)``."""
        inside = ((x[:, None] >= self.low) & (x[:, None] < self.high)).all(-1) & self.active
        return inside.to(torch.int8).argmax(-1)

    def update(self, sm_previous: Tensor, sensory: Tensor, error: Tensor) -> Tensor:
        """Adds the exemplar ``(SM(t−1), S(t), ε)``, splits a full box; returns ``(A,)`` in [0, 1]."""
        agent = torch.arange(sm_previous.shape[0], device=sm_previous.device)
        box = self.region(sm_previous)
        slot = self.count[agent, box] % self.capacity
        self.x[agent, box, slot] = sm_previous
        self.y[agent, box, slot] = sensory
        self.error[agent, box, slot] = torch.clamp(error, 0.0, 1.0)
        self.stamp[agent, box, slot] = self.t
        self.count[agent, box] += 1
        self.t += 1
        full = (self.count[agent, box] == self.capacity) & ~self.active.all(-1)
        if bool(full.any()):  # at most once per split_threshold steps per agent
            self._split(agent, box, full)
            box = self.region(sm_previous)
        return progress(self._newest_first(agent, box), self._held(agent, box), self.window, self.delay)

    def _held(self, agent: Tensor, box: Tensor) -> Tensor:
        return torch.clamp(self.count[agent, box], max=self.capacity)

    def _newest_first(self, agent: Tensor, box: Tensor) -> Tensor:
        order = self.stamp[agent, box].argsort(dim=-1, descending=True, stable=True)
        return torch.gather(self.error[agent, box], 1, order)

    def _split(self, agent: Tensor, box: Tensor, full: Tensor) -> None:
        """Box ``box`` of the agents where ``full`` becomes its lower half along the cut; the upper
        half takes the first free box. Each half keeps its exemplars, oldest first from slot 0."""
        dim, cut, possible = best_split(self.x[agent, box], self.y[agent, box])
        split = full & possible
        new = torch.where(split, (~self.active).to(torch.int8).argmax(-1), box)  # box itself: no-op
        upper = self.x[agent, box, :, dim] >= cut[:, None]  # (A, C)
        self._move(agent, box, new, upper, split)  # reads box before the next line rewrites it
        self._move(agent, box, box, ~upper, split)
        low, high = self.low[agent, box].clone(), self.high[agent, box].clone()
        upper_low, lower_high = low.clone(), high.clone()
        upper_low[agent, dim], lower_high[agent, dim] = cut, cut
        where = split[:, None]
        self.low[agent, new] = torch.where(where, upper_low, self.low[agent, new])
        self.high[agent, new] = torch.where(where, high, self.high[agent, new])
        self.high[agent, box] = torch.where(where, lower_high, self.high[agent, box])
        self.active[agent, new] |= split

    def _move(self, agent: Tensor, source: Tensor, target: Tensor, keep: Tensor, split: Tensor) -> None:
        """Box ``target`` takes the exemplars of ``source`` marked ``keep (A, C)``, in time order
        from slot 0, where ``split``."""
        stamp = self.stamp[agent, source]
        order = torch.where(keep, stamp, torch.iinfo(torch.int64).max).argsort(dim=-1, stable=True)
        kept = keep.sum(-1)
        valid = torch.arange(self.capacity, device=keep.device)[None] < kept[:, None]
        for name in ("x", "y", "error", "stamp"):
            tensor = getattr(self, name)
            values = tensor[agent, source]
            index = order if values.dim() == 2 else order[..., None].expand_as(values)
            moved = torch.gather(values, 1, index)
            empty = torch.full_like(moved, -1 if name == "stamp" else 0)
            moved = torch.where(valid if values.dim() == 2 else valid[..., None], moved, empty)
            where = split[:, None] if values.dim() == 2 else split[:, None, None]
            tensor[agent, target] = torch.where(where, moved, tensor[agent, target])
        self.count[agent, target] = torch.where(split, kept, self.count[agent, target])

    NAMES = ("low", "high", "active", "x", "y", "error", "stamp", "count")

    def state_dict(self) -> dict:
        return {**{name: getattr(self, name).clone() for name in self.NAMES}, "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        for name in self.NAMES:
            setattr(self, name, state[name].clone())
        self.t = state["t"]
