"""Helpers shared by the predictor tests."""

from __future__ import annotations

import torch


def run_learn(predictor, xs: torch.Tensor, ys: torch.Tensor, state=None):
    """Feeds the pairs ``xs[t] -> ys[t]`` to ``learn``; returns the errors ``(steps, A)`` and the state."""
    state = predictor.initial_state(xs.shape[1]) if state is None else state
    errors = []
    for x, y in zip(xs, ys, strict=True):
        error, state = predictor.learn(x, y, state)
        errors.append(error)
    return torch.stack(errors), state


def assert_same(a, b):
    """Nested dicts/lists/tuples/tensors equal exactly."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    else:
        assert a == b
