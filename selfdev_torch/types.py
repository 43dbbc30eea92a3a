"""Names and shapes shared by every part (docs/architecture.md, "Parts and contracts").

Shapes are written as comments: ``A`` agents, ``N`` candidates, ``D`` features.
"""

from __future__ import annotations

from typing import TypeAlias, Union

import torch

Tensor = torch.Tensor
# a predictor's recurrent state: None (stateless), a tensor (A, ...) or (A, N, ...), or a tuple of
# states (an LSTM's (h, c), an ensemble's members)
State: TypeAlias = Union[Tensor, tuple["State", ...], None]  # noqa: UP007 (recursive alias)

MOTOR = ("m_dpan", "m_dtilt")  # M(t), eq 2
SENSORY = ("i_dpan", "i_dtilt", "h_pan", "h_tilt")  # S(t), eq 1
SENSORIMOTOR = MOTOR + SENSORY  # SM(t), eq 3
MOTIVATION = ("P", "F", "sigma_idpan", "sigma_idtilt", "sigma_hpan", "sigma_htilt")  # eq 7

DIM_M, DIM_S, DIM_SM, DIM_MOTIV = len(MOTOR), len(SENSORY), len(SENSORIMOTOR), len(MOTIVATION)

# trajectory.npz, in this order (docs/architecture.md, "Outputs")
TRAJECTORY_KEYS = (
    *SENSORIMOTOR,
    "light_pan",
    "light_tilt",
    *MOTIVATION,
    "reward",
    "error_m",
    "error_s",
    "error_motiv",
)


class ConfigError(ValueError):
    """A config value that is not allowed; ``key`` names it, the message says what is allowed."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message

    def under(self, prefix: str) -> ConfigError:
        """The same error with its key placed under ``prefix`` (e.g. ``env``)."""
        return ConfigError(f"{prefix}.{self.key}" if prefix else self.key, self.message)


class NonFiniteError(FloatingPointError):
    """A NaN or inf appeared in a predictor or a motivation at a given step and agent."""
