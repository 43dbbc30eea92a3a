"""``compile=true`` for the neural step (selfdev_torch/fast/compiled.py).

Cheap tests run the compiled functions' code uncompiled: it is the eager step's arithmetic in
another form (the replay draws bit for bit, the training within float32 rounding). The slow
tests compile (minutes cold, seconds from the cache): the compiled functions against the eager
ones on the same inputs, a population against its agents run alone, and the behaviour of 16
agents compiled against eager.
"""

from __future__ import annotations

import contextlib
import copy
import os

import numpy as np
import pytest
import torch
from test_equations import hand_motivation
from test_fast import assert_identical, simulate
from test_fast_neural import ELMAN, PLAIN, _cfg, assert_population_equals_alone  # tests/test_fast_neural.py

from selfdev_torch import fast, robustness
from selfdev_torch import run as run_module
from selfdev_torch.analysis import Scene
from selfdev_torch.fast import choice, compiled, direct, dispatch, lanes, observed
from selfdev_torch.fast.dispatch import simulation_for
from selfdev_torch.fast.neural import FastNeuralSimulation
from selfdev_torch.fast.threads import ThreadTuner
from selfdev_torch.outputs import Recorder
from selfdev_torch.run import build
from selfdev_torch.stats import mean_ci, wilson_interval

pytestmark = pytest.mark.usefixtures("one_thread_module")

LONG = dispatch.COMPILE_FROM_STEPS
SHORT = [*ELMAN, "predictor.warmup=15", "predictor.replay_batch=16"]


