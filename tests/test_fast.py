"""The fast path (selfdev_torch/fast): the same trajectory and state as the eager reference step,
bit for bit; a population equals its agents run alone; every part it does not implement runs
eagerly with one line; the ``compile`` key and ``compile_s``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from selfdev_torch import fast
from selfdev_torch.fast.prototype import FastSimulation
from selfdev_torch.run import Simulation, build, run, simulation_for
from selfdev_torch.types import ConfigError

pytestmark = pytest.mark.usefixtures("one_thread_module")


def simulate(cfg, mode: str) -> tuple[type, list[dict], dict]:
    """Every row of ``cfg.steps`` steps with ``compile=mode``, and the state after them."""
    cfg.compile = mode
    agent, env, _ = build(cfg)
    simulation = simulation_for(cfg, agent, env)
    rows = [simulation.step() for _ in range(cfg.steps)]
    return type(simulation), rows, simulation.state_dict()


def assert_identical(a, b, where: str = "") -> None:
    """Nested states and rows equal exactly: tensors by value and dtype, the rest by ==."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_identical(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


CONFIGS = {
    # the default loop: prototype x3, 7x7 grid, T=1, all motivations
    "default": ([], 500),
    # a memory that fills and is replaced by nearest, a ridge fit, a rollout, random candidates,
    # rare insertions with moved targets between them, another preset's weights
    "variants": (
        [
            "predictor.capacity=60",
            "predictor.replace=nearest",
            "predictor.ridge=0.1",
            "predictor.every=3",
            "actuation=random",
            "actuation.horizon=3",
            "actuation.candidates=16",
            "actuation.epsilon=0.1",
            "experiment=light_stability",
        ],
        200,
    ),
    "own devices": (["predictor@predictors.m=prototype", "predictors.m.k=5", "predictor.k=2"], 200),
}
# beyond the paper: the noisy TV's distractor, learning progress and novelty read Πs's error only
CURIOSITY = [
    "env=noisy_tv",
    "motivation=learning_progress",
    "motivation.extra=[learning_progress,novelty]",
    "motivation.reward.alpha=[1,0,0,0,0,0,1,1]",
    "motivation.reward.functions=[inc,inc,max,max,max,max,max,max]",
    "motivation.learning_progress.split_threshold=40",
]
CONFIGS["curiosity"] = (
    [
        *CURIOSITY,
        "motivation.learning_progress.window=10",
        "motivation.learning_progress.delay=10",
    ],
    300,
)
AGENTS = {"clipped grid": 24}  # enough agents for the O(n²) grid clipping (fast.prototype.GRID_PAIRS)
# a head range of a few commands: most candidates are clipped onto copies at every step
CONFIGS["clipped grid"] = (["env.pan_limits=[-4,4]", "env.tilt_limits=[-2,2]"], 150)
# the grid squeezed into the head's reach instead (actuation.near_limits: spread)
SPREAD = ["env.pan_limits=[-4,4]", "env.tilt_limits=[-2,2]", "actuation.near_limits=spread"]
CONFIGS["spread grid"] = (SPREAD, 150)


@pytest.mark.parametrize("name", CONFIGS)
def test_fast_step_equals_the_eager_step_bit_for_bit(make_cfg, name):
    overrides, steps = CONFIGS[name]
    agents = AGENTS.get(name, 4)
    eager_type, eager_rows, eager_state = simulate(make_cfg(*overrides, steps=steps, agents=agents), "false")
    fast_type, fast_rows, fast_state = simulate(make_cfg(*overrides, steps=steps, agents=agents), "auto")
    assert (eager_type, fast_type) == (Simulation, FastSimulation)
    for t, (a, b) in enumerate(zip(eager_rows, fast_rows, strict=True)):
        assert_identical(a, b, f"step {t}")
    assert_identical(eager_state, fast_state, "state")
    heads = torch.stack([row["h_pan"] for row in fast_rows])
    assert heads.std(0).min() > 0  # the heads moved: the comparison is not of idle agents


