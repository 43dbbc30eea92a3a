"""The fast step of the prototype loop: the same numbers as the eager step, fewer searches.

The eager step (:meth:`Agent.act`, :meth:`Agent.observe`) makes seven neighbour searches a step:
Πm advanced over SM(t−1), Πs, Πm and Πmotiv predicting every candidate, and the three learns.
Prototypes are stateless, and Πs and Πmotiv always see the same inputs and store the same
inputs in the same slots (:mod:`selfdev_torch.fast.support` checks their memories are
configured alike), so here:

- Πm's advance is skipped (its state is ``None`` either way);
- at each rollout step one search of Πmotiv's memory serves Πmotiv and Πs; at the last step
  only Πmotiv's prediction reaches the reward (eq 15), so Πs and Πm do not predict there;
- one search serves Πs's and Πmotiv's learns (made before either stores the new pair);
- where Πm's memory is configured as Πmotiv's (``SHARED``), that search also serves Πm's
  learn at the next step: Πm stores ``SM(t−1)`` one step after Πmotiv does, by the same rule,
  so when it searches ``SM(t−1)`` it holds what Πmotiv held when it searched the same vector,
  in the same slots (Πm's targets differ, not its inputs).

Everything else calls the agent's own parts (generator, clipping, reward, selection, motivation,
environment), so the state, checkpoints and outputs are those of the eager run, bit for bit
(tests/test_fast.py). With ``T = 1`` a step makes two searches instead of seven.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from selfdev_torch.actuation import GridCandidates, earlier_mask
from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.fast.support import SHARED
from selfdev_torch.predictors import Prototype
from selfdev_torch.predictors.prototype import search_key, weights
from selfdev_torch.rng import AgentRNG, to_uniform
from selfdev_torch.run import Simulation
from selfdev_torch.types import SENSORIMOTOR, Tensor

ROW_END = ("reward", "error_m", "error_s", "error_motiv")  # the row's columns after the light's
GRID_PAIRS = 50_000  # above it (~20 agents of a 7 x 7 grid), _clip_grid is the faster (measured)


class FastSimulation(Simulation):
    """:class:`Simulation` whose step is the fused prototype step (same rows, same state)."""

    step_kind = "fast"
    lookahead: Lookahead | None = None  # the selection's draws, made on the first step

    def __init__(self, agent: Agent, env: Environment) -> None:
        super().__init__(agent, env)
        self.agent_index = torch.arange(agent.agents, device=agent.device)
        generator = agent.actuation.generator
        # a grid's candidates are the same every step: expanded once, read only
        self.grid = generator.generate(agent.agents, agent.rng) if type(generator) is GridCandidates else None
        self.shared_m = self._shares_m()

    def _shares_m(self) -> bool:
        """Whether Πm's memory is configured as Πmotiv's, so that it fills alike (module doc)."""
        m, motiv = self.agent.predictors.m, self.agent.predictors.motiv
        return all(getattr(m, field) == getattr(motiv, field) for field in SHARED)

    def reset(self) -> None:
        super().reset()
        self.kept = False  # whether found_sm holds the search of SM(t−1) in Πmotiv's memory
        self.found_sm: tuple[Tensor, Tensor] | None = None
        self.key_sm: Tensor | None = None  # search_key(SM(t−1)), made when Πs and Πmotiv stored it
        # the row as the step makes it (cat of its parts) and where each of `keys` lies in it
        made = (*SENSORIMOTOR, *self.agent.motivation.variables, *self.light, *ROW_END)
        self.order = torch.tensor([made.index(key) for key in self.keys], device=self.agent.device)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.kept, self.key_sm = False, None

    def step(self) -> dict[str, Tensor]:
        return dict(zip(self.keys, self.row().unbind(-1), strict=True))

    def row(self) -> Tensor:
        """:meth:`step`, its row as one ``(A, K)`` tensor in ``keys``' order (for the recorder)."""
        command, expected, error_m = self._act()
        ends = torch.stack([*self.light.values(), expected, error_m, self.error_s, self.error_motiv], -1)
        row = torch.cat([command, self.sensory, self.motiv, ends], -1).index_select(1, self.order)
        self.sensory, self.light = self.env.step(command)
        self.motiv, self.error_s, self.error_motiv = self._observe(self.sensory)
        return row

    def _act(self) -> tuple[Tensor, Tensor, Tensor]:
        """:meth:`Agent.act` for stateless devices."""
        a, actuation = self.agent, self.agent.actuation
        commands = self.grid if self.grid is not None else actuation.generator.generate(a.agents, a.rng)
        copies = None
        pairs = a.agents * commands.shape[1] ** 2  # clip_to_reach's comparisons: few ops, but O(N²)
        clips = actuation.reachable and actuation.near_limits == "clip"
        if clips and isinstance(actuation.generator, GridCandidates) and pairs > GRID_PAIRS:
            commands, copies = _clip_grid(commands, *a.normalisation.reach(a.s))
        elif actuation.reachable:
            commands, copies = actuation.within_reach(commands, a.normalisation.reach(a.s))
        returns = self._anticipate(commands)
        choice = actuation.select(returns, self._lottery(a.rng, commands.shape[1]), copies)
        agent = self.agent_index
        command, expected = commands[agent, choice], returns[agent, choice]
        error_m = torch.ones(a.agents, device=a.device) if a.sm_previous is None else self._learn_m(command)
        a.sm = torch.cat([command, a.s], dim=-1)
        return a.normalisation.motor_units(command), expected, error_m

    def _learn_m(self, command: Tensor) -> Tensor:
        """Πm's learn of ``SM(t−1) → M(t)`` (eq 12); returns its error."""
        a = self.agent
        pm = a.predictors.m
        found = self.found_sm if self.shared_m and self.kept else pm.search(a.sm_previous)
        return pm.learn_from(a.sm_previous, command, found, self.key_sm)

    def _lottery(self, rng: AgentRNG, count: int) -> Lookahead:
        """The selection's stream, its draws made many steps at a time."""
        if self.lookahead is None or self.lookahead.rng is not rng:
            self.lookahead = Lookahead(rng, count)
        return self.lookahead

    def _anticipate(self, commands: Tensor) -> Tensor:
        """:meth:`Actuation.anticipate` (eq 15) with one search per rollout step for Πs and Πmotiv."""
        a = self.agent
        pm, ps, pmotiv = a.predictors
        x = torch.cat([commands, a.s[:, None, :].expand(-1, commands.shape[1], -1)], dim=-1)
        previous = a.motiv[:, None, :]  # broadcast over the candidates by the reward
        total = None
        horizon = a.actuation.horizon
        for step in range(horizon):
            found = _search(pmotiv, x)
            motiv_hat = _predict(pmotiv, x, found)
            reward = a.actuation.reward(motiv_hat, previous)
            total = reward if total is None else total + reward  # the eager sum, less its 0 +
            if step + 1 < horizon:
                s_hat, m_hat = _predict(ps, x, found), _predict(pm, x, _search(pm, x))
                previous, x = motiv_hat, torch.cat([m_hat, s_hat], dim=-1)
        assert total is not None  # horizon >= 1
        return total

    def _observe(self, sensory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """:meth:`Agent.observe` with one search for the learns of Πs and Πmotiv."""
        a = self.agent
        s_next = a.normalisation.sensory(sensory)
        found = a.predictors.motiv.search(a.sm)  # the memory Πs's holds too, before either learns
        self.found_sm, self.kept = found, True  # and Πm's at the next step, if it fills alike (module doc)
        self.key_sm = key = search_key(a.sm)  # the three memories store it (Πm at the next step)
        error_s = a.predictors.s.learn_from(a.sm, s_next, found, key)
        motiv = a.motivation.update(a.sm, s_next, error_s)
        error_motiv = a.predictors.motiv.learn_from(a.sm, motiv, found, key)
        a.s, a.motiv, a.sm_previous = s_next, motiv, a.sm
        return motiv, error_s, error_motiv


class Lookahead:
    """:meth:`AgentRNG.uniform` of at most ``count`` numbers, the same numbers, but drawn
    ``draws`` steps at a time (:meth:`AgentRNG.bits_ahead`): one agent's selection draw costs
    about 40 small ops, a tenth of its step. The stream's counter advances as it would."""

    ELEMENTS = 1 << 16  # the most numbers drawn ahead at once

    def __init__(self, rng: AgentRNG, count: int) -> None:
        self.rng, self.count = rng, count
        self.draws = max(1, min(64, self.ELEMENTS // (rng.agents * count)))
        self.start = 0
        self.block: Tensor | None = None
        self.unit = torch.zeros(0)  # the block as uniform numbers in [0, 1)

    def uniform(self, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0) -> Tensor:
        size = math.prod(shape)
        if size > self.count:
            return self.rng.uniform(shape, low, high)
        counter = self.rng._counter  # bits of draw c, element j, depend on (key, c, j) alone
        if self.block is None or not self.start <= counter < self.start + self.draws:
            self.start, self.block = counter, self.rng.bits_ahead(self.count, self.draws)
            self.unit = to_uniform(self.block)  # elementwise: each number as drawn alone
        self.rng._counter += 1
        if (low, high) == (0.0, 1.0):
            return self.unit[:, counter - self.start, :size].reshape(self.rng.agents, *shape)
        bits = self.block[:, counter - self.start, :size]
        return to_uniform(bits.reshape(self.rng.agents, *shape), low, high)


def _search(predictor: Prototype, x: Tensor) -> tuple[Tensor, Tensor] | None:
    """The weights and indices of the k nearest prototypes of ``x (A, N, D_in)``; None while empty."""
    if predictor.count == 0:
        return None
    distance, index = predictor._nearest(x)
    return weights(distance), index


def _predict(predictor: Prototype, x: Tensor, found: tuple[Tensor, Tensor] | None) -> Tensor:
    """:meth:`Prototype.predict` from a :func:`_search` made, clipped to ``[0, 1]`` as the rollout clips."""
    if found is None:
        return torch.full((*x.shape[:2], predictor.out_dim), 0.5, device=x.device)
    return predictor._mix(x, *found).clamp(0.0, 1.0)


def _clip_grid(commands: Tensor, low: Tensor, high: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`clip_to_reach` of an ``n × n`` grid ``(A, n², 2)`` (pan-major), in ``O(n²)``, not ``O(n⁴)``.

    Clipping acts on each axis alone, so grid point ``(i, j)`` repeats an earlier one exactly
    when its clipped pan repeats that of a row ``i' < i`` (take ``(i', j)``) or its clipped tilt
    repeats that of a column ``j' < j`` (take ``(i, j')``); otherwise every point equal to it has
    ``i' ≥ i`` and ``j' ≥ j``, so it is not earlier.
    """
    clipped = torch.clamp(commands, low[:, None], high[:, None])  # clip_to_reach's max then min, in one op
    side = math.isqrt(commands.shape[1])
    grid = clipped.view(-1, side, side, 2)
    pan, tilt = grid[:, :, 0, 0], grid[:, 0, :, 1]  # (A, n) each
    earlier = earlier_mask(side, commands.device)
    repeats_pan = ((pan[:, :, None] == pan[:, None, :]) & earlier).any(-1)  # (A, n)
    repeats_tilt = ((tilt[:, :, None] == tilt[:, None, :]) & earlier).any(-1)
    copies = repeats_pan[:, :, None] | repeats_tilt[:, None, :]
    return clipped, copies.reshape(commands.shape[0], -1)
