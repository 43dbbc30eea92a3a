"""The neural devices' cells and their gradients written by hand (the fast step's, fast/neural.py).

Each forward keeps what its gradient needs; each gradient is the backward of
:meth:`NeuralPredictor._step`'s loss as autograd computes it (the backward of ``baddbmm``,
``tanh``, the gates' products and ``chunk``: the same kernels in the same order, so the same
numbers), for the Elman, GRU, LSTM (``bptt = 1``) and MLP.
"""

from __future__ import annotations

from typing import Any

import torch

from selfdev_torch.predictors.base import per_candidate
from selfdev_torch.predictors.neural import MLP, NeuralPredictor, linear
from selfdev_torch.predictors.recurrent import GRU, LSTM, Elman
from selfdev_torch.types import State, Tensor

Grads = list[Tensor]
Weights = dict[str, Tensor]


def forward(p: NeuralPredictor, x: Tensor, state: State, w: Weights | None = None) -> tuple[Any, ...]:
    """The eager ``cell`` of standardised ``x (A, B, D_in)``, keeping what the gradient needs:
    ``(y, inputs, ..., state)``: a recurrent network's last item is its new state. ``w``: the
    weights by name (default ``p.params``; the compiled step passes its own)."""
    w = p.params if w is None else w
    if isinstance(p, GRU):
        return _gru_forward(w, x, state)
    if isinstance(p, LSTM):
        return _lstm_forward(w, x, state)
    if isinstance(p, Elman):
        h0 = per_candidate(state, x.shape[1])
        h = torch.tanh(linear(x, w["weight_ih"], w["bias_ih"]) + linear(h0, w["weight_hh"], w["bias_hh"]))
        return linear(h, w["weight_out"], w["bias_out"]), x, h0, h
    assert isinstance(p, MLP)
    activations = [x]
    for i in range(p.layers):
        activations.append(torch.tanh(linear(activations[-1], w[f"weight_{i}"], w[f"bias_{i}"])))
    return linear(activations[-1], w["weight_out"], w["bias_out"]), *activations


def gradients(p: NeuralPredictor, cache: tuple[Any, ...], target: Tensor, w: Weights | None = None) -> Grads:
    """The gradient of :meth:`NeuralPredictor._step`'s loss, ``½·mean((y − target)²)`` over pairs
    and features (``target`` standardised), for each weight in ``p.params``' order, as autograd
    computes it.

    ``dy = (y − t) / (B·D)`` (autograd's ``(½ / n) · 2·(y − t)``: the same number, doubling is
    exact); ``linear``'s backward: ``∂W = (xᵀ dy)ᵀ``, ``∂b = Σ_B dy``, ``∂x = dy W``; ``tanh``'s
    is ``tanh_backward``.
    """
    y = cache[0]
    dy = (y - target) * (1.0 / (y.shape[1] * y.shape[2]))
    w = p.params if w is None else w
    if isinstance(p, GRU):
        return _gru_gradients(w, cache, dy)
    if isinstance(p, LSTM):
        return _lstm_gradients(w, cache, dy)
    if isinstance(p, Elman):
        _, x, h0, h = cache
        dpre = torch.ops.aten.tanh_backward(_bmm(dy, w["weight_out"]), h)
        g_ih, g_hh, g_out = _weight(x, dpre), _weight(h0, dpre), _weight(h, dy)
        return [g_ih, g_hh, dpre.sum(1), dpre.sum(1), g_out, dy.sum(1)]
    assert isinstance(p, MLP)
    activations = cache[1:]
    grads = {"weight_out": _weight(activations[-1], dy), "bias_out": dy.sum(1)}
    delta = _bmm(dy, w["weight_out"])
    for i in reversed(range(p.layers)):
        delta = torch.ops.aten.tanh_backward(delta, activations[i + 1])
        grads[f"weight_{i}"], grads[f"bias_{i}"] = _weight(activations[i], delta), delta.sum(1)
        if i > 0:
            delta = _bmm(delta, w[f"weight_{i}"])
    return [grads[name] for name in w]


def _gru_forward(w: Weights, x: Tensor, state: State) -> tuple[Any, ...]:
    """:meth:`GRU.recur` and the readout, the same ops, keeping what :func:`_gru_gradients` needs."""
    h0 = per_candidate(state, x.shape[1])
    gi, gh = linear(x, w["weight_ih"], w["bias_ih"]), linear(h0, w["weight_hh"], w["bias_hh"])
    i_r, i_z, i_n = gi.chunk(3, -1)
    h_r, h_z, h_n = gh.chunk(3, -1)
    t_r, t_z = torch.tanh(0.5 * (i_r + h_r)), torch.tanh(0.5 * (i_z + h_z))  # recurrent.sigmoid's
    r, z = 0.5 + 0.5 * t_r, 0.5 + 0.5 * t_z
    n = torch.tanh(i_n + r * h_n)
    keep = 1.0 - z
    h = keep * n + z * h0
    return linear(h, w["weight_out"], w["bias_out"]), x, h0, (t_r, t_z, r, keep, n, h_n), h