def test_fast_population_agent_equals_its_run_alone(make_cfg):
    _, population, _ = simulate(make_cfg("seed=5", steps=150, agents=3), "auto")
    for i in range(3):
        _, alone, _ = simulate(make_cfg(f"seed={5 + i}", steps=150, agents=1), "auto")
        for t, (row, own) in enumerate(zip(population, alone, strict=True)):
            for key, value in own.items():
                assert torch.equal(row[key][i : i + 1], value), (i, t, key)


UNSUPPORTED = {
    "predictor=ensemble": "predictor Ensemble has no fast step",
    "predictor@predictors.motiv=last_value": "predictors.motiv LastValue has no fast step",
    "predictor@predictors.motiv=rls": "predictors.motiv RLS differs from Πm's Prototype",
    "predictors.s.capacity=50": "predictors capacity differs between Πs and Πmotiv",
    "actuation.generator._target_=selfdev_torch.actuation.CandidateGenerator": "actuation generator",
    "+motivation.novelty=1": "motivation key novelty is not implemented there",
    "+actuation.planner=cem": "actuation key planner is not implemented there",
    "actuation=cem": "actuation CEM is not Actuation",
    "+predictor.decay=0.1": "predictor key decay is not implemented there",
}


@pytest.mark.parametrize("override", UNSUPPORTED)
def test_what_the_fast_step_does_not_implement_runs_eagerly(make_cfg, override):
    overrides = [override]
    if override.startswith("predictors.s."):
        overrides.insert(0, "predictor@predictors.s=prototype")
    cfg = make_cfg(*overrides, agents=1)
    # a key the code does not know yet (another issue's option) cannot build: build without it
    agent, env, _ = build(make_cfg(agents=1) if override.startswith("+") else cfg)
    reason = fast.unsupported(cfg, agent, env)
    assert reason is not None and reason.startswith(UNSUPPORTED[override]), reason


def test_an_unsupported_run_says_why_and_runs_eagerly(make_cfg, capsys, tmp_path):
    why = "predictor LastValue has no fast step (only Prototype, RLS, Elman, GRU, LSTM, MLP)"
    cfg = make_cfg("predictor=last_value", "compile=true", agents=1)
    agent, env, _ = build(cfg)
    simulation = simulation_for(cfg, agent, env)
    assert type(simulation) is Simulation and simulation.step_kind == f"eager: {why}"
    assert capsys.readouterr().err.strip().splitlines() == [f"compile: {why}; runs eagerly"]
    cfg = make_cfg("predictor=last_value", steps=3, agents=1)  # auto: metrics.json
    run(cfg, tmp_path / "run")
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["step"] == f"eager: {why}"
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(("value", "mode"), [("auto", "auto"), (True, "true"), (False, "false")])
def test_compile_key(make_cfg, value, mode):
    cfg = make_cfg()
    cfg.compile = value
    assert fast.compile_mode(cfg) == mode


@pytest.mark.parametrize("value", ["maybe", 1, None])
def test_a_wrong_compile_value_is_named(make_cfg, value):
    cfg = make_cfg()
    cfg.compile = value
    with pytest.raises(ConfigError, match="must be one of auto, true, false") as error:
        build(cfg)
    assert error.value.key == "compile"


def test_metrics_give_compile_s_and_the_rate_without_it(make_cfg, tmp_path):
    cfg = make_cfg(steps=30, agents=2)
    metrics = run(cfg, tmp_path / "run")
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert saved["compile_s"] == metrics["compile_s"] > 0
    assert saved["step"] == "fast"
    assert saved["compile_s"] < saved["wall_s"]
    # the 29 steps after the first, over the time after it (a fresh run: its session is wall_s)
    expected = 2 * 29 / (saved["wall_s"] - saved["compile_s"])
    assert saved["agent_steps_per_s"] == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize("overrides", [[], CURIOSITY], ids=["default", "extra variables and truth"])
