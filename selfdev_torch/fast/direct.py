"""A ``torch.compile``'d graph called without dynamo after its first call at a thread count.

Each call through dynamo runs its frame evaluation (the cache lookup, even with the guards
skipped), the transformed bytecode that gathers the graph's inputs from the arguments and
rebuilds the result: about a fifth of one agent's compiled step (docs/speed.md). Here dynamo
compiles as before (the same inductor options, so the same persistent cache entries), through
a backend that keeps what it compiled: the callable AOTAutograd and inductor made (its runtime
wrapper kept: it writes the inputs' in-place updates back), and the source of each of the
graph's inputs (``L['self'].agent.s``...), made into one function that reads them from the
arguments. Later calls at that thread count read the inputs with it, check them against the
compiled ones (sizes, strides, dtypes, device: :class:`TensorGuards`, in C++; a mismatch is
an error) and the global state dynamo guards (grad mode and the like), call the callable and
rebuild the result from its outputs. What the skipped guards also checked, Python constants
the graph read, is fixed for the run, as :func:`selfdev_torch.fast.compiled._checked` argues.
"""

from __future__ import annotations

import re
from typing import Any

import torch
from torch.utils._pytree import TreeSpec, tree_flatten, tree_unflatten

try:  # dynamo's internals, which a torch release may move: without them, torch.compile's own call
    from torch._C._dynamo.guards import GlobalStateGuard, TensorGuards
    from torch._dynamo.guards import _get_closure_vars
    from torch._dynamo.side_effects import AttributeMutationNew, ValueMutationNew
    from torch._dynamo.symbolic_convert import InstructionTranslator

    AVAILABLE = True
except ImportError:  # pragma: no cover - the torch of the tests has them
    AVAILABLE = False


def compiled(function: Any, options: dict[str, Any]) -> Any:
    """:class:`Direct` of ``function``; where this torch moved the dynamo internals it needs,
    ``torch.compile``'s own call (the same graph, a little slower for one agent)."""
    if not AVAILABLE:
        return torch.compile(function, fullgraph=True, dynamic=False, options=options)
    return Direct(function, options)


class Captured:
    """What the backend kept of one compile: the graph's callable and its inputs' sources."""

    def __init__(self, graph: Any, sources: list[str], examples: list[torch.Tensor], outputs: int) -> None:
        self.graph, self.sources, self.outputs, self.examples = graph, sources, outputs, examples
        self.guards = TensorGuards(
            *examples,
            dynamic_dims_sizes=[list(t.shape) for t in examples],  # type: ignore[misc]  # each size checked
            dynamic_dims_strides=[list(t.stride()) for t in examples],  # type: ignore[misc]
        )
        self.state = GlobalStateGuard()  # grad mode, autocast...: as at the compile


