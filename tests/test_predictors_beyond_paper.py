"""The predictors beyond the paper (MLP, GRU, LSTM, RLS, Ensemble) against references; the contract
all predictors share is tests/test_predictor_contract.py.

References: ``torch.nn`` modules with the same weights (forward, truncated BPTT, SGD and Adam),
batch (weighted) ridge regression for RLS, the members themselves for Ensemble.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import pytest
import torch
from predictor_helpers import (  # tests/predictor_helpers.py
    assert_same,
    data,
    paper_training,
    plain_member,
    run_learn,
    tmap,
)
from torch import nn
from torch.testing import assert_close

from selfdev_torch.predictors import (
    GRU,
    LSTM,
    MLP,
    RLS,
    Elman,
    Ensemble,
    LastValue,
    Prototype,
    mean_abs_error,
)
from selfdev_torch.rng import AgentRNG

IN_DIM = 6
OUT_DIMS = {"m": 2, "s": 4, "motiv": 6}  # Πm: 6→2, Πs: 6→4, Πmotiv: 6→6
ADAM = partial(torch.optim.Adam, lr=0.01)
CPU = torch.device("cpu")
CONF = Path(__file__).resolve().parent.parent / "conf"


pytestmark = pytest.mark.usefixtures("one_thread")


def build(cls, out_dim: int, seed: int = 0, agents: int = 1, **kwargs):
    """A predictor built as the agent builds Πs: on the child stream ``predictor_s``."""
    rng = AgentRNG.for_population(seed, agents).child("predictor_s")
    return cls(agents, IN_DIM, out_dim, rng, CPU, **paper_training(cls, kwargs))


def sinusoid(steps: int, out_dim: int, delta: float = 0.37) -> tuple[torch.Tensor, torch.Tensor]:
    """A learnable signal: x(t) a point on a closed curve, the target the next point's features
    (as in test_predictors.py)."""
    phase = torch.arange(steps + 1, dtype=torch.float32) * delta
    x = 0.5 + 0.4 * torch.sin(phase[:-1, None] + torch.arange(IN_DIM))
    y = 0.5 + 0.4 * torch.sin(phase[1:, None] + 0.7 * torch.arange(out_dim))
    return x[:, None], y[:, None]  # (steps, 1, D)


def linear_map(steps: int, agents: int, out_dim: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs uniform in [0, 1) and targets an affine map of them (each agent its own), in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    xs = torch.rand(steps, agents, IN_DIM, generator=g)
    weight = 0.3 * (torch.rand(agents, IN_DIM, out_dim, generator=g) - 0.5)
    bias = 0.4 + 0.2 * torch.rand(agents, out_dim, generator=g)
    return xs, torch.einsum("tai,aio->tao", xs, weight) + bias


def leaves(state) -> list[torch.Tensor]:
    """The tensors of a state, flattened."""
    if state is None:
        return []
    if isinstance(state, tuple):
        return [t for s in state for t in leaves(s)]
    return [state]


def random_state(cls, agents: int, hidden: int, generator: torch.Generator):
    """A nonzero start state ``(A, H)`` (``(h, c)`` for LSTM); ``None`` for MLP."""

    def draw():
        return torch.rand(agents, hidden, generator=generator) - 0.5

    if cls is MLP:
        return None
    return (draw(), draw()) if cls is LSTM else draw()


# --------------------------------------------------------------------------------------------
# torch.nn references
# --------------------------------------------------------------------------------------------

TORCH_RNN = {Elman: partial(nn.RNN, nonlinearity="tanh"), GRU: nn.GRU, LSTM: nn.LSTM}


class Reference(nn.Module):
    """An ordinary single-agent ``torch.nn`` copy of agent ``agent`` of a neural predictor:
    ``nn.RNN`` / ``nn.GRU`` / ``nn.LSTM`` (one layer) or ``Linear``+``Tanh`` layers, then a
    ``nn.Linear`` readout. ``names`` maps the predictor's parameter names to its parameters."""

    def __init__(self, predictor, agent: int, batch_first: bool = True):
        super().__init__()
        self.batch_first = batch_first
        self.names: dict[str, nn.Parameter] = {}
        self.rnn = None
        if isinstance(predictor, MLP):
            self.body = nn.Sequential()
            width = IN_DIM
            for i in range(predictor.layers):
                layer = nn.Linear(width, predictor.hidden)
                self.body.extend([layer, nn.Tanh()])
                self.names[f"weight_{i}"], self.names[f"bias_{i}"] = layer.weight, layer.bias
                width = predictor.hidden
        else:
            self.rnn = TORCH_RNN[type(predictor)](IN_DIM, predictor.hidden, batch_first=batch_first)
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                self.names[name] = getattr(self.rnn, f"{name}_l0")
        self.out = nn.Linear(predictor.hidden, predictor.out_dim)
        self.names["weight_out"], self.names["bias_out"] = self.out.weight, self.out.bias
        assert self.names.keys() == predictor.params.keys()
        with torch.no_grad():
            for name, param in self.names.items():
                assert param.shape == predictor.params[name][agent].shape
                param.copy_(predictor.params[name][agent])

    def forward(self, xs: torch.Tensor, state):
        """Sequences ``xs (B, T, D_in)`` from states ``(B, H)`` (or ``(h, c)``) → ``(B, T, D_out)``
        and the last states."""
        if self.rnn is None:
            return self.out(self.body(xs)), None
        h0 = tmap(lambda s: s[None].contiguous(), state)  # (1 layer, B, H)
        hidden, last = self.rnn(xs if self.batch_first else xs.transpose(0, 1), h0)
        hidden = hidden if self.batch_first else hidden.transpose(0, 1)
        return self.out(hidden), tmap(lambda s: s[0], last)