def test_the_fast_runs_files_hold_the_eager_runs_rows(make_cfg, tmp_path, overrides):
    """The fast step hands the recorder its row as one (A, K) tensor, in its own column order
    put into the keys' order: every key lands in its own array of trajectory.npz."""
    files = {}
    for mode in ("false", "auto"):
        cfg = make_cfg(*overrides, f"compile={mode}", steps=40, agents=2)
        assert run(cfg, tmp_path / mode)["step"] == ("eager: compile=false" if mode == "false" else "fast")
        with np.load(tmp_path / mode / "trajectory.npz") as saved:
            files[mode] = dict(saved)
    assert files["false"].keys() == files["auto"].keys()
    for key, eager in files["false"].items():
        assert np.array_equal(eager, files["auto"][key]), key
    assert files["auto"]["h_pan"].std() > 0


def test_grid_clipping_marks_the_same_copies_as_clip_to_reach():
    from selfdev_torch.actuation import GridCandidates, clip_to_reach
    from selfdev_torch.fast.prototype import _clip_grid
    from selfdev_torch.rng import AgentRNG

    rng = AgentRNG.for_population(0, 64)
    commands = GridCandidates(49).generate(64, rng)
    low = rng.uniform((2,), -0.2, 0.8).round(decimals=1)  # on grid lines, inside and beyond the range
    high = low + rng.uniform((2,), 0.0, 0.9).round(decimals=1)
    clipped, copies = _clip_grid(commands, low, high)
    expected_clipped, expected_copies = clip_to_reach(commands, low, high)
    assert torch.equal(clipped, expected_clipped) and torch.equal(copies, expected_copies)
    assert 0 < copies.sum() < copies.numel()


def test_the_thread_tuner_keeps_the_faster_count_and_times_again():
    from selfdev_torch.fast.threads import ThreadTuner

    threads = torch.get_num_threads()
    seconds = {2: 3.0, 1: 1.0}  # a busy machine: two threads three times slower
    now, full = [0.0], [False]

    def step():
        now[0] += seconds[torch.get_num_threads()]
        return torch.get_num_threads()

    tuner = ThreadTuner(2, every=4, trial=3, clock=lambda: now[0], full=lambda: full[0])
    try:
        # one-thread trial, one two-thread step (already slower: the trial stops), 4 steps
        assert [tuner.step(step) for _ in range(8)] == [1, 1, 1, 2, 1, 1, 1, 1]
        seconds.update({2: 0.5})  # the machine is quiet again: the next trial finds it
        assert [tuner.step(step) for _ in range(6 + 4)] == [1, 1, 1, 2, 2, 2] + [2] * 4
        full[0] = True  # the machine is full: one thread, without a trial
        assert [tuner.step(step) for _ in range(3)] == [1, 1, 1]
        assert [ThreadTuner(1).step(step) for _ in range(3)] == [1, 1, 1]  # one thread: untouched
    finally:
        torch.set_num_threads(threads)


def test_a_steps_own_thread_cap_is_set_before_its_first_step():
    from selfdev_torch.fast.threads import ThreadTuner

    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert ThreadTuner.capped(2, None).threads == 2 and torch.get_num_threads() == 2
        capped = ThreadTuner.capped(2, 1)  # the compiled step's (fast/neural.py)
        assert capped.threads == 1 and torch.get_num_threads() == 1
        assert [capped.step(torch.get_num_threads) for _ in range(5)] == [1] * 5
    finally:
        torch.set_num_threads(threads)


def test_the_thread_tuner_keeps_one_thread_for_short_steps_without_timing_more():
    from selfdev_torch.fast.threads import ThreadTuner

    threads = torch.get_num_threads()
    now = [0.0]

    def step():
        now[0] += 0.001  # 1 ms steps, under MIN_PARALLEL_S
        return torch.get_num_threads()

    tuner = ThreadTuner(2, every=4, trial=3, clock=lambda: now[0], full=lambda: False)
    try:
        assert [tuner.step(step) for _ in range(20)] == [1] * 20
        assert tuner.reference == pytest.approx(0.001)  # a slower step later times again
    finally:
        torch.set_num_threads(threads)


