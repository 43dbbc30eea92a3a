"""The predictor contract (docs/architecture.md, "Parts and contracts"), over one list of every
predictor class and its main variants: agents independent bit for bit, ``predict`` leaves the
predictor unchanged, state dicts round-trip (in memory and through a file) and are snapshots.
Then every option of ``conf/predictor/`` built through the app's own config path.
"""

from __future__ import annotations

import copy
from functools import partial
from pathlib import Path

import hydra
import pytest
import torch
from omegaconf import OmegaConf
from predictor_helpers import (  # tests/predictor_helpers.py
    IN_DIM,
    OUT_DIMS,
    agent_slice,
    assert_same,
    check_round_trip,
    data,
    run_learn,
    tmap,
)

from selfdev_torch.config import compose_config
from selfdev_torch.predictors import GRU, LSTM, MLP, RLS, Elman, Ensemble, LastValue, Predictor, Prototype
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import build as build_agent

ADAM = partial(torch.optim.Adam, lr=0.01)
MOMENTUM = partial(torch.optim.SGD, lr=0.1, momentum=0.9)
CONF = Path(__file__).resolve().parent.parent / "conf"

CASES = {  # every predictor class, with the variants that add state (optimizer moments, BPTT windows)
    "last_value": (LastValue, {}),
    "prototype": (Prototype, {}),
    "elman": (Elman, {}),
    "elman-momentum": (Elman, {"optimizer": MOMENTUM}),
    "elman-adam-bptt3": (Elman, {"hidden": 5, "optimizer": ADAM, "bptt": 3}),
    "mlp": (MLP, {"hidden": 8}),
    "mlp-adam": (MLP, {"hidden": 8, "layers": 2, "optimizer": ADAM}),
    "gru": (GRU, {"hidden": 5}),
    "gru-adam-bptt3": (GRU, {"hidden": 5, "optimizer": ADAM, "bptt": 3}),
    "lstm": (LSTM, {"hidden": 5}),
    "lstm-adam-bptt3": (LSTM, {"hidden": 5, "optimizer": ADAM, "bptt": 3}),
    "rls": (RLS, {}),
    "rls-forgetting": (RLS, {"forgetting": 0.9, "delta": 0.5}),
    "ensemble-elman": (Ensemble, {"member": partial(Elman, hidden=5), "members": 3}),
    "ensemble-elman-adam-bptt2": (
        Ensemble,
        {"member": partial(Elman, hidden=5, optimizer=ADAM, bptt=2), "members": 3},
    ),
    "ensemble-lstm-bptt2": (Ensemble, {"member": partial(LSTM, hidden=4, bptt=2), "members": 2}),
    "ensemble-prototype": (Ensemble, {"member": partial(Prototype, capacity=20), "members": 3}),
}
TRAINING = {"standardise": True, "replay": 6, "replay_updates": 2, "replay_batch": 4, "warmup": 3}
CASES.update(  # the neural base's training past its warm-up: moments, replay ring and stream
    {
        "mlp-trained": (MLP, {"hidden": 8, **TRAINING}),
        "elman-trained": (Elman, {"hidden": 5, **TRAINING}),
        "gru-trained-bptt2": (GRU, {"hidden": 5, "bptt": 2, **TRAINING}),
        "lstm-trained": (LSTM, {"hidden": 5, **TRAINING}),
        # per-agent gradient clipping (tight enough to act), the refreshed context, Adam's options
        "elman-trained-clip-refreshed": (
            Elman,
            {"hidden": 5, "clip": 0.05, "context": "refreshed", "betas": (0.5, 0.9), "eps": 1e-3, **TRAINING},
        ),
        "mlp-trained-moments-window": (
            MLP,
            {"hidden": 8, "moments_window": 5, **TRAINING, "inputs": "running"},
        ),
        "gru-trained-clip-refreshed": (GRU, {"hidden": 5, "clip": 0.05, "context": "refreshed", **TRAINING}),
    }
)


pytestmark = pytest.mark.usefixtures("one_thread")


def build(name: str, out_dim: int, seed: int = 0, agents: int = 1):
    """Case ``name`` built as the agent builds Πs: on the child stream ``predictor_s``."""
    cls, kwargs = CASES[name]
    rng = AgentRNG.for_population(seed, agents).child("predictor_s")
    return cls(agents, IN_DIM, out_dim, rng, torch.device("cpu"), **kwargs)


