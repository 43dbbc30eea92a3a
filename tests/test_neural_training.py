"""The neural base's online-training options: standardisation, replay, warm-up; and the diagnostics.

Independence of agents and state-dict round trips with these options on are in
test_predictors_more.py (the ``*-trained`` cases).
"""

from __future__ import annotations

import copy
import importlib.util
import json
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from predictor_helpers import run_learn
from torch.testing import assert_close

from selfdev_torch.config import compose_config
from selfdev_torch.diagnostics import predicted_rewards, probe_run, regret, true_rewards
from selfdev_torch.predictors import MLP, Elman
from selfdev_torch.predictors.neural import PLAIN
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import Simulation, build
from selfdev_torch.types import ConfigError

IN_DIM = 6


pytestmark = pytest.mark.usefixtures("one_thread")


def make(cls, out_dim: int, agents: int = 2, seed: int = 0, **kwargs):
    rng = AgentRNG.for_population(seed, agents).child("predictor_motiv")
    return cls(agents, IN_DIM, out_dim, rng, torch.device("cpu"), **kwargs)


def stream(steps: int, agents: int, out_dim: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, agents, IN_DIM, generator=g), torch.rand(steps, agents, out_dim, generator=g)


def test_standardise_moments_are_the_stream_mean_and_std():
    net = make(MLP, 3, hidden=4, standardise=True)
    xs, ys = stream(9, 2, 3)
    ys = 0.99 + 0.01 * ys  # a motivation-like target: tiny spread near 1
    run_learn(net, xs, ys)
    for key, values in (("x", xs), ("y", ys)):
        moments = net.stats[key]
        assert moments.count == 9
        assert_close(moments.mean, values.mean(0), atol=1e-6, rtol=0)
        assert_close(moments.std, values.std(0, unbiased=False), atol=1e-6, rtol=1e-4)


def test_standardised_prediction_is_the_network_on_scaled_inputs_mapped_back():
    net = make(Elman, 2, hidden=4, standardise=True, inputs="running", warmup=0)
    xs, ys = stream(5, 2, 2)
    _, state = run_learn(net, xs, ys)
    query = torch.rand(2, 3, IN_DIM)
    x_mean, x_std = net.stats["x"].mean[:, None], net.stats["x"].std[:, None]
    y_mean, y_std = net.stats["y"].mean[:, None], net.stats["y"].std[:, None]
    raw, _ = net.cell((query - x_mean) / x_std, state)
    assert_close(net.predict(query, state)[0], raw.detach() * y_std + y_mean)


def test_range_inputs_are_scaled_by_their_known_range_not_the_stream():
    """The default: inputs in [0, 1] become (x - 0.5) * sqrt(12), whatever the stream's moments."""
    net = make(Elman, 2, hidden=4, standardise=True, warmup=0)
    assert net.inputs == "range"
    xs, ys = stream(5, 2, 2)
    xs[..., 0] = 0.25  # a repeated command: its running variance would be 0
    _, state = run_learn(net, xs, ys)
    query = torch.rand(2, 3, IN_DIM)
    y_mean, y_std = net.stats["y"].mean[:, None], net.stats["y"].std[:, None]
    raw, _ = net.cell((query - 0.5) * 12**0.5, state)
    assert_close(net.predict(query, state)[0], raw.detach() * y_std + y_mean)


def test_weight_decay_shrinks_each_weight_by_lr_times_decay_of_itself():
    """AdamW's first step: the Adam step, less lr * weight_decay * the weight before it."""
    x, y = stream(1, 2, 3)
    plain = {**PLAIN, "lr": 0.01}
    adam = make(MLP, 3, hidden=4, **plain)
    decayed = make(MLP, 3, hidden=4, weight_decay=0.5, **plain)
    before = {k: v.detach().clone() for k, v in decayed.params.items()}
    adam.learn(x[0], y[0], None)
    decayed.learn(x[0], y[0], None)
    for name, value in adam.params.items():
        assert_close(decayed.params[name], value - 0.01 * 0.5 * before[name], atol=1e-6, rtol=1e-5)


def test_constant_feature_is_centred_not_blown_up():
    net = make(MLP, 1, hidden=4, standardise=True)
    xs, ys = stream(4, 2, 1)
    xs[..., 0] = 0.25
    run_learn(net, xs, ys)
    assert torch.equal(net.stats["x"].std[:, 0], torch.full((2,), net.stats["x"].floor))
    assert torch.equal(net.stats["x"].scale(xs[-1][:, None])[..., 0], torch.zeros(2, 1))


