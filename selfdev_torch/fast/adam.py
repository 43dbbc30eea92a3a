"""Adam(W)'s arithmetic in the compiled training graph (fast/compiled.py): ``torch.optim.Adam``'s
single-tensor update written on tensors, its step-dependent factors handed in as tensors so one
graph serves every step (eqs 12-14's weight update, with the optimizer the online training uses)."""

from __future__ import annotations

import torch

from selfdev_torch.predictors.neural import NeuralPredictor
from selfdev_torch.types import Tensor


def hyper(p: NeuralPredictor) -> tuple[float, float, float, float, float]:
    """Adam(W)'s ``lr, β1, β2, eps, weight_decay`` of device ``p``."""
    group = p.optimizer.param_groups[0]
    (beta1, beta2) = group["betas"]
    return group["lr"], beta1, beta2, group["eps"], group["weight_decay"]


def step_sizes(hyper: tuple[float, ...], steps: int, updates: int) -> list[list[float]]:
    """Adam's ``−lr / (1 − β1^t)`` and ``√(1 − β2^t)`` of the ``updates`` updates after ``steps``,
    in Python floats as ``_single_tensor_adam`` computes them. Made before the graph and handed
    in as a tensor: made in it, inductor inlined the float64 ``pow`` into every weight's loop
    (libm's ``pow`` per weight, ~7% of the plain 1,024-agent step: docs/speed.md)."""
    lr, beta1, beta2 = hyper[:3]
    counts = [float(steps + 1 + u) for u in range(updates)]
    return [[-(lr / (1 - beta1**t)) for t in counts], [(1 - beta2**t) ** 0.5 for t in counts]]


def update_(hyper: tuple[float, ...], args: dict, grads: list[Tensor], size: Tensor, root: Tensor) -> None:
    """:func:`update` in place, on a device's weights and moments ``args`` (the online update,
    outside the loop: no copies)."""
    lr, beta1, beta2, eps, decay = hyper
    for param, grad, avg, square in zip(args["params"], grads, args["avgs"], args["squares"], strict=True):
        if decay != 0:
            param.mul_(1 - lr * decay)
        avg.lerp_(grad, 1 - beta1)
        square.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
        param.add_(size * (avg / (square.sqrt() / root + eps)))


def update(hyper: tuple[float, ...], moments: Tensor, grad: Tensor, size: Tensor, root: Tensor) -> Tensor:
    """One Adam(W) update (``_single_tensor_adam``'s arithmetic, out of place) of the weights,
    averages and squares ``moments (3, ...)`` with the step size ``size = −lr / (1 − β1^t)`` and
    ``root = √(1 − β2^t)`` given as tensors (one graph for every t); returns the new ones."""
    lr, beta1, beta2, eps, decay = hyper
    param, avg, square = moments
    if decay != 0:
        param = param * (1 - lr * decay)
    avg = avg.lerp(grad, 1 - beta1)
    square = (square * beta2).addcmul(grad, grad, value=1 - beta2)
    return torch.stack([param + size * (avg / (square.sqrt() / root + eps)), avg, square])
