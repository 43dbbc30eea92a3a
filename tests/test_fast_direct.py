"""Compiled graphs called without dynamo after their first call (selfdev_torch/fast/direct.py).

Each test compiles a small function (seconds; from the compile cache later).
"""

from __future__ import annotations

import importlib.util
import sys
from typing import NamedTuple

import pytest
import torch

from selfdev_torch.fast import direct

pytestmark = pytest.mark.usefixtures("one_thread_module")


class Pair(NamedTuple):
    low: torch.Tensor
    high: torch.Tensor


class Holder:
    """Tensors read through attributes, as the choice reads the agent's."""

    def __init__(self) -> None:
        self.weight = torch.arange(6.0).reshape(2, 3)
        self.ring = torch.zeros(4, 3)
        self.calls = 0

    def step(self, x: torch.Tensor, parts: dict, slot: torch.Tensor) -> tuple:
        self.ring.index_copy_(0, slot, x[None])  # an input updated in place
        y = x * self.weight + parts["shift"][0]
        return y.sum(0), [Pair(y.min(0).values, y.max(0).values), {"mean": y.mean()}]

    def counting(self, x: torch.Tensor) -> torch.Tensor:
        self.calls += 1  # a store on an object the graph did not make
        return x + 1


def _compiled(function):
    return direct.Direct(function, {"size_asserts": False})


def _args(seed: int, slot: int = 0) -> tuple:
    generator = torch.Generator().manual_seed(seed)
    return (
        torch.randn(3, generator=generator),
        {"shift": [torch.randn(3, generator=generator)]},
        torch.tensor([slot]),
    )


def test_a_graph_is_called_directly_after_its_first_call_with_the_same_results():
    eager, holder = Holder(), Holder()
    graph = _compiled(holder.step)
    for seed in range(4):
        x, parts, slot = _args(seed, seed)
        expected, got = eager.step(x, parts, slot), graph(x, parts, slot)
        torch.testing.assert_close(got, expected, rtol=0.0, atol=1e-6)
        assert isinstance(got[1][0], Pair) and got[1][1].keys() == {"mean"}
        if seed == 0:  # from here, dynamo is not called
            assert set(graph.calls) == {torch.get_num_threads()}
            graph.compiled = None
    torch.testing.assert_close(holder.ring, eager.ring, rtol=0.0, atol=0.0)  # in-place writes kept
    holder.weight.mul_(2.0)  # a tensor read through an attribute is read at each call
    eager.weight.mul_(2.0)
    torch.testing.assert_close(graph(*_args(9)), eager.step(*_args(9)), rtol=0.0, atol=1e-6)


def test_a_direct_call_on_other_tensors_than_the_compiled_ones_is_an_error():
    graph = _compiled(Holder().step)
    graph(*_args(0))
    x, parts, slot = _args(1)
    with pytest.raises(RuntimeError, match=r"L\['x'\].*size mismatch"):
        graph(torch.randn(4), parts, slot)
    with pytest.raises(RuntimeError, match=r"L\['parts'\]\['shift'\]\[0\].*dtype"):
        graph(x, {"shift": [parts["shift"][0].double()]}, slot)
    with pytest.raises(RuntimeError, match="global state"), torch.no_grad():  # compiled with grad mode on
        graph(x, parts, slot)


def test_a_graph_whose_call_stores_on_an_outside_object_goes_on_through_dynamo():
    """Dynamo's bytecode makes the graph's Python side effects after it: a direct call would
    skip them, so such a graph is never called directly."""
    holder = Holder()
    graph = _compiled(holder.counting)
    for _ in range(3):
        graph(torch.ones(2))
    assert holder.calls == 3 and not graph.calls


def test_without_dynamos_internals_a_graph_is_called_through_torch_compile(monkeypatch):
    # a torch that moved an internal the direct call reads: the module still imports, unavailable
    spec = importlib.util.find_spec(direct.__name__)
    assert spec is not None and spec.loader is not None
    moved = importlib.util.module_from_spec(spec)
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "torch._dynamo.side_effects", None)  # its import an ImportError
        spec.loader.exec_module(moved)
    assert moved.AVAILABLE is False and direct.AVAILABLE is True
    monkeypatch.setattr(direct, "AVAILABLE", False)
    eager, holder = Holder(), Holder()
    graph = direct.compiled(holder.step, {"size_asserts": False})
    assert not isinstance(graph, direct.Direct)
    for seed in range(2):
        torch.testing.assert_close(
            graph(*_args(seed, seed)), eager.step(*_args(seed, seed)), rtol=0.0, atol=1e-6
        )
    torch.testing.assert_close(holder.ring, eager.ring, rtol=0.0, atol=0.0)
    monkeypatch.setattr(direct, "AVAILABLE", True)
    assert isinstance(direct.compiled(holder.step, {}), direct.Direct)
