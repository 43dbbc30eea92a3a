"""The self-developing device: prediction, motivation and actuation coupled (paper Figure 1)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from selfdev_torch.actuation import Actuation
from selfdev_torch.motivation import Motivation
from selfdev_torch.predictors.base import DEVICES, Devices, Predictor, squeeze_state
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import DIM_M, DIM_MOTIV, DIM_S, DIM_SM, ConfigError, Tensor

PredictorFactory = Callable[..., Predictor]


class Agent:
    """``A`` independent agents, each with its own Πm, Πs, Πmotiv, windows and random stream.

    One time step (docs/architecture.md, "One time step") is :meth:`act` then, once the
    environment has answered, :meth:`observe`. Internally everything is normalised to ``[0, 1]``
    by the environment's ``motor_ranges`` and ``sensory_ranges`` (:class:`Normalisation`);
    :meth:`act` returns the command in the environment's units.

    Args:
        predictors: factories for Πm, Πs, Πmotiv, called with
            ``(agents, in_dim, out_dim, rng, device)``.
        motivation: the :class:`Motivation` (it holds the reward).
        actuation: the :class:`Actuation`.
        motor_ranges: ``(2, 2)`` and sensory_ranges ``(4, 2)`` of the environment.
        rng: the agents' random streams; each part takes a named child stream.
    """

    def __init__(
        self,
        predictors: Devices,
        motivation: Motivation,
        actuation: Actuation,
        motor_ranges: Tensor,
        sensory_ranges: Tensor,
        rng: AgentRNG,
    ) -> None:
        self.agents, self.device = rng.agents, rng.device
        out_dims = OUT_DIMS._replace(motiv=len(motivation.variables))
        self.predictors = build_devices(predictors, rng, out_dims=out_dims)
        self.motivation, self.actuation = motivation, actuation
        self.normalisation = Normalisation(motor_ranges, sensory_ranges, self.device)
        self.root_rng = rng  # the population's streams: the environment takes its child too
        self.rng = rng.child("actuation")
        # the loop's variables, normalised; reset() starts them from S(0)
        self.s = torch.zeros(self.agents, DIM_S, device=self.device)  # S(t)
        self.motiv = torch.zeros(self.agents, len(motivation.variables), device=self.device)  # Motiv(t)
        self.sm = torch.zeros(self.agents, DIM_SM, device=self.device)  # SM(t) = [M(t), S(t)], set by act
        self.sm_previous: Tensor | None = None  # SM(t-1); None before the first step
        self.states = Devices(None, None, None)  # recurrent states of Πm, Πs, Πmotiv
        if motivation.needs_disagreement and not hasattr(self.predictors.s, "disagreement"):
            key = "predictability_from" if motivation.predictability_from == "disagreement" else "extra"
            message = "'disagreement' needs an ensemble Πs (predictor=ensemble or predictor@predictors.s=...)"
            raise ConfigError(f"motivation.{key}", message)

    def disagreement(self) -> dict[str, Tensor]:
        """``disagreement_<device> (A,)`` of each ensemble device, from its last ``learn``."""
        return {
            f"disagreement_{name}": predictor.disagreement
            for name, predictor in zip(DEVICES, self.predictors, strict=True)
            if hasattr(predictor, "disagreement")
        }

    def reset(self, sensory: Tensor) -> Tensor:
        """Start from ``S(0) (A, 4)``; returns ``Motiv(0) (A, 6 + extra)``."""
        self.s = self.normalisation.sensory(sensory)
        self.motiv = self.motivation.reset(self.agents, self.s)
        self.states = Devices(*(p.initial_state(self.agents) for p in self.predictors))
        self.sm_previous = None
        return self.motiv

    def act(self) -> tuple[Tensor, Tensor, Tensor]:
        """Chooses ``M(t)``; returns it in environment units ``(A, 2)``, its expected reward
        ``R (A,)`` and Πm's error on it ``(A,)`` (1 at ``t = 0``, before any prediction).

        Πm learns ``SM(t−1) → M(t)`` (eq 12) as soon as ``M(t)`` is known; its recurrent state
        is first advanced over ``SM(t−1)`` so that every rollout starts from the state after
        ``SM(t−1)``, as those of Πs and Πmotiv do.
        """
        states = self.states
        if self.sm_previous is not None:
            _, advanced = self.predictors.m.predict(self.sm_previous[:, None], states.m)
            states = states._replace(m=squeeze_state(advanced))
        command, expected = self.choose(states)
        if self.sm_previous is None:
            error_m = torch.ones(self.agents, device=self.device)
        else:
            error_m, state_m = self.predictors.m.learn(self.sm_previous, command, self.states.m)
            self.states = self.states._replace(m=state_m)
        self.sm = torch.cat([command, self.s], dim=-1)
        return self.normalisation.motor_units(command), expected, error_m

    def choose(self, states: Devices) -> tuple[Tensor, Tensor]:
        """The actuation's normalised ``M(t) (A, 2)`` and its ``R (A,)``, the rollouts starting
        from ``states``; on the steps the actuation mirrors, the move undoing the last one."""
        bounds = self.normalisation.reach(self.s) if self.actuation.reachable else None
        back = self._undo()
        undo = () if back is None else (back,)  # an actuation without warm-up moves never gets it
        return self.actuation.act(self.s, self.motiv, self.predictors, states, self.rng, bounds, *undo)

    def _undo(self) -> Tensor | None:
        """``−M(t−1)``, normalised, on the steps the actuation mirrors (``Actuation.mirrors``:
        its ``warmup_moves`` while Πmotiv warms up); otherwise ``None``."""
        mirrors = getattr(self.actuation, "mirrors", None)
        if mirrors is None or not mirrors(self.predictors.motiv.warmup_step()):
            return None
        return self.normalisation.motor(-self.normalisation.motor_units(self.sm[:, :DIM_M]))

    def observe(self, sensory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Takes ``S(t+1) (A, 4)``; returns ``Motiv(t+1)`` and the errors of Πs and Πmotiv.

        Πs learns ``SM(t) → S(t+1)`` (eq 13) and its error before the update is the ε of
        eq 4 (with ``predictability_from: disagreement``, its members' disagreement is used
        instead); the motivation then computes ``Motiv(t+1)`` and Πmotiv learns
        ``SM(t) → Motiv(t+1)`` (eq 14).
        """
        s_next = self.normalisation.sensory(sensory)
        error_s, state_s = self.predictors.s.learn(self.sm, s_next, self.states.s)
        spread = getattr(self.predictors.s, "disagreement", None)
        uncertainty = spread if self.motivation.predictability_from == "disagreement" else None
        motiv = self.motivation.update(self.sm, s_next, error_s, uncertainty, spread)
        error_motiv, state_motiv = self.predictors.motiv.learn(self.sm, motiv, self.states.motiv)
        self.states = self.states._replace(s=state_s, motiv=state_motiv)
        self.s, self.motiv, self.sm_previous = s_next, motiv, self.sm
        return motiv, error_s, error_motiv

    def state_dict(self) -> dict:
        """Everything the next step depends on (for a checkpoint): each part's own state and
        the loop's tensors; the actuation's too if it has any."""
        state = {
            "predictors": {
                name: p.state_dict() for name, p in zip(Devices._fields, self.predictors, strict=True)
            },
            "motivation": self.motivation.state_dict(),
            "rng": self.rng.state_dict(),
            "states": tuple(self.states),
            "s": self.s,
            "motiv": self.motiv,
            "sm": getattr(self, "sm", None),
            "sm_previous": self.sm_previous,
        }
        if hasattr(self.actuation, "state_dict"):
            state["actuation"] = self.actuation.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        for name, predictor in zip(Devices._fields, self.predictors, strict=True):
            predictor.load_state_dict(state["predictors"][name])
        self.motivation.load_state_dict(state["motivation"])
        self.rng.load_state_dict(state["rng"])
        if "actuation" in state:
            self.actuation.load_state_dict(state["actuation"])  # type: ignore[attr-defined]
        self.states = Devices(*state["states"])
        self.s, self.motiv, self.sm_previous = state["s"], state["motiv"], state["sm_previous"]
        if state["sm"] is not None:
            self.sm = state["sm"]


