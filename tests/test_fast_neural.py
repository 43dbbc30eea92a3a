"""The neural fast step (selfdev_torch/fast/neural.py): the eager reference's trajectory and state,
bit for bit, for every network and training it takes; a population equals its agents run alone;
what it does not implement runs eagerly with one line."""

from __future__ import annotations

import pytest
import torch
from test_fast import assert_identical, simulate  # tests/test_fast.py

from selfdev_torch import fast
from selfdev_torch.fast.neural import FastNeuralSimulation
from selfdev_torch.predictors import neural
from selfdev_torch.run import Simulation, build

pytestmark = pytest.mark.usefixtures("one_thread_module")

ELMAN = ["predictor=elman", "actuation.candidates=25", "actuation.horizon=5"]  # the loop
PLAIN = [f"predictor.{key}={str(value).lower()}" for key, value in neural.PLAIN.items()]  # the paper's
# every network and training the fast step takes, each over the end of its warm-up
TRAININGS = {
    "elman": ELMAN,
    "mlp": ["predictor=mlp", "actuation.horizon=3"],
    "mlp, 2 layers, AdamW, running inputs": [
        "predictor=mlp",
        "predictor.layers=2",
        "predictor.weight_decay=0.01",
        "predictor.inputs=running",
        "predictor.hidden=8",
    ],
    "elman, plain training": [*ELMAN, *PLAIN, "predictor.lr=0.02"],
    "gru": ["predictor=gru", "actuation.horizon=3"],
    "lstm, AdamW": ["predictor=lstm", "predictor.weight_decay=0.01", "predictor.hidden=8"],
    "elman, own devices": [*ELMAN, "predictor@predictors.motiv=elman", "predictors.motiv.lr=0.003"],
    "elman, clipped, refreshed context, Πmotiv's own betas and eps": [
        *ELMAN,
        "predictor.clip=0.5",
        "predictor.context=refreshed",
        "predictor.moments_window=20",
        "predictor@predictors.motiv=elman",
        "predictors.motiv.betas=[0.8,0.99]",
        "predictors.motiv.eps=1e-6",
    ],
}


def compare(overrides: list[str], steps: int, agents: int) -> list[dict]:
    """The eager and the fast run of ``overrides``: every row and the final state equal exactly."""
    eager_type, eager_rows, eager_state = simulate(_cfg(overrides, steps, agents), "false")
    fast_type, fast_rows, fast_state = simulate(_cfg(overrides, steps, agents), "auto")
    assert (eager_type, fast_type) == (Simulation, FastNeuralSimulation)
    for t, (a, b) in enumerate(zip(eager_rows, fast_rows, strict=True)):
        assert_identical(a, b, f"step {t}")
    assert_identical(eager_state, fast_state, "state")
    return fast_rows


def _cfg(overrides: list[str], steps: int, agents: int):
    from selfdev_torch.config import compose_config

    return compose_config([*overrides, f"steps={steps}", f"agents={agents}"])


SHORT = ["elman", "mlp, 2 layers, AdamW, running inputs", "lstm, AdamW"]


@pytest.mark.parametrize("name", [*SHORT, "elman, clipped, refreshed context, Πmotiv's own betas and eps"])
def test_fast_neural_step_equals_the_eager_step_bit_for_bit(name):
    # a short warm-up and replay batch, so that a few steps cover predictions, replay and ties
    rows = compare([*TRAININGS[name], "predictor.warmup=15", "predictor.replay_batch=16"], 40, 3)
    heads = torch.stack([row["h_pan"] for row in rows])
    assert heads.std(0).min() > 0  # the heads moved: the comparison is not of idle agents


def test_fast_neural_step_spreads_candidates_near_a_limit_as_the_eager_step():
    """predictability's preset spreads the grid over the head's reach (actuation.near_limits);
    a head range of a few commands puts the heads near a limit at almost every step."""
    overrides = ["experiment=predictability", *ELMAN, "env.pan_limits=[-4,4]", "env.tilt_limits=[-2,2]"]
    rows = compare([*overrides, "predictor.warmup=15", "predictor.replay_batch=16"], 40, 3)
    pan = torch.stack([row["h_pan"] for row in rows])
    assert pan.std(0).min() > 0 and pan.abs().max() <= 4.0


