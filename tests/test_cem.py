"""actuation=cem: the cross-entropy method over the anticipated reward of eq 15.

Fake devices make the anticipated reward a known quadratic of the command, so the optimum is
known by hand: ``R = P^ = 1 − |m − m*|²`` (reward ``max`` on P only).
"""

from __future__ import annotations

import pytest
import torch

from selfdev_torch.actuation import CEM, Actuation, RandomCandidates
from selfdev_torch.config import compose_config
from selfdev_torch.predictors.base import Devices
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import Simulation, build
from selfdev_torch.types import ConfigError

P_ONLY = Reward(alpha=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], functions=["max"] * 6)
NO_STATES = Devices(None, None, None)
OPTIMUM = torch.tensor([0.83, 0.21])  # off the 7 x 7 grid's points (multiples of 1/6)


class Fake:
    """A device whose prediction is ``f(x)``; it counts its calls."""

    def __init__(self, f):
        self.f, self.calls = f, 0

    def predict(self, x, state):
        self.calls += 1
        return self.f(x), state


def quadratic(x, optimum=OPTIMUM):
    """Motiv^ with P^ = 1 − |m − optimum|² (m: the command part of SM), all else 0."""
    y = torch.zeros(*x.shape[:-1], 6)
    y[..., 0] = 1.0 - ((x[..., :2] - optimum) ** 2).sum(-1)
    return y


def still(x):
    """Πm predicting "no move" (the middle of the motor range) whatever the input."""
    return torch.full((*x.shape[:-1], 2), 0.5)


def flat(x):
    """Πmotiv of untrained devices: the same for every command."""
    return torch.zeros(*x.shape[:-1], 6)


def devices(motiv=quadratic, m=lambda x: x[..., :2]):
    """Πs repeats S; Πm, by default, repeats the command."""
    return Devices(m=Fake(m), s=Fake(lambda x: x[..., 2:]), motiv=Fake(motiv))


def rng_for(agents, seed=0):
    return AgentRNG.for_population(seed, agents).child("actuation")


def cem(**kwargs):
    settings = {"candidates": 64, "horizon": 1, "elites": 8, "iterations": 6, "reward": P_ONLY}
    return CEM(**{**settings, **kwargs})


def act(actuation, agents=16, seed=0, sensory=None, predictors=None, bounds=None):
    sensory = torch.full((agents, 4), 0.5) if sensory is None else sensory
    predictors = predictors or devices()
    return actuation.act(
        sensory, torch.zeros(agents, 6), predictors, NO_STATES, rng_for(agents, seed), bounds
    )


def test_finds_the_optimum_of_a_quadratic_reward():
    command, value = act(cem())
    assert (command - OPTIMUM).abs().max() < 0.02
    assert bool((value > 1.0 - 1e-3).all())
    # the value returned is the reward anticipated for the command returned
    check = 1.0 - ((command - OPTIMUM) ** 2).sum(-1)
    assert torch.allclose(value, check)
    # better than the grid's 49 points (its best, (5/6, 1/6), is 0.0018 below the optimum)
    _, grid = Actuation(49, 1, reward=P_ONLY).act(
        torch.full((16, 4), 0.5), torch.zeros(16, 6), devices(), NO_STATES, rng_for(16)
    )
    assert torch.allclose(grid, torch.full((16,), 1.0 - (0.83 - 5 / 6) ** 2 - (0.21 - 1 / 6) ** 2))
    assert bool((value > grid).all())


def test_the_default_budget_comes_near_the_optimum():
    """The shipped defaults (16 x 3 = 48 anticipations, the grid's 49): at this budget CEM is
    not always better than the grid (docs/planners.md), but it climbs the quadratic."""
    cfg = compose_config(["actuation=cem"]).actuation
    actuation = CEM(**{k: v for k, v in cfg.items() if k != "_target_"}, reward=P_ONLY)
    _, value = act(actuation, agents=64)
    assert float((1.0 - value).median()) < 0.01
    assert float((1.0 - value).max()) < 0.1  # the start, a move of 0, is 0.15 below the optimum


