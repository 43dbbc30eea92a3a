"""``compile=true``: the step's errors and the motivation of eqs 4-7 in the training's graph.

After the environment's step the agent's Python made the three devices' errors on their pairs
(from the choice graph's predictions) and :meth:`Motivation.update` (about 40 small ops, a
tenth of one agent's compiled step); here they are made in the training graph
(:class:`selfdev_torch.fast.compiled.CompiledTraining`), before the learn, whose Πmotiv target
``Motiv(t+1)`` they give. The motivation's windows are its own tensors, written in place; its
cursors stay Python ints (its checkpoint's), advanced by :meth:`Motivation.advance`, as
:meth:`Motivation.update` advances them, and handed in as a tensor. With ``extra`` variables
the motivation runs eagerly.
"""

from __future__ import annotations

import torch

from selfdev_torch.motivation import Motivation, familiarity, predictability, stability, transition_key
from selfdev_torch.predictors.base import mean_abs_error
from selfdev_torch.types import Tensor


def applies(motivation: Motivation) -> bool:
    """Whether the motivation is made in the graph: eqs 4-7 alone (no ``extra`` variables)."""
    return type(motivation) is Motivation and not motivation.extra


def motivated(
    m: Motivation, windows: tuple[Tensor, Tensor], sm: Tensor, s_next: Tensor, error_s: Tensor, at: Tensor
) -> Tensor:
    """:meth:`Motivation.update` in the graph: ``Motiv(t+1)`` from ``SM(t)``, ``S(t+1)`` and Πs's
    error (eqs 4-7); ``windows``: the keys ``(A, T_f)`` and history ``(A, T_s, 4)``, written in
    place; ``at``: :meth:`Motivation.advance`'s three. The history's mean is over its filled slots, the first
    ``filled`` while it fills (a mask, one graph for every count)."""
    keys, history = windows
    key_cursor, cursor, filled = at.unbind()
    p = predictability(error_s, m.error_scale)
    # the key's powers by a product, exact in int64 (a scalar's power of a tensor, the eager
    # _powers', has no C++ wrapper form in inductor: the graph failed)
    bins = torch.full((sm.shape[-1] + s_next.shape[-1],), m.familiarity_bins, device=at.device)
    key = transition_key(sm, s_next, m.familiarity_bins, bins.cumprod(0) // m.familiarity_bins)
    keys.index_copy_(1, key_cursor.view(1), key[:, None])
    f = familiarity(keys, key)
    window = history.shape[1]
    seen = torch.arange(window, device=at.device) < filled
    mean = (history * seen[:, None]).sum(1) / filled.clamp(max=window)
    sigma = stability(s_next, mean, m.stability_scale)
    history.index_copy_(1, cursor.view(1), s_next[:, None])
    return torch.cat([torch.stack([p, f], dim=-1), sigma], dim=-1)


def errors(predicted: list[Tensor], targets: list[Tensor]) -> list[Tensor]:
    """Each device's error (:func:`mean_abs_error`): prediction ``(A, 1, D)``, target ``(A, D)``."""
    return [mean_abs_error(y[:, 0], target) for y, target in zip(predicted, targets, strict=True)]


def observe(m: Motivation, devices: list[dict], at: Tensor, observed: tuple) -> tuple[list[dict], tuple]:
    """The training graph's start (module doc): the devices' errors and ``Motiv(t+1)``, set as
    Πmotiv's target in its ``devices`` arguments (compiled.py's ``_device_args``, its target
    ``None``). ``observed``: the motivation's windows and the choice's predictions of the pairs.
    Returns the arguments and ``(Motiv(t+1), ε_s, ε_motiv, ε_m)``."""
    windows, predicted = observed
    (x_s, s_next), (x_motiv, _) = devices[1]["value"], devices[2]["value"]
    error_m, error_s = errors(predicted[:2], [devices[0]["value"][1], s_next])
    motiv = motivated(m, windows, x_s, s_next, error_s, at)
    (error_motiv,) = errors(predicted[2:], [motiv])
    return [*devices[:2], {**devices[2], "value": (x_motiv, motiv)}], (motiv, error_s, error_motiv, error_m)