def close(a, b, where: str = "", tolerance: float = 1e-5) -> None:
    """Nested states and rows equal within ``tolerance`` (floats) or exactly (the rest)."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape, where
        if a.is_floating_point():
            assert torch.allclose(a, b, rtol=0.0, atol=tolerance), (where, (a - b).abs().max().item())
        else:
            assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            close(a[key], b[key], f"{where}.{key}", tolerance)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            close(x, y, f"{where}[{i}]", tolerance)
    else:
        assert a == b, where


def test_the_compile_cache_defaults_to_the_users_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv(fast.support.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert fast.cache_dir() == tmp_path / "selfdev_torch" / "inductor"
    assert os.environ[fast.support.CACHE_ENV] == str(tmp_path / "selfdev_torch" / "inductor")
    monkeypatch.setenv(fast.support.CACHE_ENV, str(tmp_path / "own"))
    assert fast.cache_dir() == tmp_path / "own"  # a folder the user set is kept


def test_compiling_raises_dynamos_recompile_limit_for_many_runs_in_one_process():
    """Each compiled run adds a graph per thread count to the same code objects' caches: at
    dynamo's default limit (8) a process's fifth run raised (the slow tests, a sweep in one
    process), so compiling raises the limits (a higher one of the user's stays)."""
    config = torch._dynamo.config
    with config.patch(recompile_limit=8, accumulated_recompile_limit=5000):  # restored after
        compiled._compile(lambda x: x + 1, torch.device("cpu"))
        assert config.recompile_limit == compiled.RECOMPILE_LIMIT
        assert config.accumulated_recompile_limit == 5000


def test_the_replay_draws_in_the_graph_are_the_streams_own(make_cfg):
    agent, _, _ = build(make_cfg("predictor=elman", "predictor.replay_batch=16", agents=3))
    p = agent.predictors.s
    p.seen = 7  # 8 pairs kept
    twin = copy.deepcopy(p.rng)
    _, _, kept, salt, _ = torch.tensor(compiled._numbers(p))
    rows = compiled._rows(p, p.rng._key, salt, kept)
    assert torch.equal(rows, twin.bits((p.replay_updates, p.replay_batch)) % 8)
    assert p.rng._counter == twin._counter  # the stream advanced as the eager draw advances it


def _trained(overrides: list[str], steps: int, compile_value: str, unrolled: bool = False) -> dict:
    """The state after ``steps`` steps with ``compile_value``, the compiled path run uncompiled
    (``unrolled``: its replay loop as CUDA runs it)."""
    cfg = _cfg(overrides, steps, 3)
    cfg.compile = compile_value
    agent, env, _ = build(cfg)
    simulation = simulation_for(cfg, agent, env)
    if compile_value == "true":
        _uncompiled(simulation, unrolled)
    torch.manual_seed(0)
    for _ in range(steps):
        simulation.step()
    return simulation.state_dict()


def _uncompiled(simulation: FastNeuralSimulation, unrolled: bool = False) -> FastNeuralSimulation:
    """``simulation`` (``compile=true``) with the functions torch.compile would trace run as Python."""
    training = simulation.training
    training.train, training.unrolled = training._train, unrolled
    simulation.choice.compiled = simulation.choice._choose  # Actuation.act, given the Tied devices
    return simulation


# devices of other replay counts: Πmotiv's replay loop stops early, Πs has none; Πs's std floor
# binds (its targets' spread over 25 steps is under 0.05)
UNEVEN = [*ELMAN, *(f"predictor@predictors.{d}=elman" for d in ["s", "motiv"])]
UNEVEN += ["predictors.motiv.replay_updates=3", "predictors.s.replay=0", "predictors.s.std_floor=0.05"]


def test_adams_step_counts_go_on_from_a_loaded_optimizers(make_cfg):
    """The compiled learn keeps Adam's step counts as views of one tensor, advanced in one op
    (CompiledTraining._count), each device's by its own updates: counts that a load replaced
    (a checkpoint's resume) are taken in and go on from their values."""
    agent, _, _ = build(make_cfg(*UNEVEN, agents=2))
    training = compiled.CompiledTraining(agent.predictors)
    for p in agent.predictors:
        compiled._numbers(p)  # Adam's state made, as at the first compiled learn
    training._count()
    for p in agent.predictors:
        p.optimizer.load_state_dict(copy.deepcopy(p.optimizer.state_dict()))  # new count tensors
    training._count()
    assert training.updates == [8, 0, 3]
    for p, updates in zip(agent.predictors, training.updates, strict=True):
        steps = [p.optimizer.state[w]["step"] for w in p.params.values()]
        assert all(step._base is training.steps for step in steps)
        assert [step.item() for step in steps] == [2.0 * (1 + updates)] * len(steps)


# the LSTM and MLP cases in the slow run: the replay loop run as Python (scan's eager form) takes
# 5-15 s for them
NETWORKS = [
    "elman",
    "uneven",
    "elman, clipped, refreshed context, Πmotiv's own betas and eps",  # the lanes' clip (fast/lanes.py)
    *(
        pytest.param(n, marks=pytest.mark.slow)
        for n in ("lstm, AdamW", "mlp, 2 layers, AdamW, running inputs")
    ),
]


@pytest.mark.parametrize("name", NETWORKS)
def test_the_compiled_training_is_the_eager_training_run_uncompiled(name):
    """The graph's code (explicit weights, Adam's step sizes as tensors, the draws and the replay
    loop in the graph) gives the eager step's weights within float32 rounding over 25 steps,
    warm-up and replay."""
    from test_fast_neural import TRAININGS

    trainings = {**TRAININGS, "uneven": UNEVEN}
    overrides = [*trainings[name], "predictor.warmup=10", "predictor.replay_batch=16"]
    eager, fused = _trained(overrides, 25, "auto"), _trained(overrides, 25, "true")
    close(eager["agent"]["predictors"], fused["agent"]["predictors"], "predictors", 1e-5)
    if name == "uneven":  # CUDA's unrolled loop (its slices laid out otherwise: the same within rounding)
        close(fused, _trained(overrides, 25, "true", unrolled=True), "unrolled", 1e-5)


def test_the_graphs_motivation_is_the_motivations_update():
    """fast/observed.py's eqs 4-7 (run uncompiled) give Motivation.update's Motiv(t+1), windows and
    cursors over 12 steps: the history's mean while its window fills (5 slots) and after, the
    keys' window wrapping (3), two bins and scales of P and σ."""
    eager = hand_motivation(stability_window=5)
    graph = copy.deepcopy(eager)
    generator = torch.Generator().manual_seed(0)
    sensory = torch.rand(2, 4, generator=generator)
    eager.reset(2, sensory), graph.reset(2, sensory)
    for t in range(12):
        sm, s_next = torch.rand(2, 6, generator=generator), torch.rand(2, 4, generator=generator)
        error = torch.rand(2, generator=generator)
        at = torch.tensor(graph.advance())
        made = observed.motivated(graph, (graph._keys, graph._history), sm, s_next, error, at)
        close(eager.update(sm, s_next, error), made, f"step {t}", 1e-6)
        close(eager.state_dict(), graph.state_dict(), f"step {t} state", 0.0)


def test_one_agents_packed_lanes_are_the_general_packings():
    """lanes.Packed's one-agent path (one flattening, one pad) gives the tensor the cat and
    to_lanes of any population give: the choice's graph reads the same numbers."""
    agent, env, _ = build(_cfg(ELMAN, 5, 1))
    agent.reset(env.reset(1, agent.root_rng.child("environment"), agent.device))
    packed, previous = lanes.Packed(agent), torch.rand(1, agent.predictors.m.in_dim)
    general = torch.cat([t.reshape(1, -1) for t in packed.tensors(agent, previous)], 1)
    made = packed(agent, previous)
    assert made.is_contiguous() and torch.equal(made, lanes.to_lanes(general, lanes.LANES).contiguous())


def test_the_choice_draws_in_the_graph_are_the_streams_own(make_cfg):
    agent, _, _ = build(make_cfg("predictor=elman", agents=3))
    twin = copy.deepcopy(agent.rng)
    salted = choice.Salted(agent.rng._key, torch.tensor(agent.rng._counter))
    for shape in [(25, 2), (25,), ()]:  # random candidates, the lottery, epsilon's draw
        assert torch.equal(salted.uniform(shape), twin.uniform(shape))


def test_the_lanes_tanh_is_tanh_within_float_rounding():
    """The choice's tanh (``lanes._tanh``, ``2 / (1 + e^{−2x}) − 1``): within 2e-7 of float64's
    tanh, ±1 where ``e^{−2x}`` overflows or vanishes (not NaN), 0 at 0."""
    x = torch.cat([torch.linspace(-50.0, 50.0, 200_001), torch.tensor([-1e4, 1e4, 0.0])])
    y = lanes._tanh(x)
    assert (y.double() - torch.tanh(x.double())).abs().max() < 2e-7
    assert y[-3:].tolist() == [-1.0, 1.0, 0.0]


@pytest.mark.parametrize("predictor", ["elman", "mlp", pytest.param("gru", marks=pytest.mark.slow)])
def test_the_compiled_choice_is_the_eager_choice_run_uncompiled(predictor):
    """Random candidates, epsilon's draws and the mirrored warm-up moves (run eagerly) through the
    choice's graph code, step by step from the eager run's state: the eager step's rows and state
    within float32 rounding, the actuation stream advanced as far. The Elman's and the MLP's
    predictions are made in lanes (fast/lanes.py), the GRU's by the agent's own code."""
    overrides = [
        f"predictor={predictor}",
        "actuation=random",
        "actuation.candidates=25",
        "actuation.horizon=3",
    ]
    overrides += ["actuation.epsilon=0.2", "actuation.warmup_moves=mirrored", "predictor.warmup=10"]
    overrides += ["predictor.replay_batch=16"]
    eager = simulation_for(*_built(overrides, 25, 3, "auto"))
    fused = _uncompiled(simulation_for(*_built(overrides, 25, 3, "true")))
    for t in range(25):  # each step from the eager run's state
        fused.load_state_dict(copy.deepcopy(eager.state_dict()))
        close(eager.step(), fused.step(), f"step {t}")
        close(eager.state_dict(), fused.state_dict(), f"step {t} state")
    assert eager.agent.rng._counter == fused.agent.rng._counter > 25


@pytest.mark.parametrize(
    ("value", "steps", "agents", "kind"),
    [
        ("true", 100, 2, "compiled"),
        ("auto", 100, 1, "fast"),
        ("auto", LONG, 1, "compiled"),
        ("auto", LONG, 2, "fast"),
        ("auto", dispatch.POPULATION_STEPS - 1, dispatch.REPLAY_FROM, "fast"),
        ("auto", dispatch.POPULATION_STEPS, dispatch.REPLAY_FROM, "compiled"),
        ("auto", dispatch.POPULATION_STEPS, dispatch.REPLAY_FROM - 1, "fast"),
        ("auto plain", dispatch.POPULATION_STEPS - 1, dispatch.POPULATION_FROM, "fast"),
        ("auto plain", dispatch.POPULATION_STEPS, dispatch.POPULATION_FROM, "compiled"),
        ("auto plain", dispatch.POPULATION_STEPS, dispatch.POPULATION_FROM - 1, "fast"),
    ],
)
def test_compile_auto_compiles_only_runs_long_enough_to_repay_it(make_cfg, value, steps, agents, kind):
    """The default training (replay updates) from REPLAY_FROM agents, the plain one from
    POPULATION_FROM: a cold compile repaid within 10,000 steps (conf/config.yaml)."""
    value, *plain = value.split()
    cfg = make_cfg(*ELMAN, *(PLAIN if plain else []), agents=agents, steps=steps)
    cfg.compile = value
    agent, env, _ = build(cfg)
    simulation = simulation_for(cfg, agent, env)
    assert type(simulation) is FastNeuralSimulation and simulation.step_kind == kind


@pytest.mark.parametrize(("predictor", "kind"), [("elman", "compiled"), ("mlp", "compiled"), ("gru", "fast")])
def test_compile_auto_compiles_long_populations_only_in_lanes(make_cfg, predictor, kind):
    """A long population is compiled where its graphs run in lanes (Elman, MLP), measured faster
    compiled; a GRU population's scalar graphs were not (conf/config.yaml)."""
    cfg = make_cfg(f"predictor={predictor}", agents=dispatch.POPULATION_FROM, steps=dispatch.POPULATION_STEPS)
    agent, env, _ = build(cfg)
    assert simulation_for(cfg, agent, env).step_kind == kind


@pytest.mark.parametrize(("predictor", "counts"), [("elman", (1, 2)), ("mlp", (1, 2)), ("gru", (1,))])
def test_a_compiled_run_compiles_for_one_thread_and_its_threads_where_it_runs_in_lanes(
    make_cfg, one_thread, predictor, counts
):
    """The lanes' kernels give the same numbers at any thread count (the slow tests below), so
    the tuner may choose 2 threads; the GRU's scalar choice split sums over them: one thread."""
    cfg = make_cfg(f"predictor={predictor}", "threads=2", agents=2, steps=10)
    cfg.compile = "true"
    simulation = simulation_for(cfg, *build(cfg)[:2])
    assert simulation.choice.counts == simulation.training.counts == counts
    assert simulation.most_threads == (None if len(counts) > 1 else 1)


# ---- compiled (slow: each configuration compiles, minutes cold, seconds from the cache) ----


def _lockstep(overrides: list[str], steps: int, agents: int) -> int:
    """Each step from the eager run's state: the compiled step's row and state within 1e-5 of
    the eager step's; returns the steps compared."""
    eager = simulation_for(*_built(overrides, steps, agents, "auto"))
    fused = simulation_for(*_built(overrides, steps, agents, "true"))
    assert fused.step_kind == "compiled"
    for t in range(steps):
        fused.load_state_dict(copy.deepcopy(eager.state_dict()))
        row_fused, row_eager = fused.step(), eager.step()
        close(row_eager, row_fused, f"step {t}")
        close(eager.state_dict()["agent"], fused.state_dict()["agent"], f"step {t} state")
    return steps


def _built(overrides: list[str], steps: int, agents: int, compile_value: str):
    cfg = _cfg(overrides, steps, agents)
    cfg.compile = compile_value
    agent, env, _ = build(cfg)
    return cfg, agent, env


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [ELMAN, [*ELMAN, *PLAIN, "predictor.lr=0.02"]], ids=["elman", "plain"])
def test_compiled_step_equals_the_eager_step_on_the_same_inputs(overrides):
    """(a) of the issue's equivalence: 500 steps × 4 agents, the warm-up's end included."""
    assert _lockstep(overrides, 500, 4) == 500