def test_the_head_reach_bounds_the_command():
    low, high = torch.full((16, 2), 0.4), torch.full((16, 2), 0.6)
    command, value = act(cem(), bounds=(low, high))
    # the optimum (0.83, 0.21) is beyond the reach: the nearest reachable command is (0.6, 0.4)
    assert torch.allclose(command, torch.tensor([0.6, 0.4]).expand(16, 2), atol=1e-3)
    assert bool((command >= low).all() and (command <= high).all())


def test_spread_draws_are_mapped_onto_the_reach_and_refit_unmapped():
    low, high = torch.full((16, 2), 0.4), torch.full((16, 2), 0.6)
    command, value = act(cem(near_limits="spread"), bounds=(low, high))
    # the search runs over the whole motor range, mapped onto [0.4, 0.6] (0.4 + 0.2 u): the best
    # reachable command (0.6, 0.4) is u = (1, 0), the range's corner, which the truncated draws
    # only approach
    assert torch.allclose(command, torch.tensor([0.6, 0.4]).expand(16, 2), atol=0.02)
    assert bool((command >= low).all() and (command <= high).all())
    assert torch.allclose(value, 1.0 - ((command - OPTIMUM) ** 2).sum(-1))


def test_first_plans_one_command_and_pi_m_predicts_the_rest():
    predictors = devices(m=still)
    actuation = cem(horizon=3)
    plan, value = actuation.optimise(
        torch.full((4, 4), 0.5), torch.zeros(4, 6), predictors, NO_STATES, rng_for(4)
    )
    assert plan.shape == (4, 1, 2)
    assert (plan[:, 0] - OPTIMUM).abs().max() < 0.02
    # the two later steps are at Πm's (0.5, 0.5): 1 − 0.33² − 0.29² each
    later = 1.0 - (0.5 - 0.83) ** 2 - (0.5 - 0.21) ** 2
    assert torch.allclose(value, torch.full((4,), 1.0 + 2 * later), atol=1e-3)


def test_sequence_plans_every_command_and_pi_m_is_not_used():
    predictors = devices(m=still)
    actuation = cem(horizon=3, plan="sequence", candidates=128, elites=12, iterations=8)
    plan, value = actuation.optimise(
        torch.full((4, 4), 0.5), torch.zeros(4, 6), predictors, NO_STATES, rng_for(4)
    )
    assert plan.shape == (4, 3, 2)
    assert (plan - OPTIMUM).abs().max() < 0.1
    assert bool((value > 3.0 - 0.01).all())
    assert predictors.m.calls == 0
    # act executes the first planned command
    command, expected = act(actuation, agents=4, predictors=predictors)
    assert torch.equal(command, plan[:, 0]) and torch.equal(expected, value)


def test_deterministic_and_each_seed_its_own_draws():
    first, second = act(cem(iterations=2)), act(cem(iterations=2))
    assert torch.equal(first[0], second[0]) and torch.equal(first[1], second[1])
    other = act(cem(iterations=2), seed=100)
    assert not torch.equal(first[0], other[0])


def test_agent_i_of_a_population_is_the_agent_of_seed_plus_i_alone():
    """Each agent's own optimum (from its S), so the agents' searches differ; the same bits alone."""
    sensory = torch.rand(5, 4, generator=torch.Generator().manual_seed(0))
    predictors = devices(motiv=lambda x: quadratic(x, x[..., 2:4]))
    bounds = (sensory[:, :2] - 0.3, sensory[:, :2] + 0.1)
    together = cem().act(sensory, torch.zeros(5, 6), predictors, NO_STATES, rng_for(5, 3), bounds)
    for i in range(5):
        one = slice(i, i + 1)
        alone = cem().act(
            sensory[one],
            torch.zeros(1, 6),
            predictors,
            NO_STATES,
            rng_for(1, 3 + i),
            (bounds[0][one], bounds[1][one]),
        )
        assert torch.equal(together[0][one], alone[0]) and torch.equal(together[1][one], alone[1])


def test_a_flat_reward_leaves_a_random_command():
    """Untrained devices anticipate the same for every command: the earliest drawn is taken, a
    random command, different for each agent and each step (the grid's random tie-break)."""
    rng = rng_for(8)
    sensory, motiv = torch.full((8, 4), 0.5), torch.zeros(8, 6)
    steps = [cem(iterations=2).act(sensory, motiv, devices(motiv=flat), NO_STATES, rng)[0] for _ in range(2)]
    assert len({tuple(c.tolist()) for c in steps[0]}) == 8
    assert not torch.equal(steps[0], steps[1])