# --------------------------------------------------------------------------------------------
# online learning on a learnable signal
# --------------------------------------------------------------------------------------------

LEARNERS = {  # class, hyperparameters, steps (default sizes; learning rates raised to keep it short)
    "mlp": (MLP, {"lr": 0.3}, 200),
    "gru": (GRU, {"lr": 0.5}, 300),
    "lstm": (LSTM, {"lr": 0.7}, 300),
    "ensemble-elman": (Ensemble, {"member": plain_member(Elman, lr=0.3), "members": 2}, 200),
    "ensemble-prototype": (Ensemble, {"member": partial(Prototype, capacity=100), "members": 2}, 200),
}


@pytest.mark.parametrize("device", list(OUT_DIMS))
@pytest.mark.parametrize("name", list(LEARNERS))
def test_online_error_falls_on_learnable_signal(name, device):
    cls, kwargs, steps = LEARNERS[name]
    out_dim = OUT_DIMS[device]
    xs, ys = sinusoid(steps, out_dim)
    errors, _ = run_learn(build(cls, out_dim, seed=3, **kwargs), xs, ys)
    assert errors.shape == (steps, 1)
    first, last = errors[:50].mean().item(), errors[-50:].mean().item()
    assert last < 0.5 * first, (first, last)
    assert last < 0.15


@pytest.mark.parametrize("device", list(OUT_DIMS))
def test_rls_error_falls_to_zero_on_linear_map(device):
    out_dim = OUT_DIMS[device]
    xs, ys = linear_map(200, 2, out_dim, seed=1)
    # a small δ: the ridge term λ^t δ |W|² (bias included) then biases W by < 1e-6 after ~10 pairs
    errors, state = run_learn(build(RLS, out_dim, seed=3, agents=2, delta=1e-4), xs, ys)
    assert state is None
    assert errors.shape == (200, 2)
    assert (errors[0] > 0.3).all()  # W = 0 predicts 0
    assert errors[10:20].max().item() < 1e-3
    assert errors[-100:].max().item() < 2e-5


