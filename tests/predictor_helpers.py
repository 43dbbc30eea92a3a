"""Helpers shared by the predictor tests."""

from __future__ import annotations

from functools import partial

import torch

from selfdev_torch.predictors.neural import PLAIN, NeuralPredictor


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


def check_round_trip(source, state, target, xs, ys, tmp_path=None) -> None:
    """Load ``source``'s state dict into ``target`` (through a file if ``tmp_path``); both must then
    predict and learn identically on the pairs ``xs -> ys``."""
    saved = source.state_dict()
    if tmp_path is not None:
        torch.save(saved, tmp_path / "predictor.pt")
        saved = torch.load(tmp_path / "predictor.pt", weights_only=False)
    target.load_state_dict(saved)
    assert_same(target.state_dict(), source.state_dict())
    state_t = state
    for x, y in zip(xs, ys, strict=True):
        query = torch.rand(x.shape[0], 3, source.in_dim)
        assert torch.equal(source.predict(query, state)[0], target.predict(query, state_t)[0])
        error_s, state = source.learn(x, y, state)
        error_t, state_t = target.learn(x, y, state_t)
        assert torch.equal(error_s, error_t)
        assert_same(state_t, state)
    assert_same(target.state_dict(), source.state_dict())


IN_DIM = 6  # SM: 2 motor + 4 sensory
OUT_DIMS = {"m": 2, "s": 4, "motiv": 6}  # Πm: 6→2, Πs: 6→4, Πmotiv: 6→6


def data(steps: int, agents: int, out_dim: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs ``(steps, A, 6)`` and targets ``(steps, A, D)`` uniform in [0, 1)."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, agents, IN_DIM, generator=g), torch.rand(steps, agents, out_dim, generator=g)


def tmap(f, state):
    """``f`` applied to every tensor of a state: ``None``, a tensor or (nested) tuples of them."""
    if state is None:
        return None
    if isinstance(state, tuple):
        return tuple(tmap(f, s) for s in state)
    return f(state)


def agent_slice(value, agent: int):
    """Agent ``agent``'s part of a state dict: every tensor with an agent dimension sliced."""
    if isinstance(value, torch.Tensor):
        return value[agent : agent + 1] if value.dim() > 0 else value
    if isinstance(value, dict):
        return {k: agent_slice(v, agent) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(agent_slice(v, agent) for v in value)
    return value


def paper_training(cls, kwargs: dict) -> dict:
    """``kwargs`` for ``cls`` with the neural base's options off (``PLAIN``) and SGD at ``lr``
    (0.1 unless given) unless an optimizer is given: the paper's one step per pair on raw
    values, which the torch.nn and autograd references here reproduce."""
    if not (isinstance(cls, type) and issubclass(cls, NeuralPredictor)):
        return kwargs
    out = {**PLAIN, **kwargs}
    if "optimizer" not in out:
        out["optimizer"] = partial(torch.optim.SGD, lr=out.pop("lr", 0.1))
    return out


def plain_member(cls, **kwargs):
    """An ensemble member factory with the paper's training (:func:`paper_training`)."""
    return partial(cls, **paper_training(cls, kwargs))