class EagerTuner(ThreadTuner):
    """A thread tuner that tries its ceiling after every 3 one-thread steps, whatever the load."""

    def __init__(self, threads: int) -> None:
        super().__init__(threads, every=3, full=lambda: False, min_parallel=0.0)


@pytest.mark.slow
@pytest.mark.parametrize("threads", [1, 2])
def test_nothing_a_guard_checks_changes_during_a_compiled_run(monkeypatch, threads):
    """The premise of skipping dynamo's guards once a run's graphs were called (compiled._checked):
    with the guards evaluated at every call, a run across the warm-up's end compiles nothing
    after its first step (recompiling is an error from then on), so all compiling falls in
    ``compile_s``. With ``threads=2`` too, under a thread tuner that would try 2 threads every
    few steps: both thread counts are compiled in the first step, and the tuner switches between
    them."""
    monkeypatch.setattr(compiled, "_checked", lambda checked: contextlib.nullcontext())
    monkeypatch.setattr(
        direct.Direct, "__call__", lambda graph, *args: graph.compiled(*args)
    )  # every call dynamo's
    monkeypatch.setattr(run_module, "ThreadTuner", EagerTuner)
    cfg, agent, env = _built([*SHORT, "seed=3", f"threads={threads}"], 60, 2, "true")
    simulation = simulation_for(cfg, agent, env)
    used, row = [], simulation.row
    monkeypatch.setattr(simulation, "row", lambda: used.append(torch.get_num_threads()) or row())
    recorder = Recorder(2, 60, agent.device, cfg.log.flush_every)
    try:
        simulation.run(1, recorder, progress=False)  # compiles the choice and, on placeholders, the training
        assert simulation.choice.checked and not simulation.training.checked
        with torch.compiler.set_stance("fail_on_recompile"):
            simulation.run(
                60, recorder, progress=False, start=1
            )  # the training's first real call, the warm-up's end
    finally:
        torch.set_num_threads(1)
    assert simulation.training.checked == set(used) == {1, threads}