class Direct:
    """``function`` compiled (``fullgraph``, shapes fixed, inductor ``options``), called directly
    once called through dynamo at the present thread count (module doc)."""

    def __init__(self, function: Any, options: dict[str, Any]) -> None:
        self.function, self.options = function, options
        self.compiled = torch.compile(function, backend=self._backend, fullgraph=True, dynamic=False)
        self.calls: dict[int, tuple[Any, Captured, Any]] = {}  # thread count -> (inputs, capture, result)
        self.kept: list[Captured] = []  # the backend's compiles in the present call
        func = getattr(function, "__func__", function)
        code = func.__code__
        self.names = code.co_varnames[: code.co_argcount]  # the frame's locals dynamo's sources name
        bound = getattr(function, "__self__", None)
        self.bound = () if bound is None else (bound,)  # a method's self, its first local
        self.globals = {**_get_closure_vars(), **func.__globals__, "G": func.__globals__}

    def _backend(self, gm: torch.fx.GraphModule, examples: list[torch.Tensor]) -> Any:
        """Inductor's compile of dynamo's graph, as ``torch.compile(options=...)`` makes it, kept."""
        graph = torch._TorchCompileInductorWrapper(None, self.options, False)(gm, examples)
        args = [node.meta["grapharg"] for node in gm.graph.nodes if node.op == "placeholder"]
        if not _mutates_nothing() or not all(isinstance(x, torch.Tensor) for x in examples):
            return graph  # dynamo's bytecode replays what the graph does not: called through it
        outputs = len(gm.graph.output_node().args[0])  # type: ignore[arg-type]
        self.kept.append(Captured(graph, [arg.source.name for arg in args], list(examples), outputs))
        return graph

    def __call__(self, *args: Any) -> Any:
        found = self.calls.get(torch.get_num_threads())
        if found is None:
            return self._first(args)
        inputs, captured, spec = found
        values = inputs(*self.bound, *args)
        if not captured.guards.check(*values):
            names = [f"input {source}" for source in captured.sources]
            why = captured.guards.check_verbose(*values, tensor_check_names=names)
            raise RuntimeError(f"compiled graph called on other tensors than it was compiled for: {why}")
        if not captured.state.check():
            raise RuntimeError(f"compiled graph called in another global state: {captured.state.reason()}")
        return spec(captured.graph(*values))

    def _first(self, args: tuple) -> Any:
        """The call through dynamo; where it compiled one graph whose outputs are the result's
        tensors, the direct calls at this thread count from now on."""
        self.kept.clear()
        result = self.compiled(*args)
        leaves, spec = tree_flatten(result)
        if len(self.kept) == 1 and all(isinstance(x, torch.Tensor) for x in leaves):
            captured, examples = self.kept[0], self.kept[0].examples
            reader = self._reader(captured.sources)
            # each tensor of the result a graph output, in order; the reader finds the inputs dynamo did
            if captured.outputs == len(leaves) and _finds(reader, (*self.bound, *args), examples):
                self.calls[torch.get_num_threads()] = (reader, captured, _builder(spec))
            captured.examples = []  # not kept alive
        self.kept.clear()
        return result

    def _reader(self, sources: list[str]) -> Any:
        """A function of the arguments that returns the graph's inputs: dynamo's sources
        (``L['self'].agent.s``) as Python, each local its parameter."""
        values = ", ".join(re.sub(r"\bL\['(\w+)'\]", r"\1", source) for source in sources)
        return eval(f"lambda {', '.join(self.names)}: [{values}]", self.globals)  # noqa: S307


def _finds(reader: Any, args: tuple, examples: list[torch.Tensor]) -> bool:
    """Whether ``reader(*args)`` gives the very tensors dynamo handed the graph (``examples``)."""
    try:
        values = reader(*args)
    except Exception:  # a source that is not plain Python here: called through dynamo
        return False
    return len(values) == len(examples) and all(v is e for v, e in zip(values, examples, strict=True))


def _mutates_nothing() -> bool:
    """Whether the graph dynamo is compiling leaves every Python object it did not make as it
    was (no attribute or item stored): a store, dynamo's bytecode makes it after the graph's
    call, so a direct call would skip it."""
    try:
        effects = InstructionTranslator.current_tx().output.side_effects
        new = (AttributeMutationNew, ValueMutationNew)
        return not [v for v in effects._get_modified_vars() if not isinstance(v.mutation_type, new)]
    except Exception:  # dynamo's internals moved: called through dynamo, as before
        return False


def _builder(spec: TreeSpec) -> Any:
    """A function of the graph's outputs that makes the result ``spec`` describes: its tuples,
    lists, named tuples and dicts written out as Python (``tree_unflatten`` walks the spec at
    each call: about a tenth of one agent's compiled step, profiled)."""
    names: dict[str, Any] = {}

    def code(node: TreeSpec, at: list[int]) -> str:
        if node.is_leaf():
            at[0] += 1
            return f"o[{at[0] - 1}]"
        parts = [code(child, at) for child in node.children()]
        if node.type is tuple:
            return f"({', '.join(parts)},)"
        if node.type is list:
            return f"[{', '.join(parts)}]"
        if node.type is type(None):
            return "None"
        if node.type is dict:
            names[f"K{len(names)}"] = node.context
            return "{" + ", ".join(f"K{len(names) - 1}[{i}]: {part}" for i, part in enumerate(parts)) + "}"
        if isinstance(node.context, type) and issubclass(node.context, tuple):  # a named tuple
            names[f"T{len(names)}"] = node.context
            return f"T{len(names) - 1}({', '.join(parts)})"
        raise TypeError(f"no builder for {node.type}")

    try:
        return eval(f"lambda o: {code(spec, [0])}", names)  # noqa: S307
    except TypeError:  # another kind of node: pytree's own
        return lambda outputs: tree_unflatten(outputs, spec)