def test_the_thread_tuner_times_again_when_the_steps_grow_slower():
    """A memory filling up: the trial at the start (one thread won) is made again once the
    steps are twice as slow, not only after ``every`` steps."""
    from selfdev_torch.fast.threads import ThreadTuner

    threads = torch.get_num_threads()
    work, now = [1.0], [0.0]
    cost = {1: 1.0, 2: 1.5}  # small steps: two threads slower

    def step():
        now[0] += work[0] * cost[torch.get_num_threads()]
        return torch.get_num_threads()

    tuner = ThreadTuner(2, every=100, trial=3, clock=lambda: now[0], full=lambda: False)
    try:
        assert [tuner.step(step) for _ in range(4 + 10)] == [1, 1, 1, 2] + [1] * 10
        work[0], cost[2] = 2.5, 0.6  # the steps grew: two threads now faster
        chosen = [tuner.step(step) for _ in range(3 + 6)]
        assert chosen == [1, 1, 1] + [1, 1, 1, 2, 2, 2]  # 3 slow steps, then the trial: 2 won
        assert [tuner.step(step) for _ in range(5)] == [2] * 5
        work[0] = 2.6  # slower by less than GROWTH: no trial
        assert [tuner.step(step) for _ in range(5)] == [2] * 5
    finally:
        torch.set_num_threads(threads)


@pytest.mark.slow
def test_the_trajectory_does_not_depend_on_the_thread_count(make_cfg):
    """The tuner's premise: each op of the step splits rows over threads, never a sum."""
    runs = []
    for threads in (1, 2):
        cfg = make_cfg(steps=60, agents=64)
        agent, env, _ = build(cfg)
        simulation = simulation_for(cfg, agent, env)
        torch.set_num_threads(threads)
        runs.append([simulation.step() for _ in range(cfg.steps)])
    torch.set_num_threads(1)
    for t, (a, b) in enumerate(zip(*runs, strict=True)):
        assert_identical(a, b, f"step {t}")


@pytest.mark.slow  # a subprocess that times every loop: CI runs it
def test_benchmark_prints_each_loop_beside_the_baseline(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "benchmark.py"
    report = tmp_path / "bench.json"
    command = [sys.executable, str(script), "--loops", "default", "--agents", "1", "--steps", "3"]
    command += ["--warmup", "2", "--compile", "false", "auto", "--json", str(report)]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=300).stdout
    assert "baseline (nn.RNNCell + Linear" in out
    saved = json.loads(report.read_text())
    assert [(r["compile"], r["fast"]) for r in saved["results"]] == [("false", False), ("auto", True)]
    for row in saved["results"]:
        assert row["agent_steps_per_s"] > 0 and row["compile_s"] > 0
        memories = 4 * 1000 * (8 + 10 + 12)  # three prototype memories of (input, target) floats
        assert memories <= row["bytes_per_agent"] < memories + 4096  # + windows and loop values
        ratio = row["agent_steps_per_s"] / saved["baseline_steps_per_s"]
        assert f"{ratio:7.1f}x baseline" in out