def test_a_uniform_first_draw_is_random_shooting_then_refined():
    """``first_draw: uniform``: one iteration is random shooting (the same draws from the same
    stream, the same best); more iterations refine it towards the optimum."""
    shoot = Actuation(64, 1, RandomCandidates, reward=P_ONLY)
    sensory, motiv = torch.full((16, 4), 0.5), torch.zeros(16, 6)
    shot = shoot.act(sensory, motiv, devices(), NO_STATES, rng_for(16))
    once = act(cem(first_draw="uniform", iterations=1))
    assert torch.equal(once[0], shot[0]) and torch.equal(once[1], shot[1])
    refined = act(cem(first_draw="uniform"))
    assert bool((refined[1] >= once[1]).all()) and float((refined[1] - once[1]).max()) > 0.0
    assert (refined[0] - OPTIMUM).abs().max() < 0.02


def test_a_nan_anticipated_is_reported_not_planned_around():
    def some_nan(x):
        y = quadratic(x)
        y[..., 0] = torch.where(x[..., 0] > 0.9, torch.nan, y[..., 0])
        return y

    _, value = act(cem(), predictors=devices(motiv=some_nan))
    assert bool(value.isnan().any())


@pytest.mark.parametrize(
    ("kwargs", "key", "allowed"),
    [
        ({"elites": 0}, "elites", ">= 1"),
        ({"elites": 65}, "elites", "[1, candidates=64]"),
        ({"iterations": 0}, "iterations", ">= 1"),
        ({"initial_std": 0.0}, "initial_std", "> 0.0"),
        ({"momentum": 1.0}, "momentum", "[0.0, 1.0)"),
        ({"plan": "all"}, "plan", "first, sequence"),
        ({"first_draw": "grid"}, "first_draw", "normal, uniform"),
        ({"horizon": 0}, "horizon", ">= 1"),
        ({"tie_tolerance": -1.0}, "tie_tolerance", ">= 0.0"),
    ],
)
def test_bad_settings_are_one_line_config_errors(kwargs, key, allowed):
    with pytest.raises(ConfigError) as info:
        cem(**kwargs)
    assert info.value.key == key and allowed in str(info.value)
    assert len(str(info.value).splitlines()) == 1


@pytest.mark.parametrize("plan", CEM.PLANS)
def test_the_closed_loop_runs_with_a_horizon_of_two(plan):
    agent, env, _ = build(compose_config(["actuation=cem", "actuation.horizon=2", f"actuation.plan={plan}"]))
    assert isinstance(agent.actuation, CEM) and agent.actuation.plan == plan
    simulation = Simulation(agent, env)
    rows = [simulation.step() for _ in range(30)]
    reward = torch.stack([row["reward"] for row in rows])
    assert bool(torch.isfinite(reward).all()) and float(reward.max()) > 0.0
    moves = torch.stack([row["m_dpan"] for row in rows])
    assert bool((moves.abs() <= 3.0 + 1e-6).all())  # within the motor range of +-3 deg


def test_the_app_names_a_bad_key():
    with pytest.raises(ConfigError) as info:
        build(compose_config(["actuation=cem", "actuation.elites=17"]))
    assert info.value.key == "actuation.elites"


def test_a_presets_tie_tolerance_composes_and_leaves_the_choice_as_it_was():
    """light_stability sets the grid's tie_tolerance; with actuation=cem it builds, and CEM's pick
    (the best drawn, ties to the earliest) is the same bits with and without a tolerance."""
    agent, _, _ = build(compose_config(["experiment=light_stability", "actuation=cem"]))
    assert isinstance(agent.actuation, CEM) and agent.actuation.tie_tolerance == 0.0015
    for motiv in (quadratic, flat):
        plain = act(cem(iterations=2), predictors=devices(motiv=motiv))
        tolerant = act(cem(iterations=2, tie_tolerance=0.1), predictors=devices(motiv=motiv))
        assert torch.equal(plain[0], tolerant[0]) and torch.equal(plain[1], tolerant[1])