_TRAINED: dict[tuple, tuple] = {}


def trained(name: str, out_dim: int, seed: int = 0):
    """Case ``name`` (two agents) after 15 learns, and its state: trained once a session for
    each (name, out_dim, seed), two tests use each; a deep copy each call."""
    key = (name, out_dim, seed)
    if key not in _TRAINED:
        predictor = build(name, out_dim, seed=seed, agents=2)
        xs, ys = data(15, 2, out_dim, seed=seed)
        _TRAINED[key] = predictor, run_learn(predictor, xs, ys)[1]
    return copy.deepcopy(_TRAINED[key])


@pytest.mark.parametrize("device", list(OUT_DIMS))
@pytest.mark.parametrize("name", list(CASES))
def test_agents_are_independent(name, device):
    """Agent 1 of a population seeded s equals a single agent seeded s + 1, exactly, over 10
    steps: past TRAINING's warm-up (3) and its replay ring's first wrap (6), and BPTT 3's window."""
    out_dim, seed = OUT_DIMS[device], 11
    population = build(name, out_dim, seed=seed, agents=3)
    single = build(name, out_dim, seed=seed + 1, agents=1)
    assert_same(agent_slice(population.state_dict(), 1), single.state_dict())
    xs, ys = data(10, 3, out_dim, seed=4)
    queries = torch.rand(10, 3, 4, IN_DIM, generator=torch.Generator().manual_seed(5))
    state_p, state_1 = population.initial_state(3), single.initial_state(1)
    for x, y, q in zip(xs, ys, queries, strict=True):
        pred_p, _ = population.predict(q, state_p)
        pred_1, _ = single.predict(q[1:2], state_1)
        assert torch.equal(pred_p[1:2], pred_1)
        error_p, state_p = population.learn(x, y, state_p)
        error_1, state_1 = single.learn(x[1:2], y[1:2], state_1)
        assert torch.equal(error_p[1:2], error_1)
        assert_same(tmap(lambda s: s[1:2], state_p), state_1)
    # every parameter and buffer (optimizer moments and BPTT window included)
    assert_same(agent_slice(population.state_dict(), 1), single.state_dict())
    # and the other agents really saw other numbers
    assert not torch.equal(pred_p[0], pred_p[1])


@pytest.mark.parametrize("name", list(CASES))
def test_predict_does_not_change_predictor(name):
    predictor, state = trained(name, 4)
    before = copy.deepcopy(predictor.state_dict())
    query = torch.rand(2, 5, IN_DIM)
    y1, _ = predictor.predict(query, state)
    y2, _ = predictor.predict(query, state)
    assert_same(predictor.state_dict(), before)
    assert torch.equal(y1, y2)


@pytest.mark.parametrize("through_file", [False, True], ids=["memory", "file"])
@pytest.mark.parametrize("name", list(CASES))
def test_state_dict_round_trip(name, through_file, tmp_path):
    """A trained predictor's state dict loaded into a fresh one (other seed): both then
    predict and learn identically."""
    source, state = trained(name, 6, seed=0)
    target = build(name, 6, seed=9, agents=2)
    xs, ys = data(5, 2, 6, seed=7)
    check_round_trip(source, state, target, xs, ys, tmp_path if through_file else None)


@pytest.mark.parametrize("name", list(CASES))
def test_state_dict_is_a_snapshot(name):
    """A state dict taken, then the predictor trained on: the dict must not move with it."""
    predictor, state = trained(name, 4)
    saved = predictor.state_dict()
    frozen = copy.deepcopy(saved)
    xs, ys = data(5, 2, 4, seed=3)
    run_learn(predictor, xs, ys, state)
    assert_same(saved, frozen)


def test_every_predictor_class_is_in_the_contract_list():
    import selfdev_torch.predictors as predictors

    classes = {getattr(predictors, n) for n in predictors.__all__}
    concrete = {c for c in classes if isinstance(c, type) and issubclass(c, Predictor)}
    concrete -= {Predictor, predictors.NeuralPredictor}
    assert concrete == {cls for cls, _ in CASES.values()}


# --------------------------------------------------------------------------------------------
# every conf/predictor option builds for each device through the app's config path
# --------------------------------------------------------------------------------------------

