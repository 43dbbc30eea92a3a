"""An ensemble of any predictor: mean prediction, and the members' disagreement."""

from __future__ import annotations

from collections.abc import Callable

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, mean_abs_error
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError, State, Tensor


class Ensemble(Predictor):
    """``members`` independently initialised copies of one predictor, all trained on the same pairs.

    The prediction is the members' mean. Their *disagreement* is the standard deviation of the
    members' predictions, averaged over the output features (0 for identical members): after
    each ``learn`` it is in ``self.disagreement (A,)`` (on the input just learned, before the
    update), which the agent logs and a motivation may use (``predictability_from``);
    ``predict_with_disagreement`` gives it per candidate. The state is the tuple of the members'
    states. Each member draws from its own child stream, so members initialised at random
    (the neural ones) differ while agents stay independent; members that draw no random
    numbers (prototype, rls, last_value) stay identical and never disagree.

    Args:
        member: the predictor class or partial (Hydra ``_partial_: true``) of every member.
        members: how many.
    """

    def __init__(
        self,
        agents: int,
        in_dim: int,
        out_dim: int,
        rng: AgentRNG,
        device: torch.device,
        member: Callable[..., Predictor] | None = None,
        members: int = 5,
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        count = checks.integer("members", members, 1)
        if member is None:
            raise ConfigError("member", "must be a predictor config (e.g. the elman option)")
        self.members = []
        for i in range(count):
            try:
                self.members.append(member(agents, in_dim, out_dim, rng.child(f"member_{i}"), device))
            except ConfigError as error:
                raise error.under("member") from None
        self.disagreement = torch.zeros(agents, device=self.device)

    def initial_state(self, agents: int) -> State:
        return tuple(m.initial_state(agents) for m in self.members)

    def warmup_step(self) -> int | None:
        return self.members[0].warmup_step()  # the members share one config and every pair

    def predict_with_disagreement(self, x: Tensor, state: State) -> tuple[Tensor, Tensor, State]:
        """Mean ``(A, N, D_out)``, disagreement ``(A, N)`` and the members' next states."""
        outputs = [m.predict(x, s) for m, s in zip(self.members, _members(state), strict=True)]
        stacked = torch.stack([y for y, _ in outputs])  # (members, A, N, D_out)
        spread = stacked.std(0, unbiased=False).mean(-1)
        return stacked.mean(0), spread, tuple(s for _, s in outputs)

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        mean, _, state = self.predict_with_disagreement(x, state)
        return mean, state

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        mean, spread, _ = self.predict_with_disagreement(x[:, None], state)
        self.disagreement = spread[:, 0]
        states = tuple(m.learn(x, target, s)[1] for m, s in zip(self.members, _members(state), strict=True))
        return mean_abs_error(mean[:, 0], target), states

    def state_dict(self) -> dict:
        return {"members": [m.state_dict() for m in self.members], "disagreement": self.disagreement.clone()}

    def load_state_dict(self, state: dict) -> None:
        for m, s in zip(self.members, state["members"], strict=True):
            m.load_state_dict(s)
        self.disagreement = state["disagreement"].clone()


def _members(state: State) -> tuple[State, ...]:
    """An ensemble's state: one state per member."""
    if not isinstance(state, tuple):
        raise TypeError(f"an ensemble's state is a tuple of its members' states, got {type(state).__name__}")
    return state
