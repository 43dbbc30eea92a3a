"""The motivation process: the six variables of eq 7 (paper section 2.3, eqs 4–7), then the
variables beyond the paper named in ``extra`` (:mod:`selfdev_torch.curiosity`).

All inputs are normalised by the environment's declared ranges to ``[0, 1]`` (the agent does
this), so every variable lies in ``[0, 1]``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import torch

from selfdev_torch import checks, curiosity
from selfdev_torch.reward import Reward
from selfdev_torch.types import DIM_MOTIV, DIM_S, DIM_SM, MOTIVATION, ConfigError, Tensor


def predictability(error: Tensor, scale: float = 1.0) -> Tensor:
    """Eq 4: ``P(t) = 1 − ε(SM(t−1), S(t))``; ``error (A,)`` → ``(A,)``.

    ``ε`` is Πs's mean absolute error on the normalised ``S``, divided by ``scale`` (the error
    at which ``P`` reaches 0; 1 is the plain equation) and clipped to ``[0, 1]``.
    """
    return 1.0 - torch.clamp(error / scale if scale != 1.0 else error, 0.0, 1.0)  # x / 1 is x


def familiarity(window: Tensor, key: Tensor) -> Tensor:
    """Eq 5: ``F(t) = f_T(SM(t−1), S(t))``; ``window (A, T)`` int, ``key (A,)`` int → ``(A,)``.

    The frequency of the current discretised transition ``key`` among the last ``T``
    transitions held in ``window`` (the current one included; empty slots hold −1), i.e. its
    count divided by ``T``.
    """
    return (window == key[:, None]).sum(-1) / window.shape[-1]  # true division: a float


def stability(value: Tensor, mean: Tensor, scale: float = 1.0) -> Tensor:
    """Eq 6: ``σ_i(t) = 1 − sqrt((s_i − ⟨s_i⟩_T)²)``; ``value``, ``mean`` ``(A, 4)`` → ``(A, 4)``.

    The deviation is divided by ``scale`` (the deviation, as a fraction of the variable's range,
    at which σ reaches 0; 1 is the plain equation) and clipped to ``[0, 1]``.
    """
    deviation = torch.sqrt((value - mean) ** 2)
    return 1.0 - torch.clamp(deviation / scale if scale != 1.0 else deviation, 0.0, 1.0)  # x / 1 is x


def transition_key(sm_previous: Tensor, sensory: Tensor, bins: int, powers: Tensor | None = None) -> Tensor:
    """Index of the discretised transition ``(SM(t−1), S(t))``; ``(A, 6)``, ``(A, 4)`` → ``(A,)``.

    Each normalised variable falls into one of ``bins`` equal bins of ``[0, 1]``; the ten bin
    indices are the digits of the key in base ``bins`` (``powers``: ``bins ** [0, ..., 9]``,
    made here where not given).
    """
    values = torch.cat([sm_previous, sensory], dim=-1)
    digits = torch.clamp((values * bins).long(), 0, bins - 1)  # (A, 10)
    powers = _powers(bins, values.shape[-1], values.device) if powers is None else powers
    return (digits * powers).sum(-1)


@functools.cache
def _powers(bins: int, digits: int, device: torch.device) -> Tensor:
    """``bins ** [0, ..., digits − 1]`` (int64), made once per size: read only."""
    return bins ** torch.arange(digits, device=device, dtype=torch.int64)


def extra_variables(extra: Sequence[str]) -> tuple[str, ...]:
    """``motivation.extra``: distinct names of :data:`selfdev_torch.curiosity.EXTRA`."""
    if isinstance(extra, str) or not isinstance(extra, Sequence):
        raise ConfigError("extra", f"must be a list of: {', '.join(curiosity.EXTRA)}; got {extra!r}")
    names = tuple(checks.choice(f"extra[{i}]", name, curiosity.EXTRA) for i, name in enumerate(extra))
    if len(set(names)) < len(names):
        raise ConfigError("extra", f"names a variable twice: {list(names)}")
    return names


def _learning_progress(keys: Mapping | None) -> curiosity.LearningProgress:
    try:
        return curiosity.LearningProgress(**dict(keys or {}))
    except ConfigError as error:
        raise error.under("learning_progress") from None
    except TypeError as error:
        allowed = "regions, split_threshold, window, delay"
        raise ConfigError("learning_progress", f"{error}; allowed keys: {allowed}") from None


class Motivation:
    """Computes ``Motiv(t) = (P, F, σ_idpan, σ_idtilt, σ_hpan, σ_htilt, *extra)`` step by step.

    Holds, per agent, the sliding window of the last ``familiarity_window`` transition keys (for
    F) and of the last ``stability_window`` sensory vectors (for the means ⟨s_i⟩_T of σ, taken
    over the values before the current one), and the reward that evaluates the variables.

    Args:
        reward: the :class:`Reward` (weights α and reward function of each variable).
        familiarity_window: T of eq 5, in steps.
        familiarity_bins: bins per normalised variable when discretising a transition.
        stability_window: T of eq 6, in steps.
        stability_scale: deviation (fraction of the range) at which σ reaches 0 (1: eq 6 as is).
        error_scale: Πs error at which P reaches 0 (1: eq 4 as is).
        predictability_from: ``error`` (eq 4: Πs's prediction error) or ``disagreement``
            (the spread of an ensemble Πs's members, an estimate of its error that needs no
            outcome; beyond the paper).
        extra: variables appended after the six (any of ``learning_progress``, ``novelty``,
            ``disagreement``; :mod:`selfdev_torch.curiosity`); the reward needs one weight and
            one function per variable.
        learning_progress: the keys of :class:`~selfdev_torch.curiosity.LearningProgress`.
    """

    def __init__(
        self,
        reward: Reward,
        familiarity_window: int = 100,
        familiarity_bins: int = 4,
        stability_window: int = 2,
        stability_scale: float = 1.0,
        error_scale: float = 1.0,
        predictability_from: str = "error",
        extra: Sequence[str] = (),
        learning_progress: Mapping | None = None,
    ) -> None:
        self.reward = reward
        self.familiarity_window = checks.integer("familiarity_window", familiarity_window, 1)
        self.familiarity_bins = checks.integer("familiarity_bins", familiarity_bins, 1)
        if self.familiarity_bins ** (DIM_SM + DIM_S) >= 2**62:
            raise ConfigError("familiarity_bins", f"must be at most 73, got {familiarity_bins}")
        self.stability_window = checks.integer("stability_window", stability_window, 1)
        self.stability_scale = checks.number("stability_scale", stability_scale, 0.0, open_low=True)
        self.error_scale = checks.number("error_scale", error_scale, 0.0, open_low=True)
        self.predictability_from = checks.choice(
            "predictability_from", predictability_from, ("error", "disagreement")
        )
        self.extra = extra_variables(extra)
        self.variables = MOTIVATION + self.extra
        if tuple(reward.variables) != self.variables:
            shown = ", ".join(self.variables)
            message = f"must hold {len(self.variables)} weights, one per variable: {shown}"
            raise ConfigError("reward.alpha", message)
        uses_progress = "learning_progress" in self.extra
        self.progress = _learning_progress(learning_progress) if uses_progress else None

    @property
    def needs_disagreement(self) -> bool:
        """Whether Πs must be an ensemble (its disagreement drives P or a variable)."""
        return self.predictability_from == "disagreement" or "disagreement" in self.extra

    def reset(self, agents: int, sensory: Tensor) -> Tensor:
        """Empty windows; returns ``Motiv(0) (A, 6 + extra)``: P = 0, F = 0, σ = 1 (nothing seen
        yet), each extra variable 0 (learning progress 0.5, none)."""
        device = sensory.device
        self._keys = torch.full((agents, self.familiarity_window), -1, dtype=torch.int64, device=device)
        self._history = sensory[:, None, :].repeat(1, self.stability_window, 1)  # (A, T, 4)
        self._filled = 1  # S(0) is the only value seen
        self._cursor = 1 % self.stability_window
        self._key_cursor = 0
        self.reward.to(device)
        if self.progress is not None:
            self.progress.reset(agents, device)
        motiv = torch.ones(agents, len(self.variables), device=device)
        motiv[:, :2] = 0.0
        motiv[:, DIM_MOTIV:] = 0.0
        if self.progress is not None:
            motiv[:, len(MOTIVATION) + self.extra.index("learning_progress")] = 0.5
        return motiv

    def update(
        self,
        sm_previous: Tensor,
        sensory: Tensor,
        error_s: Tensor,
        uncertainty: Tensor | None = None,
        spread: Tensor | None = None,
    ) -> Tensor:
        """``Motiv(t)`` from ``SM(t−1) (A, 6)``, ``S(t) (A, 4)`` and Πs's error ``(A,)``.

        ``uncertainty``: the ε of eq 4 when it is not Πs's error (its members' disagreement,
        with ``predictability_from: disagreement``); ``spread``: an ensemble Πs's disagreement,
        for the ``disagreement`` variable.
        """
        uncertainty = error_s if uncertainty is None else uncertainty
        p = predictability(uncertainty, self.error_scale)
        key = transition_key(sm_previous, sensory, self.familiarity_bins)
        key_cursor, cursor, filled = self.advance()
        self._keys[:, key_cursor] = key
        f = familiarity(self._keys, key)
        partial = filled < self.stability_window  # else the whole window, no slice
        mean = (self._history[:, :filled] if partial else self._history).mean(1)
        sigma = stability(sensory, mean, self.stability_scale)
        self._history[:, cursor] = sensory
        columns = [torch.stack([p, f], dim=-1), sigma]
        for name in self.extra:
            columns.append(self._extra(name, sm_previous, sensory, error_s, spread)[:, None])
        return torch.cat(columns, dim=-1)

    def advance(self) -> list[int]:
        """The windows' cursors for this step (the familiarity key's slot, the history's slot,
        the history's filled count), advanced for the next; compile=true's graph takes them
        as a tensor (fast/observed.py)."""
        before = [self._key_cursor, self._cursor, self._filled]
        self._key_cursor = (self._key_cursor + 1) % self.familiarity_window
        self._cursor = (self._cursor + 1) % self.stability_window
        self._filled += 1
        return before

    def _extra(self, name: str, sm_previous: Tensor, sensory: Tensor, error_s: Tensor, spread) -> Tensor:
        if name == "novelty":
            return curiosity.novelty(error_s)
        if name == "disagreement":
            return curiosity.disagreement(spread)
        return self.progress.update(sm_previous, sensory, error_s)  # type: ignore[union-attr]

    def state_dict(self) -> dict:
        return {
            "keys": self._keys.clone(),
            "history": self._history.clone(),
            "filled": self._filled,
            "cursor": self._cursor,
            "key_cursor": self._key_cursor,
            **({"progress": self.progress.state_dict()} if self.progress is not None else {}),
        }

    def load_state_dict(self, state: dict) -> None:
        self._keys, self._history = state["keys"].clone(), state["history"].clone()
        self._filled, self._cursor = state["filled"], state["cursor"]
        self._key_cursor = state["key_cursor"]
        if self.progress is not None:
            self.progress.load_state_dict(state["progress"])
