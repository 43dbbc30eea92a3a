"""Linear predictor trained by recursive least squares (exact online least squares)."""

from __future__ import annotations

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, mean_abs_error
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor


class RLS(Predictor):
    """``y = Wᵀ [x, 1]``, with ``W`` the exact (exponentially weighted) least-squares solution.

    After the pairs ``(x_1, y_1) … (x_t, y_t)``, ``W`` minimises
    ``Σ_j λ^(t−j) |y_j − Wᵀφ_j|² + λ^t δ |W|²`` with ``φ = [x, 1]``; the standard update is

        k = P φ / (λ + φᵀ P φ),   W ← W + k (y − Wᵀφ)ᵀ,   P ← (P − k φᵀ P) / λ,

    starting from ``W = 0`` and ``P = I / δ``. With ``λ = 1`` this is ridge regression on all the
    data seen, i.e. batch least squares as ``δ → 0``. Stateless.

    Args:
        forgetting: λ in ``(0, 1]``; the memory spans about ``1 / (1 − λ)`` steps.
        delta: δ > 0, the initial regularisation.
    """

    def __init__(
        self,
        agents: int,
        in_dim: int,
        out_dim: int,
        rng: AgentRNG,
        device: torch.device,
        forgetting: float = 0.99,
        delta: float = 1e-2,
    ) -> None:
        super().__init__(agents, in_dim, out_dim, rng, device)
        self.forgetting = checks.number("forgetting", forgetting, 0.0, 1.0, open_low=True)
        self.delta = checks.number("delta", delta, 0.0, open_low=True)
        eye = torch.eye(in_dim + 1, device=self.device)
        self.P = (eye / self.delta).expand(agents, -1, -1).clone()  # (A, D+1, D+1)
        self.W = torch.zeros(agents, in_dim + 1, out_dim, device=self.device)  # (A, D+1, D_out)

    @staticmethod
    def features(x: Tensor) -> Tensor:
        return torch.cat([x, torch.ones_like(x[..., :1])], dim=-1)

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        return self.features(x) @ self.W, state

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        phi = self.features(x)[:, :, None]  # (A, D+1, 1)
        prediction = (phi.transpose(1, 2) @ self.W)[:, 0]  # (A, D_out)
        p_phi = self.P @ phi  # (A, D+1, 1)
        gain = p_phi / (self.forgetting + phi.transpose(1, 2) @ p_phi)  # (A, D+1, 1)
        self.W = self.W + gain @ (target - prediction)[:, None, :]
        P = (self.P - gain @ p_phi.transpose(1, 2)) / self.forgetting
        self.P = 0.5 * (P + P.transpose(1, 2))  # keep it symmetric against round-off
        return mean_abs_error(prediction, target), state

    def state_dict(self) -> dict:
        return {"P": self.P.clone(), "W": self.W.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.P, self.W = state["P"].clone(), state["W"].clone()
