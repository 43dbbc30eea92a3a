"""Actuation (paper section 2.5): generation, anticipation/evaluation (eq 15), selection."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from selfdev_torch.actuation import Actuation, GridCandidates, RandomCandidates
from selfdev_torch.predictors.base import Devices, Predictor
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError


def rng_for(agents: int, seed: int = 0) -> AgentRNG:
    return AgentRNG.for_population(seed, agents).child("actuation")


ANY_REWARD = Reward(alpha=[1.0] * 6)


def make(candidates: int, horizon: int = 1, reward: Reward = ANY_REWARD, **kwargs) -> Actuation:
    """An actuation for any N (the default grid generator needs a square N)."""
    return Actuation(
        candidates=candidates, horizon=horizon, generator=RandomCandidates, reward=reward, **kwargs
    )


# --------------------------------------------------------------------------------------------
# generation
# --------------------------------------------------------------------------------------------


def test_grid_of_25_is_5_by_5_over_unit_square():
    grid = GridCandidates(25)
    commands = grid.generate(3, rng_for(3))
    assert commands.shape == (3, 25, 2)
    assert torch.equal(commands[0], commands[2])
    axis = [0.0, 0.25, 0.5, 0.75, 1.0]
    rows = {tuple(round(v, 6) for v in row) for row in commands[0].tolist()}
    assert rows == {(p, t) for p in axis for t in axis}
    assert (0.5, 0.5) in rows


def test_grid_of_9_and_of_1():
    rows = {tuple(r) for r in GridCandidates(9).grid.tolist()}
    assert rows == {(p, t) for p in (0.0, 0.5, 1.0) for t in (0.0, 0.5, 1.0)}
    assert GridCandidates(1).grid.tolist() == [[0.5, 0.5]]


@pytest.mark.parametrize("candidates", [2, 24, 26])
def test_grid_of_non_square_is_config_error(candidates):
    with pytest.raises(ConfigError) as info:
        GridCandidates(candidates)
    assert info.value.key == "candidates"


def test_random_candidates_shape_range_and_per_agent_streams():
    commands = RandomCandidates(7).generate(3, rng_for(3, seed=4))
    assert commands.shape == (3, 7, 2)
    assert bool(((commands >= 0.0) & (commands < 1.0)).all())
    assert not torch.equal(commands[0], commands[1])
    alone = RandomCandidates(7).generate(1, rng_for(1, seed=5))
    assert torch.equal(commands[1:2], alone)
    # a new draw each step
    rng = rng_for(1)
    generator = RandomCandidates(7)
    assert not torch.equal(generator.generate(1, rng), generator.generate(1, rng))


def test_actuation_bad_arguments_are_config_errors():
    for kwargs, key in (
        ({"candidates": 9, "horizon": 0}, "horizon"),
        ({"candidates": 0, "horizon": 1}, "candidates"),
        ({"candidates": 9, "horizon": 1, "epsilon": 1.5}, "epsilon"),
    ):
        with pytest.raises(ConfigError) as info:
            Actuation(**kwargs, reward=ANY_REWARD)
        assert info.value.key == key


# --------------------------------------------------------------------------------------------
# selection
# --------------------------------------------------------------------------------------------


def test_select_argmax_without_ties():
    actuation = make(4, 1)
    returns = torch.tensor([[0.1, 0.9, 0.3, 0.2], [0.5, 0.4, 0.0, 0.45]])
    rng = rng_for(2)
    for _ in range(20):
        assert actuation.select(returns, rng).tolist() == [1, 0]


def test_select_all_equal_breaks_ties_at_random():
    actuation = make(9, 1)
    rng = rng_for(64)
    returns = torch.zeros(64, 9)
    choice = actuation.select(returns, rng)
    assert choice.shape == (64,)
    assert bool(((choice >= 0) & (choice < 9)).all())
    assert len(set(choice.tolist())) >= 7  # 64 agents over 9 tied candidates
    over_draws = {actuation.select(returns, rng)[0].item() for _ in range(40)}
    assert len(over_draws) >= 6  # one agent over 40 draws
    assert len(set(actuation.select(returns, rng_for(64, seed=1)).tolist())) >= 7


def test_select_chooses_only_among_tied_best():
    actuation = make(5, 1)
    rng = rng_for(32)
    returns = torch.tensor([1.0, 3.0, 3.0, 0.0, 3.0]).expand(32, 5)
    chosen = torch.cat([actuation.select(returns, rng) for _ in range(10)])
    assert set(chosen.tolist()) == {1, 2, 4}


def test_select_tie_tolerance():
    returns = torch.tensor([1.0, 1.0 - 1e-8, 0.5]).expand(64, 3)
    chosen = make(3, 1, tie_tolerance=1e-6).select(returns, rng_for(64))
    assert set(chosen.tolist()) == {0, 1}
    returns = torch.tensor([1.0, 0.999, 0.5]).expand(64, 3)
    chosen = make(3, 1, tie_tolerance=0.0).select(returns, rng_for(64))
    assert set(chosen.tolist()) == {0}


def test_select_epsilon_one_is_uniformly_random():
    returns = torch.tensor([5.0, 0.0, 0.0, 0.0]).expand(200, 4)
    chosen = make(4, 1, epsilon=1.0).select(returns, rng_for(200))
    counts = torch.bincount(chosen, minlength=4)
    assert bool((counts > 25).all()), counts


# --------------------------------------------------------------------------------------------
# anticipation and evaluation, eq 15, on hand-built fake predictors
# --------------------------------------------------------------------------------------------


class Fake(Predictor):
    """A stateless fake device: ``y = fn(x)``; records every input it is shown."""

    def __init__(self, out_dim: int, fn):
        super().__init__(1, 6, out_dim, rng_for(1), torch.device("cpu"))
        self.fn, self.inputs = fn, []

    def predict(self, x, state):
        self.inputs.append(x.clone())
        return self.fn(x), state

    def learn(self, x, target, state):
        raise AssertionError("anticipation must not learn")

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


class Counting(Fake):
    """A recurrent fake: records the state it receives and returns ``state + 1`` per candidate."""

    def __init__(self, out_dim: int, fn):
        super().__init__(out_dim, fn)
        self.states = []

    def predict(self, x, state):
        self.states.append(state.clone())
        y, _ = super().predict(x, state)
        if state.dim() == 2:
            state = state[:, None, :].expand(x.shape[0], x.shape[1], state.shape[-1])
        return y, state + 1.0


def fake_m(x):
    """Πm: the next command is half-way from the current one to 1."""
    return 0.5 + 0.5 * x[..., :2]


def fake_s(x):
    """Πs: the mean of the current S and of the command (pan, tilt, pan, tilt)."""
    return 0.5 * x[..., 2:] + 0.5 * x[..., [0, 1, 0, 1]]


def fake_motiv(x):
    """Πmotiv: Motiv^ = SM itself, so P^ = m_dpan, F^ = m_dtilt, σ^_hpan = h_pan."""
    return x.clone()


# R = 1 * r_inc(P) + 2 * r_inc(F) + 0.5 * r_max(σ_hpan)
REWARD = dict(alpha=[1.0, 2.0, 0.0, 0.0, 0.5, 0.0], functions=["inc", "inc", "max", "max", "max", "max"])
COMMANDS = torch.tensor([[0.8, 0.4], [0.2, 0.6]])  # two candidates
SENSORY = torch.tensor([0.4, 0.6, 0.5, 0.3])
# Candidate 0: SM1 = (0.8, 0.4 | 0.4, 0.6, 0.5, 0.3)
#   M^ = 0.5 + 0.5 (0.8, 0.4) = (0.9, 0.7); S^ = 0.5 S + 0.5 (0.8, 0.4, 0.8, 0.4) = (0.6, 0.5, 0.65, 0.35)
#   SM2 = (0.9, 0.7 | 0.6, 0.5, 0.65, 0.35)
#   SM3 = (0.95, 0.85 | 0.75, 0.6, 0.775, 0.525)
# Candidate 1: SM1 = (0.2, 0.6 | 0.4, 0.6, 0.5, 0.3)
#   SM2 = (0.6, 0.8 | 0.3, 0.6, 0.35, 0.45)
#   SM3 = (0.8, 0.9 | 0.45, 0.7, 0.475, 0.625)
ROLLOUT = torch.tensor(
    [
        [
            [0.8, 0.4, 0.4, 0.6, 0.5, 0.3],
            [0.9, 0.7, 0.6, 0.5, 0.65, 0.35],
            [0.95, 0.85, 0.75, 0.6, 0.775, 0.525],
        ],
        [
            [0.2, 0.6, 0.4, 0.6, 0.5, 0.3],
            [0.6, 0.8, 0.3, 0.6, 0.35, 0.45],
            [0.8, 0.9, 0.45, 0.7, 0.475, 0.625],
        ],
    ]
)  # (N, T, 6)
# With Motiv(t) = 0.5 everywhere (agent 0):
#   cand 0: R1 = (0.8 - 0.5) + 2 * 0 + 0.5 * 0.5 = 0.55
#           R2 = (0.9 - 0.8) + 2 * (0.7 - 0.4) + 0.5 * 0.65 = 1.025
#           R3 = (0.95 - 0.9) + 2 * (0.85 - 0.7) + 0.5 * 0.775 = 0.7375     total 2.3125
#   cand 1: R1 = 0 + 2 * (0.6 - 0.5) + 0.25 = 0.45
#           R2 = (0.6 - 0.2) + 2 * (0.8 - 0.6) + 0.5 * 0.35 = 0.975
#           R3 = (0.8 - 0.6) + 2 * (0.9 - 0.8) + 0.5 * 0.475 = 0.6375      total 2.0625
# With Motiv(t) = 0.9 everywhere (agent 1) only the first comparison changes:
#   cand 0: R1 = 0 + 0 + 0.25 -> total 0.25 + 1.025 + 0.7375 = 2.0125
#   cand 1: R1 = 0 + 0 + 0.25 -> total 0.25 + 0.975 + 0.6375 = 1.8625
# (comparing every step with Motiv(t) = 0.5 instead would give 0.55 + 1.125 + 1.5375 for cand 0)
EXPECTED = {
    1: [[0.55, 0.45], [0.25, 0.25]],
    2: [[1.575, 1.425], [1.275, 1.225]],
    3: [[2.3125, 2.0625], [2.0125, 1.8625]],
}


NO_STATES = Devices(None, None, None)


def anticipate(horizon: int, predictors: Devices, states: Devices = NO_STATES):
    actuation = make(2, horizon, Reward(**REWARD))
    commands = COMMANDS.expand(2, 2, 2)
    sensory = SENSORY.expand(2, 4)
    motiv = torch.tensor([[0.5] * 6, [0.9] * 6])
    return actuation.anticipate(commands, sensory, motiv, predictors, states)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_anticipate_sums_rewards_over_horizon(horizon):
    predictors = Devices(m=Fake(2, fake_m), s=Fake(4, fake_s), motiv=Fake(6, fake_motiv))
    total = anticipate(horizon, predictors)
    assert total.shape == (2, 2)
    assert_close(total, torch.tensor(EXPECTED[horizon]), atol=1e-5, rtol=0.0)


def test_anticipate_feeds_predictions_back_as_next_sm():
    predictors = Devices(m=Fake(2, fake_m), s=Fake(4, fake_s), motiv=Fake(6, fake_motiv))
    anticipate(3, predictors)
    for device in predictors:
        assert len(device.inputs) == 3
        seen = torch.stack(device.inputs, dim=2)  # (A, N, T, 6)
        for agent in range(2):
            # first step: [m_i, S(t)]; then [M^, S^] from Πm and Πs
            assert_close(seen[agent], ROLLOUT, atol=1e-6, rtol=0.0)


def test_anticipate_carries_each_recurrent_state_along_the_rollout():
    predictors = Devices(m=Counting(2, fake_m), s=Counting(4, fake_s), motiv=Counting(6, fake_motiv))
    start = Devices(
        m=torch.tensor([[10.0], [20.0]]),
        s=torch.tensor([[30.0], [40.0]]),
        motiv=torch.tensor([[50.0], [60.0]]),
    )
    total = anticipate(3, predictors, start)
    assert_close(total, torch.tensor(EXPECTED[3]), atol=1e-5, rtol=0.0)
    for device, given in zip(predictors, start, strict=True):
        assert torch.equal(device.states[0], given)  # per agent (A, 1)
        for j in (1, 2):  # then the state it returned, per candidate (A, N, 1)
            assert torch.equal(device.states[j], (given + j)[:, None, :].expand(2, 2, 1))


def test_anticipate_clips_predictions_to_unit_range():
    def wild_motiv(x):
        y = torch.zeros(*x.shape[:-1], 6)
        y[..., 0], y[..., 1] = 1.7, -0.3
        return y

    def wild_s(x):
        return torch.full((*x.shape[:-1], 4), 1.5)

    predictors = Devices(m=Fake(2, fake_m), s=Fake(4, wild_s), motiv=Fake(6, wild_motiv))
    reward = Reward(alpha=[1.0, 1.0, 0.0, 0.0, 0.0, 0.0], functions=["max"] * 6)
    actuation = make(2, 2, reward)
    total = actuation.anticipate(COMMANDS[None], SENSORY[None], torch.zeros(1, 6), predictors, NO_STATES)
    # P^ = 1.7 -> 1, F^ = -0.3 -> 0: R = 1 per step
    assert_close(total, torch.tensor([[2.0, 2.0]]))
    # Ŝ = 1.5 is fed back as 1
    assert torch.equal(predictors.s.inputs[1][..., 2:], torch.ones(1, 2, 4))


def test_act_returns_best_grid_command_and_its_return():
    predictors = Devices(m=Fake(2, fake_m), s=Fake(4, fake_s), motiv=Fake(6, fake_motiv))
    reward = Reward(alpha=[1.0, 1.0, 0.0, 0.0, 0.0, 0.0], functions=["max"] * 6)
    actuation = Actuation(candidates=9, horizon=1, reward=reward)  # the default grid
    # R = P^ + F^ = m_dpan + m_dtilt: the best grid command is (1, 1), R = 2
    command, expected = actuation.act(
        SENSORY.expand(3, 4), torch.zeros(3, 6), predictors, NO_STATES, rng_for(3)
    )
    assert torch.equal(command, torch.ones(3, 2))
    assert_close(expected, torch.full((3,), 2.0))


def test_act_with_random_candidates_picks_the_best_drawn_one():
    predictors = Devices(m=Fake(2, fake_m), s=Fake(4, fake_s), motiv=Fake(6, fake_motiv))
    reward = Reward(alpha=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], functions=["max"] * 6)
    actuation = Actuation(candidates=16, horizon=1, generator=RandomCandidates, reward=reward)
    command, expected = actuation.act(
        SENSORY.expand(2, 4), torch.zeros(2, 6), predictors, NO_STATES, rng_for(2, 7)
    )
    drawn = RandomCandidates(16).generate(2, rng_for(2, 7))  # the same stream, the same draw
    best = drawn[..., 0].argmax(-1)  # R = P^ = m_dpan
    assert torch.equal(command, drawn[torch.arange(2), best])
    assert_close(expected, drawn[torch.arange(2), best, 0])


# --------------------------------------------------------------------------------------------
# the head's reach (actuation.reachable)
# --------------------------------------------------------------------------------------------


def test_reach_of_a_head_at_its_limits_by_hand():
    from selfdev_torch.agent import Normalisation

    # motor [-3, 3] deg; head pan [-90, 90], tilt [-45, 45]
    motor = torch.tensor([[-3.0, 3.0], [-3.0, 3.0]])
    sensory = torch.tensor([[-130.0, 130.0], [-65.0, 65.0], [-90.0, 90.0], [-45.0, 45.0]])
    norm = Normalisation(motor, sensory, torch.device("cpu"))
    s = norm.sensory(torch.tensor([[0.0, 0.0, 89.0, -45.0]]))  # 1 deg from +pan, at -tilt
    low, high = norm.reach(s)
    # pan: moves of -179 .. +1 deg -> (m + 3) / 6; tilt: 0 .. 90 deg
    assert_close(low, torch.tensor([[(-179.0 + 3) / 6, 0.5]]))
    assert_close(high, torch.tensor([[4 / 6, (90.0 + 3) / 6]]))


def test_clipping_to_the_reach_collapses_pushes_into_one_candidate():
    from selfdev_torch.actuation import clip_to_reach

    grid = GridCandidates(9).generate(1, rng_for(1))  # pan, tilt in {0, 0.5, 1}
    low, high = torch.tensor([[0.0, 0.5]]), torch.tensor([[1.0, 1.0]])  # no move below tilt 0.5
    clipped, copies = clip_to_reach(grid, low, high)
    assert (clipped[0, :, 1] >= 0.5).all()
    # tilt 0 and 0.5 collapse for each pan: 3 copies, the distinct commands are 6
    assert copies.sum() == 3 and len(torch.unique(clipped[0][~copies[0]], dim=0)) == 6


def test_copies_are_the_clipped_candidates_equal_on_both_axes_to_an_earlier_one():
    from selfdev_torch.actuation import clip_to_reach

    grid = GridCandidates(25).generate(40, rng_for(40))
    low = torch.rand(40, 2, generator=torch.Generator().manual_seed(0))
    clipped, copies = clip_to_reach(grid, low, low + 0.3)
    expected = [
        [any(torch.equal(clipped[a, i], clipped[a, j]) for j in range(i)) for i in range(25)]
        for a in range(40)
    ]
    assert copies.tolist() == expected and 0 < copies.sum() < copies.numel()


def test_spreading_over_the_reach_squeezes_the_grid_into_the_moves_left():
    from selfdev_torch.actuation import spread_over_reach

    grid = GridCandidates(9).generate(2, rng_for(2))  # pan, tilt in {0, 0.5, 1}
    # agent 0 far from the limits (bounds beyond the motor range): the grid as it is; agent 1 at
    # the +pan limit (no pan move above 0.5) and one third of a command from the -tilt limit
    low = torch.tensor([[-5.0, -4.0], [-5.0, 1 / 3]])
    high = torch.tensor([[6.0, 7.0], [0.5, 7.0]])
    spread = spread_over_reach(grid, low, high)
    assert torch.equal(spread[0], grid[0])  # bit for bit: 0 + c * 1
    pan, tilt = spread[1].view(3, 3, 2)[:, 0, 0], spread[1].view(3, 3, 2)[0, :, 1]
    assert_close(pan, torch.tensor([0.0, 0.25, 0.5]))  # [0, 1] onto [0, 0.5]: the stay is the last
    assert_close(tilt, torch.tensor([1 / 3, 2 / 3, 1.0]))  # [0, 1] onto [1/3, 1]
    assert len(torch.unique(spread[1], dim=0)) == 9  # no two candidates the same command


def test_near_limits_spread_leaves_no_copies_and_keeps_within_reach():
    actuation = make(9, near_limits="spread")
    commands = torch.rand(3, 9, 2)
    low, high = torch.tensor([[0.2, -1.0]] * 3), torch.tensor([[0.6, 2.0]] * 3)
    spread, copies = actuation.within_reach(commands, (low, high))
    assert copies is None
    assert (spread[..., 0] >= 0.2).all() and (spread[..., 0] <= 0.6).all()
    assert torch.equal(spread[..., 1], commands[..., 1])  # tilt: the whole motor range is reachable
    with pytest.raises(ConfigError, match="near_limits"):
        make(9, near_limits="bounce")


def test_a_tie_is_broken_over_distinct_commands_not_over_copies():
    actuation = make(4, 1)
    returns = torch.zeros(2000, 4)  # every candidate tied
    copies = torch.tensor([False, True, True, False]).expand(2000, 4)  # 1 and 2 repeat 0
    chosen = actuation.select(returns, rng_for(2000), copies)
    counts = torch.bincount(chosen, minlength=4)
    assert counts[1] == 0 and counts[2] == 0
    assert abs(counts[0].item() - 1000) < 100 and abs(counts[3].item() - 1000) < 100


def test_reachable_agent_never_commands_past_a_limit():
    from selfdev_torch.config import compose_config
    from selfdev_torch.outputs import Recorder
    from selfdev_torch.run import Simulation, build

    cfg = compose_config(["experiment=predictability", "agents=4", "steps=300", "seed=11"])
    agent, env, device = build(cfg)
    recorder = Recorder(4, 300, device, 100)
    Simulation(agent, env).run(300, recorder, progress=False)
    recorder.flush()
    t = recorder.trajectory()
    goal_pan, goal_tilt = t["h_pan"] + t["m_dpan"], t["h_tilt"] + t["m_dtilt"]
    assert (goal_pan.min() >= -90 - 1e-3) and (goal_pan.max() <= 90 + 1e-3)
    assert (goal_tilt.min() >= -45 - 1e-3) and (goal_tilt.max() <= 45 + 1e-3)
    # so the next head position is the commanded one: the SM record is the move made
    assert abs(t["h_pan"][:, 1:] - goal_pan[:, :-1]).max() < 1e-3
