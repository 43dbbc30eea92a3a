"""The fast step of three RLS devices (``predictor=rls``): the eager step's numbers, fewer products.

Profile of the eager step (1 agent, 7×7 grid, T = 1; cProfile, 200 steps, a busy machine): the
three learns 23% (each a gain and an update of the ``(D+1)²`` matrix ``P``), the selection's
draws 22%, the rollout 17% (three predictions of which the reward reads one), clipping to reach
5%. RLS devices are stateless, and ``P`` depends on a device's inputs alone (and on λ, δ), not
on its targets. So here:

- Πm's advance is skipped (its state is ``None`` either way);
- each rollout step makes the features ``[x, 1]`` once for the three devices; at the last step
  only Πmotiv predicts: only its prediction reaches the reward (eq 15);
- Πs and Πmotiv learn the same input ``SM(t)``: with the same λ and δ they hold the same ``P``,
  and one gain and one update of ``P`` serve both;
- Πm learns ``SM(t−1)`` one step after Πs learned it, from the ``P`` Πs held then: with Πs's
  λ and δ, Πs's update of the step before is Πm's (its ``P`` after is Πs's ``P`` now);
- the grid, the clipping and the selection's draws are the prototype fast step's
  (:class:`~selfdev_torch.fast.prototype.FastSimulation`).

The three devices' products are not joined into one: ``φ @ [W_m, W_s, W_motiv]`` rounds
differently from each product alone at some sizes (measured: by up to 1.5e-5 with 9 to 25
candidates). Everything else is the agent's own code (:meth:`RLS.learn_features`, the reward,
the motivation, the environment), so the rows, state and checkpoints are the eager run's, bit
for bit (tests/test_fast_rls.py).
"""

from __future__ import annotations

from typing import Any

import torch

from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.fast.prototype import FastSimulation
from selfdev_torch.predictors.rls import RLS, Update
from selfdev_torch.types import Tensor

ALIKE = ("forgetting", "delta")  # two RLS devices fed the same inputs hold the same P


class FastRLSSimulation(FastSimulation):
    """:class:`FastSimulation` of three RLS devices (module doc): the same rows, the same state."""

    def __init__(self, agent: Agent, env: Environment) -> None:
        super().__init__(agent, env)
        self.shared_s = _alike(agent.predictors.s, agent.predictors.motiv)

    def _shares_m(self) -> bool:
        """Whether Πm's λ and δ are Πs's, so that it holds Πs's ``P`` of the step before."""
        return _alike(self.agent.predictors.m, self.agent.predictors.s)

    def reset(self) -> None:
        super().reset()
        self.phi: Tensor | None = None  # the features of SM(t−1), kept for Πm's learn
        self.update: Update | None = None  # Πs's update on them, Πm's too where shared_m

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)  # kept = False: Πm makes its own update once
        self.phi = self.update = None

    def _anticipate(self, commands: Tensor) -> Tensor:
        """:meth:`Actuation.anticipate` (eq 15), the features made once per rollout step."""
        a = self.agent
        pm, ps, pmotiv = a.predictors
        ones = commands.new_ones(*commands.shape[:2], 1)
        phi = torch.cat([commands, a.s[:, None, :].expand(-1, commands.shape[1], -1), ones], dim=-1)
        previous = a.motiv[:, None, :]  # broadcast over the candidates by the reward
        total = torch.zeros(commands.shape[:2], device=commands.device)
        horizon = a.actuation.horizon
        for step in range(horizon):
            motiv_hat = torch.bmm(phi, pmotiv.W).clamp(0.0, 1.0)  # RLS.predict's product, clipped
            total = total + a.actuation.reward(motiv_hat, previous)
            if step + 1 < horizon:
                s_hat, m_hat = torch.bmm(phi, ps.W).clamp(0.0, 1.0), torch.bmm(phi, pm.W).clamp(0.0, 1.0)
                previous, phi = motiv_hat, torch.cat([m_hat, s_hat, ones], dim=-1)
        return total

    def _learn_m(self, command: Tensor) -> Tensor:
        """Πm's learn of ``SM(t−1) → M(t)`` (eq 12), with Πs's update of the step before where shared."""
        a = self.agent
        pm = a.predictors.m
        phi = self.phi if self.kept else pm.features(a.sm_previous)[:, :, None]
        error, _ = pm.learn_features(phi, command, self.update if self.kept and self.shared_m else None)
        return error

    def _observe(self, sensory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """:meth:`Agent.observe` with one update of ``P`` for Πs and Πmotiv where shared."""
        a = self.agent
        ps, pmotiv = a.predictors.s, a.predictors.motiv
        s_next = a.normalisation.sensory(sensory)
        phi = ps.features(a.sm)[:, :, None]
        error_s, update = ps.learn_features(phi, s_next)  # eq 13
        motiv = a.motivation.update(a.sm, s_next, error_s)
        error_motiv, _ = pmotiv.learn_features(phi, motiv, update if self.shared_s else None)  # eq 14
        self.phi, self.update, self.kept = phi, update, True
        a.s, a.motiv, a.sm_previous = s_next, motiv, a.sm
        return motiv, error_s, error_motiv


def _alike(a: RLS, b: RLS) -> bool:
    """Whether two devices fed the same inputs hold the same ``P``."""
    return all(getattr(a, field) == getattr(b, field) for field in ALIKE)