def test_benchmark_judges_each_goal_by_rate_and_ratio():
    """The speed goals live in scripts/benchmark.py; a goal is met only at both its rate and ratio."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "benchmark.py"
    spec = importlib.util.spec_from_file_location("benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.verdict("elman", 1, 1, 2_500, 200) == " | goal >= 2,000 agent-steps/s and >= 10x: met"
    assert module.verdict("elman", 1, 1, 2_500, 300).endswith(": missed")  # 8.3x the baseline
    assert module.verdict("default", 256, 2, 29_999, 1).endswith(": missed")
    assert module.verdict("default", 256, 2, 30_000, 1).endswith(": met")
    assert module.verdict("default", 64, 2, 1e9, 1) == ""  # no goal set there


def test_lookahead_draws_what_the_stream_draws():
    """The fast step's selection draws, made 64 steps at a time, are the stream's own numbers,
    of every size up to its count, across the ends of its blocks, and the counter follows."""
    from selfdev_torch.fast.prototype import Lookahead
    from selfdev_torch.rng import AgentRNG

    plain, ahead = AgentRNG.for_population(3, 5), AgentRNG.for_population(3, 5)
    lookahead = Lookahead(ahead, 7)
    assert lookahead.draws == 64
    for t in range(150):
        shape = ((7,), (), (3,), (9,))[t % 4]  # (9,): more than it holds, drawn directly
        assert torch.equal(lookahead.uniform(shape, -1.0, 2.0), plain.uniform(shape, -1.0, 2.0)), t
        assert ahead.state_dict() == plain.state_dict()


@pytest.mark.parametrize("queries", [1, 20, 49])
def test_the_search_is_cdist_then_topk_bit_for_bit(queries):
    """Prototype._nearest (its stored keys) gives torch.cdist + topk exactly, on both sides of
    cdist's 25 points, as the memory fills and replaces, and after a state-dict round trip."""
    from selfdev_torch.predictors import Prototype
    from selfdev_torch.rng import AgentRNG

    generator = torch.Generator().manual_seed(queries)
    memory = Prototype(3, 6, 2, AgentRNG.for_population(0, 3), torch.device("cpu"), capacity=40)
    for step in range(60):
        memory.learn(torch.rand(3, 6, generator=generator), torch.rand(3, 2, generator=generator), None)
        if step in (2, 24, 25, 39, 59):
            if step == 59:
                copy = Prototype(3, 6, 2, AgentRNG.for_population(0, 3), torch.device("cpu"), capacity=40)
                copy.load_state_dict(memory.state_dict())
                memory = copy
            x = torch.rand(3, queries, 6, generator=generator)
            found = memory._nearest(x)
            expected = torch.cdist(x, memory.inputs[:, : memory.count]).topk(
                min(3, memory.count), dim=-1, largest=False
            )
            assert torch.equal(found[0], expected.values) and torch.equal(found[1], expected.indices), step


@pytest.mark.parametrize(
    ("overrides", "searches"), [((), 2), (("predictor@predictors.m=prototype", "predictors.m.k=5"), 3)]
)
def test_pis_search_serves_pim_at_the_next_step_where_its_memory_is_alike(
    make_cfg, monkeypatch, overrides, searches
):
    """Two searches a step at T = 1 (the candidates, SM(t)) where Πm's memory is configured as
    Πmotiv's, three where it is not; the trajectories equal the eager ones (above)."""
    from selfdev_torch.predictors import Prototype

    cfg = make_cfg(*overrides, agents=2)
    agent, env, _ = build(cfg)
    simulation = simulation_for(cfg, agent, env)
    for _ in range(3):  # every memory holds a prototype
        simulation.step()
    calls = []
    nearest = Prototype._nearest
    monkeypatch.setattr(Prototype, "_nearest", lambda self, x: calls.append(x.shape) or nearest(self, x))
    for _ in range(5):
        simulation.step()
    assert calls == [(2, 49, 6), *[(2, 1, 6)] * (searches - 1)] * 5


HUGE = "/sys/kernel/mm/transparent_hugepage/enabled"


@pytest.mark.skipif(not Path(HUGE).exists(), reason="no transparent huge pages (Linux only)")
def test_the_import_gives_torchs_large_buffers_huge_pages():
    """Importing selfdev_torch sets THP_MEM_ALLOC_ENABLE before torch's first large buffer (a
    value of the user's stays), so buffers of 2 MB or more, as the replay batches and rings,
    are backed by huge pages where the kernel offers them (docs/speed.md)."""
    code = (
        "import os, selfdev_torch, torch; x = torch.ones(1 << 26, dtype=torch.uint8); "
        "huge = [int(l.split()[1]) for l in open('/proc/self/smaps_rollup') if l.startswith('AnonHuge')]; "
        "print(os.environ['THP_MEM_ALLOC_ENABLE'], huge[0])"
    )
    env = {k: v for k, v in os.environ.items() if k != "THP_MEM_ALLOC_ENABLE"}

    def child(**extra: str) -> list[str]:
        out = subprocess.run([sys.executable, "-c", code], env={**env, **extra}, capture_output=True)
        return out.stdout.decode().split()

    value, huge = child()
    assert value == "1"
    if "[never]" not in Path(HUGE).read_text():
        assert int(huge) >= 32 << 10  # at least half of the 64 MB buffer in 2 MB pages
    assert child(THP_MEM_ALLOC_ENABLE="0")[0] == "0"