def test_fast_neural_step_mirrors_warm_up_moves_as_the_eager_step():
    """head_stability's preset mirrors every second warm-up move (actuation.warmup_moves)."""
    overrides = ["experiment=head_stability", "predictor=elman", "predictor.warmup=12"]
    rows = compare([*overrides, "predictor.replay_batch=16"], 30, 3)
    pan = torch.stack([row["h_pan"] for row in rows])
    assert all(torch.equal(pan[0], pan[t]) for t in range(0, 13, 2))  # back where it started
    assert pan[12:].std(0).min() > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", TRAININGS)
def test_fast_neural_step_equals_the_eager_step_over_500_steps(name):
    """The issue's test: 500 steps on 4 agents, the default training's 300-pair warm-up included."""
    rows = compare(TRAININGS[name], 500, 4)
    late = torch.stack([row["reward"] for row in rows[-100:]])
    assert late.std(0).min() > 0  # past the warm-up the candidates no longer tie


def assert_population_equals_alone(
    overrides: list[str], compile_value: str, seed: int = 7, agents: int = 3, checked: tuple = (0, 1, 2)
) -> None:
    """Agent i of an ``agents``-agent population (seed ``seed``) equals the run of seed ``seed + i``
    alone, every row bit for bit, over 40 steps, for each i of ``checked``."""
    _, population, _ = simulate(_cfg([*overrides, f"seed={seed}"], 40, agents), compile_value)
    for i in checked:
        _, alone, _ = simulate(_cfg([*overrides, f"seed={seed + i}"], 40, 1), compile_value)
        for t, (row, own) in enumerate(zip(population, alone, strict=True)):
            for key, value in own.items():
                assert torch.equal(row[key][i : i + 1], value), (i, t, key)


def test_fast_neural_population_agent_equals_its_run_alone():
    assert_population_equals_alone([*ELMAN, "predictor.warmup=10", "predictor.replay_batch=16"], "auto")


SGD = "predictor.optimizer={_target_:torch.optim.SGD,_partial_:true,lr:0.1}"
UNSUPPORTED = {
    "predictor=elman predictor.bptt=2": "predictor bptt=2 is not implemented there (only 1)",
    f"predictor=elman {SGD}": "predictor optimizer SGD is not implemented there",
    "predictor=mlp predictor@predictors.motiv=elman": "predictors.motiv Elman differs from Πm's MLP",
    "predictor=elman predictor@predictors.s=prototype": "predictors.s Prototype differs from Πm's Elman",
    "predictor=gru predictor.bptt=3": "predictor bptt=3 is not implemented there",
    "predictor=lstm predictor@predictors.m=rls": "predictor LSTM differs from Πm's RLS",
    "predictor=elman +predictor.nesterov=true": "predictor key nesterov is not implemented there",
}


@pytest.mark.parametrize("overrides", UNSUPPORTED)
def test_what_the_neural_step_does_not_implement_runs_eagerly(make_cfg, overrides):
    cfg = make_cfg(*overrides.split(), agents=1)
    # a key the code does not know (another issue's option) cannot build: build without it
    known = [o for o in overrides.split() if not o.startswith("+")]
    agent, env, _ = build(make_cfg(*known, agents=1))
    reason = fast.unsupported(cfg, agent, env)
    assert reason is not None and reason.startswith(UNSUPPORTED[overrides]), reason


@pytest.mark.slow
def assert_threads_change_nothing(cfg, kind: type) -> None:
    """The run of ``cfg`` through the ``kind`` step gives the same rows with 1 and 2 threads."""
    runs = []
    for threads in (1, 2):
        agent, env, _ = build(cfg)
        simulation = fast.dispatch.simulation_for(cfg, agent, env)
        torch.set_num_threads(threads)
        runs.append([simulation.step() for _ in range(cfg.steps)])
    torch.set_num_threads(1)
    assert type(simulation) is kind
    for t, (a, b) in enumerate(zip(*runs, strict=True)):
        assert_identical(a, b, f"step {t}")


def test_the_neural_trajectory_does_not_depend_on_the_thread_count():
    """The thread tuner's premise (fast/threads.py) for the neural step's bmm and sums too: 64
    agents, so the step's largest tensors (49,152 elements) split over the threads; 10 steps, the
    last 5 past the warm-up (a 2-thread step under load takes up to 40x a 1-thread one)."""
    cfg = _cfg([*ELMAN, "actuation.horizon=3", "predictor.warmup=5"], 10, 64)
    assert_threads_change_nothing(cfg, FastNeuralSimulation)
