"""The RLS fast step (selfdev_torch/fast/rls.py): the eager reference's rows and state, bit for bit,
at every step; a checkpoint of either step resumes on the other; a population equals its agents
run alone; one update of P serves the three devices; mixed devices run eagerly with one line."""

from __future__ import annotations

import copy

import pytest
import torch
from test_fast import CURIOSITY, assert_identical  # tests/test_fast.py
from test_fast_neural import (
    _cfg,
    assert_population_equals_alone,
    assert_threads_change_nothing,
)  # tests/test_fast_neural.py

from selfdev_torch import fast
from selfdev_torch.fast.dispatch import simulation_for
from selfdev_torch.fast.rls import FastRLSSimulation
from selfdev_torch.predictors import RLS
from selfdev_torch.run import Simulation, build

pytestmark = pytest.mark.usefixtures("one_thread_module")

RLS3 = ["predictor=rls"]
CONFIGS = {
    "default": RLS3,  # 7x7 grid, T=1, all motivations
    # random candidates, a rollout, exploration, another preset's weights
    "variants": [
        "experiment=light_stability",
        *RLS3,
        "actuation=random",
        "actuation.candidates=16",
        "actuation.horizon=3",
        "actuation.epsilon=0.1",
    ],
    # each device its own λ or δ: no update of P is shared
    "own devices": [
        *RLS3,
        "actuation.horizon=2",
        "predictor@predictors.m=rls",
        "predictors.m.delta=0.1",
        "predictor@predictors.motiv=rls",
        "predictors.motiv.forgetting=0.95",
    ],
    # the grid squeezed into a head range of a few commands (predictability's preset)
    "spread grid": ["experiment=predictability", *RLS3, "env.pan_limits=[-4,4]", "env.tilt_limits=[-2,2]"],
    # beyond the paper: the noisy TV's distractor, learning progress and novelty from Πs's error
    "curiosity": [
        *CURIOSITY,
        *RLS3,
        "predictor.forgetting=1.0",
    ],
}


def pair(overrides: list[str], steps: int, agents: int) -> tuple[Simulation, Simulation]:
    """The eager and the fast simulation of the same run."""
    simulations = []
    for mode in ("false", "auto"):
        cfg = _cfg(overrides, steps, agents)
        cfg.compile = mode
        simulations.append(simulation_for(cfg, *build(cfg)[:2]))
    assert (type(simulations[0]), type(simulations[1])) == (Simulation, FastRLSSimulation)
    return simulations[0], simulations[1]


def lockstep(eager: Simulation, fused: Simulation, steps: int) -> list[dict]:
    """``steps`` steps of both: every row and the state after every step equal exactly."""
    rows = []
    for t in range(steps):
        row = fused.step()
        assert_identical(eager.step(), row, f"step {t}")
        assert_identical(eager.state_dict(), fused.state_dict(), f"step {t} state")
        rows.append(row)
    return rows


def assert_moved(rows: list[dict]) -> None:
    heads = torch.stack([row["h_pan"] for row in rows])
    assert heads.std(0).min() > 0  # the heads moved: the comparison is not of idle agents


@pytest.mark.parametrize("name", CONFIGS)
def test_rls_fast_step_equals_the_eager_step_bit_for_bit(name):
    eager, fused = pair(CONFIGS[name], 120, 3)
    assert_moved(lockstep(eager, fused, 120))


@pytest.mark.slow
@pytest.mark.parametrize("name", CONFIGS)
def test_rls_fast_step_equals_the_eager_step_over_500_steps(name):
    """The issue's test: 500 steps on 4 agents, rows and state at every step."""
    eager, fused = pair(CONFIGS[name], 500, 4)
    assert_moved(lockstep(eager, fused, 500))


def test_rls_fast_step_clips_many_agents_grids_as_the_eager_step():
    """24 agents: the prototype step's O(n²) grid clipping (fast.prototype.GRID_PAIRS), here for RLS."""
    eager, fused = pair([*RLS3, "env.pan_limits=[-4,4]", "env.tilt_limits=[-2,2]"], 60, 24)
    assert_moved(lockstep(eager, fused, 60))


def test_a_checkpoint_of_either_step_resumes_on_the_other():
    """The eager step's state after 40 steps, loaded into the fast step (which then makes Πm's
    update itself once), and the fast step's loaded into the eager step: the runs go on alike."""
    eager, fused = pair(CONFIGS["own devices"][:2], 80, 3)
    for _ in range(40):
        eager.step()
    fused.load_state_dict(copy.deepcopy(eager.state_dict()))
    lockstep(eager, fused, 20)
    eager.load_state_dict(copy.deepcopy(fused.state_dict()))
    assert_moved(lockstep(eager, fused, 20))


def test_rls_fast_population_agent_equals_its_run_alone():
    assert_population_equals_alone([*RLS3, "actuation.horizon=2"], "auto")


@pytest.mark.parametrize(("overrides", "updates"), [(RLS3, 1), (CONFIGS["own devices"], 3)])
def test_one_update_of_p_serves_the_devices_that_hold_the_same_p(monkeypatch, overrides, updates):
    """One update of P a step where the three devices share λ and δ (Πm's is Πs's of the step
    before), three where each has its own; the trajectories equal the eager ones (above)."""
    cfg = _cfg(overrides, 10, 2)
    simulation = simulation_for(cfg, *build(cfg)[:2])
    simulation.step()
    calls = []
    update_of = RLS.update_of
    monkeypatch.setattr(RLS, "update_of", lambda self, phi: calls.append(self) or update_of(self, phi))
    for _ in range(5):
        simulation.step()
    assert len(calls) == 5 * updates


def test_compile_true_takes_the_rls_fast_step():
    cfg = _cfg(RLS3, 3, 1)
    cfg.compile = "true"
    assert simulation_for(cfg, *build(cfg)[:2]).step_kind == "fast"


MIXED = {
    "predictor=rls predictor@predictors.motiv=prototype": "predictors.motiv Prototype differs from Πm's RLS",
    "predictor=prototype predictor@predictors.m=rls": "predictor Prototype differs from Πm's RLS",
    "predictor=rls predictor@predictors.s=elman": "predictors.s Elman differs from Πm's RLS",
    "predictor=rls predictor@predictors.s=ensemble": "predictors.s Ensemble has no fast step",
    "predictor=rls +predictor.decay=0.1": "predictor key decay is not implemented there",
}


@pytest.mark.parametrize("overrides", MIXED)
def test_mixed_devices_run_eagerly_and_say_which_differs(overrides):
    known = [o for o in overrides.split() if not o.startswith("+")]  # an unknown key cannot build
    cfg = _cfg(overrides.split(), 3, 1)
    agent, env, _ = build(_cfg(known, 3, 1))
    reason = fast.unsupported(cfg, agent, env)
    assert reason is not None and reason.startswith(MIXED[overrides]), reason
    if known == overrides.split():
        simulation = simulation_for(cfg, agent, env)
        assert type(simulation) is Simulation and simulation.step_kind == f"eager: {reason}"


@pytest.mark.slow
def test_the_rls_trajectory_does_not_depend_on_the_thread_count():
    """The thread tuner's premise (fast/threads.py) for the RLS step's bmm calls too."""
    assert_threads_change_nothing(_cfg([*RLS3, "actuation.horizon=2"], 40, 64), FastRLSSimulation)
