"""The predictors Prototype, Elman and LastValue against hand-computed values and torch references;
the contract every predictor shares is tests/test_predictor_contract.py."""

from __future__ import annotations

import pytest
import torch
from predictor_helpers import data, paper_training, run_learn  # tests/predictor_helpers.py
from torch import nn
from torch.testing import assert_close

from selfdev_torch.predictors import Elman, LastValue, Prototype, mean_abs_error
from selfdev_torch.rng import AgentRNG

IN_DIM = 6
OUT_DIMS = {"m": 2, "s": 4, "motiv": 6}  # Πm: 6→2, Πs: 6→4, Πmotiv: 6→6
CLASSES = {"prototype": Prototype, "elman": Elman, "last_value": LastValue}


def build(cls, out_dim: int, seed: int = 0, agents: int = 1, **kwargs):
    rng = AgentRNG.for_population(seed, agents).child("predictor")
    return cls(agents, IN_DIM, out_dim, rng, torch.device("cpu"), **paper_training(cls, kwargs))


def sinusoid(steps: int, out_dim: int, delta: float = 0.37) -> tuple[torch.Tensor, torch.Tensor]:
    """A learnable signal: x(t) a point on a closed curve, the target the next point's features.

    ``x_j(t) = 0.5 + 0.4 sin(δt + j)`` and ``y_d(t) = 0.5 + 0.4 sin(δ(t+1) + 0.7 d)``: the target is a
    smooth deterministic function of the input. δ is irrational in turns, so points never repeat.
    """
    phase = torch.arange(steps + 1, dtype=torch.float32) * delta
    x = 0.5 + 0.4 * torch.sin(phase[:-1, None] + torch.arange(IN_DIM))
    y = 0.5 + 0.4 * torch.sin(phase[1:, None] + 0.7 * torch.arange(out_dim))
    return x[:, None], y[:, None]  # (steps, 1, D)


# --------------------------------------------------------------------------------------------
# online learning on a learnable signal
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", list(OUT_DIMS))
@pytest.mark.parametrize("name", ["prototype", "elman"])
def test_online_error_falls_on_learnable_signal(name, device):
    out_dim = OUT_DIMS[device]
    xs, ys = sinusoid(300, out_dim)
    errors, _ = run_learn(build(CLASSES[name], out_dim, seed=3), xs, ys)
    assert errors.shape == (300, 1)
    first, last = errors[:50].mean().item(), errors[-50:].mean().item()
    assert last < 0.5 * first, (first, last)
    assert last < 0.15


@pytest.mark.parametrize("device", list(OUT_DIMS))
def test_last_value_is_exact_on_constant_target(device):
    out_dim = OUT_DIMS[device]
    target = torch.linspace(0.1, 0.9, out_dim)[None]  # (1, D)
    predictor = build(LastValue, out_dim)
    xs, _ = data(20, 1, out_dim)
    errors, _ = run_learn(predictor, xs, target.expand(20, 1, out_dim))
    # before anything is seen it predicts 0.5: error mean |0.5 - target|; exact from then on
    assert_close(errors[0], (0.5 - target).abs().mean(-1))
    assert torch.equal(errors[1:], torch.zeros(19, 1))
    y, _ = predictor.predict(torch.rand(1, 3, IN_DIM), None)
    assert torch.equal(y, target[:, None].expand(1, 3, out_dim))


def test_mean_abs_error_is_mean_over_features():
    prediction = torch.tensor([[0.1, 0.5, 0.9], [0.0, 0.0, 0.0]])
    target = torch.tensor([[0.2, 0.5, 0.6], [1.0, 0.5, 0.0]])
    assert_close(mean_abs_error(prediction, target), torch.tensor([(0.1 + 0.0 + 0.3) / 3, 0.5]))


# --------------------------------------------------------------------------------------------
# Prototype: the documented rules on hand-computed values
# --------------------------------------------------------------------------------------------


def unit(i: float) -> torch.Tensor:
    """A point ``(i, 0, 0, 0, 0, 0)`` for one agent, ``(1, 6)``."""
    x = torch.zeros(1, IN_DIM)
    x[0, 0] = i
    return x


def test_prototype_inverse_distance_weighted_k_nearest():
    predictor = build(Prototype, 2, capacity=10, k=2)
    y, _ = predictor.predict(torch.rand(1, 4, IN_DIM), None)
    assert torch.equal(y, torch.full((1, 4, 2), 0.5))  # nothing stored: every candidate ties
    e0, _ = predictor.learn(unit(0.0), torch.tensor([[0.0, 0.2]]), None)
    e1, _ = predictor.learn(unit(1.0), torch.tensor([[1.0, 0.6]]), None)
    e2, _ = predictor.learn(unit(3.0), torch.tensor([[0.9, 0.9]]), None)
    assert_close(e0, torch.tensor([(0.5 + 0.3) / 2]))  # before any prototype: 0.5
    assert_close(e1, torch.tensor([(1.0 + 0.4) / 2]))  # one prototype: its target (0, 0.2)
    query = torch.cat([unit(0.25), unit(0.0), unit(2.0)])[None]  # (1, 3, 6)
    y, state = predictor.predict(query, None)
    assert state is None
    # x = 0.25: nearest 0 (d 0.25) and 1 (d 0.75); weights 4 : 4/3 -> 0.75, 0.25
    # x = 0: exactly on a prototype -> its target (weights 1e6 : 1)
    # x = 2: nearest 1 and 3 at d 1 each -> the plain mean of their targets
    expected = torch.tensor([[[0.25, 0.3], [0.0, 0.2], [0.95, 0.75]]])
    assert_close(y, expected, atol=1e-5, rtol=0.0)