def test_warmup_ties_every_candidate_at_the_mean_target():
    net = make(Elman, 2, hidden=4, warmup=3, standardise=True)
    query = torch.rand(2, 5, IN_DIM)
    assert torch.equal(net.predict(query, net.initial_state(2))[0], torch.full((2, 5, 2), 0.5))
    xs, ys = stream(4, 2, 2)
    errors, state = run_learn(net, xs[:3], ys[:3])
    assert_close(errors[0], (ys[0] - 0.5).abs().mean(-1))  # the error of the tied prediction
    assert_close(errors[2], (ys[2] - ys[:2].mean(0)).abs().mean(-1))
    before, _ = net.predict(query, state)  # 3 pairs learned: warm-up over
    assert not torch.equal(before[:, 0], before[:, 1])


def test_replay_of_one_kept_pair_equals_repeated_steps_on_it():
    """A ring of one pair: each extra step replays the pair just learned, as a repeat would."""
    x, y = stream(1, 2, 3)
    sgd = {**PLAIN, "optimizer": partial(torch.optim.SGD, lr=0.2)}
    replayed = make(MLP, 3, hidden=4, **{**sgd, "replay": 1, "replay_updates": 2, "replay_batch": 4})
    repeated = make(MLP, 3, hidden=4, **sgd)
    replayed.learn(x[0], y[0], None)
    for _ in range(3):
        repeated.learn(x[0], y[0], None)
    for name, value in repeated.params.items():
        assert_close(replayed.params[name], value, atol=1e-6, rtol=1e-5)


def test_replay_draws_from_the_kept_window_only():
    net = make(Elman, 2, hidden=3, replay=4, replay_updates=1, replay_batch=8)
    xs, ys = stream(6, 2, 2)
    run_learn(net, xs, ys)
    assert net.memory.shape == (2, 4, IN_DIM + 2 + 3)  # x, target, the hidden state seen with x
    kept = {tuple(row.tolist()) for row in net.memory[0, :, :IN_DIM]}
    assert kept == {tuple(x.tolist()) for x in xs[2:, 0]}  # the last 4 pairs


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"replay_batch": 0}, "replay_batch"),
        ({"standardise": 1}, "standardise"),
        ({"inputs": "fixed"}, "inputs"),
        ({"weight_decay": -0.1}, "weight_decay"),
        ({"warmup": -1}, "warmup"),
    ],
)
def test_bad_training_options_name_their_key(kwargs, key):
    with pytest.raises(ConfigError) as error:
        make(Elman, 2, **kwargs)
    assert error.value.key == key


# --------------------------------------------------------------------------------------------
# diagnostics
# --------------------------------------------------------------------------------------------


def test_regret_by_hand():
    predicted = torch.tensor([[0.1, 0.3, 0.2], [5.0, 1.0, 0.0]])
    true = torch.tensor([[0.5, 0.4, 0.9], [0.2, 0.7, 0.1]])
    assert_close(regret(predicted, true), torch.tensor([0.5, 0.5]))
    assert torch.equal(regret(true, true), torch.zeros(2))


def test_true_reward_of_the_chosen_command_is_the_reward_that_followed():
    """The copy's outcome for the command the agent then takes is what really happens."""
    cfg = compose_config(["experiment=light_stability", "agents=3", "seed=40", "steps=30"])
    agent, env, _ = build(cfg)
    simulation = Simulation(agent, env)
    for _ in range(12):
        simulation.step()
    commands = agent.actuation.generator.generate(agent.agents, agent.rng)
    true = true_rewards(agent, env, commands)
    anticipated = predicted_rewards(agent, agent.predictors, agent.states, commands)
    motiv = agent.motiv.clone()
    row = simulation.step()
    taken = agent.normalisation.motor(torch.stack([row["m_dpan"], row["m_dtilt"]], -1))
    index = (commands - taken[:, None]).abs().sum(-1).argmin(-1)
    agents = torch.arange(3)
    assert_close(row["reward"], anticipated[agents, index])  # the agent's own anticipation
    assert_close(true[agents, index], agent.motivation.reward(simulation.motiv, motiv))


def test_probe_with_the_drivers_config_is_the_driver():
    cfg = compose_config(["experiment=light_stability", "predictor=elman", "agents=2", "seed=41"])
    record = probe_run(cfg, steps=40, every=10, probe_cfg=cfg)
    assert record.true.shape == record.driver.shape == record.probe.shape == (4, 2, 49)
    assert np.array_equal(record.driver, record.probe)
    assert np.array_equal(record.regret["driver"], record.regret["probe"])
    assert (record.regret["driver"] >= 0).all()