# --------------------------------------------------------------------------------------------
# GRU and LSTM: forward equals torch.nn.GRU / torch.nn.LSTM; per-agent and per-candidate states
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("batch_first", [True, False], ids=["batch_first", "time_first"])
@pytest.mark.parametrize("device", list(OUT_DIMS))
@pytest.mark.parametrize("cls", [GRU, LSTM], ids=["gru", "lstm"])
def test_forward_equals_torch_module(cls, device, batch_first):
    out_dim, agents, candidates, steps, hidden = OUT_DIMS[device], 2, 3, 5, 7
    predictor = build(cls, out_dim, seed=1, agents=agents, hidden=hidden)
    g = torch.Generator().manual_seed(1)
    xs = torch.rand(steps, agents, candidates, IN_DIM, generator=g)
    start = random_state(cls, agents, hidden, g)  # per agent; per candidate from the 2nd step on
    state, ys = start, []
    for x in xs:
        y, state = predictor.predict(x, state)
        # the readout is a linear layer of h
        h = state[0] if cls is LSTM else state
        p = predictor.params
        for a in range(agents):
            assert_close(y[a], nn.functional.linear(h[a], p["weight_out"][a], p["bias_out"][a]))
        ys.append(y)
    ys = torch.stack(ys, dim=2)  # (A, N, T, D)
    for a in range(agents):
        reference = Reference(predictor, a, batch_first=batch_first)
        with torch.no_grad():
            h0 = tmap(lambda s, a=a: s[a].expand(candidates, hidden), start)
            expected, last = reference(xs[:, a].transpose(0, 1), h0)  # (N, T, D)
        assert_close(ys[a], expected, atol=1e-6, rtol=1e-5)
        assert_close(tmap(lambda s, a=a: s[a], state), last, atol=1e-6, rtol=1e-5)


STATEFUL = {
    "elman": (Elman, {"hidden": 5}),
    "gru": (GRU, {"hidden": 5}),
    "lstm": (LSTM, {"hidden": 5, "bptt": 2}),
    "ensemble-lstm": (Ensemble, {"member": plain_member(LSTM, hidden=4), "members": 2}),
    "ensemble-gru": (Ensemble, {"member": plain_member(GRU, hidden=4), "members": 2}),
}


@pytest.mark.parametrize("name", list(STATEFUL))
def test_predict_per_agent_and_per_candidate_state(name):
    cls, kwargs = STATEFUL[name]
    agents, candidates, out_dim = 2, 4, 4
    predictor = build(cls, out_dim, seed=2, agents=agents, **kwargs)
    xs, ys = data(8, agents, out_dim, seed=2)
    _, state = run_learn(predictor, xs, ys)
    query = torch.rand(agents, candidates, IN_DIM, generator=torch.Generator().manual_seed(3))
    y, next_state = predictor.predict(query, state)
    assert y.shape == (agents, candidates, out_dim)
    assert all(s.dim() == 2 and s.shape[0] == agents for s in leaves(state))
    assert all(s.dim() == 3 and s.shape[:2] == (agents, candidates) for s in leaves(next_state))
    # the per-agent state (A, H) broadcast to (A, N, H) gives the same
    wide = tmap(lambda s: s[:, None].expand(agents, candidates, s.shape[-1]), state)
    y_wide, state_wide = predictor.predict(query, wide)
    assert_close(y_wide, y)
    assert_close(state_wide, next_state)
    # a rollout step from per-candidate states: each candidate as if it were alone
    y2, state2 = predictor.predict(query.flip(1), next_state)
    assert y2.shape == (agents, candidates, out_dim)
    for n in range(candidates):
        alone = tmap(lambda s, n=n: s[:, n], next_state)  # (A, H): candidate n's state per agent
        y_n, state_n = predictor.predict(query.flip(1)[:, n : n + 1], alone)
        assert_close(y_n[:, 0], y2[:, n])
        assert_close(tmap(lambda s: s[:, 0], state_n), tmap(lambda s, n=n: s[:, n], state2))


