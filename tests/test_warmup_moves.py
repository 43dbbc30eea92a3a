"""actuation.warmup_moves: how the head moves while a neural Πmotiv warms up (its predictions tied)."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch

from selfdev_torch import cli
from selfdev_torch.actuation import Actuation
from selfdev_torch.fast.support import unsupported
from selfdev_torch.outputs import Recorder
from selfdev_torch.predictors import Elman, Ensemble, Prototype
from selfdev_torch.reward import Reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import Simulation, build
from selfdev_torch.types import TRAJECTORY_KEYS, ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")

WARMUP = 10
# a light Elman (warm-up of 10 pairs, little replay) to keep the runs short
ELMAN = (
    "predictor=elman",
    "predictor.hidden=4",
    "predictor.replay_updates=1",
    "predictor.replay_batch=4",
    f"predictor.warmup={WARMUP}",
)
MIRRORED = "actuation.warmup_moves=mirrored"


def trajectory(cfg) -> dict[str, np.ndarray]:
    agent, env, device = build(cfg)
    recorder = Recorder(cfg.agents, cfg.steps, device, cfg.log.flush_every)
    Simulation(agent, env).run(cfg.steps, recorder, progress=False)
    recorder.flush()
    return recorder.trajectory()


def test_mirrored_warmup_brings_the_head_back_every_two_steps(make_cfg):
    """The head_stability preset's warm-up moves (measured there; docs/comparison/online_training.md)."""
    cfg = make_cfg("experiment=head_stability", *ELMAN, "seed=3", steps=16, agents=3)
    assert cfg.actuation.warmup_moves == "mirrored"
    t = trajectory(cfg)
    pan, tilt, m_pan, m_tilt = t["h_pan"], t["h_tilt"], t["m_dpan"], t["m_dtilt"]
    # steps 0, 2, ..., 8: a grid candidate (7 x 7 over [-3, 3] deg: whole degrees) ...
    even = slice(0, WARMUP, 2)
    assert np.allclose(m_pan[:, even], np.round(m_pan[:, even]), atol=1e-5)
    assert np.abs(m_pan[:, even]).sum() + np.abs(m_tilt[:, even]).sum() > 0
    # ... steps 1, 3, ..., 9: its negation, so at steps 2, 4, ..., 10 the head is at its start
    odd = slice(1, WARMUP, 2)
    np.testing.assert_allclose(m_pan[:, odd], -m_pan[:, even], atol=1e-5)
    np.testing.assert_allclose(m_tilt[:, odd], -m_tilt[:, even], atol=1e-5)
    for k in range(0, WARMUP + 1, 2):
        np.testing.assert_allclose(pan[:, k], pan[:, 0], atol=1e-4)
        np.testing.assert_allclose(tilt[:, k], tilt[:, 0], atol=1e-4)
    # after the warm-up the network's ranking chooses: no more forced negation
    after = slice(WARMUP + 1, 16, 2)
    assert not np.allclose(m_pan[:, after], -m_pan[:, WARMUP:15:2], atol=1e-5)


def test_random_warmup_is_a_random_walk(make_cfg):
    """The default elsewhere: light_stability's warm-up moves the head away and leaves it there."""
    cfg = make_cfg("experiment=light_stability", *ELMAN, "seed=3", steps=WARMUP + 1, agents=3)
    assert cfg.actuation.warmup_moves == "random"
    t = trajectory(cfg)
    moved = np.hypot(t["h_pan"][:, WARMUP] - t["h_pan"][:, 0], t["h_tilt"][:, WARMUP] - t["h_tilt"][:, 0])
    assert (moved > 0.5).any()


def test_mirrored_warmup_is_deterministic_and_each_agent_runs_alone(make_cfg):
    seed, steps = 5, 30
    together = trajectory(make_cfg(*ELMAN, MIRRORED, f"seed={seed}", steps=steps, agents=3))
    again = trajectory(make_cfg(*ELMAN, MIRRORED, f"seed={seed}", steps=steps, agents=3))
    for i in range(3):
        alone = trajectory(make_cfg(*ELMAN, MIRRORED, f"seed={seed + i}", steps=steps, agents=1))
        for key in TRAJECTORY_KEYS:
            assert np.array_equal(together[key], again[key]), key
            np.testing.assert_allclose(together[key][i], alone[key][0], rtol=0, atol=1e-5, err_msg=key)


def test_the_prototype_is_unchanged_and_stays_on_the_fast_path(make_cfg):
    """A prototype never warms up: the preset's mirrored moves change nothing, bit for bit."""
    overrides = ("experiment=head_stability", "seed=9")
    plain = make_cfg(*overrides, "actuation.warmup_moves=random", steps=60, agents=2)
    mirrored = make_cfg(*overrides, steps=60, agents=2)
    first, second = trajectory(plain), trajectory(mirrored)
    for key in TRAJECTORY_KEYS:
        assert np.array_equal(first[key], second[key]), key
    agent, env, _ = build(mirrored)
    assert unsupported(mirrored, agent, env) is None


def test_warmup_step_counts_pairs_until_predictions_are_used():
    rng = AgentRNG.for_population(0, 2)
    elman = partial(Elman, hidden=3, warmup=2, replay=0)
    devices = {
        "elman": elman(2, 6, 6, rng, "cpu"),
        "ensemble": Ensemble(2, 6, 6, rng, "cpu", member=elman, members=2),
    }
    x, y = torch.rand(2, 6), torch.rand(2, 6)
    for device in devices.values():
        steps = []
        state = device.initial_state(2)
        for _ in range(3):
            steps.append(device.warmup_step())
            _, state = device.learn(x, y, state)
        assert steps == [0, 1, None]
    assert Prototype(2, 6, 6, rng, "cpu").warmup_step() is None


def test_mirrors_only_odd_warmup_steps():
    actuation = Actuation(49, 1, warmup_moves="mirrored", reward=Reward(alpha=[1.0] * 6))
    assert [actuation.mirrors(step) for step in (0, 1, 2, 299, None)] == [False, True, False, True, False]
    assert not Actuation(49, 1, reward=Reward(alpha=[1.0] * 6)).mirrors(1)


def test_an_unknown_value_names_the_key():
    with pytest.raises(ConfigError, match="warmup_moves"):
        Actuation(49, 1, warmup_moves="around", reward=Reward(alpha=[1.0] * 6))


def test_a_run_resumed_mid_warmup_equals_the_straight_one(tmp_path):
    """Resumed before an odd (mirrored) step: the move it undoes comes from the checkpoint."""
    small = ["experiment=head_stability", *ELMAN, "agents=2", "seed=4", "log.flush_every=5"]
    folder = tmp_path / "run"
    cli.main([*small, "steps=5", f"hydra.run.dir='{folder}'"])
    cli.main([f"resume={folder}", "steps=16", f"hydra.run.dir='{folder}'"])
    cli.main([*small, "steps=16", f"hydra.run.dir='{tmp_path / 'straight'}'"])
    with (
        np.load(folder / "trajectory.npz") as resumed,
        np.load(tmp_path / "straight" / "trajectory.npz") as straight,
    ):
        assert sorted(resumed.files) == sorted(straight.files)
        for key in straight.files:
            assert np.array_equal(resumed[key], straight[key]), key
