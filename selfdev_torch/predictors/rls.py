"""Linear predictor trained by recursive least squares (exact online least squares)."""

from __future__ import annotations

import torch

from selfdev_torch import checks
from selfdev_torch.predictors.base import Predictor, mean_abs_error
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import State, Tensor

Update = tuple[Tensor, Tensor]  # an RLS update: the gain k (A, D+1, 1) and P after it (A, D+1, D+1)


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
        error, _ = self.learn_features(self.features(x)[:, :, None], target)
        return error, state

    def learn_features(
        self, phi: Tensor, target: Tensor, update: Update | None = None
    ) -> tuple[Tensor, Update]:
        """:meth:`learn` of the features ``φ (A, D+1, 1)``; returns the error before it and the
        update :meth:`update_of` made, or took as ``update`` (the fast step's: another device's on the
        same ``φ`` from the same ``P``, so the same numbers). ``bmm``, not ``@``: the same kernel,
        without ``matmul``'s five dispatched ops around it."""
        prediction = torch.bmm(phi.transpose(1, 2), self.W)[:, 0]  # (A, D_out)
        gain, self.P = self.update_of(phi) if update is None else update
        self.W = self.W + torch.bmm(gain, (target - prediction)[:, None, :])
        return mean_abs_error(prediction, target), (gain, self.P)

    def update_of(self, phi: Tensor) -> Update:
        """The gain ``k (A, D+1, 1)`` of the features ``φ (A, D+1, 1)`` and the ``P`` after them."""
        p_phi = torch.bmm(self.P, phi)  # (A, D+1, 1)
        gain = p_phi / (self.forgetting + torch.bmm(phi.transpose(1, 2), p_phi))
        P = (self.P - torch.bmm(gain, p_phi.transpose(1, 2))) / self.forgetting
        return gain, 0.5 * (P + P.transpose(1, 2))  # kept symmetric against round-off

    def state_dict(self) -> dict:
        return {"P": self.P.clone(), "W": self.W.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.P, self.W = state["P"].clone(), state["W"].clone()
