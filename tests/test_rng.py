"""AgentRNG: per-agent counter-based streams that never depend on each other (docs/architecture.md,
"The population rule")."""

from __future__ import annotations

import math

import torch

from selfdev_torch.rng import AgentRNG


def draw_sequence(rng: AgentRNG) -> list[torch.Tensor]:
    """A mixed sequence of draws of several kinds and shapes."""
    return [
        rng.uniform((5,)),
        rng.bits((2, 3)),
        rng.normal((4,)),
        rng.uniform((), -2.0, 3.0),
        rng.bits(()),
        rng.normal((3, 2)),
        rng.uniform((7,)),
    ]


def test_agent_i_of_population_equals_agent_zero_of_its_own_seed():
    seed, agents = 17, 4
    population = draw_sequence(AgentRNG.for_population(seed, agents))
    for i in range(agents):
        alone = draw_sequence(AgentRNG.for_population(seed + i, 1))
        for from_population, from_alone in zip(population, alone, strict=True):
            assert from_alone.shape[0] == 1
            assert torch.equal(from_population[i : i + 1], from_alone)


def test_population_equivalence_holds_for_children_too():
    population = AgentRNG.for_population(3, 3).child("actuation").child("tie")
    alone = AgentRNG.for_population(5, 1).child("actuation").child("tie")
    for a, b in zip(draw_sequence(population), draw_sequence(alone), strict=True):
        assert torch.equal(a[2:3], b)


def test_explicit_seeds_tensor_equals_for_population():
    a = AgentRNG(torch.tensor([10, 11, 12]))
    b = AgentRNG.for_population(10, 3)
    for x, y in zip(draw_sequence(a), draw_sequence(b), strict=True):
        assert torch.equal(x, y)


def test_shapes_and_dtypes():
    rng = AgentRNG.for_population(0, 3)
    assert rng.agents == 3
    bits = rng.bits((2, 5))
    assert bits.shape == (3, 2, 5) and bits.dtype == torch.int64
    assert bool(((bits >= 0) & (bits < 2**32)).all())
    assert rng.uniform(()).shape == (3,)
    assert rng.uniform((4, 2)).dtype == torch.get_default_dtype()
    assert rng.normal((6,)).shape == (3, 6)


def test_agents_draw_different_numbers():
    x = AgentRNG.for_population(0, 5).uniform((50,))
    for i in range(5):
        for j in range(i + 1, 5):
            assert not torch.equal(x[i], x[j])


def test_successive_draws_differ():
    rng = AgentRNG.for_population(0, 2)
    a, b = rng.uniform((20,)), rng.uniform((20,))
    assert not torch.equal(a, b)
    assert not torch.equal(rng.bits((20,)), rng.bits((20,)))


def test_determinism():
    for a, b in zip(
        draw_sequence(AgentRNG.for_population(42, 3)),
        draw_sequence(AgentRNG.for_population(42, 3)),
        strict=True,
    ):
        assert torch.equal(a, b)
    assert not torch.equal(
        AgentRNG.for_population(42, 1).bits((8,)), AgentRNG.for_population(43, 1).bits((8,))
    )


def test_state_dict_resumes_the_stream():
    rng = AgentRNG.for_population(7, 2)
    rng.uniform((3,))
    state = rng.state_dict()
    expected = draw_sequence(rng)
    other = AgentRNG.for_population(7, 2)
    other.load_state_dict(state)
    for a, b in zip(expected, draw_sequence(other), strict=True):
        assert torch.equal(a, b)


def test_children_differ_from_each_other_and_from_parent():
    parent = AgentRNG.for_population(0, 2)
    a, b = parent.child("a"), parent.child("b")
    assert a.name == "root/a" and a.agents == 2
    draws = [r.uniform((30,)) for r in (parent, a, b)]
    parent_fresh = AgentRNG.for_population(0, 2).uniform((30,))
    assert torch.equal(draws[0], parent_fresh)
    for i in range(3):
        for j in range(i + 1, 3):
            assert not torch.equal(draws[i], draws[j])
    # a grandchild differs from its parent and from the sibling of the same name
    assert not torch.equal(a.child("x").uniform((30,)), parent.child("x").uniform((30,)))


def test_child_does_not_depend_on_parent_draws():
    """Adding a draw in one part never shifts the numbers of another."""
    quiet = AgentRNG.for_population(1, 2)
    busy = AgentRNG.for_population(1, 2)
    busy.uniform((100,))
    busy.normal((3,))
    a, b = quiet.child("env"), busy.child("env")
    for x, y in zip(draw_sequence(a), draw_sequence(b), strict=True):
        assert torch.equal(x, y)
    # and drawing from a child leaves the parent's stream where it was
    parent = AgentRNG.for_population(1, 2)
    parent.child("env").uniform((10,))
    assert torch.equal(parent.uniform((5,)), AgentRNG.for_population(1, 2).uniform((5,)))


def test_uniform_range_and_moments():
    rng = AgentRNG.for_population(0, 2)
    x = rng.uniform((20000,))
    assert bool(((x >= 0.0) & (x < 1.0)).all())
    for i in range(2):
        assert abs(x[i].mean().item() - 0.5) < 0.01
        assert abs(x[i].var().item() - 1.0 / 12.0) < 0.003
        # roughly flat: each tenth holds about 10%
        counts = torch.histc(x[i], bins=10, min=0.0, max=1.0) / x.shape[1]
        assert bool(((counts > 0.09) & (counts < 0.11)).all())
    y = rng.uniform((20000,), -2.0, 6.0)
    assert bool(((y >= -2.0) & (y < 6.0)).all())
    assert abs(y.mean().item() - 2.0) < 0.1
    assert abs(y.var().item() - 64.0 / 12.0) < 0.2
    assert y.min().item() < -1.9 and y.max().item() > 5.9


def test_normal_moments():
    z = AgentRNG.for_population(3, 2).normal((20000,))
    assert bool(torch.isfinite(z).all())
    for i in range(2):
        assert abs(z[i].mean().item()) < 0.03
        assert abs(z[i].std().item() - 1.0) < 0.03
        assert abs((z[i].abs() < 1.0).float().mean().item() - math.erf(1 / math.sqrt(2))) < 0.015


def test_bits_are_balanced():
    bits = AgentRNG.for_population(9, 1).bits((4000,))[0]
    ones = torch.stack([(bits >> k) & 1 for k in range(32)]).float().mean(-1)  # per bit position
    assert bool(((ones > 0.45) & (ones < 0.55)).all())
    assert bits.unique().numel() == 4000


def test_consecutive_seeds_are_uncorrelated():
    x = AgentRNG.for_population(100, 2).uniform((5000,))
    corr = torch.corrcoef(x)[0, 1].item()
    assert abs(corr) < 0.05
