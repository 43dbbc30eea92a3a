"""The actuation process: generate → anticipate → evaluate → select (paper section 2.5).

Everything here works on values normalised to ``[0, 1]`` by the environment's ranges; the agent
converts the chosen command back to the environment's units.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Devices, Predictor
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG, Uniform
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
        if self.grid.device != rng.device:  # once (a store in a compiled choice: kept out of its graph)
            self.grid = self.grid.to(rng.device)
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
        reward: the :class:`Reward` of eq 11 that evaluates each anticipated Motiv (the agent's
            motivation holds the same one).
        reachable: clip each candidate to the move the head can still make from where it is
            (the agent gives the bounds), so that every command pushing into a head limit
            becomes the one move that stops at the limit. The paper leaves open whether the
            actuation knows the limits; it knows them here through the declared range of
            ``h``, which is the head's range.
        warmup_moves: how commands are chosen while Πmotiv warms up (a neural device's
            ``warmup``: all its predictions tie, so the choice is random). ``random``: the
            grid's random tie-breaking, a random walk of the head. ``mirrored``: a random
            candidate, then the command that undoes it, so the head comes back to where it was
            every two steps (exactly with ``reachable``: no move is cut short by a limit) and
            the device still sees commands from the whole grid. No effect on devices without a
            warm-up (the prototype).
        near_limits: with ``reachable``, what the candidates become near a limit. ``clip``:
            each is clipped to the reach (:func:`clip_to_reach`), so at a limit the pushes
            collapse onto the stop and only the distinct commands take part in a tie. ``spread``:
            the candidates over the motor range are mapped linearly onto the part of it the
            head can still reach (:func:`spread_over_reach`): as many distinct commands at a
            limit as anywhere, none pushing, the same ones away from the limits. The paper's
            generation phase "may require special attention" and says no more.
    """

    WARMUP_MOVES = ("random", "mirrored")
    NEAR_LIMITS = ("clip", "spread")

    def __init__(
        self,
        candidates: int,
        horizon: int,
        generator: Callable[[int], CandidateGenerator] = GridCandidates,
        epsilon: float = 0.0,
        tie_tolerance: float = 1e-6,
        reachable: bool = True,
        warmup_moves: str = "random",
        near_limits: str = "clip",
        *,
        reward: Reward,
    ) -> None:
        self.candidates = checks.integer("candidates", candidates, 1)
        self.horizon = checks.integer("horizon", horizon, 1)
        self.generator = generator(self.candidates)
        self.epsilon = checks.number("epsilon", epsilon, 0.0, 1.0)
        self.tie_tolerance = checks.number("tie_tolerance", tie_tolerance, 0.0)
        self.reachable = checks.boolean("reachable", reachable)
        self.warmup_moves = checks.choice("warmup_moves", warmup_moves, self.WARMUP_MOVES)
        self.near_limits = checks.choice("near_limits", near_limits, self.NEAR_LIMITS)
        self.reward = reward  # eq 11, shared with the motivation that computes the variables

    def mirrors(self, warmup_step: int | None) -> bool:
        """Whether this step undoes the last command: with ``warmup_moves: mirrored``, every
        second step of Πmotiv's warm-up (``warmup_step``: the pairs it has learned, or ``None``)."""
        return self.warmup_moves == "mirrored" and warmup_step is not None and warmup_step % 2 == 1

    def act(
        self,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
        rng: AgentRNG,
        bounds: tuple[Tensor, Tensor] | None = None,
        back: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """``S(t) (A, 4)``, ``Motiv(t) (A, 6)`` → normalised ``M(t) (A, 2)`` and its ``R (A,)``.

        ``bounds``: the lowest and highest normalised command ``(A, 2)`` each that keeps the
        head within its limits; used when ``reachable``. ``back (A, 2)``: the command that
        undoes the last one, executed instead of a choice (the agent gives it when
        :meth:`mirrors`).
        """
        if back is not None:
            return back, self.anticipate(back[:, None], sensory, motiv, predictors, states)[:, 0]
        commands = self.generator.generate(sensory.shape[0], rng)  # (A, N, 2)
        commands, copies = self.within_reach(commands, bounds)
        returns = self.anticipate(commands, sensory, motiv, predictors, states)
        choice = self.select(returns, rng, copies)
        agent = torch.arange(sensory.shape[0], device=sensory.device)
        return commands[agent, choice], returns[agent, choice]

    def within_reach(
        self, commands: Tensor, bounds: tuple[Tensor, Tensor] | None
    ) -> tuple[Tensor, Tensor | None]:
        """The candidates ``(A, N, 2)`` made reachable (``reachable``, ``near_limits``) and which
        repeat an earlier one ``(A, N)`` (``None``: none can)."""
        if not self.reachable or bounds is None:
            return commands, None
        if self.near_limits == "spread":
            return spread_over_reach(commands, *bounds), None
        return clip_to_reach(commands, *bounds)

    def anticipate(
        self,
        commands: Tensor,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
    ) -> Tensor:
        """Anticipation and evaluation: ``R_i = Σ_j R(Motiv^(t+j))`` of eq 15; → ``(A, N)``.

        ``SM = [m_i, S(t)]``, then ``horizon`` times ``Ŝ ← Πs(SM)``, ``M̂ ← Πm(SM)``,
        ``Motiv^ ← Πmotiv(SM)``, ``SM ← [M̂, Ŝ]``, each recurrent state carried along the
        rollout. Predictions are clipped to ``[0, 1]``, the range of the normalised variables.
        ``r_inc`` compares each predicted Motiv with the one before it, the first with ``Motiv(t)``.

        ``commands``: ``(A, N, 2)``, each candidate's first command, the later ones Πm's
        predictions (the paper); or ``(A, N, T, 2)``, planned sequences whose command ``j``
        takes the place of Πm's prediction at step ``j`` (:class:`CEM` with ``plan: sequence``).
        """
        planned = commands if commands.dim() == 4 else None
        first = commands if planned is None else commands[:, :, 0]
        x = torch.cat([first, sensory[:, None, :].expand(-1, first.shape[1], -1)], dim=-1)
        previous = motiv[:, None, :].expand(-1, first.shape[1], -1)
        state_m, state_s, state_motiv = states
        total = torch.zeros(first.shape[:2], device=first.device)
        for step in range(self.horizon):
            s_hat, state_s = _predict(predictors.s, x, state_s)
            if planned is None:
                m_hat, state_m = _predict(predictors.m, x, state_m)
            else:  # the plan's next command (the last step's is never used)
                m_hat = planned[:, :, min(step + 1, planned.shape[2] - 1)]
            motiv_hat, state_motiv = _predict(predictors.motiv, x, state_motiv)
            total = total + self.reward(motiv_hat, previous)
            previous = motiv_hat
            x = torch.cat([m_hat, s_hat], dim=-1)
        return total

    def select(self, returns: Tensor, rng: Uniform, copies: Tensor | None = None) -> Tensor:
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


class CEM(Actuation):
    """The cross-entropy method (Rubinstein & Davidson 1999) in place of one fixed set of
    candidates: the planner of mbrl-lib's ``CEMOptimizer`` (CEM_PETS, Chua et al. 2018),
    batched over agents and candidates.

    Each step, for every agent: a mean and a variance per planned command, starting at the
    middle of the motor range and ``initial_std``; ``iterations`` times, ``candidates``
    commands are drawn from the normal truncated at two standard deviations, its variance
    narrowed so that those two stay within the motor range ``[0, 1]`` (mbrl-lib's rule);
    each is clipped to the head's reach (``reachable``), scored by eq 15
    (:meth:`Actuation.anticipate`), and the ``elites`` best set the next mean and variance,
    ``momentum`` of the old ones kept (mbrl-lib's ``alpha``). The command executed is the best
    drawn over all iterations, and its anticipated reward is ``R``; ties go to the earliest
    drawn, a random command, so untrained predictors still explore. Nothing carries over from
    one step to the next (no warm start). Unlike the grid, no draw is exactly "no move", so a
    head that would rather keep still keeps making small moves (docs/planners.md).

    Args:
        candidates: commands drawn per iteration (mbrl-lib's ``population_size``).
        horizon: T of eq 15.
        elites: the best drawn that refit the distribution (``1 <= elites <= candidates``).
        iterations: refits per step; ``candidates * iterations`` anticipations per step.
        initial_std: the first standard deviation, in units of the motor range (mbrl-lib's
            initial variance ``(upper − lower)² / 16`` is 0.25; larger values are narrowed to
            0.25 at the middle of the range by the rule above).
        momentum: share of the old mean and variance kept at each refit, in ``[0, 1)``.
        plan: what the candidates are. ``first`` (the paper's eq 15): only the command
            executed now; the T − 1 anticipated commands after it are Πm's predictions, as
            with the grid. ``sequence`` (mbrl-lib's trajectory optimisation): T commands, the
            planned ones taking Πm's place in the rollout; only the first is executed and the
            plan is made anew next step. The two are the same at T = 1.
        reachable: clip the command executed now to the head's reach (as the grid's); the
            planned later commands stay within the motor range.
        first_draw: how the first iteration draws. ``normal``: from the truncated normal at
            the middle (mbrl-lib's start). ``uniform``: uniformly over the motor range, random
            shooting (:class:`RandomCandidates`) that the later iterations refine.
        warmup_moves: as the grid's (not measured with CEM).
        near_limits: with ``reachable``, ``clip`` (each drawn command clipped, and refit as
            clipped) or ``spread`` (the draws stay on the motor range for the refit; the
            commands scored and executed are mapped onto the reach, :func:`spread_over_reach`;
            not measured with CEM).
        tie_tolerance: as the grid's, for the diagnostics' count of tied candidates only: the
            pick is the best drawn, ties to the earliest, whatever the tolerance (a preset's,
            light_stability's, composes with ``actuation=cem`` and leaves its choices as they are).
        reward: the :class:`Reward` of eq 11.
    """

    PLANS = ("first", "sequence")
    FIRST_DRAWS = ("normal", "uniform")

    def __init__(
        self,
        candidates: int,
        horizon: int,
        elites: int,
        iterations: int,
        initial_std: float = 0.25,
        momentum: float = 0.1,
        plan: str = "first",
        reachable: bool = True,
        warmup_moves: str = "random",
        near_limits: str = "clip",
        first_draw: str = "normal",
        tie_tolerance: float = 0.0,
        *,
        reward: Reward,
    ) -> None:
        # the generator is the one diagnostics score candidates with (it never plans here)
        super().__init__(
            candidates,
            horizon,
            RandomCandidates,
            0.0,
            tie_tolerance,
            reachable,
            warmup_moves,
            near_limits,
            reward=reward,
        )
        self.elites = checks.integer("elites", elites, 1)
        if self.elites > self.candidates:
            raise ConfigError("elites", f"must be an integer in [1, candidates={candidates}], got {elites}")
        self.iterations = checks.integer("iterations", iterations, 1)
        self.initial_std = checks.number("initial_std", initial_std, 0.0, open_low=True)
        self.momentum = checks.number("momentum", momentum, 0.0, 1.0)
        if self.momentum == 1.0:
            raise ConfigError(
                "momentum", "must be a number in [0.0, 1.0), got 1.0 (nothing would be learned)"
            )
        self.plan = checks.choice("plan", plan, self.PLANS)
        self.first_draw = checks.choice("first_draw", first_draw, self.FIRST_DRAWS)

    def act(
        self,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
        rng: AgentRNG,
        bounds: tuple[Tensor, Tensor] | None = None,
        back: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """As :meth:`Actuation.act`: normalised ``M(t) (A, 2)`` and its ``R (A,)``."""
        if back is not None:
            return super().act(sensory, motiv, predictors, states, rng, bounds, back)
        plan, value = self.optimise(sensory, motiv, predictors, states, rng, bounds)
        return plan[:, 0], value

    def optimise(
        self,
        sensory: Tensor,
        motiv: Tensor,
        predictors: Devices,
        states: Devices,
        rng: AgentRNG,
        bounds: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """The best plan drawn ``(A, L, 2)`` (``L``: 1, or T with ``plan: sequence``) and its
        anticipated reward ``(A,)``."""
        agents, length = sensory.shape[0], self.horizon if self.plan == "sequence" else 1
        mean = torch.full((agents, length, 2), 0.5, device=sensory.device)
        var = torch.full_like(mean, self.initial_std**2)
        best = mean.clone()
        best_value = torch.full((agents,), -torch.inf, device=sensory.device)
        agent = torch.arange(agents, device=sensory.device)
        invalid = torch.zeros(agents, dtype=torch.bool, device=sensory.device)
        for iteration in range(self.iterations):
            if iteration == 0 and self.first_draw == "uniform":
                drawn = rng.uniform((self.candidates, length, 2))  # (A, N, L, 2)
            else:
                drawn = self._draw(mean, var, rng)
            scored = self._reach(drawn, bounds)
            values = self.anticipate(
                scored if self.plan == "sequence" else scored[:, :, 0], sensory, motiv, predictors, states
            )
            # a stable order: ties go to the earliest drawn, the same in a population as alone
            order = values.argsort(dim=-1, descending=True, stable=True)[:, : self.elites]
            elite = drawn[agent[:, None], order]  # (A, E, L, 2)
            mean = self.momentum * mean + (1.0 - self.momentum) * elite.mean(1)
            var = self.momentum * var + (1.0 - self.momentum) * elite.var(1, unbiased=False)
            top = values[agent, order[:, 0]]
            better = top > best_value
            best = torch.where(better[:, None, None], scored[agent, order[:, 0]], best)
            best_value = torch.where(better, top, best_value)
            invalid |= values.isnan().any(-1)
        # a NaN anticipated anywhere is reported, not planned around (the recorder stops the run)
        return best, best_value.masked_fill(invalid, torch.nan)

    def _reach(self, drawn: Tensor, bounds: tuple[Tensor, Tensor] | None) -> Tensor:
        """The draws ``(A, N, L, 2)`` with their first command made reachable: clipped in place
        (so the refit sees them clipped), or with ``near_limits: spread`` a mapped copy."""
        if not self.reachable or bounds is None:
            return drawn
        if self.near_limits == "spread":
            scored = drawn.clone()
            scored[:, :, 0] = spread_over_reach(drawn[:, :, 0], *bounds)
            return scored
        drawn[:, :, 0] = torch.minimum(torch.maximum(drawn[:, :, 0], bounds[0][:, None]), bounds[1][:, None])
        return drawn

    def _draw(self, mean: Tensor, var: Tensor, rng: AgentRNG) -> Tensor:
        """``candidates`` draws ``(A, N, L, 2)`` from the normal of ``mean``, ``var (A, L, 2)``
        truncated at two standard deviations, the variance narrowed so that they stay within
        ``[0, 1]`` (mbrl-lib's rule). Drawn by the inverse CDF: one uniform number per value,
        so each agent's stream advances the same whatever the others draw."""
        var = torch.minimum(var, torch.minimum(mean / 2, (1.0 - mean) / 2).square())
        u = rng.uniform((self.candidates, *mean.shape[1:]))
        low = _TWO_SIGMA_CDF
        z = torch.special.ndtri(low + (1.0 - 2.0 * low) * u)
        return (mean[:, None] + var.sqrt()[:, None] * z).clamp(0.0, 1.0)  # clamp: float rounding


_TWO_SIGMA_CDF = 0.5 * math.erfc(2.0 / math.sqrt(2.0))  # Φ(−2)


def clip_to_reach(commands: Tensor, low: Tensor, high: Tensor) -> tuple[Tensor, Tensor]:
    """Candidates ``(A, N, 2)`` clipped to ``[low, high] (A, 2)``, and ``(A, N)`` True where a
    clipped candidate equals an earlier one (every command pushing into a limit becomes the
    same move, the one that stops at it)."""
    clipped = torch.minimum(torch.maximum(commands, low[:, None]), high[:, None])
    # the axes compared one by one, not by .all(-1) over an (A, N, N, 2) comparison: at 1,024
    # agents 1.0 against 2.3 ms compiled, 2.7 against 7.5 ms eager (one agent: 38 against 34 us)
    pan, tilt = clipped.unbind(-1)
    same = (pan[:, :, None] == pan[:, None, :]) & (tilt[:, :, None] == tilt[:, None, :])  # (A, N, N)
    return clipped, (same & earlier_mask(clipped.shape[1], clipped.device)).any(-1)


@functools.cache
def earlier_mask(n: int, device: torch.device) -> Tensor:
    """``(n, n)`` True where column ``j`` comes before row ``i`` (made once per size: read only)."""
    return torch.ones(n, n, dtype=torch.bool, device=device).tril(-1)


def spread_over_reach(commands: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """Candidates ``(A, N, 2)`` over the motor range ``[0, 1]`` mapped linearly onto the part of
    it the head can still reach, ``[max(low, 0), min(high, 1)]`` per axis (``low``, ``high``
    ``(A, 2)``): away from the limits they are unchanged; near one, the grid is squeezed into
    the moves that stay within it, so no two candidates are the same command."""
    lo, hi = low.clamp_min(0.0)[:, None], high.clamp_max(1.0)[:, None]
    return lo + commands * (hi - lo)


def _predict(predictor: Predictor, x: Tensor, state: State) -> tuple[Tensor, State]:
    y, state = predictor.predict(x, state)
    return y.clamp(0.0, 1.0), state
