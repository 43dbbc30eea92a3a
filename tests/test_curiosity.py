"""Motivations beyond the paper (learning progress, novelty, disagreement) and env=noisy_tv,
on hand-computed values; the population rule, checkpoints and the app end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from torch.testing import assert_close

from selfdev_torch import cli, curiosity
from selfdev_torch.curiosity import LearningProgress, best_split, progress
from selfdev_torch.envs import NoisyTV
from selfdev_torch.motivation import Motivation
from selfdev_torch.outputs import TB_TAGS
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import build, run
from selfdev_torch.types import MOTIVATION, ConfigError

CPU = torch.device("cpu")


def close(actual, expected, atol=1e-6):
    assert_close(actual, torch.as_tensor(expected, dtype=actual.dtype), atol=atol, rtol=0.0)


# --- novelty and disagreement ---------------------------------------------------------------


def test_novelty_is_the_error_clipped():
    close(curiosity.novelty(torch.tensor([0.0, 0.25, 1.5, -0.1])), [0.0, 0.25, 1.0, 0.0])


def test_disagreement_is_the_spread_clipped():
    close(curiosity.disagreement(torch.tensor([0.0, 0.125, 2.0])), [0.0, 0.125, 1.0])


# --- learning progress: the two windows -----------------------------------------------------


def test_constant_progress_gives_constant_learning_progress():
    # the error falls by 0.01 per exemplar: newest first 0.50, 0.51, ...; window 3, delay 2:
    # <e>_0 = mean(0.50, 0.51, 0.52) = 0.51, <e>_2 = mean(0.52, 0.53, 0.54) = 0.53, LP = 0.02
    for start in (0.5, 0.2):
        errors = (start + 0.01 * torch.arange(8.0))[None]
        close(progress(errors, torch.tensor([8]), window=3, delay=2), [0.5 * (1 + 0.02)])


def test_no_progress_and_regress_and_too_few_exemplars():
    flat = torch.full((1, 6), 0.3)
    close(progress(flat, torch.tensor([6]), 3, 2), [0.5])  # constant error: LP = 0
    rising = (0.5 - 0.1 * torch.arange(5.0))[None]  # newest first 0.5, 0.4, ...: error rises
    # <e>_0 = mean(0.5, 0.4) = 0.45, <e>_3 = mean(0.2, 0.1) = 0.15: LP = -0.3 -> 0.35
    close(progress(rising, torch.tensor([5]), 2, 3), [0.35])
    close(progress(rising, torch.tensor([4]), 2, 3), [0.5])  # 4 < window + delay: no estimate


def feed(model: LearningProgress, xs, ys, errors) -> list[torch.Tensor]:
    return [model.update(x, y, e) for x, y, e in zip(xs, ys, errors, strict=True)]


def sm(*values: float) -> torch.Tensor:
    return torch.tensor([list(values) + [0.5] * (6 - len(values))])


def test_learning_progress_of_a_region_steps_by_hand():
    model = LearningProgress(regions=1, split_threshold=10, window=2, delay=1)
    model.reset(1, CPU)
    errors = [torch.tensor([e]) for e in (0.9, 0.7, 0.6, 0.3)]
    values = feed(model, [sm(0.5)] * 4, [torch.zeros(1, 4)] * 4, errors)
    # 1 and 2 exemplars: no estimate; 3: <e>_0 = (0.6 + 0.7)/2, <e>_1 = (0.7 + 0.9)/2, LP = 0.15
    # 4: <e>_0 = (0.3 + 0.6)/2 = 0.45, <e>_1 = (0.6 + 0.7)/2 = 0.65, LP = 0.2
    close(torch.cat(values), [0.5, 0.5, 0.575, 0.6])


def test_best_split_finds_the_cut_between_outcome_clusters():
    # dimension 0 separates outcomes 0 and 1 exactly; dimension 1 mixes them
    x = torch.tensor([[[0.1, 0.5], [0.2, 0.4], [0.8, 0.6], [0.9, 0.3]]])
    y = torch.tensor([[[0.0] * 4, [0.0] * 4, [1.0] * 4, [1.0] * 4]])
    dim, cut, possible = best_split(x, y)
    assert dim.tolist() == [0] and bool(possible)
    close(cut, [0.5])  # halfway between 0.2 and 0.8


def test_best_split_cost_is_the_weighted_variances():
    # one dimension, outcomes 0, 0, 3 at x = 0, 1, 2 (D_S = 4 equal columns): the cut after the
    # second costs 0 (each half constant); after the first: 0 + 2 * var(0, 3) = 4.5 per column
    x = torch.tensor([[[0.0], [1.0], [2.0]]])
    y = torch.tensor([[[0.0] * 4, [0.0] * 4, [3.0] * 4]])
    _, cut, _ = best_split(x, y)
    close(cut, [1.5])


def test_best_split_needs_distinct_inputs():
    x = torch.full((1, 3, 2), 0.4)
    _, _, possible = best_split(x, torch.rand(1, 3, 4))
    assert not bool(possible)


def test_a_split_keeps_the_exemplars():
    model = LearningProgress(regions=4, split_threshold=4, window=1, delay=1)
    model.reset(1, CPU)
    xs = [sm(0.1, 0.3), sm(0.9, 0.2), sm(0.2, 0.8), sm(0.8, 0.7)]
    ys = [torch.full((1, 4), v) for v in (0.0, 1.0, 0.0, 1.0)]
    errors = [torch.tensor([e]) for e in (0.4, 0.3, 0.2, 0.1)]
    feed(model, xs, ys, errors)
    assert model.active[0].tolist() == [True, True, False, False]
    close(model.high[0, 0, 0], 0.5)  # split along pan at 0.5, halfway between 0.2 and 0.8
    close(model.low[0, 1, 0], 0.5)
    assert model.count[0].tolist() == [2, 2, 0, 0]
    # each half keeps its exemplars, in time order from slot 0
    close(model.x[0, 0, :2, 0], [0.1, 0.2])
    close(model.x[0, 1, :2, 0], [0.9, 0.8])
    close(model.error[0, 0, :2], [0.4, 0.2])
    close(model.error[0, 1, :2], [0.3, 0.1])
    assert model.stamp[0, :2, :2].tolist() == [[0, 2], [1, 3]]
    assert (model.stamp[0, :2, 2:] == -1).all()
    # a new exemplar joins the half holding it
    model.update(sm(0.95, 0.5), torch.ones(1, 4), torch.tensor([0.05]))
    assert model.count[0].tolist() == [2, 3, 0, 0]


def test_a_full_region_forgets_its_oldest_once_every_region_exists():
    model = LearningProgress(regions=1, split_threshold=3, window=1, delay=1)
    model.reset(1, CPU)
    errors = [torch.tensor([e]) for e in (0.9, 0.8, 0.7, 0.6)]
    values = feed(model, [sm(0.5)] * 4, [torch.zeros(1, 4)] * 4, errors)
    assert model.count.tolist() == [[4]]
    close(model.error[0, 0], [0.6, 0.8, 0.7])  # slot 0 rewritten
    close(values[-1], [0.5 * (1 + 0.7 - 0.6)])  # newest 0.6, one before 0.7


def random_exemplars(agents: int, steps: int, seed: int):
    rng = AgentRNG.for_population(seed, agents)
    return [(rng.uniform((6,)), rng.uniform((4,)), rng.uniform(())) for _ in range(steps)]


def test_learning_progress_population_equals_each_agent_alone():
    agents, steps = 3, 60
    data = random_exemplars(agents, steps, seed=5)
    together = LearningProgress(regions=4, split_threshold=12, window=3, delay=2)
    together.reset(agents, CPU)
    values = torch.stack([together.update(*row) for row in data])  # (steps, A)
    assert together.active.sum(-1).min() >= 2  # every agent split
    for i in range(agents):
        alone = LearningProgress(regions=4, split_threshold=12, window=3, delay=2)
        alone.reset(1, CPU)
        mine = torch.stack([alone.update(x[i : i + 1], y[i : i + 1], e[i : i + 1]) for x, y, e in data])
        assert torch.equal(mine[:, 0], values[:, i])
        assert torch.equal(alone.low[0], together.low[i]) and torch.equal(alone.x[0], together.x[i])


def test_learning_progress_state_dict_resumes():
    data = random_exemplars(2, 50, seed=1)
    straight = LearningProgress(regions=4, split_threshold=10, window=2, delay=2)
    straight.reset(2, CPU)
    expected = [straight.update(*row) for row in data]
    first = LearningProgress(regions=4, split_threshold=10, window=2, delay=2)
    first.reset(2, CPU)
    for row in data[:23]:
        first.update(*row)
    second = LearningProgress(regions=4, split_threshold=10, window=2, delay=2)
    second.load_state_dict(first.state_dict())
    for row, want in zip(data[23:], expected[23:], strict=True):
        assert torch.equal(second.update(*row), want)


def test_learning_progress_refuses_windows_beyond_the_threshold():
    with pytest.raises(ConfigError, match="^window: window \\+ delay"):
        LearningProgress(split_threshold=10, window=6, delay=5)


# --- the motivation with extra variables ----------------------------------------------------


def test_motiv_follows_the_configured_variables():
    extra = ["novelty", "learning_progress"]
    reward = Reward(alpha=[0.0] * 6 + [1.0, 1.0], functions=["max"] * 8, extra=extra)
    motivation = Motivation(
        reward, learning_progress={"regions": 2, "split_threshold": 4, "window": 1, "delay": 1}, extra=extra
    )
    assert motivation.variables == (*MOTIVATION, "novelty", "learning_progress")
    sensory = torch.zeros(2, 4)
    motiv0 = motivation.reset(2, sensory)
    close(motiv0, [[0, 0, 1, 1, 1, 1, 0, 0.5]] * 2)
    motiv = motivation.update(torch.full((2, 6), 0.5), sensory, torch.tensor([0.2, 0.7]))
    assert motiv.shape == (2, 8)
    close(motiv[:, 0], [0.8, 0.3])  # P = 1 - error (eq 4), unchanged
    close(motiv[:, 6], [0.2, 0.7])  # novelty = the error
    close(motiv[:, 7], [0.5, 0.5])  # one exemplar: no progress estimate yet


def test_the_reward_must_cover_every_variable():
    with pytest.raises(ConfigError, match="^reward.alpha: must hold 7 weights"):
        Motivation(Reward(alpha=[1.0] * 6), extra=["novelty"])
    with pytest.raises(ConfigError, match="^extra\\[0\\]: must be one of"):
        Motivation(Reward(alpha=[1.0] * 7, functions=["max"] * 7, extra=["nope"]), extra=["nope"])
    with pytest.raises(ConfigError, match="^alpha: must be a list of 7"):
        Reward(alpha=[1.0] * 6, extra=["novelty"])


def test_disagreement_needs_an_ensemble(make_cfg):
    with pytest.raises(ConfigError, match="^motivation.extra: 'disagreement' needs an ensemble"):
        build(make_cfg("motivation=disagreement"))


def test_disagreement_variable_is_the_ensembles_spread(make_cfg):
    overrides = ("motivation=disagreement", "predictor@predictors.s=ensemble", "predictors.s.member.warmup=1")
    agent, env, _ = build(make_cfg(*overrides, agents=2))
    agent.reset(env.reset(2, agent.root_rng.child("environment"), CPU))
    for _ in range(3):
        agent.act()
        motiv, _, _ = agent.observe(env.step(torch.zeros(2, 2))[0])
        assert motiv.shape == (2, 7)
        close(motiv[:, 6], agent.predictors.s.disagreement.clamp(0, 1))
    assert bool((motiv[:, 6] > 0).all())  # elman members start apart


def test_each_variable_has_its_tensorboard_tag():
    for name in (*curiosity.EXTRA, "on_distractor"):
        assert name in TB_TAGS


# --- env=noisy_tv ---------------------------------------------------------------------------


def make_tv(**overrides) -> NoisyTV:
    args = dict(
        K=20.0, L=10.0, beta=math.pi / 2, delta=math.pi / 6, pan_limits=[-90.0, 90.0],
        tilt_limits=[-45.0, 45.0], motor_limits=[[-5.0, 5.0], [-4.0, 4.0]],
        distractor_pan=[60.0, 80.0], distractor_tilt=[-10.0, 10.0], view=[15.0, 15.0],
    )  # fmt: skip
    args.update(overrides)
    return NoisyTV(**args)


def tv_reset(env: NoisyTV, agents: int, seed: int = 0) -> torch.Tensor:
    return env.reset(agents, AgentRNG.for_population(seed, agents).child("environment"), CPU)


def test_the_light_is_perceived_away_from_the_distractor():
    env = make_tv()
    s0 = tv_reset(env, 2)
    # head at 0: the distractor (pan >= 60) is beyond the 15 degree view; the light at (0, 10)
    close(s0, [[0.0, 10.0, 0.0, 0.0]] * 2)
    assert env.truth()["on_distractor"].tolist() == [0.0, 0.0]


def test_the_distractor_is_perceived_in_view_and_moves_every_step():
    # a box of 0.001 degrees: the distractor is at (70, 5) within 1e-3
    env = make_tv(distractor_pan=[70.0, 70.001], distractor_tilt=[5.0, 5.001], initial_head=[60.0, 0.0])
    s0 = tv_reset(env, 1)
    close(s0, [[10.0, 5.0, 60.0, 0.0]], atol=1e-3)  # the distractor (70, 5) is within 15 of (60, 0)
    s1, truth = env.step(torch.tensor([[-4.0, 0.0]]))  # head to 56: |70 - 56| = 14, still in view
    close(s1, [[14.0, 5.0, 56.0, 0.0]], atol=1e-3)
    assert truth["on_distractor"].tolist() == [1.0]
    close(truth["light_pan"], [20.0 * math.sin(math.pi / 6)])  # the light's own position
    s2, truth = env.step(torch.tensor([[-5.0, 0.0]]))  # head 51: out of view, the light again
    light = env.light()
    close(s2, [[light[0, 0] - 51.0, light[0, 1], 51.0, 0.0]])
    assert truth["on_distractor"].tolist() == [0.0]


def test_distractor_positions_are_uniform_in_the_box_and_per_agent():
    env = make_tv(initial_head=[70.0, 0.0], view=[90.0, 45.0])  # always in view
    tv_reset(env, 3, seed=4)
    positions = []
    for _ in range(200):
        s, _ = env.step(torch.zeros(3, 2))
        positions.append(s[:, :2] + s[:, 2:])
    world = torch.stack(positions)  # (steps, A, 2)
    assert world[..., 0].min() >= 60.0 and world[..., 0].max() < 80.0
    assert world[..., 1].min() >= -10.0 and world[..., 1].max() < 10.0
    assert abs(float(world[..., 0].mean()) - 70.0) < 1.0
    alone = make_tv(initial_head=[70.0, 0.0], view=[90.0, 45.0])
    tv_reset(alone, 1, seed=5)  # agent 1 of the population of seed 4
    mine = torch.stack([sum(alone.step(torch.zeros(1, 2))[0].split(2, -1)) for _ in range(200)])
    assert torch.equal(mine[:, 0], world[:, 1])


def test_noisy_tv_state_dict_resumes():
    env = make_tv(initial_head=[65.0, 0.0])
    tv_reset(env, 2)
    for _ in range(5):
        env.step(torch.ones(2, 2))
    copy = make_tv(initial_head=[65.0, 0.0])
    tv_reset(copy, 2)
    copy.load_state_dict(env.state_dict())
    for _ in range(5):
        assert torch.equal(env.step(torch.ones(2, 2))[0], copy.step(torch.ones(2, 2))[0])


# --- the app -----------------------------------------------------------------------------------


def trajectory(path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("motivation", ["learning_progress", "novelty"])
def test_population_equals_agents_alone_on_noisy_tv(motivation, tmp_path, make_cfg):
    overrides = (
        f"motivation={motivation}",
        "env=noisy_tv",
        "motivation.learning_progress.split_threshold=50",
    )
    run(make_cfg(*overrides, "seed=3", steps=150, agents=3), tmp_path / "all")
    together = trajectory(tmp_path / "all" / "trajectory.npz")
    assert {motivation, "on_distractor"} <= set(together)
    for i in range(3):
        run(make_cfg(*overrides, f"seed={3 + i}", steps=150, agents=1), tmp_path / f"{i}")
        alone = trajectory(tmp_path / f"{i}" / "trajectory.npz")
        for key, array in alone.items():
            np.testing.assert_allclose(together[key][i], array[0], rtol=0, atol=1e-5, err_msg=key)


def test_combined_motivations_record_each_variable(tmp_path, make_cfg):
    functions = "motivation.reward.functions=[inc,inc,max,max,max,max,max,max]"
    extra = ("motivation.extra=[learning_progress,novelty]", "motivation.reward.alpha=[1,0,0,0,0,0,1,1]")
    run(make_cfg("motivation=learning_progress", "env=noisy_tv", *extra, functions, steps=30), tmp_path)
    t = trajectory(tmp_path / "trajectory.npz")
    np.testing.assert_allclose(t["novelty"][:, 1:], np.clip(t["error_s"][:, 1:], 0, 1), atol=1e-6)
    assert t["learning_progress"].shape == t["on_distractor"].shape == (2, 30)
    events = EventAccumulator(str(tmp_path / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    for tag in ("motivation/learning_progress", "motivation/novelty", "environment/on_distractor"):
        assert [e.step for e in events.Scalars(tag)] == list(range(30)), tag
    means = [e.value for e in events.Scalars("motivation/novelty")]
    np.testing.assert_allclose(means, t["novelty"].mean(0), atol=1e-6)  # the agents' mean


def test_resumed_run_equals_the_straight_one(tmp_path):
    # a checkpoint after IAC's first splits and many distractor draws, then steps=100 from it
    iac = [f"motivation.learning_progress.{k}" for k in ("split_threshold=20", "window=5", "delay=5")]
    small = [
        "env=noisy_tv",
        "motivation=learning_progress",
        *iac,
        "agents=2",
        "log.flush_every=10",
        "checkpoint.every=20",
    ]
    folder = tmp_path / "run"
    cli.main([*small, "steps=60", f"hydra.run.dir='{folder}'"])
    cli.main([f"resume={folder}", "steps=100", f"hydra.run.dir='{folder}'"])
    cli.main([*small, "steps=100", f"hydra.run.dir='{tmp_path / 'straight'}'"])
    resumed, straight = (
        trajectory(folder / "trajectory.npz"),
        trajectory(tmp_path / "straight" / "trajectory.npz"),
    )
    assert sorted(resumed) == sorted(straight) and "on_distractor" in resumed
    for key, array in straight.items():
        assert np.array_equal(resumed[key], array), key


def test_run_summary_names_the_extra_variables(tmp_path):
    """The run's last lines give the extra variables after the paper's six."""
    from selfdev_torch.cli import summary
    from selfdev_torch.types import MOTIVATION

    final = {key: 0.5 for key in MOTIVATION} | {"novelty": 0.25}
    final |= {f"error_{name}": 0.1 for name in ("m", "s", "motiv")}
    metrics = {"final": final, "agent_steps_per_s": 100.0, "agents": 2, "steps_done": 10, "wall_s": 0.2}
    line = summary(metrics, tmp_path)[0]
    assert line.endswith("sigma_htilt 0.500  novelty 0.250")