class Normalisation:
    """``M`` and ``S`` mapped to ``[0, 1]`` as ``(x − low) / span`` by the environment's
    ``motor_ranges (2, 2)`` and ``sensory_ranges (4, 2)``; ``Motiv`` is already in ``[0, 1]``.
    The agent and the prequential replay (:mod:`selfdev_torch.prequential`) both use it."""

    def __init__(self, motor_ranges: Tensor, sensory_ranges: Tensor, device: torch.device) -> None:
        ranges = torch.cat([motor_ranges, sensory_ranges]).to(device)  # (6, 2)
        self.low, self.span = ranges[:, 0], ranges[:, 1] - ranges[:, 0]
        # their parts, sliced once: a step calls these a few times, a slice is an op each time
        self._low_m, self._span_m = self.low[:DIM_M], self.span[:DIM_M]
        self._low_s, self._span_s = self.low[DIM_M:], self.span[DIM_M:]
        self._span_h = self.span[DIM_M + 2 :]

    def motor(self, m: Tensor) -> Tensor:
        """``M (..., 2)`` in the environment's units → normalised."""
        return (m - self._low_m) / self._span_m

    def sensory(self, s: Tensor) -> Tensor:
        """``S (..., 4)`` in the environment's units → normalised."""
        return (s - self._low_s) / self._span_s

    def motor_units(self, m: Tensor) -> Tensor:
        """A normalised ``M (..., 2)`` → the environment's units."""
        return self._low_m + m * self._span_m

    def reach(self, s: Tensor) -> tuple[Tensor, Tensor]:
        """The normalised commands ``(A, 2)`` that move the head exactly onto its lower and upper
        limits from the normalised ``S (A, 4)``. ``h`` is normalised by its declared range, the
        head's range, so the limits are ``h = 0`` and ``h = 1``: moves of ``−h`` and ``1 − h``
        of that range."""
        head = s[:, 2:]
        return self.motor(-head * self._span_h), self.motor((1.0 - head) * self._span_h)


OUT_DIMS = Devices(m=DIM_M, s=DIM_S, motiv=DIM_MOTIV)  # Πm predicts M, Πs S, Πmotiv the paper's Motiv


def build_devices(
    factories: Devices, rng: AgentRNG, names: tuple[str, ...] = DEVICES, out_dims: Devices = OUT_DIMS
) -> Devices:
    """Πm, Πs, Πmotiv for ``rng.agents`` agents: ``factory(agents, 6, out_dim, rng, device)``, each
    on its own child stream ``predictor_<name>``. Devices not in ``names`` are left ``None``.
    ``out_dims``: Πmotiv's is the motivation's number of variables."""
    built: list[Predictor | None] = []
    for name, factory, out_dim in zip(DEVICES, factories, out_dims, strict=True):
        if name not in names:
            built.append(None)
            continue
        child = rng.child(f"predictor_{name}")
        try:
            built.append(factory(rng.agents, DIM_SM, out_dim, child, rng.device))
        except ConfigError as error:
            raise error.under(name) from None
    return Devices(*built)