OPTIONS = sorted(path.stem for path in (CONF / "predictor").glob("*.yaml"))
WITH_OPTIMIZER = [o for o in OPTIONS if "optimizer" in OmegaConf.load(CONF / "predictor" / f"{o}.yaml")]
ADAM_OVERRIDE = "{_target_:torch.optim.Adam,_partial_:true,lr:0.01}"


def built(overrides: list[str]):
    cfg = compose_config([*overrides, "agents=2"])
    agent, _, _ = build_agent(cfg)
    return cfg, agent


def exercise(predictor: Predictor, out_dim: int) -> None:
    """One predict and one learn of the right shapes."""
    g = torch.Generator().manual_seed(0)
    state = predictor.initial_state(2)
    y, _ = predictor.predict(torch.rand(2, 3, IN_DIM, generator=g), state)
    assert y.shape == (2, 3, out_dim)
    error, _ = predictor.learn(torch.rand(2, IN_DIM, generator=g), torch.rand(2, out_dim, generator=g), state)
    assert error.shape == (2,) and torch.isfinite(error).all()


def test_new_options_are_there():
    assert {"mlp", "gru", "lstm", "rls", "ensemble"} <= set(OPTIONS)
    assert {"elman", "gru", "lstm", "mlp"} <= set(WITH_OPTIMIZER)


@pytest.mark.parametrize("option", OPTIONS)
def test_predictor_option_builds_for_every_device(option):
    cfg, agent = built([f"predictor={option}"])
    cls = hydra.utils.get_class(cfg.predictor._target_)
    assert issubclass(cls, Predictor)
    for device, out_dim in OUT_DIMS.items():
        predictor = getattr(agent.predictors, device)
        assert type(predictor) is cls
        assert (predictor.agents, predictor.in_dim, predictor.out_dim) == (2, IN_DIM, out_dim)
        for key, value in cfg.predictor.items():  # the config's values reached the predictor
            if key == "members":
                assert len(predictor.members) == value
            elif not str(key).startswith("_") and key not in ("member", "optimizer"):
                assert getattr(predictor, str(key)) == value, key
        exercise(predictor, out_dim)


@pytest.mark.parametrize("option", [o for o in OPTIONS if o != "ensemble"])
def test_ensemble_of_every_option_builds(option):
    cfg, agent = built(["predictor=ensemble", f"predictor@predictor.member={option}"])
    member_cls = hydra.utils.get_class(cfg.predictor.member._target_)
    assert member_cls is hydra.utils.get_class(OmegaConf.load(CONF / "predictor" / f"{option}.yaml")._target_)
    assert set(agent.disagreement()) == {f"disagreement_{d}" for d in OUT_DIMS}
    for device, out_dim in OUT_DIMS.items():
        predictor = getattr(agent.predictors, device)
        assert type(predictor) is Ensemble
        assert len(predictor.members) == cfg.predictor.members
        for member in predictor.members:
            assert type(member) is member_cls
            assert (member.agents, member.in_dim, member.out_dim) == (2, IN_DIM, out_dim)
        exercise(predictor, out_dim)
        assert predictor.disagreement.shape == (2,)


@pytest.mark.parametrize("ensemble", [False, True], ids=["alone", "ensemble"])
@pytest.mark.parametrize("option", WITH_OPTIMIZER)
def test_optimizer_override(option, ensemble):
    if ensemble:
        overrides = ["predictor=ensemble", f"predictor@predictor.member={option}"]
        overrides.append(f"predictor.member.optimizer={ADAM_OVERRIDE}")
    else:
        overrides = [f"predictor={option}", f"predictor.optimizer={ADAM_OVERRIDE}"]
    _, agent = built(overrides)
    for device, out_dim in OUT_DIMS.items():
        predictor = getattr(agent.predictors, device)
        for network in predictor.members if ensemble else [predictor]:
            assert isinstance(network.optimizer, torch.optim.Adam)
            assert network.optimizer.param_groups[0]["lr"] == 0.01
        exercise(predictor, out_dim)


def test_batched_and_single_products_round_alike():
    """selfdev_torch sets MKL's strict mode at import: a product's slice for one agent equals the
    product of that agent alone (without it, 296 of 300 draws differed on an AVX2 AMD EPYC)."""
    generator = torch.Generator().manual_seed(0)
    for _ in range(50):
        a, b = torch.randn(3, 6, 64, generator=generator), torch.randn(3, 64, 5, generator=generator)
        assert torch.equal(torch.bmm(a, b)[1:2], torch.bmm(a[1:2], b[1:2]))