def test_during_warmup_every_candidate_ties():
    cfg = compose_config(["experiment=light_stability", "predictor=elman", "agents=2", "seed=42"])
    record = probe_run(cfg, steps=20, every=10, probe_cfg=None)
    assert cfg.predictor.warmup > 20
    assert np.ptp(record.driver, axis=-1).max() == 0.0
    assert np.ptp(record.true, axis=-1).min() > 0.0


def test_diagnose_script_writes_figure_arrays_and_summary(tmp_path, capsys, one_thread):
    script = Path(__file__).resolve().parent.parent / "scripts" / "diagnose_actuation.py"
    out = tmp_path / "out"
    args = ["experiment=light_stability", "agents=2", "seed=43", "--steps", "20", "--every", "10"]
    done = subprocess.run([sys.executable, script, *args, "--out", out], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (out / "diagnostics.png").stat().st_size > 0
    with np.load(out / "diagnostics.npz") as arrays:
        assert arrays["true"].shape == arrays["driver"].shape == (2, 2, 49)
        assert arrays["regret_driver"].shape == (2, 2)
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["driver"]["mean_regret"]) == 2
    # a bad value through the script's main here (the run above was the script as a process)
    spec = importlib.util.spec_from_file_location("diagnose_actuation", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["actuation.horizon=0", "--out", str(tmp_path / "bad")]) == 2
    stderr = capsys.readouterr().err
    assert len(stderr.splitlines()) == 1 and "actuation.horizon" in stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("standardise", [False, True])
def test_reported_error_carries_no_graph(standardise):
    """The error feeds P and so Πmotiv's target: it must not hold Πs's autograd graph."""
    net = make(Elman, 2, hidden=3, standardise=standardise, warmup=0, replay=0)
    x, y = stream(1, 2, 2)
    error, state = net.learn(x[0], y[0], net.initial_state(2))
    assert not error.requires_grad and error.grad_fn is None
    assert not state.requires_grad


# --------------------------------------------------------------------------------------------
# optimizer options, per-agent clipping, the refreshed context
# --------------------------------------------------------------------------------------------


def _sgd_step(network: type, clip: float):
    """One plain SGD step (lr 1) of a 2-agent network: the weights before and the change."""
    x, y = stream(1, 2, 3)
    net = make(network, 3, hidden=4, clip=clip, **{**PLAIN, "optimizer": partial(torch.optim.SGD, lr=1.0)})
    before = {k: v.detach().clone() for k, v in net.params.items()}
    net.learn(x[0], y[0], net.initial_state(2))
    return {k: net.params[k].detach() - before[k] for k in before}


@pytest.mark.parametrize("network", [MLP, Elman])  # an Elman's two biases share one autograd grad
def test_clip_scales_each_agents_gradient_to_its_own_norm(network):
    """With SGD at lr 1 the change is minus the gradient: clipped, each agent's change is its
    unclipped one times min(1, clip / its own norm); an agent under the bound is untouched."""
    free = _sgd_step(network, 0.0)
    norms = torch.sqrt(sum(d.flatten(1).square().sum(1) for d in free.values()))
    assert not torch.isclose(norms[0], norms[1])
    bound = float(norms.mean())  # between the two agents' norms: one is clipped, the other not
    clipped = _sgd_step(network, bound)
    scale = (bound / norms).clamp_max(1.0)
    assert (scale < 1).sum() == 1
    for name, change in free.items():
        assert_close(clipped[name], change * scale.view(-1, *[1] * (change.dim() - 1)), atol=1e-7, rtol=1e-5)
    clipped_norms = torch.sqrt(sum(d.flatten(1).square().sum(1) for d in clipped.values()))
    assert_close(clipped_norms, torch.minimum(norms, torch.tensor(bound)), atol=1e-6, rtol=1e-5)


def test_adam_eps_first_step_by_hand():
    """Adam's first step is -lr · g / (|g| + eps) (bias-corrected moments g and g²), whatever betas."""
    x, y = stream(1, 2, 3)
    nets = [make(MLP, 3, hidden=4, lr=0.1, eps=eps, betas=(0.5, 0.9), **PLAIN) for eps in (1e-8, 0.05)]
    sgd = make(MLP, 3, hidden=4, **{**PLAIN, "optimizer": partial(torch.optim.SGD, lr=1.0)})
    before = {k: v.detach().clone() for k, v in sgd.params.items()}
    for net in (*nets, sgd):
        net.learn(x[0], y[0], None)
    for name, start in before.items():
        grad = start - sgd.params[name].detach()
        for net, eps in zip(nets, (1e-8, 0.05), strict=True):
            assert_close(
                net.params[name].detach(), start - 0.1 * grad / (grad.abs() + eps), atol=1e-6, rtol=1e-5
            )