@pytest.mark.parametrize("cls", [MLP, RLS], ids=["mlp", "rls"])
def test_stateless_predict_shapes(cls):
    predictor = build(cls, 4, agents=2)
    xs, ys = data(5, 2, 4)
    _, state = run_learn(predictor, xs, ys)
    assert predictor.initial_state(2) is None and state is None
    y, next_state = predictor.predict(torch.rand(2, 5, IN_DIM), None)
    assert y.shape == (2, 5, 4) and next_state is None


# --------------------------------------------------------------------------------------------
# learn equals an autograd step on the torch.nn copy: SGD and Adam, truncated BPTT
# --------------------------------------------------------------------------------------------

NETWORKS = {  # class, hyperparameters
    "mlp": (MLP, {}),
    "mlp-2layers": (MLP, {"layers": 2}),
    "elman-bptt1": (Elman, {"bptt": 1}),
    "elman-bptt3": (Elman, {"bptt": 3}),
    "gru-bptt1": (GRU, {"bptt": 1}),
    "gru-bptt3": (GRU, {"bptt": 3}),
    "lstm-bptt1": (LSTM, {"bptt": 1}),
    "lstm-bptt3": (LSTM, {"bptt": 3}),
}
OPTIMIZERS = {"sgd": partial(torch.optim.SGD, lr=0.3), "adam": ADAM}