def test_prototype_full_memory_replaces_nearest():
    predictor = build(Prototype, 1, capacity=2, k=1, replace="nearest")
    predictor.learn(unit(0.0), torch.tensor([[0.1]]), None)
    predictor.learn(unit(1.0), torch.tensor([[0.9]]), None)
    predictor.learn(unit(0.8), torch.tensor([[0.4]]), None)  # full: replaces the one at 1.0
    assert predictor.count == 2
    y, _ = predictor.predict(torch.cat([unit(0.0), unit(1.0)])[None], None)
    assert_close(y, torch.tensor([[[0.1], [0.4]]]))


def test_prototype_full_memory_replaces_oldest_in_turn():
    predictor = build(Prototype, 1, capacity=2, k=1, replace="oldest")
    predictor.learn(unit(0.0), torch.tensor([[0.1]]), None)
    predictor.learn(unit(1.0), torch.tensor([[0.9]]), None)
    predictor.learn(unit(0.8), torch.tensor([[0.4]]), None)  # full: replaces the first, at 0.0
    predictor.learn(unit(0.9), torch.tensor([[0.6]]), None)  # then the second, at 1.0
    assert predictor.count == 2 and predictor.inserted == 4
    y, _ = predictor.predict(torch.cat([unit(0.0), unit(1.0)])[None], None)
    assert_close(y, torch.tensor([[[0.4], [0.6]]]))  # 0.0 -> nearest is 0.8; 1.0 -> 0.9


def test_prototype_between_insertions_moves_nearest_target_by_rate():
    predictor = build(Prototype, 1, capacity=10, k=1, every=2, rate=0.25)
    predictor.learn(unit(0.0), torch.tensor([[0.2]]), None)  # step 0: inserted
    error, _ = predictor.learn(unit(0.1), torch.tensor([[1.0]]), None)  # step 1: moved
    assert predictor.count == 1
    assert_close(error, torch.tensor([0.8]))
    y, _ = predictor.predict(unit(0.0)[None], None)
    assert_close(y, torch.tensor([[[0.2 + 0.25 * 0.8]]]))


# --------------------------------------------------------------------------------------------
# Elman: forward equals torch.nn.RNN, learn equals one SGD step by autograd
# --------------------------------------------------------------------------------------------


def torch_copy(elman: Elman, agent: int) -> tuple[nn.RNN, nn.Linear]:
    p = elman.params
    rnn = nn.RNN(IN_DIM, elman.hidden, nonlinearity="tanh", batch_first=True)
    out = nn.Linear(elman.hidden, elman.out_dim)
    with torch.no_grad():
        rnn.weight_ih_l0.copy_(p["weight_ih"][agent])
        rnn.weight_hh_l0.copy_(p["weight_hh"][agent])
        rnn.bias_ih_l0.copy_(p["bias_ih"][agent])
        rnn.bias_hh_l0.copy_(p["bias_hh"][agent])
        out.weight.copy_(p["weight_out"][agent])
        out.bias.copy_(p["bias_out"][agent])
    return rnn, out


@pytest.mark.parametrize("device", list(OUT_DIMS))
def test_elman_forward_equals_torch_rnn(device):
    out_dim, agents, candidates, steps = OUT_DIMS[device], 2, 3, 5
    elman = build(Elman, out_dim, seed=1, agents=agents, hidden=7)
    g = torch.Generator().manual_seed(1)
    xs = torch.rand(steps, agents, candidates, IN_DIM, generator=g)
    h0 = torch.rand(agents, 7, generator=g) - 0.5  # a per-agent start state
    state, ys = h0, []
    for x in xs:
        y, state = elman.predict(x, state)
        ys.append(y)
    ys = torch.stack(ys, dim=2)  # (A, N, T, D)
    for a in range(agents):
        rnn, out = torch_copy(elman, a)
        with torch.no_grad():
            hidden, h_last = rnn(xs[:, a].transpose(0, 1), h0[a].expand(1, candidates, 7).contiguous())
            expected = out(hidden)  # (N, T, D)
        assert_close(ys[a], expected, atol=1e-6, rtol=1e-5)
        assert_close(state[a], h_last[0], atol=1e-6, rtol=1e-5)


class ElmanModule(nn.Module):
    """An ordinary single-agent copy of the Elman network for autograd."""

    def __init__(self, elman: Elman, agent: int):
        super().__init__()
        self.p = nn.ParameterDict(
            {k: nn.Parameter(v[agent].detach().clone()) for k, v in elman.params.items()}
        )

    def forward(self, x, h):
        p = self.p
        h_next = torch.tanh(x @ p["weight_ih"].T + p["bias_ih"] + h @ p["weight_hh"].T + p["bias_hh"])
        return h_next @ p["weight_out"].T + p["bias_out"], h_next


