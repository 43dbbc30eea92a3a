"""Reward functions of the motivational variables (paper section 2.3, eqs 8–11)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from selfdev_torch import checks
from selfdev_torch.types import MOTIVATION, ConfigError, Tensor

FUNCTIONS = ("max", "inc")


def r_max(value: Tensor) -> Tensor:
    """Eq 9: ``r_max(v, t) = v(t)``; any shape."""
    return value


def r_inc(value: Tensor, previous: Tensor) -> Tensor:
    """Eq 10: ``v(t) − v(t−1)`` where the variable increased, else 0; any shape."""
    return torch.clamp(value - previous, min=0.0)


def total_reward(value: Tensor, previous: Tensor, alpha: Tensor, use_inc: Tensor) -> Tensor:
    """Eq 11: ``R = Σ_i α_i r(motiv_i, t)``.

    Args:
        value: ``Motiv(t) (..., V)``, ``V`` variables (the paper's six, then any extra).
        previous: ``Motiv(t−1) (..., V)``, used by the ``r_inc`` variables.
        alpha: weights ``(V,)``.
        use_inc: bool ``(V,)``, True where variable ``i`` is rewarded by ``r_inc``.
    Returns:
        ``(...)``.
    """
    per_variable = torch.where(use_inc, r_inc(value, previous), r_max(value))
    return (per_variable * alpha).sum(-1)


class Reward:
    """The weighted reward of eq 11 with one reward function per motivational variable.

    Args:
        alpha: one weight per variable, in the order ``P, F, σ_idpan, σ_idtilt, σ_hpan, σ_htilt``
            (eq 7), then the ``extra`` ones.
        functions: one name per variable, ``inc`` (eq 10) or ``max`` (eq 9). The paper uses
            ``inc`` for predictability and familiarity and ``max`` for the four stabilities.
        extra: the variables after the paper's six (the motivation's ``extra``).
    """

    def __init__(
        self,
        alpha: Sequence[float],
        functions: Sequence[str] = ("inc", "inc", "max", "max", "max", "max"),
        extra: Sequence[str] = (),
    ) -> None:
        self.variables = MOTIVATION + tuple(extra)
        size = len(self.variables)
        weights = checks.numbers("alpha", alpha, size, low=0.0)
        if not isinstance(functions, Sequence) or len(functions) != size:
            raise ConfigError("functions", f"must be a list of {size} of: max, inc; got {functions!r}")
        names = [checks.choice(f"functions[{i}]", f, FUNCTIONS) for i, f in enumerate(functions)]
        self.alpha = torch.tensor(weights)
        self.use_inc = torch.tensor([n == "inc" for n in names])
        self.names = dict(zip(self.variables, names, strict=True))

    def to(self, device: torch.device) -> Reward:
        self.alpha, self.use_inc = self.alpha.to(device), self.use_inc.to(device)
        return self

    def __call__(self, value: Tensor, previous: Tensor) -> Tensor:
        """``R(Motiv(t))`` of eq 11; ``value``, ``previous`` ``(..., V)`` → ``(...)``."""
        return total_reward(value, previous, self.alpha, self.use_inc)