@pytest.mark.parametrize("optimizer", list(OPTIMIZERS))
@pytest.mark.parametrize("name", list(NETWORKS))
def test_learn_equals_autograd_step_on_torch_copy(name, optimizer):
    """Step t unrolls the torch copy from the state passed into learn at step t - k + 1 (the
    start state while fewer than k steps were seen) through inputs t-k+1 … t, and takes one
    optimizer step on 0.5 · mean squared error of the last output."""
    cls, kwargs = NETWORKS[name]
    out_dim, agents, steps, hidden, k = 4, 2, 7, 5, kwargs.get("bptt", 1)
    make = OPTIMIZERS[optimizer]
    predictor = build(cls, out_dim, seed=2, agents=agents, hidden=hidden, optimizer=make, **kwargs)
    assert type(predictor.optimizer) is type(make([torch.zeros(1, requires_grad=True)]))
    references = [Reference(predictor, a) for a in range(agents)]
    optimizers = [make(r.parameters()) for r in references]
    xs, ys = data(steps, agents, out_dim, seed=2)
    start = random_state(cls, agents, hidden, torch.Generator().manual_seed(2))
    passed = [[tmap(lambda s, a=a: s[a], start)] for a in range(agents)]  # states passed into learn
    state = start
    for t, (x, target) in enumerate(zip(xs, ys, strict=True)):
        error, state = predictor.learn(x, target, state)
        first = max(0, t - k + 1)
        for a, (reference, opt) in enumerate(zip(references, optimizers, strict=True)):
            h0 = tmap(lambda s: s[None], passed[a][first])
            y, last = reference(xs[first : t + 1, a][None], h0)
            y = y[0, -1]
            loss = 0.5 * ((y - target[a]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            assert_close(error[a], (y.detach() - target[a]).abs().mean(), atol=1e-6, rtol=1e-5)
            if last is not None:
                last = tmap(lambda s: s[0].detach(), last)
                assert_close(tmap(lambda s, a=a: s[a], state), last, atol=1e-6, rtol=1e-5)
            passed[a].append(last)
            for param_name, value in reference.names.items():
                assert_close(predictor.params[param_name][a].detach(), value.detach(), atol=1e-5, rtol=1e-4)
    if cls is MLP:
        assert state is None


@pytest.mark.parametrize("cls", [Elman, GRU, LSTM], ids=["elman", "gru", "lstm"])
def test_bptt_window_changes_the_update(cls):
    """bptt = 3 backpropagates into earlier steps: the weights end up elsewhere than with 1."""
    xs, ys = data(5, 2, 4, seed=6)
    one = build(cls, 4, seed=6, agents=2, hidden=5, bptt=1, lr=0.3)
    three = build(cls, 4, seed=6, agents=2, hidden=5, bptt=3, lr=0.3)
    errors_one, _ = run_learn(one, xs, ys)
    errors_three, _ = run_learn(three, xs, ys)
    assert torch.equal(errors_one[0], errors_three[0])  # the first step has nothing before it
    difference = (one.params["weight_hh"] - three.params["weight_hh"]).abs().max().item()
    assert difference > 1e-4


@pytest.mark.parametrize("cls", [MLP, Elman, GRU, LSTM], ids=["mlp", "elman", "gru", "lstm"])
def test_adam_first_step_by_hand(cls):
    """Adam's first step is ``-lr · g / (|g| + eps)`` (bias-corrected m = g, v = g²)."""
    agents, out_dim = 2, 4
    predictor = build(cls, out_dim, seed=5, agents=agents, hidden=5, optimizer=ADAM)
    assert isinstance(predictor.optimizer, torch.optim.Adam)
    assert predictor.optimizer.param_groups[0]["lr"] == 0.01
    references = [Reference(predictor, a) for a in range(agents)]
    before = {k: v.detach().clone() for k, v in predictor.params.items()}
    xs, ys = data(1, agents, out_dim, seed=5)
    predictor.learn(xs[0], ys[0], predictor.initial_state(agents))
    for a, reference in enumerate(references):
        h0 = tmap(lambda s, a=a: s[a : a + 1], predictor.initial_state(agents))
        y, _ = reference(xs[0, a][None, None], h0)
        (0.5 * ((y[0, -1] - ys[0, a]) ** 2).mean()).backward()
        for name, param in reference.names.items():
            g = param.grad
            expected = before[name][a] - 0.01 * g / (g.abs() + 1e-8)
            assert_close(predictor.params[name][a].detach(), expected, atol=1e-6, rtol=1e-5)
    moved = (predictor.params["weight_out"].detach() - before["weight_out"]).abs()
    assert_close(moved.max(), torch.tensor(0.01), atol=1e-5, rtol=0.0)  # |Δ| = lr where g ≠ 0


# --------------------------------------------------------------------------------------------
# RLS equals batch (exponentially weighted) ridge regression
# --------------------------------------------------------------------------------------------


@pytest.fixture
def float64():
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def ridge(xs: torch.Tensor, ys: torch.Tensor, delta: float, forgetting: float) -> torch.Tensor:
    """``argmin_W Σ_j λ^(n−j) |y_j − Wᵀ[x_j, 1]|² + λ^n δ |W|²`` in float64; ``(A, D+1, D_out)``."""
    xs, ys = xs.double(), ys.double()
    n, agents = xs.shape[:2]
    if n == 0:
        return torch.zeros(agents, IN_DIM + 1, ys.shape[-1], dtype=torch.float64)
    phi = torch.cat([xs, torch.ones_like(xs[..., :1])], dim=-1)  # (n, A, D+1)
    weight = forgetting ** torch.arange(n - 1, -1, -1, dtype=torch.float64)  # λ^(n−j)
    gram = torch.einsum("t,tai,taj->aij", weight, phi, phi)
    gram = gram + forgetting**n * delta * torch.eye(IN_DIM + 1, dtype=torch.float64)
    return torch.linalg.solve(gram, torch.einsum("t,tai,tao->aio", weight, phi, ys))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("delta", [1e-2, 1.0])
@pytest.mark.parametrize("forgetting", [1.0, 0.9])
def test_rls_equals_weighted_ridge(forgetting, delta, dtype, request):
    if dtype == "float64":
        request.getfixturevalue("float64")
    tolerance = {"float32": 2e-4, "float64": 1e-10}[dtype]
    agents, out_dim, steps = 2, 4, 25
    predictor = build(RLS, out_dim, seed=1, agents=agents, forgetting=forgetting, delta=delta)
    xs, ys = data(steps, agents, out_dim, seed=8)
    xs, ys = xs.to(torch.get_default_dtype()), ys.to(torch.get_default_dtype())
    for n, (x, y) in enumerate(zip(xs, ys, strict=True)):
        before = ridge(xs[:n], ys[:n], delta, forgetting)
        error, state = predictor.learn(x, y, None)
        assert state is None
        # the returned error is that of the prediction before the update
        phi = torch.cat([x, torch.ones_like(x[:, :1])], dim=-1).double()
        expected_error = (y.double() - torch.einsum("ai,aio->ao", phi, before)).abs().mean(-1)
        assert_close(error.double(), expected_error, atol=tolerance, rtol=0.0)
        after = ridge(xs[: n + 1], ys[: n + 1], delta, forgetting)
        assert_close(predictor.W.double(), after, atol=tolerance * 10, rtol=0.0)
    # predict is Wᵀ[x, 1] for every candidate
    query = torch.rand(agents, 3, IN_DIM).to(torch.get_default_dtype())
    prediction, _ = predictor.predict(query, None)
    phi = torch.cat([query, torch.ones_like(query[..., :1])], dim=-1).double()
    assert_close(prediction.double(), phi @ after, atol=tolerance * 10, rtol=0.0)


def test_rls_starts_from_zero_and_identity_over_delta():
    predictor = build(RLS, 2, agents=3, delta=0.25)
    assert torch.equal(predictor.W, torch.zeros(3, IN_DIM + 1, 2))
    assert torch.equal(predictor.P, (torch.eye(IN_DIM + 1) * 4.0).expand(3, -1, -1))
    y, _ = predictor.predict(torch.rand(3, 2, IN_DIM), None)
    assert torch.equal(y, torch.zeros(3, 2, 2))


# --------------------------------------------------------------------------------------------
# Ensemble: mean, disagreement, members' states
# --------------------------------------------------------------------------------------------


def identical_elman_members(agents: int, out_dim: int) -> Ensemble:
    ensemble = build(
        Ensemble, out_dim, seed=4, agents=agents, member=plain_member(Elman, hidden=5), members=4
    )
    for member in ensemble.members[1:]:
        member.load_state_dict(ensemble.members[0].state_dict())
    return ensemble


IDENTICAL = {
    "elman-copied": identical_elman_members,
    "last_value": lambda agents, out_dim: build(
        Ensemble, out_dim, agents=agents, member=LastValue, members=3
    ),
}


@pytest.mark.parametrize("name", list(IDENTICAL))
def test_ensemble_of_identical_members_disagrees_exactly_zero(name):
    agents, out_dim = 2, 4
    ensemble = IDENTICAL[name](agents, out_dim)
    xs, ys = data(12, agents, out_dim, seed=5)
    queries = torch.rand(12, agents, 3, IN_DIM, generator=torch.Generator().manual_seed(6))
    state = ensemble.initial_state(agents)
    for x, y, q in zip(xs, ys, queries, strict=True):
        mean, spread, _ = ensemble.predict_with_disagreement(q, state)
        assert torch.equal(spread, torch.zeros(agents, 3))
        first, _ = ensemble.members[0].predict(q, state[0])
        assert_close(mean, first)
        _, state = ensemble.learn(x, y, state)
        assert torch.equal(ensemble.disagreement, torch.zeros(agents))


def test_ensemble_of_independent_elman_members_disagrees():
    agents, out_dim = 2, 4
    ensemble = build(
        Ensemble, out_dim, seed=4, agents=agents, member=plain_member(Elman, hidden=5), members=3
    )
    first, second = ensemble.members[0].params, ensemble.members[1].params
    assert not torch.equal(first["weight_ih"], second["weight_ih"])
    xs, ys = data(12, agents, out_dim, seed=5)
    state = ensemble.initial_state(agents)
    for x, y in zip(xs, ys, strict=True):
        _, state = ensemble.learn(x, y, state)
        assert ensemble.disagreement.shape == (agents,)
        assert (ensemble.disagreement > 1e-3).all(), ensemble.disagreement
    _, spread, _ = ensemble.predict_with_disagreement(torch.rand(agents, 5, IN_DIM), state)
    assert spread.shape == (agents, 5) and (spread > 0).all()


def test_ensemble_mean_and_disagreement_are_those_of_the_members():
    agents, out_dim, candidates = 2, 4, 5
    ensemble = build(Ensemble, out_dim, seed=7, agents=agents, member=plain_member(GRU, hidden=4), members=3)
    xs, ys = data(6, agents, out_dim, seed=7)
    _, state = run_learn(ensemble, xs, ys)
    query = torch.rand(agents, candidates, IN_DIM, generator=torch.Generator().manual_seed(8))
    mean, spread, next_states = ensemble.predict_with_disagreement(query, state)
    outputs = [m.predict(query, s) for m, s in zip(ensemble.members, state, strict=True)]
    stacked = torch.stack([y for y, _ in outputs])  # (members, A, N, D)
    assert_close(mean, stacked.mean(0))
    by_hand = ((stacked - stacked.mean(0)) ** 2).mean(0).sqrt().mean(-1)  # std over members, mean over D
    assert_close(spread, by_hand)
    assert_same(next_states, tuple(s for _, s in outputs))
    y, state_p = ensemble.predict(query, state)
    assert torch.equal(y, mean)
    assert_same(state_p, next_states)
    # learn: error of the mean prediction before the update; disagreement on the input just learned
    x, target = data(1, agents, out_dim, seed=9)
    mean_x, spread_x, _ = ensemble.predict_with_disagreement(x[0][:, None], state)
    error, _ = ensemble.learn(x[0], target[0], state)
    assert torch.equal(error, mean_abs_error(mean_x[:, 0], target[0]))
    assert torch.equal(ensemble.disagreement, spread_x[:, 0])


def test_ensemble_state_is_the_tuple_of_its_members_states():
    """Member i is the member class built on the child stream ``member_i``, trained alone."""
    agents, out_dim, seed = 2, 4, 3
    member = plain_member(LSTM, hidden=4, bptt=2, optimizer=ADAM)

    def parent():
        return AgentRNG.for_population(seed, agents).child("predictor_s")

    ensemble = Ensemble(agents, IN_DIM, out_dim, parent(), CPU, member=member, members=3)
    alone = [member(agents, IN_DIM, out_dim, parent().child(f"member_{i}"), CPU) for i in range(3)]
    state = ensemble.initial_state(agents)
    states = [m.initial_state(agents) for m in alone]
    assert isinstance(state, tuple) and len(state) == 3
    assert_same(state, tuple(states))
    xs, ys = data(6, agents, out_dim, seed=3)
    for x, y in zip(xs, ys, strict=True):
        _, state = ensemble.learn(x, y, state)
        states = [m.learn(x, y, s)[1] for m, s in zip(alone, states, strict=True)]
        assert_same(state, tuple(states))
    for inside, outside in zip(ensemble.members, alone, strict=True):
        assert_same(inside.state_dict(), outside.state_dict())


@pytest.mark.parametrize("cls", [Elman, GRU, LSTM], ids=["elman", "gru", "lstm"])
def test_state_dict_holds_the_bptt_window(cls):
    source = build(cls, 4, seed=0, agents=2, hidden=5, bptt=3)
    xs, ys = data(6, 2, 4, seed=0)
    _, state = run_learn(source, xs, ys)
    saved = source.state_dict()
    assert len(saved["inputs"]) == len(saved["states"]) == 3
    assert_same(saved["inputs"], [x[:, None] for x in xs[-3:]])
    full = build(cls, 4, seed=9, agents=2, hidden=5, bptt=3)
    empty = build(cls, 4, seed=9, agents=2, hidden=5, bptt=3)
    full.load_state_dict(saved)
    empty.load_state_dict({**saved, "inputs": [], "states": []})
    x, y = data(1, 2, 4, seed=1)
    error_s, _ = source.learn(x[0], y[0], state)
    assert torch.equal(full.learn(x[0], y[0], state)[0], error_s)
    # without the window the step unrolls from the state just passed: another error
    assert not torch.equal(empty.learn(x[0], y[0], state)[0], error_s)