@pytest.mark.slow
def test_a_compiled_runs_graphs_are_called_without_dynamo_after_the_first_step():
    """fast/direct.py: the choice's and the training's graphs are called directly at both thread
    counts from the second step on (a Python side effect in a graph, replayed by dynamo's
    bytecode, would keep it on dynamo's slower call)."""
    cfg, agent, env = _built([*SHORT, "threads=2"], 5, 2, "true")
    simulation = simulation_for(cfg, agent, env)
    simulation.run(5, Recorder(2, 5, agent.device, cfg.log.flush_every), progress=False)
    assert set(simulation.choice.compiled.calls) == set(simulation.training.train.calls) == {1, 2}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("agents", "checked", "threads"), [(3, (0, 1, 2), 1), (20, (0, 17, 19), 1), (20, (0, 17, 19), 2)]
)
def test_a_compiled_population_agent_equals_its_run_alone(one_thread, agents, checked, threads):
    """The kernels do not round an agent's numbers by the population size: bit for bit. The
    choice's kernels vectorise across agents (fast/lanes.py): 3 agents and one fill one vector of
    16 lanes, 20 agents two (agents 17 and 19 in the second); with 2 threads too."""
    assert_population_equals_alone([*SHORT, f"threads={threads}"], "true", agents=agents, checked=checked)