def test_adam_betas_are_the_optimizers():
    net = make(Elman, 2, hidden=3, betas=[0.5, 0.9], eps=1e-4, weight_decay=0.1)
    group = net.optimizer.param_groups[0]
    assert isinstance(net.optimizer, torch.optim.AdamW)
    assert (group["betas"], group["eps"], group["weight_decay"]) == ((0.5, 0.9), 1e-4, 0.1)


@pytest.mark.parametrize("context", ["kept", "refreshed"])
def test_context_is_the_state_before_or_after_the_updates(context):
    """kept: the state the pair was learned in (weights before the step); refreshed: the same
    input from the same earlier state through the weights after the step and the replays."""
    net = make(Elman, 2, hidden=4, context=context, warmup=0, replay=5, replay_updates=2, replay_batch=3)
    xs, ys = stream(4, 2, 2)
    _, state = run_learn(net, xs[:3], ys[:3])
    old = copy.deepcopy(net)
    _, returned = net.learn(xs[3], ys[3], state)
    weights = net if context == "refreshed" else old
    _, expected = weights.forward(xs[3][:, None], state)
    assert torch.equal(returned, expected[:, 0].detach())
    assert not torch.equal(old.forward(xs[3][:, None], state)[1], net.forward(xs[3][:, None], state)[1])


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"betas": [0.9, 1.0]}, "betas"),
        ({"betas": [0.9]}, "betas"),
        ({"eps": -1.0}, "eps"),
        ({"clip": -0.1}, "clip"),
        ({"context": "fresh"}, "context"),
        ({"std_floor": 0.0}, "std_floor"),
    ],
)
def test_bad_optimizer_and_context_options_name_their_key(kwargs, key):
    with pytest.raises(ConfigError) as error:
        make(Elman, 2, **kwargs)
    assert error.value.key == key


def test_moments_window_turns_welford_into_moving_moments_past_the_window():
    """Values 0, 2, 6 with window 2: Welford for the first two (mean 1, variance 1), then rate
    1/2: mean 1 + 5/2 = 3.5, variance (1 - 1/2)(1 + 25/2) = 6.75."""
    net = make(MLP, 1, agents=1, hidden=2, moments_window=2)
    xs = torch.zeros(3, 1, IN_DIM)
    ys = torch.tensor([0.0, 2.0, 6.0]).view(3, 1, 1)
    run_learn(net, xs[:2], ys[:2])
    assert_close(net.stats["y"].mean, torch.tensor([[1.0]]))
    assert_close(net.stats["y"].std, torch.tensor([[1.0]]))
    run_learn(net, xs[2:], ys[2:])
    assert_close(net.stats["y"].mean, torch.tensor([[3.5]]))
    assert_close(net.stats["y"].std, torch.tensor([[6.75**0.5]]))


@pytest.mark.parametrize("floor", [1e-4, 1e-3])
def test_std_floor_bounds_the_scale_of_a_constant_target(floor):
    """A target held at 0.99 for 5 pairs (a still head's σ) has std 0, so it is scaled by the
    floor: its next value 0.995 is (0.995 - 0.99) / floor standard units, 50 or 5."""
    net = make(MLP, 1, agents=1, hidden=2, std_floor=floor)
    run_learn(net, torch.zeros(5, 1, IN_DIM), torch.full((5, 1, 1), 0.99))
    assert net.stats["y"].std.item() == pytest.approx(floor, rel=1e-6)  # float32
    scaled = net.stats["y"].scale(torch.full((1, 1, 1), 0.995)).item()
    assert scaled == pytest.approx(0.005 / floor, rel=1e-4)


def test_moments_window_zero_is_welford_bit_for_bit():
    xs, ys = stream(12, 2, 3)
    nets = [make(MLP, 3, hidden=4, moments_window=w) for w in (0, 20)]  # 20 > 12 pairs: never moving
    for net in nets:
        run_learn(net, xs, ys)
    assert torch.equal(nets[0].stats["y"].m2, nets[1].stats["y"].m2)
    assert torch.equal(nets[0].params["weight_out"], nets[1].params["weight_out"])