@pytest.mark.parametrize("device", list(OUT_DIMS))
def test_elman_learn_equals_one_sgd_step(device):
    out_dim, agents, lr = OUT_DIMS[device], 2, 0.3
    elman = build(Elman, out_dim, seed=2, agents=agents, hidden=5, lr=lr)
    modules = [ElmanModule(elman, a) for a in range(agents)]
    optimizers = [torch.optim.SGD(m.parameters(), lr=lr) for m in modules]
    xs, ys = data(3, agents, out_dim, seed=2)
    state = elman.initial_state(agents)
    hs = [torch.zeros(5) for _ in range(agents)]
    for x, target in zip(xs, ys, strict=True):
        error, state = elman.learn(x, target, state)
        for a, (module, optimizer) in enumerate(zip(modules, optimizers, strict=True)):
            y, h_next = module(x[a], hs[a])
            loss = 0.5 * ((y - target[a]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            assert_close(error[a], (y.detach() - target[a]).abs().mean(), atol=1e-6, rtol=1e-5)
            assert_close(state[a], h_next.detach(), atol=1e-6, rtol=1e-5)
            hs[a] = h_next.detach()
            for name, value in module.p.items():
                assert_close(elman.params[name][a].detach(), value.detach(), atol=1e-6, rtol=1e-5)
    # the weights did move
    start = build(Elman, out_dim, seed=2, agents=agents, hidden=5, lr=lr).params["weight_out"]
    assert not torch.equal(elman.params["weight_out"].detach(), start.detach())


def test_elman_learn_by_hand_with_zero_weights():
    elman = build(Elman, 2, hidden=3, lr=0.5)
    with torch.no_grad():
        for value in elman.params.values():
            value.zero_()
        elman.params["bias_out"].copy_(torch.tensor([[0.2, 0.6]]))
    x, target = torch.full((1, IN_DIM), 0.5), torch.tensor([[0.4, 0.1]])
    error, h = elman.learn(x, target, elman.initial_state(1))
    # h = tanh(0) = 0, y = b_out = (0.2, 0.6): error (0.2 + 0.5) / 2;
    # dL/db_out = (y - target) / D = (-0.1, 0.25) -> b_out -= 0.5 * that = (0.25, 0.475);
    # every other gradient is 0 (h = 0 and W_out = 0)
    assert_close(error, torch.tensor([0.35]))
    assert torch.equal(h, torch.zeros(1, 3))
    assert_close(elman.params["bias_out"].detach(), torch.tensor([[0.25, 0.475]]))
    assert torch.equal(elman.params["weight_ih"].detach(), torch.zeros(1, 3, IN_DIM))


# --------------------------------------------------------------------------------------------
# contract: independence, purity of predict, state dicts, shapes
# --------------------------------------------------------------------------------------------


def test_elman_agents_start_from_their_own_weights():
    population = build(Elman, 4, seed=11, agents=3)
    for a in range(3):
        single = build(Elman, 4, seed=11 + a, agents=1)
        for name, value in population.params.items():
            assert torch.equal(value[a], single.params[name][0])
    assert not torch.equal(population.params["weight_ih"][0], population.params["weight_ih"][1])


def trained(name: str, out_dim: int, seed: int = 0, **kwargs):
    predictor = build(CLASSES[name], out_dim, seed=seed, agents=2, **kwargs)
    xs, ys = data(15, 2, out_dim, seed=seed)
    _, state = run_learn(predictor, xs, ys)
    return predictor, state


@pytest.mark.parametrize("name", list(CLASSES))
def test_predict_shapes_per_agent_and_per_candidate_state(name):
    agents, candidates, out_dim = 2, 5, 4
    predictor, state = trained(name, out_dim)
    query = torch.rand(agents, candidates, IN_DIM)
    y, next_state = predictor.predict(query, state)
    assert y.shape == (agents, candidates, out_dim)
    if state is None:
        assert next_state is None
        return
    hidden = state.shape[-1]
    assert state.shape == (agents, hidden)
    assert next_state.shape == (agents, candidates, hidden)
    # a per-candidate state (A, N, H) gives the same as the per-agent one broadcast over N
    y_wide, state_wide = predictor.predict(query, state[:, None].expand(agents, candidates, hidden))
    assert_close(y_wide, y)
    assert_close(state_wide, next_state)
    # and a rollout step from a per-candidate state keeps the shape
    y2, state2 = predictor.predict(query, next_state)
    assert y2.shape == (agents, candidates, out_dim)
    assert state2.shape == (agents, candidates, hidden)


@pytest.mark.parametrize("name", list(CLASSES))
def test_learn_shapes(name):
    predictor = build(CLASSES[name], 6, agents=3)
    error, state = predictor.learn(torch.rand(3, IN_DIM), torch.rand(3, 6), predictor.initial_state(3))
    assert error.shape == (3,)
    if state is not None:
        assert state.shape == (3, predictor.hidden)