@pytest.mark.slow
@pytest.mark.parametrize(("overrides", "agents"), [(SHORT, 1), (SHORT, 20), ([*SHORT, *PLAIN], 20)])
def test_a_compiled_run_is_the_same_at_one_and_two_threads(one_thread, overrides, agents):
    """The thread tuner's choice does not change the numbers: the lanes' kernels split no agent's
    sum over threads (threads_of), every row and the state after 40 steps bit for bit."""
    runs = [simulate(_cfg([*overrides, "seed=5", f"threads={n}"], 40, agents), "true") for n in (1, 2)]
    assert_identical(runs[0][1:], runs[1][1:])


def _figures(compile_value: str, agents: int, steps: int, seed: int) -> robustness.Result:
    cfg = _cfg(["experiment=light_stability", "predictor=elman", f"seed={seed}"], steps, agents)
    cfg.compile = compile_value
    agent, env, device = build(cfg)
    recorder = Recorder(agents, steps, device, cfg.log.flush_every)
    simulation_for(cfg, agent, env).run(steps, recorder, progress=False)
    recorder.flush()
    return robustness.evaluate("light_stability", recorder.trajectory(), Scene.of(env))


@pytest.mark.slow
def test_compiled_behaviour_over_16_seeds_is_the_eager_behaviour():
    """(b): light_stability with Elman devices, 16 agents, 1,500 steps: each check's pass count's
    95% interval and each per-agent figure's mean's overlap between eager and compiled (the
    closed loops part: agents take other near-tied candidates, and their figures differ)."""
    eager, fused = (_figures(value, 16, 1500, 900) for value in ("auto", "true"))
    for a, b in zip(eager.checks, fused.checks, strict=True):
        low_a, high_a = wilson_interval(int(a.passed.sum()), 16)
        low_b, high_b = wilson_interval(int(b.passed.sum()), 16)
        assert low_a <= high_b and low_b <= high_a, a.key
    for key, values in eager.per_agent.items():
        if key.startswith("light_"):  # the steps of each loss and regain: lists, counted by the checks
            continue
        (mean_a, half_a), (mean_b, half_b) = (
            mean_ci(np.asarray(v, float)) for v in (values, fused.per_agent[key])
        )
        assert abs(mean_a - mean_b) <= half_a + half_b, key
