"""The actuation process: generate → anticipate → evaluate → select (paper section 2.5).

Everything here works on values normalised to ``[0, 1]`` by the environment's ranges; the agent
converts the chosen command back to the environment's units.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Devices, Predictor
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError, State, Tensor


class CandidateGenerator:
    """Generation: ``generate(A, rng) -> (A, N, 2)`` normalised candidate commands."""

    def __init__(self, candidates: int) -> None:
        self.candidates = checks.integer("candidates", candidates, 1)

    def generate(self, agents: int, rng: AgentRNG) -> Tensor:
        raise NotImplementedError


class GridCandidates(CandidateGenerator):
    """A regular ``n × n`` grid over the motor range, ``N = n²`` (odd ``n`` includes 0)."""

    def __init__(self, candidates: int) -> None:
        super().__init__(candidates)
        side = math.isqrt(self.candidates)
        if side * side != self.candidates:
            raise ConfigError("candidates", f"must be a square (9, 25, 49, ...) for a grid, got {candidates}")
        axis = torch.linspace(0.0, 1.0, side) if side > 1 else torch.tensor([0.5])
        pan, tilt = torch.meshgrid(axis, axis, indexing="ij")
        self.grid = torch.stack([pan.flatten(), tilt.flatten()], dim=-1)  # (N, 2)

    def generate(self, agents: int, rng: AgentRNG) -> Tensor:
        self.grid = self.grid.to(rng.device)  # once: later calls find it there
        return self.grid.expand(agents, *self.grid.shape)


class RandomCandidates(CandidateGenerator):
    """Random shooting: ``N`` commands drawn uniformly over the motor range, per agent."""

    def generate(self, agents: int, rng: AgentRNG) -> Tensor:
        return rng.uniform((self.candidates, 2))


class Actuation:
    """Chooses ``M(t)`` by anticipating each candidate's future through Πm, Πs, Πmotiv.

    Args:
        candidates: N, the number of candidate commands per step.
        horizon: T, the number of anticipated steps (eq 15).
        generator: a :class:`CandidateGenerator` class or partial, called with ``candidates``.
        epsilon: probability of choosing a random candidate instead of the best (0: the paper).
        tie_tolerance: candidates within this of the best reward count as tied; ties are
            broken at random, which is what lets untrained predictors explore.
        reachable: clip each candidate to the move the head can still make from where it is
            (the agent gives the bounds), so that every command pushing into a head limit
            becomes the one move that stops at the limit. The paper leaves open whether the
            actuation knows the limits; it knows them here through the declared range of
            ``h``, which is the head's range.
    """

    def __init__(
        self,
        candidates: int,
        horizon: int,
        generator: Callable[[int], CandidateGenerator] = GridCandidates,
        epsilon: float = 0.0,
        tie_tolerance: float = 1e-6,
        reachable: bool = True,
    ) -> None:
        self.candidates = checks.integer("candidates", candidates, 1)
        self.horizon = checks.integer("horizon", horizon, 1)
        self.generator = generator(self.candidates)
        self.epsilon = checks.number("epsilon", epsilon, 0.0, 1.0)
        self.tie_tolerance = checks.number("tie_tolerance", tie_tolerance, 0.0)
        self.reachable = checks.boolean("reachable", reachable)

    def act(
        self,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
        reward: Reward,
        rng: AgentRNG,
        bounds: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """``S(t) (A, 4)``, ``Motiv(t) (A, 6)`` → normalised ``M(t) (A, 2)`` and its ``R (A,)``.

        ``bounds``: the lowest and highest normalised command ``(A, 2)`` each that keeps the
        head within its limits; used when ``reachable``.
        """
        commands = self.generator.generate(sensory.shape[0], rng)  # (A, N, 2)
        copies = None
        if self.reachable and bounds is not None:
            commands, copies = clip_to_reach(commands, *bounds)
        returns = self.anticipate(commands, sensory, motiv, predictors, states, reward)
        choice = self.select(returns, rng, copies)
        agent = torch.arange(sensory.shape[0], device=sensory.device)
        return commands[agent, choice], returns[agent, choice]

    def anticipate(
        self,
        commands: Tensor,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
        reward: Reward,
    ) -> Tensor:
        """Anticipation and evaluation: ``R_i = Σ_j R(Motiv^(t+j))`` of eq 15; → ``(A, N)``.

        ``SM = [m_i, S(t)]``, then ``horizon`` times ``Ŝ ← Πs(SM)``, ``M̂ ← Πm(SM)``,
        ``Motiv^ ← Πmotiv(SM)``, ``SM ← [M̂, Ŝ]``, each recurrent state carried along the
        rollout. Predictions are clipped to ``[0, 1]``, the range of the normalised variables.
        ``r_inc`` compares each predicted Motiv with the one before it, the first with ``Motiv(t)``.
        """
        x = torch.cat([commands, sensory[:, None, :].expand(-1, commands.shape[1], -1)], dim=-1)
        previous = motiv[:, None, :].expand(-1, commands.shape[1], -1)
        state_m, state_s, state_motiv = states
        total = torch.zeros(commands.shape[:2], device=commands.device)
        for _ in range(self.horizon):
            s_hat, state_s = _predict(predictors.s, x, state_s)
            m_hat, state_m = _predict(predictors.m, x, state_m)
            motiv_hat, state_motiv = _predict(predictors.motiv, x, state_motiv)
            total = total + reward(motiv_hat, previous)
            previous = motiv_hat
            x = torch.cat([m_hat, s_hat], dim=-1)
        return total

    def select(self, returns: Tensor, rng: AgentRNG, copies: Tensor | None = None) -> Tensor:
        """Selection: argmax over candidates, ties broken at random; ``(A, N)`` → ``(A,)``.

        ``copies (A, N)`` marks candidates that repeat an earlier one (after clipping): they
        take no part, so that a tie is broken uniformly over distinct commands rather than in
        favour of the command many candidates were clipped onto.
        """
        lottery = rng.uniform((returns.shape[1],))
        if copies is not None:
            returns = returns.masked_fill(copies, -torch.inf)
            lottery = lottery.masked_fill(copies, -1.0)
        best = returns.max(-1, keepdim=True).values
        tied = returns >= best - self.tie_tolerance
        choice = torch.where(tied, lottery, -1.0).argmax(-1)
        if self.epsilon > 0.0:
            explore = rng.uniform(()) < self.epsilon
            choice = torch.where(explore, lottery.argmax(-1), choice)
        return choice


def clip_to_reach(commands: Tensor, low: Tensor, high: Tensor) -> tuple[Tensor, Tensor]:
    """Candidates ``(A, N, 2)`` clipped to ``[low, high] (A, 2)``, and ``(A, N)`` True where a
    clipped candidate equals an earlier one (every command pushing into a limit becomes the
    same move, the one that stops at it)."""
    clipped = torch.minimum(torch.maximum(commands, low[:, None]), high[:, None])
    same = (clipped[:, :, None, :] == clipped[:, None, :, :]).all(-1)  # (A, N, N)
    n = clipped.shape[1]
    earlier = torch.ones(n, n, dtype=torch.bool, device=clipped.device).tril(-1)
    return clipped, (same & earlier).any(-1)


def _predict(predictor: Predictor, x: Tensor, state: State) -> tuple[Tensor, State]:
    y, state = predictor.predict(x, state)
    return y.clamp(0.0, 1.0), state