def _gru_gradients(w: Weights, cache: tuple[Any, ...], dy: Tensor) -> Grads:
    """The GRU's backward as autograd runs it (``sigmoid(u) = ½ + ½·tanh(½u)``, chunks joined by
    ``cat``; a gradient reaching a tensor along two paths is their sum, which commutes)."""
    _, x, h0, (t_r, t_z, r, keep, n, h_n), h = cache
    dh = _bmm(dy, w["weight_out"])
    dz = (dh * n).neg() + dh * h0
    dpre_n = torch.ops.aten.tanh_backward(dh * keep, n)
    du_r = torch.ops.aten.tanh_backward((dpre_n * h_n) * 0.5, t_r) * 0.5
    du_z = torch.ops.aten.tanh_backward(dz * 0.5, t_z) * 0.5
    dgi = torch.cat([du_r, du_z, dpre_n], -1)
    dgh = torch.cat([du_r, du_z, dpre_n * r], -1)
    return [_weight(x, dgi), _weight(h0, dgh), dgi.sum(1), dgh.sum(1), _weight(h, dy), dy.sum(1)]


def _lstm_forward(w: Weights, x: Tensor, state: State) -> tuple[Any, ...]:
    """:meth:`LSTM.recur` and the readout, the same ops, keeping what :func:`_lstm_gradients` needs."""
    assert isinstance(state, tuple)
    h0, c0 = (per_candidate(s, x.shape[1]) for s in state)
    gi, gh = linear(x, w["weight_ih"], w["bias_ih"]), linear(h0, w["weight_hh"], w["bias_hh"])
    i, f, g, o = (gi + gh).chunk(4, -1)
    t_i, t_f, t_o = torch.tanh(0.5 * i), torch.tanh(0.5 * f), torch.tanh(0.5 * o)  # recurrent.sigmoid's
    s_i, s_f, s_o = 0.5 + 0.5 * t_i, 0.5 + 0.5 * t_f, 0.5 + 0.5 * t_o
    t_g = torch.tanh(g)
    c = s_f * c0 + s_i * t_g
    t_c = torch.tanh(c)
    h = s_o * t_c
    saved = (c0, t_i, t_f, t_o, s_i, s_o, t_g, t_c)
    return linear(h, w["weight_out"], w["bias_out"]), x, h0, saved, h, (h, c)


def _lstm_gradients(w: Weights, cache: tuple[Any, ...], dy: Tensor) -> Grads:
    """The LSTM's backward as autograd runs it (the output reads ``h``; ``c`` reaches the loss
    only through ``h``)."""
    _, x, h0, (c0, t_i, t_f, t_o, s_i, s_o, t_g, t_c), h, _ = cache
    dh = _bmm(dy, w["weight_out"])
    dc = torch.ops.aten.tanh_backward(dh * s_o, t_c)
    d_o = torch.ops.aten.tanh_backward((dh * t_c) * 0.5, t_o) * 0.5
    d_f = torch.ops.aten.tanh_backward((dc * c0) * 0.5, t_f) * 0.5
    d_i = torch.ops.aten.tanh_backward((dc * t_g) * 0.5, t_i) * 0.5
    d_g = torch.ops.aten.tanh_backward(dc * s_i, t_g)
    gates = torch.cat([d_i, d_f, d_g, d_o], -1)
    bias = gates.sum(1)
    return [_weight(x, gates), _weight(h0, gates), bias, bias, _weight(h, dy), dy.sum(1)]


def _weight(x: Tensor, delta: Tensor) -> Tensor:
    """``∂W`` of ``linear(x, W, b)`` for the upstream ``delta``: ``baddbmm``'s ``batch2`` gradient."""
    if torch.compiler.is_compiling():  # see _bmm
        return (delta[..., :, None] * x[..., None, :]).sum(1)
    return x.transpose(1, 2).bmm(delta).transpose(1, 2)


def _bmm(a: Tensor, b: Tensor) -> Tensor:
    """``a (A, N, K) @ b (A, K, M)``; compiled (``compile=true``), a product and sum that inductor
    fuses into its own loops instead of a ``bmm`` call per use (the calls dominated at 1 agent)."""
    if torch.compiler.is_compiling():
        return (a[..., :, :, None] * b[:, None]).sum(-2)
    return a.bmm(b)
